"""Hostile arguments of the Python API (``tests/bad_inputs/api.toml``): each raises a
``ValueError`` (or ``TypeError``) whose message starts with the argument's name, never a
numba or floating-point traceback, never a NaN returned."""

from __future__ import annotations

import shutil
import tomllib
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import dsmp
from dsmp.errors import DsmpError
from tests.test_bad_inputs import CORPUS

with open(CORPUS / "api.toml", "rb") as _f:
    CASES: list[dict[str, Any]] = tomllib.load(_f)["case"]
MODEL = CORPUS / "good" / "model.h5"


@cache
def _controller(robot: str = "ur5") -> dsmp.Controller:
    return dsmp.Controller(dsmp.load_policy(MODEL), robot=robot)


@cache
def _fitted() -> dsmp.MotionLearner:
    return dsmp.MotionLearner(components=2, stability="global").fit(_demos(), dt=0.01)


def _value(value: Any) -> Any:
    """A case's value: ``"nan:nq"`` and the like become arrays of the arm's sizes."""
    if isinstance(value, str) and value.split(":")[-1] in ("nq", "nv"):
        fill, size = value.split(":")
        n = getattr(_controller(), size)
        return np.full(n, np.nan) if fill == "nan" else np.zeros(n)
    return value


def _demos() -> list[np.ndarray]:
    from dsmp.compile import synthetic_demonstrations

    return synthetic_demonstrations(2, 40)


def _call(call: str, kwargs: dict[str, Any]) -> Any:
    if call == "MotionLearner":
        return dsmp.MotionLearner(**kwargs)
    if call == "set_params_fit":
        return dsmp.MotionLearner().set_params(**kwargs).fit(_demos(), dt=0.01)
    if call == "fit":
        return dsmp.MotionLearner().fit(_demos(), **kwargs)
    if call == "fit_arrays":
        return dsmp.MotionLearner().fit(**kwargs)
    if call == "predict":
        return _fitted().predict(**kwargs)
    if call in ("twist", "set_target"):
        return getattr(dsmp.load_policy(MODEL), call)(**kwargs)
    if call == "Controller":
        return dsmp.Controller(dsmp.load_policy(MODEL), robot="ur5", **kwargs)
    if call == "Controller_arm":
        return dsmp.Controller(dsmp.load_policy(MODEL), **kwargs)
    if call == "load_policy":
        return dsmp.load_policy(MODEL, **kwargs)
    if call == "load_policy_path":
        return dsmp.load_policy(**kwargs)
    if "." in call:  # "kinova.step": a method of that arm's controller
        robot, method = call.split(".")
        return getattr(_controller(robot), method)(**kwargs)
    return getattr(_controller(), call)(**kwargs)


def test_cases_are_well_formed() -> None:
    ids = [c["id"] for c in CASES]
    assert len(ids) == len(set(ids))
    for case in CASES:
        assert set(case) <= {"id", "call", "kwargs", "argument"}, case["id"]
        assert case["argument"] in case["kwargs"], case["id"]


@pytest.mark.parametrize("case", CASES, ids=[c["id"] for c in CASES])
def test_bad_api_call(case: dict[str, Any]) -> None:
    kwargs = {k: _value(v) for k, v in case["kwargs"].items()}
    with pytest.raises((ValueError, TypeError)) as caught:
        _call(case["call"], kwargs)
    message = str(caught.value)
    assert message.startswith(f"{case['argument']}: "), message
    assert "\n" not in message and "--" not in message.split(":")[0]


def test_api_errors_are_cli_errors_too() -> None:
    """One rule: the API's argument error is a ``DsmpError`` the CLI prints as one line."""
    from dsmp.errors import DsmpError

    with pytest.raises(DsmpError):
        dsmp.MotionLearner(window=-1)


