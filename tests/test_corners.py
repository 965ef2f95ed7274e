"""Numerical corner cases: each works (with a meaningful result) or fails with the CLI's contract.

The contract (as in ``test_cli_errors.py``): :func:`dsmp.cli.main` returns normally, or raises
``SystemExit`` (non-zero) after exactly one stderr line beginning ``error:``, and leaves no
output file; any other exception escaping ``main`` is a bug.  On top of that, no corner may put a
NaN or an infinity anywhere: dataset, model and rollout arrays and attributes, printed lines.

"Works" is checked for meaning, not just for an exit code of 0: a fitted DS brings the
demonstrations' start to the attractor, a rollout on the ideal end effector (``--robot none``)
or on an arm converges, a stored orientation state has no jump.

Corners: rank-deficient data (exact straight lines, a fixed rotation axis, a constant
orientation or position, identical demonstrations), a single demonstration, km- and um-scale
positions (with ``--length-unit``), ms- and ks-long demonstrations (with ``--time-unit``), a
target reached at the start, orientations near half a turn and quaternion sign flips, robots
started at a singularity or exactly on their joint limits.  Every CSV is built in ``tmp_path``.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from conftest import time_limit
from test_cli_errors import assert_user_error

from dsmp.cli import main
from dsmp.formats.dataset import read_dataset
from dsmp.formats.model import read_model
from dsmp.formats.rollout import read_rollout
from dsmp.policy import DynamicalSystem
from dsmp.robots import ee_pose_and_jacobian, load_robot
from dsmp.sim.kinematics import ArmKinematics

# --------------------------------------------------------------------------------------------
# building demonstrations
# --------------------------------------------------------------------------------------------

HEADER = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"]
TARGET = np.array([0.4, 0.1, 0.3])  # world frame of the CSVs (reproduce gets --target-pose)
N = 60
DURATION = 2.0
UR5_TARGET_Q = np.array([0.0, -1.2, 1.5, -1.9, -1.57, 0.0])  # a comfortable UR5 posture


def ease(n: int = N) -> np.ndarray:
    """Phase 0 -> 1 with zero speed at both ends."""
    return 0.5 - 0.5 * np.cos(np.pi * np.linspace(0.0, 1.0, n))


def times(n: int = N, duration: float = DURATION) -> np.ndarray:
    return np.linspace(0.0, duration, n)


def quat_of_rotvec(r: np.ndarray) -> np.ndarray:
    """``[cos(a/2), sin(a/2) r/a]`` row by row (independent of dsmp.rotations)."""
    r = np.atleast_2d(np.asarray(r, float))
    a = np.linalg.norm(r, axis=1)
    axis = np.where(a[:, None] > 0, r / np.where(a > 0, a, 1.0)[:, None], [0.0, 0.0, 1.0])
    return np.column_stack([np.cos(a / 2), np.sin(a / 2)[:, None] * axis])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(np.atleast_2d(a), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.atleast_2d(b), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def axis_rotation(angles: np.ndarray, axis: tuple[float, float, float]) -> np.ndarray:
    """Quaternions of rotations by ``angles`` about one fixed ``axis``."""
    u = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.column_stack([np.cos(angles / 2), np.sin(angles / 2)[:, None] * u])


def curved_rotation(k: int, s: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """A relative orientation whose axis turns along the demonstration (full-rank data)."""
    r0 = scale * np.array([0.3 + 0.1 * k, -0.4, 0.5 - 0.1 * k])
    bend = scale * np.array([0.15, 0.1 * (k - 1), -0.1])
    return quat_of_rotvec((1 - s)[:, None] * r0 + np.sin(np.pi * s)[:, None] * bend)


def curved_path(k: int, s: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """A curved approach to the origin, different for each ``k``."""
    start = np.array([0.2, 0.05 * (k - 1), 0.1 + 0.03 * k])
    bend = np.column_stack([0.02 * k * np.sin(np.pi * s), 0.04 * (1 + k) * np.sin(np.pi * s),
                            0.02 * np.sin(2 * np.pi * s)])
    return scale * ((1 - s)[:, None] * start + bend)


def write_demo(path: Path, t: np.ndarray, position: np.ndarray, quat: np.ndarray,
               header: list[str] | None = None, extra: np.ndarray | None = None) -> Path:
    rows = np.column_stack([t, position, quat] + ([] if extra is None else [extra]))
    lines = [",".join(header or HEADER)] + [",".join(repr(float(v)) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def pose_text(position: np.ndarray, quat: np.ndarray) -> str:
    return ",".join(repr(float(v)) for v in (*position, *quat))


def robot_pose(robot: str, q: np.ndarray) -> str:
    p, quat, _ = ee_pose_and_jacobian(load_robot(robot), np.asarray(q, float))
    return pose_text(p, quat)


# --------------------------------------------------------------------------------------------
# running the CLI: works, or the error contract
# --------------------------------------------------------------------------------------------

NON_FINITE = re.compile(r"\b(nan|inf|infinity)\b", re.IGNORECASE)


def run_ok(argv: list[Any], capsys: pytest.CaptureFixture[str]) -> tuple[str, str]:
    """A command that must succeed; returns (stdout, stderr), which must hold no NaN/inf."""
    capsys.readouterr()
    try:
        main([str(a) for a in argv])
    except SystemExit as exc:
        err = capsys.readouterr().err
        pytest.fail(f"dsmp {' '.join(map(str, argv[:1]))} failed (exit {exc.code}): {err}")
    captured = capsys.readouterr()
    for stream in (captured.out, captured.err):
        assert not NON_FINITE.search(stream), f"non-finite value printed: {stream!r}"
    return captured.out, captured.err


def run_either(argv: list[Any], capsys: pytest.CaptureFixture[str], output: Path | None,
               expect: tuple[str, ...] = ()) -> str | None:
    """Works (returns None) or fails with the contract (returns the error line)."""
    capsys.readouterr()
    try:
        main([str(a) for a in argv])
    except SystemExit as exc:
        captured = capsys.readouterr()
        code = exc.code if isinstance(exc.code, int) else (1 if exc.code else 0)
        return assert_user_error(code, captured.out, captured.err, output, expect)
    captured = capsys.readouterr()
    for stream in (captured.out, captured.err):
        assert not NON_FINITE.search(stream), f"non-finite value printed: {stream!r}"
    return None


def run_fails(argv: list[Any], capsys: pytest.CaptureFixture[str], output: Path | None,
              expect: tuple[str, ...]) -> str:
    line = run_either(argv, capsys, output, expect)
    assert line is not None, f"dsmp {argv[0]} succeeded; expected an error with {expect}"
    return line


def _finite_json(text: str, where: str) -> None:
    """A JSON text (Python's json writes NaN and Infinity as bare words) holds neither."""
    try:
        json.loads(text)
    except ValueError:
        return  # not JSON: a plain string attribute
    assert not re.search(r"\bNaN\b|\bInfinity\b", text), f"{where} holds NaN/inf: {text[:200]}"


def assert_h5_finite(path: Path) -> None:
    """Every float dataset and numeric attribute finite; no NaN in JSON attributes."""
    problems: list[str] = []

    def check_attrs(name: str, obj: h5py.HLObject) -> None:
        for key, value in obj.attrs.items():
            if isinstance(value, bytes):
                value = value.decode()
            if isinstance(value, str):
                _finite_json(value, f"{path.name}:{name}@{key}")
            elif np.asarray(value).dtype.kind in "fc" and not np.all(np.isfinite(value)):
                problems.append(f"{name}@{key} = {value}")

    def visit(name: str, obj: h5py.HLObject) -> None:
        check_attrs(name, obj)
        if isinstance(obj, h5py.Dataset) and obj.dtype.kind in "fc":
            data = obj[()]
            if not np.all(np.isfinite(data)):
                problems.append(f"{name}: {np.size(data) - np.isfinite(data).sum()} non-finite")

    with h5py.File(path, "r") as f:
        check_attrs("/", f)
        f.visititems(visit)
    assert not problems, f"{path.name}: {problems}"


def ds_start_distance(ds: DynamicalSystem, start: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(start, float) - ds.attractor))


