"""Hostile names and streams that must succeed safely (the error cases are in
``tests/bad_inputs/commands/names.toml``): a non-UTF-8 title, ``$...$`` in names drawn in a
figure, line breaks in a URDF's joint and link names, NaN in a file's provenance printed as
JSON, and standard input read in bounded chunks under an address-space cap."""

from __future__ import annotations

import json
import os
import re
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

from tests.test_bad_inputs import CORPUS

GOOD = CORPUS / "good"
ROOT = CORPUS.parents[1]


def dsmp(argv: list[str | bytes], cwd: Path, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dsmp", *argv], cwd=cwd, capture_output=True,
                          timeout=300, **kwargs)


def test_a_non_utf8_title_is_shown_replaced(tmp_path: Path) -> None:
    shutil.copyfile(GOOD / "dataset.h5", tmp_path / "dataset.h5")  # a folder dsmp wrote into
    done = dsmp(["report", str(tmp_path), "-o", str(tmp_path / "r.html"), "--title",
                 b"caf\xe9 \xff report"], tmp_path)
    assert done.returncode == 0, done.stderr.decode()
    page = (tmp_path / "r.html").read_bytes().decode("utf-8")
    assert "caf\ufffd \ufffd report" in page


def test_dollar_signs_in_names_are_drawn_as_text(tmp_path: Path) -> None:
    """A rollout named and recorded on a robot path with ``$...$`` (mathtext syntax, and an
    unbalanced one) plots."""
    rollout = tmp_path / "r$\\frac{1$.h5"
    shutil.copyfile(GOOD / "rollout.h5", rollout)
    with h5py.File(rollout, "a") as f:
        f.attrs["robot"] = "/tmp/$x^2$/arm$\\frac{$.urdf"
    second = tmp_path / "s$2$.h5"
    shutil.copyfile(rollout, second)
    done = dsmp(["plot", str(rollout), str(second), "--dataset", str(GOOD / "dataset.h5"),
                 "-o", str(tmp_path / "figures")], tmp_path)
    assert done.returncode == 0, done.stderr.decode()
    names = sorted(p.name for p in (tmp_path / "figures").iterdir())
    assert "paths.png" in names and "sweep_summary.png" in names
    assert "r$\\frac{1$_timeline.png" in names


def test_line_breaks_in_urdf_names_do_not_forge_table_lines(tmp_path: Path) -> None:
    urdf = (GOOD / "arm.urdf").read_text()
    first_joint = re.search(r'joint name="([^"]+)"', urdf)[1]
    last_link = re.findall(r'link name="([^"]+)"', urdf)[-1]
    urdf = urdf.replace(f'joint name="{first_joint}"',
                        f'joint name="{first_joint}&#10;forged revolute 1 2 3"', 1)
    urdf = urdf.replace(f'"{last_link}"', f'"{last_link}&#10;forged&#13;line"')
    (tmp_path / "evil.urdf").write_text(urdf)
    done = dsmp(["robots", "evil.urdf"], tmp_path)
    assert done.returncode == 0, done.stderr.decode()
    lines = done.stdout.decode().splitlines()
    assert not [line for line in lines if line.startswith("forged")], lines
    assert any("\\nforged revolute" in line for line in lines)
    assert len(lines) == 2 + 3 + 3  # header, 3 joints, units, links, ee frame
    listed = json.loads(dsmp(["robots", "evil.urdf", "--format", "json"], tmp_path).stdout)
    assert listed["joints"][0]["name"] == f"{first_joint}\nforged revolute 1 2 3"


def _strict_json(text: str) -> object:
    def refuse(constant: str) -> None:
        raise ValueError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_inspect_json_is_valid_with_nan_in_a_file(tmp_path: Path) -> None:
    model = tmp_path / "model.h5"
    shutil.copyfile(GOOD / "model.h5", model)
    with h5py.File(model, "a") as f:
        provenance = json.loads(f.attrs["provenance"])
        provenance["fit_options"]["reg_covar"] = float("nan")
        provenance["extra"] = [float("inf"), float("-inf")]
        f.attrs["provenance"] = json.dumps(provenance)
    done = dsmp(["inspect", str(model), "--format", "json"], tmp_path)
    assert done.returncode == 0, done.stderr.decode()
    shown = _strict_json(done.stdout.decode())
    assert shown["provenance"]["extra"] == [None, None]


