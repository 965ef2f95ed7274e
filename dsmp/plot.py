"""Figures of a task (after the paper's Fig. 3-7), written as PNG files.

* :func:`plot_paths_3d`     demonstrations and reproductions in 3-D, with orientation triads;
* :func:`plot_phase`        each state variable against its derivative: data, GMM, GMR;
* :func:`plot_streamlines`  the position DS on the coordinate planes through the attractor;
* :func:`plot_joints`       joint trajectories of a rollout against their limits;
* :func:`plot_timeline`     position and orientation error of a rollout, events marked.

Rendering uses :class:`matplotlib.figure.Figure` with the Agg canvas directly: no pyplot, no
global backend switch, no interactive state.  Every figure has the same size
(:data:`FIGSIZE` inches at :data:`DPI`, i.e. :data:`WIDTH_PX` x :data:`HEIGHT_PX` pixels) and is
drawn under matplotlib's default style whatever the user's ``matplotlibrc`` says, so the same
inputs give the same bytes with one matplotlib version.  Each function writes one PNG
atomically (a temporary file beside the output, renamed over it only on success) and returns
its path.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse, Rectangle
from matplotlib.style import context as style_context
from matplotlib.transforms import blended_transform_factory
from mpl_toolkits.mplot3d.art3d import Line3DCollection

from dsmp.boxes import scaled_box
from dsmp.control.ik import JointSpace
from dsmp.formats.dataset import Dataset
from dsmp.formats.files import atomic_output
from dsmp.policy import VARIABLES, DynamicalSystem, Policy
from dsmp.robots.registry import robot_label
from dsmp.rotations import Array, quat_to_matrix, rotvec_to_quat
from dsmp.sim.loop import LoopOptions
from dsmp.validation import counted

FIGSIZE = (12.0, 7.0)  # inches, every figure
DPI = 100
WIDTH_PX = round(FIGSIZE[0] * DPI)
HEIGHT_PX = round(FIGSIZE[1] * DPI)
TRIADS_PER_PATH = 8
STREAM_GRID = 40  # points per side of each streamline plane
PATH_POINTS = 200  # states of the DS's own motion at which the phase plots query the GMR
DEMO_COLOUR = "0.55"
TRIAD_COLOURS = ("tab:red", "tab:green", "tab:blue")
# reproduction colours: the tab10 ones that are not a triad axis's
PATH_COLOURS = ("tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan",
                "tab:gray")
_DEFAULT_LOOP = LoopOptions()

# state / velocity arrays of a Demonstration per DS representation
_DATA = {
    "cartesian": ("position", "velocity"),
    "rotvec": ("rotvec", "rotvec_velocity"),
    "axis-angle": ("axis_angle", "axis_angle_velocity"),
}

RolloutData = tuple[Mapping[str, np.ndarray], Mapping[str, Any]]


@dataclass(frozen=True)
class EventMark:
    """One applied event as drawn on a time axis.

    ``end`` is ``None`` for an instant (a vertical line at ``start``); otherwise the event is
    shaded over ``[start, end]``, its duration clipped to the rollout.
    """

    type: str
    start: float  # s, when the loop applied it
    end: float | None = None
    size: str = ""  # how big, for the label (event_size)

    @property
    def is_span(self) -> bool:
        return self.end is not None


@dataclass(frozen=True)
class PlotResult:
    """The PNG written and the event marks drawn on it."""

    path: Path
    marks: tuple[EventMark, ...] = ()


# -- figure plumbing ------------------------------------------------------------------------

@contextlib.contextmanager
def _style() -> Iterator[None]:
    """Matplotlib's default style (ignoring the user's rc) plus a few house settings; no text
    is parsed as mathtext (names of files, robots and joints are drawn as they are, ``$``
    included)."""
    with style_context("default"), style_context({
        "font.size": 9, "axes.titlesize": 10, "legend.fontsize": 8,
        "savefig.facecolor": "white", "figure.facecolor": "white", "text.parse_math": False,
    }):
        yield


def _plain_log_ticks(axis: Any, label_2_and_5: bool = False) -> None:
    """Log-axis tick labels as plain numbers (``0.01``, ``10``): matplotlib's default ones
    are mathtext, which the figures do not parse (``text.parse_math`` off, so names holding
    ``$`` are drawn as they are); ``label_2_and_5`` also labels the minor ticks at 2 and 5
    times a power of ten (for an axis spanning a decade or two)."""
    from matplotlib.ticker import FuncFormatter, NullFormatter

    def minor(value: float, _pos: int) -> str:
        mantissa = value / 10.0 ** math.floor(math.log10(value) + 1e-9)
        return f"{value:g}" if any(abs(mantissa - m) < 1e-6 for m in (2.0, 5.0)) else ""

    axis.set_major_formatter(FuncFormatter(lambda value, _pos: f"{value:g}"))
    axis.set_minor_formatter(FuncFormatter(minor) if label_2_and_5 else NullFormatter())


def _log_span(values: Sequence[float], tolerance: float) -> tuple[float, float]:
    """Log-axis limits holding ``values`` and at least a third to three times ``tolerance``
    (so that the axis shows where each value is against it, with ticks to read it by)."""
    finite = [v for v in values if math.isfinite(v) and v > 0]
    low = min([*finite, tolerance / 3.0])
    high = max([*finite, tolerance * 3.0])
    return low / 1.3, high * 1.3


def rollout_label(index: int, attrs: Mapping[str, Any]) -> tuple[str, bool]:
    """A rollout for a legend, and whether it failed: what was done to it and where,
    ``reproduction 2: push, katana`` (``unperturbed``; the ideal end effector by that name),
    a failed one's outcome after it (``...: joint_stop``)."""
    scenario = attrs.get("scenario")
    name = scenario.get("name") if isinstance(scenario, Mapping) else None
    robot = robot_label(attrs.get("robot"))
    where = "ideal end effector" if robot == "none" else robot
    label = f"reproduction {index + 1}: {name or 'unperturbed'}, {where}"
    summary = attrs.get("summary") if isinstance(attrs.get("summary"), Mapping) else {}
    failed = summary.get("converged") is False
    if failed:
        label += f": {summary.get('outcome', 'did not converge')}"
    return label, failed


