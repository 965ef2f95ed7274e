"""Damaged or absurd models, scenarios, URDFs and poses: one error line, never NaN.

The command-line cases are ``tests/bad_inputs/commands/{models,scenarios,robots}.toml`` (run by
``tests/test_bad_commands.py``).  Here: edits of a model's datasets (which those setups cannot
make), the properties the bounds rest on (the upper bound of ``V``, the event clock), and values
just inside the bounds, which must still work.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from dsmp.formats.model import read_model
from dsmp.formats.rollout import read_rollout
from dsmp.learn.lyapunov import Lyapunov
from dsmp.learn.stability import lyapunov_upper_bound
from dsmp.region import scaled_box_samples
from dsmp.robots import list_robots, load_robot
from dsmp.sim.kinematics import ArmKinematics, IdealEndEffector
from dsmp.sim.reproduce import check_start_q, parse_pose
from dsmp.sim.scenario import (
    EventClock,
    Hold,
    Push,
    Scenario,
    SensorNoise,
    TargetMotion,
    TargetShift,
)
from tests.test_bad_inputs import CORPUS, run

GOOD_MODEL = CORPUS / "good" / "model.h5"
REPRODUCE = ["reproduce", "m.h5", "--robot", "none", "--duration", "0.2", "-o", "out/rollout.h5"]
DAMAGED = "; the file is damaged: refit with dsmp fit"


@pytest.fixture
def model_copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """``m.h5``, a copy of the corpus' good model, and an empty ``out/``, in the cwd."""
    shutil.copyfile(GOOD_MODEL, tmp_path / "m.h5")
    (tmp_path / "out").mkdir()
    monkeypatch.chdir(tmp_path)
    return tmp_path / "m.h5"


FILE_BOUND = "; the file is damaged or was altered: write it again with dsmp"  # hdf5.read_array


@pytest.mark.parametrize(("dataset", "index", "value", "error"), [
    ("position/means", 3, 1e7,
     f"dataset '/position/means' holds 1e+07, beyond +-1e+06: not a value dsmp fit writes"
     f"{DAMAGED}"),
    ("position/attractor", 0, 2e6,
     f"dataset '/position/attractor' holds 2e+06, beyond +-1e+06: not a value dsmp fit writes"
     f"{DAMAGED}"),
    ("position/stability/lyapunov_p0", 0, 1e8,
     "dataset '/position/stability/lyapunov_p0' holds 1e+08, beyond +-1e+06: not a value "
     f"dsmp fit writes{DAMAGED}"),
    ("position/bounding_box", 3, -1.0,
     f"'/position/bounding_box' has a minimum above its maximum{DAMAGED}"),
    ("position/means", 0, 5.0,
     f"'/position/means[0]' lies outside the bounding_box of the demonstrated states{DAMAGED}"),
    ("position/bounding_box", 3, 1e300,
     "dataset '/position/bounding_box' holds a value of magnitude 1e+300, more than any dsmp "
     f"file holds (1e+09){FILE_BOUND}"),
    ("orientation/covariances", 0, 1e30,
     "dataset '/orientation/covariances' holds a value of magnitude 1e+30, more than any dsmp "
     f"file holds (1e+09){FILE_BOUND}"),
])
def test_damaged_dataset_is_one_line(model_copy: Path, capsys: pytest.CaptureFixture[str],
                                     dataset: str, index: int, value: float,
                                     error: str) -> None:
    with h5py.File(model_copy, "a") as f:
        data = f[dataset][()]
        data.reshape(-1)[index] = value
        f[dataset][...] = data
    code, out, err = run(REPRODUCE, capsys)
    assert (code != 0, out) == (True, "")
    assert err == f"error: m.h5: {error}\n"
    assert list(Path("out").iterdir()) == []


