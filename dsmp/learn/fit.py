"""Fit the two DS of a task (Eq. 8) from a data set: position ``[x; x_dot]`` and orientation.

Each DS is an independent GMM over its ``[state; velocity]`` samples from all
demonstrations, read out by GMR.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from dsmp import progress
from dsmp.errors import DsmpError
from dsmp.formats.dataset import Dataset
from dsmp.learn.coupling import KINDS as COUPLINGS
from dsmp.learn.coupling import OrientationCoupling, make_coupling
from dsmp.learn.gmm import FitResult, GaussianMixture, fit_gmm, fit_gmm_bic, with_background
from dsmp.learn.gmr import GaussianMixtureRegression
from dsmp.learn.lpv import certify, fit_lpv, lpv_mixture
from dsmp.learn.lyapunov import KINDS, fit_lyapunov
from dsmp.learn.selection import folds, rollout_score, select
from dsmp.learn.stability import MODES, StableField, check_field, make_local_fix
from dsmp.policy import VARIABLES, DynamicalSystem, Policy
from dsmp.region import DEFAULT_TOLERANCE, scaled_box_samples
from dsmp.rotations import mean_quaternion

ORIENTATIONS = ("rotvec", "axis-angle")
SELECTIONS = ("rollout", "bic")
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
    decay_rate: float | None = None  # alpha (1/s); None: GLOBAL_RATE or LPV_RATE / duration
    local_radius: float = 0.1  # radius of the local repair, in std of the states
    # V_near = near_fraction x median V of the demonstrations' starts: sqrt(V_near) is 1/40 of
    # the start distance, so alpha sqrt(V_near) (the far-field speed floor) is 0.3 start / T
    near_fraction: float = 1.0 / 1600
    step_margin: float = 0.01  # tau (s): robust to explicit Euler steps up to tau ...
    step_fraction: float = 0.005  # ... and at most this fraction of the median duration
    background: float = 0.0  # prior of the broad component heading for the target (0: none)
    selection: str = "bic"  # rollout | bic: how K (and an 'auto' stability) are chosen
    candidate_components: tuple[int, ...] = (3, 5, 8, 12)  # tried by --select rollout
    samples_per_demo: int = 0  # at most this many samples of each demo, evenly spaced (0: all)
    orientation_coupling: str = "none"  # none | position (dsmp.learn.coupling)
    coupling_gain: float = 10.0  # k x median duration: e-folds of the tracking error


# dsmp fit's defaults where they differ from FitOptions' (the library's are the paper's plain
# fit; the command's are what measures best, see the README's benchmark section)
CLI_DEFAULTS: dict[str, Any] = {
    "stability": "auto", "lyapunov": "quadratic", "selection": "rollout",
    "samples_per_demo": 200, "orientation_coupling": "position", "background": 1e-3,
    "tol": 1e-4,
}


def fit_options(**overrides: Any) -> FitOptions:
    """:class:`FitOptions` with ``dsmp fit``'s defaults (:data:`CLI_DEFAULTS`), then
    ``overrides``."""
    return FitOptions(**{**CLI_DEFAULTS, **overrides})


# default decay rates alpha, times the median demonstration duration: the global repair's near
# the target (its far-field floor on the speed is alpha sqrt(V_near), see near_fraction); the
# lpv systems' least contraction (they may contract faster where the demonstrations do)
GLOBAL_RATE = 12.0
LPV_RATE = 3.0
STILL_V_NEAR = 1e100  # V_near of a DS whose demonstrations never move: exponential decay


def thin(dataset: Dataset, per_demo: int) -> Dataset:
    """Every demonstration cut to at most ``per_demo`` samples evenly spaced in index, its
    first and last kept (0: unchanged).  Densely sampled trajectories are strongly correlated:
    100 Hz over 10 s holds little more than 20 Hz for a GMM, at five times the cost."""
    if per_demo <= 0 or all(d.n_samples <= per_demo for d in dataset.demos):
        return dataset
    demos = []
    for d in dataset.demos:
        n = d.n_samples
        if n <= per_demo:
            demos.append(d)
            continue
        pick = np.unique(np.linspace(0, n - 1, per_demo).round().astype(int))
        demos.append(replace(d, **{k: v[pick] for k, v in vars(d).items()
                                   if isinstance(v, np.ndarray) and v.ndim and len(v) == n}))
    return replace(dataset, demos=demos)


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
            result = fit_gmm_bic(
                data, range(options.min_components, options.max_components + 1), **kwargs
            )
        else:
            result = fit_gmm(data, options.components, **kwargs)
        progress.tick()
        return result
    except DsmpError as exc:
        raise DsmpError(f"{label} model: {exc.message}", exc.path or path or None) from None


def _build_system(name: str, representation: str, variables: tuple[list[str], list[str]],
            data: np.ndarray, phase: np.ndarray, result: FitResult, attractor: np.ndarray,
            starts: np.ndarray, durations: np.ndarray, dt: float,
            options: FitOptions) -> DynamicalSystem:
    d = data.shape[1] // 2
    states, velocities = data[:, :d], data[:, d:]
    gmm = result.gmm
    duration = float(np.median(durations))
    rate = options.decay_rate
    if rate is None:
        rate = (LPV_RATE if options.stability == "lpv" else GLOBAL_RATE) / duration
    if options.background > 0 and options.stability != "lpv":  # lpv: added to its systems
        gmm = with_background(gmm, states, velocities, attractor, options.background)
    gmr = GaussianMixtureRegression(gmm.priors, gmm.means, gmm.covariances, in_dim=d)
    box = np.stack([states.min(axis=0), states.max(axis=0)])
    info: dict[str, Any] = {
        "n_components": result.gmm.n_components,  # fitted; the mixture has the background too
        "background": options.background,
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
    if options.stability == "lpv":
        gmr, field = _lpv_field(states, velocities, gmm, gmr, attractor, rate, duration,
                                options)
        info["decay_rate"] = rate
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


def _lpv_field(states: np.ndarray, velocities: np.ndarray, gmm: Any,
               gmr: GaussianMixtureRegression, attractor: np.ndarray, rate: float,
               duration: float, options: FitOptions) -> tuple[GaussianMixtureRegression,
                                                              StableField]:
    """``--stability lpv``: the GMM's activations over stable linear systems
    (:mod:`dsmp.learn.lpv`), ``P`` the quadratic Lyapunov function learned from the
    demonstrations."""
    if options.orientation == "axis-angle" and len(attractor) == 4:
        raise DsmpError("--stability lpv needs --orientation rotvec (the axis-angle state "
                        "is not a vector space)")
    lyap = fit_lyapunov(states, velocities, attractor, kind="quadratic", seed=options.seed)
    p = 0.5 * (lyap.p0 + lyap.p0.T)
    d = len(attractor)
    step = min(options.step_margin, options.step_fraction * duration)
    gains, cond = fit_lpv(states, velocities, gmr.weights_batch(states), attractor, p, rate,
                          step)
    lpv_gmr = lpv_mixture(gmm.priors, gmm.means[:, :d], gmm.covariances[:, :d, :d], gains,
                          cond, attractor)
    if options.background > 0:  # its system -a (x - x*) contracts at a >= alpha in any P
        mixture = with_background(
            GaussianMixture(lpv_gmr.priors, lpv_gmr.means, lpv_gmr.covariances), states,
            velocities, attractor, options.background, min_rate=rate)
        lpv_gmr = GaussianMixtureRegression(mixture.priors, mixture.means,
                                            mixture.covariances, in_dim=d)
    cert = certify(lpv_gmr, attractor, p, rate)
    field = StableField(lpv_gmr, lpv=cert)
    field.step_margin = min(cert.step, step)
    return lpv_gmr, field


def _fit_system(dataset: Dataset, name: str, representation: str,
                variables: tuple[list[str], list[str]], keys: tuple[str, str],
                attractor: np.ndarray, durations: np.ndarray, dt: float,
                options: FitOptions) -> DynamicalSystem:
    """One DS: its number of components and stability mode chosen by ``options.selection``
    (held-out rollouts, :mod:`dsmp.learn.selection`, or BIC), then fitted on every
    demonstration."""
    per_demo = [np.hstack([getattr(demo, keys[0]), getattr(demo, keys[1])])
                for demo in dataset.demos]
    phases = [demo.t / demo.t[-1] for demo in dataset.demos]
    d = per_demo[0].shape[1] // 2

    mixtures: dict[tuple[tuple[int, ...], int | None], FitResult] = {}

    def build(idx: list[int], opts: FitOptions) -> DynamicalSystem:
        data = np.vstack([per_demo[i] for i in idx])
        phase = np.concatenate([phases[i] for i in idx])
        key = (tuple(idx), opts.components)  # one EM per fold and K, shared by the modes
        if key not in mixtures:
            mixtures[key] = _fit_one(data, phase, opts, name, dataset.path)
        result = mixtures[key]
        starts = np.stack([per_demo[i][0, :d] for i in idx])
        return _system(name, representation, variables, data, phase, result, attractor,
                       starts, durations[idx], dt, opts, path=dataset.path)

    modes = [options.stability]
    if options.stability == "auto":
        modes = ["global", "lpv"] if representation != "axis-angle" else ["global"]
    everything = list(range(len(per_demo)))
    if options.selection == "bic" or (options.components is not None and len(modes) == 1):
        return build(everything, replace(options, stability=modes[0]))
    n_samples = min(len(x) for x in per_demo) * max(len(per_demo) - 1, 1)
    ks = [k for k in options.candidate_components
          if options.min_components <= k <= options.max_components
          and k * (2 * d + 1) <= n_samples] or [options.min_components]
    if options.components is not None:
        ks = [options.components]

    def score(ds: DynamicalSystem, i: int) -> float:
        return rollout_score(ds, per_demo[i][:, :d], float(durations[i]), per_demo[i][:, d:])

    try:
        (k, mode), record = select([(k, m) for m in modes for k in ks], len(per_demo),
                                   lambda idx, k, m: build(idx, replace(options, components=k,
                                                                        stability=m)), score)
    except ValueError:  # no candidate fits: BIC on everything (it says why, in one line)
        return build(everything, replace(options, components=options.components,
                                         stability=modes[0], selection="bic"))
    ds = build(everything, replace(options, components=k, stability=mode))
    ds.info["selection"] = {"criterion": "held-out rollouts (dsmp.learn.selection)",
                            "chosen": {"components": k, "stability": mode},
                            "candidates": record}
    return ds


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
    if options.stability not in (*MODES, "auto"):
        raise DsmpError(f"unknown --stability '{options.stability}'; use one of "
                        f"{', '.join(MODES)}, auto")
    if options.selection not in SELECTIONS:
        raise DsmpError(f"unknown --select '{options.selection}'; use one of "
                        f"{', '.join(SELECTIONS)}")
    if options.lyapunov not in KINDS:
        raise DsmpError(f"unknown --lyapunov '{options.lyapunov}'; use one of {', '.join(KINDS)}")
    if options.orientation_coupling not in COUPLINGS:
        raise DsmpError(f"unknown --orientation-coupling '{options.orientation_coupling}'; use "
                        f"one of {', '.join(COUPLINGS)}")
    if not (math.isfinite(options.coupling_gain) and 0 < options.coupling_gain <= 1000):
        raise DsmpError(f"--coupling-gain must be in (0, 1000], got {options.coupling_gain}")
    if options.decay_rate is not None and not options.decay_rate > 0:
        raise DsmpError(f"--decay-rate must be positive, got {options.decay_rate}")
    if options.samples_per_demo < 0:
        raise DsmpError(f"--samples-per-demo must be >= 0, got {options.samples_per_demo}")
    dt = float(np.median(np.concatenate([np.diff(d.t) for d in dataset.demos])))
    dataset = thin(dataset, options.samples_per_demo)
    phase = _phase(dataset)
    durations = np.array([d.t[-1] for d in dataset.demos])
    position = orientation = None
    want_pos = options.which in ("both", "position")
    want_ori = options.which in ("both", "orientation")
    if options.which == "position" and not dataset.position_dim:
        raise DsmpError("has no position data; fit --only orientation", dataset.path)
    if options.which == "orientation" and not dataset.has_orientation:
        raise DsmpError("has no orientation data; fit --only position", dataset.path)
    if want_pos and dataset.position_dim:
        d = dataset.position_dim
        names = VARIABLES["cartesian" if d == 3 else "cartesian2"]
        position = _fit_system(dataset, "position", "cartesian", names, ("position", "velocity"),
                               np.zeros(d), durations, dt, options)
    if want_ori and dataset.has_orientation:
        if options.orientation == "rotvec":
            keys = ("rotvec", "rotvec_velocity")
            attractor = np.zeros(3)
        else:
            keys = ("axis_angle", "axis_angle_velocity")
            final_axes = np.stack([demo.axis_angle[-1, :3] for demo in dataset.demos])
            mean_axis = final_axes.mean(axis=0)
            norm = np.linalg.norm(mean_axis)
            axis = mean_axis / norm if norm > 1e-9 else final_axes[0]
            attractor = np.concatenate([axis, [0.0]])
        orientation = _fit_system(dataset, "orientation", options.orientation,
                                  VARIABLES[options.orientation], keys, attractor, durations, dt,
                                  options)
    coupling = None
    if (options.orientation_coupling == "position" and position is not None
            and orientation is not None and dataset.position_dim == 3):
        coupling = _coupling(dataset, phase, durations, options)
    provenance = {
        "dataset": dataset.provenance.get("output", ""),
        "fit_options": asdict(options),
        "reference_target": reference_target(dataset),
    }
    return Policy(position=position, orientation=orientation, provenance=provenance,
                  coupling=coupling)


def _coupling(dataset: Dataset, phase: np.ndarray, durations: np.ndarray,
              options: FitOptions) -> OrientationCoupling:
    """The desired orientation as a function of position: a GMM over ``[x; r]``; with
    ``--select rollout`` its K is the one predicting the left-out demonstrations' orientation
    from their positions best (mean error, :func:`dsmp.learn.selection.folds`)."""
    per_demo = [np.hstack([d.position, d.rotvec]) for d in dataset.demos]
    rates = np.vstack([d.rotvec_velocity for d in dataset.demos])
    phases = [d.t / d.t[-1] for d in dataset.demos]
    data = np.vstack(per_demo)
    opts = options
    if options.selection == "rollout" and options.components is None and len(per_demo) > 1:
        errors: dict[int, float] = {}
        for k in options.candidate_components:
            if not options.min_components <= k <= options.max_components:
                continue
            try:
                total = []
                for train, test in folds(len(per_demo)):
                    fitted = _fit_one(np.vstack([per_demo[i] for i in train]),
                                      np.concatenate([phases[i] for i in train]),
                                      replace(options, components=k), "coupling", dataset.path)
                    g = fitted.gmm
                    reg = GaussianMixtureRegression(g.priors, g.means, g.covariances, in_dim=3)
                    held = np.vstack([per_demo[i] for i in test])
                    total.append(np.linalg.norm(reg.predict_batch(held[:, :3]) - held[:, 3:],
                                                axis=1))
                errors[k] = float(np.mean(np.concatenate(total)))
            except DsmpError:
                continue
        if errors:
            opts = replace(options, components=min(errors, key=lambda k: (errors[k], k)))
    result = _fit_one(data, phase, opts, "coupling", dataset.path)
    gmm = result.gmm
    gmr = GaussianMixtureRegression(gmm.priors, gmm.means, gmm.covariances, in_dim=3)
    return make_coupling(gmr, data[:, :3], data[:, 3:], rates, float(np.median(durations)),
                         options.coupling_gain)