def new_figure() -> Figure:
    """An empty figure of the fixed size, on its own Agg canvas (no pyplot)."""
    fig = Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as a PNG atomically to ``path``; return the path."""
    out = Path(path)
    with atomic_output(out) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    return out


def png_stats(path: str | Path) -> tuple[int, int, float]:
    """``(width, height, standard deviation of the RGB values in [0, 1])`` of a PNG."""
    from matplotlib.image import imread

    raw = np.asarray(imread(Path(path), format="png"))
    image = raw / np.iinfo(raw.dtype).max if raw.dtype.kind in "ui" else raw.astype(float)
    rgb = image[..., :3] if image.ndim == 3 else image
    return int(image.shape[1]), int(image.shape[0]), float(rgb.std())


def _system(policy: Policy, system: str) -> DynamicalSystem:
    if system not in ("position", "orientation"):
        raise ValueError(f"unknown system {system!r}; use 'position' or 'orientation'")
    ds = getattr(policy, system)
    if ds is None:
        have = ", ".join(d.name for d in policy.systems) or "none"
        raise ValueError(f"the policy has no {system} DS (it has: {have}); fit one with "
                         f"dsmp fit --only both or --only {system}")
    return ds


# The unit of each state of a representation (and /s for its rate): dsmp's files are SI.
STATE_UNITS = {"cartesian": ["m"] * 3, "cartesian2": ["m"] * 2, "rotvec": ["rad"] * 3,
               "axis-angle": ["-", "-", "-", "rad"]}


def _variable_names(ds: DynamicalSystem) -> tuple[list[str], list[str]]:
    """Axis labels of the states and their rates, with units (``x (m)``, ``x_dot (m/s)``)."""
    key = "cartesian2" if ds.representation == "cartesian" and ds.dim == 2 else ds.representation
    states, rates = VARIABLES.get(key, ([], []))
    units = STATE_UNITS.get(key, [])
    if len(states) != ds.dim or len(units) != ds.dim:
        states = [f"s{i}" for i in range(ds.dim)]
        rates = [f"{s}_dot" for s in states]
        units = ["data units"] * ds.dim
    rate_units = ["1/s" if u == "-" else f"{u}/s" for u in units]
    return ([f"{n} ({u})" for n, u in zip(states, units, strict=True)],
            [f"{n} ({u})" for n, u in zip(rates, rate_units, strict=True)])


def _demo_data(dataset: Dataset, ds: DynamicalSystem) -> list[tuple[Array, Array]]:
    """``(states, velocities)`` of every demonstration in the DS's state space."""
    state_key, rate_key = _DATA[ds.representation]
    out = []
    for demo in dataset.demos:
        states, rates = getattr(demo, state_key), getattr(demo, rate_key)
        if states is None or rates is None:
            raise ValueError(f"demonstration '{demo.name}' has no {state_key} data for the "
                             f"{ds.name} DS ({ds.representation})")
        if states.shape[1] != ds.dim:
            raise ValueError(f"demonstration '{demo.name}' has {states.shape[1]}-D {state_key} "
                             f"but the {ds.name} DS is {ds.dim}-D: model and dataset differ")
        out.append((states, rates))
    return out


def _reproduced_path(ds: DynamicalSystem, states: Sequence[Array], duration: float,
                     n: int = PATH_POINTS) -> Array:
    """The DS's own motion from the demonstrations' mean start over 1.5x their mean duration
    (RK4, ``n`` steps): a path along which the GMR and its output vary smoothly, unlike the
    averaged demonstration, which no DS follows.  Cut where it first leaves the data's box
    grown by half its size on each side (a DS without a stability repair may run away)."""
    path = ds.integrate(np.mean([s[0] for s in states], axis=0), 1.5 * duration / n, n,
                        method="rk4")
    data = np.vstack(states)
    lo, hi = data.min(axis=0), data.max(axis=0)
    pad = 0.5 * (hi - lo)
    inside = np.all(np.isfinite(path) & (path >= lo - pad) & (path <= hi + pad), axis=1)
    end = len(path) if inside.all() else max(2, int(np.argmin(inside)))
    return path[:end]


