"""Shared fixtures: the sample tasks ingested and fitted once per test session."""

from __future__ import annotations

import contextlib
import math
import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dsmp.cli import main

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_data"
TASKS = {
    "katana_brick": (sorted((SAMPLE / "katana_brick").glob("*.csv")), ["--length-unit", "m"],
                     ["--orientation", "rotvec"]),
    "hoap3_grasp": ([SAMPLE / "hoap3_grasp" / "demos.csv"], ["--length-unit", "mm"],
                    ["--orientation", "rotvec"]),
}


def paper_model(dataset: Path, out: Path) -> Path:
    """The paper's model, as dsmp fitted it before the fidelity work: K by BIC, the repaired
    GMR with alpha = 3 / duration and V_near = 1 % of the starts' V, every sample, no
    background, the orientation DS independent of the position."""
    from dsmp.formats.dataset import read_dataset
    from dsmp.formats.model import write_model
    from dsmp.learn.fit import FitOptions, fit_policy

    data = read_dataset(dataset)
    duration = float(np.median([d.t[-1] for d in data.demos]))
    options = FitOptions(stability="global", lyapunov="quadratic", seed=1,
                         decay_rate=3.0 / duration, near_fraction=0.01)
    write_model(out, fit_policy(data, options))
    return out


def run_cli(argv: list[str]) -> int:
    """Run ``dsmp`` in-process; return its exit code (0 when it returns normally)."""
    try:
        main([str(a) for a in argv])
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def run_captured(argv: list[Any], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run ``dsmp`` in-process (only ``SystemExit`` may leave it): exit code, stdout, stderr."""
    capsys.readouterr()
    try:
        main([str(a) for a in argv])
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@contextlib.contextmanager
def time_limit(seconds: int, what: str = "the command") -> Iterator[None]:
    """Fail (instead of hanging the suite) when the block runs longer than ``seconds``."""
    def stop(_signum: int, _frame: object) -> None:
        raise TimeoutError(f"{what} did not finish within {seconds} s (a hang)")

    previous = signal.signal(signal.SIGALRM, stop)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture(scope="session")
def sample_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Path]]:
    """``{task: {"dataset": path, "model": path}}`` for both sample tasks (seed 1)."""
    out: dict[str, dict[str, Path]] = {}
    base = tmp_path_factory.mktemp("sample")
    for task, (csvs, ingest_opts, fit_opts) in TASKS.items():
        dataset = base / f"{task}-dataset.h5"
        model = base / f"{task}-model.h5"
        assert run_cli(["ingest", *csvs, *ingest_opts, "-o", dataset]) == 0
        assert run_cli(["fit", dataset, *fit_opts, "--seed", "1", "-o", model]) == 0
        out[task] = {"dataset": dataset, "model": model,
                     "paper_model": paper_model(dataset, base / f"{task}-paper-model.h5")}
    return out


@pytest.fixture(scope="session")
def katana_position_model(sample_files: dict[str, dict[str, Path]],
                          tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The KATANA sample task's default fit with the orientation on position
    (``--orientation-coupling position``, the previous default): the model the stalling
    start of ``test_recovery`` was found with (the path, hence the stall, depends on it)."""
    out = tmp_path_factory.mktemp("position-model") / "katana_brick-position-model.h5"
    assert run_cli(["fit", sample_files["katana_brick"]["dataset"], "--orientation", "rotvec",
                    "--orientation-coupling", "position", "--seed", "1", "-o", out]) == 0
    return out


def random_mixture(rng: np.random.Generator, k: int, dim: int) -> tuple[np.ndarray, ...]:
    """Random priors, means and well-conditioned SPD covariances."""
    priors = rng.uniform(0.2, 1.0, k)
    priors /= priors.sum()
    means = rng.normal(0.0, 1.0, (k, dim))
    covs = np.empty((k, dim, dim))
    for i in range(k):
        a = rng.normal(0.0, 1.0, (dim, dim))
        covs[i] = a @ a.T / dim + 0.1 * np.eye(dim)
    return priors, means, covs


def valid_demo_rows(n: int = 30, dt: float = 0.05, orientation: str = "quaternion",
                    t0: float = 0.0) -> list[list[str]]:
    """Rows (as text) of a smooth 3-D reach that keeps moving (nothing trimmed) and turns to
    the identity: ``t,x,y,z`` then ``qw,qx,qy,qz`` or ``sx,sy,sz,phi`` (``orientation``)."""
    rows = []
    for i in range(n):
        s = i / (n - 1)
        pos = (0.30 - 0.20 * s, 0.10 * math.sin(math.pi * s), 0.05 + 0.10 * (1 - s))
        angle = 0.8 * (1 - s)
        axis = (0.0, 0.6, 0.8)
        if orientation == "axis-angle":
            ori: tuple[float, ...] = (*axis, angle)
        else:
            ori = (math.cos(angle / 2), *(a * math.sin(angle / 2) for a in axis))
        rows.append([f"{t0 + i * dt:.4f}", *(f"{v:.6f}" for v in (*pos, *ori))])
    return rows
