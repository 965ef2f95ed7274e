"""Robot arms for reproduction: a small registry of kinematic models loaded with Pinocchio.

Names (``list_robots()``):

* ``katana``    Neuronics KATANA as the paper treats it, 6-DOF: the 6M180 kinematics with a
                wrist yaw as its 6th joint (an approximation, see ``urdf/katana_6dof.urdf``);
* ``katana-6m180``  the KATANA 6M180 as built, 6 joints (5 arm joints + the gripper motor,
                which does not move the tool centre point), ``urdf/katana_6m180.urdf``;
* ``hoap3-arm`` Fujitsu HOAP-3 right arm, 4 joints, bundled URDF ``urdf/hoap3_arm.urdf``;
* ``ur5``, ``panda``, ``kinova``, ``ur3``, ``ur10``, ``xarm7``, ``z1``  the URDFs shipped by
                the ``example-robot-data`` package (Panda with its two finger joints locked
                open: a 7-joint arm; Kinova JACO2 j2s6s200 with three continuous joints:
                nq = 9, nv = 6; Z1 with its gripper joint locked);
* ``none``      the ideal free-flying end effector (it follows the learned DS exactly).  It is
                listed but has no model: ``load_robot("none")`` raises ``ValueError`` -- the
                caller must handle it before loading (``RobotInfo.has_model`` is False).

Anything else that ends in ``.urdf`` or names an existing file is loaded as a URDF; it then needs
``ee_frame``.  A user mistake (unknown name, missing file, a URDF that does not parse, an
unsupported joint, an end-effector frame not in the model; a file beyond
:data:`MAX_URDF_BYTES` or :data:`MAX_MOVING_JOINTS`, limits beyond :data:`MAX_REVOLUTE_LIMIT`
rad or :data:`MAX_PRISMATIC_LIMIT` m, a velocity limit that is not positive) raises
``dsmp.errors.DsmpError``.

Conventions of ``Robot``:

* configurations ``q`` have ``nq`` entries and velocities ``v`` have ``nv`` entries, in
  Pinocchio's joint order.  A continuous (unbounded revolute) joint takes two entries of ``q``,
  ``(cos theta, sin theta)``, and one of ``v``; integrate with ``integrate`` (not ``q + v dt``);
* ``lower`` / ``upper`` are per entry of ``q``: the URDF limits of revolute and prismatic joints,
  ``-inf`` / ``+inf`` for both entries of a continuous joint (unbounded);
* ``velocity_limit`` is per entry of ``v`` (rad/s or m/s); ``inf`` where the URDF gives none
  (a continuous joint without ``<limit>``; a zero or negative one is refused);
* ``q_middle`` is the middle of each joint's range, angle 0 for a continuous joint;
* the end-effector pose is the position in metres and the unit quaternion, scalar first
  ``[w, x, y, z]`` (the project convention, see ``dsmp.rotations``) with ``w >= 0``, both in
  the model's root (world) frame; the Jacobian is the 6 x nv frame Jacobian in
  ``LOCAL_WORLD_ALIGNED``: rows ``[linear velocity of the frame origin; angular velocity]``,
  both in world axes, so ``[p_dot; omega] = J(q) v``.

Pinocchio (PyPI ``pin``) and ``example-robot-data`` are imported only when a model is loaded,
so ``list_robots()`` works without them.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import importlib.resources
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from dsmp.errors import DsmpError

if TYPE_CHECKING:  # pragma: no cover
    import pinocchio

Array = NDArray[np.float64]

IDEAL = "none"


def robot_label(robot: Any) -> str:
    """A robot as people read it (legends, titles, tables, pages): its registry name, or a
    URDF path's file stem (the whole path, kept in the files, would show where it was run)."""
    text = str(robot or "?")
    return Path(text).stem if text.endswith(".urdf") or "/" in text else text


_ERD_DIST = "example-robot-data"
_ERD_ROBOTS = "share/example-robot-data/robots"

