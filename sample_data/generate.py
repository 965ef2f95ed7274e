"""Generate synthetic demonstration recordings for the dsmp toolchain.

Why synthetic
-------------
Gribovskaya & Billard ("Learning Nonlinear Multi-Variate Motion Dynamics for
Real-Time Position and Orientation Control of Robotic Manipulators") evaluate
their method on two experiments whose recordings were never published.  This
script synthesises stand-in demonstrations with the same structure: a handful of
human-like demonstrations per task, each a smooth non-linear motion that starts
and ends at rest and converges to the pose of a target object.  The data are
plausible, not a reproduction of the original recordings.

Why kinesthetic (joint-space) synthesis
---------------------------------------
In the paper the robots were taught kinesthetically: the demonstrator guided the
arm by hand while its joint encoders were recorded, and the end-effector poses
are the forward kinematics of those joint angles.  This script does the same
with the robot models shipped in ``dsmp.robots`` (it imports ``dsmp``, so run it
with the project's environment): every demonstration is a joint trajectory
q(t) inside the joint limits, and the recorded poses are FK(q(t)).  Designing
the poses in Cartesian space instead would produce poses the arms cannot take:
the KATANA is kinematically a 5-DOF arm (its 6th joint is the gripper motor,
which does not move the tool centre point) and the HOAP-3 arm has 4 DOF, so
they reach only a 5- and a 4-dimensional set of the 6-D poses.  By construction
every pose written here -- target poses and whole demonstrations -- is exactly
reachable by the bundled model, so the tasks can be reproduced on the robots.

Tasks
-----
``katana_brick`` (4 demonstrations, 100 Hz, robot ``katana-6m180``)
    A Neuronics KATANA 6M180 (``dsmp/robots/urdf/katana_6m180.urdf``; base at the
    origin, z up) picks a brick on its left (pan +35 deg, about 0.33 m from
    the base axis, z ~ 0.09 m), lifts it (shoulder and elbow raise the forearm
    by ~35 deg: the brick rises by 5-15 cm above the higher of the pick and
    place points), carries it along the arc of the base pan to a container on
    its right (pan -30 deg, ~0.38 m, z ~ 0.11 m) and sets it down there.  So
    far from the base the 5-DOF arm cannot point the gripper straight down: its
    approach axis is tilted ~30-35 deg outward from the vertical.  While
    carrying, the demonstrator first holds the gripper's heading (the wrist roll
    counter-rotates the pan, the wrist lift compensates the lift), then turns it
    to line up with the container: the orientation changes by 40-90 degrees in
    total and lags the position.  The gripper motor (joint 6) stays at the
    middle of its range, closed on the brick.  Workspace: every position lies
    0.15-0.50 m from the base axis horizontally, at z = 0.05-0.45 m.  Output:
    ``katana_brick/demo_1.csv`` ... ``demo_4.csv`` with columns
    ``t,x,y,z,qw,qx,qy,qz,target_x,...,target_qz``; lengths in metres,
    orientation as unit quaternions (scalar first, sign continuous along each
    demonstration, starting with qw >= 0).

``hoap3_grasp`` (4 demonstrations, 50 Hz, robot ``hoap3-arm``)
    The 4-DOF right arm of a Fujitsu HOAP-3 humanoid
    (``dsmp/robots/urdf/hoap3_arm.urdf``: shoulder pitch, shoulder roll,
    upper-arm yaw, elbow; shoulder at the origin, x forward, z up) moves the
    hand from low in front of the body (about (0.12, -0.11, -0.17) m) to a
    thin box in front of and below the shoulder (about (0.18, -0.03, -0.11) m)
    along a curved path: the arm abducts and raises on the way, so the hand
    swings out (-y), forward and up by 4-7 cm off the straight line, while the
    upper-arm yaw turns the hand early and the elbow flexes late.  It must
    arrive with one specific hand orientation because its clench is small; the
    hand orientation changes by 40-70 degrees during the approach.
    Workspace: within 0.25 m of the shoulder and inside x = 0.08-0.22 m,
    y = -0.15-0.05 m, z = -0.20-0.00 m.  Output: one file
    ``hoap3_grasp/demos.csv`` with a ``demo`` column (1..4), lengths in
    MILLIMETRES and orientation as the paper's axis-angle columns
    ``sx,sy,sz,phi`` (unit axis, phi in radians in [0, pi]; the hand
    orientation stays 10-170 degrees from the identity, so the axis never
    jumps).  The target orientation is still given as a quaternion
    ``target_qw..target_qz``.

How a demonstration is built
----------------------------
* Each task has a nominal goal configuration (grasp / release pose) and a
  nominal start configuration (``TaskSpec.q_goal_deg`` / ``q_start_deg``),
  both at least 15 degrees from every joint limit.
  Each demonstration varies them joint by joint (uniformly, a few degrees for
  the goal: the object is placed slightly differently, so the target poses
  differ by a few cm and degrees; more for the start: starts several cm and up
  to ~15 degrees apart at the end effector).
* Joint trajectory, with a phase s in [0, 1] (below): every joint j blends from
  start to goal with its own monotone progress profile P_j(s) (a lead or lag
  ``s + lead s (1 - s)``, optionally delayed towards ``3 s^2 - 2 s^3``), plus
  coupling terms ``g Delta_k (P_j - P_k)`` (a joint that compensates another
  one's motion for a while), plus a via offset times a bump B(s) (0 at both
  ends, 1 at s = 0.5, flat-topped for the KATANA lift), plus random sine terms
  ``sum_k c_k sin(k pi s)`` of about a degree.  All extra terms vanish at
  s = 0 and s = 1, so q starts and ends exactly at the start and goal
  configurations.  The via configuration reported below is q at s = 0.5.
* Timing: minimum-jerk scaling s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 of a
  slightly time-warped phase tau (per-demonstration asymmetry), with a
  per-demonstration duration (katana 3-5 s, hoap3 2-2.8 s, which keeps its
  single file under 100 kB).  Since ds/dtau and
  d2s/dtau2 vanish at both ends, every joint starts and ends at rest.
* A motionless head and tail of 0.3-0.6 s (per demonstration) surround the
  motion.
* Poses: the noise-free end-effector pose of every sample is FK(q(t)) of the
  bundled model (``dsmp.robots.ee_pose``); the target columns are FK(q_goal)
  (the object's pose is the pose the end effector must have at the end), so in
  the target frame every motion converges exactly to the origin with identity
  orientation.
* Tracker noise on the measured poses only, independent per sample: Gaussian
  with 1 mm standard deviation per position axis, and a random rotation vector
  with 1 degree standard deviation per axis applied in the end-effector frame.
  The target columns are noise-free and constant within a demonstration.

Everything is expressed in the robot's base frame (the KATANA's mounting face,
the HOAP-3's shoulder).  Times start at 0.0 with a uniform step.

Determinism and regeneration
----------------------------
All randomness comes from ``numpy.random.default_rng`` seeded from the single
constant ``SEED`` (one child stream per task), and numbers are written with
fixed formats and ``\\n`` line endings, so running::

    python sample_data/generate.py

from the repository root with the project's environment (or from anywhere:
output paths are resolved from this file's location) rewrites exactly the same
bytes every time.  Before writing, the script checks: every sample's noise-free
pose is FK of a configuration inside the joint limits (recomputed; by
construction every joint of every sample stays at least 15 degrees inside its
limits) and the target is FK of the final configuration; workspace, lift and
rotation ranges; rest at both ends; the final measured pose lies within 6 mm
and 6 degrees of the target.  It then parses the text it is about to write (no
NaN, times from 0 with a uniform step, unit quaternions with qw >= 0 at the
start and no sign jump, unit axes and phi in [0, pi], the final pose in the
target frame near the identity, files under 100 kB) and raises if a check
fails.  It prints the chosen configurations (start, via, goal per
demonstration), the start and target spreads, and per demonstration the path
length, the start-to-goal rotation angle and how much of it is done at half the
path length.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dsmp.robots import Robot, ee_pose, load_robot, within_limits

SEED = 20100503
NUM_DEMOS = 4
OUTPUT_DIR = Path(__file__).resolve().parent

POS_NOISE_STD_M = 1.0e-3
ROT_NOISE_STD_RAD = np.deg2rad(1.0)
REST_RANGE_S = (0.3, 0.6)
TIME_WARP_RANGE = (-0.25, 0.25)
NUM_PERTURBATION_TERMS = 3
LIMIT_MARGIN_DEG = 15.0  # every joint of every sample (start, goal and the motion)
MAX_FILE_BYTES = 100_000

TARGET_COLUMNS = ["target_x", "target_y", "target_z",
                  "target_qw", "target_qx", "target_qy", "target_qz"]


@dataclass(frozen=True)
class TaskSpec:
    """Robot, joint-space design and timing of one synthetic task (angles in degrees)."""

    name: str
    robot: str
    rate_hz: float
    duration_range_s: tuple[float, float]
    q_start_deg: tuple[float, ...]  # nominal start configuration
    start_spread_deg: tuple[float, ...]  # half-width of the uniform per-demo variation
    q_goal_deg: tuple[float, ...]  # nominal goal (grasp / release) configuration
    goal_spread_deg: tuple[float, ...]
    via_offset_deg: tuple[float, ...]  # mid-motion offset from the blended configuration
    via_scale_range: tuple[float, float]  # per-demo scale of the via offset
    via_flatness: float  # 0: sine bump, towards 1: flat-topped bump
    joint_lead: tuple[float, ...]  # lead (> 0) or lag (< 0) of each joint's progress
    lead_spread: float  # half-width of the per-demo variation of every lead
    joint_delay: tuple[float, ...]  # 0..1: progress slow at the start, done early
    couplings: tuple[tuple[int, int, float], ...]  # (joint, driver joint, gain)
    perturbation_deg: float  # scale of the random sine terms per joint
    rot_angle_range_deg: tuple[float, float]  # allowed start-to-goal rotation


@dataclass(frozen=True)
class Demo:
    """One synthetic demonstration: joint trajectory, poses (world frame, metres), target."""

    t: np.ndarray
    q: np.ndarray  # (N, nq) joint trajectory, radians
    clean_position: np.ndarray  # FK(q), noise-free
    clean_rotation: Rotation
    position: np.ndarray  # measured (tracker noise)
    rotation: Rotation
    target_position: np.ndarray  # FK(q_goal)
    target_rotation: Rotation
    q_via: np.ndarray  # q at phase s = 0.5
    head_samples: int  # samples of the motionless head and tail
    tail_samples: int


# Joints: pan, shoulder lift, elbow lift, wrist lift, wrist roll, gripper motor.
# The brick lies on the table at pan +35 deg; the container stands at pan -30 deg.  At mid
# motion the shoulder and elbow raise the forearm by ~36 deg (the lift) while the wrist lift
# bends down by 34 deg, keeping the gripper roughly at its tilt.  The pan is delayed (lift
# first, set down last).  The wrist roll turns about the approach axis, which points down, so
# a positive roll turns the gripper's heading like a positive pan: with the coupling
# (roll, pan, +1) the roll counter-rotates the pan and the heading follows the roll's own
# lagging profile (held while carrying, then turned to the container's).  The gripper motor
# is held at the middle of its range (42 deg wide: 21 deg from both stops).
KATANA = TaskSpec(
    name="katana_brick",
    robot="katana-6m180",
    rate_hz=100.0,
    duration_range_s=(3.0, 5.0),
    q_start_deg=(35.0, 80.0, -96.0, 42.0, 0.0, -4.0),
    start_spread_deg=(6.0, 2.0, 3.0, 5.0, 6.0, 0.0),
    q_goal_deg=(-30.0, 70.0, -80.0, 45.0, -20.0, -4.0),
    goal_spread_deg=(3.0, 2.0, 3.0, 3.0, 3.0, 0.0),
    via_offset_deg=(0.0, 8.0, 28.0, 34.0, 0.0, 0.0),
    via_scale_range=(0.85, 1.15),
    via_flatness=0.8,
    joint_lead=(0.0, 0.0, 0.0, 0.0, -0.6, 0.0),
    lead_spread=0.1,
    joint_delay=(0.6, 0.0, 0.0, 0.0, 0.0, 0.0),
    couplings=((4, 0, 1.0),),
    perturbation_deg=1.5,
    rot_angle_range_deg=(40.0, 90.0),
)

# Joints: shoulder pitch, shoulder roll, upper-arm yaw, elbow.  The hand starts low in front
# of the body and ends at the box, in front of and below the shoulder.  Mid motion the arm is
# abducted further and raised (the hand swings out and up, a curved approach); the upper-arm
# yaw leads (the hand turns early), the elbow lags.
HOAP3 = TaskSpec(
    name="hoap3_grasp",
    robot="hoap3-arm",
    rate_hz=50.0,
    duration_range_s=(2.0, 2.8),
    q_start_deg=(-15.0, -28.0, -12.0, -70.0),
    start_spread_deg=(5.0, 5.0, 6.0, 5.0),
    q_goal_deg=(20.0, -50.0, 40.0, -85.0),
    goal_spread_deg=(2.0, 2.0, 3.0, 2.0),
    via_offset_deg=(10.0, -15.0, 0.0, 5.0),
    via_scale_range=(0.85, 1.15),
    via_flatness=0.0,
    joint_lead=(-0.2, 0.3, 0.7, -0.5),
    lead_spread=0.1,
    joint_delay=(0.0, 0.0, 0.0, 0.0),
    couplings=(),
    perturbation_deg=1.0,
    rot_angle_range_deg=(40.0, 70.0),
)

KATANA_RADIUS_RANGE_M = (0.15, 0.50)
KATANA_Z_RANGE_M = (0.05, 0.45)
KATANA_LIFT_RANGE_M = (0.05, 0.15)
HOAP3_BOX_M = ((0.08, 0.22), (-0.15, 0.05), (-0.20, 0.0))
HOAP3_MAX_REACH_M = 0.25


# ---------------------------------------------------------------------------
# Time scaling and joint profiles
# ---------------------------------------------------------------------------

def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5."""
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def skew_profile(s: np.ndarray, lead: float) -> np.ndarray:
    """Monotone reshaping s + lead * s (1 - s) of a [0, 1] profile (|lead| < 1).

    A positive lead makes the profile run ahead of ``s``, a negative one lag.
    """
    return s + lead * s * (1.0 - s)


