"""Stalls on the arm: detection, homing out of them, motor lag within the limits, outcomes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from dsmp.control.ik import JointSpace, QpIk, lagged_limit_theta, step_bounds
from dsmp.formats.model import read_model
from dsmp.formats.rollout import read_rollout
from dsmp.robots import load_robot
from dsmp.sim import reproduce as rp
from dsmp.sim.kinematics import ArmKinematics
from dsmp.sim.loop import LoopOptions, run, summary
from dsmp.sim.recovery import OUTCOMES, StallMonitor, jacobian_ratio, stall_cause
from dsmp.sim.scenario import scenario_from_dict

# a KATANA start of the 2x region (make bench-reproduce, start 10) from which the plain
# Eq. 9-10 step settles with motor 2 and 4 on their lower stops, the wrist on its upper ones
# (clipped into the limits, which the rounding to 4 digits may cross)
STALL_ROUNDED = np.array([-0.4546, 0.0465, 0.0101, -1.8589, 1.7453, 2.871])


@pytest.fixture(scope="module")
def katana(katana_position_model):
    policy = read_model(katana_position_model)
    kin = ArmKinematics(load_robot("katana"))
    target = rp.default_target(policy, "model")
    global STALL_START
    STALL_START = kin.clip(STALL_ROUNDED)
    return policy, kin, target


def test_the_plain_step_stalls_at_the_stops_and_says_which(katana) -> None:
    policy, kin, (tp, tq) = katana
    options = LoopOptions(duration=8.0, recovery="none")
    rollout = run(policy, kin, STALL_START, tp, tq, options)
    result = summary(rollout, options)
    assert not result["converged"] and result["final_position_error_m"] > 0.05
    assert result["outcome"] == "joint_stop", result["outcome"]
    stopped = {j["joint"] for j in result["outcome_detail"]["joints_at_stop"]}
    assert "katana_motor2_lift_joint" in stopped, stopped
    assert result["stalls"] and result["stalls"][0]["cause"] == "joint_stop"
    assert "homing" not in result["stalls"][0]  # recovery off: recorded, not acted on


def test_homing_gets_off_the_stops_and_the_ds_completes(katana) -> None:
    policy, kin, (tp, tq) = katana
    options = LoopOptions(duration=30.0)  # recovery="home" is the default
    rollout = run(policy, kin, STALL_START, tp, tq, options)
    result = summary(rollout, options)
    assert result["converged"] and result["outcome"] == "converged", result["outcome"]
    assert result["joint_limit_violations"] == 0 and result["qp_failures"] == 0
    homings = [s for s in result["stalls"] if s.get("homing")]
    assert homings and homings[0]["homing"] == "half" and homings[0]["target_reachable"]
    # the DS finished the motion: the last stall's homing ended before the arrival
    assert homings[-1]["time"] < result["converged_time_s"] - 0.1


def test_baselines_are_not_rescued(katana) -> None:
    """Homing is the QP's: the clip baseline keeps the paper's behaviour."""
    policy, kin, (tp, tq) = katana
    options = LoopOptions(duration=6.0, ik="clip")
    result = summary(run(policy, kin, STALL_START, tp, tq, options), options)
    assert not any(s.get("homing") for s in result["stalls"])


@pytest.mark.parametrize("lag", [0.05, 0.3])
def test_motor_lag_never_crosses_a_joint_limit(katana, lag: float) -> None:
    """The issue's case: --motor-lag 0.3 on the KATANA crossed limits by up to 1.1 degrees."""
    policy, kin, (tp, tq) = katana
    options = LoopOptions(duration=12.0, motor_lag=lag)
    for q0 in (STALL_START, rp.check_reachable(kin, *rp.to_world(tp, tq, *rp.relative_start(
            policy)), "start", np.random.default_rng(0))):
        rollout = run(policy, kin, q0, tp, tq, options)
        a = rollout.arrays()
        assert a["violations"].sum() == 0
        theta = np.array([kin.theta(q) for q in a["q"]])
        b = kin.joints.bounded
        assert np.all(theta[:, b] >= kin.joints.lower[b] - 1e-9)
        assert np.all(theta[:, b] <= kin.joints.upper[b] + 1e-9)


