r"""``dsmp reproduce --simulator mujoco``: the reproduction loop on a physically simulated arm.

The arm is built from its URDF (:class:`ArmPhysics`): the COLLADA visual meshes are
dropped, ``package://`` paths resolved in ``example-robot-data``, collision meshes MuJoCo
cannot read (COLLADA) dropped; the joints the kinematic model locks (a Panda's fingers, the
joints off a URDF's end-effector path) become fixed at their locked value.  Masses and
inertias are the URDF's; a link moved by a joint with no valid ``<inertial>`` (none, mass
<= 0, an inertia not positive definite) gets :data:`DEFAULT_LINK_MASS` as a solid sphere of
radius :data:`DEFAULT_LINK_RADIUS`.  Joint damping is the URDF's ``<dynamics damping>`` when
positive, else :data:`DEFAULT_DAMPING`; armature (the motor's reflected inertia, which a URDF
never states) is :data:`DEFAULT_ARMATURE`; the torque limit is the URDF's ``effort`` when
positive, else :data:`DEFAULT_EFFORT`; a limit that cannot hold the arm up against gravity
somewhere in its ranges (the bundled KATANA and HOAP-3 URDFs say ``effort="1.0"``, a
placeholder) is raised to twice the largest gravity torque.  The URDF limits are hard stops,
stiff (:data:`STOP_TIME`) and acting from :data:`STOP_MARGIN` inside them.  Links at most
two joints apart do not collide (their meshes overlap around the joint).  Every default used
is recorded (:meth:`ArmPhysics.describe`).  Gravity is ``-9.81 m/s^2`` along ``z``.

**Control** (a joint impedance controller, what a torque-controlled arm runs under a
velocity-resolved planner): every control period ``dt`` the loop of :mod:`dsmp.sim.loop`
computes the Eq. 9-10 joint velocity ``v_c`` from the *measured* configuration; the joint
reference integrates it, ``q_r <- q_r + v_c dt`` (the QP keeps ``q_r`` inside the URDF limits:
its box constraint is checked at ``q_r``, on the limits moved :data:`LIMIT_MARGIN` inwards, room
for the servo's tracking error), and is held within :data:`TRACKING_BOUND` rad of
the measured joints (anti-windup when the arm is held or pushed).  At every physics step
(``timestep``, default 0.5 ms) a position servo with velocity feed-forward and gravity and
Coriolis compensation applies

.. math::  \tau = \mathrm{clip}\big(g(q) + C(q,\dot q)\dot q + D v_c + K_p (q_r - q)
           + K_d (v_c - \dot q),\ \pm\tau_{max}\big)

with ``K_p = m_i \omega^2``, ``K_d = 2 \zeta \omega m_i`` (``m_i`` the joint-space inertia
diagonal at the middle of the ranges, armature included; ``omega`` = :data:`SERVO_OMEGA`,
``zeta`` = 1; ``D`` the joints' viscous damping, compensated at the commanded speed); the
compensation terms are evaluated at the control rate.

**Perturbations become physical.**  A ``push`` of displacement ``d`` and rotation ``r`` is
done by an external hand (:class:`HandGuide`): a wrench on the end effector (a force at its
point, a torque about it) that takes the hand from its pose at the push to the displaced pose
along a minimum-jerk path over :data:`PUSH_DURATION` s, cancelling the arm's own forces (the
servo resisting, gravity, damping) and tracking the path at :data:`PUSH_OMEGA`, then lets go at
rest: the kinematic push, done by a force (its impulse, the wrench's integral, is recorded).
(An impulse sized for a linear, decoupled servo misses: the servo's torques saturate and
its joints are coupled through ``M``; README.md has the figures.)  A ``push`` given as
``impulse_Ns`` / ``angular_impulse_Nms`` is that impulse, as is: a constant wrench at the
end-effector point over :data:`PULSE` s.  A
``joint_push`` of ``delta`` is the torque impulse ``m_jj delta / T`` on that joint over the same
pulse (``T`` = :data:`PUSH_TIME` ``= 1 / (e omega)``: the critically damped servo's response to
the joint speed ``delta / T``, ``v_0 t exp(-omega t)``, peaks at ``delta``); a ``hold``
activates one equality constraint per joint (a contact-free constraint holding every joint
where it was) for its duration; an ``obstacle`` is a box the arm collides with from its time on
(its contact forces recorded).  Target events and sensor noise act as in the kinematic loop.
"""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dsmp.errors import DsmpError
from dsmp.rotations import Array

SIMULATORS = ("kinematic", "mujoco")
Vector = tuple[float, float, float]
EXTRA = "sim"  # the optional dependency group holding mujoco

DEFAULT_LINK_MASS = 0.5  # kg: a moving link whose URDF has no valid <inertial>
DEFAULT_LINK_RADIUS = 0.05  # m: ... taken as a solid sphere of this radius
DEFAULT_DAMPING = 1.0  # N m s/rad (N s/m): viscous joint friction where the URDF has none
DEFAULT_ARMATURE = 0.05  # kg m^2 (kg): reflected motor inertia (no URDF states one)
DEFAULT_EFFORT = 50.0  # N m (N): torque limit where the URDF has no positive effort
SERVO_OMEGA = 20.0  # rad/s: the joint servo's natural frequency
SERVO_ZETA = 1.0  # its damping ratio
TRACKING_BOUND = 0.1  # rad (m): |q_r - q| at most this (anti-windup)
# s: a joint push of delta gives the joint the speed delta / PUSH_TIME = delta e omega, from
# which the critically damped servo's response peaks at delta (v0 t exp(-omega t), t = 1/omega)
PUSH_TIME = 1.0 / (math.e * SERVO_OMEGA)
PULSE = 0.02  # s: an impulse is a constant force over this long
PUSH_DURATION = 0.1  # s: a displacement push moves the hand along its path over this long
PUSH_OMEGA = 100.0  # rad/s: the pushing hand's stiffness about that path (5 x the servo's)
TIMESTEP = 0.0005  # s: the physics step
LIMIT_MARGIN = 0.02  # rad: the reference keeps this far inside the URDF limits (m: / 10)
STOP_TIME = 0.004  # s: time constant of the joint stops (8 physics steps, critically damped)
STOP_MARGIN = 0.01  # rad: the stops push back from this far inside the URDF limits
READABLE_MESHES = (".stl", ".obj", ".msh")
GRAVITY_SAMPLES = 32  # configurations over which a torque limit must hold the arm up
GRAVITY_FACTOR = 2.0  # a limit that cannot is raised to this times the gravity torque