def _rollout_rotation(arrays: Mapping[str, np.ndarray]) -> Array | None:
    r = arrays.get("rel_rotvec")
    return None if r is None else quat_to_matrix(rotvec_to_quat(np.asarray(r, float)))


# -- 1. paths in 3-D ------------------------------------------------------------------------

def plot_paths_3d(dataset: Dataset, rollouts: Sequence[RolloutData], path: str | Path) -> Path:
    """Demonstrations (thin grey) and reproductions (coloured) in the target frame, in 3-D.

    Small RGB triads (the end effector's x, y, z axes from the relative orientation) are drawn
    at :data:`TRIADS_PER_PATH` points along each path, starts are circled and the target (the
    origin, the attractor) is a black star.  2-D positions are drawn in the ``z = 0`` plane.
    ``rollouts`` are ``(arrays, attrs)`` pairs as returned by ``read_rollout`` (may be empty).
    """
    if not dataset.position_dim:
        raise ValueError("the dataset has no positions to draw (position_dim 0)")
    if dataset.position_dim == 2:
        return _plot_paths_planar(dataset, rollouts, path)
    demo_paths = [_pad3(np.asarray(d.position, float)) for d in dataset.demos]
    demo_rot = [None if d.quaternion is None else quat_to_matrix(d.quaternion)
                for d in dataset.demos]
    roll_paths = [np.asarray(a["rel_position"], float) for a, _ in rollouts]
    roll_rot = [_rollout_rotation(a) for a, _ in rollouts]
    everything = np.vstack([*demo_paths, *roll_paths, np.zeros((1, 3))])
    extent = float(np.max(everything.max(axis=0) - everything.min(axis=0)))
    length = 0.07 * max(extent, 1e-9)
    segments: list[list[Array]] = [[], [], []]
    with _style():
        fig = new_figure()
        ax = fig.add_subplot(projection="3d")
        for i, (p, rot) in enumerate(zip(demo_paths, demo_rot, strict=True)):
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color=DEMO_COLOUR, lw=0.8,
                    label="demonstrations" if i == 0 else None)
            _collect_triads(segments, p, rot, length)
        for i, ((_, attrs), p, rot) in enumerate(zip(rollouts, roll_paths, roll_rot,
                                                     strict=True)):
            colour = PATH_COLOURS[i % len(PATH_COLOURS)]
            label, failed = rollout_label(i, attrs)
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color=colour, lw=1.6, ls="--" if failed else "-",
                    label=label)
            _collect_triads(segments, p, rot, length)
        starts = np.array([p[0] for p in [*demo_paths, *roll_paths]])
        ax.scatter(starts[:, 0], starts[:, 1], starts[:, 2], s=40, facecolors="gold",
                   edgecolors="k", depthshade=False, label="starts", zorder=5)
        ax.scatter([0.0], [0.0], [0.0], marker="*", s=160, color="k", depthshade=False,
                   label="target", zorder=6)
        for axis_segments, colour in zip(segments, TRIAD_COLOURS, strict=True):
            if axis_segments:
                ax.add_collection3d(Line3DCollection(axis_segments, colors=colour,
                                                     linewidths=1.2))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_aspect("equal")
        ax.view_init(elev=25.0, azim=-60.0)
        ax.set_title(f"{counted(len(demo_paths), 'demonstration')}, "
                     f"{counted(len(roll_paths), 'reproduction')} "
                     "(target frame; triads: end-effector x y z = R G B)")
        ax.legend(loc="upper left")
        return save_figure(fig, path)


def _plot_paths_planar(dataset: Dataset, rollouts: Sequence[RolloutData],
                       path: str | Path) -> Path:
    """:func:`plot_paths_3d` of a planar task: its plane, x against y (a rollout of a planar
    model ran on the target frame's x-y plane; its z is left out), the demonstrations'
    samples coloured by time."""
    with _style():
        fig = new_figure()
        ax = fig.add_subplot()
        dots = None
        for i, d in enumerate(dataset.demos):
            p = np.asarray(d.position, float)
            ax.plot(p[:, 0], p[:, 1], color=DEMO_COLOUR, lw=0.8,
                    label="demonstrations" if i == 0 else None)
            # the samples coloured by time: where the demonstration is slow or fast
            dots = ax.scatter(p[:, 0], p[:, 1], c=np.asarray(d.t, float), cmap="viridis",
                              s=6, zorder=3)
        if dots is not None:
            fig.colorbar(dots, ax=ax, label="demonstration time (s)", shrink=0.8)
        starts = [np.asarray(d.position, float)[0] for d in dataset.demos]
        for i, (arrays, attrs) in enumerate(rollouts):
            p = np.asarray(arrays["rel_position"], float)
            label, failed = rollout_label(i, attrs)
            ax.plot(p[:, 0], p[:, 1], color=PATH_COLOURS[i % len(PATH_COLOURS)], lw=1.6,
                    ls="--" if failed else "-", zorder=4, label=label)
            starts.append(p[0, :2])
        xy = np.array(starts)
        ax.scatter(xy[:, 0], xy[:, 1], s=40, facecolors="gold", edgecolors="k",
                   label="starts", zorder=5)
        ax.scatter([0.0], [0.0], marker="*", s=160, color="k", label="target", zorder=6)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{counted(len(dataset.demos), 'demonstration')}, "
                     f"{counted(len(rollouts), 'reproduction')} "
                     "(planar task, target frame)")
        ax.legend(loc="best")
        return save_figure(fig, path)