def smoothstep(s: np.ndarray) -> np.ndarray:
    """Cubic smoothstep 3 s^2 - 2 s^3 (zero slope at both ends)."""
    return s**2 * (3.0 - 2.0 * s)


def progress_profile(s: np.ndarray, lead: float, delay: float) -> np.ndarray:
    """Monotone 0 -> 1 progress of one joint: delayed towards smoothstep, then skewed."""
    return skew_profile((1.0 - delay) * s + delay * smoothstep(s), lead)


def via_bump(s: np.ndarray, flatness: float) -> np.ndarray:
    """Bump that is 0 at s = 0 and s = 1, 1 at s = 0.5, flat-topped if flatness -> 1."""
    return (1.0 - flatness) * np.sin(np.pi * s) + flatness * (1.0 - (2.0 * s - 1.0) ** 4)


def sine_perturbation(s: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Sum_k c_k sin(k pi s): a random smooth term per joint vanishing at s = 0 and 1."""
    k = np.arange(1, coefficients.shape[0] + 1)
    return np.sin(np.pi * np.outer(s, k)) @ coefficients


def joint_path(s: np.ndarray, q_start: np.ndarray, q_goal: np.ndarray, spec: TaskSpec,
               leads: np.ndarray, via_offset: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
    """Configurations (len(s), nq) along the phase s: start at s = 0, goal at s = 1."""
    delta = q_goal - q_start
    progress = np.column_stack([progress_profile(s, lead, delay)
                                for lead, delay in zip(leads, spec.joint_delay, strict=True)])
    q = q_start + progress * delta
    for joint, driver, gain in spec.couplings:
        q[:, joint] += gain * delta[driver] * (progress[:, joint] - progress[:, driver])
    q += np.outer(via_bump(s, spec.via_flatness), via_offset)
    return q + sine_perturbation(s, coeffs)


# ---------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------

def rotation_from_wxyz(quat: np.ndarray) -> Rotation:
    """scipy Rotation from scalar-first quaternions."""
    return Rotation.from_quat(np.atleast_2d(quat)[:, [1, 2, 3, 0]])


def forward_kinematics(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """End-effector positions (N, 3) and scalar-first quaternions (N, 4) of configurations."""
    poses = [ee_pose(robot, row) for row in np.atleast_2d(q)]
    return np.array([p for p, _ in poses]), np.array([w for _, w in poses])


def limit_margin_deg(robot: Robot, q: np.ndarray) -> float:
    """Smallest distance (degrees) of any joint of any configuration to its limits."""
    q = np.atleast_2d(q)
    return float(np.rad2deg(np.minimum(q - robot.lower, robot.upper - q).min()))


# ---------------------------------------------------------------------------
# Demonstration synthesis
# ---------------------------------------------------------------------------

def synthesize_demo(rng: np.random.Generator, spec: TaskSpec, robot: Robot) -> Demo:
    """Draw one demonstration's configurations and timing, run FK and add tracker noise."""
    nq = robot.nq
    q_goal = np.deg2rad(np.asarray(spec.q_goal_deg)
                        + rng.uniform(-1.0, 1.0, nq) * np.asarray(spec.goal_spread_deg))
    q_start = np.deg2rad(np.asarray(spec.q_start_deg)
                         + rng.uniform(-1.0, 1.0, nq) * np.asarray(spec.start_spread_deg))
    duration = rng.uniform(*spec.duration_range_s)
    head = rng.uniform(*REST_RANGE_S)
    tail = rng.uniform(*REST_RANGE_S)
    warp = rng.uniform(*TIME_WARP_RANGE)
    via_offset = np.deg2rad(spec.via_offset_deg) * rng.uniform(*spec.via_scale_range)
    leads = np.asarray(spec.joint_lead) + rng.uniform(-spec.lead_spread, spec.lead_spread, nq)
    k = np.arange(1, NUM_PERTURBATION_TERMS + 1)[:, None]
    coeffs = rng.normal(0.0, np.deg2rad(spec.perturbation_deg), (NUM_PERTURBATION_TERMS, nq)) / k
    held = ((np.asarray(spec.q_start_deg) == np.asarray(spec.q_goal_deg))
            & (np.asarray(spec.start_spread_deg) == 0.0)
            & (np.asarray(spec.goal_spread_deg) == 0.0))
    coeffs[:, held] = 0.0  # a joint held fixed (the KATANA gripper) does not wobble

    head_samples = round(head * spec.rate_hz)
    tail_samples = round(tail * spec.rate_hz)
    motion_samples = round(duration * spec.rate_hz)
    num_samples = head_samples + motion_samples + tail_samples + 1
    t = np.arange(num_samples) / spec.rate_hz
    tau = np.clip((np.arange(num_samples) - head_samples) / motion_samples, 0.0, 1.0)
    tau = tau + warp * tau * (1.0 - tau)  # asymmetric, still monotone time warp
    s = min_jerk(tau)

    q = joint_path(s, q_start, q_goal, spec, leads, via_offset, coeffs)
    q[tau == 0.0] = q_start  # exact rest (the sine terms leave ~1e-17 rad)
    q[tau == 1.0] = q_goal
    q_via = joint_path(np.array([0.5]), q_start, q_goal, spec, leads, via_offset, coeffs)[0]

    clean_position, clean_quat = forward_kinematics(robot, q)
    clean_rotation = rotation_from_wxyz(clean_quat)
    target_position, target_quat = forward_kinematics(robot, q_goal)

    # Tracker noise, independent per sample.
    position = clean_position + rng.normal(0.0, POS_NOISE_STD_M, clean_position.shape)
    rotation = clean_rotation * Rotation.from_rotvec(
        rng.normal(0.0, ROT_NOISE_STD_RAD, (num_samples, 3)))
    return Demo(t, q, clean_position, clean_rotation, position, rotation, target_position[0],
                rotation_from_wxyz(target_quat[0]), q_via, head_samples, tail_samples)


def task_demos(rng: np.random.Generator, spec: TaskSpec, robot: Robot) -> list[Demo]:
    """The demonstrations of one task."""
    return [synthesize_demo(rng, spec, robot) for _ in range(NUM_DEMOS)]


# ---------------------------------------------------------------------------
# Orientation encodings
# ---------------------------------------------------------------------------

def quat_wxyz(rotation: Rotation) -> np.ndarray:
    """Scalar-first quaternions, canonical sign (qw >= 0)."""
    q = rotation.as_quat()
    q = np.atleast_2d(q)[:, [3, 0, 1, 2]]
    return np.where(q[:, :1] < 0.0, -q, q)


def continuous_quat_wxyz(rotation: Rotation) -> np.ndarray:
    """Scalar-first quaternions with qw >= 0 at the start and no sign jumps."""
    q = quat_wxyz(rotation)
    flips = np.einsum("ij,ij->i", q[1:], q[:-1]) < 0.0
    signs = np.cumprod(np.concatenate([[1.0], np.where(flips, -1.0, 1.0)]))
    return q * signs[:, None]


def axis_angle(rotation: Rotation) -> np.ndarray:
    """Axis-angle columns (sx, sy, sz, phi) with unit axis and phi in [0, pi]."""
    q = quat_wxyz(rotation)
    vec_norm = np.linalg.norm(q[:, 1:], axis=1)
    phi = 2.0 * np.arctan2(vec_norm, q[:, 0])
    axis = np.tile([1.0, 0.0, 0.0], (len(q), 1))
    nonzero = vec_norm > 1e-12
    axis[nonzero] = q[nonzero, 1:] / vec_norm[nonzero, None]
    return np.column_stack([axis, phi])


# ---------------------------------------------------------------------------
# Checks and statistics
# ---------------------------------------------------------------------------

def path_length(position: np.ndarray) -> float:
    """Length of a polyline."""
    return float(np.linalg.norm(np.diff(position, axis=0), axis=1).sum())


def rotation_angle_deg(a: Rotation, b: Rotation) -> np.ndarray:
    """Angle(s) of the relative rotation a^-1 b, degrees."""
    return np.atleast_1d(np.rad2deg((a.inv() * b).magnitude()))


def katana_lift(demo: Demo) -> float:
    """Height of the carry above the higher of the pick and place positions."""
    z = demo.clean_position[:, 2]
    return float(z.max() - max(z[0], z[-1]))


def orientation_lag(demo: Demo) -> float:
    """Fraction of the start-to-goal rotation done when half the path length is covered."""
    steps = np.linalg.norm(np.diff(demo.clean_position, axis=0), axis=1)
    travelled = np.concatenate([[0.0], np.cumsum(steps)])
    half = int(np.searchsorted(travelled, 0.5 * travelled[-1]))
    total = rotation_angle_deg(demo.clean_rotation[0], demo.target_rotation)[0]
    remaining = rotation_angle_deg(demo.clean_rotation[half], demo.target_rotation)[0]
    return float(1.0 - remaining / total)


def check_demo(demo: Demo, spec: TaskSpec, robot: Robot) -> None:
    """Raise if a demonstration violates the documented properties."""
    name = spec.name
    # Joint limits: every sample is a configuration inside the limits (with the margin).
    for q in demo.q:
        if not within_limits(robot, q):
            raise ValueError(f"{name}: configuration outside the joint limits: {q}")
    margin = limit_margin_deg(robot, demo.q)
    if margin < LIMIT_MARGIN_DEG:
        raise ValueError(f"{name}: a joint comes {margin:.1f} deg from its limit")
    # Every noise-free pose is FK of its configuration, and the target is FK(q_goal).
    fk_position, fk_quat = forward_kinematics(robot, demo.q)
    fk_error = rotation_angle_deg(rotation_from_wxyz(fk_quat), demo.clean_rotation).max()
    if np.abs(fk_position - demo.clean_position).max() > 1e-12 or fk_error > 1e-9:
        raise ValueError(f"{name}: a noise-free pose is not FK of its configuration")
    goal_position, goal_quat = forward_kinematics(robot, demo.q[-1])
    if (np.abs(goal_position[0] - demo.target_position).max() > 1e-12
            or rotation_angle_deg(rotation_from_wxyz(goal_quat), demo.target_rotation)[0] > 1e-9):
        raise ValueError(f"{name}: the target pose is not FK of the final configuration")
    # Rest at both ends: the joints do not move during the head and the tail.
    min_rest = round(REST_RANGE_S[0] * spec.rate_hz)
    head, tail = demo.q[: demo.head_samples + 1], demo.q[-demo.tail_samples - 1:]
    if (min(demo.head_samples, demo.tail_samples) < min_rest
            or np.ptp(head, axis=0).max() > 0.0 or np.ptp(tail, axis=0).max() > 0.0):
        raise ValueError(f"{name}: no motionless head and tail of {REST_RANGE_S[0]} s")
    # Total rotation and convergence of the measured poses.
    total_angle = rotation_angle_deg(demo.target_rotation, demo.clean_rotation[0])[0]
    low, high = spec.rot_angle_range_deg
    if not low <= total_angle <= high:
        raise ValueError(f"{name}: rotation {total_angle:.1f} deg outside [{low}, {high}]")
    end_pos_err = np.linalg.norm(demo.position[-1] - demo.target_position)
    end_rot_err = rotation_angle_deg(demo.target_rotation, demo.rotation[-1])[0]
    if end_pos_err > 6.0 * POS_NOISE_STD_M or end_rot_err > 6.0 * np.rad2deg(ROT_NOISE_STD_RAD):
        raise ValueError(f"{name}: end pose error {end_pos_err:.4f} m, {end_rot_err:.2f} deg")
    # Workspace.
    p = demo.position
    if spec is KATANA:
        radius = np.linalg.norm(p[:, :2], axis=1)
        ok = (KATANA_RADIUS_RANGE_M[0] <= radius.min() and radius.max() <= KATANA_RADIUS_RANGE_M[1]
              and KATANA_Z_RANGE_M[0] <= p[:, 2].min() and p[:, 2].max() <= KATANA_Z_RANGE_M[1])
        lift = katana_lift(demo)
        if not KATANA_LIFT_RANGE_M[0] <= lift <= KATANA_LIFT_RANGE_M[1]:
            raise ValueError(f"{name}: the brick is lifted by {lift:.3f} m")
    else:
        ok = np.linalg.norm(p, axis=1).max() <= HOAP3_MAX_REACH_M and all(
            lo <= p[:, i].min() and p[:, i].max() <= hi
            for i, (lo, hi) in enumerate(HOAP3_BOX_M))
        phi = axis_angle(demo.rotation)[:, 3]
        if not (np.deg2rad(10.0) < phi.min() and phi.max() < np.deg2rad(170.0)):
            raise ValueError(f"{name}: axis-angle too close to 0 or pi (axis may jump)")
    if not ok:
        raise ValueError(f"{name}: positions leave the workspace")


def check_table(name: str, text: str, quat_columns: slice | None) -> np.ndarray:
    """Parse CSV text about to be written and check its numbers; return the table."""
    if len(text.encode("ascii")) > MAX_FILE_BYTES:
        raise ValueError(f"{name}: {len(text)} bytes, more than {MAX_FILE_BYTES}")
    table = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1)
    if not np.all(np.isfinite(table)):
        raise ValueError(f"{name}: NaN or infinite values")
    if quat_columns is not None:
        quat = table[:, quat_columns]
        if np.abs(np.linalg.norm(quat, axis=1) - 1.0).max() > 1e-5 or quat[0, 0] < 0.0:
            raise ValueError(f"{name}: quaternions not unit or qw < 0 at the start")
        if np.einsum("ij,ij->i", quat[1:], quat[:-1]).min() <= 0.0:
            raise ValueError(f"{name}: quaternion sign jumps")
    target_quat = table[:, -4:]
    if np.abs(np.linalg.norm(target_quat, axis=1) - 1.0).max() > 1e-5:
        raise ValueError(f"{name}: target quaternions not unit")
    return table