WARNINGS: list[str] = []  # MuJoCo's warnings of this process (the last few)


def _keep_warning(message: str) -> None:
    """MuJoCo's warning handler: kept here (:meth:`ArmPhysics.check_finite` reports the ones
    that matter) instead of a ``MUJOCO_LOG.TXT`` written into the working directory."""
    WARNINGS.append(str(message))
    del WARNINGS[:-10]


def require_mujoco() -> Any:
    """The ``mujoco`` module, or the one-line error naming the extra to install."""
    try:
        import mujoco
    except ImportError:
        raise DsmpError(f"--simulator mujoco needs the MuJoCo simulator, which is not "
                        f"installed: pip install 'dsmp[{EXTRA}]'") from None
    if mujoco.get_mju_user_warning() is not _keep_warning:
        mujoco.set_mju_user_warning(_keep_warning)
    return mujoco


@dataclass(frozen=True)
class PhysicsSettings:
    """The simulator's numbers (recorded in every rollout it writes)."""

    timestep: float = TIMESTEP
    servo_omega: float = SERVO_OMEGA
    servo_zeta: float = SERVO_ZETA
    tracking_bound: float = TRACKING_BOUND
    push_time: float = PUSH_TIME
    pulse: float = PULSE
    push_duration: float = PUSH_DURATION
    push_omega: float = PUSH_OMEGA
    default_link_mass: float = DEFAULT_LINK_MASS
    default_link_radius: float = DEFAULT_LINK_RADIUS
    default_damping: float = DEFAULT_DAMPING
    default_armature: float = DEFAULT_ARMATURE
    default_effort: float = DEFAULT_EFFORT
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    collision_gap: int = 2  # links at most this many joints apart never collide
    limit_margin: float = LIMIT_MARGIN  # rad (m / 10 for a prismatic joint)
    stop_time: float = STOP_TIME  # s: the joint stops' time constant (MuJoCo solref)
    stop_margin: float = STOP_MARGIN  # rad: the stops act from this far inside the limits


# ---------------------------------------------------------------------------------------------
# The model: URDF -> MjModel
# ---------------------------------------------------------------------------------------------

@dataclass
class UrdfNotes:
    """What the URDF did not give and the simulator supplied (or left out)."""

    default_inertia: list[str] = field(default_factory=list)  # links
    default_damping: list[str] = field(default_factory=list)  # joints
    default_effort: list[str] = field(default_factory=list)  # joints
    locked: dict[str, float] = field(default_factory=dict)  # joint -> value
    dropped_meshes: list[str] = field(default_factory=list)  # collision meshes left out


def _floats(text: str | None, n: int) -> np.ndarray:
    values = [float(v) for v in (text or "").split()]
    return np.array(values if len(values) == n else [0.0] * n, float)


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: ``R = Rz(y) Ry(p) Rx(r)``."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _matrix_rpy(m: np.ndarray) -> np.ndarray:
    """The inverse of :func:`_rpy_matrix` (pitch within +-pi/2)."""
    p = math.asin(max(-1.0, min(1.0, -m[2, 0])))
    if abs(m[2, 0]) < 1.0 - 1e-12:
        return np.array([math.atan2(m[2, 1], m[2, 2]), p, math.atan2(m[1, 0], m[0, 0])])
    return np.array([0.0, p, math.atan2(-m[0, 1], m[1, 1])])


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def _lock_joint(joint: ET.Element, value: float) -> None:
    """Make a moving URDF joint fixed at ``value`` (its origin moved along / turned about its
    axis)."""
    origin = joint.find("origin")
    if origin is None:
        origin = ET.SubElement(joint, "origin")
    xyz, rpy = _floats(origin.get("xyz"), 3), _floats(origin.get("rpy"), 3)
    axis_el = joint.find("axis")
    axis = _floats(axis_el.get("xyz") if axis_el is not None else "1 0 0", 3)
    rot = _rpy_matrix(rpy)
    if joint.get("type") == "prismatic":
        xyz = xyz + rot @ (axis / np.linalg.norm(axis)) * value
    else:
        rpy = _matrix_rpy(rot @ _axis_rotation(axis, value))
    origin.set("xyz", " ".join(f"{v:.17g}" for v in xyz))
    origin.set("rpy", " ".join(f"{v:.17g}" for v in rpy))
    joint.set("type", "fixed")


def _valid_inertial(link: ET.Element) -> bool:
    inertial = link.find("inertial")
    if inertial is None or inertial.find("mass") is None or inertial.find("inertia") is None:
        return False
    try:
        mass = float(inertial.find("mass").get("value", "0"))  # type: ignore[union-attr]
        i = inertial.find("inertia").attrib  # type: ignore[union-attr]
        m = np.array([[float(i.get("ixx", 0)), float(i.get("ixy", 0)), float(i.get("ixz", 0))],
                      [float(i.get("ixy", 0)), float(i.get("iyy", 0)), float(i.get("iyz", 0))],
                      [float(i.get("ixz", 0)), float(i.get("iyz", 0)), float(i.get("izz", 0))]])
    except ValueError:
        return False
    return mass > 0 and bool(np.all(np.linalg.eigvalsh(m) > 0))


def _set_default_inertial(link: ET.Element, settings: PhysicsSettings) -> None:
    for old in link.findall("inertial"):
        link.remove(old)
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=f"{settings.default_link_mass:g}")
    moment = 0.4 * settings.default_link_mass * settings.default_link_radius ** 2
    ET.SubElement(inertial, "inertia", ixx=f"{moment:g}", iyy=f"{moment:g}", izz=f"{moment:g}",
                  ixy="0", ixz="0", iyz="0")


def _resolve_mesh(filename: str, urdf_dir: Path) -> Path:
    if filename.startswith("package://"):
        from dsmp.robots import example_robot_data_robots_dir

        rest = filename[len("package://"):]
        rest = rest.removeprefix("example-robot-data/robots/")
        return example_robot_data_robots_dir() / rest
    if filename.startswith("file://"):
        return Path(filename[len("file://"):])
    path = Path(filename)
    return path if path.is_absolute() else urdf_dir / path


