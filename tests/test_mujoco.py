"""``dsmp reproduce --simulator mujoco``: the simulated arm converges under pushes, keeps its
joints within the URDF limits, records torques and forces; the kinematic loop is untouched."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import ROOT, run_cli

from dsmp.formats.rollout import read_rollout
from dsmp.robots import load_robot
from dsmp.rotations import Array
from dsmp.sim.kinematics import ArmKinematics

pytest.importorskip("mujoco")

SCENARIOS = ROOT / "sample_data" / "scenarios"


@pytest.fixture(scope="module")
def pushed(sample_files, tmp_path_factory) -> dict[str, Path]:
    """The sample task from its demonstrations' start on the UR5 and the Panda, pushed."""
    out = {}
    base = tmp_path_factory.mktemp("mujoco")
    for robot in ("ur5", "panda"):
        path = base / f"{robot}.h5"
        assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", robot,
                        "--target-pose", "auto", "--scenario", SCENARIOS / "push.toml",
                        "--simulator", "mujoco", "-o", path]) == 0
        out[robot] = path
    return out


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_the_pushed_arm_converges_within_its_limits(pushed, robot: str) -> None:
    arrays, attrs = read_rollout(pushed[robot])
    summary = attrs["summary"]
    assert summary["converged"] and summary["outcome"] == "converged", summary
    assert summary["final_position_error_m"] <= 2e-3
    assert summary["final_orientation_error_deg"] <= 1.0
    assert summary["joint_limit_violations"] == 0 and summary["qp_failures"] == 0
    assert {e["type"] for e in attrs["events"]} == {"push"}
    # both pushes were physical: an impulse on the hand, in the record and in the arrays
    pushes = attrs["simulator_settings"]["perturbations"]
    assert [p["type"] for p in pushes] == ["push", "push"]
    assert all(np.linalg.norm(p["impulse_Ns"]) > 0.1 for p in pushes)
    assert np.count_nonzero(np.abs(arrays["external_force"]).sum(axis=1)) > 0
    # the commanded motion and the measured one within the URDF limits, everything finite
    kin = ArmKinematics(load_robot(robot))
    j = kin.joints
    for key in ("q_command", "q"):
        theta = np.array([kin.theta(q) for q in arrays[key]])
        b = j.bounded
        assert np.all(theta[:, b] >= j.lower[b]) and np.all(theta[:, b] <= j.upper[b]), key
    for key, value in arrays.items():
        assert np.all(np.isfinite(value)), key


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_torques_and_the_simulator_are_recorded(pushed, robot: str) -> None:
    import mujoco

    arrays, attrs = read_rollout(pushed[robot])
    n, nv = len(arrays["time"]), load_robot(robot).nv
    assert arrays["torque"].shape == (n, nv) and arrays["v_command"].shape == (n, nv)
    assert arrays["contact_force"].shape == (n,) and arrays["external_force"].shape == (n, 6)
    assert attrs["simulator"] == "mujoco"
    described = attrs["simulator_settings"]
    assert described["version"] == mujoco.__version__
    assert described["settings"]["timestep"] < attrs["dt"]  # physics at its own, finer step
    limits = np.array([joint["effort_limit"] for joint in described["joints"]])
    assert np.all(np.abs(arrays["torque"]) <= limits * (1 + 1e-9))
    assert np.max(np.abs(arrays["torque"])) > 1.0  # gravity alone needs torque
    summary = attrs["summary"]
    assert summary["simulator"] == "mujoco"
    np.testing.assert_allclose(summary["torque_peak_nm"], np.abs(arrays["torque"]).max(axis=0))
    assert 0 < summary["torque_peak_fraction"] <= 1.0 + 1e-9
    from dsmp.validate import validate_file

    assert validate_file(pushed[robot]) == "dsmp-rollout"