def rollout_ds(ds: DynamicalSystem, start: np.ndarray, durations: float = 5.0) -> np.ndarray:
    """The DS integrated from ``start`` for ``durations`` x its demonstration duration, with a
    step of 1/500 of the demonstration (or its sample period, if shorter)."""
    duration = float(ds.info["demo_duration"])
    dt = min(float(ds.info["demo_dt"]), duration / 500.0)
    steps = math.ceil(durations * duration / dt)
    path = ds.integrate(np.asarray(start, float), dt, steps)
    assert np.all(np.isfinite(path)), f"{ds.name} DS rollout is not finite"
    return path


def assert_ds_converges(ds: DynamicalSystem, start: np.ndarray, rel: float = 1e-2,
                        durations: float = 5.0) -> None:
    """From ``start`` the DS ends within ``rel`` x the start distance of the attractor."""
    d0 = ds_start_distance(ds, start)
    path = rollout_ds(ds, start, durations)
    end = float(np.linalg.norm(path[-1] - ds.attractor))
    assert end <= rel * d0 + 1e-12, (
        f"{ds.name} DS does not converge: from {d0:.4g} to {end:.4g} in {durations:g} "
        f"demonstration durations")


def assert_gmr_finite(ds: DynamicalSystem, rng: np.random.Generator) -> None:
    """Velocity and covariance finite on and far off the demonstrated states."""
    box = ds.bounding_box
    centre = box.mean(axis=0)
    extent = np.maximum(box[1] - box[0], 1e-3 * max(float(np.abs(box).max()), 1e-9))
    for factor in (1.0, 10.0, 1e4):
        x = centre + factor * extent * rng.uniform(-1, 1, (50, ds.dim))
        assert np.all(np.isfinite(ds.velocity_batch(x))), (ds.name, factor)
        for state in x[:5]:
            v, cov = ds.velocity_and_covariance(state)
            assert np.all(np.isfinite(v)) and np.all(np.isfinite(cov)), (ds.name, factor)