def locked_values(robot: Any, root: ET.Element) -> dict[str, float]:
    """The URDF's moving joints the kinematic model does not have, and the value each is
    locked at: the registry's (a Panda's fingers open), else 0 within the joint's limits."""
    from dsmp.robots import registry

    entry = registry._ENTRIES.get(registry._normalise(robot.name))
    given = dict(zip(entry.lock_joints, entry.lock_values, strict=True)) if entry else {}
    out = {}
    for joint in root.findall("joint"):
        name = joint.get("name", "")
        if joint.get("type") in ("fixed", None) or name in robot.joint_names:
            continue
        limit = joint.find("limit")
        lo = float(limit.get("lower", "0")) if limit is not None else 0.0
        hi = float(limit.get("upper", "0")) if limit is not None else 0.0
        out[name] = given.get(name, float(np.clip(0.0, lo, hi)) if lo < hi else 0.0)
    return out


def urdf_for_mujoco(robot: Any, settings: PhysicsSettings) -> tuple[str, UrdfNotes]:
    """The robot's URDF as MuJoCo reads it (see the module doc) and what was supplied."""
    path = Path(robot.urdf)
    root = ET.fromstring(path.read_text(encoding="utf-8"))
    notes = UrdfNotes()
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
        for collision in link.findall("collision"):
            mesh = collision.find("geometry/mesh")
            if mesh is None:
                continue
            resolved = _resolve_mesh(mesh.get("filename", ""), path.parent)
            if resolved.suffix.lower() not in READABLE_MESHES or not resolved.is_file():
                link.remove(collision)
                notes.dropped_meshes.append(f"{link.get('name')}: {resolved.name}")
            else:
                mesh.set("filename", str(resolved))
    notes.locked = locked_values(robot, root)
    moved_links = set()
    for joint in root.findall("joint"):
        name = joint.get("name", "")
        if name in notes.locked:
            _lock_joint(joint, notes.locked[name])
            continue
        if joint.get("type") == "fixed":
            continue
        child = joint.find("child")
        if child is not None:
            moved_links.add(child.get("link"))
        dynamics = joint.find("dynamics")
        damping = float(dynamics.get("damping", "0") or 0) if dynamics is not None else 0.0
        if not damping > 0:
            notes.default_damping.append(name)
        limit = joint.find("limit")
        effort = float(limit.get("effort", "0") or 0) if limit is not None else 0.0
        if not effort > 0:
            notes.default_effort.append(name)
    for link in root.findall("link"):
        if link.get("name") in moved_links and not _valid_inertial(link):
            _set_default_inertial(link, settings)
            notes.default_inertia.append(link.get("name", ""))
    for old in root.findall("mujoco"):
        root.remove(old)
    return ET.tostring(root, encoding="unicode"), notes


def _near_pairs(model: Any, gap: int) -> list[tuple[str, str]]:
    """Pairs of bodies with collision geometry at most ``gap`` joints apart along the
    kinematic tree: their meshes overlap around the joint between them (URDF collision
    meshes are conservative), so they are left out of collision checking."""
    n = model.nbody
    parent = [int(model.body_parentid[b]) for b in range(n)]
    joints = [int(model.body_jntnum[b]) for b in range(n)]
    has_geom = set(int(g) for g in model.geom_bodyid)

    def chain(b: int) -> list[int]:
        out = [b]
        while out[-1] != 0:
            out.append(parent[out[-1]])
        return out

    pairs = []
    bodies = sorted(has_geom - {0})  # the world's geoms (obstacles) collide with every link
    for i, a in enumerate(bodies):
        up_a = chain(a)
        for b in bodies[i + 1:]:
            up_b = chain(b)
            common = next(x for x in up_a if x in up_b)
            between = sum(joints[x] for x in up_a[:up_a.index(common)])
            between += sum(joints[x] for x in up_b[:up_b.index(common)])
            if between <= gap:
                pairs.append((model.body(a).name, model.body(b).name))
    return pairs


@dataclass
class JointMap:
    """Where each joint of the kinematic model is in MuJoCo's arrays."""

    names: list[str]
    qpos: np.ndarray  # MuJoCo qpos address per velocity coordinate
    dof: np.ndarray  # MuJoCo dof address per velocity coordinate
    q_index: np.ndarray  # Pinocchio q index per velocity coordinate
    continuous: np.ndarray  # bool per velocity coordinate
    actuator: np.ndarray  # actuator id per velocity coordinate
    equality: np.ndarray  # equality id (the hold) per velocity coordinate