def _pad3(p: Array) -> Array:
    return p if p.shape[1] == 3 else np.hstack([p, np.zeros((len(p), 3 - p.shape[1]))])


def _collect_triads(segments: list[list[Array]], p: Array, rot: Array | None,
                    length: float) -> None:
    if rot is None or len(p) == 0:
        return
    for k in np.unique(np.linspace(0, len(p) - 1, TRIADS_PER_PATH).round().astype(int)):
        for axis in range(3):
            segments[axis].append(np.stack([p[k], p[k] + length * rot[k][:, axis]]))


# -- 2. phase plots -------------------------------------------------------------------------

def plot_phase(dataset: Dataset, policy: Policy, path: str | Path,
               system: str = "position") -> Path:
    """Each state variable of one DS against its derivative, one subplot per dimension.

    Drawn: the demonstration samples (grey dots), every GMM component's 2-D marginal over
    (variable i, velocity i) as 1- and 2-sigma ellipses, and the GMR (Eq. 7) queried along
    the DS's own motion from the demonstrations' mean start (black, with dotted +-1 sigma of
    the conditional covariance); when the DS has a stability repair, the velocity it outputs
    there is dashed red.
    ``system`` is ``"position"`` or ``"orientation"``; a missing DS raises ``ValueError``.
    """
    ds = _system(policy, system)
    data = _demo_data(dataset, ds)
    names, rate_names = _variable_names(ds)
    d = ds.dim
    duration = float(np.mean([demo.t[-1] - demo.t[0] for demo in dataset.demos]))
    motion = _reproduced_path(ds, [s for s, _ in data], duration)
    gmr_mean, gmr_cov = ds.gmr.predict_batch(motion, return_covariance=True)
    gmr_std = np.sqrt(np.maximum(np.diagonal(gmr_cov, axis1=1, axis2=2), 0.0))
    repaired = ds.velocity_batch(motion) if ds.stability != "none" else None
    rows, cols = (2, 2) if d == 4 else (1, d)
    with _style():
        fig = new_figure()
        axes = fig.subplots(rows, cols, squeeze=False).ravel()
        for i, ax in enumerate(axes[:d]):
            for n, (states, rates) in enumerate(data):
                ax.plot(states[:, i], rates[:, i], ".", ms=1.5, color=DEMO_COLOUR,
                        label="demonstrations" if n == 0 else None)
            for k in range(ds.gmr.n_components):
                idx = [i, d + i]
                mean = ds.gmr.means[k, idx]
                cov = ds.gmr.covariances[k][np.ix_(idx, idx)]
                for n_sigma, alpha in ((1.0, 0.35), (2.0, 0.15)):
                    ax.add_patch(_ellipse(mean, cov, n_sigma, alpha,
                                          "GMM 1/2 sigma" if k == 0 and n_sigma == 1 else None))
            x = motion[:, i]
            ax.plot(x, gmr_mean[:, i], color="k", lw=1.6, label="GMR")
            ax.plot(x, gmr_mean[:, i] + gmr_std[:, i], color="k", lw=0.7, ls=":")
            ax.plot(x, gmr_mean[:, i] - gmr_std[:, i], color="k", lw=0.7, ls=":")
            if repaired is not None:
                ax.plot(x, repaired[:, i], color="tab:red", lw=1.2, ls="--",
                        label=f"output ({ds.stability})")
            ax.axhline(0.0, color="0.8", lw=0.6, zorder=0)
            ax.set_xlabel(names[i])
            ax.set_ylabel(rate_names[i])
            ax.set_title(f"{names[i].split(' (')[0]} vs {rate_names[i].split(' (')[0]}")
        for ax in axes[d:]:
            ax.set_visible(False)
        axes[0].legend(loc="best")
        fig.suptitle(f"{ds.name} DS ({ds.representation}, K = {ds.components_label}, "
                     f"stability {ds.stability})")
        return save_figure(fig, path)