def test_evaluate_plot_and_report_read_a_simulated_rollout(pushed, sample_files, tmp_path,
                                                           capsys) -> None:
    metrics = tmp_path / "metrics.json"
    assert run_cli(["evaluate", pushed["ur5"], "--dataset", sample_files["katana_brick"][
        "dataset"], "--format", "json", "-o", metrics]) == 0
    import json

    report = json.loads(metrics.read_text())
    text = json.dumps(report)
    assert "min_margin_rad" in text
    # the margin reported is the one the measured joints reached
    arrays, _ = read_rollout(pushed["ur5"])
    kin = ArmKinematics(load_robot("ur5"))
    theta = np.array([kin.theta(q) for q in arrays["q"]])
    reached = float(np.min(np.minimum(theta - kin.joints.lower, kin.joints.upper - theta)))

    def margins(node):
        if isinstance(node, dict):
            for k, v in node.items():
                if k == "min_margin_rad" and v is not None:
                    yield v
                yield from margins(v)
        elif isinstance(node, list):
            for v in node:
                yield from margins(v)

    assert any(abs(m - reached) < 1e-9 for m in margins(report)), (reached, report)
    figures = tmp_path / "figures"
    assert run_cli(["plot", pushed["ur5"], "--dataset", sample_files["katana_brick"]["dataset"],
                    "-o", figures]) == 0
    assert list(figures.glob("*_joints.png"))
    task = tmp_path / "task"
    task.mkdir()
    (task / "rollout.h5").write_bytes(pushed["ur5"].read_bytes())
    (task / "metrics.json").write_bytes(metrics.read_bytes())
    for f in figures.glob("*.png"):
        (task / f.name).write_bytes(f.read_bytes())
    assert run_cli(["report", task, "-o", tmp_path / "report.html"]) == 0


def test_a_hold_is_a_constraint_and_a_joint_push_a_torque(sample_files, tmp_path) -> None:
    scenario = tmp_path / "hold.toml"
    scenario.write_text('[[event]]\ntype = "hold"\ntime = 0.5\nduration = 0.4\n\n'
                        '[[event]]\ntype = "joint_push"\ntime = 1.5\njoint = 1\ndelta = 0.1\n')
    out = tmp_path / "r.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "ur5",
                    "--target-pose", "auto", "--scenario", scenario, "--simulator", "mujoco",
                    "-o", out]) == 0
    arrays, attrs = read_rollout(out)
    t = arrays["time"]
    held = (t >= 0.55) & (t < 0.9)  # the hold, once the joints have stopped
    moved = np.abs(np.diff(arrays["q"][held], axis=0)).max()
    assert moved < 1e-4, moved
    free = (t >= 0.2) & (t < 0.45)
    assert np.abs(np.diff(arrays["q"][free], axis=0)).max() > 10 * moved
    pushes = attrs["simulator_settings"]["perturbations"]
    assert pushes[0]["type"] == "joint_push" and pushes[0]["impulse_Nms"] > 0
    assert attrs["summary"]["converged"] and attrs["summary"]["joint_limit_violations"] == 0


def test_a_simulated_rollout_is_deterministic(pushed, sample_files, tmp_path) -> None:
    again = tmp_path / "again.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "ur5",
                    "--target-pose", "auto", "--scenario", SCENARIOS / "push.toml",
                    "--simulator", "mujoco", "-o", again]) == 0
    first, _ = read_rollout(pushed["ur5"])
    second, _ = read_rollout(again)
    for key in first:
        if key != "qp_time":
            np.testing.assert_array_equal(first[key], second[key], err_msg=key)


def test_a_sweep_runs_on_the_simulated_arm(sample_files, tmp_path) -> None:
    out = tmp_path / "sweep"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "panda",
                    "--target-pose", "auto", "--starts", "2", "--jobs", "1", "--simulator",
                    "mujoco", "-o", out]) == 0
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary["converged"] == 2 and summary["joint_limit_violations"] == 0
    _, attrs = read_rollout(out / "rollout_000.h5")
    assert attrs["simulator"] == "mujoco"