def check_times(name: str, t: np.ndarray, rate_hz: float) -> None:
    """Times start at 0 and increase with the uniform step."""
    if t[0] != 0.0 or not np.allclose(np.diff(t), 1.0 / rate_hz, rtol=0.0, atol=1e-9):
        raise ValueError(f"{name}: times do not start at 0 and increase uniformly")


def check_final_pose(name: str, position: np.ndarray, rotation: Rotation,
                     target_position: np.ndarray, target_quat: np.ndarray) -> None:
    """Measured final pose in the target frame: near the origin and identity."""
    target = rotation_from_wxyz(target_quat)
    err_pos = np.linalg.norm(target.inv().apply(position - target_position))
    err_deg = rotation_angle_deg(target, rotation).max()
    if err_pos > 6.0 * POS_NOISE_STD_M or err_deg > 6.0 * np.rad2deg(ROT_NOISE_STD_RAD):
        raise ValueError(f"{name}: final pose in the target frame {err_pos * 1e3:.1f} mm, "
                         f"{err_deg:.1f} deg from identity")


# ---------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------

def target_columns(demo: Demo, length_scale: float) -> np.ndarray:
    """Constant target pose columns (position scaled, scalar-first quaternion)."""
    row = np.concatenate([demo.target_position * length_scale,
                          quat_wxyz(demo.target_rotation)[0]])
    return np.tile(row, (len(demo.t), 1))


