"""The compiled chain kinematics agree with Pinocchio (the definition): pose and Jacobian to
1e-10, integration to 1e-12, joint positions exactly."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pinocchio as pin  # a hard dependency: missing it must fail, not skip
import pytest

from dsmp.robots import (
    Robot,
    ee_pose_and_jacobian,
    integrate,
    list_robots,
    load_robot,
    random_configuration,
)
from dsmp.robots.chain import (
    Chain,
    chain_integrate,
    chain_pose_jacobian,
    chain_theta,
    pack_chain,
)
from dsmp.robots.registry import _make_robot
from dsmp.sim.kinematics import ArmKinematics

try:
    importlib.metadata.distribution("example-robot-data")
    HAVE_ERD = True
except importlib.metadata.PackageNotFoundError:
    HAVE_ERD = False

ARMS = [
    pytest.param(info.name, marks=pytest.mark.skipif(
        info.source == "example-robot-data" and not HAVE_ERD,
        reason="example-robot-data is not installed"))
    for info in list_robots() if info.has_model
]
N_CONFIGS = 50
TOL_POSE = 1e-10
TOL_INTEGRATE = 1e-12

# base -> RZ -> continuous (y) -> prismatic (x) -> revolute about an unaligned, non-unit axis
# -> continuous about an unaligned axis -> prismatic along an unaligned axis -> fixed -> tool;
# a branch (revolute + prismatic) leaves from l2, declared between the main chain's joints.
TREE_URDF = """<robot name="tree">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0.05 -0.02 0.3" rpy="0.1 -0.2 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="1" velocity="2"/></joint>
  <link name="l1"/>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0.1 0.25" rpy="1.2 0.4 -0.7"/><axis xyz="0 1 0"/></joint>
  <link name="l2"/>
  <joint name="b1" type="revolute"><parent link="l2"/><child link="side1"/>
    <origin xyz="0.1 0.1 0" rpy="0 0.5 0"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="2"/></joint>
  <link name="side1"/>
  <joint name="j3" type="prismatic"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.2 0 0.05" rpy="-0.3 0.2 0.9"/><axis xyz="1 0 0"/>
    <limit lower="-0.1" upper="0.3" effort="1" velocity="0.5"/></joint>
  <link name="l3"/>
  <joint name="b2" type="prismatic"><parent link="side1"/><child link="side2"/>
    <origin xyz="0 0 0.1" rpy="0.3 0 0"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.2" effort="1" velocity="0.5"/></joint>
  <link name="side2"/>
  <joint name="j4" type="revolute"><parent link="l3"/><child link="l4"/>
    <origin xyz="0 0.03 0.2" rpy="0.7 -1.1 0.2"/><axis xyz="0.3 0.5 0.8"/>
    <limit lower="-3" upper="3" effort="1" velocity="2"/></joint>
  <link name="l4"/>
  <joint name="j5" type="continuous"><parent link="l4"/><child link="l5"/>
    <origin xyz="0.1 0 0.1" rpy="0 0 1.5"/><axis xyz="0.6 0 0.8"/></joint>
  <link name="l5"/>
  <joint name="j6" type="prismatic"><parent link="l5"/><child link="l6"/>
    <origin xyz="0 0 0.12" rpy="0.2 0.3 0.4"/><axis xyz="0 0.6 -0.8"/>
    <limit lower="-0.2" upper="0.2" effort="1" velocity="0.5"/></joint>
  <link name="l6"/>
  <joint name="flange" type="fixed"><parent link="l6"/><child link="tool"/>
    <origin xyz="0.01 0.02 0.15" rpy="-0.5 0.8 2.0"/></joint>
  <link name="tool"/>
</robot>
"""
MAIN_JOINTS = ("j1", "j2", "j3", "j4", "j5", "j6")
BRANCH_JOINTS = ("b1", "b2")


def _reference(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``ee_pose_and_jacobian``, its Jacobian as (6, nv) (Pinocchio's bindings hand a 6 x 1
    matrix back as a vector of 6)."""
    p, quat, jac = ee_pose_and_jacobian(robot, q)
    return p, quat, np.reshape(jac, (6, robot.nv))


def _same_quaternion(actual: np.ndarray, expected: np.ndarray) -> bool:
    """Equal to TOL_POSE; up to sign where ``w`` is ~0 (both signs are then ``w >= 0``)."""
    if abs(expected[0]) < 1e-9:
        return bool(min(np.abs(actual - expected).max(), np.abs(actual + expected).max())
                    < TOL_POSE)
    return bool(np.abs(actual - expected).max() < TOL_POSE)