def test_the_kinematic_rollout_is_what_it_was(sample_files, tmp_path) -> None:
    """The default is the kinematic loop, and naming it changes nothing (the arrays of the
    same run equal, no simulator attributes or arrays added)."""
    paths = []
    for extra in ([], ["--simulator", "kinematic"]):
        path = tmp_path / f"k{len(extra)}.h5"
        assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "ur5",
                        "--target-pose", "auto", "--scenario", SCENARIOS / "push.toml",
                        *extra, "-o", path]) == 0
        paths.append(path)
    (a, attrs_a), (b, attrs_b) = read_rollout(paths[0]), read_rollout(paths[1])
    assert attrs_a["summary"]["converged_time_s"] == attrs_b["summary"]["converged_time_s"]
    assert set(a) == set(b) and "torque" not in a and "simulator" not in attrs_a
    assert "simulator" not in attrs_a["summary"]
    for key in a:
        if key != "qp_time":
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.parametrize(
    ("extra", "phrases"),
    [
        (["--robot", "none"], ["--simulator mujoco", "ideal end effector"]),
        (["--robot", "katana", "--motor-lag", "0.05"], ["--motor-lag", "leave"]),
        (["--robot", "katana", "--simulator", "bullet"], ["--simulator", "kinematic", "mujoco"]),
    ],
)
def test_bad_input_on_the_simulated_arm(sample_files, tmp_path, capsys, extra, phrases) -> None:
    out = tmp_path / "rollout.h5"
    if "--simulator" not in extra:
        extra = [*extra, "--simulator", "mujoco"]
    code = run_cli(["reproduce", sample_files["katana_brick"]["model"], *extra, "-o", out])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and err[0].startswith("error:"), err
    for phrase in phrases:
        assert phrase in err[0], err[0]
    assert not out.exists() and not list(tmp_path.glob(".rollout.h5.*"))


@pytest.mark.parametrize("sweep", [False, True])
def test_without_mujoco_the_error_names_the_extra(sample_files, tmp_path, capsys, monkeypatch,
                                                  sweep: bool) -> None:
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco raises ImportError
    out = tmp_path / ("sweep" if sweep else "rollout.h5")
    more = ["--starts", "2", "--jobs", "1"] if sweep else []
    code = run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "ur5",
                    "--target-pose", "auto", "--simulator", "mujoco", *more, "-o", out])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and err[-1].startswith("error:") and "dsmp[sim]" in err[-1], err
    assert len([e for e in err if e.startswith("error:")]) == 1
    assert not out.exists()


def test_a_diverged_simulation_is_an_error_not_a_reset(tmp_path, monkeypatch) -> None:
    """MuJoCo resets a state that stops being finite and only counts a warning: dsmp stops
    with an error instead of carrying on from the reset arm (and MuJoCo writes no log file
    into the working directory)."""
    from dsmp.errors import DsmpError
    from dsmp.sim.mujoco_sim import ArmPhysics, PhysicsSettings

    robot = load_robot("ur5")
    physics = ArmPhysics(robot, PhysicsSettings())
    physics.set_configuration(robot.q_middle)
    physics.data.qvel[0] = np.nan
    monkeypatch.chdir(tmp_path)
    with pytest.raises(DsmpError, match="diverged"):
        physics.step(np.zeros(robot.nv), np.zeros(robot.nv), 0.002, None, None)
    assert not list(tmp_path.iterdir())


def test_the_urdf_becomes_a_mujoco_arm_with_its_defaults_recorded() -> None:
    """The Panda's fingers fixed open, its inertias and torque limits the URDF's; the
    hand-written KATANA's placeholder torque limits raised to hold it up; the Kinova's
    COLLADA collision meshes left out; every default named."""
    from dsmp.sim.mujoco_sim import ArmPhysics, PhysicsSettings

    panda = ArmPhysics(load_robot("panda"), PhysicsSettings()).describe()
    assert panda["locked_joints"] == {"panda_finger_joint1": 0.04, "panda_finger_joint2": 0.04}
    assert [j["effort_limit"] for j in panda["joints"]] == [87.0] * 4 + [12.0] * 3
    assert {j["effort_from"] for j in panda["joints"]} == {"urdf"}
    assert all(j["armature"] > 0 and j["damping"] > 0 for j in panda["joints"])
    assert 15 < panda["total_mass_kg"] < 25
    katana = ArmPhysics(load_robot("katana"), PhysicsSettings()).describe()
    raised = [j for j in katana["joints"] if j["effort_from"] == "gravity"]
    assert raised and all(j["effort_limit"] > 1.0 for j in raised)
    kinova = ArmPhysics(load_robot("kinova"), PhysicsSettings()).describe()
    assert kinova["dropped_collision_meshes"]