def csv_text(header: list[str], rows: np.ndarray, formats: list[str]) -> str:
    """CSV text with one header row, fixed number formats and '\\n' endings."""
    line_format = ",".join(formats)
    lines = [",".join(header)] + [line_format % tuple(row) for row in rows]
    return "\n".join(lines) + "\n"


def katana_files(demos: list[Demo]) -> dict[Path, str]:
    """One CSV per demonstration, metres and quaternions; checked."""
    header = ["t", "x", "y", "z", "qw", "qx", "qy", "qz", *TARGET_COLUMNS]
    formats = ["%.4f"] + ["%.6f"] * 14
    files = {}
    for index, demo in enumerate(demos, start=1):
        rows = np.column_stack([demo.t, demo.position, continuous_quat_wxyz(demo.rotation),
                                target_columns(demo, 1.0)])
        path = OUTPUT_DIR / KATANA.name / f"demo_{index}.csv"
        text = csv_text(header, rows, formats)
        table = check_table(path.name, text, slice(4, 8))
        check_times(path.name, table[:, 0], KATANA.rate_hz)
        check_final_pose(path.name, table[-1, 1:4], rotation_from_wxyz(table[-1, 4:8]),
                         table[-1, 8:11], table[-1, 11:15])
        files[path] = text
    return files


