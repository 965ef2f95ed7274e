"""Sweeps: many independent jobs on local processes (``--jobs N``) or a Dask cluster
(``--dask ADDRESS``), results back in job order.

Every job is deterministic given its inputs, so a sweep's results do not depend on the number
of workers or where they run.  Jobs and results travel by pickle: a job carries what it needs
(the policy itself, robot names or URDF paths the workers can read), and results come back to
the caller, which writes the files, so workers need no shared file system.  A progress bar is
drawn on a terminal only.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from dsmp.errors import DsmpError

J = TypeVar("J")
R = TypeVar("R")
DASK_TIMEOUT = "5s"  # to connect to the scheduler


def check_dask_address(address: str) -> str:
    """``address`` if it is a scheduler address ``[tcp://]HOST:PORT`` (``tls://``,
    ``ws://``... too) with a port in 1-65535; one error line otherwise, before any work."""
    from distributed.comm.addressing import parse_address, parse_host_port

    hint = "give the scheduler's address, e.g. tcp://127.0.0.1:8786"
    try:
        scheme, location = parse_address(address, strict=False)
        if scheme == "inproc":
            return address
        _, port = parse_host_port(location)
    except (ValueError, TypeError) as exc:
        raise DsmpError(f"--dask: '{address}' is not a scheduler address ({exc}); {hint}") \
            from None
    if not 0 < int(port) < 65536:
        raise DsmpError(f"--dask: port {port} of '{address}' is not in 1-65535; {hint}")
    return address


def default_jobs() -> int:
    """All cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def run_jobs(fn: Callable[[J], R], jobs: Sequence[J], n_jobs: int | None = None,
             dask_address: str | None = None, progress: bool | None = None,
             label: str = "jobs") -> list[R]:
    """``[fn(job) for job in jobs]``, in parallel; ``fn`` must be a module-level function."""
    from tqdm import tqdm

    show = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(total=len(jobs), desc=label, disable=not show, file=sys.stderr, leave=False)
    try:
        if dask_address:
            return _on_dask(fn, jobs, dask_address, bar)
        workers = default_jobs() if n_jobs is None else n_jobs
        if workers < 1:
            raise DsmpError(f"--jobs must be at least 1, got {workers}")
        if workers == 1 or len(jobs) <= 1:
            results = []
            for job in jobs:
                results.append(fn(job))
                bar.update()
            return results
        return _on_processes(fn, jobs, min(workers, len(jobs)), bar)
    finally:
        bar.close()


PR_SET_PDEATHSIG = 1  # prctl(2): the signal a process gets when its parent thread ends
ORPHAN_POLL_S = 0.25  # without prctl: how often a worker checks that its parent lives


def die_with_parent(parent: int) -> None:
    """In a worker process: end it when the process ``parent`` dies, even by SIGKILL (no
    handler of the parent runs then).  On Linux the kernel sends SIGKILL
    (``PR_SET_PDEATHSIG``); elsewhere a daemon thread polls the parent's pid.  Pass it (or
    :func:`worker_init`) as a process pool's initializer, with ``os.getpid()`` of the
    parent."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
                if os.getppid() != parent:  # it died before the call
                    os._exit(1)
                return
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(ORPHAN_POLL_S)
        os._exit(1)

    if os.getppid() != parent:
        os._exit(1)
    threading.Thread(target=watch, name="dsmp-orphan-watch", daemon=True).start()


def worker_init(parent: int) -> None:
    """A pool worker's start: it dies with its parent (:func:`die_with_parent`), and Ctrl-C is
    the parent's to handle (it stops the workers, with SIGTERM: which ends a worker at once,
    not through the parent's handler)."""
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


_running: list[ProcessPoolExecutor] = []  # the pools of this process, for stop_workers


def stop_workers() -> None:
    """End the worker processes of every running sweep (Ctrl-C)."""
    for pool in list(_running):
        _terminate(pool)


def _terminate(pool: ProcessPoolExecutor) -> None:
    # the executor cannot stop running jobs: end its processes (it then marks the queued jobs
    # failed, and its shutdown returns at once)
    for process in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(Exception):
            process.terminate()


def _on_processes(fn: Callable[[J], R], jobs: Sequence[J], workers: int, bar: Any) -> list[R]:
    """The jobs on ``workers`` local processes.  When the caller is interrupted (Ctrl-C) or a
    job fails, the workers are stopped at once, not after the jobs still queued."""
    pool = ProcessPoolExecutor(max_workers=workers, initializer=worker_init,
                               initargs=(os.getpid(),))
    _running.append(pool)
    try:
        futures = [pool.submit(fn, job) for job in jobs]  # (map would cancel them on exit)
        results = []
        for future in futures:
            results.append(future.result())
            bar.update()
    except BaseException:
        _terminate(pool)
        pool.shutdown(wait=True)
        raise
    finally:
        _running.remove(pool)
    pool.shutdown(wait=True)
    return results


def _on_dask(fn: Callable[[J], R], jobs: Sequence[J], address: str, bar: Any) -> list[R]:
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover - a dependency of dsmp
        raise DsmpError("--dask needs the 'distributed' package (pip install distributed)") \
            from None
    try:
        client = Client(check_dask_address(address), timeout=DASK_TIMEOUT)
    except (OSError, TimeoutError, ValueError) as exc:
        raise DsmpError(f"cannot reach the Dask scheduler at '{address}' ({exc}); start one "
                        "(dask scheduler) or check the address") from None
    with client:
        futures = client.map(fn, list(jobs), pure=False)
        for _ in as_completed(futures):
            bar.update()
        return client.gather(futures)