def test_an_obstacle_is_a_box_the_arm_touches(sample_files) -> None:
    """A box appears on the hand's path (where the kinematic loop's hand is 1.5 s in): the
    simulated arm runs into it, the contact forces are recorded, and it still arrives; the
    kinematic loop's rollout is the same with the box or without."""
    from dsmp.formats.model import read_model
    from dsmp.sim import reproduce as rp
    from dsmp.sim.loop import LoopOptions
    from dsmp.sim.scenario import Obstacle, Scenario
    from dsmp.sim.simulators import run, summary

    policy = read_model(sample_files["katana_brick"]["model"])
    kin, _ = rp.load_kinematics("ur5", None)
    tp, tq, q_target = rp.place_target(kin, policy, 0)
    start = rp.to_world(tp, tq, *rp.relative_start(policy))
    q0 = rp.check_reachable(kin, *start, "the start", rp.search_rng(0, rp.POSE_SEARCH),
                            q_target)
    plain = run(policy, kin, q0, tp, tq, LoopOptions(duration=6.0), None)
    centre = tuple(float(v) for v in plain.arrays()["ee_position"][750])
    box = Scenario("box", events=(Obstacle(0.5, centre, (0.06, 0.06, 0.06)),))
    boxed = run(policy, kin, q0, tp, tq, LoopOptions(duration=6.0), box)
    for key, value in plain.arrays().items():
        if key != "qp_time":
            np.testing.assert_array_equal(value, boxed.arrays()[key], err_msg=key)
    options = LoopOptions(duration=10.0, simulator="mujoco")
    rollout = run(policy, kin, q0, tp, tq, options, box)
    result, arrays = summary(rollout, options), rollout.arrays()
    t = arrays["time"]
    assert result["contact_force_peak_n"] > 10.0
    assert not arrays["contact_force"][t < 0.5].any()  # no box before its time
    assert rollout.simulator["obstacles"] == [{"position": list(centre), "size": [0.06] * 3}]
    assert result["converged"] and result["joint_limit_violations"] == 0, result


@pytest.mark.parametrize("damage", ["shape", "nan", "simulator"])
def test_a_damaged_simulated_rollout_is_one_error(pushed, tmp_path, capsys,
                                                   damage: str) -> None:
    import h5py

    path = tmp_path / "damaged.h5"
    path.write_bytes(pushed["ur5"].read_bytes())
    with h5py.File(path, "r+") as f:
        if damage == "shape":
            torque = f["torque"][()]
            del f["torque"]
            f["torque"] = torque[:-1]
        elif damage == "nan":
            torque = f["torque"][()]
            torque[3, 1] = np.nan
            f["torque"][...] = torque
        else:
            f.attrs["simulator"] = "bullet"
    out = tmp_path / "metrics.json"
    code = run_cli(["evaluate", path, "-o", out])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and err[0].startswith("error:"), err
    assert "damaged.h5" in err[0] and "damaged" in err[0].split(":", 2)[-1], err[0]
    assert not out.exists()


def _task_start(robot: str, model: Path) -> tuple[Any, ...]:
    """The sample task on ``robot``: policy, kinematics, start configuration and target."""
    from dsmp.formats.model import read_model
    from dsmp.sim import reproduce as rp

    policy = read_model(model)
    kin, _ = rp.load_kinematics(robot, None)
    tp, tq, q_target = rp.place_target(kin, policy, 0)
    start = rp.to_world(tp, tq, *rp.relative_start(policy))
    q0 = rp.check_reachable(kin, *start, "the start", rp.search_rng(0, rp.POSE_SEARCH),
                            q_target)
    return policy, kin, q0, tp, tq