# What a URDF of a drivable arm may hold (checked before Pinocchio builds it).  For scale: the
# largest example-robot-data URDF (tiago_dual) is 0.2 MB with 101 moving joints (a mobile
# manipulator with hands); its arms have 6-9, limits within +-10 rad and +-0.35 m.
MAX_URDF_BYTES = 10_000_000  # a larger file is not the kinematics of an arm
MAX_MOVING_JOINTS = 64  # revolute, continuous and prismatic joints of one arm
MAX_REVOLUTE_LIMIT = 4.0 * math.pi  # rad: |lower|, |upper| of a revolute joint (two turns)
MAX_PRISMATIC_LIMIT = 10.0  # m: |lower|, |upper| of a prismatic joint
# Pinocchio's prismatic joint models: along an axis of the joint frame, or along another
PRISMATIC_JOINTS = frozenset({"JointModelPX", "JointModelPY", "JointModelPZ",
                              "JointModelPrismaticUnaligned"})


def is_prismatic(joint: Any) -> bool:
    """Whether a Pinocchio joint model is prismatic: its coordinate is a length (m), not an
    angle."""
    return joint.shortname() in PRISMATIC_JOINTS


@dataclass(frozen=True)
class RobotInfo:
    """One entry of ``list_robots()``."""

    name: str
    description: str
    nq: int | None  # None for the ideal end effector
    nv: int | None
    default_ee_frame: str | None
    source: str  # "dsmp" (bundled URDF), "example-robot-data", or "" for "none"
    has_model: bool = True


@dataclass(frozen=True, eq=False)
class Robot:
    """A fixed-base arm: its Pinocchio model, the end-effector frame and the joint limits.

    ``data`` is one ``pinocchio.Data`` reused by ``ee_pose`` / ``ee_jacobian``: a ``Robot`` is not
    meant to be shared between threads (load one per thread).
    """

    name: str
    model: pinocchio.Model
    ee_frame: str
    ee_frame_id: int
    nq: int
    nv: int
    lower: Array  # (nq,), -inf / +inf for continuous joints
    upper: Array  # (nq,)
    velocity_limit: Array  # (nv,), inf where not given
    q_middle: Array  # (nq,)
    joint_names: tuple[str, ...]  # one per joint (continuous joints included)
    continuous: NDArray[np.bool_]  # (nv,): True for the DOF of a continuous joint
    urdf: str  # the URDF file the model was built from
    data: Any = field(repr=False, default=None)  # pinocchio.Data, reused by the FK helpers

    @property
    def frame_names(self) -> list[str]:
        """Every frame of the model except ``universe``."""
        return [f.name for f in self.model.frames][1:]


# ---------------------------------------------------------------------------------------------
# The registry
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Entry:
    info: RobotInfo
    urdf: str  # bundled file name, or path relative to example-robot-data's robots/ folder
    lock_joints: tuple[str, ...] = ()  # joints locked (at lock_values) with buildReducedModel
    lock_values: tuple[float, ...] = ()