class ArmPhysics:
    """A MuJoCo model and data of one arm, driven by the joint servo of the module doc."""

    def __init__(self, robot: Any, settings: PhysicsSettings,
                 obstacles: tuple[tuple[Vector, Vector], ...] = ()) -> None:
        mujoco = require_mujoco()
        self.obstacles = obstacles
        self.mujoco = mujoco
        self.settings = settings
        self.robot = robot
        text, self.notes = urdf_for_mujoco(robot, settings)
        try:
            spec = mujoco.MjSpec.from_string(text)
            spec.compiler.fusestatic = False
            spec.compiler.discardvisual = True
            spec.option.timestep = settings.timestep
            spec.option.gravity = list(settings.gravity)
            model = robot.model
            names = [model.names[j] for j in range(1, model.njoints)]
            joint_specs = {j.name: j for j in spec.joints}
            missing = [n for n in names if n not in joint_specs]
            if missing:
                raise DsmpError(f"MuJoCo's model of the URDF has no joint {missing[0]!r}",
                                robot.urdf)
            self.efforts: dict[str, float] = {}
            urdf_joints = {j.get("name"): j for j in ET.fromstring(text).findall("joint")}
            for name in names:
                js = joint_specs[name]
                js.armature = settings.default_armature
                # the torque limit is the servo's (MuJoCo's URDF reader clamps the joint at
                # the effort besides, which would hide a raised limit)
                js.actfrclimited = mujoco.mjtLimited.mjLIMITED_FALSE
                # the URDF limits are hard stops: stiff, and acting from stop_margin inside
                # them, so the stop's give (a soft constraint) stays inside the URDF limit
                js.solref_limit = [settings.stop_time, 1.0]
                js.margin = settings.stop_margin
                el = urdf_joints[name]
                dyn = el.find("dynamics")
                damping = float(dyn.get("damping", "0") or 0) if dyn is not None else 0.0
                js.damping = [damping if damping > 0 else settings.default_damping, 0.0, 0.0]
                limit = el.find("limit")
                effort = float(limit.get("effort", "0") or 0) if limit is not None else 0.0
                self.efforts[name] = effort if effort > 0 else settings.default_effort
            for name in names:  # the servo: gains set once the inertia is known
                act = spec.add_actuator()
                act.name = f"servo_{name}"
                act.target = name
                act.trntype = mujoco.mjtTrn.mjTRN_JOINT
                act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
                act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
                act.ctrllimited = False
                act.forcelimited = True
                act.forcerange = [-self.efforts[name], self.efforts[name]]
                eq = spec.add_equality()
                eq.name = f"hold_{name}"
                eq.type = mujoco.mjtEq.mjEQ_JOINT
                eq.name1 = name
                eq.active = False
            for i, (centre, size) in enumerate(obstacles):  # boxes, shown when they appear
                geom = spec.worldbody.add_geom()
                geom.name = f"obstacle_{i}"
                geom.type = mujoco.mjtGeom.mjGEOM_BOX
                geom.size = [0.5 * v for v in size]
                geom.pos = list(centre)
            first = spec.compile()
            self.excluded = _near_pairs(first, settings.collision_gap)
            for a, b in self.excluded:
                exclude = spec.add_exclude()
                exclude.bodyname1, exclude.bodyname2 = a, b
            self.model = spec.compile()
        except DsmpError:
            raise
        except Exception as exc:  # MuJoCo's compiler errors are ValueErrors with a text
            reason = " ".join(str(exc).split())
            raise DsmpError(f"MuJoCo cannot build the arm from its URDF: {reason}",
                            robot.urdf) from None
        m = self.model
        self.data = mujoco.MjData(m)
        obj = mujoco.mjtObj
        nv = robot.nv
        self.map = JointMap(names=names, qpos=np.zeros(nv, int), dof=np.zeros(nv, int),
                            q_index=np.zeros(nv, int), continuous=np.zeros(nv, bool),
                            actuator=np.zeros(nv, int), equality=np.zeros(nv, int))
        for j in range(1, robot.model.njoints):
            name = robot.model.names[j]
            jid = mujoco.mj_name2id(m, obj.mjOBJ_JOINT, name)
            iv = int(robot.model.idx_vs[j])
            self.map.qpos[iv] = m.jnt_qposadr[jid]
            self.map.dof[iv] = m.jnt_dofadr[jid]
            self.map.q_index[iv] = int(robot.model.idx_qs[j])
            self.map.continuous[iv] = robot.model.nqs[j] == 2
            self.map.actuator[iv] = mujoco.mj_name2id(m, obj.mjOBJ_ACTUATOR, f"servo_{name}")
            self.map.equality[iv] = mujoco.mj_name2id(m, obj.mjOBJ_EQUALITY, f"hold_{name}")
        body = mujoco.mj_name2id(m, obj.mjOBJ_BODY, robot.ee_frame)
        self.ee_offset = np.zeros(3)  # the end-effector point in the body's frame
        if body < 0:  # a frame that is no link: the body of the last joint moving it, whose
            # frame is the joint's (URDF: the joint's child link), the frame placed in it
            frame = robot.model.frames[robot.ee_frame_id]
            body = int(m.jnt_bodyid[mujoco.mj_name2id(m, obj.mjOBJ_JOINT,
                                                       robot.model.names[frame.parentJoint])])
            self.ee_offset = np.array(frame.placement.translation, float)
        self.ee_body = body
        self.obstacle_geoms = [mujoco.mj_name2id(m, obj.mjOBJ_GEOM, f"obstacle_{i}")
                               for i in range(len(obstacles))]
        self.effort_from = {n: "default" if n in self.notes.default_effort else "urdf"
                            for n in names}
        self._hold_gravity()
        self._set_gains()

    def _hold_gravity(self) -> None:
        """A torque limit below the gravity torque the joint needs somewhere in its ranges
        (the largest over :data:`GRAVITY_SAMPLES` seeded configurations) cannot be the arm's
        (a placeholder such as ``effort="1.0"``): it is raised to :data:`GRAVITY_FACTOR` times
        that torque, and recorded."""
        from dsmp.robots import random_configuration

        rng = np.random.default_rng(0)
        peak = np.zeros(self.robot.nv)
        for k in range(GRAVITY_SAMPLES):
            q = self.robot.q_middle if k == 0 else random_configuration(self.robot, rng)
            self.set_configuration(q)
            peak = np.maximum(peak, np.abs(self.data.qfrc_bias[self.map.dof]))
        for i, name in enumerate(self.map.names):
            if self.efforts[name] < peak[i]:
                self.efforts[name] = GRAVITY_FACTOR * float(peak[i])
                self.effort_from[name] = "gravity"
                a = self.map.actuator[i]
                self.model.actuator_forcerange[a] = (-self.efforts[name], self.efforts[name])

    # -- state ------------------------------------------------------------------------------
    def set_configuration(self, q: Array) -> None:
        """Put the arm at ``q`` (the kinematic model's configuration), at rest."""
        d, mp = self.data, self.map
        self.mujoco.mj_resetData(self.model, d)
        d.qpos[mp.qpos] = self._angles(q)
        d.qvel[:] = 0.0
        d.eq_active[:] = 0
        for g in self.obstacle_geoms:  # no box until its event
            self.model.geom_contype[g] = self.model.geom_conaffinity[g] = 0
        self.mujoco.mj_forward(self.model, d)

    def show_obstacle(self, index: int) -> None:
        """Box ``index`` appears: the arm collides with it from now on."""
        g = self.obstacle_geoms[index]
        self.model.geom_contype[g] = self.model.geom_conaffinity[g] = 1

    def _angles(self, q: Array) -> Array:
        mp = self.map
        out = q[mp.q_index].copy()
        c = mp.continuous
        if c.any():
            out[c] = np.arctan2(q[mp.q_index[c] + 1], q[mp.q_index[c]])
        return out

    def configuration(self) -> Array:
        """The measured configuration, in the kinematic model's ``q``."""
        mp = self.map
        q = np.zeros(self.robot.nq)
        angles = self.data.qpos[mp.qpos]
        q[mp.q_index] = angles
        c = mp.continuous
        if c.any():
            q[mp.q_index[c]] = np.cos(angles[c])
            q[mp.q_index[c] + 1] = np.sin(angles[c])
        return q

    def velocity(self) -> Array:
        """The measured joint velocity (nv,)."""
        return self.data.qvel[self.map.dof].copy()

    def mass_matrix(self) -> Array:
        """The joint-space inertia ``M(q)`` (armature included) in the kinematic model's
        velocity order."""
        full = np.zeros((self.model.nv, self.model.nv))
        self.mujoco.mj_fullM(self.model, self.data, full)
        return full[np.ix_(self.map.dof, self.map.dof)]

    def _set_gains(self) -> None:
        """``K_p = m_i omega^2``, ``K_d = 2 zeta omega m_i`` from ``M`` at the middle of the
        ranges (the servo is the actuator ``Kp ctrl - Kp q - Kd q_dot``, force-limited)."""
        self.set_configuration(self.robot.q_middle)
        m_diag = np.diag(self.mass_matrix()).copy()
        w, z = self.settings.servo_omega, self.settings.servo_zeta
        self.kp = m_diag * w * w
        self.kd = 2.0 * z * w * m_diag
        model = self.model
        for i, a in enumerate(self.map.actuator):
            model.actuator_gainprm[a, 0] = self.kp[i]
            model.actuator_biasprm[a, :3] = (0.0, -self.kp[i], -self.kd[i])

    # -- one control period ----------------------------------------------------------------
    def step(self, error: Array, v_ref: Array, duration: float, wrench: Array | None,
             joint_torque: Array | None, guides: list[HandGuide] | None = None) -> None:
        """Run the physics for ``duration`` s with the servo reference ``q + error``
        (``error`` per velocity coordinate: the reference at the middle of the period
        minus the measured joints) and ``v_ref``, the compensation
        ``g + C q_dot`` of now, an applied end-effector ``wrench`` ``[F; tau]`` (world, at
        the end-effector point: a force there and a torque about it), joint torques, and
        the wrenches of the ``guides`` (displacement pushes), recomputed at every physics
        step."""
        m, d, mp = self.model, self.data, self.map
        # the model's torques at the commanded speed: gravity, Coriolis and the joints'
        # viscous friction (the servo then only corrects the error)
        bias = d.qfrc_bias[mp.dof] + m.dof_damping[mp.dof] * v_ref
        d.ctrl[mp.actuator] = (d.qpos[mp.qpos] + error
                               + (self.kd * v_ref + bias) / self.kp)
        d.qfrc_applied[:] = 0.0
        if joint_torque is not None:
            d.qfrc_applied[mp.dof] = joint_torque
        n = max(1, round(duration / m.opt.timestep))
        if not guides:
            self.apply_wrench(wrench)
            self.mujoco.mj_step(m, d, nstep=n)
        else:
            for _ in range(n):
                total = np.zeros(6) if wrench is None else np.array(wrench, float)
                for guide in guides:
                    total = total + guide.wrench(self, float(d.time))
                self.apply_wrench(total)
                self.mujoco.mj_step(m, d)
        self.check_finite()

    def ee_point(self) -> Array:
        """The end-effector point (world): where the Jacobian and a push's wrench are."""
        d, b = self.data, self.ee_body
        return d.xpos[b] + d.xmat[b].reshape(3, 3) @ self.ee_offset

    def apply_wrench(self, wrench: Array | None) -> None:
        """``xfrc_applied`` (a force at the body's centre of mass and a torque) equal to the
        wrench ``[F; tau]`` at the end-effector point ``p``: ``tau + (p - c) x F``."""
        d = self.data
        d.xfrc_applied[:] = 0.0
        if wrench is None:
            return
        offset = self.ee_point() - d.xipos[self.ee_body]
        d.xfrc_applied[self.ee_body, :3] = wrench[:3]
        d.xfrc_applied[self.ee_body, 3:] = wrench[3:] + np.cross(offset, wrench[:3])

    def arm_forces(self) -> Array:
        """The arm's own smooth generalised forces of the last step (nv,): servo, passive
        (damping) minus gravity and Coriolis; not the constraints (stops, a hold, contacts),
        which a push meets as they are."""
        d, dof = self.data, self.map.dof
        return d.qfrc_actuator[dof] + d.qfrc_passive[dof] - d.qfrc_bias[dof]

    def check_finite(self) -> None:
        """Refuse a diverged simulation: MuJoCo resets the state when an acceleration, a
        position or a velocity stops being finite (and says so only in a warning counter);
        a rollout must never carry on silently from the reset state."""
        warning, kinds = self.data.warning, self.mujoco.mjtWarning
        for kind in ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADCTRL"):
            if warning[int(getattr(kinds, kind))].number:
                what = kind.removeprefix("mjWARN_BAD").lower()
                raise DsmpError(f"the MuJoCo simulation diverged at t = {self.data.time:.3f} s "
                                f"(a non-finite {what}: MuJoCo reset the arm); nothing was "
                                "written: lower the physics step or check the URDF's inertias",
                                self.robot.urdf)

    def hold(self, on: bool) -> None:
        """Hold every joint where it is (equality constraints), or release it."""
        mp, d = self.map, self.data
        if on:
            self.model.eq_data[mp.equality, 0] = d.qpos[mp.qpos] - self.model.qpos0[mp.qpos]
            self.model.eq_data[mp.equality, 1:5] = 0.0
        d.eq_active[mp.equality] = 1 if on else 0

    def torque(self) -> Array:
        """The servo torques of the last physics step (nv,)."""
        return self.data.actuator_force[self.map.actuator].copy()

    def penetrations(self, depth: float = 1e-3) -> list[tuple[str, str, float]]:
        """The contacts deeper than ``depth`` (m) now: ``(body, body, depth)``, deepest first
        (at a start posture: the arm in collision with itself before it moves)."""
        found = []
        for i in range(self.data.ncon):
            c = self.data.contact[i]
            if -float(c.dist) > depth:
                bodies = [self.mujoco.mj_id2name(self.model, self.mujoco.mjtObj.mjOBJ_BODY,
                                                 int(self.model.geom_bodyid[g])) or f"body {g}"
                          for g in (c.geom1, c.geom2)]
                found.append((bodies[0], bodies[1], -float(c.dist)))
        return sorted(found, key=lambda x: -x[2])

    def contact_force(self) -> float:
        """The sum of the contacts' normal forces (N)."""
        total = 0.0
        wrench = np.zeros(6)
        for i in range(self.data.ncon):
            self.mujoco.mj_contactForce(self.model, self.data, i, wrench)
            total += abs(float(wrench[0]))
        return total

    def describe(self) -> dict[str, Any]:
        """The simulator, its version and every number it used (for the rollout)."""
        joints = []
        for i, name in enumerate(self.map.names):
            dof = int(self.map.dof[i])
            joints.append({"name": name, "effort_limit": self.efforts[name],
                           "effort_from": self.effort_from[name],
                           "damping": float(self.model.dof_damping[dof]),
                           "damping_from": "default" if name in self.notes.default_damping
                           else "urdf",
                           "armature": float(self.model.dof_armature[dof]),
                           "kp": float(self.kp[i]), "kd": float(self.kd[i])})
        settings = asdict(self.settings)
        settings["gravity"] = list(self.settings.gravity)
        return {"name": "mujoco", "version": str(self.mujoco.__version__),
                "settings": settings, "joints": joints,
                "links_with_default_inertia": list(self.notes.default_inertia),
                "locked_joints": dict(self.notes.locked),
                "dropped_collision_meshes": list(self.notes.dropped_meshes),
                "collision_excluded_pairs": [list(p) for p in self.excluded],
                "obstacles": [{"position": list(c), "size": list(z)}
                              for c, z in self.obstacles],
                "total_mass_kg": float(np.sum(self.model.body_mass)),
                "control": "joint impedance: gravity and Coriolis compensation + PD on the "
                           "integrated Eq. 9-10 command, torque-limited"}