def hoap3_files(demos: list[Demo]) -> dict[Path, str]:
    """A single CSV with a demo column, millimetres and axis-angle orientation; checked."""
    header = ["t", "demo", "x", "y", "z", "sx", "sy", "sz", "phi", *TARGET_COLUMNS]
    formats = (["%.4f", "%d"] + ["%.4f"] * 3 + ["%.6f"] * 4
               + ["%.4f"] * 3 + ["%.6f"] * 4)
    blocks = [
        np.column_stack([demo.t, np.full(len(demo.t), index), demo.position * 1000.0,
                         axis_angle(demo.rotation), target_columns(demo, 1000.0)])
        for index, demo in enumerate(demos, start=1)
    ]
    path = OUTPUT_DIR / HOAP3.name / "demos.csv"
    text = csv_text(header, np.vstack(blocks), formats)
    table = check_table(path.name, text, None)
    if not np.array_equal(np.unique(table[:, 1]), np.arange(1, NUM_DEMOS + 1)):
        raise ValueError(f"{path.name}: demo column is not 1..{NUM_DEMOS}")
    for index in range(1, NUM_DEMOS + 1):
        block = table[table[:, 1] == index]
        name = f"{path.name} demo {index}"
        check_times(name, block[:, 0], HOAP3.rate_hz)
        axis, phi = block[:, 5:8], block[:, 8]
        if np.abs(np.linalg.norm(axis, axis=1) - 1.0).max() > 1e-5 or not (
                0.0 <= phi.min() and phi.max() <= np.pi):
            raise ValueError(f"{name}: axis not unit or phi outside [0, pi]")
        last = block[-1]
        check_final_pose(name, last[2:5] / 1000.0,
                         Rotation.from_rotvec(last[5:8] * last[8]),
                         last[9:12] / 1000.0, last[12:16])
    files = {path: text}
    return files


