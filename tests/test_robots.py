"""The robot registry: models load, kinematics are consistent, the sample workspaces are reached."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pinocchio as pin  # a hard dependency: missing it must fail, not skip
import pytest

from dsmp.errors import DsmpError
from dsmp.robots import (
    IDEAL,
    ee_jacobian,
    ee_pose,
    ee_pose_and_jacobian,
    example_robot_data_robots_dir,
    integrate,
    list_robots,
    load_robot,
    random_configuration,
    within_limits,
)
from dsmp.rotations import quat_to_matrix

ROOT = Path(__file__).resolve().parent.parent
SAMPLE = ROOT / "sample_data"

try:
    importlib.metadata.distribution("example-robot-data")
    HAVE_ERD = True
except importlib.metadata.PackageNotFoundError:
    HAVE_ERD = False
needs_erd = pytest.mark.skipif(not HAVE_ERD, reason="example-robot-data is not installed")

# name: (nq, nv, default end-effector frame)
EXPECTED = {
    "katana": (6, 6, "katana_tcp"),
    "katana-6m180": (6, 6, "katana_tcp"),
    "hoap3-arm": (4, 4, "hoap3_hand"),
    "ur5": (6, 6, "tool0"),
    "panda": (7, 7, "panda_hand_tcp"),
    "kinova": (9, 6, "j2s6s200_end_effector"),
    "ur3": (6, 6, "tool0"),
    "ur10": (6, 6, "tool0"),
    "xarm7": (7, 7, "link_eef"),
    "z1": (6, 6, "gripperStator"),
}
ROBOTS = [n if n in ("katana", "katana-6m180", "hoap3-arm") else
          pytest.param(n, marks=needs_erd) for n in EXPECTED]


@pytest.fixture(scope="module")
def robots():
    cache: dict = {}

    def get(name):
        if name not in cache:
            cache[name] = load_robot(name)
        return cache[name]

    return get


# ---- registry --------------------------------------------------------------------------------

def test_listing_names_every_robot_and_the_ideal_end_effector():
    infos = {i.name: i for i in list_robots()}
    assert list(infos) == [*EXPECTED, IDEAL]
    assert not infos[IDEAL].has_model and infos[IDEAL].nv is None
    for name, (nq, nv, ee) in EXPECTED.items():
        assert infos[name].has_model
        assert (infos[name].nq, infos[name].nv, infos[name].default_ee_frame) == (nq, nv, ee)


@pytest.mark.parametrize("name", ROBOTS)
def test_robot_loads_with_expected_dof_and_limits(robots, name):
    robot = robots(name)
    nq, nv, ee = EXPECTED[name]
    assert (robot.nq, robot.nv, robot.ee_frame) == (nq, nv, ee)
    assert robot.model.frames[robot.ee_frame_id].name == ee  # the link, where a joint shares it
    assert robot.lower.shape == robot.upper.shape == robot.q_middle.shape == (nq,)
    assert robot.velocity_limit.shape == robot.continuous.shape == (nv,)
    assert len(robot.joint_names) == robot.model.njoints - 1
    # position limits are finite except the (cos, sin) pair of a continuous joint
    bounded = np.isfinite(robot.lower)
    assert np.array_equal(bounded, np.isfinite(robot.upper))
    assert int((~bounded).sum()) == 2 * int(robot.continuous.sum())
    assert np.all(robot.lower[bounded] < robot.upper[bounded])
    assert within_limits(robot, robot.q_middle)
    assert np.all(np.isfinite(robot.velocity_limit)) and np.all(robot.velocity_limit > 0)


def test_continuous_joints_of_the_kinova():
    if not HAVE_ERD:
        pytest.skip("example-robot-data is not installed")
    robot = load_robot("kinova")
    assert robot.continuous.tolist() == [True, False, False, True, False, True]
    q = random_configuration(robot, np.random.default_rng(3))
    q2 = integrate(robot, q, np.full(robot.nv, 2.5))  # more than pi on the continuous joints
    pairs = q2[np.isinf(robot.lower)].reshape(-1, 2)
    assert np.allclose(np.hypot(pairs[:, 0], pairs[:, 1]), 1.0)
    assert np.allclose(robot.q_middle[np.isinf(robot.lower)].reshape(-1, 2), [1.0, 0.0])


def test_example_robot_data_is_found_through_the_installed_package():
    if not HAVE_ERD:
        pytest.skip("example-robot-data is not installed")
    folder = example_robot_data_robots_dir()
    dist = importlib.metadata.distribution("example-robot-data")
    assert folder.is_dir()
    assert folder.resolve().is_relative_to(Path(str(dist.locate_file(""))).resolve())
    assert (folder / "ur_description" / "urdf" / "ur5_robot.urdf").is_file()


# ---- kinematics ------------------------------------------------------------------------------

def _rotvec_of(rotation):
    return np.array(pin.log3(rotation))


@pytest.mark.parametrize("name", ROBOTS)
def test_jacobian_matches_finite_differences_of_the_pose(robots, name):
    robot = robots(name)
    rng = np.random.default_rng(7)
    eps = 1e-6
    for _ in range(3):
        q = random_configuration(robot, rng, margin=0.01)
        jac = ee_jacobian(robot, q)
        assert jac.shape == (6, robot.nv)
        fd = np.empty_like(jac)
        for k in range(robot.nv):
            step = np.zeros(robot.nv)
            step[k] = eps
            p_plus, q_plus = ee_pose(robot, integrate(robot, q, step))
            p_minus, q_minus = ee_pose(robot, integrate(robot, q, -step))
            fd[:3, k] = (p_plus - p_minus) / (2 * eps)
            # world-frame angular velocity: R(q+) = exp(2 eps omega) R(q-)
            fd[3:, k] = _rotvec_of(quat_to_matrix(q_plus) @ quat_to_matrix(q_minus).T) / (2 * eps)
        np.testing.assert_allclose(fd[:3], jac[:3], atol=1e-6)
        np.testing.assert_allclose(fd[3:], jac[3:], atol=1e-6)
        p, quat, jac2 = ee_pose_and_jacobian(robot, q)
        p1, quat1 = ee_pose(robot, q)
        np.testing.assert_allclose(p, p1)
        np.testing.assert_allclose(quat, quat1)
        np.testing.assert_allclose(jac2, jac)
        assert quat[0] >= 0.0 and np.isclose(np.linalg.norm(quat), 1.0)


def test_katana_dimensions_and_gripper_down():
    robot = load_robot("katana-6m180")
    p, quat = ee_pose(robot, np.zeros(6))  # stretched horizontally along +x
    np.testing.assert_allclose(p, [0.190 + 0.139 + 0.3028, 0.0, 0.2015], atol=1e-9)
    # upper arm up, forearm forward, wrist down: the gripper points down, R_x(180 deg)
    p, quat = ee_pose(robot, np.array([0.0, np.pi / 2, -np.pi / 2, np.pi / 2, 0.0, 0.0]))
    np.testing.assert_allclose(p, [0.139, 0.0, 0.2015 + 0.190 - 0.3028], atol=1e-9)
    assert abs(abs(quat[1]) - 1.0) < 1e-9
    # the 6th joint (gripper motor) does not move the tool centre point
    assert np.allclose(ee_jacobian(robot, robot.q_middle)[:, 5], 0.0)


def test_paper_katana_is_the_6m180_plus_a_wrist_yaw():
    """``katana`` (6-DOF, as the paper treats it) equals the 6M180 with the added yaw at 0, and
    its Jacobian has full rank 6 where the 6M180's has rank 5."""
    paper, built = load_robot("katana"), load_robot("katana-6m180")
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = random_configuration(built, rng, 0.1)  # M1..M5, jaw
        q_paper = np.array([*q[:4], 0.0, q[4]])  # M1..M4, yaw = 0, M5
        p1, quat1 = ee_pose(built, q)
        p2, quat2 = ee_pose(paper, q_paper)
        np.testing.assert_allclose(p2, p1, atol=1e-12)
        np.testing.assert_allclose(quat2, quat1, atol=1e-12)
        assert np.linalg.matrix_rank(ee_jacobian(paper, q_paper), tol=1e-6) == 6
        assert np.linalg.matrix_rank(ee_jacobian(built, q), tol=1e-6) == 5