def test_lagged_bounds_keep_a_lagged_joint_inside_whatever_is_commanded() -> None:
    """Bang-bang commands at the step's bounds, behind a first-order lag: never outside."""
    n, dt, lag = 3, 0.002, 0.3
    joints = JointSpace(lower=-np.ones(n), upper=np.ones(n), velocity_limit=np.full(n, 4.0),
                        middle=np.zeros(n), bounded=np.ones(n, dtype=bool))
    rng = np.random.default_rng(0)
    theta, applied = np.zeros(n), np.zeros(n)
    a = dt / lag
    worst = 0.0
    for _ in range(20000):
        lower, upper = step_bounds(lagged_limit_theta(theta, applied, lag, dt), joints, dt)
        command = np.where(rng.random(n) < 0.5, lower, upper)
        applied = applied + a * (command - applied)
        theta = theta + dt * applied
        worst = max(worst, float(np.max(np.abs(theta))))
    assert worst <= 1.0 + 1e-9
    assert worst > 0.95  # the commands did push against the limits


def test_lagged_qp_stays_inside(katana) -> None:
    """The QP gets the lag-aware box through IkTask.limit_theta."""
    _, kin, _ = katana
    ik = QpIk(kin.joints, 0.002)
    from dsmp.control.ik import IkTask

    theta = kin.joints.upper - 0.05
    applied = np.full(kin.nv, 0.15)  # heading into the upper stops, still able to stop
    task = IkTask(np.eye(6), np.full(3, 1.0), np.zeros(3), np.eye(3), np.eye(3),
                  lagged_limit_theta(theta, applied, 0.3, 0.002))
    v = ik.solve(task, theta).velocity
    rest = theta + (0.3 - 0.002) * applied + 0.002 * v
    b = kin.joints.bounded
    assert np.all(rest[b] <= kin.joints.upper[b] + 1e-6), rest - kin.joints.upper


def test_an_unreachable_target_is_reported_as_such(sample_files) -> None:
    policy = read_model(sample_files["hoap3_grasp"]["model"])
    kin = ArmKinematics(load_robot("hoap3-arm"))
    tp, tq = rp.default_target(policy, "model")
    q0 = rp.check_reachable(kin, *rp.to_world(tp, tq, *rp.relative_start(policy)), "start",
                            np.random.default_rng(0))
    shift = scenario_from_dict({"event": [{"type": "target_shift", "time": 0.2,
                                           "displacement": [0.0, 0.0, 1.5]}]})
    options = LoopOptions(duration=4.0)
    result = summary(run(policy, kin, q0, tp, tq, options, shift), options)
    assert result["outcome"] == "unreachable", result["outcome"]
    assert result["outcome_detail"]["reach_miss_m"] > 0.5
    assert result["joint_limit_violations"] == 0


def test_out_of_time_while_approaching_is_a_timeout(katana) -> None:
    policy, kin, (tp, tq) = katana
    q0 = rp.check_reachable(kin, *rp.to_world(tp, tq, *rp.relative_start(policy)), "start",
                            np.random.default_rng(0))
    options = LoopOptions(duration=0.6)
    result = summary(run(policy, kin, q0, tp, tq, options), options)
    assert result["outcome"] == "timeout" and not result["stalls"]


