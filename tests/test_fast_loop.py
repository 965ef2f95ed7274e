"""The compiled loop (dsmp.sim.fast_loop): the same rollout as the loop taken one step at a
time, the same solution as OSQP's, the same controller step as the one built of parts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsmp.api import Controller, Policy
from dsmp.formats.model import read_model
from dsmp.robots import load_robot, random_configuration
from dsmp.sim import reproduce as rp
from dsmp.sim.kinematics import ArmKinematics
from dsmp.sim.loop import LoopOptions, run, summary
from dsmp.sim.recovery import STALL_WINDOW
from dsmp.sim.scenario import EventClock, scenario_from_dict

# events at times that are no multiple of the control period, overlapping intervals, every
# kind the compiled stretches must stop for (and the noise they hand back to Python for)
EVENTS = {"name": "stretches", "event": [
    {"type": "target_motion", "time": 0.0103, "duration": 0.5071, "velocity": [0.02, 0, 0],
     "angular_velocity": [0, 0, 0.2]},
    {"type": "hold", "time": 0.3001, "duration": 0.1},
    {"type": "push", "time": 0.7003, "displacement": [0.01, 0.0, -0.01],
     "rotation": [0.0, 0.0, 0.1]},
    {"type": "target_shift", "time": 0.9, "displacement": [0.01, 0.01, 0.0]},
    {"type": "sensor_noise", "time": 1.2, "duration": 0.2, "position_std": 0.001,
     "angle_std": 0.01},
    {"type": "joint_push", "time": 1.5, "joint": 1, "delta": 0.05},
]}


@pytest.fixture(scope="module")
def katana_model(sample_files):
    return read_model(sample_files["katana_brick"]["model"])


def _start(kin: ArmKinematics, policy, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    q0 = random_configuration(kin.robot, np.random.default_rng(seed), 0.2)
    p, quat, _ = kin.pose_and_jacobian(q0)
    tp, tq = rp.target_for_start(p, quat, *rp.relative_start(policy))
    return q0, tp, tq


def _both(policy, kin, q0, tp, tq, scenario=None, **options):
    stretched = run(policy, kin, q0, tp, tq, LoopOptions(**options), scenario)
    stepwise = run(policy, kin, q0, tp, tq, LoopOptions(stretches=False, **options), scenario)
    return stretched, stepwise


def _assert_same(a, b) -> None:
    arrays_a, arrays_b = a.arrays(), b.arrays()
    for key in arrays_a:
        if key != "qp_time":
            np.testing.assert_array_equal(arrays_a[key], arrays_b[key], err_msg=key)
    assert (a.outcome, a.converged_time, a.events) == (b.outcome, b.converged_time, b.events)
    if a.converged_time is not None:  # converged means both errors within the tolerances
        at = int(np.searchsorted(arrays_a["time"], a.converged_time))
        assert np.linalg.norm(arrays_a["rel_position"][at]) <= LoopOptions().position_tolerance
        assert np.linalg.norm(arrays_a["rel_rotvec"][at]) <= LoopOptions().orientation_tolerance
    assert [s["time"] for s in a.stalls] == [s["time"] for s in b.stalls]


@pytest.mark.parametrize("robot, options", [
    ("ur5", {}),
    ("panda", {"motor_lag": 0.05}),
    ("katana", {"coupling": "sequential"}),
    ("kinova", {"settle": 0.3, "seed": 4}),
])
def test_stretches_give_the_rollout_of_single_steps(katana_model, robot: str,
                                                    options: dict) -> None:
    kin = ArmKinematics(load_robot(robot))
    q0, tp, tq = _start(kin, katana_model, 2)
    scenario = scenario_from_dict(EVENTS, "test")
    stretched, stepwise = _both(katana_model, kin, q0, tp, tq, scenario, duration=4.0,
                                **options)
    _assert_same(stretched, stepwise)
    assert len(stretched.events) == len(EVENTS["event"])
    # the stretches ran: far fewer steps were timed one by one than were taken
    assert len(stretched.step_time) < 0.5 * len(stretched.time)
    assert len(stepwise.step_time) == len(stepwise.time)


def test_a_stall_and_its_homing_are_the_same_in_stretches(katana_position_model) -> None:
    """The KATANA start of test_recovery that stalls at its stops: the compiled monitor sees
    the stall at the same step, Python homes, the DS takes over again."""
    from test_recovery import STALL_ROUNDED

    policy = read_model(katana_position_model)
    kin = ArmKinematics(load_robot("katana"))
    tp, tq = rp.default_target(policy, "model")
    stretched, stepwise = _both(policy, kin, kin.clip(STALL_ROUNDED), tp, tq, duration=8.0)
    assert stretched.stalls and stretched.stalls[0].get("homing")
    assert stretched.stalls[0]["time"] >= STALL_WINDOW
    _assert_same(stretched, stepwise)


def test_the_active_set_solution_is_osqp_s(katana_model) -> None:
    """The default exact solver and OSQP (tolerance 1e-7) steer the arm the same way."""
    kin = ArmKinematics(load_robot("ur5"))
    q0, tp, tq = _start(kin, katana_model, 1)
    ours = run(katana_model, kin, q0, tp, tq, LoopOptions(duration=8.0))
    peer = run(katana_model, kin, q0, tp, tq, LoopOptions(duration=8.0, qp_solver="osqp"))
    a, b = ours.arrays(), peer.arrays()
    n = min(len(a["q"]), len(b["q"]))
    assert n > 1000
    assert np.max(np.abs(a["q"][:n] - b["q"][:n])) < 1e-4
    assert abs(len(a["q"]) - len(b["q"])) <= 5  # the same arrival, to a few steps
    assert ours.outcome == peer.outcome == "converged"
    s = summary(ours, LoopOptions(duration=8.0))
    assert s["qp_failures"] == 0 and s["joint_limit_violations"] == 0
    assert s["qp_time_us"]["p50"] is None  # every step in a compiled stretch: none timed alone
    assert 0 < s["loop_step_us"] < 1e4


def test_the_compiled_controller_step_is_the_step_of_parts(katana_model) -> None:
    """dsmp.Controller's one-call step against the same step assembled from the policy's
    twist and the OSQP QP, along a rollout of the compiled controller."""
    fast = Controller(Policy(katana_model), robot="panda", dt=0.002, motor_lag=0.03)
    parts = Controller(Policy(katana_model), robot="panda", dt=0.002, motor_lag=0.03,
                       qp_solver="osqp")
    kin = fast.kinematics
    q = random_configuration(kin.robot, np.random.default_rng(5), 0.2)
    applied = np.zeros(fast.nv)
    worst = 0.0
    for _ in range(300):
        v = fast.step(q, applied)
        w = parts.step(q, applied)
        assert fast.last_ok and parts.last_ok
        worst = max(worst, float(np.max(np.abs(v - w))))
        applied = applied + (0.002 / 0.03) * (v - applied)
        q = fast.integrate(q, applied)
        lower, upper = kin.joints.lower, kin.joints.upper
        theta = kin.theta(q)
        assert np.all((theta >= lower - 1e-9) & (theta <= upper + 1e-9))
    assert worst < 1e-4, worst


def test_a_non_finite_configuration_is_refused(katana_model) -> None:
    controller = Controller(Policy(katana_model), robot="ur5")
    with pytest.raises(ValueError, match="finite"):
        controller.step(np.full(controller.nq, np.nan))


def test_the_event_clock_says_when_the_events_next_change() -> None:
    clock = EventClock(scenario_from_dict(EVENTS, "test"))
    clock.advance(0.0)
    assert clock.next_change() == pytest.approx(0.0103)
    clock.advance(0.02)  # the motion runs until 0.5174; the hold starts at 0.3001
    assert clock.next_change() == pytest.approx(0.3001)
    clock.advance(0.35)
    assert clock.next_change() == pytest.approx(0.4001)
    clock.advance(1.6)
    assert math.isinf(clock.next_change())


def test_reproduce_prints_its_summary_as_json(sample_files, tmp_path, capsys) -> None:
    """--format json: the rollout's summary on stdout (a sweep: its summary.json), the file
    written as without it."""
    import json

    from conftest import run_captured

    model = sample_files["katana_brick"]["model"]
    out = tmp_path / "r.h5"
    code, stdout, stderr = run_captured(["reproduce", model, "--robot", "katana", "--duration",
                                         "6", "--format", "json", "-o", out], capsys)
    assert code == 0 and out.exists() and "wrote" in stderr
    result = json.loads(stdout)
    assert result["file"] == str(out) and result["outcome"] == "converged"
    assert result["joint_limit_violations"] == 0 and result["loop_step_us"] > 0
    code, stdout, _ = run_captured(["reproduce", model, "--robot", "katana", "--duration", "6",
                                    "--starts", "2", "--jobs", "1", "--format", "json", "-o",
                                    tmp_path / "sweep"], capsys)
    assert code == 0
    report = json.loads(stdout)
    assert report == json.loads((tmp_path / "sweep" / "summary.json").read_text())
    assert report["starts"] == 2 and len(report["rollouts"]) == 2


def test_a_stretch_ends_only_when_the_orientation_is_there_too(katana_model) -> None:
    """The hand starts at the target's position, turned 0.3 rad from its orientation: the
    compiled stretch must keep going until the (coupled) orientation has arrived as well."""
    from dsmp.rotations import quat_multiply, rotvec_to_quat

    kin = ArmKinematics(load_robot("ur5"))
    q0 = random_configuration(kin.robot, np.random.default_rng(7), 0.2)
    p, quat, _ = kin.pose_and_jacobian(q0)
    tq = quat_multiply(rotvec_to_quat(np.array([0.0, 0.0, 0.3])), quat)
    stretched, stepwise = _both(katana_model, kin, q0, p, tq, duration=6.0)
    assert stretched.converged_time is not None and stretched.converged_time > 0.1
    _assert_same(stretched, stepwise)


def test_stretches_cut_into_chunks_give_the_same_rollout(katana_model, monkeypatch) -> None:
    """A long stretch is run in chunks (its recording is allocated up front): chunks of 7
    steps give the rollout of one call per step."""
    from dsmp.sim import fast_loop

    monkeypatch.setattr(fast_loop, "STRETCH_STEPS", 7)
    kin = ArmKinematics(load_robot("ur5"))
    q0, tp, tq = _start(kin, katana_model, 3)
    stretched, stepwise = _both(katana_model, kin, q0, tp, tq,
                                scenario_from_dict(EVENTS, "test"), duration=2.0)
    _assert_same(stretched, stepwise)


def test_the_ideal_end_effector_runs_compiled_stretches_too(katana_model) -> None:
    """The ideal end effector (the DS alone, J = I) in stretches and step by step, and against
    the NumPy reference loop."""
    from dsmp.sim.kinematics import IdealEndEffector

    kin = IdealEndEffector()
    tp, tq = rp.default_target(katana_model, "model")
    sp, sq = rp.to_world(tp, tq, *rp.relative_start(katana_model))
    q0 = np.concatenate([sp, sq])
    scenario = scenario_from_dict(EVENTS, "test")
    stretched, stepwise = _both(katana_model, kin, q0, tp, tq, scenario, duration=6.0)
    _assert_same(stretched, stepwise)
    assert stretched.outcome == "converged"
    assert len(stretched.step_time) < 0.5 * len(stretched.time)
    reference = run(katana_model, kin, q0, tp, tq, LoopOptions(duration=6.0, compiled=False),
                    scenario)
    a, b = stretched.arrays(), reference.arrays()
    assert len(a["q"]) == len(b["q"])
    np.testing.assert_allclose(a["q"], b["q"], atol=1e-8)