def _check_agreement(robot: Robot, chain: Chain, seed: int) -> dict[str, float]:
    """The largest deviations from Pinocchio over N_CONFIGS random configurations."""
    rng = np.random.default_rng(seed)
    kin = ArmKinematics(robot)
    worst = {"position": 0.0, "jacobian": 0.0, "integrate": 0.0}
    for _ in range(N_CONFIGS):
        q = random_configuration(robot, rng)
        p, quat, jac = chain_pose_jacobian(q, chain.floats, chain.ints)
        p_ref, quat_ref, jac_ref = _reference(robot, q)
        assert p.shape == (3,) and quat.shape == (4,) and jac.shape == (6, robot.nv)
        assert quat[0] >= 0.0
        assert _same_quaternion(quat, quat_ref), (q, quat, quat_ref)
        worst["position"] = max(worst["position"], float(np.abs(p - p_ref).max()))
        worst["jacobian"] = max(worst["jacobian"], float(np.abs(jac - jac_ref).max()))
        # a step of a control loop and a large one (continuous joints wrap past pi)
        for scale, dt in ((1.0, 2e-3), (5.0, 1.0)):
            v = scale * rng.standard_normal(robot.nv)
            q_next = chain_integrate(q, v, dt, chain.floats, chain.ints)
            worst["integrate"] = max(worst["integrate"],
                                     float(np.abs(q_next - integrate(robot, q, v * dt)).max()))
        np.testing.assert_array_equal(chain_theta(q, chain.ints), kin.theta(q))
    assert worst["position"] < TOL_POSE, worst
    assert worst["jacobian"] < TOL_POSE, worst
    assert worst["integrate"] < TOL_INTEGRATE, worst
    return worst


@pytest.mark.parametrize("name", ARMS)
def test_named_arm_agrees_with_pinocchio(name: str) -> None:
    robot = load_robot(name)
    chain = pack_chain(robot)
    assert (chain.nq, chain.nv) == (robot.nq, robot.nv)
    assert chain.floats.dtype == np.float64 and chain.floats.ndim == 1
    assert chain.ints.dtype == np.int64 and chain.ints.ndim == 1
    _check_agreement(robot, chain, seed=sum(map(ord, name)))


@pytest.fixture(scope="module")
def tree_urdf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("chain") / "tree.urdf"
    path.write_text(TREE_URDF)
    return path


def _v_index(robot: Robot, joint: str) -> int:
    return int(robot.model.idx_vs[robot.model.getJointId(joint)])


def test_written_urdf_with_every_joint_kind_agrees(tree_urdf: Path) -> None:
    robot = load_robot(tree_urdf, ee_frame="tool", lock_off_path=False)
    kinds = {robot.model.names[j]: robot.model.joints[j].shortname()
             for j in range(1, robot.model.njoints)}
    # the model really has the joint types this test is about
    assert kinds["j2"] == "JointModelRUBY"
    assert kinds["j3"] == "JointModelPX"
    assert kinds["j4"] == "JointModelRevoluteUnaligned"
    assert kinds["j5"] == "JointModelRevoluteUnboundedUnaligned"
    assert kinds["j6"] == "JointModelPrismaticUnaligned"
    assert (robot.nq, robot.nv) == (10, 8)
    frame = robot.model.frames[robot.ee_frame_id]
    assert robot.model.names[frame.parentJoint] == "j6"  # the fixed joint merged into the frame
    assert not np.allclose(frame.placement.homogeneous, np.eye(4))
    chain = pack_chain(robot)
    _check_agreement(robot, chain, seed=7)


def test_off_chain_columns_are_zero(tree_urdf: Path) -> None:
    robot = load_robot(tree_urdf, ee_frame="tool", lock_off_path=False)
    chain = pack_chain(robot)
    branch = [_v_index(robot, j) for j in BRANCH_JOINTS]
    main = [_v_index(robot, j) for j in MAIN_JOINTS]
    # the branch's joints sit between the main chain's in Pinocchio's order
    assert min(main) < min(branch) < max(main)
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = random_configuration(robot, rng)
        _, _, jac = chain_pose_jacobian(q, chain.floats, chain.ints)
        _, _, jac_ref = _reference(robot, q)
        assert np.all(jac[:, branch] == 0.0)
        assert np.all(np.abs(jac_ref[:, branch]) == 0.0)
        assert np.all(np.linalg.norm(jac[:, main], axis=0) > 1e-3)
        np.testing.assert_allclose(jac, jac_ref, rtol=0, atol=TOL_POSE)