def test_hoap3_dimensions():
    robot = load_robot("hoap3-arm")
    p, quat = ee_pose(robot, np.zeros(4))  # arm hanging down
    np.testing.assert_allclose(p, [0.0, 0.0, -0.282], atol=1e-9)
    p, quat = ee_pose(robot, np.array([0.0, 0.0, 0.0, -np.pi / 2]))  # elbow flexed 90 deg
    np.testing.assert_allclose(p, [0.171, 0.0, -0.111], atol=1e-9)
    np.testing.assert_allclose(quat, [1.0, 0.0, 0.0, 0.0], atol=1e-9)
    p, _ = ee_pose(robot, np.array([0.0, -np.pi / 2, 0.0, 0.0]))  # right arm abducted 90 deg
    np.testing.assert_allclose(p, [0.0, -0.282, 0.0], atol=1e-9)


# ---- reachability of the sample workspaces (reduced version of the study) --------------------

def _ik(robot, target, rng, rotation=None, restarts=8, iters=150, damping=0.02):
    """Damped least squares within the joint limits; True when within 1 mm (and 1 deg)."""
    for attempt in range(restarts + 1):
        q = robot.q_middle.copy() if attempt == 0 else random_configuration(robot, rng, 0.02)
        for _ in range(iters):
            p, quat, jac = ee_pose_and_jacobian(robot, q)
            err = target - p
            if rotation is not None:
                err_w = _rotvec_of(rotation @ quat_to_matrix(quat).T)
                err, jac = np.concatenate([err, err_w]), jac
                done = np.linalg.norm(err[:3]) < 1e-3 and np.linalg.norm(err_w) < np.radians(1)
            else:
                jac = jac[:3]
                done = np.linalg.norm(err) < 1e-3
            if done:
                assert within_limits(robot, q)
                return True
            step = jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * np.eye(len(err)), err)
            step *= min(1.0, 0.3 / max(np.linalg.norm(step), 1e-12))
            q = np.clip(integrate(robot, q, step), robot.lower, robot.upper)
    return False


