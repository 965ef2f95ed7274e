"""No half-written output, whatever happens: existing outputs, SIGKILL mid-run and mid-write.

Policy (README, "Guarantees"): every output is written to a temporary beside it
(``.NAME.PID.RANDOM.tmp``) and renamed over it once complete; an existing output is an error
unless ``--force`` is given, and then the old file stays until the new one is complete.  A
temporary left by a killed process is removed by the next write of the same output.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import pytest
from conftest import SAMPLE, run_captured

from dsmp.cli import main

HINT = "pass --force to replace it (the old one stays until the new one is complete)"


def run(argv: list[str | Path], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code, _, err = run_captured(argv, capsys)
    return code, err


def temporaries(folder: Path) -> list[Path]:
    return sorted(folder.glob(".*.tmp"))


@pytest.fixture(scope="module")
def task(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The KATANA sample task ingested, fitted and reproduced once (short)."""
    root = tmp_path_factory.mktemp("crash")
    files = {"dataset": root / "dataset.h5", "model": root / "model.h5",
             "rollout": root / "rollout.h5"}
    csvs = sorted((SAMPLE / "katana_brick").glob("*.csv"))
    for argv in (["ingest", *csvs, "-o", files["dataset"]],
                 ["fit", files["dataset"], "-o", files["model"], "--seed", "1"],
                 ["reproduce", files["model"], "--robot", "none", "--duration", "0.5",
                  "-o", files["rollout"]]):
        main([str(a) for a in argv])
    return files


def writers(task: dict[str, Path], out: Path) -> dict[str, tuple[list[str | Path], Path]]:
    """Each command that writes, with the output it writes."""
    csvs = sorted((SAMPLE / "katana_brick").glob("*.csv"))
    return {
        "ingest": (["ingest", *csvs, "-o", out / "dataset.h5"], out / "dataset.h5"),
        "fit": (["fit", task["dataset"], "--components", "2", "-o", out / "model.h5"],
                out / "model.h5"),
        "reproduce": (["reproduce", task["model"], "--robot", "none", "--duration", "0.2",
                       "-o", out / "rollout.h5"], out / "rollout.h5"),
        "reproduce-starts": (["reproduce", task["model"], "--robot", "none", "--duration", "0.2",
                              "--starts", "2", "--jobs", "1", "-o", out / "sweep"],
                             out / "sweep"),
        "evaluate": (["evaluate", task["rollout"], "-o", out / "metrics.json"],
                     out / "metrics.json"),
        "plot": (["plot", task["rollout"], "-o", out / "figures"],
                 out / "figures" / "rollout_timeline.png"),
        "report": (["report", task["rollout"].parent, "-o", out / "report.html"],
                   out / "report.html"),
    }


def content(path: Path) -> dict[str, bytes]:
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    return {str(p): p.read_bytes() for p in files if p.is_file()}


@pytest.mark.parametrize("command", ["ingest", "fit", "reproduce", "reproduce-starts",
                                     "evaluate", "plot", "report"])
