"""``dsmp replay``: rollouts as an animated 3-D scene in one self-contained HTML page.

The page is meshcat's viewer (three.js, orbit controls, the scene tree's visibility toggles),
its script inlined, with the scene as meshcat commands (msgpack, base64) in the page itself:
nothing is fetched, the page opens offline from a file.  The commands are built here with
meshcat's own Python classes, without its server (no process, no port).

What one rollout's scene holds (under ``/dsmp/rollout<i>``, the rollouts side by side or
overlaid):

* ``arm/j<k>``: one node per joint of the arm, animated along the rollout's ``q`` (the joint
  placements ``oMi`` of Pinocchio's forward kinematics at each frame), the joint's link
  geometry under it (:func:`arm_parts`): the URDF's collision meshes, else its visual meshes
  simplified to a budget (:func:`simplify_mesh`), else, for an arm without meshes (the
  hand-written paper arms), cylinders between the joint frames and a drum along each joint
  axis (:func:`link_geometry`);
* ``path``: the reproduced end-effector path (every step, up to :data:`MAX_PATH_POINTS`);
  ``tool``: the end-effector frame, animated;
* ``target``: the target frame, animated (a target shift or motion moves it); the
  demonstrations' paths (``dataset``, in the target frame) are drawn in it;
* ``events/e<k>``: each applied perturbation marked where it happened (a push as an arrow
  from the hand before to after, a hold or noise as the stretch of path it lasted), and a
  sphere on the hand that shows while the event acts.

The animation is decimated to ``fps`` frames per second (the samples nearest the frame
times, plus the samples either side of each instant event, so a push is a jump, not a
blur); key times are the rollout's own.  A bar under the scene has play/pause, a time
slider and the speed; the panel lists the rollouts and their events (a click seeks there).

meshcat is an optional extra (``pip install 'dsmp[sim]'``): :func:`replay_html` raises
:class:`~dsmp.errors.DsmpError` saying so when it is missing.
"""

from __future__ import annotations

import base64
import html
import importlib.resources
import json
import math
import re
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from dsmp.errors import DsmpError
from dsmp.robots.registry import robot_label

if TYPE_CHECKING:  # pragma: no cover
    from dsmp.formats.dataset import Dataset
    from dsmp.robots.registry import Robot

Array = np.ndarray

EXTRA = "pip install 'dsmp[sim]'"
DEFAULT_FPS = 30.0
MAX_FPS = 120.0
# triangles of all the arms' meshes on one page together (each arm at least MIN_ARM_TRIANGLES):
# about 12 bytes a triangle once simplified, before base64
TRIANGLE_BUDGET = 20_000
MIN_ARM_TRIANGLES = 500
MAX_ROLLOUTS = 200  # on one page (a 100-start sweep of the UR5 is about 6 MB)
MAX_PATH_POINTS = 1_000  # points of a drawn path (a longer one is strided; 4 ms over 4 s)
LAYOUTS = ("side", "overlay")

EVENT_COLOURS = {
    "push": "#d62728", "joint_push": "#ff7f0e", "target_shift": "#9467bd",
    "target_motion": "#e377c2", "hold": "#1f77b4", "sensor_noise": "#8c564b",
}
PATH_COLOURS = ("#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf", "#7f7f7f")
DEMO_COLOUR = "#8c8c8c"
ARM_COLOUR = (0.78, 0.80, 0.83)  # a part without a colour of its own
FLASH_SECONDS = 0.4  # how long an instant event's sphere shows


@dataclass(frozen=True)
class ReplayRollout:
    """One rollout to replay: a label, its arrays and attributes (``read_rollout``) and its
    arm (``None`` for the ideal end effector, which has no joints)."""

    label: str
    arrays: Mapping[str, np.ndarray]
    attrs: Mapping[str, Any]
    robot: Robot | None = None


@dataclass
class Part:
    """A piece of an arm: fixed to joint ``joint`` at ``placement`` (4 x 4, joint frame)."""

    joint: int
    placement: Array
    colour: tuple[float, float, float, float]
    vertices: Array | None = None  # (n, 3) float, for a mesh
    faces: Array | None = None  # (m, 3) int
    primitive: tuple[str, tuple[float, ...]] | None = None  # ("cylinder", (height, radius))


@dataclass
class Scene:
    """What the page draws: meshcat commands (as lowered dicts) and the metadata the page's
    panel shows (also what tests compare against the rollouts)."""

    commands: list[dict[str, Any]] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# meshcat
# ---------------------------------------------------------------------------------------------

def meshcat_modules() -> tuple[Any, Any, Any]:
    """``(meshcat.geometry, meshcat.commands, umsgpack)``; a :class:`DsmpError` naming the
    extra to install when meshcat is missing."""
    try:
        import meshcat.commands as commands
        import meshcat.geometry as geometry
        import umsgpack
    except ImportError as exc:
        raise DsmpError(f"dsmp replay needs meshcat, which is not installed ({exc.name or exc}):"
                        f" {EXTRA}") from None
    return geometry, commands, umsgpack


def meshcat_script() -> str:
    """meshcat's viewer script (three.js included), as shipped in the meshcat package."""
    try:
        resource = importlib.resources.files("meshcat") / "viewer" / "dist" / "main.min.js"
        return resource.read_text(encoding="utf-8")
    except (ImportError, OSError) as exc:
        raise DsmpError(f"meshcat's viewer script is missing ({exc}); reinstall it: "
                        f"{EXTRA}") from None


# ---------------------------------------------------------------------------------------------
# Geometry of an arm
# ---------------------------------------------------------------------------------------------

def simplify_mesh(vertices: Array, faces: Array, max_triangles: int) -> tuple[Array, Array]:
    """A mesh with at most ``max_triangles`` triangles: its coincident vertices welded, then
    quadric edge collapse (``fast-simplification``, in the ``sim`` extra), else (or where
    that stops short) vertex clustering (:func:`_cluster`).  A mesh that fits is returned
    welded only."""
    v = np.asarray(vertices, dtype=float).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(v) == 0 or len(f) == 0:
        return v, f
    v, f = _weld(v, f)
    if len(f) <= max_triangles:
        return v, f
    try:
        import fast_simplification
    except ImportError:
        fast_simplification = None
    if fast_simplification is not None:
        v, f = fast_simplification.simplify(v, f.astype(np.int32), target_count=max_triangles)
        v, f = np.asarray(v, dtype=float), np.asarray(f, dtype=np.int64).reshape(-1, 3)
    extent = float(np.max(np.ptp(v, axis=0)))
    cell = max(extent, 1e-9) / 400.0
    out = (v, f)
    while len(out[1]) > max_triangles and cell < 2.0 * extent:
        out = _cluster(v, f, cell)
        cell *= 1.25
    return out