_ENTRIES: dict[str, _Entry] = {
    "katana": _Entry(
        RobotInfo("katana", "Neuronics KATANA as the paper treats it: 6-DOF (the 6M180 with "
                  "a wrist yaw for its 6th DOF, an approximation)", 6, 6, "katana_tcp", "dsmp"),
        "katana_6dof.urdf"),
    "katana-6m180": _Entry(
        RobotInfo("katana-6m180", "Neuronics KATANA 6M180 as built: 5 arm joints + gripper "
                  "motor (the 6th does not move the TCP)", 6, 6, "katana_tcp", "dsmp"),
        "katana_6m180.urdf"),
    "hoap3-arm": _Entry(
        RobotInfo("hoap3-arm", "Fujitsu HOAP-3 right arm: shoulder pitch/roll, upper-arm yaw, "
                  "elbow; base frame at the shoulder", 4, 4, "hoap3_hand", "dsmp"),
        "hoap3_arm.urdf"),
    "ur5": _Entry(
        RobotInfo("ur5", "Universal Robots UR5, 6 revolute joints", 6, 6, "tool0",
                  _ERD_DIST),
        "ur_description/urdf/ur5_robot.urdf"),
    "panda": _Entry(
        RobotInfo("panda", "Franka Emika Panda, 7 joints (fingers locked open)", 7, 7,
                  "panda_hand_tcp", _ERD_DIST),
        "panda_description/urdf/panda.urdf",
        ("panda_finger_joint1", "panda_finger_joint2"), (0.04, 0.04)),
    "kinova": _Entry(
        RobotInfo("kinova", "Kinova JACO2 6-DOF (j2s6s200), joints 1, 4, 6 continuous", 9, 6,
                  "j2s6s200_end_effector", _ERD_DIST),
        "kinova_description/robots/kinova.urdf"),
    "ur3": _Entry(
        RobotInfo("ur3", "Universal Robots UR3, 6 revolute joints", 6, 6, "tool0", _ERD_DIST),
        "ur_description/urdf/ur3_robot.urdf"),
    "ur10": _Entry(
        RobotInfo("ur10", "Universal Robots UR10, 6 revolute joints", 6, 6, "tool0",
                  _ERD_DIST),
        "ur_description/urdf/ur10_robot.urdf"),
    "xarm7": _Entry(
        RobotInfo("xarm7", "UFACTORY xArm7, 7 revolute joints", 7, 7, "link_eef", _ERD_DIST),
        "xarm_description/urdf/xarm7.urdf"),
    "z1": _Entry(
        RobotInfo("z1", "Unitree Z1, 6 revolute joints (gripper locked closed)", 6, 6,
                  "gripperStator", _ERD_DIST),
        "z1_description/urdf/z1.urdf", ("jointGripper",), (0.0,)),
}

_IDEAL_INFO = RobotInfo(IDEAL, "ideal free-flying end effector: follows the learned dynamics "
                        "exactly (no arm, no model)", None, None, None, "", has_model=False)


def is_named_robot(name: str) -> bool:
    """Whether ``name`` is one of the registry's arms (not a path, not ``none``)."""
    return _normalise(str(name)) in _ENTRIES


def list_robots() -> list[RobotInfo]:
    """The named robots, ``none`` (the ideal end effector) last."""
    return [e.info for e in _ENTRIES.values()] + [_IDEAL_INFO]


def _known() -> str:
    return ", ".join([*_ENTRIES, IDEAL])


def _normalise(name: str) -> str:
    return name.strip().lower().replace("_", "-")


def _looks_like_path(name_or_path: str) -> bool:
    return (name_or_path.lower().endswith(".urdf") or os.sep in name_or_path
            or "/" in name_or_path or Path(name_or_path).is_file())


def load_robot(name_or_path: str | os.PathLike[str], ee_frame: str | None = None,
               lock_off_path: bool = True) -> Robot:
    """Load a named robot (see ``list_robots``) or a URDF file.

    ``ee_frame`` overrides the default end-effector frame of a named robot; for a URDF file it is
    required, and (``lock_off_path``) the joints that do not move it are locked at 0 (a
    gripper's fingers, another branch).  ``"none"`` raises ``ValueError`` (it has no model).
    User mistakes raise ``DsmpError``.
    """
    raw = os.fspath(name_or_path)
    key = _normalise(raw)
    if key == IDEAL:
        raise ValueError("robot 'none' is the ideal free-flying end effector and has no "
                         "kinematic model; handle it before calling load_robot")
    entry = _ENTRIES.get(key)
    if entry is not None:
        return _load_entry(entry, ee_frame)
    if not _looks_like_path(raw):
        raise DsmpError(f"unknown robot {raw!r}; known robots: {_known()}, "
                        "or the path of a .urdf file (with --ee-frame)")
    path = Path(raw).expanduser()
    if ee_frame is None:
        model = _build_from_urdf(path)
        raise DsmpError("a URDF robot needs an end-effector frame (--ee-frame FRAME); "
                        f"links in the model: {', '.join(_link_names(model))}", path)
    model = _build_from_urdf(path)
    robot = _make_robot(path.stem, model, ee_frame, path)  # the frame checked first
    if not lock_off_path:
        return robot
    return _make_robot(path.stem, _lock_beyond_frame(model, ee_frame, path), ee_frame, path)