@pytest.mark.parametrize(("key", "value", "error"), [
    ("n_demos", 7, "its attribute n_demos says 7 demonstrations, but '/demos' holds {n}"),
    ("n_demos", "three", "its attribute n_demos ('three') is not a whole number"),
    ("derivative_order", 2.0, "its attribute derivative_order (2.0) is not a whole number"),
    ("has_orientation", "False", "its attribute has_orientation ('False') is not true or false"),
    ("has_orientation", 1, "its attribute has_orientation (1) is not true or false"),
    ("position_dim", "3", "its attribute position_dim ('3') is not a whole number"),
    ("provenance", "{not json", "its attribute provenance is not a JSON object (what dsmp "
     "writes: the inputs, options and seed)"),
    ("provenance", "[1, 2]", "its attribute provenance is not a JSON object (what dsmp "
     "writes: the inputs, options and seed)"),
    ("derivative_window", -0.5, "its derivative settings (order 2, window -0.5 s) are not "
     "ingest's (order 1 to 5, a window > 0)"),
    ("derivative_order", 9, "its derivative settings (order 9, window 0.15 s) are not "
     "ingest's (order 1 to 5, a window > 0)"),
    ("derivative_window", np.nan, "its attribute derivative_window (nan) is not a finite "
     "number"),
])
def test_inconsistent_dataset_attributes_are_one_line(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        key: str, value: object, error: str) -> None:
    """A dataset's root attributes that ingest never writes: one line, and no model."""
    shutil.copyfile(CORPUS / "good" / "dataset.h5", tmp_path / "d.h5")
    (tmp_path / "out").mkdir()
    monkeypatch.chdir(tmp_path)
    with h5py.File("d.h5", "a") as f:
        n = len(f["demos"])
        f.attrs["derivative_window"] = 0.15
        f.attrs["derivative_order"] = 2
        f.attrs[key] = value
    code, out, err = run(["fit", "d.h5", "-o", "out/model.h5"], capsys)
    assert (code != 0, out) == (True, "")
    assert err == (f"error: d.h5: {error.format(n=n)}; the file is damaged: ingest the CSVs "
                   "again\n")
    assert list(Path("out").iterdir()) == []


@pytest.mark.parametrize(("group", "key", "value", "error"), [
    ("/", "provenance", "{not json", "its attribute provenance is not a JSON object (what "
     "dsmp writes: the inputs, options and seed)"),
    ("/", "provenance", np.int64(3), "its attribute provenance (3) is not text"),
    ("position", "converged", "True", "'/position' attribute converged ('True') is not true "
     "or false"),
    ("position", "representation", np.int64(1), "'/position' attribute representation (1) is "
     "not text"),
    ("position", "stability", np.bool_(True), "'/position' attribute stability (True) is not "
     "text"),
    ("position", "state_dim", "3", "'/position' attribute state_dim ('3') is not a whole "
     "number"),
    ("orientation", "init", 1.5, "'/orientation' attribute init (1.5) is not text"),
    ("position/stability", "lyapunov_agreement", "0.9", "'/position/stability' attribute "
     "lyapunov_agreement ('0.9') is not a finite number"),
])
def test_model_attributes_of_the_wrong_type_are_refused_by_validate_and_the_reader(
        model_copy: Path, capsys: pytest.CaptureFixture[str], group: str, key: str,
        value: object, error: str) -> None:
    """Every attribute the model reader reads has the schema's type (text 'True' is not a
    bool; a number is not text), and a provenance that is not JSON is refused where it is
    read, not later for something else."""
    with h5py.File(model_copy, "a") as f:
        f[group].attrs[key] = value
    for argv in (REPRODUCE, ["validate", "m.h5"]):
        code, out, err = run(argv, capsys)
        assert (code != 0, out) == (True, "")
        assert err.count("\n") == 1 and err.startswith("error: m.h5: "), err
    code, _, err = run(REPRODUCE, capsys)
    assert err == f"error: m.h5: {error}{DAMAGED}\n"
    assert list(Path("out").iterdir()) == []


