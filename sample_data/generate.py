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

Tasks
-----
``katana_brick`` (4 demonstrations, 100 Hz)
    A Neuronics KATANA 6-DOF arm (reach ~0.6 m, base at the origin, base frame
    z up) picks a brick from a table, lifts it, carries it along a sideways arc,
    comes down onto a container and releases it there.  Meanwhile the gripper
    (pointing down) turns by 60-100 degrees in total, mostly about the vertical
    with some tilt, to line up with the container.  Workspace: every position
    lies 0.15-0.50 m from the base horizontally and at z = 0.05-0.45 m.
    Output: ``katana_brick/demo_1.csv`` ... ``demo_4.csv`` with columns
    ``t,x,y,z,qw,qx,qy,qz,target_x,...,target_qz``; lengths in metres,
    orientation as unit quaternions (scalar first, sign continuous along each
    demonstration, starting with qw >= 0).

``hoap3_grasp`` (4 demonstrations, 50 Hz)
    The 4-DOF arm of a Fujitsu HOAP-3 humanoid (upper arm ~0.11 m, forearm and
    hand ~0.17 m; shoulder at the origin, x forward, z up) approaches a thin box
    and must arrive with one specific hand orientation because its clench is
    small.  The hand orientation changes by 40-70 degrees during the approach.
    Workspace: within 0.25 m of the shoulder and inside x = 0.08-0.22 m,
    y = -0.15-0.05 m, z = -0.20-0.00 m (in front of and below the shoulder).
    Output: one file ``hoap3_grasp/demos.csv`` with a ``demo`` column (1..4),
    lengths in MILLIMETRES and orientation as the paper's axis-angle columns
    ``sx,sy,sz,phi`` (unit axis, phi in radians in [0, pi]).  The target
    orientation is still given as a quaternion ``target_qw..target_qz``.

How a demonstration is built
----------------------------
* Each demonstration has its own target pose (the container or the box), a few
  cm and a few degrees away from a nominal one.  The target pose is the pose
  the end effector must have at the end, so in the target frame every motion
  converges to the origin with identity orientation.
* Start poses are spread by several cm and by several to ~15 degrees.
* The motion is designed in the target frame: a curved base path (a lift bump
  along the vertical and a sideways arc, added to a time-scaled approach of the
  start offset) plus per-demonstration random sine perturbations that vanish at
  both ends.  The result is mapped to the world with the target pose.
* Timing: minimum-jerk scaling s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 of a
  slightly time-warped phase tau (per-demonstration asymmetry), with a
  per-demonstration duration (katana 3-5 s, hoap3 2-3.5 s).  Orientation
  follows the relative rotation vector scaled by a different, monotone profile
  of s (lagging for the katana, leading for the hoap3), plus a small vanishing
  perturbation, so orientation and position are correlated non-linearly.
* A motionless head and tail of 0.3-0.6 s (per demonstration) surround the
  motion.
* Tracker noise, independent per sample: Gaussian with 1 mm standard deviation
  per position axis, and a random rotation vector with 1 degree standard
  deviation per axis applied in the end-effector frame.  The target columns are
  noise-free and constant within a demonstration.

Everything is expressed in the world frame (robot base for the katana, shoulder
for the hoap3).  Times start at 0.0 with a uniform step.

Determinism and regeneration
----------------------------
All randomness comes from ``numpy.random.default_rng`` seeded from the single
constant ``SEED`` (one child stream per task), and numbers are written with
fixed formats and ``\\n`` line endings, so running::

    python sample_data/generate.py

