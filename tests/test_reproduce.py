"""Closed-loop reproduction: the loop, the IK, perturbations, rollout files, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_cli

from dsmp.control.ik import ClipIk, IkTask, JointSpace, QpIk
from dsmp.formats.model import read_model
from dsmp.formats.rollout import read_rollout
from dsmp.robots import load_robot, random_configuration
from dsmp.sim.kinematics import ArmKinematics, IdealEndEffector
from dsmp.sim.loop import LoopOptions, run, summary

SCENARIOS = ROOT / "sample_data" / "scenarios"


def target_for(kin, q_start: np.ndarray, policy) -> tuple[np.ndarray, np.ndarray]:
    """A target placing the robot's start pose at the demonstrations' mean start."""
    from dsmp.sim import reproduce as rp

    p, quat, _ = kin.pose_and_jacobian(q_start)
    return rp.target_for_start(p, quat, *rp.relative_start(policy))


@pytest.fixture(scope="module")
def katana_policy(sample_files):
    return read_model(sample_files["katana_brick"]["model"])


def test_ideal_end_effector_follows_the_ds_to_the_target(katana_policy) -> None:
    kin = IdealEndEffector()
    q0 = np.array([0.4, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0])
    tp, tq = target_for(kin, q0, katana_policy)
    options = LoopOptions(duration=12.0)
    result = summary(run(katana_policy, kin, q0, tp, tq, options), options)
    assert result["converged"], result
    assert result["final_position_error_m"] <= 2e-3
    assert result["final_orientation_error_deg"] <= 1.0


@pytest.mark.parametrize("solver", ["osqp", "daqp"])
def test_ur5_reaches_the_target_within_limits(katana_policy, solver: str) -> None:
    kin = ArmKinematics(load_robot("ur5"))
    q0 = random_configuration(kin.robot, np.random.default_rng(1), 0.2)
    tp, tq = target_for(kin, q0, katana_policy)
    options = LoopOptions(duration=12.0, qp_solver=solver)
    rollout = run(katana_policy, kin, q0, tp, tq, options)
    result = summary(rollout, options)
    assert result["converged"], result
    assert result["joint_limit_violations"] == 0 and result["qp_failures"] == 0
    assert np.all(np.isfinite(rollout.arrays()["v"]))


def test_ik_solvers_stop_at_joint_limits() -> None:
    """One joint asked to run into its limit: the QP stops at the bound, inside; the velocity
    it sends along the limit is zero, and a joint already at the limit can leave it."""
    n = 3
    joints = JointSpace(lower=-np.ones(n), upper=np.ones(n), velocity_limit=np.full(n, 5.0),
                        middle=np.zeros(n), bounded=np.ones(n, bool))
    dt = 0.01
    task = IkTask(np.vstack([np.eye(3), np.zeros((3, 3))]), np.array([2.0, 0.0, 0.0]),
                  np.zeros(3), np.eye(3) * 100, np.zeros((3, 3)))
    theta = np.array([0.99, 0.0, 0.0])
    for ik in (QpIk(joints, dt), ClipIk(joints, dt)):
        v = ik.solve(task, theta).velocity
        assert theta[0] + v[0] * dt <= 1.0 + 1e-12
    back = IkTask(task.jacobian, np.array([-1.0, 0, 0]), np.zeros(3), task.linear_weight,
                  task.angular_weight)
    assert QpIk(joints, dt).solve(back, np.array([1.0, 0, 0])).velocity[0] < 0


def test_a_failed_qp_falls_back_to_zero_velocity() -> None:
    joints = JointSpace(lower=-np.ones(2), upper=np.ones(2), velocity_limit=np.ones(2),
                        middle=np.zeros(2), bounded=np.ones(2, bool))
    task = IkTask(np.full((6, 2), np.nan), np.ones(3), np.zeros(3), np.eye(3), np.zeros((3, 3)))
    result = QpIk(joints, 0.01).solve(task, np.zeros(2))
    assert not result.ok and np.array_equal(result.velocity, np.zeros(2))


def test_reproduce_cli_records_a_scenario(sample_files, tmp_path: Path) -> None:
    out = tmp_path / "rollout.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "none",
                    "--scenario", SCENARIOS / "mixed.toml", "--duration", "12", "-o", out]) == 0
    arrays, attrs = read_rollout(out)
    assert attrs["format"] == "dsmp-rollout" and attrs["robot"] == "none"
    assert attrs["position_tolerance"] == LoopOptions().position_tolerance  # what "converged"
    assert attrs["orientation_tolerance"] == LoopOptions().orientation_tolerance  # meant
    applied = {e["type"] for e in attrs["events"]}
    assert applied == {e["type"] for e in attrs["scenario"]["event"]}
    assert attrs["summary"]["converged"], attrs["summary"]
    assert arrays["q"].shape[0] == arrays["time"].shape[0] == attrs["summary"]["steps"]
    assert np.all(np.isfinite(arrays["v"]))
    # each push records what the hand underwent: on the ideal end effector, what was asked
    for e in attrs["events"]:
        if e["type"] == "push":
            np.testing.assert_allclose(e["realised_displacement"], e["displacement"],
                                       atol=1e-12)
            np.testing.assert_allclose(e["realised_rotation"], e["rotation"], atol=1e-9)
    # deterministic: the same inputs give the same arrays (solver timings aside)
    again = tmp_path / "again.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "none",
                    "--scenario", SCENARIOS / "mixed.toml", "--duration", "12", "-o", again]) == 0
    arrays2, _ = read_rollout(again)
    for key in arrays:
        if key != "qp_time":
            np.testing.assert_array_equal(arrays[key], arrays2[key], err_msg=key)


@pytest.fixture(scope="module")
def position_only_model(sample_files, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("po") / "position.h5"
    assert run_cli(["fit", sample_files["katana_brick"]["dataset"], "--only", "position",
                    "--components", "4", "-o", path]) == 0
    return path


def bad_toml(tmp_path: Path) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text('[[event]]\ntype = "shove"\ntime = 1.0\n')
    return path


@pytest.mark.parametrize(
    ("extra", "phrases"),
    [
        (["--robot", "r2d2"], ["unknown robot", "katana"]),
        (["--robot", "missing.urdf", "--ee-frame", "tool"], ["missing.urdf"]),
        (["--robot", "ur5", "--ee-frame", "nose"], ["nose", "tool0"]),
        (["--robot", "ur5", "--start-q", "9,0,0,0,0,0"], ["outside the joint limits", "joint 0"]),
        (["--robot", "ur5", "--start-q", "0,0"], ["nq = 6"]),
        (["--robot", "ur5", "--target-pose", "3,0,0,1,0,0,0"], ["out of reach", "mm"]),
        (["--robot", "none", "--scenario", "BAD"], ["bad.toml", "shove"]),
        (["--robot", "none", "--scenario", "BAD", "--perturb", "random"], ["not both"]),
        (["--robot", "katana", "--qp-solver", "magic"], ["magic", "osqp"]),
        (["--robot", "none", "--dt", "0"], ["--dt"]),
        (["--robot", "katana", "--motor-lag", "inf"], ["--motor-lag", "not a finite number"]),
        (["--robot", "none", "--duration", "inf"], ["--duration", "positive, finite", "auto"]),
        (["--robot", "none", "--dt", "1e-300"], ["--dt", ">= 1e-05"]),
        (["--robot", "none", "--dt", "0.001", "--duration", "1e6"], ["1e+09 steps", "lower"]),
        (["--robot", "none", "--duration", "soon"], ["seconds or 'auto'", "soon"]),
        (["--robot", "none", "--pos-tol", "0"], ["--pos-tol", ">= 1e-09"]),
        (["--robot", "none", "--ori-tol", "nan"], ["--ori-tol", "finite"]),
        (["--robot", "none", "--settle", "-1"], ["--settle"]),
        (["--robot", "none", "--recovery", "pray"], ["--recovery", "home"]),
    ],
)
def test_reproduce_bad_input(sample_files, tmp_path: Path, capsys, extra, phrases) -> None:
    out = tmp_path / "rollout.h5"
    extra = [str(bad_toml(tmp_path)) if a == "BAD" else a for a in extra]
    code = run_cli(["reproduce", sample_files["katana_brick"]["model"], *extra, "-o", out])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and err[0].startswith("error:"), err
    for phrase in phrases:
        assert phrase in err[0], err[0]
    assert not out.exists() and not list(tmp_path.glob(".rollout.h5.*"))


def test_model_without_orientation_says_how_to_go_position_only(position_only_model, tmp_path,
                                                                capsys) -> None:
    out = tmp_path / "r.h5"
    assert run_cli(["reproduce", position_only_model, "--robot", "none", "-o", out]) != 0
    err = capsys.readouterr().err
    assert "--position-only" in err and "position.h5" in err and not out.exists()
    assert run_cli(["reproduce", position_only_model, "--robot", "none", "--position-only",
                    "--duration", "12", "-o", out]) == 0
    _, attrs = read_rollout(out)
    assert attrs["summary"]["final_position_error_m"] <= 2e-3


def test_rollout_and_scenarios_match_their_schemas(sample_files, tmp_path: Path) -> None:
    from dsmp.validate import validate_file

    out = tmp_path / "rollout.h5"
    assert run_cli(["reproduce", sample_files["hoap3_grasp"]["model"], "--robot", "hoap3-arm",
                    "--scenario", SCENARIOS / "hold.toml", "-o", out]) == 0
    assert validate_file(out) == "dsmp-rollout"
    _, attrs = read_rollout(out)
    summary_ = attrs["summary"]
    assert summary_["converged"] and summary_["joint_limit_violations"] == 0, summary_
    for toml in SCENARIOS.glob("*.toml"):
        assert validate_file(toml) == "scenario"


def test_reproduce_from_seeded_starts_in_the_region(sample_files, tmp_path: Path) -> None:
    import json

    out = tmp_path / "sweep"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "none",
                    "--starts", "2", "--region", "2.0", "--seed", "2", "--duration", "40",
                    "-o", out]) == 0
    report = json.loads((out / "summary.json").read_text())
    assert report["converged"] == 2 and report["joint_limit_violations"] == 0, report
    assert sorted(p.name for p in out.glob("rollout_*.h5")) == ["rollout_000.h5",
                                                                "rollout_001.h5"]
    starts = [read_rollout(out / r["file"])[0]["rel_position"][0] for r in report["rollouts"]]
    assert not np.allclose(starts[0], starts[1])  # different seeded starts
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "none",
                    "--starts", "2", "--start-q", "0,0,0,1,0,0,0", "-o", tmp_path / "x"]) != 0


def test_coupled_reaches_the_target_sooner_than_sequential(sample_files) -> None:
    """The paper's claim (§V): orienting while transporting is faster than one after the other."""
    from dsmp.sim import reproduce as rp

    policy = read_model(sample_files["katana_brick"]["model"])
    kin, _ = rp.load_kinematics("katana", None)
    tp, tq = rp.default_target(policy, "model")
    sp, sq = rp.to_world(tp, tq, *rp.relative_start(policy))
    q0 = rp.check_reachable(kin, sp, sq, "start", np.random.default_rng(0))
    times = {}
    for coupling in ("coupled", "sequential"):
        options = LoopOptions(duration=20.0, coupling=coupling)
        times[coupling] = summary(run(policy, kin, q0, tp, tq, options), options)[
            "converged_time_s"]
    assert times["coupled"] is not None, times
    assert times["sequential"] is None or times["coupled"] < times["sequential"], times