def _ellipse(mean: Array, cov: Array, n_sigma: float, alpha: float,
             label: str | None) -> Ellipse:
    values, vectors = np.linalg.eigh(0.5 * (cov + cov.T))
    values = np.maximum(values, 0.0)
    angle = math.degrees(math.atan2(vectors[1, 1], vectors[0, 1]))
    return Ellipse((float(mean[0]), float(mean[1])), width=2 * n_sigma * math.sqrt(values[1]),
                   height=2 * n_sigma * math.sqrt(values[0]), angle=angle,
                   facecolor="tab:blue", edgecolor="tab:blue", alpha=alpha, lw=0.8, label=label)


# -- 3. streamlines -------------------------------------------------------------------------

def plot_streamlines(policy: Policy, path: str | Path, dataset: Dataset | None = None,
                     factor: float = 2.0) -> Path:
    """Streamlines of the position DS on the coordinate planes through the attractor.

    For a 3-D DS: the xy, xz and yz planes, the remaining coordinate held at the attractor's
    (0 in the target frame) and the velocity projected onto the plane; a 2-D DS has the one
    plane.  The field is the DS's output (``velocity_batch``) on a :data:`STREAM_GRID`-square
    grid, coloured by projected speed.  Drawn too: the demonstrations projected (grey), the
    demonstrated bounding box (dotted) and the region of applicability, that box scaled by
    ``factor`` about its centre as in :mod:`dsmp.region` (dashed), and the attractor (star).
    """
    ds = _system(policy, "position")
    if ds.dim not in (2, 3):
        raise ValueError(f"the position DS is {ds.dim}-D; streamlines need 2 or 3 dimensions")
    if not factor > 0:
        raise ValueError(f"factor must be positive, got {factor}")
    demos = [s for s, _ in _demo_data(dataset, ds)] if dataset is not None else []
    names = _variable_names(ds)[0]
    region = scaled_box(ds.bounding_box, factor)
    lo = np.minimum(region[0], ds.attractor)
    hi = np.maximum(region[1], ds.attractor)
    for p in demos:
        lo, hi = np.minimum(lo, p.min(axis=0)), np.maximum(hi, p.max(axis=0))
    margin = 0.05 * (hi - lo)
    lo, hi = lo - margin, hi + margin
    planes = [(0, 1), (0, 2), (1, 2)] if ds.dim == 3 else [(0, 1)]
    fields = [_plane_field(ds, i, j, lo, hi) for i, j in planes]
    speeds = np.concatenate([f[4].ravel() for f in fields])
    positive = speeds[speeds > 0]
    vmax = float(positive.max()) if positive.size else 1.0
    norm = LogNorm(vmin=max(vmax * 1e-3, float(positive.min()) if positive.size else 1e-3),
                   vmax=vmax)
    with _style():
        fig = new_figure()
        axes = fig.subplots(1, len(planes), squeeze=False).ravel()
        stream = None
        for ax, (i, j), (xs, ys, u, v, speed) in zip(axes, planes, fields, strict=True):
            stream = ax.streamplot(xs, ys, u, v, color=np.maximum(speed, norm.vmin), norm=norm,
                                   cmap="viridis", density=1.1, linewidth=0.8, arrowsize=0.8)
            for n, p in enumerate(demos):
                ax.plot(p[:, i], p[:, j], color=DEMO_COLOUR, lw=1.0,
                        label="demonstrations" if n == 0 else None)
                ax.plot(p[0, i], p[0, j], "o", color=DEMO_COLOUR, ms=3)
            for box, style, label in ((ds.bounding_box, ":", "demonstrated box"),
                                      (region, "--", f"region ({factor:g}x box)")):
                ax.add_patch(Rectangle((box[0, i], box[0, j]), box[1, i] - box[0, i],
                                       box[1, j] - box[0, j], fill=False, edgecolor="tab:red",
                                       ls=style, lw=1.1, label=label))
            ax.plot(ds.attractor[i], ds.attractor[j], "*", color="k", ms=11, label="attractor")
            ax.set_xlim(lo[i], hi[i])
            ax.set_ylim(lo[j], hi[j])
            ax.set_xlabel(names[i])
            ax.set_ylabel(names[j])
            short = [n.split(" (")[0] for n in names]
            held = [short[k] for k in range(ds.dim) if k not in (i, j)]
            ax.set_title(f"{short[i]}{short[j]} plane" + (f" ({held[0]} = attractor)"
                                                          if held else ""))
        axes[0].legend(loc="upper left")
        if stream is not None:
            bar = fig.colorbar(stream.lines, ax=list(axes), label="projected speed (m/s)",
                               shrink=0.8)
            _plain_log_ticks(bar.ax.yaxis)
        fig.suptitle(f"position DS streamlines (stability {ds.stability})")
        return save_figure(fig, path)