def _weld(v: Array, f: Array, tolerance: float = 1e-6) -> tuple[Array, Array]:
    """The mesh with vertices closer than ``tolerance`` (a grid of that size) made one and
    degenerate triangles dropped (mesh files often repeat a vertex per face)."""
    keys = np.round(v / tolerance).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    g = inverse.reshape(-1)[f]
    g = g[(g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])]
    return v[first], g


def _cluster(v: Array, f: Array, cell: float) -> tuple[Array, Array]:
    keys = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    n = int(inverse.max()) + 1
    sums = np.zeros((n, 3))
    np.add.at(sums, inverse, v)
    centres = sums / np.bincount(inverse, minlength=n)[:, None]
    g = inverse[f]
    g = g[(g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])]
    if len(g) == 0:
        return centres[:0], g
    _, first = np.unique(np.sort(g, axis=1), axis=0, return_index=True)
    g = g[np.sort(first)]
    used, compact = np.unique(g, return_inverse=True)
    return centres[used], compact.reshape(-1, 3)


def _package_dirs(urdf: str) -> list[str]:
    """Where a URDF's ``package://`` meshes may be: example-robot-data's share folder (its
    URDFs name ``package://example-robot-data/robots/...``) and the URDF's own folders."""
    dirs = []
    try:
        from dsmp.robots.registry import example_robot_data_robots_dir

        dirs.append(str(example_robot_data_robots_dir().parent.parent))
    except DsmpError:
        pass
    here = Path(urdf).resolve().parent
    dirs += [str(here), str(here.parent), str(here.parent.parent)]
    return dirs


def mesh_parts(robot: Robot, kind: str = "collision") -> list[Part]:
    """The arm's URDF ``collision`` or ``visual`` geometry (meshes and primitives, through
    Pinocchio and coal), each on its parent joint; empty when the URDF has none or its
    meshes cannot be read."""
    from dsmp.robots.registry import _captured_stderr, _pinocchio

    pin = _pinocchio()
    which = pin.GeometryType.COLLISION if kind == "collision" else pin.GeometryType.VISUAL
    try:
        with _captured_stderr():
            geom = pin.buildGeomFromUrdf(robot.model, robot.urdf, which,
                                         package_dirs=_package_dirs(robot.urdf))
    except (ValueError, RuntimeError, OSError):
        return []
    parts = []
    for obj in geom.geometryObjects:
        shape = obj.geometry
        colour = tuple(float(c) for c in np.asarray(obj.meshColor, dtype=float)[:4])
        if len(colour) != 4 or not all(0.0 <= c <= 1.0 for c in colour):
            colour = (*ARM_COLOUR, 1.0)
        placement = np.asarray(obj.placement.homogeneous, dtype=float)
        shape_kind = type(shape).__name__
        if hasattr(shape, "num_tris") and hasattr(shape, "vertices"):
            vertices = np.asarray(shape.vertices(), dtype=float).reshape(-1, 3)
            faces = np.array([[shape.tri_indices(i)[k] for k in range(3)]
                              for i in range(shape.num_tris)], dtype=np.int64).reshape(-1, 3)
            if len(faces):
                parts.append(Part(int(obj.parentJoint), placement, colour, vertices, faces))
        elif shape_kind == "Cylinder":  # coal's axis is z, three.js's y
            parts.append(Part(int(obj.parentJoint), placement @ _Z_TO_Y, colour,
                              primitive=("cylinder", (2.0 * shape.halfLength, shape.radius))))
        elif shape_kind == "Box":
            parts.append(Part(int(obj.parentJoint), placement, colour,
                              primitive=("box", tuple(2.0 * np.asarray(shape.halfSide)))))
        elif shape_kind == "Sphere":
            parts.append(Part(int(obj.parentJoint), placement, colour,
                              primitive=("sphere", (float(shape.radius),))))
    return parts


_Z_TO_Y = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


def _segment(start: Array, end: Array) -> Array | None:
    """The placement of a three.js cylinder (axis y, centred) from ``start`` to ``end``."""
    d = np.asarray(end, float) - np.asarray(start, float)
    length = float(np.linalg.norm(d))
    if length < 1e-9:
        return None
    y = d / length
    other = np.array([1.0, 0, 0]) if abs(y[0]) < 0.9 else np.array([0, 0, 1.0])
    x = np.cross(y, other)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    m = np.eye(4)
    m[:3, :3] = np.column_stack([x, y, z])
    m[:3, 3] = np.asarray(start, float) + 0.5 * d
    return m


def link_geometry(robot: Robot) -> list[Part]:
    """An arm drawn from its kinematics: a cylinder from each joint to its children (and the
    end-effector frame), a drum along each joint axis; sizes from the arm's length."""
    from dsmp.robots.registry import _pinocchio, is_prismatic

    model = robot.model
    offsets = [np.asarray(model.jointPlacements[j].translation, dtype=float)
               for j in range(model.njoints)]
    ee = model.frames[robot.ee_frame_id]
    reach = sum(float(np.linalg.norm(o)) for o in offsets[1:]) + float(
        np.linalg.norm(np.asarray(ee.placement.translation)))
    radius = float(np.clip(0.035 * reach, 0.004, 0.05))
    link_colour = (0.93, 0.55, 0.14, 1.0)
    joint_colour = (0.25, 0.27, 0.30, 1.0)
    parts: list[Part] = []
    children: list[tuple[int, Array]] = [(int(model.parents[j]), offsets[j])
                                         for j in range(1, model.njoints)]
    children.append((int(ee.parentJoint), np.asarray(ee.placement.translation, dtype=float)))
    for parent, end in children:
        m = _segment(np.zeros(3), end)
        if m is not None:
            parts.append(Part(parent, m, link_colour,
                              primitive=("cylinder", (float(np.linalg.norm(end)),
                                                      0.55 * radius))))
    q0 = np.asarray(_pinocchio().neutral(model), dtype=float)  # the axes are constant
    for j in range(1, model.njoints):
        joint = model.joints[j]
        jdata = joint.createData()
        joint.calc(jdata, q0)
        motion = np.asarray(jdata.S, dtype=float).ravel()  # [linear; angular]
        if is_prismatic(joint):  # a block on the slide
            parts.append(Part(j, np.eye(4), joint_colour, primitive=("box", (1.6 * radius,) * 3)))
            continue
        axis = motion[3:] / max(float(np.linalg.norm(motion[3:])), 1e-12)
        m = _segment(-1.1 * radius * axis, 1.1 * radius * axis)
        parts.append(Part(j, m if m is not None else np.eye(4), joint_colour,
                          primitive=("cylinder", (2.2 * radius, radius))))
    return parts


