"""Fit the two DS of a task (Eq. 8) from a data set: position ``[x; x_dot]`` and orientation.

Each DS is an independent GMM over its ``[state; velocity]`` samples from all
demonstrations, read out by GMR.

The fit runs in four rounds of independent jobs: (1) every EM fit and Lyapunov candidate the
model selection needs (each candidate K on each fold, for the two DS and the orientation
coupling; a Lyapunov candidate depends on a fold's demonstrations only, so it is learned once
per fold and kind and shared by every K and mode), (2) every candidate's build and held-out
rollouts, (3) the fits on every demonstration, (4) the final models.  Every job is a pure
function of its inputs and the results are combined in a fixed order, so the model does not
depend on how the jobs run: one after the other (the default, ``jobs=1``) or side by side in
``jobs`` threads.  The EM kernel releases the GIL, but most of the rest (SciPy's L-BFGS driver,
NumPy on small arrays) holds it: on CPython with the GIL, threads measured slower than one
(2 cores, RoboTasks9), so they are an option, not the default.  BLAS and OpenMP run one thread
during the whole fit: their worker threads spinning against another busy process made a fit
up to 10x slower.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from threadpoolctl import ThreadpoolController

from dsmp import progress
from dsmp.boxes import DEFAULT_TOLERANCE
from dsmp.errors import DsmpError
from dsmp.formats.dataset import Dataset
from dsmp.learn.choices import CLI_DEFAULTS as CLI_DEFAULTS
from dsmp.learn.choices import COUPLING_GAIN, REG_COVAR
from dsmp.learn.choices import ORIENTATIONS as ORIENTATIONS
from dsmp.learn.choices import SELECTIONS as SELECTIONS
from dsmp.learn.choices import WHICH as WHICH
from dsmp.learn.coupling import KINDS as COUPLINGS
from dsmp.learn.coupling import (
    PROGRESS_KINDS,
    OrientationCoupling,
    ProgressCoupling,
    make_coupling,
    make_progress_coupling,
    phase_inputs,
    start_scale,
)
from dsmp.learn.diffeo import fit_diffeomorphism, mean_path, speed_profile, speed_scale
from dsmp.learn.gmm import (
    KMEANS_FEWER_CLUSTERS,
    FitResult,
    GaussianMixture,
    fit_gmm_unlimited,
    lowest_bic,
    usable_components,
    with_background,
)
from dsmp.learn.gmr import GaussianMixtureRegression
from dsmp.learn.lpv import certify, fit_lpv, lpv_mixture
from dsmp.learn.lyapunov import KINDS, Lyapunov, fit_lyapunov
from dsmp.learn.selection import RolloutScore, folds, rollout_score, tally
from dsmp.learn.stability import (
    ARRIVAL_REGION,
    MODES,
    StableField,
    arrival_end_value,
    certified_arrival_bound,
    check_field,
    make_local_fix,
)
from dsmp.policy import VARIABLES, DynamicalSystem, Policy, lift_planar
from dsmp.rotations import mean_quaternion


@dataclass(frozen=True)
class FitOptions:
    """Everything that decides a fit; recorded in the model file's provenance."""

    components: int | None = None  # None: choose by BIC
    min_components: int = 1
    max_components: int = 10
    init: str = "mesh"
    seed: int = 0
    reg_covar: float = REG_COVAR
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
    auto_modes: tuple[str, ...] = ("global", "lpv")  # the constructions --stability auto tries
    samples_per_demo: int = 0  # at most this many samples of each demo, evenly spaced (0: all)
    orientation_coupling: str = "none"  # none | position | progress | hybrid (learn.coupling)
    coupling_gain: float = COUPLING_GAIN  # k x median duration: e-folds of the tracking error
    progress_floor: float = 0.0  # w_f of progress | hybrid: 0 a linear phase, else log
    progress_pace: float = 0.0  # beta of progress | hybrid: the error shrinks with progress




def fit_options(**overrides: Any) -> FitOptions:
    """:class:`FitOptions` with ``dsmp fit``'s defaults (:data:`CLI_DEFAULTS`), then
    ``overrides``."""
    return FitOptions(**{**CLI_DEFAULTS, **overrides})


