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
  then Lloyd iterations (:func:`lloyd_labels`, scikit-learn's, without importing it), then
  EM.  Deterministic.
* ``kmeans++``: k-means++ seeding (``seed``), then Lloyd, then EM.

EM (:func:`em_full`, compiled; it releases the GIL) starts from the k-means clusters'
weights, means and covariances and alternates

* E-step: ``log r_nk = log pi_k + log N(z_n; mu_k, Sigma_k) - log sum_j pi_j N(z_n; mu_j,
  Sigma_j)``, with ``Sigma_k^{-1} = U_k U_k^T`` (``U_k = L_k^{-T}``, ``L_k`` the Cholesky
  factor of ``Sigma_k``) so that ``(z - mu)^T Sigma^{-1} (z - mu) = |U^T (z - mu)|^2``;
* M-step: ``N_k = sum_n r_nk``, ``pi_k = N_k / N``, ``mu_k = sum_n r_nk z_n / N_k``,
  ``Sigma_k = sum_n r_nk (z_n - mu_k)(z_n - mu_k)^T / N_k + reg_covar I``;

until the mean log-likelihood (computed in the E-step) changes by less than ``tol`` or after
``max_iter`` iterations: the algorithm of scikit-learn's ``GaussianMixture(covariance_type=
"full")`` with those initial parameters.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from numba import njit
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


# scikit-learn's k-means warning when the data hold fewer distinct points than clusters
KMEANS_FEWER_CLUSTERS = "Number of distinct clusters"
LLOYD_MAX_ITER = 300  # scikit-learn's KMeans defaults
LLOYD_TOL = 1e-4


def lloyd_labels(z: Array, centres: Array, max_iter: int = LLOYD_MAX_ITER,
                 tol: float = LLOYD_TOL) -> Array | None:
    """k-means (Lloyd) from ``centres``, as scikit-learn's ``KMeans(init=centres, n_init=1)``
    runs it, without importing scikit-learn (a second of every ``dsmp fit``): each sample to
    its nearest centre (``argmin_k |c_k|^2 - 2 z . c_k``, on data centred at their mean), each
    centre to its samples' mean, until the labels repeat or the centres move by at most ``tol``
    times the mean variance (squared shifts summed), then the labels of the last centres.
    ``None`` when a cluster empties: scikit-learn's relocation of it is not reproduced here."""
    mean = z.mean(axis=0)
    x = z - mean
    c = np.array(centres, float) - mean
    limit = float(np.mean(np.var(z, axis=0))) * tol
    k = len(c)

    def nearest(c: Array) -> Array:
        return np.argmin(np.einsum("kd,kd->k", c, c)[None, :] - 2.0 * (x @ c.T), axis=1)

    previous = None
    for _ in range(max_iter):
        labels = nearest(c)
        counts = np.bincount(labels, minlength=k)
        if np.any(counts == 0):
            return None
        new = np.zeros_like(c)
        np.add.at(new, labels, x)
        new /= counts[:, None]
        shift = float(np.sum((new - c) ** 2))
        c = new
        if previous is not None and np.array_equal(labels, previous):
            return labels  # strict convergence: the labels are the last centres' already
        if shift <= limit:
            break
        previous = labels
    labels = nearest(c)
    return labels if np.all(np.bincount(labels, minlength=k) > 0) else None


def fit_gmm(*args: object, **kwargs: object) -> FitResult:
    """Fit a mixture (see :func:`fit_gmm_unlimited`), single-threaded, k-means' convergence
    warnings (fewer distinct clusters than asked) silenced.

    The data of a DS are small (thousands of samples): one thread is as fast as several, and
    OpenMP worker threads spinning against other processes on a busy machine can be 10x slower.
    """
    if kwargs.get("init", "mesh") != "mesh":
        from sklearn.cluster import KMeans  # noqa: F401  (its OpenMP runtime, before the limits)

    with threadpool_limits(limits=1), warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=KMEANS_FEWER_CLUSTERS)
        return fit_gmm_unlimited(*args, **kwargs)  # type: ignore[arg-type]


_LOG_2PI = math.log(2.0 * math.pi)
_TINY = 10.0 * float(np.finfo(float).eps)  # added to every N_k (as scikit-learn does)