_PHYSICS: dict[tuple[Any, ...], ArmPhysics] = {}
MAX_CACHED = 8  # arms (with their obstacles) kept built in one process


def physics_for(robot: Any, settings: PhysicsSettings,
                obstacles: tuple[tuple[Vector, Vector], ...] = ()) -> ArmPhysics:
    """One :class:`ArmPhysics` per robot, settings and obstacles in a process (built once)."""
    key = (robot.urdf, robot.ee_frame, settings, obstacles)
    if key not in _PHYSICS:
        if len(_PHYSICS) >= MAX_CACHED:
            _PHYSICS.pop(next(iter(_PHYSICS)))
        _PHYSICS[key] = ArmPhysics(robot, settings, obstacles)
    return _PHYSICS[key]


# ---------------------------------------------------------------------------------------------
# The reproduction loop on the simulated arm
# ---------------------------------------------------------------------------------------------

def min_jerk(tau: float) -> tuple[float, float, float]:
    """``s, ds/dtau, d2s/dtau2`` of ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` (tau clipped to
    [0, 1]): from 0 to 1 at rest at both ends."""
    t = min(max(tau, 0.0), 1.0)
    return (t ** 3 * (10.0 - 15.0 * t + 6.0 * t * t), 30.0 * t * t * (1.0 - t) ** 2,
            60.0 * t * (1.0 - t) * (1.0 - 2.0 * t))


