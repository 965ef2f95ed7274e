"""Fit the two DS of a task (Eq. 8) from a data set: position ``[x; x_dot]`` and orientation.

Each DS is an independent GMM over its ``[state; velocity]`` samples from all
demonstrations, read out by GMR.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from dsmp.errors import DsmpError
from dsmp.formats.dataset import Dataset
from dsmp.learn.gmm import FitResult, fit_gmm, fit_gmm_bic
from dsmp.learn.gmr import GaussianMixtureRegression
from dsmp.learn.lyapunov import KINDS, fit_lyapunov
from dsmp.learn.stability import MODES, StableField, check_field, make_local_fix
from dsmp.policy import VARIABLES, DynamicalSystem, Policy
from dsmp.region import DEFAULT_TOLERANCE, scaled_box_samples
from dsmp.rotations import mean_quaternion

ORIENTATIONS = ("rotvec", "axis-angle")
WHICH = ("both", "position", "orientation")


@dataclass(frozen=True)
class FitOptions:
    """Everything that decides a fit; recorded in the model file's provenance."""

    components: int | None = None  # None: choose by BIC
    min_components: int = 1
    max_components: int = 10
    init: str = "mesh"
    seed: int = 0
    reg_covar: float = 1e-3
    orientation: str = "rotvec"
    which: str = "both"
    max_iter: int = 500
    tol: float = 1e-6
    stability: str = "none"  # none | local | global (dsmp.learn.stability)
    lyapunov: str = "wsaqf"  # for global: identity | quadratic | wsaqf
    lyapunov_terms: int = 3  # asymmetric terms of a wsaqf
    decay_rate: float | None = None  # alpha (1/s); None: 3 / median demonstration duration
    local_radius: float = 0.1  # radius of the local repair, in std of the states
    near_fraction: float = 0.01  # V_near = near_fraction x median V of the demonstrations' starts
    step_margin: float = 0.01  # tau (s): robust to explicit Euler steps up to tau ...
    step_fraction: float = 0.005  # ... and at most this fraction of the median duration


def fit_options(**overrides: Any) -> FitOptions:
    """:class:`FitOptions` with ``dsmp fit``'s defaults (a certified global DS), then
    ``overrides``."""
    return FitOptions(**{"stability": "global", "lyapunov": "quadratic", **overrides})


STILL_V_NEAR = 1e100  # V_near of a DS whose demonstrations never move: exponential decay


def _phase(dataset: Dataset) -> np.ndarray:
    """Normalised time in [0, 1] of every sample, demonstrations stacked."""
    return np.concatenate([d.t / d.t[-1] for d in dataset.demos])


def _fit_one(data: np.ndarray, phase: np.ndarray, options: FitOptions, label: str,
             path: str) -> FitResult:
    kwargs: dict[str, Any] = dict(
        phase=phase, init=options.init, seed=options.seed, reg_covar=options.reg_covar,
        max_iter=options.max_iter, tol=options.tol,
    )
    try:
        if options.components is None:
            return fit_gmm_bic(
                data, range(options.min_components, options.max_components + 1), **kwargs
            )
        return fit_gmm(data, options.components, **kwargs)
    except DsmpError as exc:
        raise DsmpError(f"{label} model: {exc.message}", exc.path or path or None) from None


def _build_system(name: str, representation: str, variables: tuple[list[str], list[str]],
            data: np.ndarray, phase: np.ndarray, result: FitResult, attractor: np.ndarray,
            starts: np.ndarray, durations: np.ndarray, dt: float,
            options: FitOptions) -> DynamicalSystem:
    d = data.shape[1] // 2
    states, velocities = data[:, :d], data[:, d:]
    gmm = result.gmm
    gmr = GaussianMixtureRegression(gmm.priors, gmm.means, gmm.covariances, in_dim=d)
    box = np.stack([states.min(axis=0), states.max(axis=0)])
    duration = float(np.median(durations))
    rate = options.decay_rate if options.decay_rate is not None else 3.0 / duration
    info: dict[str, Any] = {
        "n_components": gmm.n_components,
        "n_samples": result.n_samples,
        "log_likelihood": result.log_likelihood,
        "bic": result.bic,
        "init": result.init,
        "seed": result.seed,
        "converged": result.converged,
        "n_iter": result.n_iter,
        "reg_covar": result.reg_covar,
        "reg_diagonal": result.reg_diagonal,
        "variables": variables[0] + variables[1],
        "bic_curve": result.bic_curve,
        "demo_duration": duration,
        "demo_dt": dt,
        "demo_start": [float(v) for v in starts.mean(axis=0)],
    }
    field = StableField(gmr)
    if options.stability in ("local", "global"):
        std = states.std(axis=0)
        radius = options.local_radius * np.maximum(std, 1e-2 * max(float(std.max()), 1e-12))
        field.local = make_local_fix(gmr, attractor, radius, min_rate=rate)
    if options.stability == "global":
        lyap = fit_lyapunov(states, velocities, attractor, kind=options.lyapunov,
                            n_terms=options.lyapunov_terms, seed=options.seed, phase=phase)
        field.lyapunov = lyap
        field.decay_rate = rate
        # V_near: a fraction of V at the demonstrations' starts, at least V at the tolerance;
        # demonstrations that never leave the attractor (a held orientation) have no scale:
        # then the decay is exponential everywhere, x_dot = -alpha x at the least
        tol = DEFAULT_TOLERANCE[representation]
        v_end = float(np.linalg.eigvalsh(lyap.p0).min()) * (tol / lyap.scale) ** 2
        still = float(np.sqrt(np.mean(np.sum((states - attractor) ** 2, axis=1)))) <= 1e-12
        field.v_near = STILL_V_NEAR if still else max(options.near_fraction * float(
            np.median(lyap.value_and_gradient_batch(starts)[0])), v_end)
        # a fast motion (milliseconds) needs finer steps than a slow one
        field.step_margin = min(options.step_margin, options.step_fraction * duration)
        # arrival-time bound from the region of applicability (the 2x box) into the tolerance
        region = scaled_box_samples(box, 2.0, 4000, np.random.default_rng(options.seed))
        v_start = float(lyap.value_and_gradient_batch(region)[0].max())
        info["arrival_tolerance"] = tol
        info["arrival_time_bound"] = field.arrival_time_bound(v_start, v_end)
    if options.stability != "none":
        why = check_field(field, box)
        if why:  # by construction only on degenerate data (outliers, overflowing values)
            raise np.linalg.LinAlgError(f"the {options.stability} certificate fails: {why}")
    return DynamicalSystem(
        name=name,
        representation=representation,
        gmr=gmr,
        attractor=attractor,
        bounding_box=box,
        info=info,
        field=field,
    )