from the repository root (or from anywhere: output paths are resolved from this
file's location) rewrites exactly the same bytes every time.  The script checks
workspace limits, rotation ranges and convergence before writing and raises if a
check fails.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

SEED = 20100503
NUM_DEMOS = 4
OUTPUT_DIR = Path(__file__).resolve().parent

POS_NOISE_STD_M = 1.0e-3
ROT_NOISE_STD_RAD = np.deg2rad(1.0)
REST_RANGE_S = (0.3, 0.6)
TIME_WARP_RANGE = (-0.25, 0.25)
NUM_PERTURBATION_TERMS = 3

TARGET_COLUMNS = ["target_x", "target_y", "target_z",
                  "target_qw", "target_qx", "target_qy", "target_qz"]


@dataclass(frozen=True)
class TaskSpec:
    """Shape, timing and workspace parameters of one synthetic task."""

    name: str
    rate_hz: float
    duration_range_s: tuple[float, float]
    lift_range_m: tuple[float, float]
    lift_flatness: float
    side_range_m: tuple[float, float]
    side_outward: bool
    progress_delay: float
    pos_perturbation_m: float
    rot_perturbation_rad: float
    rot_lead: float
    rot_lead_spread: float
    rot_angle_range_deg: tuple[float, float]


@dataclass(frozen=True)
class Demo:
    """One synthetic demonstration in the world frame (metres, rotations)."""

    t: np.ndarray
    position: np.ndarray
    rotation: Rotation
    target_position: np.ndarray
    target_rotation: Rotation


KATANA = TaskSpec(
    name="katana_brick",
    rate_hz=100.0,
    duration_range_s=(3.0, 5.0),
    lift_range_m=(0.12, 0.16),
    lift_flatness=0.8,
    side_range_m=(0.05, 0.09),
    side_outward=True,
    progress_delay=1.0,
    pos_perturbation_m=0.010,
    rot_perturbation_rad=np.deg2rad(4.0),
    rot_lead=-0.4,
    rot_lead_spread=0.1,
    rot_angle_range_deg=(60.0, 100.0),
)

HOAP3 = TaskSpec(
    name="hoap3_grasp",
    rate_hz=50.0,
    duration_range_s=(2.0, 3.5),
    lift_range_m=(0.020, 0.035),
    lift_flatness=0.0,
    side_range_m=(0.015, 0.030),
    side_outward=False,
    progress_delay=0.3,
    pos_perturbation_m=0.005,
    rot_perturbation_rad=np.deg2rad(3.0),
    rot_lead=0.6,
    rot_lead_spread=0.1,
    rot_angle_range_deg=(40.0, 70.0),
)

# Nominal poses (world frame, metres).  The gripper of the KATANA points down.
GRIPPER_DOWN = Rotation.from_euler("x", 180.0, degrees=True)
KATANA_START_POS = np.array([0.30, 0.22, 0.07])
KATANA_START_SPREAD_M = np.array([0.025, 0.025, 0.008])
KATANA_START_YAW_DEG = 0.0
KATANA_TARGET_POS = np.array([0.33, -0.20, 0.15])
KATANA_TARGET_SPREAD_M = np.array([0.015, 0.015, 0.008])
KATANA_TARGET_YAW_DEG = 75.0
KATANA_TARGET_TILT_DEG = 15.0
KATANA_START_ROT_SPREAD_DEG = 5.0
KATANA_TARGET_ROT_SPREAD_DEG = 2.5

HOAP3_START_POS = np.array([0.11, -0.09, -0.16])
HOAP3_START_SPREAD_M = np.array([0.015, 0.015, 0.012])
HOAP3_TARGET_POS = np.array([0.18, -0.03, -0.10])
HOAP3_TARGET_SPREAD_M = np.array([0.008, 0.008, 0.008])
HOAP3_TARGET_EULER_XYZ_DEG = np.array([75.0, 0.0, -20.0])
HOAP3_START_OFFSET_ROTVEC_DEG = np.array([0.0, 40.0, -35.0])
HOAP3_START_ROT_SPREAD_DEG = 5.0
HOAP3_TARGET_ROT_SPREAD_DEG = 2.5

KATANA_RADIUS_RANGE_M = (0.15, 0.50)
KATANA_Z_RANGE_M = (0.05, 0.45)
HOAP3_BOX_M = ((0.08, 0.22), (-0.15, 0.05), (-0.20, 0.0))
HOAP3_MAX_REACH_M = 0.25


# ---------------------------------------------------------------------------
# Time scaling and path shapes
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


def lift_bump(s: np.ndarray, flatness: float) -> np.ndarray:
    """Bump that is 0 at s = 0 and s = 1, 1 at s = 0.5, flat-topped if flatness -> 1."""
    return (1.0 - flatness) * np.sin(np.pi * s) + flatness * (1.0 - (2.0 * s - 1.0) ** 4)


def sine_perturbation(s: np.ndarray, coefficients: np.ndarray) -> np.ndarray:
    """Sum_k c_k sin(k pi s): a random smooth 3-D term vanishing at s = 0 and 1."""
    k = np.arange(1, coefficients.shape[0] + 1)
    return np.sin(np.pi * np.outer(s, k)) @ coefficients


def unit(v: np.ndarray) -> np.ndarray:
    """Normalise a vector."""
    return v / np.linalg.norm(v)


def random_rotation(rng: np.random.Generator, std_deg: float) -> Rotation:
    """Small random rotation: Gaussian rotation vector with std_deg per axis."""
    return Rotation.from_rotvec(rng.normal(0.0, np.deg2rad(std_deg), 3))


# ---------------------------------------------------------------------------
# Demonstration synthesis
# ---------------------------------------------------------------------------

def synthesize_demo(
    rng: np.random.Generator,
    spec: TaskSpec,
    start_position: np.ndarray,
    start_rotation: Rotation,
    target_position: np.ndarray,
    target_rotation: Rotation,
) -> Demo:
    """Build one noisy demonstration from start to target pose.

    The motion is designed in the target frame (where it ends at the origin
    with identity orientation) and mapped back to the world frame.
    """
    duration = rng.uniform(*spec.duration_range_s)
    head = rng.uniform(*REST_RANGE_S)
    tail = rng.uniform(*REST_RANGE_S)
    warp = rng.uniform(*TIME_WARP_RANGE)
    lift = rng.uniform(*spec.lift_range_m)
    side = rng.uniform(*spec.side_range_m)
    rot_lead = spec.rot_lead + rng.uniform(-spec.rot_lead_spread, spec.rot_lead_spread)
    k = np.arange(1, NUM_PERTURBATION_TERMS + 1)[:, None]
    pos_coeffs = rng.normal(0.0, spec.pos_perturbation_m, (NUM_PERTURBATION_TERMS, 3)) / k
    rot_coeffs = rng.normal(0.0, spec.rot_perturbation_rad, (NUM_PERTURBATION_TERMS, 3)) / k

    num_samples = round((head + duration + tail) * spec.rate_hz) + 1
    t = np.arange(num_samples) / spec.rate_hz
    tau = np.clip((t - head) / duration, 0.0, 1.0)
    tau = tau + warp * tau * (1.0 - tau)  # asymmetric, still monotone time warp
    s = min_jerk(tau)

    # Relative start pose and geometric helpers, all in the target frame.
    target_inv = target_rotation.inv()
    p0 = target_inv.apply(start_position - target_position)
    r0 = (target_inv * start_rotation).as_rotvec()
    up = target_inv.apply(np.array([0.0, 0.0, 1.0]))
    p0_vertical = float(p0 @ up)
    p0_horizontal = p0 - p0_vertical * up
    side_dir = unit(np.cross(up, p0_horizontal))
    midpoint_world = target_position + target_rotation.apply(0.5 * p0)
    outward = float(target_rotation.apply(side_dir)[:2] @ midpoint_world[:2]) > 0.0
    if outward != spec.side_outward:
        side_dir = -side_dir

    # Position: horizontal progress is delayed (lift first, set down last).
    progress = (1.0 - spec.progress_delay) * s + spec.progress_delay * smoothstep(s)
    rel_pos = (
        np.outer(1.0 - progress, p0_horizontal)
        + np.outer((1.0 - s) * p0_vertical + lift * lift_bump(s, spec.lift_flatness), up)
        + np.outer(side * np.sin(np.pi * s), side_dir)
        + sine_perturbation(s, pos_coeffs)
    )

    # Orientation: scaled relative rotation vector with its own profile.
    s_rot = skew_profile(s, rot_lead)
    rel_rotvec = np.outer(1.0 - s_rot, r0) + sine_perturbation(s_rot, rot_coeffs)
    rel_rot = Rotation.from_rotvec(rel_rotvec)

    position = target_position + target_rotation.apply(rel_pos)
    rotation = target_rotation * rel_rot

    # Tracker noise, independent per sample.
    position = position + rng.normal(0.0, POS_NOISE_STD_M, position.shape)
    rotation = rotation * Rotation.from_rotvec(
        rng.normal(0.0, ROT_NOISE_STD_RAD, (num_samples, 3)))
    return Demo(t, position, rotation, target_position, target_rotation)


def katana_demos(rng: np.random.Generator) -> list[Demo]:
    """Four brick-transport demonstrations of the KATANA arm."""
    demos = []
    for _ in range(NUM_DEMOS):
        start_pos = KATANA_START_POS + rng.normal(0.0, KATANA_START_SPREAD_M)
        start_rot = (Rotation.from_euler("z", KATANA_START_YAW_DEG, degrees=True)
                     * random_rotation(rng, KATANA_START_ROT_SPREAD_DEG) * GRIPPER_DOWN)
        target_pos = KATANA_TARGET_POS + rng.normal(0.0, KATANA_TARGET_SPREAD_M)
        target_rot = (Rotation.from_euler("z", KATANA_TARGET_YAW_DEG, degrees=True)
                      * Rotation.from_euler("x", KATANA_TARGET_TILT_DEG, degrees=True)
                      * random_rotation(rng, KATANA_TARGET_ROT_SPREAD_DEG) * GRIPPER_DOWN)
        demos.append(synthesize_demo(rng, KATANA, start_pos, start_rot, target_pos, target_rot))
    return demos


def hoap3_demos(rng: np.random.Generator) -> list[Demo]:
    """Four box-grasp approach demonstrations of the HOAP-3 arm."""
    nominal_target = Rotation.from_euler("xyz", HOAP3_TARGET_EULER_XYZ_DEG, degrees=True)
    start_offset = Rotation.from_rotvec(np.deg2rad(HOAP3_START_OFFSET_ROTVEC_DEG))
    demos = []
    for _ in range(NUM_DEMOS):
        start_pos = HOAP3_START_POS + rng.normal(0.0, HOAP3_START_SPREAD_M)
        start_rot = (nominal_target * start_offset
                     * random_rotation(rng, HOAP3_START_ROT_SPREAD_DEG))
        target_pos = HOAP3_TARGET_POS + rng.normal(0.0, HOAP3_TARGET_SPREAD_M)
        target_rot = nominal_target * random_rotation(rng, HOAP3_TARGET_ROT_SPREAD_DEG)
        demos.append(synthesize_demo(rng, HOAP3, start_pos, start_rot, target_pos, target_rot))
    return demos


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
# Checks
# ---------------------------------------------------------------------------

def check_demo(demo: Demo, spec: TaskSpec) -> None:
    """Raise if a demonstration violates the documented properties."""
    total_angle = np.rad2deg((demo.target_rotation.inv() * demo.rotation[0]).magnitude())
    low, high = spec.rot_angle_range_deg
    if not low <= total_angle <= high:
        raise ValueError(f"{spec.name}: rotation {total_angle:.1f} deg outside [{low}, {high}]")
    end_pos_err = np.linalg.norm(demo.position[-1] - demo.target_position)
    end_rot_err = np.rad2deg((demo.target_rotation.inv() * demo.rotation[-1]).magnitude())
    if end_pos_err > 6.0 * POS_NOISE_STD_M or end_rot_err > 6.0 * np.rad2deg(ROT_NOISE_STD_RAD):
        raise ValueError(f"{spec.name}: end pose error {end_pos_err:.4f} m, {end_rot_err:.2f} deg")
    p = demo.position
    if spec is KATANA:
        radius = np.linalg.norm(p[:, :2], axis=1)
        ok = (KATANA_RADIUS_RANGE_M[0] <= radius.min() and radius.max() <= KATANA_RADIUS_RANGE_M[1]
              and KATANA_Z_RANGE_M[0] <= p[:, 2].min() and p[:, 2].max() <= KATANA_Z_RANGE_M[1])
    else:
        ok = np.linalg.norm(p, axis=1).max() <= HOAP3_MAX_REACH_M and all(
            lo <= p[:, i].min() and p[:, i].max() <= hi
            for i, (lo, hi) in enumerate(HOAP3_BOX_M))
        phi = axis_angle(demo.rotation)[:, 3]
        if not (np.deg2rad(10.0) < phi.min() and phi.max() < np.deg2rad(170.0)):
            raise ValueError(f"{spec.name}: axis-angle too close to 0 or pi (axis may jump)")
    if not ok:
        raise ValueError(f"{spec.name}: positions leave the workspace")


# ---------------------------------------------------------------------------
# Output
# ---------------------------------------------------------------------------

def target_columns(demo: Demo, length_scale: float) -> np.ndarray:
    """Constant target pose columns (position scaled, scalar-first quaternion)."""
    row = np.concatenate([demo.target_position * length_scale,
                          quat_wxyz(demo.target_rotation)[0]])
    return np.tile(row, (len(demo.t), 1))


def write_csv(path: Path, header: list[str], rows: np.ndarray, formats: list[str]) -> None:
    """Write a CSV with one header row, fixed number formats and '\\n' endings."""
    path.parent.mkdir(parents=True, exist_ok=True)
    line_format = ",".join(formats)
    lines = [",".join(header)] + [line_format % tuple(row) for row in rows]
    with path.open("w", encoding="ascii", newline="\n") as f:
        f.write("\n".join(lines) + "\n")


def write_katana(demos: list[Demo]) -> None:
    """One CSV per demonstration, metres and quaternions."""
    header = ["t", "x", "y", "z", "qw", "qx", "qy", "qz", *TARGET_COLUMNS]
    formats = ["%.4f"] + ["%.6f"] * 14
    for index, demo in enumerate(demos, start=1):
        rows = np.column_stack([demo.t, demo.position, continuous_quat_wxyz(demo.rotation),
                                target_columns(demo, 1.0)])
        write_csv(OUTPUT_DIR / KATANA.name / f"demo_{index}.csv", header, rows, formats)


def write_hoap3(demos: list[Demo]) -> None:
    """A single CSV with a demo column, millimetres and axis-angle orientation."""
    header = ["t", "demo", "x", "y", "z", "sx", "sy", "sz", "phi", *TARGET_COLUMNS]
    formats = (["%.4f", "%d"] + ["%.4f"] * 3 + ["%.6f"] * 4
               + ["%.4f"] * 3 + ["%.6f"] * 4)
    blocks = [
        np.column_stack([demo.t, np.full(len(demo.t), index), demo.position * 1000.0,
                         axis_angle(demo.rotation), target_columns(demo, 1000.0)])
        for index, demo in enumerate(demos, start=1)
    ]
    write_csv(OUTPUT_DIR / HOAP3.name / "demos.csv", header, np.vstack(blocks), formats)


def main() -> None:
    """Synthesise both tasks, check them and write the CSV files."""
    katana_rng, hoap3_rng = (np.random.default_rng(seq)
                             for seq in np.random.SeedSequence(SEED).spawn(2))
    katana = katana_demos(katana_rng)
    hoap3 = hoap3_demos(hoap3_rng)
    for demo in katana:
        check_demo(demo, KATANA)
    for demo in hoap3:
        check_demo(demo, HOAP3)
    write_katana(katana)
    write_hoap3(hoap3)


if __name__ == "__main__":
    main()