class HandGuide:
    r"""A displacement push on the simulated arm: an external hand takes the end effector
    from its pose at the push, ``(p_0, R_0)``, to ``(p_0 + d, exp(r) R_0)`` along
    ``s(t)`` (:func:`min_jerk` over ``P`` = ``push_duration``) and lets go at rest there:
    the kinematic push, done by a force.  Its wrench (world, at the end-effector point) is

    .. math:: F = \Lambda\,(\ddot s\,[d; r] + \omega_p^2 e + 2\omega_p (\dot s [d; r]
              - J \dot q) - J M^{-1} f_{arm})

    with ``e`` the pose error about the path (position; rotation vector of
    ``R_s R^T``), ``omega_p`` = ``push_omega`` and ``f_arm`` the arm's own forces
    (:meth:`ArmPhysics.arm_forces`: the servo resisting, gravity, damping), cancelled, so the
    hand follows the path whatever the servo does (saturated or not); a joint stop, a hold or
    an obstacle is not cancelled: the push meets it."""

    def __init__(self, kin: Any, q: Array, displacement: Array, rotation: Array,
                 start: float, settings: PhysicsSettings) -> None:
        self.kin = kin
        self.p0, self.quat0, _ = kin.pose_and_jacobian(q)
        self.twist = np.concatenate([np.asarray(displacement, float),
                                     np.asarray(rotation, float)])
        self.start, self.duration, self.omega = start, settings.push_duration, \
            settings.push_omega
        self.impulse = np.zeros(6)  # the integral of the wrench (N s, N m s)
        self.last = np.zeros(6)

    @property
    def end(self) -> float:
        return self.start + self.duration

    def wrench(self, physics: ArmPhysics, t: float) -> Array:
        """The wrench at time ``t`` (zero outside the push), accumulated into ``impulse``."""
        from dsmp.rotations import quat_conjugate, quat_multiply, quat_to_rotvec, rotvec_to_quat

        if not self.start <= t < self.end:
            self.last = np.zeros(6)
            return self.last
        s, ds, dds = min_jerk((t - self.start) / self.duration)
        kin = self.kin
        q = physics.configuration()
        p, quat, jac = kin.pose_and_jacobian(q)
        d, r = self.twist[:3], self.twist[3:]
        want = quat_multiply(rotvec_to_quat(s * r), self.quat0)
        rel = quat_multiply(want, quat_conjugate(quat))
        error = np.concatenate([self.p0 + s * d - p,
                                quat_to_rotvec(rel if rel[0] >= 0 else -rel)])
        velocity = jac @ physics.velocity()
        w = self.omega
        accel = (dds / self.duration ** 2) * self.twist + w * w * error \
            + 2.0 * w * ((ds / self.duration) * self.twist - velocity)
        mass = physics.mass_matrix()
        inverse = jac @ np.linalg.solve(mass, jac.T)
        drift = jac @ np.linalg.solve(mass, physics.arm_forces())
        self.last = np.linalg.pinv(inverse, rcond=1e-6) @ (accel - drift)
        self.impulse = self.impulse + self.last * physics.model.opt.timestep
        return self.last


def _event_wrench(event: Any, physics: ArmPhysics, kin: Any, q: Array,
                  settings: PhysicsSettings) -> tuple[Array | None, Array | None,
                                                      dict[str, Any]]:
    """The constant end-effector wrench (world, N and N m, at the end-effector point) of an
    impulse ``push``, or the joint torques (nv,) of a ``joint_push``, over the pulse, and its
    record (impulse in N s, N m s).  (A displacement push is a :class:`HandGuide`.)"""
    kind = type(event).__name__
    if kind == "Push":
        linear, angular = event.impulse()
        impulse = np.concatenate([np.asarray(linear, float), np.asarray(angular, float)])
        return impulse / settings.pulse, None, {
            "type": "push", "time": event.time, "given_as": "impulse",
            "impulse_Ns": [float(v) for v in impulse[:3]],
            "angular_impulse_Nms": [float(v) for v in impulse[3:]], "pulse_s": settings.pulse}
    mass = physics.mass_matrix()
    index = kin.joint_velocity_index(event.joint_index(list(kin.joint_names)))
    impulse = float(mass[index, index]) * float(event.delta) / settings.push_time
    torque = np.zeros(kin.nv)
    torque[index] = impulse / settings.pulse
    return None, torque, {"type": "joint_push", "time": event.time,
                          "joint": kin.joint_names[index], "impulse_Nms": impulse,
                          "pulse_s": settings.pulse}