def test_good_arguments_still_work() -> None:
    """The checks pass what is valid: a finite twist, a step, a pose."""
    policy = dsmp.load_policy(MODEL)
    twist = policy.twist(policy.target_position + 0.05, [1.0, 0.0, 0.0, 0.0],
                         target_velocity=[0.0, 0.0, 0.0])
    assert np.all(np.isfinite(twist.linear))
    controller = _controller()
    q = np.zeros(controller.nq)
    assert np.all(np.isfinite(controller.step(q)))
    assert np.all(np.isfinite(controller.pose(q)[0]))
    assert np.all(np.isfinite(controller.integrate(q, np.ones(controller.nv))))


def test_a_urdf_without_its_frame_is_named_in_api_words() -> None:
    with pytest.raises(ValueError) as caught:
        dsmp.Controller(dsmp.load_policy(MODEL), robot=str(CORPUS / "good" / "arm.urdf"))
    message = str(caught.value)
    assert message.startswith("ee_frame: ") and "ee_frame='FRAME'" in message, message
    assert "--" not in message


def test_millimetres_read_as_metres_are_refused_naming_length_unit() -> None:
    """As ``dsmp ingest`` refuses them (a 47 m LASA motion): the message names the argument
    that fixes it; with it the same arrays fit, in metres."""
    s = np.linspace(0.0, 1.0, 60)[:, None]
    demos = [np.hstack([300 * (1 - s), 200 * (1 - s) ** 2, 100 + 10 * i + 0 * s])
             for i in range(3)]
    with pytest.raises(ValueError) as caught:
        dsmp.MotionLearner(components=2, stability="global").fit(demos, dt=0.02)
    message = str(caught.value)
    assert message.startswith("X: ") and "length_unit='mm'" in message and "--" not in message
    learner = dsmp.MotionLearner(components=2, stability="global", length_unit="mm")
    learner.fit(demos, dt=0.02)
    assert np.abs(learner.dataset_.demos[0].position).max() < 0.5  # metres now
    with pytest.raises(ValueError, match=r"^length_unit: "):
        dsmp.MotionLearner(length_unit="furlong")


def test_api_messages_number_demonstrations_as_python_indexes_them() -> None:
    """Demonstration ``i`` of ``X`` is ``i`` in every message (from 0, as ``X[i]``), and a
    sample of an array is a sample, not a CSV line; no option name is left half-translated."""
    from dsmp.compile import synthetic_demonstrations

    demos = synthetic_demonstrations(4, 60)
    nan = [d.copy() for d in demos]
    nan[2][5, 0] = np.nan
    mixed = [d.copy() for d in demos]
    mixed[3][:, :3] *= 1000
    far = [d.copy() for d in demos]
    for d in far:
        d[7:, :3] *= 1000
    messages = []
    for X in (nan, mixed, far):
        with pytest.raises(ValueError) as caught:
            dsmp.MotionLearner(components=2, stability="global").fit(X, dt=0.01)
        messages.append(str(caught.value))
    assert "demonstration 2 " in messages[0]
    assert messages[1].startswith("X: demo '3' reaches"), messages[1]
    assert messages[2].startswith("X: demo '0', sample 7:"), messages[2]
    for message in messages:
        assert "line" not in message and "=applies" not in message and "--" not in message


