"""Where ``--target-pose auto`` puts the target and which posture each start takes: the same
after a 1e-12 change of the kinematics or the seed posture, and reachable on a 5-DOF arm."""

from __future__ import annotations

import numpy as np
import pytest

from dsmp.formats.model import read_model
from dsmp.robots.chain import Chain
from dsmp.robots.registry import example_robot_data_file
from dsmp.sim import reproduce as rp

XARM7 = str(example_robot_data_file("xarm_description/urdf/xarm7.urdf"))


@pytest.fixture(scope="module")
def katana_policy(sample_files):
    return read_model(sample_files["katana_brick"]["model"])


def perturbed(kin, seed: int, size: float = 1e-12):
    """``kin`` with every number of its compiled chain (joint placements, axes, the frame)
    scaled by ``1 + size n``, ``n`` standard normal: link lengths changed by 1e-12."""
    c = kin.chain
    noise = np.random.default_rng(seed).standard_normal(len(c.floats))
    kin.chain = Chain(c.floats * (1 + size * noise), c.ints, c.nq, c.nv)
    return kin


def placement(kin, policy, q_shift: float = 0.0, n: int = 6):
    tp, tq, q_target = rp.place_target(kin, policy, 0, 2.0)
    starts = rp.region_start_configurations(kin, policy, tp, tq, n, 2.0, 0, True,
                                            q_seed=q_target + q_shift)
    return tp, tq, starts


@pytest.mark.parametrize(("robot", "frame"), [("kinova", None), ("ur5", None),
                                              (XARM7, "link_eef")])
def test_auto_target_and_start_postures_survive_a_1e_12_change(katana_policy, robot,
                                                                 frame) -> None:
    """Before the searches drew from one shared stream and ran a unit-step IK that wanders
    where it does not converge, the Kinova's target moved 1.1 m and the UR5's 0.9 m, and
    start postures took other branches (1.9 rad), after such a change."""
    reference = placement(rp.load_kinematics(robot, frame)[0], katana_policy)
    for trial, (seed, shift) in enumerate([(1, 0.0), (2, 0.0), (0, 1e-12)]):
        kin = rp.load_kinematics(robot, frame)[0]
        if seed:
            perturbed(kin, seed)
        tp, tq, starts = placement(kin, katana_policy, shift)
        assert np.linalg.norm(tp - reference[0]) < 1e-9, (robot, trial)
        assert abs(abs(float(tq @ reference[1])) - 1) < 1e-12, (robot, trial)
        worst = max(float(np.max(np.abs(a - b))) for a, b in zip(starts, reference[2],
                                                                   strict=True))
        assert worst < 1e-6, (robot, trial, worst)


SO101 = str(example_robot_data_file("so_arm_description/urdf/so101.urdf"))


def test_joints_that_do_not_move_the_frame_are_locked() -> None:
    """SO-101 to its gripper frame: the gripper joint moves only the jaw, so it is locked
    (the controller would drive it for nothing) and five joints remain."""
    from dsmp.robots import load_robot

    robot = load_robot(SO101, "gripper_frame_link")
    assert robot.nq == 5 and "gripper" not in robot.joint_names
    assert rp.load_kinematics(SO101, "gripper_frame_link")[0].task_dof == 5
    # to the jaw the gripper joint is on the path and stays
    assert "gripper" in load_robot(SO101, "moving_jaw_so101_v1_link").joint_names


def test_auto_target_on_a_5_dof_arm_reproduces(sample_files, tmp_path, capsys) -> None:
    """``--target-pose auto`` on SO-101 (5 joints: not every orientation at a position):
    the target it picks has the demonstrations' start within reach as the start is then
    judged (the position, the orientation as closely as the arm allows), and the rollout
    converges as on a 6-DOF arm.  Before, auto judged the start's position only, the start
    check wanted the full pose and refused it, naming 'auto' as the fix."""
    from conftest import run_captured

    from dsmp.formats.rollout import read_rollout

    out = tmp_path / "so.h5"
    code, _, err = run_captured(["reproduce", sample_files["katana_brick"]["model"],
                                 "--robot", SO101, "--ee-frame", "gripper_frame_link",
                                 "--target-pose", "auto", "-o", out], capsys)
    assert code == 0, err
    _, attrs = read_rollout(out)
    assert attrs["summary"]["converged"], attrs["summary"]
    assert attrs["summary"]["joint_limit_violations"] == 0


TINY_ARM = """<robot name="tiny">
  <link name="base"/>{links}
</robot>"""


def tiny_arm(path, n: int = 5, length: float = 0.01):
    """A URDF of ``n`` revolute joints, ``length`` m apart, alternating z and y axes."""
    links = ""
    for i in range(n):
        parent = "base" if i == 0 else f"l{i - 1}"
        axis = "0 0 1" if i % 2 == 0 else "0 1 0"
        links += (f'\n  <link name="l{i}"/>\n  <joint name="j{i}" type="revolute">'
                  f'<parent link="{parent}"/><child link="l{i}"/>'
                  f'<origin xyz="0 0 {length if i else 0}"/><axis xyz="{axis}"/>'
                  '<limit lower="-2" upper="2" velocity="2" effort="1"/></joint>')
    path.write_text(TINY_ARM.format(links=links))
    return path


def test_auto_target_on_an_arm_too_small_for_the_task_is_one_line(sample_files, tmp_path,
                                                                   capsys) -> None:
    """A 4 cm arm cannot hold a task 20 cm wide: auto says so, and does not suggest itself."""
    from conftest import run_captured

    urdf = tiny_arm(tmp_path / "tiny.urdf")
    out = tmp_path / "r.h5"
    code, _, err = run_captured(["reproduce", sample_files["katana_brick"]["model"],
                                 "--robot", urdf, "--ee-frame", "l4", "--target-pose",
                                 "auto", "-o", out], capsys)
    lines = err.strip().splitlines()
    assert code != 0 and len(lines) == 1 and lines[0].startswith("error:"), err
    assert "--target-pose auto" in lines[0] and "or 'auto'" not in lines[0]
    assert "Traceback" not in err and not out.exists()