def test_the_json_writer_turns_nan_and_infinities_into_null() -> None:
    import numpy as np

    from dsmp.jsontext import dumps

    assert _strict_json(dumps({"a": float("nan"), "b": [1.0, np.float32("inf")],
                               "c": np.array([np.nan, 2.0])})) == {
        "a": None, "b": [1.0, None], "c": [None, 2.0]}


def _ingest_stdin_capped(tmp_path: Path, cap_gib: float, feed) -> subprocess.CompletedProcess:
    cap = int(cap_gib * 2**30)

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    proc = subprocess.Popen([sys.executable, "-m", "dsmp", "ingest", "-", "-o",
                             str(tmp_path / "dataset.h5")], cwd=tmp_path,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, preexec_fn=limit)
    try:
        feed(proc.stdin)
        proc.stdin.close()
    except BrokenPipeError:
        pass
    proc.stdin = None
    out, err = proc.communicate(timeout=300)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _endless(stream) -> None:
    chunk = b"0.1,0.2,0.3,0.4\n" * 65536
    while True:
        stream.write(chunk)


@pytest.mark.skipif(os.environ.get("DSMP_SKIP_MEMORY_CAPS") == "1", reason="asked to skip")
@pytest.mark.parametrize("cap_gib", [1.0, 3.0])
def test_stdin_is_read_in_bounded_chunks_under_a_memory_cap(tmp_path: Path,
                                                            cap_gib: float) -> None:
    """Under an address-space cap a small CSV on stdin ingests, and a 60 MB line or an endless
    stream is one error line (never a MemoryError traceback)."""
    csv = (ROOT / "sample_data" / "katana_brick" / "demo_1.csv").read_bytes()
    done = _ingest_stdin_capped(tmp_path, cap_gib, lambda s: s.write(csv))
    assert done.returncode == 0, done.stderr.decode()
    (tmp_path / "dataset.h5").unlink()
    for feed in (lambda s: s.write(b"t,x,y,z\n" + b"1" * 60_000_000 + b"\n"), _endless):
        done = _ingest_stdin_capped(tmp_path, cap_gib, feed)
        err = done.stderr.decode()
        assert done.returncode == 1 and err.count("\n") == 1, err
        assert err.startswith("error: <stdin>: ") and "Traceback" not in err
        assert not (tmp_path / "dataset.h5").exists()


def _ingest_file_capped(tmp_path: Path, cap_gib: float, csv: Path) -> subprocess.CompletedProcess:
    cap = int(cap_gib * 2**30)

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    return subprocess.run([sys.executable, "-m", "dsmp", "ingest", str(csv), "-o",
                           str(tmp_path / "dataset.h5")], cwd=tmp_path, capture_output=True,
                          preexec_fn=limit, timeout=300)