def _plane_field(ds: DynamicalSystem, i: int, j: int, lo: Array,
                 hi: Array) -> tuple[Array, Array, Array, Array, Array]:
    xs = np.linspace(lo[i], hi[i], STREAM_GRID)
    ys = np.linspace(lo[j], hi[j], STREAM_GRID)
    gx, gy = np.meshgrid(xs, ys)
    states = np.tile(ds.attractor, (gx.size, 1))
    states[:, i] = gx.ravel()
    states[:, j] = gy.ravel()
    vel = np.nan_to_num(ds.velocity_batch(states), nan=0.0, posinf=0.0, neginf=0.0)
    u = vel[:, i].reshape(gx.shape)
    v = vel[:, j].reshape(gx.shape)
    return xs, ys, u, v, np.hypot(u, v)


# -- 4. joints ------------------------------------------------------------------------------

def plot_joints(arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any],
                joint_space: JointSpace | None, path: str | Path, *,
                joint_names: Sequence[str] | None = None,
                theta: Callable[[Array], Array] | None = None,
                units: Sequence[str] | None = None) -> Path:
    """Each joint's position against time, one subplot per joint (velocity coordinate), in
    its unit (``units``: "rad" or "m" per joint, e.g. ``ArmKinematics.units``; rad if none).

    The lower and upper limits of bounded joints are dashed red lines (none for continuous
    joints, none at all when ``joint_space`` is ``None``); applied events are dotted vertical
    lines.  Joint positions are ``theta(q)`` per recorded ``q`` (e.g. ``ArmKinematics.theta``);
    without ``theta``, ``q`` itself, which is right when ``q`` has one entry per velocity
    coordinate (no continuous joints).  A rollout of robot ``'none'`` has no joints: its ``q``
    is the end-effector pose, and it raises ``ValueError``.
    """
    robot = str(attrs.get("robot", ""))
    if robot == "none":
        raise ValueError("robot 'none' (the ideal end effector) has no joints to plot: its q "
                         "is the end-effector pose [p; quat]")
    q = np.asarray(arrays["q"], float)
    t = np.asarray(arrays["time"], float)
    nv = np.asarray(arrays["v"]).shape[1] if "v" in arrays else q.shape[1]
    if theta is not None:
        joints = np.array([theta(row) for row in q])
    elif q.shape[1] == nv:
        joints = q
    else:
        raise ValueError(f"q has {q.shape[1]} entries but the robot has {nv} velocity "
                         "coordinates (continuous joints); pass theta=ArmKinematics(...).theta")
    n = joints.shape[1]
    if joint_space is not None and len(joint_space.lower) != n:
        raise ValueError(f"the joint space has {len(joint_space.lower)} joints, the rollout "
                         f"{n}: they are not of the same robot")
    if joint_names is not None and len(joint_names) != n:
        raise ValueError(f"{len(joint_names)} joint names for {n} joints")
    names = list(joint_names) if joint_names is not None else [f"joint {k}" for k in range(n)]
    marks = event_marks(attrs, float(t[-1]) if len(t) else 0.0)
    rows = 1 if n <= 3 else 2
    cols = math.ceil(n / rows)
    with _style():
        fig = new_figure()
        axes = fig.subplots(rows, cols, squeeze=False, sharex=True).ravel()
        for k, ax in enumerate(axes[:n]):
            ax.plot(t, joints[:, k], color="C0", lw=1.2)
            if joint_space is not None and bool(joint_space.bounded[k]):
                for limit in (joint_space.lower[k], joint_space.upper[k]):
                    ax.axhline(float(limit), color="tab:red", ls="--", lw=1.0)
            for mark in marks:
                ax.axvline(mark.start, color="0.6", ls=":", lw=0.8)
            ax.set_title(names[k])
            ax.set_ylabel(f"position ({units[k] if units else 'rad'})")
        for ax in axes[n:]:
            ax.set_visible(False)
        for ax in axes[:n][-cols:]:
            ax.set_xlabel("time (s)")
        limits = "limits dashed" if joint_space is not None else "no limits given"
        fig.suptitle(f"joints of {robot_label(robot) if robot else 'the robot'} ({limits}; "
                     "events dotted)")
        return save_figure(fig, path)


# -- 5. error timeline ----------------------------------------------------------------------

def event_marks(attrs: Mapping[str, Any], t_end: float) -> tuple[EventMark, ...]:
    """The marks :func:`plot_timeline` draws for ``attrs["events"]``, one per applied event.

    An event with a positive ``duration`` is a span from when it was applied (``applied_at``,
    else ``time``) to its end clipped at ``t_end``; a span that would be empty, and every
    other event, is an instant.
    """
    marks = []
    for event in attrs.get("events") or []:
        start = float(event.get("applied_at", event.get("time", 0.0)))
        duration = event.get("duration")
        end = None
        if isinstance(duration, int | float) and duration > 0:
            clipped = min(start + float(duration), t_end)
            end = clipped if clipped > start else None
        marks.append(EventMark(type=str(event.get("type", "event")), start=start, end=end,
                               size=event_size(event)))
    return tuple(marks)


