"""Hostile command lines and situations (``tests/bad_inputs/commands/*.toml``).

Each case is a command line run from a fresh copy of the corpus after its ``setup``, and must
give exactly the recorded ``error:`` line, a non-zero exit, nothing on stdout, nothing in
``out/``, no input changed, and no hang (a 60 s alarm).  Setup steps (paths relative to the
corpus copy):

* ``["write", PATH, TEXT]`` / ``["repeat", PATH, HEAD, BODY, N, TAIL]``: a text file
  (``HEAD + BODY * N + TAIL``);
* ``["bytes", PATH, HEX]``: a binary file of the bytes written in hexadecimal;
* ``["copy", SRC, DST]``, ``["mkdir", PATH]``, ``["symlink", TARGET, PATH]``,
  ``["hardlink", TARGET, PATH]``, ``["fifo", PATH]``;
* ``["h5attr", FILE, GROUP, NAME, VALUE]``: set an HDF5 attribute (``"/"`` is the root);
* ``["provenance", FILE, "a/b", JSON_VALUE]``: set a key of the root ``provenance`` JSON;
* ``["h5declare", FILE, DATASET, ROWS]``: replace a dataset by an unwritten chunked one of
  ``ROWS`` rows (it declares far more bytes than the file holds);
* ``["h5scale", FILE, DATASET, FACTOR]``: multiply a dataset's values by ``FACTOR``;
* ``["h5reshape", FILE, DATASET, SHAPE]``: give a dataset's values another shape;
* ``["readonly", PATH]``: a read-only file system mounted at ``PATH``;
* ``["full", PATH]``: a file system mounted at ``PATH`` with no space left.

The mounts need the right to mount a tmpfs (root in a container); without it those cases are
skipped.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import pytest
from conftest import run_captured as run
from conftest import time_limit

from tests.test_bad_inputs import CORPUS, OUT, snapshot

COMMANDS = CORPUS / "commands"
HANG_GUARD_S = 60


def load_cases() -> list[dict[str, Any]]:
    cases = []
    for path in sorted(COMMANDS.glob("*.toml")):
        with open(path, "rb") as f:
            for case in tomllib.load(f).get("case", []):
                cases.append({**case, "source": path.name})
    return cases


CASES = load_cases()


def test_cases_are_well_formed() -> None:
    """Unique ids, the keys the runner reads, at least 120 cases."""
    ids = [c["id"] for c in CASES]
    assert len(ids) == len(set(ids)), sorted({i for i in ids if ids.count(i) > 1})
    for case in CASES:
        assert set(case) <= {"id", "argv", "error", "setup", "source", "note"}, case["id"]
        assert isinstance(case["argv"], list) and case["error"], case["id"]
    assert len(CASES) >= 120


def _mount(target: Path, options: str) -> None:
    target.mkdir(parents=True, exist_ok=True)
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)],
                          capture_output=True)
    if done.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root in a container)")


def _fill(folder: Path) -> None:
    """Write until the file system holding ``folder`` is full."""
    with contextlib.suppress(OSError), open(folder / "filler", "wb") as f:
        while True:
            f.write(b"\0" * 4096)
            f.flush()


def _set_key(data: dict[str, Any], key: str, value: Any) -> None:
    *parents, last = key.split("/")
    for name in parents:
        data = data[name]
    data[last] = value


def apply(step: list[Any], root: Path, mounts: list[Path]) -> None:
    kind, *args = step
    if kind == "write":
        (root / args[0]).write_text(args[1], encoding="utf-8")
    elif kind == "repeat":
        path, head, body, n, tail = args
        with open(root / path, "w", encoding="utf-8") as f:
            f.write(head)
            for _ in range(int(n)):
                f.write(body)
            f.write(tail)
    elif kind == "bytes":
        (root / args[0]).write_bytes(bytes.fromhex(args[1]))
    elif kind == "copy":
        shutil.copyfile(root / args[0], root / args[1])
    elif kind == "mkdir":
        (root / args[0]).mkdir(parents=True)
    elif kind == "symlink":
        os.symlink(args[0], root / args[1])
    elif kind == "hardlink":
        os.link(root / args[0], root / args[1])
    elif kind == "fifo":
        os.mkfifo(root / args[0])
    elif kind == "h5attr":
        with h5py.File(root / args[0], "a") as f:
            f[args[1]].attrs[args[2]] = args[3]
    elif kind == "provenance":
        with h5py.File(root / args[0], "a") as f:
            data = json.loads(f.attrs["provenance"])
            _set_key(data, args[1], args[2])
            f.attrs["provenance"] = json.dumps(data)
    elif kind == "h5declare":
        with h5py.File(root / args[0], "a") as f:
            old = f[args[1]]
            tail, dtype = old.shape[1:], old.dtype
            del f[args[1]]
            f.create_dataset(args[1], shape=(int(args[2]), *tail), dtype=dtype,
                             chunks=(1024, *tail), maxshape=(None, *tail))
    elif kind == "h5scale":
        with h5py.File(root / args[0], "a") as f:
            value = f[args[1]][()] * float(args[2])
            del f[args[1]]
            f[args[1]] = value
    elif kind == "h5reshape":
        with h5py.File(root / args[0], "a") as f:
            value = f[args[1]][()].reshape(args[2])
            del f[args[1]]
            f[args[1]] = value
    elif kind == "readonly":
        _mount(root / args[0], "ro,size=1m")
        mounts.append(root / args[0])
    elif kind == "full":
        _mount(root / args[0], "size=256k")
        mounts.append(root / args[0])
        _fill(root / args[0])
    else:
        raise AssertionError(f"unknown setup step {kind!r}")




@pytest.fixture
def corpus(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[Path, list[Path]]]:
    root = tmp_path / "corpus"
    shutil.copytree(CORPUS, root, ignore=shutil.ignore_patterns("*.py", "*.toml", "commands"))
    (root / OUT).mkdir()
    monkeypatch.chdir(root)
    mounts: list[Path] = []
    yield root, mounts
    for m in mounts:
        subprocess.run(["umount", "-l", str(m)], capture_output=True)


def _files(root: Path) -> dict[str, bytes]:
    """Every regular file under ``root`` (FIFOs and devices are not read; nor a mount's
    filler)."""
    return {k: v for k, v in snapshot(root).items() if not k.endswith("filler")}


@pytest.mark.parametrize("case", CASES, ids=[c["id"] for c in CASES])
def test_bad_command(case: dict[str, Any], corpus: tuple[Path, list[Path]],
                     capsys: pytest.CaptureFixture[str]) -> None:
    root, mounts = corpus
    for step in case.get("setup", []):
        apply(step, root, mounts)
    before = _files(root)
    with time_limit(HANG_GUARD_S):
        code, out, err = run([str(a) for a in case["argv"]], capsys)
    assert "Traceback" not in err, err
    assert code != 0, f"exit 0; stderr={err!r}"
    assert out == "", out
    assert err == f"error: {case['error']}\n"
    assert list((root / OUT).iterdir()) == [], "something was written"
    for m in mounts:
        assert sorted(p.name for p in m.iterdir()) in ([], ["filler"]), "something was written"
    assert _files(root) == before, "an input changed"