def test_existing_output_needs_force(command: str, task: dict[str, Path], tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    argv, output = writers(task, tmp_path)[command]
    code, err = run(argv, capsys)
    assert code == 0, err
    before = content(output)
    assert before
    # again without --force: one error line naming the output, nothing touched
    code, err = run(argv, capsys)
    assert code == 1
    assert err == f"error: {output}: exists; {HINT}\n"
    assert content(output) == before
    assert temporaries(output.parent) == []
    # with --force: replaced (a new file, complete), no temporary left
    inode = output.stat().st_ino
    code, err = run([*argv, "--force"], capsys)
    assert code == 0, err
    assert output.exists()
    assert output.stat().st_ino != inode, "not replaced"
    assert temporaries(output.parent) == []


def dsmp_process(argv: list[str | Path]) -> subprocess.Popen[bytes]:
    """``dsmp`` in its own process group (so a kill reaches its worker processes too)."""
    return subprocess.Popen([sys.executable, "-m", "dsmp", *map(str, argv)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)


def kill_group(proc: subprocess.Popen[bytes]) -> None:
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


def finish(proc: subprocess.Popen[bytes]) -> None:
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err.decode()


@pytest.mark.parametrize("command", ["fit", "reproduce-starts"])
def test_sigkill_mid_run_leaves_nothing(command: str, task: dict[str, Path], tmp_path: Path
                                        ) -> None:
    """Killed at several moments of a run: never a partial output; the re-run succeeds."""
    argv, output = writers(task, tmp_path)[command]
    if command == "fit":
        argv = ["fit", task["dataset"], "--select", "bic", "--seed", "1", "-o", output]  # seconds
    else:
        argv = [*argv[:-2], "--jobs", "2", "-o", output]
        argv[argv.index("--starts") + 1] = "8"
        argv[argv.index("--duration") + 1] = "2"
    start = time.monotonic()
    finish(dsmp_process(argv))
    full = time.monotonic() - start  # the whole run, measured here
    complete = content(output)
    for p in sorted(output.rglob("*"), reverse=True) if output.is_dir() else []:
        p.unlink() if p.is_file() else p.rmdir()
    output.rmdir() if output.is_dir() else output.unlink()
    for fraction in (0.2, 0.5, 0.8, 0.95):
        proc = dsmp_process(argv)
        time.sleep(full * fraction)
        kill_group(proc)
        if output.exists():  # it finished before the kill: then it must be complete
            assert content(output).keys() == complete.keys()
            break
        assert not output.exists()
    finish(dsmp_process([*argv, "--force"]))
    assert content(output).keys() == complete.keys()
    assert temporaries(output.parent) == [], "a killed run's temporary was not cleaned"


WRITER = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    import h5py, numpy as np
    from dsmp.formats.files import atomic_output
    with atomic_output(sys.argv[1]) as tmp, h5py.File(tmp, "w") as f:
        f["a"] = np.zeros(1000)
        f.flush()
        print("writing", flush=True)
        time.sleep(600)
""")


def test_sigkill_mid_write_keeps_the_old_file(tmp_path: Path) -> None:
    """Killed while the new file is half written: the old one is intact, the next write cleans."""
    target = tmp_path / "model.h5"
    with h5py.File(target, "w") as f:
        f["old"] = [1.0, 2.0]
    old = target.read_bytes()
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(target)], stdout=subprocess.PIPE,
                            start_new_session=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == b"writing"
    left = temporaries(tmp_path)
    assert len(left) == 1 and left[0].name.startswith(f".model.h5.{proc.pid}.")
    kill_group(proc)
    assert target.read_bytes() == old
    assert temporaries(tmp_path) == left  # the dead writer's temporary is still there
    from dsmp.formats.files import atomic_output

    with atomic_output(target) as tmp:
        tmp.write_bytes(b"new")
    assert target.read_bytes() == b"new"
    assert temporaries(tmp_path) == []


def test_a_live_writers_temporary_is_left_alone(tmp_path: Path) -> None:
    target = tmp_path / "out.json"
    mine = tmp_path / f".out.json.{os.getpid()}.abc123.tmp"
    mine.write_text("in progress")
    from dsmp.formats.files import atomic_output

    with atomic_output(target) as tmp:
        tmp.write_text("{}")
    assert mine.exists()


def test_a_concurrent_writer_is_never_overwritten(tmp_path: Path) -> None:
    """Without --force the final move is exclusive: an output another process created while
    this one worked is an error, and that other file stays as it was."""
    from dsmp.errors import DsmpError
    from dsmp.formats.files import atomic_output

    out = tmp_path / "model.h5"
    with pytest.raises(DsmpError, match="another process wrote it"):
        with atomic_output(out, replace=False) as tmp:
            tmp.write_bytes(b"mine")
            out.write_bytes(b"theirs")  # the other process finishes first
    assert out.read_bytes() == b"theirs"
    assert temporaries(tmp_path) == []


def test_two_fits_racing_for_one_output(task: dict[str, Path], tmp_path: Path) -> None:
    """Two ``fit -o same.h5`` at once: exactly one succeeds; the other gives one error line
    (at its start or at its final move, whichever it reaches first) and leaves no temporary."""
    out = tmp_path / "same.h5"
    argv = ["fit", task["dataset"], "-o", out, "--components", "2", "--seed", "1"]
    procs = [dsmp_process(argv) for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read().decode() if p.stderr else "")
               for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes[0] == 0 and codes[1] != 0, results
    err = next(e for code, e in results if code != 0)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "exists" in lines[0], err
    with h5py.File(out, "r") as f:
        assert f.attrs["format"] in ("dsmp-model", b"dsmp-model")
    assert temporaries(tmp_path) == []


def test_a_rollout_with_nan_is_never_written(tmp_path: Path) -> None:
    """The last guard of "no silent NaN": write_rollout refuses non-finite arrays, naming the
    array and the time, and writes nothing."""
    import numpy as np

    from dsmp.errors import DsmpError
    from dsmp.formats.rollout import write_rollout

    q = np.zeros((4, 2))
    q[2, 1] = np.nan
    arrays = {"time": np.arange(4) * 0.5, "q": q}
    out = tmp_path / "rollout.h5"
    with pytest.raises(DsmpError, match=r"non-finite values in 'q' from t = 1\.000 s"):
        write_rollout(out, arrays, {}, {})
    assert list(tmp_path.iterdir()) == []