def _pushed(robot: str, model: Path, push: Any) -> tuple[dict[str, np.ndarray], Any, Any]:
    """The unpushed and the pushed rollout (2 s, never converging) on the simulated arm."""
    from dsmp.sim.loop import LoopOptions
    from dsmp.sim.scenario import Scenario
    from dsmp.sim.simulators import run

    policy, kin, q0, tp, tq = _task_start(robot, model)
    options = LoopOptions(duration=2.0, simulator="mujoco", position_tolerance=1e-9)
    plain = run(policy, kin, q0, tp, tq, options, None).arrays()
    return plain, run(policy, kin, q0, tp, tq, options, Scenario("push", events=(push,))), kin


def _motion(arrays: dict[str, np.ndarray], t0: float, t1: float) -> tuple[Array, Array]:
    """The hand's displacement and rotation vector (world) from ``t0`` to ``t1``."""
    from dsmp.rotations import quat_conjugate, quat_multiply, quat_to_rotvec

    i0, i1 = (int(np.argmin(np.abs(arrays["time"] - t))) for t in (t0, t1))
    rel = quat_multiply(arrays["ee_quaternion"][i1], quat_conjugate(arrays["ee_quaternion"][i0]))
    return (arrays["ee_position"][i1] - arrays["ee_position"][i0],
            quat_to_rotvec(rel if rel[0] >= 0 else -rel))


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_a_push_moves_and_turns_the_hand_as_the_kinematic_push(sample_files, robot) -> None:
    """A displacement push on the simulated arm ends with the hand where the kinematic push
    puts it: a 3 cm push moves it 3 cm and does not turn it; a pure 0.2 rad turn turns it
    0.2 rad about the asked axis and leaves its point in place, and afterwards (the servo and
    the DS taking it back) moves it from its unpushed path much less than the 3 cm push."""
    from dsmp.sim.mujoco_sim import PhysicsSettings
    from dsmp.sim.scenario import Push

    model = sample_files["katana_brick"]["model"]
    span = PhysicsSettings().push_duration
    deviation = {}
    for name, d, r in (("move", (0.0, 0.03, 0.0), (0.0, 0.0, 0.0)),
                       ("turn", (0.0, 0.0, 0.0), (0.0, 0.0, 0.2))):
        plain, rollout, _ = _pushed(robot, model, Push(0.8, d, r))
        arrays = rollout.arrays()
        moved, turned = _motion(arrays, 0.8, 0.8 + span)
        np.testing.assert_allclose(moved, d, atol=1e-3, err_msg=name)
        np.testing.assert_allclose(turned, r, atol=0.01, err_msg=name)
        n = min(len(plain["time"]), len(arrays["time"]))
        off = np.linalg.norm(arrays["ee_position"][:n] - plain["ee_position"][:n], axis=1)
        assert np.all(off[arrays["time"][:n] < 0.8] == 0)
        deviation[name] = off.max()
        (record,) = rollout.simulator["perturbations"]
        assert record["given_as"] == "displacement" and np.linalg.norm(
            record["impulse_Ns"] + record["angular_impulse_Nms"]) > 0.1
    # the 3 cm push: the hand about 3 cm off its path (held while the path goes on, then
    # the servo gives back); the turn: less than that (the arm's servo turning the hand back
    # moves its point, 14-24 mm on these arms and models; before the external hand, the turn
    # alone took it 78-122 mm off its path)
    assert 0.025 < deviation["move"] < 0.05, deviation
    assert deviation["turn"] < deviation["move"], deviation