def test_clipped_joint_sticks_to_its_limit_and_the_qp_leaves_it(sample_files, tmp_path) -> None:
    """The paper's argument (§V-A): a joint merely set to its boundary sticks there; the QP
    with hard limits and centering leaves the stop and completes the task (the paper's model,
    fitted by the CLI as the README's tutorial does: its orientation DS drives the wrist on
    into the stop)."""
    model = tmp_path / "paper-model.h5"
    assert run_cli(["fit", sample_files["katana_brick"]["dataset"], "--orientation", "rotvec",
                    "--stability", "global", "--select", "bic", "--orientation-coupling",
                    "none", "--background", "0", "--seed", "1", "-o", model]) == 0
    scenario = SCENARIOS / "joint_limit.toml"
    kin = ArmKinematics(load_robot("katana"))
    lower = kin.joints.lower[4]
    results = {}
    for ik in ("clip", "qp"):
        out = tmp_path / f"{ik}.h5"
        assert run_cli(["reproduce", model, "--robot", "katana", "--scenario", scenario,
                        "--ik", ik, "--duration", "20", "-o", out]) == 0
        arrays, attrs = read_rollout(out)
        after = arrays["time"] > 1.0
        at_stop = np.abs(arrays["q"][after, 4] - lower) < 1e-6
        results[ik] = (float(at_stop.mean()), attrs["summary"])
    clip_stuck, clip = results["clip"]
    qp_stuck, qp = results["qp"]
    assert clip_stuck > 0.8 and not clip["converged"], results["clip"]
    assert clip["final_position_error_m"] > 0.01
    assert qp_stuck < 0.05 and qp["converged"], results["qp"]
    assert qp["joint_limit_violations"] == 0 and clip["joint_limit_violations"] == 0