def event_size(event: Mapping[str, Any]) -> str:
    """How big an event is, for its label: ``30 mm 17 deg`` for a push or a target shift,
    ``0.15 rad`` for a joint push, ``0.4 s`` for a hold, ``1 mm / 0.6 deg std`` for noise."""
    def norm(key: str) -> float | None:
        value = event.get(key)
        try:
            return float(np.linalg.norm(np.asarray(value, float))) if value is not None \
                else None
        except (TypeError, ValueError):
            return None

    kind = event.get("type")
    parts = []
    if kind in ("push", "target_shift"):
        d, r = norm("displacement"), norm("rotation")
        if d:
            parts.append(f"{d * 1000:.0f} mm")
        if r:
            parts.append(f"{math.degrees(r):.0f} deg")
        impulse, angular = norm("impulse_Ns"), norm("angular_impulse_Nms")
        if impulse:
            parts.append(f"{impulse:.3g} N s")
        if angular:
            parts.append(f"{angular:.3g} N m s")
    elif kind == "joint_push":
        delta = event.get("delta")
        if isinstance(delta, int | float) and math.isfinite(delta):  # signed: which way
            parts.append(f"{delta:+.2g} {'m' if event.get('unit') == 'm' else 'rad'}")
    elif kind == "target_motion":
        v = norm("velocity")
        if v:
            parts.append(f"{v * 1000:.0f} mm/s")
    elif kind == "sensor_noise":
        p, a = norm("position_std"), norm("angle_std")
        if p is not None and a is not None:
            parts.append(f"{p * 1000:.2g} mm / {math.degrees(a):.2g} deg std")
    elif kind == "hold" and norm("duration"):
        parts.append(f"{norm('duration'):.2g} s")
    return " ".join(parts)


def plot_timeline(arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any],
                  path: str | Path, *, log: bool = True,
                  position_tolerance: float | None = None,
                  orientation_tolerance: float | None = None) -> PlotResult:
    """Position error (mm, top) and orientation error (deg, bottom) of a rollout over time.

    The errors are the norms of ``rel_position`` and ``rel_rotvec``; the tolerances (m and
    rad: the arguments, else ``attrs``' ``position_tolerance`` / ``orientation_tolerance``,
    else the reproduction loop's defaults) are dashed lines, the convergence time (if any) a
    green line.  Each applied event is a labelled vertical line (instant events) or a shaded
    span (events with a duration) on both axes; the marks are returned with the path.
    ``log`` puts the errors on a log scale (values floored at 1e-3).  A position-only
    rollout (``attrs["position_only"]``: its orientation never controlled) has the position
    panel alone.
    """
    t = np.asarray(arrays["time"], float)
    pos_mm = 1000.0 * np.linalg.norm(np.asarray(arrays["rel_position"], float), axis=1)
    ori_deg = np.degrees(np.linalg.norm(np.asarray(arrays["rel_rotvec"], float), axis=1))
    tol_p = _tolerance(position_tolerance, attrs, "position_tolerance",
                       _DEFAULT_LOOP.position_tolerance)
    tol_r = _tolerance(orientation_tolerance, attrs, "orientation_tolerance",
                       _DEFAULT_LOOP.orientation_tolerance)
    marks = event_marks(attrs, float(t[-1]) if len(t) else 0.0)
    summary = attrs.get("summary") or {}
    converged = summary.get("converged_time_s") if isinstance(summary, Mapping) else None
    floor = 1e-3
    with _style():
        fig = new_figure()
        position_only = bool(attrs.get("position_only", False))
        if position_only:
            ax_p = ax_r = fig.subplots(1, 1)
            series: tuple[tuple[Any, ...], ...] = (
                (ax_p, pos_mm, 1000.0 * tol_p, "position error (mm)", "C0"),)
        else:
            ax_p, ax_r = fig.subplots(2, 1, sharex=True)
            series = ((ax_p, pos_mm, 1000.0 * tol_p, "position error (mm)", "C0"),
                      (ax_r, ori_deg, math.degrees(tol_r), "orientation error (deg)", "C1"))
        for ax, values, tol, label, colour in series:
            ax.plot(t, np.maximum(values, floor) if log else values, color=colour, lw=1.3,
                    label=label.split(" (")[0])
            unit = label.split("(")[-1].rstrip(")")
            ax.axhline(tol, color="k", ls="--", lw=0.9, label=f"tolerance {tol:g} {unit}")
            if converged is not None:
                ax.axvline(float(converged), color="tab:green", lw=1.2, ls="-.",
                           label=f"converged at {float(converged):.2f} s")
            if log:
                ax.set_yscale("log")
                _plain_log_ticks(ax.yaxis)
            ax.set_ylabel(label)
            ax.grid(True, which="major", color="0.9", lw=0.6)
        for n, mark in enumerate(marks):
            colour = f"C{(n + 2) % 10}"
            for ax in dict.fromkeys((ax_p, ax_r)):
                if mark.end is not None:
                    ax.axvspan(mark.start, mark.end, color=colour, alpha=0.15, lw=0)
                ax.axvline(mark.start, color=colour, lw=1.0,
                           ls="-" if mark.end is None else ":")
            ax_p.text(mark.start, 0.98, f"{mark.type} {mark.size}".strip(), rotation=90,
                      va="top", ha="left",
                      fontsize=7, color=colour, clip_on=True,
                      transform=blended_transform_factory(ax_p.transData, ax_p.transAxes))
        for ax in dict.fromkeys((ax_p, ax_r)):
            ax.legend(loc="upper right")
        ax_r.set_xlabel("time (s)")
        if len(t):  # a little room after the end, where a converged line often falls
            span = max(float(t[-1]) - float(t[0]), 1e-9)
            ax_r.set_xlim(float(t[0]), float(t[-1]) + 0.03 * span)
        scenario = attrs.get("scenario")
        name = scenario.get("name") if isinstance(scenario, Mapping) else None
        fig.suptitle(f"rollout of {robot_label(attrs.get('robot'))}"
                     + (f", scenario '{name}'" if name else "")
                     + f": {len(marks)} events")
        return PlotResult(path=save_figure(fig, path), marks=marks)