# default decay rates alpha, times the median demonstration duration: the global repair's near
# the target (its far-field floor on the speed is alpha sqrt(V_near), see near_fraction); the
# lpv systems' least contraction (they may contract faster where the demonstrations do)
GLOBAL_RATE = 12.0
LPV_RATE = 3.0
DIFFEO_RATE = 12.0  # near the target; far from it the speed is set by the arrival time
# diffeo's demonstrated speed: its certified floor is this fraction of the fixed-profile
# approach (DIFFEO_RATE, arrival in the median duration); close in it is capped at the rate
# DIFFEO_CAP x DIFFEO_RATE in y (an exponential approach; demonstrations brake later)
DIFFEO_FLOOR = 0.1
DIFFEO_CAP = 2.0
# diffeo's GMR share (dsmp.learn.diffeo): on when the pulled-back approach's velocity error at
# the demonstrations exceeds DIFFEO_GMR_GAIN x the blend's (LASA's curved shapes, where the
# bounded map cannot straighten the path: 1.6-4.8x; RoboTasks9's: at most 1.32x); it fades
# within DIFFEO_GMR_RADIUS of the median start's |y| of the target; the GMR part descends V at
# the fixed-profile rate within DIFFEO_GMR_NEAR of it (so its motion does not stall at the
# floor where the GMR slows short of the target), at the floor's beyond
DIFFEO_GMR_GAIN = 1.5
DIFFEO_GMR_RADIUS = 0.05
DIFFEO_GMR_NEAR = 0.03
# global and diffeo beyond V_far, FAR_MARGIN^2 x the demonstrations' largest V: sqrt V also
# falls at this rate (x 1 / median duration) times its excess, so a start far out approaches
# the demonstrated level exponentially instead of at the speed floor, and the arrival-time
# bound grows with the log of the start's V, not its root (the margin leaves alone the
# states of other demonstrations a little beyond those fitted)
FAR_RATE = 1.0
FAR_MARGIN = 1.5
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


def _fit_one(data: np.ndarray, phase: np.ndarray, options: FitOptions, k: int, label: str,
             path: str) -> FitResult:
    """One EM fit of ``k`` components (a job: thread limits and warning filters are set by
    :func:`fit_policy`); a user error names the model."""
    try:
        return fit_gmm_unlimited(data, k, phase=phase, init=options.init, seed=options.seed,
                                 reg_covar=options.reg_covar, max_iter=options.max_iter,
                                 tol=options.tol)
    except DsmpError as exc:
        raise DsmpError(f"{label} model: {exc.message}", exc.path or path or None) from None


def _build_system(name: str, representation: str, variables: tuple[list[str], list[str]],
                  data: np.ndarray, phase: np.ndarray, result: FitResult, attractor: np.ndarray,
                  starts: np.ndarray, durations: np.ndarray, dt: float, options: FitOptions,
                  lyapunov: Callable[[str], Lyapunov] | None = None) -> DynamicalSystem:
    """The DS of a fitted mixture with its stability mode.  ``lyapunov(kind)``: the
    Lyapunov candidate of these demonstrations (:func:`lyapunov_of`), when already learned
    (it depends on the demonstrations only, not on the mixture)."""
    if lyapunov is None:
        def lyapunov(kind: str) -> Lyapunov:
            return lyapunov_of(states, velocities, attractor, phase, kind, options)
    d = data.shape[1] // 2
    states, velocities = data[:, :d], data[:, d:]
    gmm = result.gmm
    duration = float(np.median(durations))
    rate = options.decay_rate
    if rate is None:
        rate = {"lpv": LPV_RATE, "diffeo": DIFFEO_RATE}.get(options.stability,
                                                             GLOBAL_RATE) / duration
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
    if options.stability == "diffeo":
        field = _diffeo_field(states, velocities, phase, starts, attractor, gmr, rate,
                              duration, representation, options)
        info["decay_rate"] = field.decay_rate
        info["diffeo_kernels"] = field.diffeo.n_kernels  # type: ignore[union-attr]
        _store_arrival_bound(info, field, attractor, box, DEFAULT_TOLERANCE[representation])
    if options.stability == "lpv":
        gmr, field = _lpv_field(states, velocities, gmm, gmr, attractor, rate, duration,
                                options, lyapunov)
        info["decay_rate"] = rate
        _store_arrival_bound(info, field, attractor, box, DEFAULT_TOLERANCE[representation])
    if options.stability in ("local", "global"):
        std = states.std(axis=0)
        radius = options.local_radius * np.maximum(std, 1e-2 * max(float(std.max()), 1e-12))
        field.local = make_local_fix(gmr, attractor, radius, min_rate=rate)
    if options.stability == "global":
        lyap = lyapunov(options.lyapunov)
        field.lyapunov = lyap
        field.decay_rate = rate
        # V_near: a fraction of V at the demonstrations' starts, at least V at the tolerance;
        # demonstrations that never leave the attractor (a held orientation) have no scale:
        # then the decay is exponential everywhere, x_dot = -alpha x at the least
        tol = DEFAULT_TOLERANCE[representation]
        v_end = arrival_end_value(field, attractor, tol)
        still = float(np.sqrt(np.mean(np.sum((states - attractor) ** 2, axis=1)))) <= 1e-12
        field.v_near = STILL_V_NEAR if still else max(options.near_fraction * float(
            np.median(lyap.value_and_gradient_batch(starts)[0])), v_end)
        if not still:
            field.far_rate = min(FAR_RATE / duration, rate)
            field.v_far = FAR_MARGIN**2 * float(lyap.value_and_gradient_batch(states)[0].max())
        # a fast motion (milliseconds) needs finer steps than a slow one
        field.step_margin = min(options.step_margin, options.step_fraction * duration)
        _store_arrival_bound(info, field, attractor, box, tol)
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


