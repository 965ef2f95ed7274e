"""numba's disk cache falls back: ``NUMBA_CACHE_DIR`` if usable, the package's folders, a user
folder, else no cache with one warning line; never ``RuntimeError: cannot cache function``."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from dsmp import numba_cache
from tests.test_bad_inputs import CORPUS

ROOT = Path(__file__).resolve().parents[1]
KERNELS = "import dsmp.sim.kernel, dsmp.control.qp_kernel, dsmp.sim.fast_loop, dsmp.learn.gmm"


def test_a_usable_numba_cache_dir_is_kept(tmp_path: Path) -> None:
    given = tmp_path / "given"
    assert numba_cache.choose({"NUMBA_CACHE_DIR": str(given)}) == given


def test_an_unusable_cache_dir_and_package_fall_back_to_the_user_folder(tmp_path: Path) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    env = {"NUMBA_CACHE_DIR": str(a_file), "XDG_CACHE_HOME": str(tmp_path / "xdg")}
    choice = numba_cache.choose(env, package_folders=[a_file / "__pycache__"])
    assert choice == tmp_path / "xdg" / "dsmp" / "numba"


def test_nothing_writable_means_no_cache(tmp_path: Path) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    env = {"NUMBA_CACHE_DIR": str(a_file / "x"), "XDG_CACHE_HOME": str(a_file)}
    assert numba_cache.choose(env, package_folders=[a_file / "__pycache__"]) is None


def test_a_writable_package_uses_numbas_default(tmp_path: Path) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    env = {"NUMBA_CACHE_DIR": str(a_file)}
    assert numba_cache.choose(env, package_folders=[tmp_path / "pkg"]) == numba_cache.PACKAGE


@pytest.fixture
def read_only_package(tmp_path: Path) -> Iterator[Path]:
    """A copy of the package on a read-only file system (needs the right to mount a tmpfs)."""
    mount = tmp_path / "ro"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(mount)],
                      capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root in a container)")
    try:
        shutil.copytree(ROOT / "dsmp", mount / "dsmp",
                        ignore=shutil.ignore_patterns("__pycache__"))
        subprocess.run(["mount", "-o", "remount,ro", str(mount)], check=True)
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def _import_kernels(package_root: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    full = {**os.environ, "PYTHONPATH": str(package_root), **env}
    full.pop("DSMP_NUMBA_CACHE_WARNED", None)
    return subprocess.run([sys.executable, "-c", KERNELS + "; import os; "
                           "print(os.environ.get('NUMBA_CACHE_DIR', ''))"],
                          capture_output=True, text=True, env=full, cwd=package_root.parent,
                          timeout=120)


def test_read_only_package_and_bad_cache_dir_use_the_user_folder(read_only_package: Path,
                                                                 tmp_path: Path) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    done = _import_kernels(read_only_package, {"NUMBA_CACHE_DIR": str(a_file),
                                               "XDG_CACHE_HOME": str(tmp_path / "xdg")})
    assert done.returncode == 0 and done.stderr == "", done.stderr
    assert done.stdout.strip() == str(tmp_path / "xdg" / "dsmp" / "numba")


def test_nowhere_to_cache_is_one_warning_line(read_only_package: Path, tmp_path: Path) -> None:
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    done = _import_kernels(read_only_package, {"NUMBA_CACHE_DIR": str(a_file),
                                               "XDG_CACHE_HOME": str(a_file),
                                               "HOME": str(a_file)})
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: no writable folder for numba"), (
        done.stderr)
    assert "Traceback" not in done.stderr


@pytest.mark.parametrize("damage", ["garbage-index", "truncated-data", "index-is-a-folder"])
def test_a_damaged_cache_entry_is_one_warning_line(damage: str, tmp_path: Path) -> None:
    """A cache file numba cannot read (garbage, cut short, a folder in its place) is compiled
    again in memory, with one warning line: before, numba's unpickling traceback."""
    package = tmp_path / "pkg"
    shutil.copytree(ROOT / "dsmp", package / "dsmp", copy_function=shutil.copy2)
    cache = package / "dsmp" / "__pycache__"
    index = sorted(cache.glob("metrics._dtw_alignment-*.nbi"))
    if not index:
        pytest.skip("the metrics kernel is not cached here (run dsmp compile)")
    for f in index:
        if damage == "garbage-index":
            f.write_bytes(b"\x80\x03garbage, not a pickle")
        elif damage == "index-is-a-folder":
            f.unlink()
            f.mkdir()
    if damage == "truncated-data":
        for f in cache.glob("metrics._dtw_alignment-*.nbc"):
            f.write_bytes(f.read_bytes()[:10])
    good = CORPUS / "good"
    done = subprocess.run([sys.executable, "-m", "dsmp", "evaluate", str(good / "rollout.h5"),
                           "--dataset", str(good / "dataset.h5"), "-o", str(tmp_path / "m.json")],
                          capture_output=True, text=True, cwd=tmp_path, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(package)})
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: numba's cache in "), done.stderr
    assert (tmp_path / "m.json").exists()