@pytest.mark.parametrize(("key", "value", "error"), [
    ("provenance", "not json", "provenance is not a JSON object (what dsmp writes: the "
     "inputs, options and seed)"),
    ("position_only", "no", "position_only ('no') is not true or false"),
    ("planar", np.int64(0), "planar (0) is not true or false"),
    ("robot", np.float64(5.0), "robot (5.0) is not text"),
])
def test_rollout_attributes_of_the_wrong_type_are_one_line(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        key: str, value: object, error: str) -> None:
    shutil.copyfile(CORPUS / "good" / "rollout.h5", tmp_path / "r.h5")
    monkeypatch.chdir(tmp_path)
    with h5py.File("r.h5", "a") as f:
        f.attrs[key] = value
    code, out, err = run(["evaluate", "r.h5"], capsys)
    assert (code != 0, out) == (True, "")
    assert err == f"error: r.h5: attribute {error}; the file is damaged\n"
    code, _, err = run(["validate", "r.h5"], capsys)
    assert code != 0 and err.count("\n") == 1, err


@pytest.mark.parametrize(("name", "row", "value", "error"), [
    ("ee_quaternion", 3, [0.0, 0.0, 0.0, 0.0], "'/ee_quaternion' row 3 has norm 0, not a unit "
     "quaternion"),
    ("target_quaternion", 0, [2.0, 0.0, 0.0, 0.0], "'/target_quaternion' row 0 has norm 2, not "
     "a unit quaternion"),
    ("qp_ok", 2, 2, "'/qp_ok' holds values other than 0 and 1 (one flag per step)"),
])
def test_rollout_arrays_dsmp_cannot_have_written_are_one_line(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        name: str, row: int, value: object, error: str) -> None:
    """A quaternion that is no rotation, a QP flag that is neither 0 nor 1: damage, said in
    one line, not measured as if it were a rollout."""
    shutil.copyfile(CORPUS / "good" / "rollout.h5", tmp_path / "r.h5")
    monkeypatch.chdir(tmp_path)
    with h5py.File("r.h5", "a") as f:
        data = f[name][()]
        data[row] = value
        f[name][...] = data
    code, out, err = run(["evaluate", "r.h5"], capsys)
    assert (code != 0, out) == (True, "")
    assert err == f"error: r.h5: {error}; the file is damaged\n"