def _store_arrival_bound(info: dict[str, Any], field: StableField, attractor: np.ndarray,
                         box: np.ndarray, tol: float) -> None:
    """The certified arrival-time bound from every state of the region of applicability (the
    2x box) into the tolerance (:func:`dsmp.learn.stability.certified_arrival_bound`), into
    ``info``."""
    info["arrival_tolerance"] = tol
    info["arrival_time_bound"] = certified_arrival_bound(field, attractor, box, ARRIVAL_REGION,
                                                         tol)


def _diffeo_field(states: np.ndarray, velocities: np.ndarray, phase: np.ndarray,
                  starts: np.ndarray, attractor: np.ndarray, gmr: GaussianMixtureRegression,
                  rate: float, duration: float, representation: str,
                  options: FitOptions) -> StableField:
    """``--stability diffeo``: the demonstrations' mean path straightened by a learned
    diffeomorphism, a straight approach pulled back through it at the demonstrated speed
    (:mod:`dsmp.learn.diffeo`); the GMR stays for the covariance.  The fixed-profile
    approach (speed set so the median start arrives within the tolerance in the median
    duration, rate ``alpha``): ``DIFFEO_FLOOR`` of it is the certified floor, and the speed
    close in is capped at ``DIFFEO_CAP alpha |y|``.  Where the map cannot straighten the
    demonstrations, the GMR repaired against ``V`` takes over (:func:`_share_with_gmr`)."""
    if representation == "axis-angle":
        raise DsmpError("--stability diffeo needs --orientation rotvec (the axis-angle state "
                        "is not a vector space)")
    per_demo, per_phase = _split_demos(states, phase)
    path = mean_path(per_demo, per_phase)
    # the map's stretch bounded at the demonstrations (every fourth sample) and the path
    diffeo = fit_diffeomorphism(path, attractor, guard=np.vstack([path, states[::4]]))
    tol = DEFAULT_TOLERANCE[representation]
    r_near = speed_scale(diffeo.forward_batch(starts), np.zeros(len(attractor)), duration,
                         rate, tol)
    # demonstrations that never leave the attractor (a held orientation) set no speed: then
    # the approach is exponential everywhere, as the global repair's
    v_near = r_near**2 if math.isfinite(r_near) else STILL_V_NEAR
    speeds, step = speed_profile(diffeo, states, velocities)
    if len(speeds):
        diffeo = diffeo.with_speeds(speeds, step, DIFFEO_CAP * rate)
        rate = DIFFEO_FLOOR * rate
    field = StableField(gmr, decay_rate=rate, v_near=v_near, diffeo=diffeo)
    if math.isfinite(r_near):
        field.far_rate = min(FAR_RATE / duration, rate)
        field.v_far = FAR_MARGIN**2 * float(np.max(np.sum(diffeo.forward_batch(states) ** 2,
                                                          axis=1)))
    if math.isfinite(r_near) and len(speeds):
        _share_with_gmr(field, starts, states, velocities, rate / DIFFEO_FLOOR)
    field.step_margin = min(options.step_margin, options.step_fraction * duration)
    return field


def _share_with_gmr(field: StableField, starts: np.ndarray, states: np.ndarray,
                    velocities: np.ndarray, fixed_rate: float) -> None:
    """The GMR's share of a diffeo field (:mod:`dsmp.learn.diffeo`): ``lambda_0 = 1`` when
    the pulled-back approach misses the demonstrated velocities (RMSE at the demonstrated
    states) by more than ``DIFFEO_GMR_GAIN`` times the GMR-blended field's, else 0 (the map
    straightens the demonstrations well enough: the pulled-back approach follows their path
    exactly).  ``w_b = DIFFEO_GMR_RADIUS w_0``, ``r_g = DIFFEO_GMR_NEAR w_0`` (``w_0`` the
    median start's ``|y|``), ``m alpha`` the fixed-profile rate."""
    phi = field.diffeo
    assert phi is not None
    w0 = float(np.median(np.linalg.norm(phi.forward_batch(starts), axis=1)))
    if not w0 > 0:
        return
    blended = phi.with_gmr(1.0, DIFFEO_GMR_RADIUS * w0, fixed_rate / field.decay_rate,
                           DIFFEO_GMR_NEAR * w0)
    errors = []
    for candidate in (phi, blended):
        field.diffeo = candidate
        miss = field.velocity_batch(states) - velocities
        errors.append(float(np.sqrt(np.mean(np.einsum("ni,ni->n", miss, miss)))))
    field.diffeo = blended if errors[0] > DIFFEO_GMR_GAIN * errors[1] else phi


def _split_demos(states: np.ndarray, phase: np.ndarray) -> tuple[list[np.ndarray],
                                                                  list[np.ndarray]]:
    """Stacked samples cut back into demonstrations where the phase restarts."""
    cuts = np.flatnonzero(np.diff(phase) < 0) + 1
    return np.split(states, cuts), np.split(phase, cuts)