def describe_robot(name_or_path: str | os.PathLike[str]) -> dict[str, Any]:
    """A named robot's or a URDF's joints (type, limits, velocity limit), links and
    end-effector frame (the registry's default, or for a URDF a suggestion,
    :func:`suggest_ee_frame`):
    what ``--ee-frame`` and ``--start-q`` need.  Limits in the joint's units (rad or m)."""
    raw = os.fspath(name_or_path)
    entry = _ENTRIES.get(_normalise(raw))
    if entry is not None:
        robot = _load_entry(entry, None)
        default = robot.ee_frame
    elif _normalise(raw) == IDEAL or not _looks_like_path(raw):
        raise DsmpError(f"unknown robot {raw!r}; known robots (with models): "
                        f"{', '.join(_ENTRIES)}, or the path of a .urdf file")
    else:
        path = Path(raw).expanduser()
        model = _build_from_urdf(path)
        links = _link_names(model)
        robot = _make_robot(path.stem, model, links[-1], path)
        default = None
    model = robot.model
    joints = []
    for j in range(1, model.njoints):
        iq, iv = int(model.idx_qs[j]), int(model.idx_vs[j])
        prismatic = is_prismatic(model.joints[j])
        kind = ("continuous" if model.nqs[j] == 2 else "prismatic" if prismatic
                else "revolute")
        bounded = kind != "continuous" and bool(np.isfinite(robot.lower[iq]))
        joints.append({"name": model.names[j], "type": kind, "q_index": iq, "v_index": iv,
                       "lower": float(robot.lower[iq]) if bounded else None,
                       "upper": float(robot.upper[iq]) if bounded else None,
                       "velocity_limit": (float(robot.velocity_limit[iv])
                                          if np.isfinite(robot.velocity_limit[iv]) else None)})
    links = _link_names(model)
    return {"name": robot.name, "urdf": robot.urdf, "nq": robot.nq, "nv": robot.nv,
            "joints": joints, "links": links, "ee_frame": default,
            "suggested_ee_frame": default or suggest_ee_frame(model)}


# words in a link's name that mark a tool frame, most specific first (a URDF's last link is
# often a sensor); the strong ones are picked wherever they are on an arm
STRONG_TOOL_WORDS = ("tcp", "tool", "end_effector", "eef", "flange", "gripper_frame")
WEAK_TOOL_WORDS = ("ee", "grasp", "hand", "gripper", "wrist_3", "link7", "link_7")


def _tool_rank(name: str, words: tuple[str, ...]) -> int | None:
    """The position in ``words`` of the first word ``name`` holds (a part between
    underscores, or a substring for words over three letters), else None."""
    parts = name.lower().replace("-", "_").split("_")
    for rank, word in enumerate(words):
        if word in parts or (len(word) > 3 and word in name.lower()):
            return rank
    return None


def suggest_ee_frame(model: pinocchio.Model) -> str:
    """The link of a URDF most likely to be its end effector: a link named as a tool
    (:data:`STRONG_TOOL_WORDS`: ``tool0``, ``panda_hand_tcp``, ``link_eef``) behind at least
    three revolute joints, the most specific word and then the most joints first; else, on the
    longest chain of revolute joints, a link with a weaker tool word, else its deepest link."""
    pin = _pinocchio()
    revolute = [0] * model.njoints
    for j in range(1, model.njoints):
        turns = not is_prismatic(model.joints[j])
        revolute[j] = revolute[model.parents[j]] + int(turns)
    frames = [f for f in model.frames if f.type == pin.FrameType.BODY]
    if not frames:
        return _link_names(model)[-1]
    count = [revolute[f.parentJoint] for f in frames]
    strong = [(rank, -count[i], i) for i in range(len(frames))
              if count[i] >= 3 and (rank := _tool_rank(frames[i].name, STRONG_TOOL_WORDS))
              is not None]
    if strong:
        return str(frames[min(strong)[2]].name)
    longest = [i for i in range(len(frames)) if count[i] == max(count)]
    weak = [(rank, i) for i in longest
            if (rank := _tool_rank(frames[i].name, WEAK_TOOL_WORDS)) is not None]
    return str(frames[min(weak)[1] if weak else longest[-1]].name)