@njit(cache=True, nogil=True)
def _precision_factors(cov: Array, prec: Array, log_det: Array) -> bool:
    """``U_k = L_k^{-T}`` (upper triangular, ``Sigma_k^{-1} = U_k U_k^T``) and
    ``log det U_k = -1/2 log det Sigma_k`` of every ``Sigma_k`` in ``cov`` (K, D, D), into
    ``prec`` and ``log_det``; False if some ``Sigma_k`` is not positive definite."""
    k, d = cov.shape[0], cov.shape[1]
    chol = np.empty((d, d))
    for c in range(k):
        for j in range(d):  # Cholesky-Banachiewicz, column by column
            s = cov[c, j, j]
            for m in range(j):
                s -= chol[j, m] * chol[j, m]
            if not s > 0.0:  # also catches NaN
                return False
            chol[j, j] = math.sqrt(s)
            for i in range(j + 1, d):
                s = cov[c, i, j]
                for m in range(j):
                    s -= chol[i, m] * chol[j, m]
                chol[i, j] = s / chol[j, j]
        # X = L^{-1} by forward substitution (lower triangular); U = X^T
        total = 0.0
        for col in range(d):
            for i in range(d):
                if i < col:
                    prec[c, col, i] = 0.0  # U[col, i] = X[i, col] = 0 above X's diagonal
                    continue
                s = 1.0 if i == col else 0.0
                for m in range(col, i):
                    s -= chol[i, m] * prec[c, col, m]
                prec[c, col, i] = s / chol[i, i]
            total += math.log(prec[c, col, col])
        log_det[c] = total
    return True


# a responsibility below exp(-600) (~1e-261) is taken as 0: next to the other terms of its sums
# it is far below double precision's resolution, and it keeps the arithmetic out of subnormal
# numbers (10-40x slower)
_LOG_FLUSH = -600.0


@njit(cache=True, nogil=True, inline="always")
def _dot4(a: Array, b: Array) -> float:
    """``sum_i a_i b_i`` in a fixed order (four interleaved partial sums, then
    ``(s0 + s1) + (s2 + s3)``; no fast-math reassociation, so the result does not depend on
    vector width or memory alignment) with four times the instruction-level parallelism of
    one running sum."""
    n = a.shape[0]
    n4 = n - n % 4
    s0 = s1 = s2 = s3 = 0.0
    for i in range(0, n4, 4):
        s0 += a[i] * b[i]
        s1 += a[i + 1] * b[i + 1]
        s2 += a[i + 2] * b[i + 2]
        s3 += a[i + 3] * b[i + 3]
    for i in range(n4, n):
        s0 += a[i] * b[i]
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, nogil=True)
def em_full(zt: Array, weights: Array, means: Array, covariances: Array, reg_covar: float,
            max_iter: int, tol: float) -> tuple[Array, Array, Array, int, bool, bool]:
    """EM for a full-covariance mixture on the columns of ``zt`` (D, N: the samples
    transposed, so the inner loops run over samples) from the given parameters (see the
    module doc): ``(weights, means, covariances, n_iter, converged, ok)``; ``ok`` is False
    when a covariance stopped being positive definite."""
    d, n = zt.shape
    k = weights.shape[0]
    w = weights.copy()
    mu = means.copy()
    cov = covariances.copy()
    prec = np.zeros((k, d, d))
    log_det = np.empty(k)
    if not _precision_factors(cov, prec, log_det):
        return w, mu, cov, 0, False, False
    resp = np.empty((k, n))  # log-densities, then responsibilities
    diff = np.empty((d, n))
    weighted = np.empty((d, n))
    y = np.empty(n)
    sq = np.empty(n)
    best = np.empty(n)
    acc = np.empty(n)
    ones = np.ones(n)
    lower = -np.inf
    n_iter = 0
    converged = False
    for it in range(1, max_iter + 1):
        previous = lower
        # E-step: log pi_c N(z_i; mu_c, Sigma_c) = const_c - |U_c^T (z_i - mu_c)|^2 / 2
        for c in range(k):
            const = -0.5 * d * _LOG_2PI + log_det[c] + math.log(w[c])
            for m in range(d):
                centre = mu[c, m]
                for i in range(n):
                    diff[m, i] = zt[m, i] - centre
            sq[:] = 0.0
            for j in range(d):  # y = (U^T (z - mu))_j = sum_{m <= j} U[m, j] (z - mu)_m
                u = prec[c, 0, j]
                for i in range(n):
                    y[i] = u * diff[0, i]
                for m in range(1, j + 1):
                    u = prec[c, m, j]
                    for i in range(n):
                        y[i] += u * diff[m, i]
                for i in range(n):
                    sq[i] += y[i] * y[i]
            for i in range(n):
                resp[c, i] = const - 0.5 * sq[i]
        # log-sum-exp over the components, per sample
        best[:] = resp[0]
        for c in range(1, k):
            for i in range(n):
                best[i] = max(best[i], resp[c, i])
        acc[:] = 0.0
        for c in range(k):
            for i in range(n):
                t = resp[c, i] - best[i]
                e = math.exp(t) if t > _LOG_FLUSH else 0.0
                resp[c, i] = e
                acc[i] += e
        total = 0.0
        for i in range(n):
            total += best[i] + math.log(acc[i])
            acc[i] = 1.0 / acc[i]
        for c in range(k):
            for i in range(n):
                resp[c, i] *= acc[i]
        lower = total / n
        # M-step
        mass = 0.0
        for c in range(k):
            r = resp[c]
            nk = _dot4(r, ones) + _TINY
            w[c] = nk
            mass += nk
            for m in range(d):
                mu[c, m] = _dot4(r, zt[m]) / nk
            for m in range(d):
                centre = mu[c, m]
                for i in range(n):
                    delta = zt[m, i] - centre
                    diff[m, i] = delta
                    weighted[m, i] = r[i] * delta
            for a in range(d):
                for b in range(a + 1):
                    v = _dot4(weighted[a], diff[b]) / nk
                    cov[c, a, b] = v
                    cov[c, b, a] = v
                cov[c, a, a] += reg_covar
        for c in range(k):
            w[c] /= mass
        n_iter = it
        if not _precision_factors(cov, prec, log_det):
            return w, mu, cov, n_iter, False, False
        if abs(lower - previous) < tol:
            converged = True
            break
    return w, mu, cov, n_iter, converged, True