@pytest.mark.parametrize("robot", ["katana", "ur5", "panda", "kinova"])
def test_every_perturbation_type_on_every_arm(sample_files, tmp_path, robot: str) -> None:
    """The mixed scenario (push, joint push, target shift and motion, hold, sensor noise) from
    the demonstrations' start, at the recorded target (katana) or one placed in the arm's
    workspace (--target-pose auto): 2 mm / 1 degree, no limit crossed, no QP fallback.  The
    full study (20 region starts x each type, bench/reproduce_study.py) is make bench-reproduce.
    """
    out = tmp_path / "r.h5"
    target = [] if robot == "katana" else ["--target-pose", "auto"]
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", robot,
                    *target, "--scenario", SCENARIOS / "mixed.toml", "--duration", "30",
                    "-o", out]) == 0
    arrays, attrs = read_rollout(out)
    result = attrs["summary"]
    assert result["converged"], result
    assert result["final_position_error_m"] <= 2e-3
    assert result["final_orientation_error_deg"] <= 1.0
    assert result["joint_limit_violations"] == 0 and result["qp_failures"] == 0, result
    assert arrays["violations"].sum() == 0 and np.all(np.isfinite(arrays["v"]))
    assert {e["type"] for e in attrs["events"]} == {"push", "joint_push", "target_shift",
                                                    "target_motion", "hold", "sensor_noise"}