def _load_entry(entry: _Entry, ee_frame: str | None) -> Robot:
    info = entry.info
    if info.source == "dsmp":
        resource = importlib.resources.files("dsmp.robots") / "urdf" / entry.urdf
        with importlib.resources.as_file(resource) as path:
            model = _build_from_urdf(Path(path))
            urdf = Path(path)
    else:
        urdf = example_robot_data_file(entry.urdf)
        model = _build_from_urdf(urdf)
    if entry.lock_joints:
        model = _lock_joints(model, entry.lock_joints, entry.lock_values, urdf)
    return _make_robot(info.name, model, ee_frame or info.default_ee_frame or "", urdf)


def example_robot_data_robots_dir() -> Path:
    """The ``robots/`` folder of the installed ``example-robot-data`` package.

    Found through the package's installed-files record (its URDFs live under
    ``<site-packages>/cmeel.prefix/share/example-robot-data/robots`` for the PyPI wheels).
    """
    try:
        dist = importlib.metadata.distribution(_ERD_DIST)
    except importlib.metadata.PackageNotFoundError:
        raise DsmpError(f"this robot's model comes from the {_ERD_DIST} package, which is not "
                        f"installed: pip install {_ERD_DIST}") from None
    marker = _ERD_ROBOTS + "/"
    for f in dist.files or ():
        posix = f.as_posix()
        i = posix.find(marker)
        if i >= 0:
            return Path(str(dist.locate_file(posix[: i + len(_ERD_ROBOTS)])))
    raise DsmpError(f"the installed {_ERD_DIST} {dist.version} has no {_ERD_ROBOTS} folder; "
                    f"reinstall it: pip install --force-reinstall {_ERD_DIST}")


def example_robot_data_file(relative: str) -> Path:
    """``robots/<relative>`` of ``example-robot-data``, checked to exist."""
    path = example_robot_data_robots_dir() / relative
    if not path.is_file():
        raise DsmpError(f"{_ERD_DIST} has no {relative}; reinstall it: "
                        f"pip install --force-reinstall {_ERD_DIST}", path)
    return path


# ---------------------------------------------------------------------------------------------
# Building a model
# ---------------------------------------------------------------------------------------------

def _pinocchio() -> Any:
    try:
        import pinocchio
    except ImportError:
        raise DsmpError("robot models need Pinocchio: pip install pin") from None
    return pinocchio


@contextlib.contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """Capture what C++ code writes to file descriptor 2 (urdfdom's parse errors)."""
    out: list[str] = []
    try:
        saved = os.dup(2)
    except OSError:  # pragma: no cover - no fd 2
        yield out
        return
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out.append(tmp.read().decode("utf-8", "replace"))


def _urdfdom_reason(text: str) -> str:
    """The first 'Error: ...' line of urdfdom's report, without the source-location lines."""
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("Error:"):
            return line[len("Error:"):].strip()
    return ""