def _lpv_field(states: np.ndarray, velocities: np.ndarray, gmm: Any,
               gmr: GaussianMixtureRegression, attractor: np.ndarray, rate: float,
               duration: float, options: FitOptions,
               lyapunov: Callable[[str], Lyapunov]) -> tuple[GaussianMixtureRegression,
                                                             StableField]:
    """``--stability lpv``: the GMM's activations over stable linear systems
    (:mod:`dsmp.learn.lpv`), ``P`` the quadratic Lyapunov function learned from the
    demonstrations (``lyapunov("quadratic")``)."""
    if options.orientation == "axis-angle" and len(attractor) == 4:
        raise DsmpError("--stability lpv needs --orientation rotvec (the axis-angle state "
                        "is not a vector space)")
    lyap = lyapunov("quadratic")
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


def lyapunov_of(states: np.ndarray, velocities: np.ndarray, attractor: np.ndarray,
                phase: np.ndarray, kind: str, options: FitOptions) -> Lyapunov:
    """The Lyapunov candidate of ``kind`` for these demonstrations
    (:func:`dsmp.learn.lyapunov.fit_lyapunov`): what ``--stability global`` uses with
    ``--lyapunov``, and ``lpv`` with ``quadratic``.  It depends on the demonstrations only,
    so the candidates of one fold share it."""
    return fit_lyapunov(states, velocities, attractor, kind=kind, n_terms=options.lyapunov_terms,
                        seed=options.seed, phase=phase)


def _system(*args: Any, path: str, **kwargs: Any) -> DynamicalSystem:
    """:func:`_build_system`, with numerical failures on degenerate data reported as one line
    naming the dataset."""
    try:
        return _build_system(*args, **kwargs)
    except (np.linalg.LinAlgError, FloatingPointError, ValueError, ZeroDivisionError) as exc:
        raise DsmpError(f"{args[0]} DS: cannot be fitted to these demonstrations ({exc}); check "
                        "them for outliers and unit mistakes, or try --stability local",
                        path) from None


def reference_target(dataset: Dataset) -> dict[str, list[float]] | None:
    """The demonstrations' mean target pose in the world frame (a default for reproduction)."""
    demos = [d for d in dataset.demos if d.target_position is not None]
    if not demos or dataset.position_dim not in (2, 3):
        return None
    # a planar task's target on its plane z = 0 (dsmp.policy.lift_planar)
    position = lift_planar(np.mean([d.target_position[-1] for d in demos], axis=0))
    quats = [d.target_quaternion[-1] for d in demos if d.target_quaternion is not None]
    if quats:
        quat = mean_quaternion(np.stack(quats))
    else:
        quat = np.array([1.0, 0.0, 0.0, 0.0])
    return {"position": [float(v) for v in position], "quaternion": [float(v) for v in quat]}


# ---- running the fits ---------------------------------------------------------------------


@dataclass
class _Outcome:
    """A job's value, or the exception it raised (re-raised where the value is used)."""

    value: Any = None
    error: BaseException | None = None

    def get(self) -> Any:
        if self.error is not None:
            raise self.error
        return self.value


class _Workers:
    """Independent jobs run side by side in ``n`` threads (in the calling thread for one);
    results in the order of the jobs, whatever the order they finish in."""

    def __init__(self, n: int, controller: ThreadpoolController) -> None:
        self.n = n
        self.controller = controller
        self.pool: ThreadPoolExecutor | None = None

    def _one_thread(self) -> None:
        # OpenMP's thread count is per thread (scikit-learn's k-means asks its own thread):
        # each worker is limited like the caller, for the worker's lifetime
        self.controller.limit(limits=1, user_api="openmp")

    def __enter__(self) -> _Workers:
        if self.n > 1:
            self.pool = ThreadPoolExecutor(max_workers=self.n, initializer=self._one_thread,
                                           thread_name_prefix="dsmp-fit")
        return self

    def __exit__(self, *exc: object) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)

    def run(self, fn: Callable[[Any], Any], items: Sequence[Any],
            units: Callable[[Any], int] = lambda item: 0) -> list[_Outcome]:
        """``fn(item)`` for every item; ``units(item)`` progress units per finished job."""
        if self.pool is None or len(items) <= 1:
            outcomes = []
            for item in items:
                try:
                    outcomes.append(_Outcome(value=fn(item)))
                except Exception as exc:
                    outcomes.append(_Outcome(error=exc))
                if units(item):
                    progress.tick(units(item))
            return outcomes
        futures = {self.pool.submit(fn, item): item for item in items}
        for done in as_completed(futures):
            if units(futures[done]):
                progress.tick(units(futures[done]))
        return [_outcome(f) for f in futures]


def _outcome(future: Future[Any]) -> _Outcome:
    error = future.exception()
    if error is not None and not isinstance(error, Exception):
        raise error  # KeyboardInterrupt and the like end the fit
    return _Outcome(value=None if error is not None else future.result(), error=error)