def _samples(path: Path, columns: slice, scale: float, every: int) -> np.ndarray:
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return data[::every, columns] / scale


def test_katana_reaches_the_sample_workspace():
    robot = load_robot("katana")
    rng = np.random.default_rng(0)
    box = [np.array([r * np.cos(a), r * np.sin(a), z]) for r in (0.15, 0.50)
           for z in (0.05, 0.30) for a in (-0.7, 0.7)]
    demos = [p for f in sorted((SAMPLE / "katana_brick").glob("*.csv"))
             for p in _samples(f, slice(1, 4), 1.0, 40)]
    for target in box + demos:
        assert _ik(robot, target, rng), f"katana does not reach {target}"
    # gripper pointing down (R_x(180 deg)) is reachable close to the base and low ...
    down = np.diag([1.0, -1.0, -1.0])
    assert _ik(robot, np.array([0.20, 0.05, 0.05]), rng, rotation=down)
    # ... but not much farther out: the KATANA's published lengths give a
    # vertical gripper at most 0.19 + 0.139 = 0.329 m from the pan axis (see the URDF header)


def test_hoap3_reaches_the_sample_workspace():
    robot = load_robot("hoap3-arm")
    rng = np.random.default_rng(0)
    demos = _samples(SAMPLE / "hoap3_grasp" / "demos.csv", slice(2, 5), 1000.0, 10)
    # the box x 0.08-0.22, y -0.15-0.05, z -0.20-0.00 m, where the arm can reach at all: between
    # 0.160 m (elbow flexed to its 115 deg stop) and 0.282 m (arm straight) from the shoulder
    grid = np.stack(np.meshgrid(np.linspace(0.08, 0.22, 4), np.linspace(-0.15, 0.05, 4),
                                np.linspace(-0.20, 0.0, 4)), axis=-1).reshape(-1, 3)
    norms = np.linalg.norm(grid, axis=1)
    shell = grid[(norms > 0.162) & (norms < 0.280)]
    assert len(shell) > 30
    for target in list(demos) + list(shell):
        assert _ik(robot, target, rng), f"hoap3 does not reach {target}"
    # outside that shell it cannot: too close, and too far
    assert not _ik(robot, np.array([0.10, 0.0, -0.05]), rng, restarts=3)
    assert not _ik(robot, np.array([0.22, -0.15, -0.20]), rng, restarts=3)


# ---- user mistakes ---------------------------------------------------------------------------

def test_unknown_name_lists_the_robots():
    with pytest.raises(DsmpError, match=r"unknown robot 'ur7'; known robots: katana, "
                                        r"katana-6m180, hoap3-arm, ur5, panda, kinova, ur3, "
                                        r"ur10, xarm7, z1, none"):
        load_robot("ur7")