def test_a_push_given_as_an_impulse_is_applied_as_is(sample_files, tmp_path, capsys) -> None:
    """``impulse_Ns`` / ``angular_impulse_Nms``: the wrench applied integrates to the impulse
    given (world axes, at the end-effector point) and sets the hand moving along it; the
    kinematic loop refuses it with one error line naming the scenario and the fix."""
    from dsmp.sim.mujoco_sim import PhysicsSettings
    from dsmp.sim.scenario import Push

    impulse, angular = (0.0, 20.0, 0.0), (0.0, 0.0, 0.5)
    push = Push(0.8, impulse_Ns=impulse, angular_impulse_Nms=angular)
    plain, rollout, _ = _pushed("ur5", sample_files["katana_brick"]["model"], push)
    (record,) = rollout.simulator["perturbations"]
    assert record["given_as"] == "impulse"
    assert record["impulse_Ns"] == list(impulse) and record["angular_impulse_Nms"] == list(angular)
    arrays = rollout.arrays()
    dt = float(arrays["time"][1] - arrays["time"][0])
    applied = rollout.extra["external_force"].sum(axis=0) * dt
    np.testing.assert_allclose(applied, impulse + angular, rtol=1e-9, atol=1e-9)
    pulse = PhysicsSettings().pulse
    kick = _motion(arrays, 0.8, 0.8 + pulse)[0] - _motion(plain, 0.8, 0.8 + pulse)[0]
    assert kick[1] > 0.003 and abs(kick[1]) > 2 * max(abs(kick[0]), abs(kick[2])), kick
    scenario = tmp_path / "impulse.toml"
    scenario.write_text('[[event]]\ntype = "push"\ntime = 0.5\nimpulse_Ns = [0, 20, 0]\n')
    out = tmp_path / "rollout.h5"
    code = run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "ur5",
                    "--target-pose", "auto", "--scenario", scenario, "-o", out])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and err[0].startswith("error:"), err
    assert "impulse.toml" in err[0] and "--simulator mujoco" in err[0], err[0]
    assert not out.exists()


def test_a_push_is_applied_at_the_end_effector_point() -> None:
    """The wrench is at the end-effector frame's point, also for a frame that is no body of
    MuJoCo's model (the UR5's ``ee_fixed_joint``, 82 mm beyond the wrist's body origin): a pure
    force there puts, about the body's centre of mass, the torque ``(p - c) x F``."""
    from dsmp.robots import random_configuration
    from dsmp.sim.mujoco_sim import ArmPhysics, PhysicsSettings

    robot = load_robot("ur5", ee_frame="ee_fixed_joint")
    kin, physics = ArmKinematics(robot), ArmPhysics(robot, PhysicsSettings())
    q = random_configuration(robot, np.random.default_rng(3))
    physics.set_configuration(q)
    point, _, _ = kin.pose_and_jacobian(q)
    body = physics.ee_body
    assert np.linalg.norm(physics.data.xpos[body] - point) > 0.08  # not the body's origin
    np.testing.assert_allclose(physics.ee_point(), point, atol=1e-12)
    force = np.array([0.0, 0.0, 10.0])
    physics.apply_wrench(np.concatenate([force, np.zeros(3)]))
    np.testing.assert_allclose(physics.data.xfrc_applied[body, 3:],
                               np.cross(point - physics.data.xipos[body], force), atol=1e-12)


def test_a_start_posture_in_collision_is_found_and_said(sample_files, tmp_path: Path,
                                                        capsys) -> None:
    """The kinematic model has no collision geometry, so a start its IK finds may put the
    UR5's wrist inside its forearm: on the simulated arm that is a contact a few cm deep, and
    reproduce says so in one warning line; a free posture has none."""
    from dsmp.sim.mujoco_sim import PhysicsSettings, physics_for

    physics = physics_for(load_robot("ur5"), PhysicsSettings(), ())
    physics.set_configuration(np.array([2.183, 0.395, -1.838, 1.793, 2.165, -0.653]))
    touching = physics.penetrations()
    assert touching and {"forearm_link", "wrist_3_link"} <= set(touching[0][:2])
    assert touching[0][2] > 0.01
    physics.set_configuration(np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0]))
    assert physics.penetrations() == []
    out = tmp_path / "collide.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "ur5",
                    "--target-pose", "0.4,0.1,0.4,1,0,0,0", "--start-q",
                    "2.183,0.395,-1.838,1.793,2.165,-0.653", "--simulator", "mujoco",
                    "--duration", "0.1", "-o", out]) == 0
    err = capsys.readouterr().err
    assert "warning: the start posture is in collision on the simulated arm" in err, err