def test_json_attribute_nested_without_end_is_one_line(
        model_copy: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with h5py.File(model_copy, "a") as f:
        f["position"].attrs["demo_start"] = "[" * 100_000
    code, out, err = run(REPRODUCE, capsys)
    assert (code != 0, out) == (True, "")
    assert err == f"error: m.h5: '/position' attribute 'demo_start' is not valid JSON{DAMAGED}\n"


def test_values_inside_the_bounds_still_load_and_run(model_copy: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """A decay rate 50 x the fit's (alpha x step_margin = 0.72 <= 1; its arrival-time bound
    scaled with 1 / alpha) and a step margin of 0.07 x the demonstrations' duration (<= 0.1):
    accepted, and the rollout stays finite."""
    with h5py.File(model_copy, "a") as f:
        stability = f["position/stability"].attrs
        factor = 100.0 / stability["decay_rate"]
        stability["decay_rate"] = 100.0
        for attrs in (stability, f["position"].attrs):
            attrs["arrival_time_bound"] = attrs["arrival_time_bound"] / factor
        f["orientation/stability"].attrs["step_margin"] = 0.1
    read_model(model_copy)
    code, _, err = run(REPRODUCE, capsys)
    assert code == 0, err
    arrays, _ = read_rollout("out/rollout.h5")
    assert all(np.all(np.isfinite(arrays[k])) for k in ("q", "v", "command"))


def test_lyapunov_upper_bound_bounds_v_over_the_region() -> None:
    """V at 4000 samples of the 2x box never exceeds :func:`lyapunov_upper_bound` (the arrival
    time and V_near a model may record rest on it)."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        d = int(rng.integers(2, 5))
        a = rng.normal(size=(d, d))
        terms = int(rng.integers(0, 4))
        ls = rng.normal(size=(terms, d, d))
        lyap = Lyapunov("wsaqf", a @ a.T + 0.1 * np.eye(d), ls @ ls.transpose(0, 2, 1),
                        rng.normal(size=(terms, d)), rng.normal(size=d),
                        float(rng.uniform(0.1, 3.0)))
        lo = rng.normal(size=d)
        box = np.stack([lo, lo + rng.uniform(0.01, 2.0, size=d)])
        values, _ = lyap.value_and_gradient_batch(scaled_box_samples(box, 2.0, 4000, rng))
        assert values.max() <= lyapunov_upper_bound(lyap, box, 2.0)


def _random_scenario(rng: np.random.Generator) -> Scenario:
    events: list = []
    for _ in range(int(rng.integers(0, 60))):
        t = float(rng.choice([0.0, 0.002, 0.004, 0.1, 0.1000001, 1.0, rng.uniform(0, 2)]))
        d = float(rng.choice([0.001, 0.002, 0.5, rng.uniform(1e-4, 1.0)]))
        events.append([Push(t, (0.01, 0.0, 0.0)), Hold(t, d),
                       TargetMotion(t, d, (0.01, 0.0, 0.0)), SensorNoise(t, d, 0.001),
                       TargetShift(t, (0.01, 0.0, 0.0))][int(rng.integers(5))])
    if events and rng.uniform() < 0.3:
        events.append(events[0])  # the same event object twice
    return Scenario("random", events=tuple(events))


def test_event_clock_gives_what_events_at_and_active_give() -> None:
    rng = np.random.default_rng(0)
    for _ in range(40):
        scenario = _random_scenario(rng)
        clock = EventClock(scenario)
        dt = float(rng.choice([0.001, 0.002, 0.01]))
        t_prev = None
        for step in range(int(2.5 / dt)):
            t = step * dt
            starting, active = clock.advance(t)
            want_starting, want_active = scenario.events_at(t_prev, t), scenario.active(t)
            assert [id(e) for e in starting] == [id(e) for e in want_starting], t
            assert [id(e) for e in active] == [id(e) for e in want_active], t
            t_prev = t
    with pytest.raises(ValueError, match="backwards"):
        clock.advance(-1.0)


def test_event_clock_does_not_scan_every_event_at_every_step() -> None:
    """50,000 events over 5,000 control steps: one pass, not 2.5e8 comparisons."""
    events = tuple(Push(i * 1e-4, (1e-4, 0.0, 0.0)) if i % 2 else Hold(i * 1e-4, 1e-3)
                   for i in range(50_000))
    clock = EventClock(Scenario("many", events=events))
    started = time.perf_counter()
    fired = sum(len(clock.advance(step * 0.002)[0]) for step in range(5_000))
    assert fired == 50_000
    assert time.perf_counter() - started < 3.0


def test_nearly_unit_quaternions_are_normalised() -> None:
    """Typed with two decimals (norm 1.004): accepted and made unit; the zero one refused."""
    q = check_start_q(IdealEndEffector(), np.array([0.1, 0, 0, 0.71, 0, 0, 0.71]))
    assert np.linalg.norm(q[3:]) == pytest.approx(1.0, abs=1e-15)
    _, quat = parse_pose("0.1,0,0.05,0.71,0,0,0.71", "--target-pose")
    assert np.linalg.norm(quat) == pytest.approx(1.0, abs=1e-15)


def test_nearly_unit_continuous_pair_is_normalised() -> None:
    """Kinova's joints 1, 4 and 6 are continuous, (cos, sin) pairs in q."""
    kin = ArmKinematics(load_robot("kinova"))
    q = np.array(kin.robot.q_middle)
    q[0:2] = (1.004, 0.0)
    out = check_start_q(kin, q)
    assert tuple(out[0:2]) == (1.0, 0.0)


def test_every_listed_arm_loads() -> None:
    """The URDF bounds refuse no arm dsmp lists (example-robot-data and bundled)."""
    for info in list_robots():
        if info.has_model:
            robot = load_robot(info.name)
            assert robot.nv == info.nv and np.all(robot.velocity_limit > 0), info.name