def test_overlapping_interval_events_add_up(katana_policy) -> None:
    """Two target motions at once move the target by the sum of their velocities."""
    from dsmp.sim.scenario import scenario_from_dict

    scenario = scenario_from_dict({"event": [
        {"type": "target_motion", "time": 0.1, "duration": 0.2, "velocity": [0.05, 0.0, 0.0]},
        {"type": "target_motion", "time": 0.2, "duration": 0.2, "velocity": [0.0, 0.05, 0.0]},
    ]}, "overlap")
    kin = IdealEndEffector()
    q0 = np.array([0.4, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0])
    tp, tq = target_for(kin, q0, katana_policy)
    options = LoopOptions(duration=0.5, dt=0.01)
    rollout = run(katana_policy, kin, q0, tp, tq, options, scenario)
    moved = rollout.arrays()["target_position"][-1] - tp
    np.testing.assert_allclose(moved, [0.05 * 0.2, 0.05 * 0.2, 0.0], atol=0.05 * 0.011)


def test_a_push_the_arm_cannot_make_is_reported_as_made(sample_files, tmp_path: Path) -> None:
    """A 34 deg turn of the 5-DOF KATANA's hand about an axis it cannot turn about alone: the
    IK moves the hand as near as it can; evaluate reports the push asked and the push made."""
    scenario = tmp_path / "turn.toml"
    scenario.write_text('[[event]]\ntype = "push"\ntime = 1.8\nrotation = [0.0, 0.6, 0.0]\n')
    out, metrics = tmp_path / "turn.h5", tmp_path / "turn.json"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "katana",
                    "--scenario", scenario, "--duration", "2.5", "-o", out]) == 0
    assert run_cli(["evaluate", out, "-o", metrics]) == 0
    size = json.loads(metrics.read_text())["rollouts"][0]["events"][0]["size"]
    assert size["rotation_deg"] == pytest.approx(math.degrees(0.6))
    assert 1.0 < size["realised_rotation_deg"] < size["rotation_deg"] - 5.0, size
    assert size["realised_displacement_m"] > 0.005, size  # and moved the hand to do it