def _build_from_urdf(path: Path) -> pinocchio.Model:
    if not path.exists():
        raise DsmpError("URDF file not found", path)
    if not path.is_file():
        raise DsmpError("not a file; give the path of a .urdf file", path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise DsmpError(f"cannot read the URDF file ({exc})", path) from None
    if size > MAX_URDF_BYTES:
        raise DsmpError(f"is {size / 1e6:.1f} MB, more than {MAX_URDF_BYTES / 1e6:g} MB: not the "
                        "URDF of a robot arm (give the arm's own URDF)", path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DsmpError(f"cannot read the URDF file ({exc})", path) from None
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        line, col = exc.position
        raise DsmpError(f"not a URDF file: the XML does not parse at line {line}, column "
                        f"{col + 1}", path) from None
    if root.tag != "robot":
        raise DsmpError(f"not a URDF file: the root element is <{root.tag}>, not <robot>", path)
    moving = [j for j in root.findall("joint") if j.get("type") != "fixed"]
    if len(moving) > MAX_MOVING_JOINTS:
        raise DsmpError(f"has {len(moving)} moving joints; dsmp drives arms of at most "
                        f"{MAX_MOVING_JOINTS}: give the URDF of the arm alone", path)
    for joint in moving:
        axis = joint.find("axis")  # a direction (urdfdom and Pinocchio take a zero one)
        try:
            xyz = [float(v) for v in (axis.get("xyz") or "").split()] if axis is not None else []
        except ValueError:  # not numbers: urdfdom says so below
            xyz = []
        if len(xyz) == 3 and not math.hypot(*xyz) > 1e-9:
            raise DsmpError(f"joint {joint.get('name')!r} has axis {axis.get('xyz')!r}, not a "
                            "direction (zero length); give the one it turns or slides along, "
                            "e.g. <axis xyz=\"0 0 1\"/>", path)
        limit = joint.find("limit")  # the IK bounds every joint's speed by it: none <= 0
        raw = "" if limit is None else (limit.get("velocity") or "")
        try:
            speed = float(raw)
        except ValueError:  # absent or not a number: urdfdom says so below
            continue
        if not speed > 0:
            raise DsmpError(f"joint {joint.get('name')!r} has velocity limit {raw.strip()}; "
                            "give its top speed, <limit velocity=\"...\"> > 0 (rad/s, or m/s "
                            "for a prismatic joint)", path)
    pin = _pinocchio()
    with _captured_stderr() as err:
        try:
            model = pin.buildModelFromXML(text)
        except (ValueError, RuntimeError):
            model = None
    if model is None:
        reason = _urdfdom_reason(err[0] if err else "")
        raise DsmpError(f"not a valid URDF model{': ' + reason if reason else ''}", path)
    model.name = root.get("name", model.name) or path.stem
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if not (joint.nv == 1 and joint.nq in (1, 2)):
            raise DsmpError(f"joint {model.names[j]!r} is a {joint.shortname()} joint; dsmp "
                            "robot arms have a fixed base and revolute, continuous or "
                            "prismatic joints only", path)
        if joint.nq == 1:
            _check_limits(model, j, path)
    if model.nv == 0:
        raise DsmpError("has no movable joint (only fixed ones); a robot arm needs revolute or "
                        "prismatic joints", path)
    return model


def _check_limits(model: pinocchio.Model, j: int, path: Path) -> None:
    """A revolute or prismatic joint's limits: ordered, within :data:`MAX_REVOLUTE_LIMIT` rad
    or :data:`MAX_PRISMATIC_LIMIT` m."""
    iq = model.joints[j].idx_q
    lo, hi = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
    name = model.names[j]
    if not lo < hi:
        raise DsmpError(f"joint {name!r} has lower limit {lo:g} >= upper limit {hi:g}; fix its "
                        "<limit lower=... upper=...>", path)
    prismatic = is_prismatic(model.joints[j])
    top, unit = (MAX_PRISMATIC_LIMIT, "m") if prismatic else (MAX_REVOLUTE_LIMIT, "rad")
    if max(abs(lo), abs(hi)) > top:
        fix = ("give its travel in metres" if prismatic else
               "give its range in radians, or type=\"continuous\" for a joint without stops")
        raise DsmpError(f"joint {name!r} has limits [{lo:g}, {hi:g}] {unit}, beyond +-{top:.4g} "
                        f"{unit}; {fix}", path)


def _lock_joints(model: pinocchio.Model, names: tuple[str, ...], values: tuple[float, ...],
                 path: Path) -> pinocchio.Model:
    pin = _pinocchio()
    q_ref = pin.neutral(model)
    ids = []
    for name, value in zip(names, values, strict=True):
        if not model.existJointName(name):
            raise DsmpError(f"the model has no joint {name!r} to lock", path)
        jid = model.getJointId(name)
        q_ref[model.idx_qs[jid]] = value
        ids.append(jid)
    return pin.buildReducedModel(model, ids, q_ref)


def _lock_beyond_frame(model: pinocchio.Model, ee_frame: str,
                       path: Path) -> pinocchio.Model:
    """``model`` with every joint that does not move ``ee_frame`` (not on its path from the
    base: a gripper's fingers, another arm, a head) locked at 0 within its limits, so the
    controller does not drive joints the task cannot use.  A URDF's registry entry names its
    locks instead (``_Entry.lock_joints``)."""
    on_path = set(model.supports[model.frames[_frame_id(model, ee_frame)].parentJoint])
    if on_path <= {0}:  # 0: the universe, not a joint
        raise DsmpError(f"end-effector frame {ee_frame!r} is moved by no joint (it is fixed to "
                        "the base); give a link at the end of the arm with --ee-frame", path)
    names, values = [], []
    for j in range(1, model.njoints):
        if j in on_path:
            continue
        iq = model.idx_qs[j]
        names.append(model.names[j])  # a continuous joint's q entry is cos: 1 at angle 0
        values.append(1.0 if model.nqs[j] == 2 else float(np.clip(
            0.0, model.lowerPositionLimit[iq], model.upperPositionLimit[iq])))
    if not names:
        return model
    return _lock_joints(model, tuple(names), tuple(values), path)


def _link_names(model: pinocchio.Model) -> list[str]:
    pin = _pinocchio()
    return [f.name for f in model.frames if f.type == pin.FrameType.BODY]


def _frame_id(model: pinocchio.Model, name: str) -> int:
    """The frame called ``name``: its link (BODY) frame when a joint has the same name."""
    pin = _pinocchio()
    if model.existFrame(name, pin.FrameType.BODY):
        return int(model.getFrameId(name, pin.FrameType.BODY))
    ids = [i for i, f in enumerate(model.frames) if f.name == name]
    return int(ids[0])


def _make_robot(name: str, model: pinocchio.Model, ee_frame: str, urdf: Path) -> Robot:
    if not ee_frame or not model.existFrame(ee_frame) or ee_frame == "universe":
        raise DsmpError(f"end-effector frame {ee_frame!r} is not in the model; its links: "
                        f"{', '.join(_link_names(model))}", urdf)
    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    q_middle = np.zeros(model.nq)
    continuous = np.zeros(model.nv, dtype=bool)
    joint_names = []
    for j in range(1, model.njoints):
        iq, iv = model.idx_qs[j], model.idx_vs[j]
        joint_names.append(model.names[j])
        if model.nqs[j] == 2:  # continuous: (cos, sin), unbounded, middle at angle 0
            lower[iq:iq + 2] = -np.inf
            upper[iq:iq + 2] = np.inf
            q_middle[iq:iq + 2] = (1.0, 0.0)
            continuous[iv] = True
        elif np.isfinite(lower[iq]) and np.isfinite(upper[iq]):
            q_middle[iq] = 0.5 * (lower[iq] + upper[iq])
    velocity = np.array(model.velocityLimit, dtype=float)
    velocity[~(velocity > 0.0)] = np.inf
    for a in (lower, upper, velocity, q_middle, continuous):
        a.setflags(write=False)
    return Robot(name=name, model=model, ee_frame=ee_frame,
                 ee_frame_id=_frame_id(model, ee_frame), nq=int(model.nq),
                 nv=int(model.nv), lower=lower, upper=upper, velocity_limit=velocity,
                 q_middle=q_middle, joint_names=tuple(joint_names), continuous=continuous,
                 urdf=str(urdf), data=model.createData())


# ---------------------------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------------------------

def _check_q(robot: Robot, q: Array) -> Array:
    q = np.asarray(q, dtype=float)
    if q.shape != (robot.nq,):
        raise ValueError(f"{robot.name}: q must have shape ({robot.nq},), got {q.shape}")
    return q


def _matrix_to_quat_wxyz(rotation: Array) -> Array:
    pin = _pinocchio()
    x, y, z, w = pin.Quaternion(rotation).coeffs().tolist()
    scale = (1.0 if w >= 0.0 else -1.0) / math.sqrt(w * w + x * x + y * y + z * z)
    return np.array([w * scale, x * scale, y * scale, z * scale])


def ee_pose(robot: Robot, q: Array) -> tuple[Array, Array]:
    """End-effector position (3,) and quaternion ``[w, x, y, z]`` (``w >= 0``) at ``q``."""
    pin = _pinocchio()
    q = _check_q(robot, q)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    placement = robot.data.oMf[robot.ee_frame_id]
    return (np.array(placement.translation, dtype=float),
            _matrix_to_quat_wxyz(placement.rotation))


def ee_jacobian(robot: Robot, q: Array) -> Array:
    """6 x nv end-effector Jacobian in LOCAL_WORLD_ALIGNED: ``[p_dot; omega] = J v``."""
    pin = _pinocchio()
    q = _check_q(robot, q)
    return np.array(pin.computeFrameJacobian(robot.model, robot.data, q, robot.ee_frame_id,
                                             pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))


def ee_pose_and_jacobian(robot: Robot, q: Array) -> tuple[Array, Array, Array]:
    """``ee_pose`` and ``ee_jacobian`` from one kinematics pass: (position, quaternion, J)."""
    pin = _pinocchio()
    q = _check_q(robot, q)
    jac = np.array(pin.computeFrameJacobian(robot.model, robot.data, q, robot.ee_frame_id,
                                            pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))
    pin.updateFramePlacement(robot.model, robot.data, robot.ee_frame_id)
    placement = robot.data.oMf[robot.ee_frame_id]
    return (np.array(placement.translation, dtype=float),
            _matrix_to_quat_wxyz(placement.rotation), jac)


def integrate(robot: Robot, q: Array, v_dt: Array) -> Array:
    """The configuration reached from ``q`` by the displacement ``v_dt`` (nv,), e.g. ``v * dt``.

    Handles continuous joints (``(cos, sin)`` pairs); no clipping to the limits.
    """
    pin = _pinocchio()
    q = _check_q(robot, q)
    v_dt = np.asarray(v_dt, dtype=float)
    if v_dt.shape != (robot.nv,):
        raise ValueError(f"{robot.name}: v must have shape ({robot.nv},), got {v_dt.shape}")
    return np.array(pin.integrate(robot.model, q, v_dt))


def difference(robot: Robot, q0: Array, q1: Array) -> Array:
    """The velocity ``v`` (nv,) with ``integrate(robot, q0, v) = q1`` (``pinocchio.difference``:
    continuous joints the short way round)."""
    pin = _pinocchio()
    return np.array(pin.difference(robot.model, _check_q(robot, q0), _check_q(robot, q1)))


def random_configuration(robot: Robot, rng: np.random.Generator, margin: float = 0.0) -> Array:
    """Uniform in the limits (shrunk by ``margin`` of each range at both ends); continuous joints
    at a uniform angle.  Joints without finite limits get their ``q_middle`` value."""
    q = np.array(robot.q_middle, dtype=float)
    model = robot.model
    for j in range(1, model.njoints):
        iq = model.idx_qs[j]
        if model.nqs[j] == 2:
            angle = rng.uniform(-np.pi, np.pi)
            q[iq:iq + 2] = (np.cos(angle), np.sin(angle))
        elif np.isfinite(robot.lower[iq]) and np.isfinite(robot.upper[iq]):
            lo, hi = robot.lower[iq], robot.upper[iq]
            pad = margin * (hi - lo)
            q[iq] = rng.uniform(lo + pad, hi - pad)
    return q


def within_limits(robot: Robot, q: Array, tol: float = 1e-9) -> bool:
    """True when every bounded entry of ``q`` is inside ``[lower - tol, upper + tol]``."""
    q = _check_q(robot, q)
    return bool(np.all(q >= robot.lower - tol) and np.all(q <= robot.upper + tol))