def inner_limits(kin: Any, margin: float) -> Any:
    """The arm's joint space with every bounded joint's limits moved ``margin`` inwards
    (``margin / 10`` m for a prismatic joint; at most a quarter of the range)."""
    from dataclasses import replace

    j = kin.joints
    scale = np.array([0.1 if unit == "m" else 1.0 for unit in kin.units])
    inset = np.where(j.bounded, np.minimum(margin * scale, 0.25 * (j.upper - j.lower)), 0.0)
    return replace(j, lower=j.lower + inset, upper=j.upper - inset)


def check_options(options: Any) -> None:
    """Refuse what the simulated arm cannot run: no mujoco installed, a motor lag."""
    require_mujoco()
    if options.motor_lag > 0:
        raise DsmpError("--motor-lag is the kinematic simulator's model of the joints; "
                        "with --simulator mujoco the arm's own dynamics lag the command: "
                        "leave --motor-lag out")


def run_mujoco(policy: Any, kin: Any, q0: Array, target_position: Array,
               target_quaternion: Array, options: Any, scenario: Any = None) -> Any:
    """The loop of :func:`dsmp.sim.loop.run` on the simulated arm (module doc): measure,
    Eq. 9-10 from the measurement (its limits at the reference), integrate the reference,
    run the physics for one control period.  Returns a :class:`dsmp.sim.loop.Rollout` with
    ``q``/``v`` the measured joints and, in ``extra``, the reference, the torques, the
    contact and applied forces."""
    from dsmp.control.ik import IkTask, clip_to_limits, make_ik
    from dsmp.rotations import quat_multiply, quat_normalize, rotvec_to_quat
    from dsmp.sim import kernel
    from dsmp.sim.kinematics import ArmKinematics
    from dsmp.sim.loop import (
        CompiledTask,
        Rollout,
        _apply_event,
        applied_record,
    )
    from dsmp.sim.recovery import Recovery

    if not isinstance(kin, ArmKinematics):
        raise DsmpError("--simulator mujoco simulates an arm; robot 'none' (the ideal end "
                        "effector) has no body: use --simulator kinematic")
    check_options(options)
    settings = options.physics if options.physics is not None else PhysicsSettings()
    boxes = [e for e in (scenario.events if scenario is not None else ())
             if type(e).__name__ == "Obstacle"]
    physics = physics_for(kin.robot, settings,
                          tuple((tuple(e.position), tuple(e.size)) for e in boxes))
    box_index = {id(e): i for i, e in enumerate(boxes)}
    dt = options.dt
    pos_ds = policy.position
    ori_ds = policy.orientation if options.use_orientation else None
    coupling = (policy.coupling if ori_ds is not None and pos_ds is not None
                and options.coupling != "sequential" else None)
    joints = inner_limits(kin, settings.limit_margin)
    ik = make_ik(options.ik, joints, dt, options.qp_solver, options.centering_weight,
                 options.centering, options.compiled)
    task = CompiledTask(pos_ds, ori_ds, coupling)
    sequential = options.coupling == "sequential"
    recovery = Recovery(kin, dt, options.position_tolerance, options.orientation_tolerance,
                        ori_ds is not None, options.recovery if options.ik == "qp" else "none",
                        options.seed)
    rng = np.random.default_rng(options.seed)
    zero3 = np.zeros(3)
    tp = np.array(target_position, float)
    tq = quat_normalize(np.asarray(target_quaternion, float))
    prev_rel_q = np.array([1.0, 0.0, 0.0, 0.0])
    orientation_on = options.coupling == "coupled"
    physics.set_configuration(np.asarray(q0, float))
    touching = physics.penetrations()
    if touching:  # the kinematic model has no collision geometry: the start was not checked
        import warnings

        from dsmp.errors import DsmpWarning

        a, b, depth = touching[0]
        more = f", {len(touching)} contacts" if len(touching) > 1 else ""
        warnings.warn(f"the start posture is in collision on the simulated arm ({a} into {b} "
                      f"by {1000.0 * depth:.0f} mm{more}): its first steps push the arm "
                      "apart; give another --start-q or --start-pose", DsmpWarning,
                      stacklevel=2)
    q_ref = np.array(q0, float)
    out = Rollout()
    extra: dict[str, list[Any]] = {"q_command": [], "v_command": [], "torque": [],
                                   "contact_force": [], "external_force": []}
    steps = round(options.duration / dt)
    clock = None
    last_event_end = 0.0
    if scenario is not None:
        from dsmp.sim.scenario import EventClock

        clock = EventClock(scenario)
        last_event_end = max([scenario.end_time] + [
            e.time + (settings.push_duration if type(e).__name__ == "Push"
                      and not e.is_impulse else settings.pulse)
            for e in scenario.events if type(e).__name__ in ("Push", "JointPush")])
    fired: set[int] = set()
    pulses_on: list[tuple[float, Array | None, Array | None]] = []  # (end, wrench, torque)
    guides: list[tuple[HandGuide, dict[str, Any]]] = []  # displacement pushes, their records
    realised: list[dict[str, Any]] = []
    was_holding = False
    started_run = time.perf_counter()
    for step in range(steps + 1):
        t = step * dt
        q = physics.configuration()
        v_meas = physics.velocity()
        target_v, target_w = zero3, zero3
        holding = fired_now = False
        noise_p = noise_r = 0.0
        if clock is not None:
            starting, active = clock.advance(t)
            for event in starting:
                if id(event) in fired:
                    continue
                fired.add(id(event))
                fired_now = True
                kind = type(event).__name__
                if kind == "Push" and not event.is_impulse:
                    guide = HandGuide(kin, q, np.asarray(event.displacement, float),
                                      np.asarray(event.rotation, float), t, settings)
                    record = {"applied_at": t, "type": "push", "time": event.time,
                              "given_as": "displacement", "duration_s": guide.duration}
                    guides.append((guide, record))
                    realised.append(record)
                elif kind in ("Push", "JointPush"):
                    wrench, torque, record = _event_wrench(event, physics, kin, q, settings)
                    pulses_on.append((t + settings.pulse - 1e-12, wrench, torque))
                    realised.append({"applied_at": t, **record})
                elif kind == "Obstacle":
                    physics.show_obstacle(box_index[id(event)])
                else:
                    _, tp, tq = _apply_event(event, kin, q, tp, tq, rng)
                out.events.append(applied_record(event, kin, t))
            for event in active:
                kind = type(event).__name__
                if kind == "TargetMotion":
                    target_v = target_v + np.asarray(event.velocity, float)
                    target_w = target_w + np.asarray(event.angular_velocity, float)
                elif kind == "Hold":
                    holding = True
                elif kind == "SensorNoise":
                    noise_p = float(np.hypot(noise_p, event.position_std))
                    noise_r = float(np.hypot(noise_r, event.angle_std))
        if holding != was_holding:
            physics.hold(holding)
            was_holding = holding
        pulses_on = [p for p in pulses_on if p[0] >= t]
        for guide, record in [g for g in guides if g[0].end < t]:  # done: its impulse
            record["impulse_Ns"] = [float(v) for v in guide.impulse[:3]]
            record["angular_impulse_Nms"] = [float(v) for v in guide.impulse[3:]]
        guides = [g for g in guides if g[0].end >= t]
        pushing = [g[0] for g in guides]
        wrench = np.zeros(6) if pulses_on else None
        joint_torque = np.zeros(kin.nv) if pulses_on else None
        for _, w, tau in pulses_on:
            if w is not None:
                wrench = wrench + w  # type: ignore[operator]
            if tau is not None:
                joint_torque = joint_torque + tau  # type: ignore[operator]
        p, quat, jac = kin.pose_and_jacobian(q)
        meas_p, meas_q = p, quat
        if noise_p or noise_r:
            meas_p = p + noise_p * rng.normal(size=3)
            meas_q = quat_normalize(quat_multiply(rotvec_to_quat(noise_r * rng.normal(size=3)),
                                                  quat))
        p_dot, omega, w_x, w_w, rel_q, orientation_on = task(
            p, meas_p, meas_q, tp, tq, target_v, target_w, prev_rel_q, orientation_on,
            sequential, options.sequential_switch)
        prev_rel_q = rel_q
        command = np.concatenate([p_dot, omega])
        theta = kin.theta(q)
        theta_ref = kin.theta(q_ref)
        ds_failed = not math.isfinite(float(command.sum()))
        if ds_failed:
            command = np.zeros(6)
            p_dot, omega = command[:3], command[3:]
        homing = recovery.command(q_ref)
        if homing is not None:
            v_cmd, ok, solve_time = clip_to_limits(homing, theta_ref, joints, dt), True, 0.0
        else:
            result = ik.solve(IkTask(jac, p_dot, omega, w_x, w_w, theta_ref), theta)
            v_cmd, ok, solve_time = result.velocity, result.ok, result.solve_time
        if ds_failed or not ok or not math.isfinite(float(v_cmd.sum())):
            v_cmd, ok = np.zeros(kin.nv), False
        # the reference over the period: integrated, within the bound of the measurement,
        # inside the limits (the QP's box keeps theta_ref + v dt inside them)
        q_next = kin.clip(kin.integrate(q_ref, v_cmd, dt))
        q_mid = kin.integrate(q_ref, v_cmd, 0.5 * dt)
        true_x, true_r = kernel.relative_pose(p, quat, tp, tq)
        out.record(t, q.copy(), v_meas, p, quat, tp.copy(), tq.copy(), true_x, true_r,
                   command, ok, solve_time, kin.joints.violations(theta))
        extra["q_command"].append(q_ref.copy())
        extra["v_command"].append(v_cmd.copy())
        applied = np.zeros(6) if wrench is None else wrench.copy()
        for guide in pushing:
            applied = applied + guide.last
        extra["external_force"].append(applied)
        reached = (math.sqrt(float(true_x @ true_x)) <= options.position_tolerance
                   and (ori_ds is None or math.sqrt(float(true_r @ true_r))
                        <= options.orientation_tolerance))
        if reached and t >= last_event_end and out.converged_time is None:
            out.converged_time = t
        stop = (out.converged_time is not None
                and t >= out.converged_time + options.settle - 1e-12)
        recovery.observe(t, q, (tp, tq), true_x, true_r, command,
                         holding or fired_now or bool(pulses_on) or bool(pushing))
        if stop or step == steps:
            extra["torque"].append(physics.torque())
            extra["contact_force"].append(physics.contact_force())
            break
        error = kin.difference(q, q_mid)
        bound = settings.tracking_bound
        physics.step(np.clip(error, -bound, bound), v_cmd, dt, wrench, joint_torque, pushing)
        extra["torque"].append(physics.torque())
        extra["contact_force"].append(physics.contact_force())
        # anti-windup: the next reference within the bound of where the joints are
        q_after = physics.configuration()
        lag = kin.difference(q_after, q_next)
        if np.any(np.abs(lag) > bound):
            q_next = kin.clip(kin.integrate(q_after, np.clip(lag, -bound, bound), 1.0))
        q_ref = q_next
        if target_v.any() or target_w.any():
            tp = tp + target_v * dt
            tq = quat_normalize(quat_multiply(rotvec_to_quat(target_w * dt), tq))
    for guide, record in guides:  # a push still on at the end of the rollout
        record["impulse_Ns"] = [float(v) for v in guide.impulse[:3]]
        record["angular_impulse_Nms"] = [float(v) for v in guide.impulse[3:]]
    out.wall_time = time.perf_counter() - started_run
    converged = out.converged_time is not None
    out.outcome, out.outcome_detail = recovery.outcome(converged, out.q[-1], (tp, tq))
    out.stalls = recovery.events
    out.extra = {k: np.asarray(v, float) for k, v in extra.items()}
    out.simulator = {**physics.describe(), "perturbations": realised}
    return out


def physics_summary(arrays: dict[str, np.ndarray], simulator: dict[str, Any]
                    ) -> dict[str, Any]:
    """The summary keys of a simulated rollout: the simulator's description, the peak
    ``|tau_i|`` per joint and as a fraction of its limit, the peak contact force, the largest
    tracking error ``|q_r - q|`` (rad, or m)."""
    torque = arrays["torque"]
    limits = np.array([j["effort_limit"] for j in simulator["joints"]], float)
    peak = np.max(np.abs(torque), axis=0) if len(torque) else np.zeros(len(limits))
    tracking = 0.0
    if len(arrays["q_command"]) and arrays["q_command"].shape == arrays["q"].shape:
        tracking = float(np.max(np.abs(arrays["q_command"] - arrays["q"])))
    return {"simulator": simulator,
            "torque_peak_nm": [float(v) for v in peak],
            "torque_peak_fraction": float(np.max(peak / limits)) if len(limits) else 0.0,
            "contact_force_peak_n": float(np.max(arrays["contact_force"], initial=0.0)),
            "tracking_error_max": tracking}