def write_files(files: dict[Path, str]) -> None:
    """Write checked CSV texts."""
    for path, text in files.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", encoding="ascii", newline="\n") as f:
            f.write(text)


def report(spec: TaskSpec, robot: Robot, demos: list[Demo], files: dict[Path, str]) -> None:
    """Print the configurations and per-demonstration statistics."""
    print(f"{spec.name} (robot {robot.name}, joints {', '.join(robot.joint_names)})")
    print(f"  nominal start {spec.q_start_deg} deg, goal {spec.q_goal_deg} deg")
    for index, demo in enumerate(demos, start=1):
        start_q, via_q, goal_q = (np.round(np.rad2deg(q), 1)
                                  for q in (demo.q[0], demo.q_via, demo.q[-1]))
        print(f"  demo {index}: start {start_q} via {via_q} goal {goal_q} deg; "
              f"margin {limit_margin_deg(robot, demo.q):.1f} deg")
        start = demo.clean_position[0]
        rotation = rotation_angle_deg(demo.clean_rotation[0], demo.target_rotation)[0]
        peak = rotation_angle_deg(demo.clean_rotation, demo.target_rotation).max()
        extra = f", lift {katana_lift(demo) * 100:.1f} cm" if spec is KATANA else ""
        print(f"      start pos {np.round(start * 1000.0, 1)} mm, target pos "
              f"{np.round(demo.target_position * 1000.0, 1)} mm; "
              f"motion {demo.t[-1] - (demo.head_samples + demo.tail_samples) / spec.rate_hz:.2f} s "
              f"of {demo.t[-1]:.2f} s")
        print(f"      path length {path_length(demo.clean_position) * 100:.1f} cm, straight "
              f"{np.linalg.norm(start - demo.target_position) * 100:.1f} cm, rotation "
              f"{rotation:.1f} deg (max {peak:.1f}), rotation done at half path "
              f"{orientation_lag(demo):.0%}{extra}")
    starts = [d.clean_position[0] for d in demos]
    start_rots = [d.clean_rotation[0] for d in demos]
    targets = [d.target_position for d in demos]
    target_rots = [d.target_rotation for d in demos]
    pairs = list(combinations(range(len(demos)), 2))
    start_cm = max(np.linalg.norm(starts[i] - starts[j]) for i, j in pairs) * 100
    start_deg = max(rotation_angle_deg(start_rots[i], start_rots[j])[0] for i, j in pairs)
    target_cm = max(np.linalg.norm(targets[i] - targets[j]) for i, j in pairs) * 100
    target_deg = max(rotation_angle_deg(target_rots[i], target_rots[j])[0] for i, j in pairs)
    print(f"  start spread: max {start_cm:.1f} cm, {start_deg:.1f} deg apart; "
          f"target spread: max {target_cm:.1f} cm, {target_deg:.1f} deg")
    sizes = ", ".join(f"{p.name} {len(text)} B" for p, text in files.items())
    print(f"  files: {sizes}")


