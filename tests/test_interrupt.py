"""Ctrl-C (SIGINT to the process group, as a terminal sends it), and SIGTERM or SIGHUP to
dsmp alone (``kill PID``, a closed terminal), stop a two-process sweep at once: one ``error:``
line, a non-zero exit, no worker left running, nothing written."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from tests.test_bad_inputs import CORPUS

MODEL = CORPUS / "good" / "model.h5"
STOP_S = 5.0
# two-process runs of each pool kind: a reproduce sweep and evaluate's region study
SWEEPS = [
    ["reproduce", str(MODEL), "--robot", "none", "--starts", "400", "--jobs", "2", "-o",
     "out/sweep"],
    ["evaluate", "--model", str(MODEL), "--starts", "20000", "--jobs", "2", "-o",
     "out/region.json"],
]
SWEEP_IDS = ["reproduce-sweep", "evaluate-region"]


def _running_workers(parent: psutil.Process) -> list[psutil.Process]:
    """``parent``'s descendants that still run (not multiprocessing's resource tracker, not a
    child that has exited and waits to be reaped, not one gone while we looked)."""
    running = []
    for child in parent.children(recursive=True):
        try:
            if child.status() == psutil.STATUS_ZOMBIE:
                continue
            if "resource_tracker" not in " ".join(child.cmdline()):
                running.append(child)
        except (psutil.NoSuchProcess, psutil.ZombieProcess):
            continue
    return running


def _still_running(pids: list[int]) -> list[int]:
    """The pids of ``pids`` that are still alive and not zombies."""
    alive = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                alive.append(pid)
        except (psutil.NoSuchProcess, psutil.ZombieProcess):
            continue
    return alive


def _interrupt_when_working(argv: list[str], cwd: Path, sig: int = signal.SIGINT,
                            group: bool = True) -> tuple[int, str, float, list[int]]:
    """Run ``dsmp argv``, send ``sig`` to its group (or to dsmp alone) once two workers run;
    the exit code, stderr, the seconds it took to stop and the workers' pids."""
    proc = subprocess.Popen([sys.executable, "-m", "dsmp", *argv], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        parent = psutil.Process(proc.pid)
        deadline = time.monotonic() + 120
        workers: list[psutil.Process] = []
        while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
            workers = _running_workers(parent)
            time.sleep(0.2)
        assert proc.poll() is None and len(workers) >= 2, "the sweep never ran two workers"
        time.sleep(1.0)  # into the rollouts
        started = time.monotonic()
        if group:
            os.killpg(proc.pid, sig)
        else:
            os.kill(proc.pid, sig)
        _, err = proc.communicate(timeout=60)
        return proc.returncode, err.decode(), time.monotonic() - started, [w.pid for w in
                                                                             workers]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()


ROLLOUTS = 1500  # links to one rollout file: evaluate's sweep over them lasts ~15 s


@pytest.mark.parametrize("argv", [
    ["reproduce", str(MODEL), "--robot", "none", "--starts", "400", "--jobs", "2", "-o",
     "out/sweep"],
    ["evaluate", *(f"r{i}.h5" for i in range(ROLLOUTS)), "--dataset",
     str(CORPUS / "good" / "dataset.h5"), "--jobs", "2", "-o", "out/metrics.json"],
], ids=["reproduce-sweep", "evaluate-rollouts"])
def test_sigint_stops_a_two_process_sweep(argv: list[str], tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    for i in range(ROLLOUTS):
        (tmp_path / f"r{i}.h5").symlink_to(CORPUS / "good" / "rollout.h5")
    code, err, seconds, workers = _interrupt_when_working(argv, tmp_path)
    assert seconds < STOP_S, f"took {seconds:.1f} s to stop"
    assert code != 0
    assert err.count("\n") == 1 and err.startswith("error: interrupted"), err
    assert "Traceback" not in err
    assert list((tmp_path / "out").iterdir()) == [], "something was written"
    time.sleep(0.5)
    assert not _still_running(workers), "a worker still runs"


@pytest.mark.parametrize(("sig", "words"), [(signal.SIGTERM, "terminated (SIGTERM)"),
                                            (signal.SIGHUP, "hung up (SIGHUP)")])
@pytest.mark.parametrize("argv", SWEEPS, ids=SWEEP_IDS)
def test_sigterm_and_sighup_to_dsmp_alone_stop_its_workers(argv: list[str], sig: int,
                                                          words: str, tmp_path: Path) -> None:
    """The workers get no signal of their own here: dsmp ends them (before, they ran on as
    orphans, and a SIGHUP left the sweep's temporary folder)."""
    (tmp_path / "out").mkdir()
    code, err, seconds, workers = _interrupt_when_working(argv, tmp_path, sig, group=False)
    assert seconds < STOP_S, f"took {seconds:.1f} s to stop"
    assert code == 128 + sig
    assert err.count("\n") == 1 and err.startswith(f"error: {words}"), err
    assert list((tmp_path / "out").iterdir()) == [], "something was written"
    time.sleep(0.5)
    assert not _still_running(workers), "a worker still runs"


def _gone_within(pids: list[int], seconds: float) -> list[int]:
    """The pids of ``pids`` still running (zombies and vanished ones aside) after waiting up
    to ``seconds`` for them to end."""
    deadline = time.monotonic() + seconds
    alive = _still_running(pids)
    while alive and time.monotonic() < deadline:
        time.sleep(0.1)
        alive = _still_running(alive)
    return alive


@pytest.mark.parametrize("argv", SWEEPS, ids=SWEEP_IDS)
def test_workers_end_when_their_parent_is_killed(argv: list[str], tmp_path: Path) -> None:
    """SIGKILL leaves dsmp no handler to run: the workers see their parent die and end within
    seconds (before, they were re-parented to init and stayed, idle, for minutes)."""
    (tmp_path / "out").mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "dsmp", *argv], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    workers: list[int] = []
    try:
        parent = psutil.Process(proc.pid)
        deadline = time.monotonic() + 120
        while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
            workers = [w.pid for w in _running_workers(parent)]
            time.sleep(0.2)
        assert proc.poll() is None and len(workers) >= 2, "the sweep never ran two workers"
        time.sleep(1.0)  # into the jobs
        proc.kill()  # SIGKILL to dsmp alone, not to its group
        proc.wait(timeout=30)
        left = _gone_within(workers, STOP_S)
        assert not left, f"workers {left} outlived their parent"
    finally:
        for pid in _still_running(workers):  # never leave them behind, whatever failed
            with contextlib.suppress(psutil.Error):
                psutil.Process(pid).kill()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


ORPHAN_SCRIPT = """
import os, sys, time
from dsmp.sweep import die_with_parent
parent = os.getpid()
child = os.fork()
if child == 0:
    sys.platform = "other"  # not Linux: the polling thread, not prctl
    die_with_parent(parent)
    time.sleep(60)
    os._exit(0)
print(child, flush=True)
time.sleep(60)
"""


def test_the_portable_fallback_ends_an_orphan_too() -> None:
    """Without prctl (not Linux) a worker polls its parent's pid and ends once it has died."""
    proc = subprocess.Popen([sys.executable, "-c", ORPHAN_SCRIPT], stdout=subprocess.PIPE,
                            text=True, start_new_session=True)
    child = 0
    try:
        assert proc.stdout is not None
        child = int(proc.stdout.readline())
        time.sleep(0.5)
        assert _still_running([child]), "the child did not start"
        proc.kill()
        proc.wait(timeout=30)
        assert not _gone_within([child], STOP_S), "the orphan still runs"
    finally:
        if child and _still_running([child]):
            with contextlib.suppress(psutil.Error):
                psutil.Process(child).kill()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