def _system(*args: Any, path: str) -> DynamicalSystem:
    """:func:`_build_system`, with numerical failures on degenerate data reported as one line
    naming the dataset."""
    try:
        return _build_system(*args)
    except (np.linalg.LinAlgError, FloatingPointError, ValueError, ZeroDivisionError) as exc:
        raise DsmpError(f"{args[0]} DS: cannot be fitted to these demonstrations ({exc}); check "
                        "them for outliers and unit mistakes, or try --stability local",
                        path) from None


def reference_target(dataset: Dataset) -> dict[str, list[float]] | None:
    """The demonstrations' mean target pose in the world frame (a default for reproduction)."""
    demos = [d for d in dataset.demos if d.target_position is not None]
    if not demos or dataset.position_dim != 3:
        return None
    position = np.mean([d.target_position[-1] for d in demos], axis=0)
    quats = [d.target_quaternion[-1] for d in demos if d.target_quaternion is not None]
    if quats:
        quat = mean_quaternion(np.stack(quats))
    else:
        quat = np.array([1.0, 0.0, 0.0, 0.0])
    return {"position": [float(v) for v in position], "quaternion": [float(v) for v in quat]}


def fit_policy(dataset: Dataset, options: FitOptions) -> Policy:
    """Learn the position and/or orientation DS of ``dataset``."""
    if options.orientation not in ORIENTATIONS:
        raise DsmpError(
            f"unknown --orientation '{options.orientation}'; use one of {', '.join(ORIENTATIONS)}"
        )
    if options.stability not in MODES:
        raise DsmpError(f"unknown --stability '{options.stability}'; use one of "
                        f"{', '.join(MODES)}")
    if options.lyapunov not in KINDS:
        raise DsmpError(f"unknown --lyapunov '{options.lyapunov}'; use one of {', '.join(KINDS)}")
    if options.decay_rate is not None and not options.decay_rate > 0:
        raise DsmpError(f"--decay-rate must be positive, got {options.decay_rate}")
    phase = _phase(dataset)
    durations = np.array([d.t[-1] for d in dataset.demos])
    dt = float(np.median(np.concatenate([np.diff(d.t) for d in dataset.demos])))
    position = orientation = None
    want_pos = options.which in ("both", "position")
    want_ori = options.which in ("both", "orientation")
    if options.which == "position" and not dataset.position_dim:
        raise DsmpError("has no position data; fit --only orientation", dataset.path)
    if options.which == "orientation" and not dataset.has_orientation:
        raise DsmpError("has no orientation data; fit --only position", dataset.path)
    if want_pos and dataset.position_dim:
        data = dataset.stacked("position", "velocity")
        d = dataset.position_dim
        result = _fit_one(data, phase, options, "position", dataset.path)
        names = VARIABLES["cartesian" if d == 3 else "cartesian2"]
        starts = np.stack([demo.position[0] for demo in dataset.demos])
        position = _system("position", "cartesian", names, data, phase, result, np.zeros(d),
                           starts, durations, dt, options, path=dataset.path)
    if want_ori and dataset.has_orientation:
        if options.orientation == "rotvec":
            data = dataset.stacked("rotvec", "rotvec_velocity")
            attractor = np.zeros(3)
            starts = np.stack([demo.rotvec[0] for demo in dataset.demos])
        else:
            data = dataset.stacked("axis_angle", "axis_angle_velocity")
            final_axes = np.stack([demo.axis_angle[-1, :3] for demo in dataset.demos])
            mean_axis = final_axes.mean(axis=0)
            norm = np.linalg.norm(mean_axis)
            axis = mean_axis / norm if norm > 1e-9 else final_axes[0]
            attractor = np.concatenate([axis, [0.0]])
            starts = np.stack([demo.axis_angle[0] for demo in dataset.demos])
        result = _fit_one(data, phase, options, "orientation", dataset.path)
        orientation = _system("orientation", options.orientation,
                              VARIABLES[options.orientation], data, phase, result, attractor,
                              starts, durations, dt, options, path=dataset.path)
    provenance = {
        "dataset": dataset.provenance.get("output", ""),
        "fit_options": asdict(options),
        "reference_target": reference_target(dataset),
    }
    return Policy(position=position, orientation=orientation, provenance=provenance)