# What TOML cannot write: numpy scalars, complex numbers, generators, None, objects.
PYTHON_CASES: dict[str, tuple[Any, str]] = {
    "fit-X-generator": (lambda: dsmp.MotionLearner(components=2).fit(
        (d for d in _demos()), dt=0.01), "X"),
    "fit-X-none": (lambda: dsmp.MotionLearner(components=2).fit(None, dt=0.01), "X"),
    "fit-X-complex": (lambda: dsmp.MotionLearner(components=2).fit(
        [d + 1j for d in _demos()], dt=0.01), "X"),
    "fit-t-words": (lambda: dsmp.MotionLearner(components=2).fit(
        _demos(), t=[["a"] * len(d) for d in _demos()]), "t"),
    "fit-components-past-the-data-in-api-words": (lambda: dsmp.MotionLearner(
        components=150).fit([d[:6] for d in _demos()], dt=0.01), "position model"),
    "predict-complex": (lambda: _fitted().predict(np.array([[1j, 0.0, 0.0]])), "X"),
    "twist-position-complex": (lambda: dsmp.load_policy(MODEL).twist(
        np.array([1j, 0.0, 0.0]), [1.0, 0.0, 0.0, 0.0]), "position"),
    "policy-of-none": (lambda: dsmp.Policy(None), "model"),
    "policy-of-a-number": (lambda: dsmp.Policy(5), "model"),
    "controller-policy-a-number": (lambda: dsmp.Controller(5, robot="ur5"), "policy"),
    "controller-robot-none-object": (lambda: dsmp.Controller(dsmp.load_policy(MODEL),
                                                             robot=None), "robot"),
    "controller-qp-solver-none-object": (lambda: dsmp.Controller(
        dsmp.load_policy(MODEL), robot="ur5", qp_solver=None), "qp_solver"),
    "controller-motor-lag-numpy-nan": (lambda: dsmp.Controller(
        dsmp.load_policy(MODEL), robot="ur5", motor_lag=np.float32("nan")), "motor_lag"),
}


@pytest.mark.parametrize("name", sorted(PYTHON_CASES))
def test_bad_python_values(name: str) -> None:
    call, argument = PYTHON_CASES[name]
    with pytest.raises((ValueError, TypeError)) as caught:
        call()
    message = str(caught.value)
    assert message.startswith(f"{argument}: "), message
    assert "\n" not in message and "--" not in message


def test_a_policy_takes_a_model_path_or_a_fitted_model() -> None:
    """``dsmp.Policy`` is given what ``dsmp.load`` and ``dsmp.fit`` give, or a path."""
    from_path = dsmp.Policy(str(MODEL))
    from_model = dsmp.Policy(dsmp.load(MODEL))
    assert np.allclose(from_path.target_position, from_model.target_position)


def test_api_quaternions_follow_the_command_lines_rule() -> None:
    """Every quaternion argument has ``--target-pose``'s rule (one helper): unit norm within
    0.01 is normalised, farther is refused with the same words, in the argument's name."""
    from dsmp.sim.reproduce import parse_pose

    policy = dsmp.load_policy(MODEL)
    calls = {"quaternion": lambda q: policy.twist([0.3, 0.0, 0.1], q),
             "target_quaternion": lambda q: dsmp.load_policy(MODEL, target_quaternion=q)}
    for name, call in calls.items():
        for q in ([5.0, 0.0, 0.0, 0.0], [0.001, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]):
            with pytest.raises(ValueError) as caught:
                call(q)
            assert str(caught.value).startswith(f"{name}: the quaternion ["), caught.value
        call([1.005, 0.0, 0.0, 0.0])  # typed with few digits: normalised
    with pytest.raises(ValueError, match=r"^quaternion: the quaternion \[5, 0, 0, 0\] has norm "
                       r"5, not 1 \(within 0.01\)"):
        policy.set_target([0.3, 0.0, 0.1], [5.0, 0.0, 0.0, 0.0])
    with pytest.raises(DsmpError, match=r"the quaternion 5,0,0,0 has norm 5, not 1 \(within "
                       r"0.01\)"):
        parse_pose("0.3,0,0.1,5,0,0,0", "--target-pose")
    learner = _fitted()  # of poses (N, 7)
    with pytest.raises(ValueError, match=r"^X: a pose's quaternions are not unit"):
        learner.predict([[0.3, 0.0, 0.2, 2.0, 0.0, 0.0, 0.0]])
    assert np.all(np.isfinite(learner.predict([[0.3, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0]])))