def _tolerance(given: float | None, attrs: Mapping[str, Any], key: str, default: float) -> float:
    if given is not None:
        return float(given)
    value = attrs.get(key)
    return float(value) if isinstance(value, int | float) else float(default)


__all__ = [
    "DPI",
    "FIGSIZE",
    "HEIGHT_PX",
    "WIDTH_PX",
    "EventMark",
    "PlotResult",
    "event_marks",
    "new_figure",
    "plot_joints",
    "plot_paths_3d",
    "plot_phase",
    "plot_streamlines",
    "plot_timeline",
    "png_stats",
    "save_figure",
]


# -- 6. a sweep at a glance -----------------------------------------------------------------

OUTCOME_COLOURS = {"converged": "tab:green", "timeout": "tab:orange", "joint_stop": "tab:red",
                   "singular": "tab:purple", "stalled": "tab:brown", "unreachable": "0.5"}


def plot_sweep_summary(rollouts: Sequence[tuple[str, Mapping[str, Any]]],
                       path: str | Path) -> Path:
    """Many rollouts at once: each one's final position error (mm, log) against its final
    orientation error (deg, log), coloured by outcome, with the tolerances; and the count of
    each outcome.  ``rollouts`` are ``(name, attrs)`` with the rollout summary in ``attrs``."""
    rows = []
    for name, attrs in rollouts:
        summary = attrs.get("summary") if isinstance(attrs.get("summary"), Mapping) else {}
        outcome = str(summary.get("outcome") or ("converged" if summary.get("converged")
                                                 else "timeout"))
        rows.append((name, outcome, float(summary.get("final_position_error_m", np.nan)),
                     float(summary.get("final_orientation_error_deg", np.nan))))
    first = rollouts[0][1] if rollouts else {}
    tol_p = 1000.0 * _tolerance(None, first, "position_tolerance",
                                _DEFAULT_LOOP.position_tolerance)
    tol_r = math.degrees(_tolerance(None, first, "orientation_tolerance",
                                    _DEFAULT_LOOP.orientation_tolerance))
    floor = 1e-3
    counts = {o: sum(r[1] == o for r in rows) for o in dict.fromkeys(r[1] for r in rows)}
    with _style():
        fig = new_figure()
        ax, bars = fig.subplots(1, 2, width_ratios=[2.2, 1])
        for outcome in counts:
            mine = [r for r in rows if r[1] == outcome]
            ax.scatter([max(1000.0 * r[2], floor) for r in mine],
                       [max(r[3], floor) for r in mine], s=22, alpha=0.8,
                       color=OUTCOME_COLOURS.get(outcome, "k"),
                       label=f"{outcome} ({len(mine)})")
        ax.axvline(tol_p, color="k", ls="--", lw=0.9, label=f"tolerance {tol_p:g} mm")
        ax.axhline(tol_r, color="k", ls=":", lw=0.9, label=f"tolerance {tol_r:g} deg")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(*_log_span([max(1000.0 * r[2], floor) for r in rows], tol_p))
        ax.set_ylim(*_log_span([max(r[3], floor) for r in rows], tol_r))
        for axis, (low, high) in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            _plain_log_ticks(axis, label_2_and_5=high / low < 300.0)
        ax.set_xlabel("final position error (mm)")
        ax.set_ylabel("final orientation error (deg)")
        ax.grid(True, which="major", color="0.9", lw=0.6)
        ax.legend(loc="upper left")
        names = list(counts)
        bars.barh(names, [counts[n] for n in names],
                  color=[OUTCOME_COLOURS.get(n, "k") for n in names])
        for i, n in enumerate(names):
            bars.text(counts[n], i, f" {counts[n]}", va="center", fontsize=8)
        bars.set_xlabel("rollouts")
        bars.set_title("outcomes")
        bars.invert_yaxis()
        converged = counts.get("converged", 0)
        fig.suptitle(f"{len(rows)} rollouts of {robot_label(first.get('robot'))}: "
                     f"{converged} converged ({100.0 * converged / max(len(rows), 1):.0f} %)")
        return save_figure(fig, path)