def fit_gmm_unlimited(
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
    """Fit a ``n_components`` mixture to rows of ``data`` (``(N, D)``) as it is: the BLAS and
    OpenMP thread limits and the warning filters are the caller's (:func:`fit_gmm` sets them;
    a caller running fits in threads sets them once around all of them, since neither is
    thread-safe to change)."""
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
    z = np.ascontiguousarray((data - centre) / scale)

    labels, km = None, None
    if init == "mesh":
        if phase is None:
            phase = np.linspace(0.0, 1.0, n)
        seeds = _mesh_centres(z, np.asarray(phase, float), n_components)
        labels = lloyd_labels(z, seeds)
    if labels is None:  # k-means++, or a mesh cluster emptied: scikit-learn's k-means
        from sklearn.cluster import KMeans  # a second to import: only when needed

        km = (KMeans(n_clusters=n_components, init=seeds, n_init=1, random_state=seed)
              if init == "mesh" else
              KMeans(n_clusters=n_components, init="k-means++", n_init=4, random_state=seed))
        with threadpool_limits(limits=1, user_api="openmp"):  # its runtime, loaded just now
            labels = km.fit_predict(z)
    weights = np.empty(n_components)
    covs_init = np.empty((n_components, dim, dim))
    global_cov = np.cov(z.T) + reg_covar * np.eye(dim)
    for k in range(n_components):
        member = z[labels == k]
        weights[k] = max(len(member), 1)
        covs_init[k] = np.cov(member.T) + reg_covar * np.eye(dim) if len(member) > dim \
            else global_cov
    weights /= weights.sum()
    means_init = np.stack(
        [z[labels == k].mean(axis=0) if (labels == k).any() or km is None
         else km.cluster_centers_[k]
         for k in range(n_components)]
    )
    em_weights, em_means, em_covs, n_iter, converged, ok = em_full(
        np.ascontiguousarray(z.T), weights, np.ascontiguousarray(means_init),
        0.5 * (covs_init + covs_init.transpose(0, 2, 1)), float(reg_covar), int(max_iter),
        float(tol))
    if not ok:
        raise ValueError(
            "Fitting the mixture model failed because some components have ill-defined "
            "empirical covariance (for instance caused by singleton or collapsed samples). "
            "Try to decrease the number of components, increase reg_covar, or scale the "
            "input data.")
    priors = np.asarray(em_weights, float)
    priors = priors / priors.sum()
    means = centre + em_means * scale
    covs = em_covs * scale[None, :, None] * scale[None, None, :]
    covs = 0.5 * (covs + covs.transpose(0, 2, 1))
    gmm = GaussianMixture(priors=priors, means=means, covariances=covs)
    log_likelihood = float(gmm.log_pdf(data).sum())
    bic = -2.0 * log_likelihood + n_parameters(n_components, dim) * math.log(n)
    return FitResult(
        gmm=gmm,
        log_likelihood=log_likelihood,
        bic=bic,
        n_samples=n,
        converged=bool(converged),
        n_iter=int(n_iter),
        reg_diagonal=reg_covar * scale**2,
        reg_covar=reg_covar,
        init=init,
        seed=seed,
    )


def usable_components(n_samples: int, dim: int, candidates: range | list[int]) -> list[int]:
    """The candidates the data allow (:func:`max_components`); a user error if none."""
    usable = [k for k in candidates if 1 <= k <= max_components(n_samples, dim)]
    if not usable:
        raise DsmpError(
            f"{n_samples} samples of dimension {dim} are too few for any mixture; add "
            "demonstrations"
        )
    return usable


def lowest_bic(results: list[FitResult]) -> FitResult:
    """The fit of lowest BIC (the first of equals), with the curve of all recorded."""
    best = min(results, key=lambda r: r.bic)
    best.bic_curve = [(r.gmm.n_components, r.bic) for r in results]
    return best


def fit_gmm_bic(
    data: Array,
    candidates: range | list[int],
    **kwargs: object,
) -> FitResult:
    """Fit each candidate number of components and keep the lowest BIC (curve recorded)."""
    n, dim = np.asarray(data).shape
    usable = usable_components(n, dim, candidates)
    return lowest_bic([fit_gmm(data, k, **kwargs) for k in usable])  # type: ignore[arg-type]