def test_the_monitor_needs_no_progress_and_an_arm_standing_still() -> None:
    dt = 0.01
    monitor = StallMonitor.for_period(dt, 2e-3, math.radians(1), window=0.1)
    command = np.array([0.1, 0, 0, 0, 0, 0])
    x, r = np.array([0.3, 0.0, 0.0]), np.array([0.0, 0.0, 0.5])
    for _ in range(20):  # standing still though told to move: a stall
        monitor.observe(x, r, command)
    assert monitor.stalled()
    monitor.reset()
    for k in range(20):  # chattering on the spot: a stall too
        monitor.observe(x + (k % 2) * np.array([0.0, 1e-3, 0.0]), r, command)
    assert monitor.stalled()
    monitor.reset()
    for k in range(20):  # moving as told, sideways (the error does not fall): no stall
        monitor.observe(x + k * dt * np.array([0.0, 0.1, 0.0]), r, command)
    assert not monitor.stalled()
    monitor.reset()
    for k in range(20):  # standing still but the error falls (the target comes): no stall
        monitor.observe(x * 0.9**k, r, command)
    assert not monitor.stalled()
    monitor.reset()
    for _ in range(20):  # not told to move: no stall
        monitor.observe(x, r, np.zeros(6))
    assert not monitor.stalled()


def test_causes_name_the_stopped_joints_and_singularities() -> None:
    kin = ArmKinematics(load_robot("ur5"))
    q = kin.robot.q_middle.copy()
    q[1] = kin.joints.upper[1]
    cause, detail = stall_cause(kin, q, True)
    assert cause == "joint_stop"
    assert detail["joints_at_stop"][0]["side"] == "upper"
    assert detail["joints_at_stop"][0]["joint"] == kin.joint_names[1]
    stretched = np.zeros(kin.nq)  # UR5 at zero: arm stretched out, wrist aligned
    bent = np.array([0.0, -1.2, 1.5, -1.8, -1.5, 0.3])  # a working posture
    assert jacobian_ratio(kin, stretched, True) < 1e-6 < 1e-2 < jacobian_ratio(kin, bent, True)
    assert stall_cause(kin, stretched, True)[0] == "singular"


def test_sweep_and_evaluate_count_outcomes_by_cause(sample_files, tmp_path: Path,
                                                    capsys) -> None:
    model = sample_files["katana_brick"]["model"]
    out = tmp_path / "sweep"
    assert run_cli(["reproduce", model, "--robot", "katana", "--starts", "3",
                    "--duration", "0.3", "-o", out]) == 0
    err = capsys.readouterr().err
    report = json.loads((out / "summary.json").read_text())
    assert report["outcomes"] == {"timeout": 3} and report["reachable"] == 3, report
    assert "outcomes: timeout 3" in err
    assert all(set(OUTCOMES) >= {r["outcome"]} for r in report["rollouts"])
    assert run_cli(["evaluate", *sorted(out.glob("rollout_*.h5"))]) == 0
    text = capsys.readouterr().out
    assert "outcomes   timeout 3" in text and "why rollout_000.h5: timeout" in text.replace(
        str(out) + "/", "")
    _, attrs = read_rollout(out / "rollout_000.h5")
    assert attrs["summary"]["outcome"] == "timeout" and attrs["recovery"] == "home"


def test_resting_at_the_target_is_no_stall(sample_files, tmp_path, capsys) -> None:
    """--settle keeps the loop running at the target: the stall monitor must not take the
    arm's rest there for a stall and home it away (it drove a UR5 257 mm off after arriving).
    The line printed says when it converged, not how long it ran on."""
    out = tmp_path / "settled.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "ur5",
                    "--duration", "40", "--settle", "15", "-o", out]) == 0
    arrays, attrs = read_rollout(out)
    result = attrs["summary"]
    printed = capsys.readouterr()
    assert f"converged in {result['converged_time_s']:.2f} s" in printed.out + printed.err
    assert result["converged"]
    assert arrays["time"][-1] >= result["converged_time_s"] + 15 - 1e-9  # it did settle
    assert result["final_position_error_m"] <= 2e-3, result["stalls"]
    assert result["final_orientation_error_deg"] <= 1.0
    assert not [s for s in result["stalls"] if s["time"] > result["converged_time_s"]]