def test_end_effector_on_the_branch(tree_urdf: Path) -> None:
    robot = load_robot(tree_urdf, ee_frame="side2", lock_off_path=False)
    chain = pack_chain(robot)
    on = [_v_index(robot, j) for j in ("j1", "j2", *BRANCH_JOINTS)]
    off = [_v_index(robot, j) for j in ("j3", "j4", "j5", "j6")]
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = random_configuration(robot, rng)
        _, _, jac = chain_pose_jacobian(q, chain.floats, chain.ints)
        assert np.all(jac[:, off] == 0.0)
        assert np.all(np.linalg.norm(jac[:, on], axis=0) > 1e-3)
    _check_agreement(robot, chain, seed=11)


def test_frame_on_the_fixed_base(tree_urdf: Path) -> None:
    robot = load_robot(tree_urdf, ee_frame="base", lock_off_path=False)
    chain = pack_chain(robot)
    q = random_configuration(robot, np.random.default_rng(0))
    p, quat, jac = chain_pose_jacobian(q, chain.floats, chain.ints)
    np.testing.assert_array_equal(p, np.zeros(3))
    np.testing.assert_array_equal(quat, [1.0, 0.0, 0.0, 0.0])
    assert jac.shape == (6, robot.nv) and not jac.any()
    _check_agreement(robot, chain, seed=13)


def test_quaternion_branches() -> None:
    """Rotations whose trace is <= 0 (every largest-diagonal branch) and rotations by pi."""
    model = pin.Model()
    jid = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "spin")
    model.lowerPositionLimit[:] = -4.0
    model.upperPositionLimit[:] = 4.0
    model.velocityLimit[:] = 1.0
    rng = np.random.default_rng(2)
    for axis in ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.6, -0.8, 0.0],
                 [0.0, 0.6, 0.8], [0.48, 0.6, 0.64]):
        rotation = pin.AngleAxis(np.pi, np.array(axis)).matrix()  # w = 0
        m = model.copy()
        m.addFrame(pin.Frame(f"tip{len(m.frames)}", jid, 0,
                             pin.SE3(rotation, rng.standard_normal(3)), pin.FrameType.OP_FRAME))
        robot = _make_robot("spin", m, m.frames[-1].name, Path("spin.urdf"))
        chain = pack_chain(robot)
        for angle in (0.0, 0.5, np.pi / 2, 2.0, 3.0, -3.0, -1.0):
            q = np.array([angle])
            p, quat, jac = chain_pose_jacobian(q, chain.floats, chain.ints)
            p_ref, quat_ref, jac_ref = _reference(robot, q)
            assert _same_quaternion(quat, quat_ref), (axis, angle, quat, quat_ref)
            assert abs(np.linalg.norm(quat) - 1.0) < 1e-15
            np.testing.assert_allclose(p, p_ref, rtol=0, atol=TOL_POSE)
            np.testing.assert_allclose(jac, jac_ref, rtol=0, atol=TOL_POSE)


def test_unsupported_joint_is_refused() -> None:
    model = pin.Model()
    model.addJoint(0, pin.JointModelHX(0.1), pin.SE3.Identity(), "screw")
    model.addJointFrame(1)
    model.lowerPositionLimit[:] = -1.0
    model.upperPositionLimit[:] = 1.0
    robot = _make_robot("screw", model, "screw", Path("screw.urdf"))
    with pytest.raises(ValueError, match="'screw' is a JointModelHX joint"):
        pack_chain(robot)


def test_joints_off_the_frames_path_are_locked_by_default(tree_urdf: Path) -> None:
    """A URDF's joints that do not move the chosen frame (a gripper, another branch) are not
    driven: locked unless asked otherwise."""
    whole = load_robot(tree_urdf, ee_frame="tool", lock_off_path=False)
    locked = load_robot(tree_urdf, ee_frame="tool")
    on_path = set(whole.model.supports[whole.model.frames[whole.ee_frame_id].parentJoint])
    moving = {whole.model.names[j] for j in range(1, whole.model.njoints) if j in on_path}
    kept = {locked.model.names[j] for j in range(1, locked.model.njoints)}
    assert kept == moving and locked.nv < whole.nv


def test_each_joint_coordinate_has_its_unit_whatever_its_axis(tree_urdf: Path) -> None:
    """A prismatic joint along a frame axis (Pinocchio's ``JointModelPX``) or along another
    (``JointModelPrismaticUnaligned``) is a length, in m; revolute and continuous joints in
    rad: the unit the margins, the joint figure and a joint push are reported in."""
    robot = load_robot(tree_urdf, ee_frame="tool", lock_off_path=False)
    kin = ArmKinematics(robot)
    units = {name: kin.units[_v_index(robot, name)] for name in
             ("j1", "j2", "j3", "j4", "j5", "j6", "b1", "b2")}
    assert units == {"j1": "rad", "j2": "rad", "j3": "m", "j4": "rad", "j5": "rad", "j6": "m",
                     "b1": "rad", "b2": "m"}