@contextmanager
def _fit_context(jobs: int, init: str) -> Iterator[_Workers]:
    """BLAS and OpenMP at one thread and k-means' convergence warnings silenced, set once
    around all the fits (neither is safe to change from worker threads), and the workers.
    scikit-learn (its k-means, a second to import) is loaded only for ``kmeans++``: the mesh
    initialisation runs its own Lloyd iterations (:func:`dsmp.learn.gmm.lloyd_labels`)."""
    if init != "mesh":
        from sklearn.cluster import KMeans  # noqa: F401  (its OpenMP runtime, before the limits)

    controller = ThreadpoolController()
    with controller.limit(limits=1), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=KMEANS_FEWER_CLUSTERS)
        with _Workers(jobs, controller) as workers:
            yield workers


# ---- what is fitted -------------------------------------------------------------------------

# a fit every candidate of a fold may share: ("em", demonstrations, K) or
# ("lyapunov", demonstrations, kind)
_FitKey = tuple[str, tuple[int, ...], Any]


@dataclass
class _Part:
    """One model of the policy (a DS or the coupling): the fits it needs (EM mixtures and
    Lyapunov candidates, by :data:`_FitKey`), and the first exception that ends it."""

    name: str
    path: str
    per_demo: list[np.ndarray]
    phases: list[np.ndarray]
    options: FitOptions
    fits: dict[_FitKey, _Outcome] = field(default_factory=dict)
    final: FitOptions | None = None  # the options of the fit on every demonstration
    error: BaseException | None = None

    @property
    def everything(self) -> tuple[int, ...]:
        return tuple(range(len(self.per_demo)))

    def stacked(self, idx: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
        """The samples ``[state; velocity]`` and their phases of demonstrations ``idx``."""
        return (np.vstack([self.per_demo[i] for i in idx]),
                np.concatenate([self.phases[i] for i in idx]))

    def fit(self, key: _FitKey) -> Any:
        """One shared fit (a job of round 1 or 3): here an EM fit."""
        _, idx, k = key
        data, phase = self.stacked(idx)
        return _fit_one(data, phase, self.options, k, self.name, self.path)

    def selection_fits(self) -> list[_FitKey]:
        """The fits the model selection needs (round 1)."""
        return []

    def final_fits(self) -> list[_FitKey]:
        """The EM fits on every demonstration (round 3): one K, or every K the data allow
        when K is chosen by BIC."""
        assert self.final is not None
        if self.final.components is not None:
            return [("em", self.everything, self.final.components)]
        n = sum(len(x) for x in self.per_demo)
        ks = range(self.final.min_components, self.final.max_components + 1)
        try:
            usable = usable_components(n, self.per_demo[0].shape[1], ks)
        except DsmpError as exc:
            raise DsmpError(f"{self.name} model: {exc.message}", exc.path or self.path
                            or None) from None
        return [("em", self.everything, k) for k in usable]

    def final_mixture(self) -> FitResult:
        """The EM fit on every demonstration (the lowest BIC when K was not given)."""
        assert self.final is not None
        results = [self.fits[key].get() for key in self.final_fits() if key[0] == "em"]
        if self.final.components is not None:
            return results[0]
        return lowest_bic(results)


def _lyapunov_kind(mode: str, options: FitOptions) -> str | None:
    """The Lyapunov candidate a stability mode learns (None: none)."""
    return {"global": options.lyapunov, "lpv": "quadratic"}.get(mode)


@dataclass
class _SystemPart(_Part):
    """A DS: its number of components and stability mode chosen by ``options.selection``
    (held-out rollouts, :mod:`dsmp.learn.selection`, or BIC), then fitted on every
    demonstration."""

    representation: str = ""
    variables: tuple[list[str], list[str]] = ([], [])
    attractor: np.ndarray = field(default_factory=lambda: np.zeros(0))
    durations: np.ndarray = field(default_factory=lambda: np.zeros(0))
    dt: float = 0.0
    modes: list[str] = field(init=False, default_factory=list)
    splits: list[tuple[list[int], list[int]]] = field(init=False, default_factory=list)
    candidates: list[tuple[int, str]] = field(init=False, default_factory=list)
    record: list[dict[str, Any]] | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        options = self.options
        d = self.per_demo[0].shape[1] // 2
        modes = [options.stability]
        if options.stability == "auto":
            modes = [m for m in options.auto_modes
                     if self.representation != "axis-angle" or m == "global"] or ["global"]
        self.modes = modes
        self.splits = folds(len(self.per_demo))
        if options.selection == "bic" or (options.components is not None and len(modes) == 1):
            self.final = replace(options, stability=modes[0])
            return
        n_samples = min(len(x) for x in self.per_demo) * max(len(self.per_demo) - 1, 1)
        ks = [k for k in options.candidate_components
              if options.min_components <= k <= options.max_components
              and k * (2 * d + 1) <= n_samples] or [options.min_components]
        if options.components is not None:
            ks = [options.components]
        if modes == ["diffeo"]:  # the smallest K (the GMR's: for the covariance, and for
            # the field only where the GMR gets a share, _share_with_gmr)
            self.final = replace(options, components=ks[0], stability="diffeo")
            return
        # diffeo: one candidate, the smallest K (its field depends on K only where the GMR
        # has a share, _share_with_gmr)
        self.candidates = [(k, m) for m in modes for k in (ks[:1] if m == "diffeo" else ks)]

    def fit(self, key: _FitKey) -> Any:
        """An EM fit, or the Lyapunov candidate of one kind for demonstrations ``idx``."""
        what, idx, kind = key
        if what == "em":
            return super().fit(key)
        data, phase = self.stacked(idx)
        d = data.shape[1] // 2
        return lyapunov_of(data[:, :d], data[:, d:], self.attractor, phase, kind, self.options)

    def selection_fits(self) -> list[_FitKey]:
        # one EM per fold and K, shared by the modes; one Lyapunov candidate per fold and
        # kind, shared by every K and mode that uses it
        keys: list[_FitKey] = [("em", tuple(train), k) for k, _ in self.candidates
                               for train, _ in self.splits]
        kinds = [_lyapunov_kind(mode, self.options) for _, mode in self.candidates]
        keys += [("lyapunov", tuple(train), kind) for kind in kinds if kind is not None
                 for train, _ in self.splits]
        return list(dict.fromkeys(keys))

    def final_fits(self) -> list[_FitKey]:
        assert self.final is not None
        kind = _lyapunov_kind(self.final.stability, self.final)
        lyap: list[_FitKey] = [] if kind is None else [("lyapunov", self.everything, kind)]
        return super().final_fits() + lyap

    def build(self, idx: tuple[int, ...], opts: FitOptions, result: FitResult) -> DynamicalSystem:
        d = self.per_demo[0].shape[1] // 2
        data, phase = self.stacked(idx)
        starts = np.stack([self.per_demo[i][0, :d] for i in idx])

        def lyapunov(kind: str) -> Lyapunov:  # learned once, a copy for each DS
            key = ("lyapunov", idx, kind)
            if key in self.fits:
                return replace(self.fits[key].get())
            return lyapunov_of(data[:, :d], data[:, d:], self.attractor, phase, kind, opts)

        return _system(self.name, self.representation, self.variables, data, phase, result,
                       self.attractor, starts, self.durations[list(idx)], self.dt, opts,
                       path=self.path, lyapunov=lyapunov)

    def score_jobs(self) -> list[tuple[int, str, int]]:
        return [(k, mode, f) for k, mode in self.candidates for f in range(len(self.splits))]

    def score(self, job: tuple[int, str, int]) -> list[RolloutScore] | Exception:
        """The held-out scores of candidate ``(K, mode)`` on one fold, or the exception its
        fit raised (a round 2 job)."""
        k, mode, f = job
        train, test = self.splits[f]
        d = self.per_demo[0].shape[1] // 2
        try:
            result = self.fits[("em", tuple(train), k)].get()
            ds = self.build(tuple(train), replace(self.options, components=k, stability=mode),
                            result)
        except Exception as exc:
            return exc
        return [rollout_score(ds, self.per_demo[i][:, :d], float(self.durations[i]),
                              self.per_demo[i][:, d:]) for i in test]

    def choose(self, scores: dict[tuple[int, str, int], _Outcome]) -> None:
        """The selected candidate (or BIC on everything when none can be fitted)."""
        try:
            (k, mode), self.record = tally(self.candidates, len(self.splits),
                                           lambda k, m, f: scores[(k, m, f)].get())
        except ValueError:  # no candidate fits: BIC on everything (it says why, in one line)
            self.final = replace(self.options, components=self.options.components,
                                 stability=self.modes[0], selection="bic")
            self.record = None
            return
        self.final = replace(self.options, components=k, stability=mode)

    def finish(self) -> DynamicalSystem:
        """The DS fitted on every demonstration (a round 4 job)."""
        assert self.final is not None
        ds = self.build(self.everything, self.final, self.final_mixture())
        if self.record is not None:
            ds.info["selection"] = {"criterion": "held-out rollouts (dsmp.learn.selection)",
                                    "chosen": {"components": self.final.components,
                                               "stability": self.final.stability},
                                    "candidates": self.record}
        return ds


@dataclass
class _CouplingPart(_Part):
    """The desired orientation as a function of position: a GMM over ``[x; r]``; with
    ``--select rollout`` its K is the one predicting the left-out demonstrations' orientation
    from their positions best (mean error, :func:`dsmp.learn.selection.folds`)."""

    rates: np.ndarray = field(default_factory=lambda: np.zeros(0))
    duration: float = 0.0
    in_dim: int = 3  # the GMR's inputs: x (3), or the phase s (1) or [x; s] (4)
    # the coupling of a fitted GMR (None: OrientationCoupling, make_coupling)
    make: Callable[[GaussianMixtureRegression], ProgressCoupling] | None = None
    ks: list[int] = field(init=False, default_factory=list)
    splits: list[tuple[list[int], list[int]]] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        options = self.options
        self.final = options
        if options.selection == "rollout" and options.components is None \
                and len(self.per_demo) > 1:
            self.ks = [k for k in options.candidate_components
                       if options.min_components <= k <= options.max_components]
        self.splits = folds(len(self.per_demo))

    def selection_fits(self) -> list[_FitKey]:
        return [("em", tuple(train), k) for k in self.ks for train, _ in self.splits]

    def choose(self) -> None:
        errors: dict[int, float] = {}
        for k in self.ks:
            try:
                total = []
                for train, test in self.splits:
                    g = self.fits[("em", tuple(train), k)].get().gmm
                    n = self.in_dim
                    reg = GaussianMixtureRegression(g.priors, g.means, g.covariances, in_dim=n)
                    held = np.vstack([self.per_demo[i] for i in test])
                    total.append(np.linalg.norm(reg.predict_batch(held[:, :n]) - held[:, n:],
                                                axis=1))
                errors[k] = float(np.mean(np.concatenate(total)))
            except DsmpError:
                continue
        if errors:
            self.final = replace(self.options,
                                 components=min(errors, key=lambda k: (errors[k], k)))

    def finish(self) -> OrientationCoupling | ProgressCoupling:
        """The coupling fitted on every demonstration (a round 4 job)."""
        gmm = self.final_mixture().gmm
        data = np.vstack(self.per_demo)
        gmr = GaussianMixtureRegression(gmm.priors, gmm.means, gmm.covariances,
                                        in_dim=self.in_dim)
        if self.make is not None:
            return self.make(gmr)
        return make_coupling(gmr, data[:, :3], data[:, 3:], self.rates, self.duration,
                             self.options.coupling_gain)


def _system_part(dataset: Dataset, name: str, representation: str,
                 variables: tuple[list[str], list[str]], keys: tuple[str, str],
                 attractor: np.ndarray, durations: np.ndarray, dt: float,
                 options: FitOptions) -> _SystemPart:
    return _SystemPart(
        name=name, path=dataset.path, options=options,
        per_demo=[np.hstack([getattr(demo, keys[0]), getattr(demo, keys[1])])
                  for demo in dataset.demos],
        phases=[demo.t / demo.t[-1] for demo in dataset.demos],
        representation=representation, variables=variables, attractor=attractor,
        durations=durations, dt=dt)


def _coupling_part(dataset: Dataset, durations: np.ndarray,
                   options: FitOptions) -> _CouplingPart:
    return _CouplingPart(
        name="coupling", path=dataset.path, options=options,
        per_demo=[np.hstack([d.position, d.rotvec]) for d in dataset.demos],
        phases=[d.t / d.t[-1] for d in dataset.demos],
        rates=np.vstack([d.rotvec_velocity for d in dataset.demos]),
        duration=float(np.median(durations)))


PROGRESS_TOLERANCE = 2e-3  # m: the progress coupling's phase ramps to 0 within it (the
# reproduction's arrival tolerance, dsmp reproduce --pos-tol)


def _progress_part(dataset: Dataset, durations: np.ndarray, options: FitOptions,
                   position: DynamicalSystem) -> _CouplingPart:
    """The desired orientation as a function of the fitted position DS's phase
    (:class:`dsmp.learn.coupling.ProgressCoupling`): a GMM over ``[s; r]`` or ``[x; s; r]``
    of the demonstrations, ``s`` from the certificate of ``position`` (so fitted after it;
    the held-out choice of its K uses the phases of that DS, fitted on every demonstration)."""
    assert position.field is not None
    pos_field = position.field
    kind = options.orientation_coupling
    scale = start_scale(pos_field, np.stack([d.position[0] for d in dataset.demos]))
    floor = options.progress_floor
    inputs = [phase_inputs(pos_field, d.position, scale, kind, floor) for d in dataset.demos]
    rates = np.vstack([d.rotvec_velocity for d in dataset.demos])
    duration = float(np.median(durations))
    positions = np.vstack([d.position for d in dataset.demos])
    rotvecs = np.vstack([d.rotvec for d in dataset.demos])

    def make(gmr: GaussianMixtureRegression) -> ProgressCoupling:
        return make_progress_coupling(gmr, pos_field, scale, np.vstack(inputs), positions,
                                      rotvecs, rates, duration, options.coupling_gain, floor,
                                      options.progress_pace, PROGRESS_TOLERANCE)

    return _CouplingPart(
        name="coupling", path=dataset.path, options=options,
        per_demo=[np.hstack([u, d.rotvec]) for u, d in zip(inputs, dataset.demos, strict=True)],
        phases=[d.t / d.t[-1] for d in dataset.demos], rates=rates, duration=duration,
        in_dim=inputs[0].shape[1], make=make)


def _run_fits(workers: _Workers, parts: Sequence[_Part],
              keys_of: Callable[[_Part], list[_FitKey]]) -> None:
    """Every shared fit the parts ask for and have not made yet, side by side."""
    jobs: list[tuple[_Part, _FitKey]] = []
    for part in parts:
        if part.error is not None:
            continue
        try:
            keys = keys_of(part)
        except Exception as exc:
            part.error = exc
            continue
        jobs += [(part, key) for key in keys if key not in part.fits]
    outcomes = workers.run(lambda job: job[0].fit(job[1]), jobs,
                           units=lambda job: int(job[1][0] == "em"))  # the bar counts EM fits
    for (part, key), outcome in zip(jobs, outcomes, strict=True):
        part.fits[key] = outcome


def _fit_parts(parts: Sequence[_SystemPart | _CouplingPart],
               workers: _Workers) -> list[_Outcome]:
    """The four rounds (module doc); each part's model, or the first exception that part
    raised, in the order of ``parts``."""
    systems = [p for p in parts if isinstance(p, _SystemPart)]
    couplings = [p for p in parts if isinstance(p, _CouplingPart)]
    # 1: the selection's EM fits and Lyapunov candidates
    _run_fits(workers, parts, lambda p: p.selection_fits())
    # 2: every candidate built and rolled out on its fold's left-out demonstrations
    jobs = [(p, job) for p in systems if p.error is None for job in p.score_jobs()]
    outcomes = workers.run(lambda j: j[0].score(j[1]), jobs)
    for part in systems:
        if part.candidates and part.error is None:
            scores = {job: out for (p, job), out in zip(jobs, outcomes, strict=True)
                      if p is part}
            try:
                part.choose(scores)
            except Exception as exc:
                part.error = exc
    for coupling in couplings:
        try:
            coupling.choose()
        except Exception as exc:
            coupling.error = exc
    # 3: the EM fits (and the Lyapunov candidate) on every demonstration
    _run_fits(workers, parts, lambda p: p.final_fits())
    # 4: the models
    todo = [p for p in parts if p.error is None]
    done = dict(zip((id(p) for p in todo),
                    workers.run(lambda p: p.finish(), todo), strict=True))
    return [_Outcome(error=p.error) if p.error is not None else done[id(p)] for p in parts]


def fit_policy(dataset: Dataset, options: FitOptions, jobs: int = 1) -> Policy:
    """Learn the position and/or orientation DS of ``dataset``; ``jobs`` threads run the
    independent fits (module doc; the model does not depend on it)."""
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
    if not (math.isfinite(options.progress_floor) and 0 <= options.progress_floor < 1):
        raise DsmpError(f"progress_floor must be in [0, 1), got {options.progress_floor}")
    if not (math.isfinite(options.progress_pace) and 0 <= options.progress_pace <= 100):
        raise DsmpError(f"progress_pace must be in [0, 100], got {options.progress_pace}")
    if options.decay_rate is not None and not options.decay_rate > 0:
        raise DsmpError(f"--decay-rate must be positive, got {options.decay_rate}")
    if options.samples_per_demo < 0:
        raise DsmpError(f"--samples-per-demo must be >= 0, got {options.samples_per_demo}")
    if jobs < 1:
        raise DsmpError(f"jobs must be at least 1, got {jobs}")
    dt = float(np.median(np.concatenate([np.diff(d.t) for d in dataset.demos])))
    dataset = thin(dataset, options.samples_per_demo)
    durations = np.array([d.t[-1] for d in dataset.demos])
    want_pos = options.which in ("both", "position")
    want_ori = options.which in ("both", "orientation")
    if options.which == "position" and not dataset.position_dim:
        raise DsmpError("has no position data; fit --only orientation", dataset.path)
    if options.which == "orientation" and not dataset.has_orientation:
        raise DsmpError("has no orientation data; fit --only position", dataset.path)
    parts: dict[str, _SystemPart | _CouplingPart] = {}
    if want_pos and dataset.position_dim:
        d = dataset.position_dim
        names = VARIABLES["cartesian" if d == 3 else "cartesian2"]
        parts["position"] = _system_part(dataset, "position", "cartesian", names,
                                         ("position", "velocity"), np.zeros(d), durations, dt,
                                         options)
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
        parts["orientation"] = _system_part(dataset, "orientation", options.orientation,
                                            VARIABLES[options.orientation], keys, attractor,
                                            durations, dt, options)
    # the coupling needs both DS: fitted alongside them, used only if both succeed
    if (options.orientation_coupling == "position" and "position" in parts
            and "orientation" in parts and dataset.position_dim == 3):
        parts["coupling"] = _coupling_part(dataset, durations, options)
    with _fit_context(jobs, options.init) as workers:
        models = dict(zip(parts, _fit_parts(list(parts.values()), workers), strict=True))
        position = models["position"].get() if "position" in models else None
        orientation = models["orientation"].get() if "orientation" in models else None
        # the phase is the fitted position DS's: its coupling is fitted after it
        if (options.orientation_coupling in PROGRESS_KINDS and position is not None
                and orientation is not None and position.dim == 3):
            part = _progress_part(dataset, durations, options, position)
            models["coupling"] = _fit_parts([part], workers)[0]
    coupling = models["coupling"].get() if "coupling" in models else None
    provenance = {
        "dataset": dataset.provenance.get("output", ""),
        "fit_options": asdict(options),
        "reference_target": reference_target(dataset),
    }
    return Policy(position=position, orientation=orientation, provenance=provenance,
                  coupling=coupling)