def test_dataset_stacked_names_the_arrays_it_takes() -> None:
    """``Dataset.stacked`` takes the names of the arrays a dataset holds: another name is a
    ValueError listing them (not an AttributeError), an array the dataset lacks too."""
    dataset = dsmp.load(CORPUS / "good" / "dataset.h5")
    with pytest.raises(ValueError, match=r"^state: 'banana' is not one of position, velocity,"):
        dataset.stacked("banana", "velocity")
    with pytest.raises(ValueError, match=r"^velocity: 3 is not one of position"):
        dataset.stacked("position", 3)
    assert dataset.stacked("position", "velocity").shape[1] == 6
    for demo in dataset.demos:
        demo.quaternion = None
    with pytest.raises(ValueError, match=r"^state: this dataset holds no 'quaternion' \(it has "
                       r"position, velocity, rotvec"):
        dataset.stacked("quaternion", "angular_velocity")


def test_api_messages_name_arguments_not_command_line_options(tmp_path: Path) -> None:
    """What the API raises names its arguments as a Python caller sets them (force=True,
    time_unit='ms', length_unit='mm', allow_implausible=True), never a command-line option;
    the command line keeps its own words (the corpus)."""
    good = CORPUS / "good"
    for name in ("dataset.h5", "model.h5", "rollout.h5"):
        shutil.copyfile(good / name, tmp_path / name)
    (tmp_path / "file").write_text("x", encoding="utf-8")
    model = dsmp.load(tmp_path / "model.h5")
    sweep = dsmp.reproduce(tmp_path / "model.h5", robot="none", starts=2, duration=0.2)
    calls = {
        "pass force=True to replace it": [
            lambda: dsmp.load(tmp_path / "dataset.h5").save(tmp_path / "dataset.h5"),
            lambda: model.save(tmp_path / "model.h5"),
            lambda: dsmp.load(tmp_path / "rollout.h5").save(tmp_path / "rollout.h5")],
        "a sweep is written as a folder of rollouts": [
            lambda: sweep.save(tmp_path / "file", force=True)],
        "use time_unit='ms'; or pass allow_implausible=True": [
            lambda: dsmp.ingest(CORPUS / "csv" / "time_in_ms.csv")],
        "use length_unit='mm' (in cm: length_unit='cm')": [
            lambda: dsmp.ingest(CORPUS / "csv" / "positions_in_mm.csv")],
        "give t (or dt) in seconds": [
            lambda: dsmp.MotionLearner().fit(_demos(), dt=10.0)],
    }
    for words, failing in calls.items():
        for call in failing:
            with pytest.raises(ValueError) as caught:
                call()
            message = str(caught.value)
            assert words in message and "--" not in message, message


def test_number_arguments_take_numbers_and_auto_one_spelling() -> None:
    """One rule for every number argument of the pipeline: a Python number, never its text
    (window='0.1' as reg_covar='1e-3'), and 'auto' spelt so (duration='AUTO' as
    components='AUTO'), each refused with the same words."""
    good = CORPUS / "good"
    calls = {
        "window": lambda v: dsmp.ingest(good / "demo.csv", window=v),
        "still_speed": lambda v: dsmp.ingest(good / "demo.csv", still_speed=v),
        "order": lambda v: dsmp.ingest(good / "demo.csv", order=v),
        "reg_covar": lambda v: dsmp.fit(good / "dataset.h5", reg_covar=v),
        "seed": lambda v: dsmp.fit(good / "dataset.h5", seed=v),
        "dt": lambda v: dsmp.reproduce(good / "model.h5", robot="none", dt=v),
    }
    for name, call in calls.items():
        with pytest.raises(ValueError, match=rf"^{name}: '2' is text, not a number; give "):
            call("2")
    for name, call in {
            "components": lambda v: dsmp.fit(good / "dataset.h5", components=v),
            "duration": lambda v: dsmp.reproduce(good / "model.h5", robot="none", duration=v),
    }.items():
        for text in ("AUTO", " auto", "2"):
            with pytest.raises(ValueError, match=rf"^{name}: '{text}' is text, not a number; "
                               "give 'auto' or "):
                call(text)
    with pytest.raises(ValueError, match=r"^duration: True; give 'auto' or a number"):
        dsmp.reproduce(good / "model.h5", robot="none", duration=True)
    assert dsmp.reproduce(good / "model.h5", robot="none", duration=0.2).attrs["dt"] > 0