def arm_parts(robot: Robot) -> tuple[list[Part], str]:
    """The parts an arm is drawn with, and which: its URDF's ``"collision meshes"`` when it
    has some (simplified shapes made for the purpose: a few thousand triangles, clean at any
    zoom), else its ``"visual meshes"`` (simplified to the page's budget), else
    ``"links"`` (no geometry: :func:`link_geometry`)."""
    for kind in ("collision", "visual"):
        parts = mesh_parts(robot, kind)
        if any(p.faces is not None for p in parts):
            return parts, f"{kind} meshes"
    return link_geometry(robot), "links"


def joint_placements(robot: Robot, q: Array) -> list[Array]:
    """``oMi`` (4 x 4) of every joint at configuration ``q`` (index 0: the world)."""
    from dsmp.robots.registry import _pinocchio

    pin = _pinocchio()
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    return [np.asarray(data.oMi[j].homogeneous, dtype=float) for j in range(robot.model.njoints)]


# ---------------------------------------------------------------------------------------------
# Frames
# ---------------------------------------------------------------------------------------------

def event_times(attrs: Mapping[str, Any], t_end: float) -> list[dict[str, Any]]:
    """The applied events as the page lists them: type, start (``applied_at``), end (events
    with a duration, clipped to the rollout; ``None`` for an instant), size label."""
    from dsmp.plot import event_marks

    return [{"type": m.type, "start": m.start, "end": m.end, "size": m.size}
            for m in event_marks(attrs, t_end)]


def frame_indices(time: Array, fps: float, instants: Sequence[float] = ()) -> Array:
    """The rollout samples the animation keys: the one nearest each multiple of ``1 / fps``
    from the first to the last sample (both included), and the samples either side of each
    instant in ``instants``; sorted, unique."""
    t = np.asarray(time, dtype=float)
    n = len(t)
    grid = np.arange(t[0], t[-1] + 0.5 / fps, 1.0 / fps)
    right = np.clip(np.searchsorted(t, grid), 0, n - 1)
    left = np.clip(right - 1, 0, n - 1)
    nearest = np.where(np.abs(t[left] - grid) <= np.abs(t[right] - grid), left, right)
    extra = []
    for s in instants:
        i = int(np.clip(np.searchsorted(t, s), 0, n - 1))
        extra += [max(i - 1, 0), i]
    return np.unique(np.concatenate([nearest, [0, n - 1], np.array(extra, dtype=int)]))


def path_indices(time: Array, instants: Sequence[float] = ()) -> Array:
    """The samples a drawn path goes through: every step up to :data:`MAX_PATH_POINTS`, else
    evenly strided, always with the first, the last and the samples either side of each
    instant event (a push stays a jump)."""
    n = len(time)
    extra = []
    for s in instants:
        i = int(np.clip(np.searchsorted(time, s), 0, n - 1))
        extra += [max(i - 1, 0), i]
    return np.unique(np.concatenate([_strided(n), np.array(extra, dtype=int)]))


def _strided(n: int, limit: int = MAX_PATH_POINTS) -> Array:
    """Indices of at most ``limit`` of ``n`` points, evenly strided, the last included."""
    if n <= limit:
        return np.arange(n)
    return np.unique(np.concatenate([np.arange(0, n, math.ceil(n / (limit - 1))), [n - 1]]))


# ---------------------------------------------------------------------------------------------
# The scene
# ---------------------------------------------------------------------------------------------

def _hex(colour: str) -> int:
    return int(colour.lstrip("#"), 16)


def _rgb(colour: tuple[float, ...]) -> int:
    r, g, b = (round(255 * float(np.clip(c, 0.0, 1.0))) for c in colour[:3])
    return (r << 16) | (g << 8) | b


def _wxyz_to_xyzw(q: Array) -> Array:
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def _matrix_to_xyzw(rotations: Array) -> Array:
    """Unit quaternions ``[x, y, z, w]`` of rotation matrices (k, 3, 3), sign-continuous."""
    from scipy.spatial.transform import Rotation

    out = Rotation.from_matrix(np.asarray(rotations, dtype=float)).as_quat()
    for i in range(1, len(out)):
        if float(out[i] @ out[i - 1]) < 0.0:
            out[i] = -out[i]
    return out


def _continuous(q: Array) -> Array:
    """Quaternions with the sign flipped where needed so consecutive keys slerp the short
    way."""
    q = np.array(q, dtype=float)
    for i in range(1, len(q)):
        if float(q[i] @ q[i - 1]) < 0.0:
            q[i] = -q[i]
    return q