def rollout_result(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    assert_h5_finite(path)
    arrays, attrs = read_rollout(path)
    for name, value in arrays.items():
        assert np.all(np.isfinite(value)), f"rollout array {name} is not finite"
    _finite_json(json.dumps(attrs["summary"]), "rollout summary")
    return arrays, attrs["summary"]




@dataclass
class Built:
    csvs: list[Path]
    dataset: Path
    model: Path


def cached(build: Callable[[str, pytest.CaptureFixture[str]], Built]
           ) -> Callable[[str, pytest.CaptureFixture[str]], Built]:
    """``build`` once per name; a failure is kept and raised again for every test using it."""
    done: dict[str, Built | BaseException] = {}

    def get(name: str, capsys: pytest.CaptureFixture[str]) -> Built:
        if name not in done:
            try:
                done[name] = build(name, capsys)
            except BaseException as exc:
                done[name] = exc
                raise
        result = done[name]
        if isinstance(result, BaseException):
            raise result
        return result

    return get


def ingest_fit(root: Path, name: str, demos: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
               capsys: pytest.CaptureFixture[str], ingest_opts: tuple[str, ...] = (),
               fit_opts: tuple[str, ...] = ("--components", "2")) -> Built:
    """Write the demonstrations ``(t, world position, world quaternion)``, ingest and fit."""
    root.mkdir(parents=True, exist_ok=True)
    csvs = [write_demo(root / f"{name}_{i}.csv", *d) for i, d in enumerate(demos)]
    dataset, model = root / f"{name}-dataset.h5", root / f"{name}-model.h5"
    run_ok(["ingest", *csvs, *ingest_opts, "-o", dataset], capsys)
    assert_h5_finite(dataset)
    run_ok(["fit", dataset, *fit_opts, "-o", model], capsys)
    assert_h5_finite(model)
    return Built(csvs, dataset, model)


def check_model(model: Path, rng: np.random.Generator) -> None:
    """Every DS of the model is finite everywhere and brings the mean start to the attractor."""
    policy = read_model(model)
    for ds in policy.systems:
        assert_gmr_finite(ds, rng)
        start = np.asarray(ds.info["demo_start"], float)
        if ds_start_distance(ds, start) < 1e-9:  # the demonstrations start at the attractor
            start = ds.attractor + 0.05
        assert_ds_converges(ds, start)


# --------------------------------------------------------------------------------------------
# 1. rank-deficient data: straight lines, a fixed axis, constant orientation or position
# --------------------------------------------------------------------------------------------

LINE_A = np.array([0.2, 0.05, 0.1])
LINE_B = np.array([0.12, -0.1, 0.15])
WORLD_Q = quat_of_rotvec(np.array([0.2, 2.5, -0.4]))[0]  # a non-trivial world orientation


def rank_deficient_demos(variant: str) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Three demonstrations: two along one line (different lengths), one along another."""
    s, t = ease(), times()
    demos = []
    for k, (line, length) in enumerate(((LINE_A, 1.0), (LINE_A, 0.6), (LINE_B, 1.0))):
        position = TARGET + (1 - s)[:, None] * (length * line)
        rel_q = curved_rotation(k, s)
        if variant == "fixed_axis_rotation":
            rel_q = axis_rotation((0.5 + 0.1 * k) * (1 - s), (0.0, 0.0, 1.0))
        elif variant.startswith("constant_orientation"):
            rel_q = np.tile([1.0, 0.0, 0.0, 0.0], (N, 1))
        elif variant == "constant_position":
            position = np.tile(TARGET, (N, 1))
        elif variant == "identical":
            position = TARGET + (1 - s)[:, None] * LINE_A
            rel_q = curved_rotation(0, s)
        world_q = np.tile(WORLD_Q, (N, 1))
        if variant == "constant_orientation_identity":  # relative rotation exactly zero
            world_q = np.tile([1.0, 0.0, 0.0, 0.0], (N, 1))
        demos.append((t, position, quat_mul(world_q, rel_q)))
    return demos


RANK_VARIANTS = ["lines", "fixed_axis_rotation", "constant_orientation",
                 "constant_orientation_identity", "constant_position", "identical"]


@pytest.fixture(scope="module")
def rank_models(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Built]:
    """Builds each variant's dataset and model once (lazily: a failure stays with its test)."""
    root = tmp_path_factory.mktemp("rank")
    return cached(lambda variant, capsys: ingest_fit(
        root / variant, variant, rank_deficient_demos(variant), capsys))


@pytest.mark.parametrize("variant", RANK_VARIANTS)
def test_rank_deficient_demonstrations_fit_a_converging_ds(rank_models, variant: str,
                                                           capsys) -> None:
    """Exact straight lines (rank-1 position data), one rotation axis, a constant orientation
    or position, identical demonstrations: the regularised fit works, its GMR is finite on and
    far off the data, and each DS brings the mean start (or a nearby state) to the attractor."""
    built = rank_models(variant, capsys)
    check_model(built.model, np.random.default_rng(0))


@pytest.mark.parametrize("variant", RANK_VARIANTS)
def test_rank_deficient_model_reproduces_on_the_ideal_end_effector(rank_models, variant: str,
                                                                   tmp_path, capsys) -> None:
    built = rank_models(variant, capsys)
    out = tmp_path / "rollout.h5"
    run_ok(["reproduce", built.model, "--robot", "none", "--duration", "4", "-o", out], capsys)
    _, summary = rollout_result(out)
    assert summary["converged"], summary


@pytest.mark.parametrize("variant", RANK_VARIANTS)
def test_rank_deficient_model_reproduces_on_the_ur5(rank_models, variant: str, tmp_path,
                                                    capsys) -> None:
    """On an arm the IK weights are the inverse GMR covariances (Eq. 9): a direction the
    demonstrations never varied must not drown the others."""
    built = rank_models(variant, capsys)
    out = tmp_path / "rollout.h5"
    line = run_either(["reproduce", built.model, "--robot", "ur5", "--duration", "8",
                       "--target-pose", robot_pose("ur5", UR5_TARGET_Q), "-o", out], capsys, out)
    if line is None:
        arrays, summary = rollout_result(out)
        start = float(np.linalg.norm(arrays["rel_position"][0]))
        assert summary["converged"], (
            f"UR5 did not converge: position error {start:.3f} -> "
            f"{summary['final_position_error_m']:.3f} m, orientation "
            f"{summary['orientation_angle_deg_start']:.1f} -> "
            f"{summary['final_orientation_error_deg']:.1f} deg; {summary}")
        assert summary["joint_limit_violations"] == 0 and summary["qp_failures"] == 0


# --------------------------------------------------------------------------------------------
# 2. a single demonstration
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("components", ["auto", "2"])
def test_single_demonstration(components: str, tmp_path, capsys) -> None:
    s, t = ease(), times()
    demo = (t, TARGET + curved_path(1, s), quat_mul(np.tile(WORLD_Q, (N, 1)),
                                                    curved_rotation(1, s)))
    built = ingest_fit(tmp_path, "single", [demo], capsys,
                       fit_opts=("--components", components))
    assert len(read_dataset(built.dataset).demos) == 1
    check_model(built.model, np.random.default_rng(1))
    for robot, extra in (("none", []), ("ur5", ["--target-pose",
                                                robot_pose("ur5", UR5_TARGET_Q)])):
        out = tmp_path / f"rollout-{robot}.h5"
        run_ok(["reproduce", built.model, "--robot", robot, "--duration", "8", *extra,
                "-o", out], capsys)
        _, summary = rollout_result(out)
        assert summary["converged"], (robot, summary)


def test_too_few_samples_is_a_clear_error(tmp_path, capsys) -> None:
    """Five samples (the CSV minimum) cannot support a 6-D mixture: one error line."""
    s, t = ease(5), times(5)
    csv = write_demo(tmp_path / "five.csv", t, TARGET + curved_path(0, s),
                     curved_rotation(0, s))
    dataset = tmp_path / "five.h5"
    run_ok(["ingest", csv, "--trim", "none", "-o", dataset], capsys)
    model = tmp_path / "model.h5"
    run_fails(["fit", dataset, "-o", model], capsys, model, ("five.h5", "too few"))


# --------------------------------------------------------------------------------------------
# 3. huge and tiny lengths
# --------------------------------------------------------------------------------------------

SCALES = {
    # name: (scale of the CSV numbers, --length-unit, metres per CSV unit)
    "km": (5e4, "m", 1.0),
    "km_in_mm": (5e7, "mm", 1e-3),
    "um": (5e-6, "m", 1.0),
    "um_in_mm": (5e-3, "mm", 1e-3),
    "um_in_cm": (5e-4, "cm", 1e-2),
}


def scaled_demos(scale: float, rotate: bool = True) -> list[tuple[np.ndarray, ...]]:
    s, t = ease(), times()
    demos = []
    for k in range(3):
        rel_q = curved_rotation(k, s) if rotate else np.tile([1.0, 0, 0, 0], (N, 1))
        demos.append((t, scale * TARGET + curved_path(k, s, scale), rel_q))
    return demos


@pytest.mark.parametrize("name", sorted(SCALES))
def test_huge_and_tiny_lengths(name: str, tmp_path, capsys) -> None:
    """Positions 1e4 m or 1e-6 m from the target: the dataset holds them in metres, the fit is
    unit-free (standardised), the DS converges relative to the scale and the ideal end effector
    reaches the (absolute, 2 mm) tolerance."""
    scale, unit, metres = SCALES[name]
    built = ingest_fit(tmp_path, name, scaled_demos(scale), capsys,
                       ingest_opts=("--length-unit", unit, "--allow-implausible"))
    demo = read_dataset(built.dataset).demos[0]
    np.testing.assert_allclose(demo.target_position[-1], scale * metres * TARGET, rtol=1e-9)
    reach = np.linalg.norm(demo.position, axis=1).max()  # metres, in the target's frame
    assert reach == pytest.approx(scale * metres * np.linalg.norm(curved_path(0, ease())[0]),
                                  rel=0.05)
    check_model(built.model, np.random.default_rng(2))
    out = tmp_path / "rollout.h5"
    run_ok(["reproduce", built.model, "--robot", "none", "--duration", "12", "-o", out], capsys)
    _, summary = rollout_result(out)
    assert summary["converged"], summary


@pytest.mark.parametrize("name", ["km", "um"])
def test_huge_and_tiny_lengths_on_the_ur5(name: str, tmp_path, capsys) -> None:
    """km: the start is out of any arm's reach, a clear error.  um: the position is already
    within tolerance, the orientation must still be driven to the target."""
    scale, unit, _ = SCALES[name]
    built = ingest_fit(tmp_path, name, scaled_demos(scale), capsys,
                       ingest_opts=("--length-unit", unit, "--allow-implausible"))
    out = tmp_path / "rollout.h5"
    argv = ["reproduce", built.model, "--robot", "ur5", "--duration", "6",
            "--target-pose", robot_pose("ur5", UR5_TARGET_Q), "-o", out]
    if name == "km":
        # the start comes from the model's demonstrations: the line names the model
        run_fails(argv, capsys, out, (f"error: {built.model}: the start pose is out of reach",))
        return
    run_ok(argv, capsys)
    _, summary = rollout_result(out)
    assert summary["converged"], (
        f"orientation {summary['orientation_angle_deg_start']:.2f} -> "
        f"{summary['final_orientation_error_deg']:.2f} deg; {summary}")


def test_tiny_motion_without_rotation_is_still_unless_the_threshold_is_lowered(tmp_path,
                                                                               capsys) -> None:
    """um motions and no rotation are below the default still speed (0.01 m/s): a clear error
    naming the option; with --still-speed lowered it works."""
    demos = scaled_demos(5e-6, rotate=False)
    csvs = [write_demo(tmp_path / f"um{i}.csv", *d) for i, d in enumerate(demos)]
    dataset = tmp_path / "dataset.h5"
    run_fails(["ingest", *csvs, "-o", dataset], capsys, dataset, ("um0.csv", "--still-speed"))
    run_ok(["ingest", *csvs, "--still-speed", "1e-9", "-o", dataset], capsys)
    model = tmp_path / "model.h5"
    if run_either(["fit", dataset, "--components", "2", "-o", model], capsys, model) is None:
        assert_h5_finite(model)
        check_model(model, np.random.default_rng(3))


# --------------------------------------------------------------------------------------------
# 3b. very short and very long demonstrations
# --------------------------------------------------------------------------------------------

TIMES = {
    # name: (duration in seconds, --time-unit, CSV time units per second, ingest options)
    # (--allow-implausible: motions of 5 ms and half an hour are not an arm's, on purpose)
    "5ms": (0.005, "s", 1.0, ("--allow-implausible",)),
    "5ms_in_ms": (0.005, "ms", 1e3, ("--allow-implausible",)),
    "2000s": (2000.0, "s", 1.0, ("--still-speed", "1e-6", "--still-angular-speed", "1e-6",
                                 "--allow-implausible")),
}


def timed_demos(duration: float, per_second: float) -> list[tuple[np.ndarray, ...]]:
    s, t = ease(), times(duration=duration) * per_second
    return [(t, TARGET + curved_path(k, s), curved_rotation(k, s)) for k in range(3)]


@pytest.fixture(scope="module")
def timed_models(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Built]:
    root = tmp_path_factory.mktemp("times")

    def build(name: str, capsys: pytest.CaptureFixture[str]) -> Built:
        duration, unit, per_second, opts = TIMES[name]
        return ingest_fit(root / name, name, timed_demos(duration, per_second), capsys,
                          ingest_opts=("--time-unit", unit, *opts))

    return cached(build)


@pytest.mark.parametrize("name", sorted(TIMES))
def test_short_and_long_demonstrations_fit(timed_models, name: str, capsys) -> None:
    built = timed_models(name, capsys)
    duration = TIMES[name][0]
    dataset = read_dataset(built.dataset)
    assert dataset.demos[0].t[-1] == pytest.approx(duration, rel=1e-3)
    check_model(built.model, np.random.default_rng(4))


@pytest.mark.parametrize("name", sorted(TIMES))
def test_short_and_long_demonstrations_reproduce(timed_models, name: str, tmp_path,
                                                 capsys) -> None:
    """At the default control period (2 ms) a DS learned from a 5 ms demonstration must
    still bring the ideal end effector to the target (or reproduce must refuse the --dt
    clearly), never run away from it."""
    built = timed_models(name, capsys)
    duration = TIMES[name][0]
    out = tmp_path / "rollout.h5"
    extra = ["--dt", str(duration / 200), "--duration", str(10 * duration)] \
        if duration > 100 else ["--duration", "2"]
    line = run_either(["reproduce", built.model, "--robot", "none", *extra, "-o", out],
                      capsys, out)
    if line is not None:
        assert "--dt" in line, line
        return
    arrays, summary = rollout_result(out)
    distance = np.linalg.norm(arrays["rel_position"], axis=1)
    assert distance.max() <= 2.0 * distance[0], (
        f"the rollout ran away: start {distance[0]:.3g} m, farthest {distance.max():.3g} m, "
        f"final {distance[-1]:.3g} m")
    assert summary["converged"], summary


@pytest.mark.parametrize("name", sorted(TIMES))
def test_short_and_long_demonstrations_region(timed_models, name: str, tmp_path,
                                              capsys) -> None:
    """The region of applicability integrates 10 demonstration durations: for a 2000 s
    demonstration that must not mean 10^7 steps of 2 ms (a hang)."""
    built = timed_models(name, capsys)
    out = tmp_path / "region.json"
    with time_limit(15, f"dsmp evaluate --model ({name})"):
        run_ok(["evaluate", "--model", built.model, "--starts", "10", "--format", "json",
                "-o", out], capsys)
    report = json.loads(out.read_text())
    assert all(r["reached_fraction"] == 1.0 for r in report["region"]), report


def test_long_demonstration_at_default_thresholds_is_still(tmp_path, capsys) -> None:
    """0.2 m in 2000 s is slower than the default still speed: a clear error with the fix."""
    csv = write_demo(tmp_path / "slow.csv", *timed_demos(2000.0, 1.0)[0])
    out = tmp_path / "dataset.h5"
    run_fails(["ingest", csv, "--allow-implausible", "-o", out], capsys, out,
              ("slow.csv", "--still-speed"))


# --------------------------------------------------------------------------------------------
# 4. the target reached at the start
# --------------------------------------------------------------------------------------------


def test_motionless_demonstration_is_a_clear_error(tmp_path, capsys) -> None:
    t = times(40)
    static = write_demo(tmp_path / "static.csv", t, np.tile(TARGET, (40, 1)),
                        np.tile(WORLD_Q, (40, 1)))
    creep = write_demo(tmp_path / "creep.csv", t,
                       TARGET + np.outer(np.linspace(1, 0, 40), [0.002, 0.0, 0.0]),
                       np.tile(WORLD_Q, (40, 1)))
    out = tmp_path / "dataset.h5"
    run_fails(["ingest", static, "-o", out], capsys, out, ("static.csv", "still"))
    run_fails(["ingest", creep, "-o", out], capsys, out, ("creep.csv", "still"))


def test_motionless_demonstration_with_trim_none(tmp_path, capsys) -> None:
    """The still error suggests --trim none; following it must not end in a traceback: the
    fit either works (a finite, converging DS) or says clearly that nothing moves."""
    t = times(40)
    static = write_demo(tmp_path / "static.csv", t, np.tile(TARGET, (40, 1)),
                        np.tile(WORLD_Q, (40, 1)))
    dataset = tmp_path / "dataset.h5"
    if run_either(["ingest", static, "--trim", "none", "-o", dataset], capsys, dataset):
        return
    assert_h5_finite(dataset)
    model = tmp_path / "model.h5"
    if run_either(["fit", dataset, "--components", "1", "-o", model], capsys, model) is None:
        assert_h5_finite(model)
        check_model(model, np.random.default_rng(5))


@pytest.fixture(scope="module")
def curve_model(tmp_path_factory: pytest.TempPathFactory) -> Built:
    """A well-conditioned task (curved paths, turning axes) for the robot corners."""
    root = tmp_path_factory.mktemp("curve")
    s, t = ease(), times()
    demos = [(t, TARGET + curved_path(k, s), quat_mul(np.tile(WORLD_Q, (N, 1)),
                                                      curved_rotation(k, s)))
             for k in range(3)]
    csvs = [write_demo(root / f"curve{k}.csv", *d) for k, d in enumerate(demos)]
    dataset, model = root / "dataset.h5", root / "model.h5"
    main([str(a) for a in ["ingest", *csvs, "-o", dataset]])
    main([str(a) for a in ["fit", dataset, "--components", "2", "-o", model]])
    return Built(csvs, dataset, model)


@pytest.mark.parametrize("robot", ["none", "ur5", "katana"])
@pytest.mark.parametrize("how", ["start-pose", "start-q"])
def test_start_at_the_target_finishes_at_once(curve_model, robot: str, how: str, tmp_path,
                                              capsys) -> None:
    """Start pose = target pose: converged at t = 0, one step, nothing non-finite; and the
    one-sample rollout evaluates (table and JSON) without NaN."""
    q_target = UR5_TARGET_Q if robot == "ur5" else (
        load_robot("katana").q_middle if robot == "katana" else None)
    if q_target is None:
        pose = pose_text(TARGET, WORLD_Q)
        start = ["--start-pose", pose] if how == "start-pose" else \
            ["--start-q", pose]  # the ideal end effector's q is [p; quat]
    else:
        pose = robot_pose(robot, q_target)
        start = ["--start-pose", pose] if how == "start-pose" else \
            ["--start-q", ",".join(repr(float(v)) for v in q_target)]
    out = tmp_path / "rollout.h5"
    run_ok(["reproduce", curve_model.model, "--robot", robot, "--target-pose", pose, *start,
            "--duration", "2", "-o", out], capsys)
    arrays, summary = rollout_result(out)
    assert summary["converged"] and summary["converged_time_s"] == 0.0, summary
    assert summary["steps"] == 1 and len(arrays["time"]) == 1, summary
    assert summary["final_position_error_m"] < 1e-6, summary
    metrics = tmp_path / "metrics.json"
    table, _ = run_ok(["evaluate", out, "--dataset", curve_model.dataset, "--jobs", "1",
                       "-o", metrics], capsys)
    assert table.strip(), "evaluate printed no table"
    _finite_json(metrics.read_text(), "metrics.json")


# --------------------------------------------------------------------------------------------
# 5. orientations near half a turn, quaternion sign flips
# --------------------------------------------------------------------------------------------

HALF_TURNS = {
    "pi_minus_1e-3": [math.pi - 1e-3] * 3,
    "pi": [math.pi] * 3,
    "pi_plus_1e-3": [math.pi + 1e-3] * 3,
    "mixed": [math.pi - 1e-3, math.pi, math.pi + 1e-3],
}
AXES = [(0.0, 0.0, 1.0), (0.0, 0.2, 1.0), (0.2, 0.0, 1.0)]
TARGET_Q = quat_of_rotvec(np.array([0.4, 1.9, 0.3]))[0]


def half_turn_demos(angles: list[float], flip: bool) -> list[tuple[np.ndarray, ...]]:
    """Relative rotations from ``angle`` to 0 about slightly different axes; ``flip`` negates
    every other quaternion (q and -q: the same rotation)."""
    s, t = ease(), times()
    demos = []
    for k, angle in enumerate(angles):
        # the axis turns a little along the way, so the data is not rank-deficient
        axis = np.array(AXES[k]) + np.outer(np.sin(np.pi * s), [0.1, -0.1, 0.0])
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        a = angle * (1 - s)
        rel_q = np.column_stack([np.cos(a / 2), np.sin(a / 2)[:, None] * axis])
        quat = quat_mul(np.tile(TARGET_Q, (N, 1)), rel_q)
        if flip:
            quat[1::2] *= -1.0
        demos.append((t, TARGET + curved_path(k, s), quat))
    return demos


def assert_orientation_continuous(dataset_path: Path, start_angles: list[float]) -> None:
    dataset = read_dataset(dataset_path)
    for demo, angle in zip(dataset.demos, start_angles, strict=True):
        dots = np.einsum("ij,ij->i", demo.quaternion[1:], demo.quaternion[:-1])
        assert dots.min() > 0.9, f"{demo.name}: quaternion sign jump (dot {dots.min():.3f})"
        steps = np.linalg.norm(np.diff(demo.rotvec, axis=0), axis=1)
        assert steps.max() < 0.3, (
            f"{demo.name}: rotation-vector jump of {steps.max():.3f} rad at sample "
            f"{int(np.argmax(steps))} (a branch-cut jump is ~2 pi)")
        assert np.linalg.norm(demo.rotvec[0]) == pytest.approx(angle, abs=0.05)
        assert np.linalg.norm(demo.rotvec[-1]) < 1e-6
        for key in ("rotvec_velocity", "angular_velocity", "axis_angle", "axis_angle_velocity"):
            value = getattr(demo, key)
            assert np.all(np.isfinite(value)), key
        # no spike: the demonstrated angular speed is at most ~pi/2 * angle / duration
        assert np.abs(demo.rotvec_velocity).max() < 3.0 * angle / DURATION



@pytest.mark.parametrize("flip", [False, True], ids=["signs_kept", "signs_alternating"])
@pytest.mark.parametrize("name", sorted(HALF_TURNS))
def test_orientation_near_half_a_turn(name: str, flip: bool, tmp_path, capsys) -> None:
    angles = HALF_TURNS[name]
    built = ingest_fit(tmp_path, name, half_turn_demos(angles, flip), capsys)
    assert_orientation_continuous(built.dataset, angles)
    check_model(built.model, np.random.default_rng(6))
    axis_angle = tmp_path / "axis-angle.h5"
    run_ok(["fit", built.dataset, "--components", "2", "--orientation", "axis-angle",
            "-o", axis_angle], capsys)
    assert_h5_finite(axis_angle)
    check_model(axis_angle, np.random.default_rng(7))
    out = tmp_path / "rollout.h5"
    run_ok(["reproduce", built.model, "--robot", "none", "--duration", "5",
            "--target-pose", pose_text(TARGET, TARGET_Q), "-o", out], capsys)
    _, summary = rollout_result(out)
    assert summary["converged"], summary


def test_sign_flips_in_target_and_end_effector_columns(tmp_path, capsys) -> None:
    """Target orientation columns whose sign alternates and an end-effector quaternion flipped
    every third row, ending 0.3 rad from the target after starting near half a turn."""
    s, t = ease(), times()
    axis = np.array([0.0, 0.6, 0.8])
    a = (math.pi - 1e-3) * (1 - s) + 0.3 * s
    quat = quat_mul(np.tile(TARGET_Q, (N, 1)), axis_rotation(a, tuple(axis)))
    quat[::3] *= -1.0
    target_q = np.tile(TARGET_Q, (N, 1))
    target_q[1::2] *= -1.0
    header = [*HEADER, "target_x", "target_y", "target_z", "target_qw", "target_qx",
              "target_qy", "target_qz"]
    csv = write_demo(tmp_path / "flips.csv", t, TARGET + curved_path(0, s), quat, header,
                     np.column_stack([np.tile(TARGET, (N, 1)), target_q]))
    dataset = tmp_path / "dataset.h5"
    run_ok(["ingest", csv, "-o", dataset], capsys)
    assert_h5_finite(dataset)
    demo = read_dataset(dataset).demos[0]
    steps = np.linalg.norm(np.diff(demo.rotvec, axis=0), axis=1)
    assert steps.max() < 0.3, f"rotation-vector jump {steps.max():.3f} rad"
    assert np.linalg.norm(demo.rotvec[0]) == pytest.approx(math.pi - 1e-3, abs=1e-6)
    assert np.linalg.norm(demo.rotvec[-1]) == pytest.approx(0.3, abs=1e-6)
    model = tmp_path / "model.h5"
    run_ok(["fit", dataset, "--components", "2", "-o", model], capsys)
    assert_h5_finite(model)
    policy = read_model(model)
    assert all(np.all(np.isfinite(ds.velocity(ds.attractor))) for ds in policy.systems)


def test_full_turn_in_axis_angle_columns(tmp_path, capsys) -> None:
    """phi from 2 pi to 0 (a full turn of the wrist, written as sx,sy,sz,phi): the rotation
    vector must stay continuous (norm from 2 pi down), or ingest must refuse it clearly; at the
    exact start q = -1, whose axis is undefined, it must not drop to 0 and jump back."""
    s, t = ease(), times()
    axis = np.tile([0.0, 0.6, 0.8], (N, 1))
    header = ["t", "x", "y", "z", "sx", "sy", "sz", "phi"]
    csv = write_demo(tmp_path / "full_turn.csv", t, TARGET + curved_path(0, s), axis, header,
                     (2 * math.pi * (1 - s))[:, None])
    dataset = tmp_path / "dataset.h5"
    if run_either(["ingest", csv, "-o", dataset], capsys, dataset, ("full_turn.csv",)):
        return
    assert_h5_finite(dataset)
    demo = read_dataset(dataset).demos[0]
    steps = np.linalg.norm(np.diff(demo.rotvec, axis=0), axis=1)
    assert steps.max() < 0.3, (
        f"rotation-vector jump of {steps.max():.3f} rad at sample {int(np.argmax(steps))}: "
        f"|r| = {np.linalg.norm(demo.rotvec[:3], axis=1)}")


# --------------------------------------------------------------------------------------------
# 6. robots started at a singularity or on a joint limit
# --------------------------------------------------------------------------------------------


def _start_configurations() -> list[Any]:
    ur5, katana = load_robot("ur5"), load_robot("katana")
    lo, hi = katana.lower, katana.upper
    elbow = UR5_TARGET_Q.copy()
    elbow[2] = ur5.upper[2]
    return [
        ("ur5", "zeros_stretched", np.zeros(6)),
        ("ur5", "all_lower", ur5.lower.copy()),
        ("ur5", "all_upper", ur5.upper.copy()),
        ("ur5", "elbow_at_limit", elbow),
        ("katana", "zeros_stretched", np.zeros(6)),
        ("katana", "all_lower", lo.copy()),
        ("katana", "all_upper", hi.copy()),
        ("katana", "alternating_limits", np.where(np.arange(6) % 2 == 0, lo, hi)),
    ]


STARTS = _start_configurations()


@pytest.mark.parametrize(("robot", "label", "q0"), STARTS,
                         ids=[f"{s.values[0]}-{s.values[1]}" if hasattr(s, "values")
                              else f"{s[0]}-{s[1]}" for s in STARTS])
def test_start_at_a_singularity_or_on_the_joint_limits(curve_model, robot: str, label: str,
                                                       q0: np.ndarray, tmp_path, capsys) -> None:
    """--start-q at a stretched (singular) posture or exactly on the bounds: the loop runs,
    nothing is NaN, no joint ever leaves its range, no QP fails, and the arm does move."""
    kin = ArmKinematics(load_robot(robot))
    q_target = UR5_TARGET_Q if robot == "ur5" else kin.robot.q_middle
    out = tmp_path / "rollout.h5"
    run_ok(["reproduce", curve_model.model, "--robot", robot, "--duration", "3",
            "--start-q", ",".join(repr(float(v)) for v in q0),
            "--target-pose", robot_pose(robot, q_target), "-o", out], capsys)
    arrays, summary = rollout_result(out)
    np.testing.assert_allclose(arrays["q"][0], q0, atol=1e-12)
    theta = np.array([kin.theta(q) for q in arrays["q"]])
    joints = kin.joints
    below = theta < joints.lower - 1e-9
    above = theta > joints.upper + 1e-9
    assert not below.any() and not above.any(), (
        f"joint limits crossed at {int(below.any(axis=1).sum() + above.any(axis=1).sum())} steps")
    assert summary["joint_limit_violations"] == 0 and summary["qp_failures"] == 0, summary
    assert np.abs(theta - theta[0]).max() > 1e-3, "the arm never left its start"
    metrics = tmp_path / "metrics.json"
    run_ok(["evaluate", out, "--format", "json", "--jobs", "1", "-o", metrics], capsys)
    _finite_json(metrics.read_text(), "metrics.json")
