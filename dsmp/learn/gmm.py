"""Gaussian Mixture Model over ``[xi; xi_dot]`` (paper Eq. 4-6), fitted by k-means then EM.

``P(xi, xi_dot) = sum_k pi_k N([xi; xi_dot]; mu_k, Sigma_k)``.

Fitting works on standardised data ``z = (v - m) / s`` (per-dimension mean and standard
deviation, floored at 1e-3 of the RMS standard deviation so a constant dimension is still
regularised), which makes k-means and the regularisation independent of units.  The
regularisation is explicit: EM adds ``reg_covar`` to the diagonal of every standardised
covariance, i.e. ``reg_covar * s_i^2`` to dimension ``i`` in data units; that diagonal is
stored in the model file.

Initialisations (``init``):

* ``mesh`` (the paper): k-means seeded from a uniform mesh over the demonstrations' phase —
  centre ``k`` is the mean of the samples whose normalised time lies in ``[k/K, (k+1)/K)`` —
  then Lloyd iterations, then EM.  Deterministic.
* ``kmeans++``: k-means++ seeding (``seed``), then Lloyd, then EM.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from sklearn.cluster import KMeans
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture as SkGaussianMixture
from threadpoolctl import threadpool_limits

from dsmp.errors import DsmpError
from dsmp.rotations import Array

INITS = ("mesh", "kmeans++")


@dataclass
class GaussianMixture:
    """Mixture parameters: ``priors`` (K,), ``means`` (K, D), ``covariances`` (K, D, D)."""

    priors: Array
    means: Array
    covariances: Array

    @property
    def n_components(self) -> int:
        return len(self.priors)

    @property
    def dim(self) -> int:
        return self.means.shape[1]

    def log_pdf(self, x: Array) -> Array:
        """``log P(x)`` for rows of ``x`` (shape ``(N, D)``)."""
        x = np.atleast_2d(np.asarray(x, float))
        out = np.empty((len(x), self.n_components))
        for k in range(self.n_components):
            chol = np.linalg.cholesky(self.covariances[k])
            z = np.linalg.solve(chol, (x - self.means[k]).T)
            out[:, k] = (
                math.log(self.priors[k])
                - 0.5 * self.dim * math.log(2 * math.pi)
                - np.log(np.diag(chol)).sum()
                - 0.5 * (z * z).sum(axis=0)
            )
        peak = out.max(axis=1, keepdims=True)
        return (peak + np.log(np.exp(out - peak).sum(axis=1, keepdims=True)))[:, 0]


def with_background(gmm: GaussianMixture, states: Array, velocities: Array, attractor: Array,
                    prior: float, spread: float = 2.0, min_rate: float = 0.0) -> GaussianMixture:
    """``gmm`` and one more component, broad, whose linear system heads for the attractor.

    The added component has state mean ``m`` and covariance ``spread^2 Cov[x] + eps I`` (the
    demonstrations' spread, ``spread`` times wider), weight ``prior`` (the others are scaled
    by ``1 - prior``), and the linear system ``x_dot = -a (x - x*)`` with
    ``a = median |x_dot| / median |x - x*|`` over the demonstrations (their typical speed at
    their typical distance; at least ``min_rate``) and the demonstrations' velocity
    covariance as its conditional covariance.  Its density falls off slowest, so GMR (Eq. 7)
    weighs it in where the data thin out: near the demonstrations the field is theirs; far
    from them it blends, by the mixture's own density, into a straight approach at a
    demonstration-like speed instead of extrapolating the outermost local system (which can
    turn away or run off).
    """
    states = np.asarray(states, float)
    velocities = np.asarray(velocities, float)
    d = states.shape[1]
    offset = states - np.asarray(attractor, float)
    distance = float(np.median(np.linalg.norm(offset, axis=1)))
    speed = float(np.median(np.linalg.norm(velocities, axis=1)))
    rate = max(speed / distance if distance > 0 and speed > 0 else 1.0, min_rate)
    cov_x = np.atleast_2d(np.cov(states.T)) if len(states) > 1 else np.eye(d)
    eps = 1e-6 * max(float(np.trace(cov_x)) / d, 1e-300)
    cov_x = spread**2 * cov_x + eps * np.eye(d)
    cov_v = np.atleast_2d(np.cov(velocities.T)) if len(states) > 1 else np.eye(d)
    cov_v = cov_v + 1e-6 * max(float(np.trace(cov_v)) / d, 1e-300) * np.eye(d)
    gain = -rate * np.eye(d)
    mean_x = states.mean(axis=0)
    mean = np.concatenate([mean_x, gain @ (mean_x - np.asarray(attractor, float))])
    cov = np.block([[cov_x, cov_x @ gain.T], [gain @ cov_x, cov_v + gain @ cov_x @ gain.T]])
    return GaussianMixture(
        priors=np.append((1.0 - prior) * gmm.priors, prior),
        means=np.vstack([gmm.means, mean]),
        covariances=np.concatenate([gmm.covariances, 0.5 * (cov + cov.T)[None]]),
    )


def n_parameters(n_components: int, dim: int) -> int:
    """Free parameters of a full-covariance mixture: ``K-1 + K D + K D (D+1) / 2``."""
    return n_components - 1 + n_components * dim + n_components * dim * (dim + 1) // 2


def max_components(n_samples: int, dim: int) -> int:
    """Most components the data allow: each needs ``D + 1`` samples for a full covariance."""
    return n_samples // (dim + 1)


@dataclass
class FitResult:
    """A fitted mixture and how it was obtained."""

    gmm: GaussianMixture
    log_likelihood: float
    bic: float
    n_samples: int
    converged: bool
    n_iter: int
    reg_diagonal: Array  # added to the covariance diagonal, data units
    reg_covar: float  # relative to the per-dimension data variance
    init: str
    seed: int
    bic_curve: list[tuple[int, float]] = field(default_factory=list)


def _mesh_centres(z: Array, phase: Array, k: int) -> Array:
    edges = np.linspace(0.0, 1.0, k + 1)
    centres = np.empty((k, z.shape[1]))
    for i in range(k):
        inside = (phase >= edges[i]) & (phase < edges[i + 1] if i < k - 1 else phase <= 1.0)
        if inside.any():
            centres[i] = z[inside].mean(axis=0)
        else:  # no sample in that slice: the sample nearest in phase
            centres[i] = z[np.argmin(np.abs(phase - 0.5 * (edges[i] + edges[i + 1])))]
    return centres


def fit_gmm(*args: object, **kwargs: object) -> FitResult:
    """Fit a mixture (see :func:`_fit_gmm`), single-threaded.

    The data of a DS are small (thousands of samples): one thread is as fast as several, and
    OpenMP worker threads spinning against other processes on a busy machine can be 10x slower.
    """
    with threadpool_limits(limits=1):
        return _fit_gmm(*args, **kwargs)  # type: ignore[arg-type]


def _fit_gmm(
    data: Array,
    n_components: int,
    *,
    phase: Array | None = None,
    init: str = "mesh",
    seed: int = 0,
    reg_covar: float = 1e-3,
    max_iter: int = 500,
    tol: float = 1e-6,
) -> FitResult:
    """Fit a ``n_components`` mixture to rows of ``data`` (``(N, D)``)."""
    data = np.asarray(data, float)
    n, dim = data.shape
    if init not in INITS:
        raise DsmpError(f"unknown --init '{init}'; use one of {', '.join(INITS)}")
    if n_components < 1:
        raise DsmpError(f"--components must be at least 1, got {n_components}")
    limit = max_components(n, dim)
    if n_components > limit:
        raise DsmpError(
            f"--components {n_components} is more than the data allow: {n} samples of "
            f"dimension {dim} support at most {limit} components (each needs {dim + 1}); "
            "lower --components or add demonstrations"
        )
    if not np.all(np.isfinite(data)):
        raise DsmpError("training data hold NaN or infinite values")
    centre = data.mean(axis=0)
    scale = data.std(axis=0)
    # a (nearly) constant dimension — e.g. a fixed rotation axis — would get no regularisation
    # at all: floor every scale at 1e-3 of the typical one
    floor = 1e-3 * float(np.sqrt(np.mean(scale**2)))
    scale = np.maximum(scale, floor) if floor > 0 else np.ones_like(scale)
    z = (data - centre) / scale

    if init == "mesh":
        if phase is None:
            phase = np.linspace(0.0, 1.0, n)
        seeds = _mesh_centres(z, np.asarray(phase, float), n_components)
        km = KMeans(n_clusters=n_components, init=seeds, n_init=1, random_state=seed)
    else:
        km = KMeans(n_clusters=n_components, init="k-means++", n_init=4, random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        labels = km.fit_predict(z)
    weights = np.empty(n_components)
    precisions = np.empty((n_components, dim, dim))
    global_cov = np.cov(z.T) + reg_covar * np.eye(dim)
    for k in range(n_components):
        member = z[labels == k]
        weights[k] = max(len(member), 1)
        cov = np.cov(member.T) + reg_covar * np.eye(dim) if len(member) > dim else global_cov
        precisions[k] = np.linalg.inv(cov)
    weights /= weights.sum()
    means_init = np.stack(
        [z[labels == k].mean(axis=0) if (labels == k).any() else km.cluster_centers_[k]
         for k in range(n_components)]
    )
    em = SkGaussianMixture(
        n_components=n_components,
        covariance_type="full",
        reg_covar=reg_covar,
        max_iter=max_iter,
        tol=tol,
        weights_init=weights,
        means_init=means_init,
        precisions_init=0.5 * (precisions + precisions.transpose(0, 2, 1)),
        random_state=seed,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        em.fit(z)
    priors = np.asarray(em.weights_, float)
    priors = priors / priors.sum()
    means = centre + em.means_ * scale
    covs = em.covariances_ * scale[None, :, None] * scale[None, None, :]
    covs = 0.5 * (covs + covs.transpose(0, 2, 1))
    gmm = GaussianMixture(priors=priors, means=means, covariances=covs)
    log_likelihood = float(gmm.log_pdf(data).sum())
    bic = -2.0 * log_likelihood + n_parameters(n_components, dim) * math.log(n)
    return FitResult(
        gmm=gmm,
        log_likelihood=log_likelihood,
        bic=bic,
        n_samples=n,
        converged=bool(em.converged_),
        n_iter=int(em.n_iter_),
        reg_diagonal=reg_covar * scale**2,
        reg_covar=reg_covar,
        init=init,
        seed=seed,
    )


def fit_gmm_bic(
    data: Array,
    candidates: range | list[int],
    **kwargs: object,
) -> FitResult:
    """Fit each candidate number of components and keep the lowest BIC (curve recorded)."""
    n, dim = np.asarray(data).shape
    usable = [k for k in candidates if 1 <= k <= max_components(n, dim)]
    if not usable:
        raise DsmpError(
            f"{n} samples of dimension {dim} are too few for any mixture; add demonstrations"
        )
    results = [fit_gmm(data, k, **kwargs) for k in usable]  # type: ignore[arg-type]
    best = min(results, key=lambda r: r.bic)
    best.bic_curve = [(r.gmm.n_components, r.bic) for r in results]
    return best