@pytest.mark.skipif(os.environ.get("DSMP_SKIP_MEMORY_CAPS") == "1", reason="asked to skip")
def test_a_csv_file_is_capped_as_standard_input_is_and_read_in_bounded_memory(
        tmp_path: Path) -> None:
    """A CSV file has standard input's cap (1 GiB): a sparse 8 GiB file is refused by its size,
    before a byte is read, under a 1 GiB address-space cap; one padded to 600 MiB under the
    cap is read in one buffer (no second copy, no whole-file temporaries) and its padding,
    one line of 600 MiB, is one error line under a 2 GiB cap.  Sparse files: nothing is
    written to disk."""
    from dsmp.formats.demo_csv import MAX_CSV_BYTES
    from dsmp.formats.files import size_text

    huge = tmp_path / "huge.csv"
    shutil.copyfile(GOOD / "demo.csv", huge)
    os.truncate(huge, 8 * 2**30)
    done = _ingest_file_capped(tmp_path, 1.0, huge)
    assert done.returncode == 1, done.stderr.decode()
    assert done.stderr.decode() == (
        f"error: {huge}: is larger than {size_text(MAX_CSV_BYTES)}, the most dsmp reads of one "
        "CSV; split its demonstrations into several files (dsmp ingest reads several)\n")
    padded = tmp_path / "padded.csv"
    shutil.copyfile(GOOD / "demo.csv", padded)
    os.truncate(padded, 600 * 2**20)
    done = _ingest_file_capped(tmp_path, 2.0, padded)
    err = done.stderr.decode()
    assert done.returncode == 1 and err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"error: {padded}: line 32: ") and "MiB long, more than any" in err
    assert not (tmp_path / "dataset.h5").exists()


def test_control_characters_in_file_names_are_escaped_in_tables(tmp_path: Path) -> None:
    """A rollout whose name holds an escape sequence and a line break: the evaluate and
    inspect tables show it escaped, one line per row."""
    name = "a\x1b[31m\nforged.h5"
    shutil.copyfile(GOOD / "rollout.h5", tmp_path / name)
    for argv in (["evaluate", name], ["inspect", name]):
        done = dsmp(argv, tmp_path)
        assert done.returncode == 0, done.stderr.decode()
        text = done.stdout.decode()
        assert "\x1b" not in text and "\nforged" not in text, text
        assert "a\\x1b[31m\\nforged.h5" in text


def _one_error_line(done: subprocess.CompletedProcess) -> str:
    err = done.stderr.decode()
    assert done.returncode != 0 and err.count("\n") == 1 and err.startswith("error: "), err
    assert "Traceback" not in err
    return err


def test_a_name_of_megabytes_makes_a_short_error_line(tmp_path: Path) -> None:
    """A CSV header of one 3 MB column name: the line names it, cut in the middle (before,
    the whole name was printed)."""
    (tmp_path / "wide.csv").write_text("t,x,y," + "z" * 3_000_000 + "\n0,0,0,0\n")
    err = _one_error_line(dsmp(["ingest", "wide.csv", "-o", "d.h5"], tmp_path))
    assert len(err) < 2_500 and "characters)..." in err, err[:300]
    assert not (tmp_path / "d.h5").exists()


@pytest.mark.parametrize("argv", [
    ["inspect", "PATH/model.h5"],
    ["reproduce", str(GOOD / "model.h5"), "--robot", "none", "--scenario", "PATH/s.toml",
     "-o", "r.h5"],
    ["reproduce", str(GOOD / "model.h5"), "--robot", "PATH/arm.urdf", "--ee-frame", "tool",
     "-o", "r.h5"],
    ["report", "PATH/task", "-o", "r.html"],
], ids=["inspect", "scenario", "urdf", "report"])
def test_an_input_path_over_path_max_is_one_line(argv: list[str], tmp_path: Path) -> None:
    """A path longer than the kernel takes (4096 bytes): one line, not pathlib's OSError."""
    long = "a/" * 2100
    _one_error_line(dsmp([a.replace("PATH/", long) for a in argv], tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_standard_output_full_or_closed_is_one_line(tmp_path: Path) -> None:
    """``> /dev/full`` and a closed standard output: one line saying so (before: a traceback,
    and with it closed, the table silently lost and exit 0)."""
    model = str(GOOD / "model.h5")
    with open("/dev/full", "wb") as full:
        done = subprocess.run([sys.executable, "-m", "dsmp", "inspect", model], cwd=tmp_path,
                              stdout=full, stderr=subprocess.PIPE, timeout=300)
    assert "No space left" in _one_error_line(done)
    done = subprocess.run([sys.executable, "-m", "dsmp", "inspect", model], cwd=tmp_path,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=300,
                          preexec_fn=lambda: os.close(1))
    assert "standard output" in _one_error_line(done)