class _Builder:
    """Collects meshcat commands; uuids are numbered (the same inputs give the same page)."""

    def __init__(self) -> None:
        self.g, self.c, self.umsgpack = meshcat_modules()
        self.commands: list[dict[str, Any]] = []
        self.clips: list[dict[str, Any]] = []
        self.simplified: dict[tuple[int, int], tuple[Array, Array]] = {}
        self._uuids: dict[str, str] = {}

    def _stable(self, value: Any) -> Any:
        if isinstance(value, dict):
            return {k: self._stable(v) for k, v in value.items()}
        if isinstance(value, list):
            return [self._stable(v) for v in value]
        if isinstance(value, str) and _UUID.fullmatch(value):
            if value not in self._uuids:
                self._uuids[value] = str(uuid.UUID(int=len(self._uuids) + 1))
            return self._uuids[value]
        return value

    def ext(self, array: Array) -> Any:
        a = np.ascontiguousarray(array)
        code = {np.dtype(np.float32): 0x17, np.dtype(np.uint16): 0x14,
                np.dtype(np.uint32): 0x16}[a.dtype]
        return self.umsgpack.Ext(code, a.tobytes())

    def set_object(self, path: str, obj: Any) -> None:
        from meshcat.path import Path as MeshcatPath

        command = self.c.SetObject(obj, path=MeshcatPath(tuple(path.strip("/").split("/"))))
        self.commands.append(self._stable(command.lower()))

    def set_transform(self, path: str, matrix: Array) -> None:
        self.commands.append({"type": "set_transform", "path": path,
                              "matrix": [float(x) for x in np.asarray(matrix, float).T.ravel()]})

    def set_property(self, path: str, key: str, value: Any) -> None:
        self.commands.append({"type": "set_property", "path": path, "property": key,
                              "value": value})

    def animate(self, path: str, times: Array, positions: Array | None = None,
                quaternions: Array | None = None, scales: Array | None = None) -> None:
        """A clip for ``path``: position (k, 3), quaternion ``[x, y, z, w]`` (k, 4) and/or
        scale (k, 3) keys at ``times`` (seconds; the clip's fps is 1)."""
        tracks = []
        t = self.ext(np.asarray(times, dtype=np.float32))
        for name, kind, values in (("position", "vector3", positions),
                                   ("quaternion", "quaternion", quaternions),
                                   ("scale", "vector3", scales)):
            if values is not None:
                tracks.append({"name": f".{name}", "type": kind, "times": t,
                               "values": self.ext(np.asarray(values, np.float32).ravel())})
        self.clips.append({"path": path, "clip": {"fps": 1, "name": "default",
                                                  "tracks": tracks}})

    # geometry
    def mesh(self, vertices: Array, faces: Array, colour: int, opacity: float = 1.0) -> Any:
        g = self.g.TriangularMeshGeometry(np.asarray(vertices, np.float32),
                                          np.asarray(faces, np.uint32))
        if len(vertices) < 65536:
            g.faces = np.asarray(faces, np.uint16)
        return self.g.Mesh(_MeshGeometry(g, self), self.material(colour, opacity))

    def material(self, colour: int, opacity: float = 1.0) -> Any:
        return self.g.MeshPhongMaterial(color=colour, opacity=opacity, reflectivity=0.3)

    def line(self, points: Array, colour: int, segments: bool = False) -> Any:
        geometry = self.g.PointsGeometry(np.asarray(points, np.float32).T)
        material = self.g.LineBasicMaterial(color=colour, linewidth=2)
        return (self.g.LineSegments if segments else self.g.Line)(geometry, material)


_UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")


class _MeshGeometry:
    """A TriangularMeshGeometry lowered with 16-bit indices where they fit."""

    def __init__(self, geometry: Any, builder: _Builder) -> None:
        self.geometry = geometry
        self.builder = builder
        self.uuid = geometry.uuid

    def intrinsic_transform(self) -> Array:
        return self.geometry.intrinsic_transform()

    def lower_in_object(self, object_data: dict[str, Any]) -> str:
        g = self.geometry
        faces = np.asarray(g.faces)
        index_type = "Uint16Array" if faces.dtype == np.uint16 else "Uint32Array"
        object_data["geometries"].append({
            "uuid": self.uuid, "type": "BufferGeometry",
            "data": {"attributes": {"position": {
                "itemSize": 3, "type": "Float32Array", "normalized": False,
                "array": self.builder.ext(np.asarray(g.vertices, np.float32).ravel())}},
                "index": {"itemSize": 1, "type": index_type, "normalized": False,
                          "array": self.builder.ext(faces.ravel())}}})
        return self.uuid


def _primitive(builder: _Builder, part: Part, colour: int, opacity: float) -> Any:
    g = builder.g
    kind, size = part.primitive or ("sphere", (0.01,))
    if kind == "cylinder":
        geometry = g.Cylinder(size[0], size[1])
    elif kind == "box":
        geometry = g.Box(list(size))
    else:
        geometry = g.Sphere(size[0])
    return g.Mesh(geometry, builder.material(colour, opacity))