def test_none_has_no_model():
    with pytest.raises(ValueError, match="ideal free-flying end effector"):
        load_robot("none")


def test_missing_urdf_file(tmp_path):
    path = tmp_path / "nope.urdf"
    with pytest.raises(DsmpError, match="URDF file not found") as info:
        load_robot(path, ee_frame="tool")
    assert info.value.path == str(path)


@pytest.mark.parametrize("text, message", [
    ("<robot name='x'><link name='a'></robot>", r"XML does not parse at line 1, column"),
    ("<sdf version='1.6'/>", r"root element is <sdf>, not <robot>"),
    ("<robot name='x'><link name='a'/><joint name='j' type='revolute'><parent link='a'/>"
     "<child link='b'/></joint><link name='b'/></robot>",
     r"not a valid URDF model: Joint \[j\] is of type REVOLUTE but it does not specify limits"),
    ("<robot name='x'><link name='a'/><joint name='j' type='floating'><parent link='a'/>"
     "<child link='b'/></joint><link name='b'/></robot>", r"fixed base"),
])
def test_urdf_that_does_not_parse(tmp_path, text, message):
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(DsmpError, match=message) as info:
        load_robot(path, ee_frame="b")
    assert info.value.path == str(path)


def test_end_effector_frame_not_in_the_model_lists_the_links():
    with pytest.raises(DsmpError, match=r"end-effector frame 'gripper' is not in the model; "
                                        r"its links: .*katana_flange.*katana_tcp"):
        load_robot("katana", ee_frame="gripper")


def test_urdf_path_needs_an_end_effector_frame_and_loads_with_one(tmp_path):
    path = tmp_path / "spinner.urdf"
    path.write_text("<robot name='spinner'><link name='base'/><joint name='spin' "
                    "type='continuous'><parent link='base'/><child link='tip'/>"
                    "<origin xyz='0 0 0.1'/><axis xyz='0 0 1'/></joint><link name='tip'/>"
                    "</robot>")
    with pytest.raises(DsmpError, match=r"needs an end-effector frame.*base, tip"):
        load_robot(str(path))
    robot = load_robot(str(path), ee_frame="tip")
    assert (robot.nq, robot.nv, robot.ee_frame) == (2, 1, "tip")
    assert robot.continuous.tolist() == [True]
    assert np.all(np.isinf(robot.lower)) and np.all(np.isinf(robot.upper))
    assert np.isinf(robot.velocity_limit[0])  # none given in the URDF
    np.testing.assert_allclose(ee_pose(robot, robot.q_middle)[0], [0.0, 0.0, 0.1])


def test_robots_command_lists_every_robot(capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from dsmp.cli import main

    main(["robots", "--json"])
    listed = {e["name"]: e for e in json.loads(capsys.readouterr().out)}
    assert {"katana", "hoap3-arm", "ur5", "panda", "kinova", "none"} <= set(listed)
    assert len(listed["panda"]["joint_ranges_deg"]) == 7
    # one range per joint, not per configuration slot (a continuous joint has two)
    kinova = listed["kinova"]
    assert kinova["nq"] == 9 and len(kinova["joint_ranges_deg"]) == kinova["nv"] == 6
    assert kinova["joint_ranges_deg"][0] == [None, None]  # joint 1 is continuous
    assert kinova["joint_ranges_deg"][1] == [47.0, 313.0]
    assert listed["none"]["nv"] is None


@pytest.mark.parametrize(("urdf", "expected"), [
    ("tiago_description/robots/tiago.urdf", "arm_tool_link"),  # last link: rgbd_laser_link
    ("baxter_description/urdf/baxter.urdf", "left_hand_link"),  # last link: sonar_ring
    ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),  # a finger tip last
    ("so_arm_description/urdf/so101.urdf", "gripper_frame_link"),
    ("panda_description/urdf/panda.urdf", "panda_hand_tcp"),
])
def test_the_suggested_ee_frame_is_a_tool_not_a_sensor(urdf: str, expected: str) -> None:
    from dsmp.robots import example_robot_data_robots_dir
    from dsmp.robots.registry import describe_robot

    path = example_robot_data_robots_dir() / urdf
    if not path.is_file():
        pytest.skip(f"{urdf} is not in this example-robot-data")
    assert describe_robot(path)["suggested_ee_frame"] == expected