def main() -> None:
    """Synthesise both tasks, check them and write the CSV files."""
    katana_rng, hoap3_rng = (np.random.default_rng(seq)
                             for seq in np.random.SeedSequence(SEED).spawn(2))
    katana_robot = load_robot(KATANA.robot)
    hoap3_robot = load_robot(HOAP3.robot)
    for spec, robot in ((KATANA, katana_robot), (HOAP3, hoap3_robot)):
        for q in (spec.q_start_deg, spec.q_goal_deg):
            margin = limit_margin_deg(robot, np.deg2rad(q))
            if margin < LIMIT_MARGIN_DEG:
                raise ValueError(f"{spec.name}: nominal configuration {q} is {margin:.1f} deg "
                                 "from a limit")
    katana = task_demos(katana_rng, KATANA, katana_robot)
    hoap3 = task_demos(hoap3_rng, HOAP3, hoap3_robot)
    for demo in katana:
        check_demo(demo, KATANA, katana_robot)
    for demo in hoap3:
        check_demo(demo, HOAP3, hoap3_robot)
    files = katana_files(katana)
    hoap3_text = hoap3_files(hoap3)
    report(KATANA, katana_robot, katana, files)
    report(HOAP3, hoap3_robot, hoap3, hoap3_text)
    write_files({**files, **hoap3_text})


if __name__ == "__main__":
    main()