def _layout_offsets(rollouts: Sequence[ReplayRollout], layout: str) -> tuple[list[Array], float]:
    """Where each rollout's scene is put (side by side: a grid, spacing from the largest
    extent of the paths and arms) and the spacing."""
    extents = []
    for r in rollouts:
        points = np.vstack([np.asarray(r.arrays["ee_position"], float),
                            np.asarray(r.arrays["target_position"], float), np.zeros((1, 3))])
        extents.append(float(np.max(np.ptp(points, axis=0))) + 1.4 * float(
            np.max(np.linalg.norm(points, axis=1))))
    spacing = 1.15 * max([*extents, 0.2])
    if layout == "overlay" or len(rollouts) == 1:
        return [np.zeros(3) for _ in rollouts], spacing
    columns = math.ceil(math.sqrt(len(rollouts)))
    return [np.array([-(i // columns) * spacing, (i % columns) * spacing, 0.0])
            for i in range(len(rollouts))], spacing


def build_scene(rollouts: Sequence[ReplayRollout], dataset: Dataset | None = None,
                fps: float = DEFAULT_FPS, layout: str = "side",
                triangle_budget: int = TRIANGLE_BUDGET) -> Scene:
    """The meshcat commands and the page's metadata for ``rollouts``."""
    if not rollouts:
        raise DsmpError("no rollouts to replay")
    if len(rollouts) > MAX_ROLLOUTS:
        raise DsmpError(f"{len(rollouts)} rollouts: one page replays at most {MAX_ROLLOUTS}; "
                        "give a subset of the files (e.g. sweep/rollout_00*.h5)")
    if not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise DsmpError(f"the frame rate must be in (0, {MAX_FPS:g}] frames per second, got "
                        f"{fps!r}")
    if layout not in LAYOUTS:
        raise DsmpError(f"unknown layout {layout!r}; one of {', '.join(LAYOUTS)}")
    b = _Builder()
    offsets, spacing = _layout_offsets(rollouts, layout)
    arms = [r for r in rollouts if r.robot is not None]
    per_arm = max(MIN_ARM_TRIANGLES, triangle_budget // max(len(arms), 1))
    parts_cache: dict[int, tuple[list[Part], str]] = {}
    meta_rollouts = []
    seen: list[Array] = []  # points the view must hold
    duration = 0.0
    total_frames = 0
    for i, r in enumerate(rollouts):
        colour = PATH_COLOURS[i % len(PATH_COLOURS)]
        root = f"/dsmp/rollout{i}"
        b.set_transform(root, _translation(offsets[i]))
        if layout == "side" and len(rollouts) > 1:  # a disc in the rollout's colour at its base
            disc = b.g.Mesh(b.g.Cylinder(0.004, 0.12), b.material(_hex(colour)))
            b.set_object(f"{root}/base", disc)
            b.set_transform(f"{root}/base", _Z_TO_Y)
        t = np.asarray(r.arrays["time"], dtype=float)
        t0 = float(t[0])
        events = event_times(r.attrs, float(t[-1]))
        instants = [e["start"] for e in events if e["end"] is None]
        idx = frame_indices(t, fps, instants)
        key_t = t[idx] - t0
        duration = max(duration, float(key_t[-1]))
        total_frames += len(idx)
        drawn = "end effector"
        if r.robot is not None:
            key = id(r.robot)
            if key not in parts_cache:
                parts_cache[key] = arm_parts(r.robot)
            parts, drawn = parts_cache[key]
            seen.append(offsets[i] + _draw_arm(
                b, f"{root}/arm", r, parts, idx, key_t, per_arm,
                tint=colour if layout == "overlay" and len(rollouts) > 1 else None))
        ee = np.asarray(r.arrays["ee_position"], dtype=float)
        seen += [offsets[i] + ee, offsets[i] + np.asarray(r.arrays["target_position"], float),
                 offsets[i][None, :]]
        scale = _scale(r)
        b.set_object(f"{root}/path", b.line(ee[path_indices(t, instants)], _hex(colour)))
        b.set_object(f"{root}/tool", b.g.triad(0.8 * scale))
        b.animate(f"{root}/tool", key_t, ee[idx],
                  _continuous(_wxyz_to_xyzw(np.asarray(r.arrays["ee_quaternion"])[idx])))
        b.set_object(f"{root}/target", b.g.triad(1.5 * scale))
        target_p = np.asarray(r.arrays["target_position"], dtype=float)
        b.animate(f"{root}/target", key_t, target_p[idx],
                  _continuous(_wxyz_to_xyzw(np.asarray(r.arrays["target_quaternion"])[idx])))
        b.set_object(f"{root}/target/centre", b.g.Mesh(b.g.Sphere(0.1 * scale),
                                                         b.material(0x222222)))
        demos = 0
        if dataset is not None and (layout == "side" or i == 0):
            demos = _draw_demos(b, f"{root}/target/demonstrations", dataset)
        _draw_events(b, f"{root}/events", r, events, key_t, t0, scale)
        summary = r.attrs.get("summary") if isinstance(r.attrs.get("summary"), Mapping) else {}
        meta_rollouts.append({
            "label": r.label, "colour": colour, "path": root, "offset": offsets[i].tolist(),
            "robot": robot_label(r.attrs.get("robot")), "drawn": drawn,
            "frames": len(idx), "samples": len(t), "duration": float(key_t[-1]), "t0": t0,
            "converged": summary.get("converged"), "outcome": summary.get("outcome"),
            "final_position_error_m": summary.get("final_position_error_m"),
            "events": [{**e, "colour": EVENT_COLOURS.get(e["type"], "#000000")}
                       for e in events],
            "demonstrations": demos,
        })
    b.commands.append({"type": "set_animation", "path": "",
                       "animations": b.clips, "options": {"play": True, "repetitions": 1}})
    points = np.vstack(seen)
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.2)
    eye = centre + np.array([1.25, -1.05, 0.75]) * radius
    _draw_floor(b, lo, hi)
    for default in ("/Grid", "/Axes"):  # meshcat's: a 20 m grid on z = 0, 0.5 m axes
        b.set_property(default, "visible", False)
    meta = {"format": "dsmp-replay", "fps": fps, "layout": layout, "duration": duration,
            "frames": total_frames, "spacing": spacing, "rollouts": meta_rollouts,
            "camera": {"target": centre.tolist(), "eye": eye.tolist()},
            "dataset": None if dataset is None else len(dataset.demos)}
    return Scene(commands=b.commands, meta=meta)


def _translation(p: Sequence[float] | Array) -> Array:
    m = np.eye(4)
    m[:3, 3] = np.asarray(p, dtype=float)
    return m


def _scale(r: ReplayRollout) -> float:
    """A length for triads and markers: 10 % of the path's extent, within 3-10 cm."""
    ee = np.asarray(r.arrays["ee_position"], dtype=float)
    return float(np.clip(0.1 * float(np.max(np.ptp(ee, axis=0))), 0.03, 0.1))


def _draw_arm(b: _Builder, base: str, r: ReplayRollout, parts: list[Part], idx: Array,
              key_t: Array, triangle_budget: int, tint: str | None) -> Array:
    """One node per joint, animated with ``oMi``; the parts under their joint's node.
    Returns the joints' positions over the frames (for the view)."""
    robot = r.robot
    assert robot is not None
    q = np.asarray(r.arrays["q"], dtype=float)
    mesh_triangles = sum(len(p.faces) for p in parts if p.faces is not None)
    opacity = 0.55 if tint else 1.0
    for k, part in enumerate(parts):
        colour = _hex(tint) if tint else _rgb(part.colour)
        if part.faces is not None and part.vertices is not None:
            share = max(200, int(triangle_budget * len(part.faces) / max(mesh_triangles, 1)))
            key = (id(part), share)
            if key not in b.simplified:  # once for all the rollouts of one arm
                b.simplified[key] = simplify_mesh(part.vertices, part.faces, share)
            v, f = b.simplified[key]
            obj = b.mesh(v, f, colour, opacity * part.colour[3])
        else:
            obj = _primitive(b, part, colour, opacity * part.colour[3])
        path = f"{base}/j{part.joint}/part{k}"
        b.set_object(path, obj)
        b.set_transform(path, part.placement)
    joints = sorted({p.joint for p in parts})
    placements = [joint_placements(robot, q[i]) for i in idx]
    for j in joints:
        m = np.array([p[j] for p in placements])
        if j == 0:  # the world: fixed
            b.set_transform(f"{base}/j0", m[0])
            continue
        b.animate(f"{base}/j{j}", key_t, m[:, :3, 3], _matrix_to_xyzw(m[:, :3, :3]))
    return np.array([p[j][:3, 3] for p in placements for j in range(len(p))])


def _draw_floor(b: _Builder, lo: Array, hi: Array) -> None:
    """A grid of 10 cm squares under the scene, on z = 0 or below the lowest joint (the
    kinematic simulator has no floor; meshcat's own grid is faint up close)."""
    step, z = 0.1, min(0.0, float(lo[2]) - 0.01)
    x0, y0 = (math.floor(v / step - 2) * step for v in lo[:2])
    x1, y1 = (math.ceil(v / step + 2) * step for v in hi[:2])
    xs, ys = np.arange(x0, x1 + step / 2, step), np.arange(y0, y1 + step / 2, step)
    lines = [[(x, y0, z), (x, y1, z)] for x in xs] + [[(x0, y, z), (x1, y, z)] for y in ys]
    b.set_object("/dsmp/floor", b.line(np.array(lines).reshape(-1, 3), 0x9a9a9a,
                                       segments=True))


def _draw_demos(b: _Builder, base: str, dataset: Dataset) -> int:
    n = 0
    for k, demo in enumerate(dataset.demos):
        if demo.position is None:
            continue
        p = np.asarray(demo.position, dtype=float)
        if p.ndim != 2 or len(p) < 2:
            continue
        if p.shape[1] == 2:
            p = np.column_stack([p, np.zeros(len(p))])
        b.set_object(f"{base}/demo{k}", b.line(p[_strided(len(p))], _hex(DEMO_COLOUR)))
        n += 1
    return n


def _draw_events(b: _Builder, base: str, r: ReplayRollout, events: list[dict[str, Any]],
                 key_t: Array, t0: float, scale: float) -> None:
    """Markers where each event happened and a sphere on the hand while it acts."""
    t = np.asarray(r.arrays["time"], dtype=float)
    ee = np.asarray(r.arrays["ee_position"], dtype=float)
    target = np.asarray(r.arrays["target_position"], dtype=float)
    n = len(t)
    for k, e in enumerate(events):
        colour = _hex(EVENT_COLOURS.get(e["type"], "#000000"))
        i = int(np.clip(np.searchsorted(t, e["start"]), 0, n - 1))
        path = f"{base}/e{k}"
        if e["end"] is None:
            before, after = ee[max(i - 1, 0)], ee[min(i + 1, n - 1)]
            if e["type"] == "target_shift":
                before, after = target[max(i - 1, 0)], target[min(i + 1, n - 1)]
            b.set_object(f"{path}/mark", b.g.Mesh(b.g.Sphere(0.12 * scale),
                                                   b.material(colour)))
            b.set_transform(f"{path}/mark", _translation(before))
            span = float(np.linalg.norm(after - before))
            if span > 1e-4:
                b.set_object(f"{path}/arrow", b.line(np.vstack([before, after]), colour))
                head = min(0.3 * scale, 0.5 * span)  # a cone at the hand after the event
                tip = _segment(after - head * (after - before) / span, after)
                if tip is not None:
                    b.set_object(f"{path}/head", b.g.Mesh(
                        b.g.Cylinder(head, radiusTop=0.0, radiusBottom=0.35 * head),
                        b.material(colour)))
                    b.set_transform(f"{path}/head", tip)
            end = e["start"] + FLASH_SECONDS
        else:
            j = int(np.clip(np.searchsorted(t, e["end"]), i, n - 1))
            stretch = ee[i:j + 1]
            if len(stretch) >= 2:
                b.set_object(f"{path}/stretch", b.line(stretch[_strided(len(stretch))],
                                                       colour))
            b.set_object(f"{path}/mark", b.g.Mesh(b.g.Sphere(0.12 * scale),
                                                   b.material(colour)))
            b.set_transform(f"{path}/mark", _translation(ee[i]))
            end = e["end"]
        # the sphere on the hand, shown (scale 1) while the event acts, else scale ~0
        b.set_object(f"{path}/active", b.g.Mesh(b.g.Sphere(0.4 * scale),
                                                b.material(colour, 0.5)))
        s0, s1 = e["start"] - t0, max(end, e["start"] + 1e-3) - t0
        times = np.array([0.0, max(s0 - 1e-3, 0.0), s0, s1, s1 + 1e-3, max(key_t[-1], s1 + 2e-3)])
        tiny, one = [1e-6] * 3, [1.0] * 3
        scales = np.array([tiny, tiny, one, one, tiny, tiny])
        idx = np.clip(np.searchsorted(t, times + t0), 0, n - 1)
        b.animate(f"{path}/active", times, ee[idx], scales=scales)


# ---------------------------------------------------------------------------------------------
# The page
# ---------------------------------------------------------------------------------------------

def encode_commands(scene: Scene) -> list[str]:
    """Each command packed as meshcat's viewer reads it (msgpack), in base64."""
    _, _, umsgpack = meshcat_modules()
    return [base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in scene.commands]


def _json_script(value: Any) -> str:
    """JSON safe inside a ``<script>`` element."""
    return json.dumps(value, separators=(",", ":")).replace("</", "<\\/")


PAGE_STYLE = """
html, body { margin: 0; height: 100%; overflow: hidden; font: 13px system-ui, sans-serif; }
#meshcat-pane { position: absolute; inset: 0 0 46px 0; }
#dsmp-panel { position: absolute; left: 8px; top: 8px; max-width: 360px; max-height: 70%;
  overflow: auto; background: rgba(255,255,255,.9); border: 1px solid #ccc; border-radius: 4px;
  padding: 6px 10px; }
#dsmp-panel h1 { font-size: 14px; margin: 2px 0 4px; cursor: pointer; }
#dsmp-panel.folded > :not(h1) { display: none; }
#dsmp-panel .roll { margin: 6px 0 2px; } #dsmp-panel .sw { display: inline-block; width: 12px;
  height: 12px; border-radius: 2px; vertical-align: -2px; margin-right: 4px; }
#dsmp-panel .ev { cursor: pointer; margin-left: 16px; } #dsmp-panel .ev:hover { text-decoration:
  underline; } #dsmp-panel .fail { color: #cf222e; } #dsmp-panel .ok { color: #1a7f37; }
#dsmp-panel .note { color: #555; margin-top: 6px; }
#dsmp-bar { position: absolute; left: 0; right: 0; bottom: 0; height: 46px; display: flex;
  align-items: center; gap: 10px; padding: 0 12px; background: #f3f3f3; border-top: 1px solid
  #ccc; box-sizing: border-box; }
#dsmp-slider { flex: 1; } #dsmp-time { font-variant-numeric: tabular-nums; min-width: 12em; }
#dsmp-play { width: 5em; }
"""

PAGE_SCRIPT = """
(function () {
  var meta = JSON.parse(document.getElementById("dsmp-replay").textContent);
  var blobs = JSON.parse(document.getElementById("dsmp-commands").textContent);
  var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  blobs.forEach(function (b64) {
    var raw = atob(b64), bytes = new Uint8Array(raw.length);
    for (var i = 0; i < raw.length; i++) bytes[i] = raw.charCodeAt(i);
    viewer.handle_command_bytearray(bytes);
  });
  // the camera (z-up world coordinates; three.js's are y-up: (x, z, -y))
  var c = meta.camera, up = function (p) { return [p[0], p[2], -p[1]]; };
  viewer.camera.position.set.apply(viewer.camera.position, up(c.eye));
  viewer.controls.target.set.apply(viewer.controls.target, up(c.target));
  viewer.controls.update();
  var animator = viewer.animator;
  animator.pause();
  var slider = document.getElementById("dsmp-slider"), label = document.getElementById("dsmp-time");
  var button = document.getElementById("dsmp-play"), speed = document.getElementById("dsmp-speed");
  slider.max = meta.duration; slider.step = 1 / meta.fps;
  var state = {t: 0, playing: false, last: null};
  function show() {
    slider.value = state.t;
    label.textContent = "t = " + state.t.toFixed(2) + " s / " + meta.duration.toFixed(2) + " s";
    button.textContent = state.playing ? "pause" : "play";
  }
  function seek(t) {
    state.t = Math.max(0, Math.min(meta.duration, t));
    animator.seek(state.t);
    animator.display_progress(state.t);
    show();
  }
  function play() {
    if (state.t >= meta.duration) seek(0);
    state.playing = true; state.last = null; show();
  }
  function pause() { state.playing = false; show(); }
  button.onclick = function () { state.playing ? pause() : play(); };
  slider.oninput = function () { pause(); seek(parseFloat(slider.value)); };
  function tick(now) {
    if (!state.playing && animator.playing) {  // meshcat's own controls (at the right) play
      state.t = animator.time; show();
    }
    if (state.playing) {
      if (state.last !== null) {
        var t = state.t + (now - state.last) / 1000 * parseFloat(speed.value);
        seek(t);
        if (t >= meta.duration) pause();
      }
      state.last = now;
    }
    requestAnimationFrame(tick);
  }
  document.addEventListener("keydown", function (e) {  // space: play / pause
    if (e.code === "Space" && e.target.tagName !== "INPUT" && e.target.tagName !== "SELECT") {
      e.preventDefault(); state.playing ? pause() : play();
    }
  });
  document.querySelector("#dsmp-panel h1").onclick = function () {  // fold the panel
    document.getElementById("dsmp-panel").classList.toggle("folded");
  };
  document.querySelectorAll("#dsmp-panel .ev").forEach(function (el) {
    el.onclick = function () { pause(); seek(parseFloat(el.dataset.t)); };
  });
  window.dsmpReplay = {viewer: viewer, meta: meta, seek: seek, play: play, pause: pause,
    state: state,
    position: function (path) {
      var node = viewer.scene_tree.find(path.split("/").filter(Boolean));
      node.object.updateMatrixWorld(true);
      var e = node.object.matrixWorld.elements;  // three.js is y-up: back to z-up
      return [e[12], -e[14], e[13]];
    }};
  // #t=SECONDS opens paused there; #probe=MS writes the state after MS ms into a pre
  // element, id dsmp-probe (JSON: time, playing, each rollout's tool position) for checks
  var hash = new URLSearchParams(location.hash.slice(1));
  seek(hash.has("t") ? parseFloat(hash.get("t")) : 0);
  if (!hash.has("t")) play();
  requestAnimationFrame(tick);
  if (hash.has("probe")) {
    setTimeout(function () {
      var out = {t: state.t, playing: state.playing, tools: meta.rollouts.map(function (r) {
        return window.dsmpReplay.position(r.path + "/tool"); })};
      var pre = document.createElement("pre");
      pre.id = "dsmp-probe"; pre.textContent = JSON.stringify(out);
      document.body.appendChild(pre);
    }, parseFloat(hash.get("probe")) || 1000);
  }
})();
"""


def _panel(meta: Mapping[str, Any], title: str) -> str:
    rows = []
    for r in meta["rollouts"]:
        ok = r.get("converged")
        outcome = ("" if ok is None else '<span class="ok">converged</span>' if ok else
                   f'<span class="fail">{html.escape(str(r.get("outcome") or "not converged"))}'
                   "</span>")
        error = r.get("final_position_error_m")
        error_text = (f", final {1e3 * error:.3g} mm" if isinstance(error, int | float) and
                      1e3 * error < 1000 else f", final {error:.3g} m" if isinstance(
                          error, int | float) else "")
        rows.append(f'<div class="roll"><span class="sw" style="background:{r["colour"]}">'
                    f"</span><b>{html.escape(r['label'])}</b><br>"
                    f"{html.escape(r['robot'])} ({html.escape(r['drawn'])}), "
                    f"{r['duration']:.2f} s, {r['frames']} frames: {outcome}"
                    f"{html.escape(error_text)}</div>")
        for e in r["events"]:
            when = (f"{e['start']:.2f} s" if e["end"] is None
                    else f"{e['start']:.2f}-{e['end']:.2f} s")
            rows.append(f'<div class="ev" data-t="{e["start"] - r["t0"]:.6f}"><span class="sw" '
                        f'style="background:{e["colour"]}"></span>{html.escape(e["type"])} '
                        f"{html.escape(e['size'])} at {when}</div>")
    demos = (f"; grey: the {meta['dataset']} demonstrations (in the target frame)"
             if meta.get("dataset") else "")
    note = ("Drag to orbit, scroll to zoom, right-drag to pan; space plays and pauses. Large "
            f"triad: the target; small: the end effector; coloured line: the reproduced path"
            f"{demos}. Click an event to go there, the title to fold this panel; the controls "
            "at the right hide parts of the scene.")
    return (f"<h1>{html.escape(title)}</h1>{''.join(rows)}"
            f'<div class="note">{html.escape(note)}</div>')


def page_html(scene: Scene, title: str = "dsmp replay") -> str:
    """The whole page: meshcat's viewer script, the scene, the panel and the time bar."""
    blobs = encode_commands(scene)
    script = meshcat_script().replace("</script", "<\\/script")
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f"<title>{html.escape(title)}</title><style>{PAGE_STYLE}</style></head><body>\n"
        '<div id="meshcat-pane"></div>\n'
        f'<div id="dsmp-panel">{_panel(scene.meta, title)}</div>\n'
        '<div id="dsmp-bar"><button id="dsmp-play">play</button>'
        '<input id="dsmp-slider" type="range" min="0" value="0">'
        '<span id="dsmp-time"></span><label>speed <select id="dsmp-speed">'
        '<option value="0.25">0.25x</option><option value="0.5">0.5x</option>'
        '<option value="1" selected>1x</option><option value="2">2x</option></select>'
        "</label></div>\n"
        f'<script type="application/json" id="dsmp-replay">{_json_script(scene.meta)}</script>\n'
        f'<script type="application/json" id="dsmp-commands">{_json_script(blobs)}</script>\n'
        f"<script>{script}</script>\n<script>{PAGE_SCRIPT}</script>\n</body></html>\n")


def replay_html(rollouts: Sequence[ReplayRollout], dataset: Dataset | None = None,
                fps: float = DEFAULT_FPS, layout: str = "side", title: str = "dsmp replay",
                triangle_budget: int = TRIANGLE_BUDGET) -> str:
    """One self-contained HTML page replaying ``rollouts`` (see the module's docstring)."""
    meshcat_modules()
    return page_html(build_scene(rollouts, dataset, fps, layout, triangle_budget), title)


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------

def rollout_robot(attrs: Mapping[str, Any], nq: int, path: str | Path,
                  urdf: str | None = None) -> Robot | None:
    """The arm a rollout was reproduced on (``None``: the ideal end effector).  A robot the
    registry names is loaded by name; a URDF path recorded in the rollout is never opened by
    itself: ``urdf`` (the user's ``--robot-urdf``) is loaded instead.  A robot that cannot be
    found or does not match the rollout's joints raises :class:`DsmpError` naming ``path``."""
    from dsmp.robots import is_named_robot, load_robot
    from dsmp.sim.reproduce import IDEAL_NAMES

    robot = str(attrs.get("robot", ""))
    frame = attrs.get("ee_frame")
    frame = frame if isinstance(frame, str) and frame not in ("", "-") else None
    if robot in IDEAL_NAMES:
        return None
    if not is_named_robot(robot):
        if urdf is None:
            raise DsmpError(f"was reproduced on robot {robot!r}, not one dsmp names; a URDF "
                            "path recorded in a rollout is not opened by itself: give "
                            "--robot-urdf FILE.urdf", path)
        robot = urdf
    try:
        arm = load_robot(robot, frame)
    except (DsmpError, ValueError) as exc:
        reason = exc.message if isinstance(exc, DsmpError) else str(exc)
        raise DsmpError(f"its robot {robot!r} could not be loaded ({reason}); give "
                        "--robot-urdf FILE.urdf with the arm it was reproduced on", path) from None
    if arm.nq != nq:
        raise DsmpError(f"its q has {nq} columns but robot {robot!r} has nq = {arm.nq}; give "
                        "--robot-urdf with the arm it was reproduced on", path)
    return arm


def rollout_files(paths: Sequence[str | Path]) -> list[Path]:
    """The rollout files ``paths`` name: files as given, a folder (a sweep written by
    ``dsmp reproduce --starts``) as its ``*.h5`` files in name order."""
    from dsmp.formats.files import regular_input

    out: list[Path] = []
    for p in paths:
        path = Path(p)
        if path.is_dir():
            found = sorted(f for f in path.glob("*.h5") if f.is_file())
            if not found:
                raise DsmpError("is a folder without rollout files (*.h5); give rollout files "
                                "or the folder dsmp reproduce --starts wrote", path)
            out += found
        elif not path.exists() and not path.is_symlink():
            raise DsmpError("no such file; give a rollout file written by dsmp reproduce, or "
                            "the folder of a sweep", path)
        else:
            out.append(regular_input(path, "a rollout file"))
    return out


def read_replay_rollout(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """``read_rollout`` with a message naming the fix for a file that is not a rollout."""
    from dsmp.formats.hdf5 import open_hdf5, reader
    from dsmp.formats.rollout import FORMAT, read_rollout

    def checked(p: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        with open_hdf5(p) as f:
            fmt = f.attrs.get("format")
        if isinstance(fmt, bytes):
            fmt = fmt.decode(errors="replace")
        if fmt != FORMAT:
            what = (f"a {fmt} file" if isinstance(fmt, str) and fmt.startswith("dsmp-")
                    else "an HDF5 file but not a dsmp file (no dsmp 'format' attribute)")
            raise DsmpError(f"is {what}, not a rollout; give a file written by dsmp reproduce",
                            p)
        return read_rollout(p)

    return reader(checked)(path)


def load_replay(paths: Sequence[str | Path], robot_urdf: str | None = None
                ) -> list[ReplayRollout]:
    """The rollouts of ``paths`` (files or sweep folders) with their arms, each labelled by
    its folder and file name (``katana_brick/rollout.h5``)."""
    files = rollout_files(paths)
    arms: dict[tuple[str, Any], Robot | None] = {}
    out = []
    for f in files:
        arrays, attrs = read_replay_rollout(f)
        key = (str(attrs.get("robot", "")), attrs.get("ee_frame"))
        nq = int(np.asarray(arrays["q"]).shape[1])
        if key not in arms:
            arms[key] = rollout_robot(attrs, nq, f, robot_urdf)
        elif arms[key] is not None and arms[key].nq != nq:  # type: ignore[union-attr]
            rollout_robot(attrs, nq, f, robot_urdf)  # raises the mismatch for this file
        label = f"{f.parent.name}/{f.name}" if f.parent.name else f.name
        out.append(ReplayRollout(label, arrays, attrs, arms[key]))
    return out
