r"""A mixture of stable linear systems (``dsmp fit --stability lpv``), after LPV-DS
(Figueroa & Billard 2018).

The GMR of Eq. 7 reads ``f(x) = sum_k h_k(x) (A_k x + b_k)``; where its local systems expand
or their offsets point past the target, motions leave the demonstrated path, overshoot or run
away, and a repair (``--stability global``) must then bend them.  Here the same activations
``h_k(x)`` (the GMM's, over the state) weigh linear systems that all converge to the target::

    f(x) = sum_k h_k(x) A_k (x - x*),   A_k = (S_k - L_k L_k^T - alpha P^{-1}) P

with ``P`` symmetric positive definite (a quadratic Lyapunov function ``V = (x - x*)^T P
(x - x*)`` learned so the demonstrations run downhill, :func:`dsmp.learn.lyapunov.
fit_lyapunov`), ``S_k`` skew-symmetric and ``L_k`` lower triangular.  Every such ``A_k``
satisfies ``A_k^T P + P A_k = -2 P (L_k L_k^T + alpha P^{-1}) P <= -2 alpha P`` (and every
matrix with that property has this form), so

    dV/dt = sum_k h_k (x - x*)^T (A_k^T P + P A_k) (x - x*) <= -2 alpha V

everywhere: global exponential convergence at a rate of at least ``alpha``, by construction
and checked exactly on load (the eigenvalues of ``P^{-1/2} (A_k^T P + P A_k) P^{-1/2}``), no
sampling.  The ``A_k`` minimise ``sum_i |x_dot_i - f(x_i)|^2`` over the demonstrations
(L-BFGS, analytic gradient).

Explicit Euler steps: with ``y = P^{1/2} (x - x*)`` and ``M = sum_k h_k M_k``,
``M_k = P^{1/2} A_k P^{-1/2}`` (contraction ``sigma_k``, norm ``m_k``), convexity gives
``|y + dt M y|^2 - |y|^2 <= sum_k h_k dt (dt m_k^2 - 2 sigma_k) |y|^2``: ``V`` falls at every
step of up to ``tau = min_k sigma_k / m_k^2`` (half of each system's limit), the certified step
stored in the model.  A system too fast for the required step is blended toward
``-alpha I`` until it is slow enough (:func:`slow_down`).

The covariance the IK needs is each component's residual covariance of the refit, so the model
is stored as an ordinary joint GMM over ``[x; x_dot]`` whose conditional systems are exactly the
``A_k`` (``mu_y = A_k (mu_x - x*)``, ``S_yx = A_k S_xx``, ``S_yy = C_k + A_k S_xx A_k^T``):
every reader, the compiled control step included, evaluates it as the GMR it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from dsmp.learn.gmr import GaussianMixtureRegression
from dsmp.rotations import Array


@dataclass
class LpvCertificate:
    """``P`` and ``alpha`` of a mixture of linear systems, and its certified Euler step."""

    p: Array  # (d, d) SPD
    alpha: float  # 1/s, guaranteed decay rate of sqrt V
    step: float  # s, Euler steps up to this keep V falling
    attractor: Array  # (d,) x*


def _sqrt_and_inverse(p: Array) -> tuple[Array, Array]:
    w, v = np.linalg.eigh(p)
    return (v * np.sqrt(w)) @ v.T, (v / np.sqrt(w)) @ v.T


def contractions(gains: Array, p: Array) -> tuple[Array, Array]:
    """Per system ``M_k = P^{1/2} A_k P^{-1/2}``: its contraction ``-max eig sym(M_k)`` and
    its norm ``|M_k|``."""
    root, inv_root = _sqrt_and_inverse(p)
    sigma, norm = np.empty(len(gains)), np.empty(len(gains))
    for i, a in enumerate(gains):
        mk = root @ a @ inv_root
        sigma[i] = -float(np.linalg.eigvalsh(0.5 * (mk + mk.T)).max())
        norm[i] = float(np.linalg.norm(mk, 2))
    return sigma, norm


def contraction(gains: Array, p: Array) -> tuple[float, float]:
    """``(sigma, m)``: the least contraction and the largest norm over the systems."""
    sigma, norm = contractions(gains, p)
    return float(sigma.min()), float(norm.max())


def euler_step(gains: Array, p: Array) -> float:
    """``min_k sigma_k / |M_k|^2``: Euler steps up to it keep ``V`` falling (module doc)."""
    sigma, norm = contractions(gains, p)
    return float(np.min(np.where(norm > 0, sigma / np.maximum(norm, 1e-300) ** 2, np.inf)))


def slow_down(gains: Array, p: Array, alpha: float, step: float) -> Array:
    """Each ``A_k`` whose Euler step ``sigma_k / |M_k|^2`` is below ``step`` blended toward
    ``-alpha I`` (step ``1 / alpha``), as little as makes it ``>= step``: a system faster
    than the control period can follow (often fitted to demonstrations that end still
    moving) is slowed, and still contracts at ``alpha`` at least."""
    from dsmp.learn import lpv_kernels  # compiled: loaded only to fit

    root, inv_root = _sqrt_and_inverse(p)
    return lpv_kernels.slow_down(np.array(gains, float), root, inv_root, float(alpha),
                                 float(step))


def fit_lpv(states: Array, velocities: Array, weights: Array, attractor: Array, p: Array,
            alpha: float, step: float, max_iter: int = 150) -> tuple[Array, Array]:
    """Stable ``A_k`` minimising ``sum_i |v_i - sum_k h_ik A_k (x_i - x*)|^2``, each with an
    Euler step of at least ``step`` (:func:`slow_down`), and each component's residual
    covariance ``C_k``.  ``weights``: ``h_ik`` (N, K)."""
    from dsmp.learn import lpv_kernels  # compiled: loaded only to fit

    x = np.asarray(states, float) - np.asarray(attractor, float)
    v = np.asarray(velocities, float)
    h = np.asarray(weights, float)
    n, d = x.shape
    k = h.shape[1]
    p = np.ascontiguousarray(p, dtype=float)
    p_inv = np.linalg.inv(p)
    tri = np.tril_indices(d)
    up = np.triu_indices(d, 1)
    scale = float(np.mean(np.sum(v**2, axis=1))) or 1.0
    w_all = (h[:, :, None] * x[:, None, :]).reshape(n, k * d)  # W: h_ik (x_i - x*)
    gram = np.ascontiguousarray(w_all.T @ w_all)
    cross = np.ascontiguousarray(w_all.T @ v)
    vv = float(np.sum(v * v))

    def objective(theta: Array) -> tuple[float, Array]:
        return lpv_kernels.objective(theta, gram, cross, vv, p, p_inv, float(alpha), k, d,
                                     n * scale)

    # start: each component's least-squares gain, projected onto the stable set for P
    theta0 = []
    for i in range(k):
        w = h[:, i]
        xtx = (x * w[:, None]).T @ x + 1e-9 * np.eye(d) * max(float(w.sum()), 1.0)
        a_ls = np.linalg.solve(xtx, (x * w[:, None]).T @ v).T
        b = a_ls @ p_inv
        sym = 0.5 * (b + b.T) + alpha * p_inv
        wq, vq = np.linalg.eigh(-sym)
        q = (vq * np.maximum(wq, 1e-6 * max(float(np.abs(wq).max()), 1e-12))) @ vq.T
        theta0.append(np.concatenate([np.linalg.cholesky(q + 1e-12 * np.eye(d))[tri],
                                      (0.5 * (b - b.T))[up]]))
    result = minimize(objective, np.concatenate(theta0), jac=True, method="L-BFGS-B",
                      options={"maxiter": max_iter, "gtol": 1e-10})
    a, _, _ = lpv_kernels.gains(result.x, p, p_inv, float(alpha), k, d)
    a = slow_down(a, p, alpha, step)
    cond = np.empty((k, d, d))
    floor = 1e-6 * scale * np.eye(d)
    for i in range(k):
        r = v - x @ a[i].T
        w = h[:, i]
        cond[i] = (r * w[:, None]).T @ r / max(float(w.sum()), 1e-12) + floor
    return a, 0.5 * (cond + cond.transpose(0, 2, 1))


def lpv_mixture(priors: Array, means_x: Array, covs_xx: Array, gains: Array, cond: Array,
                attractor: Array) -> GaussianMixtureRegression:
    """The joint GMM over ``[x; x_dot]`` whose GMR is ``sum_k h_k A_k (x - x*)`` with
    conditional covariances ``C_k``."""
    k, d = means_x.shape
    means = np.hstack([means_x, np.einsum("kij,kj->ki", gains, means_x - attractor)])
    covs = np.empty((k, 2 * d, 2 * d))
    for i in range(k):
        s_yx = gains[i] @ covs_xx[i]
        covs[i, :d, :d] = covs_xx[i]
        covs[i, d:, :d] = s_yx
        covs[i, :d, d:] = s_yx.T
        covs[i, d:, d:] = cond[i] + s_yx @ gains[i].T
    covs = 0.5 * (covs + covs.transpose(0, 2, 1))
    return GaussianMixtureRegression(priors, means, covs, in_dim=d)


def certify(gmr: GaussianMixtureRegression, attractor: Array, p: Array,
            alpha: float) -> LpvCertificate:
    """The certificate of a fitted mixture: ``alpha`` and the Euler step from its gains."""
    return LpvCertificate(p=p, alpha=alpha, step=euler_step(gmr.gains, p),
                          attractor=np.asarray(attractor, float))


def check_lpv(gmr: GaussianMixtureRegression, cert: LpvCertificate) -> str | None:
    """Why a loaded mixture is not the certified stable LPV system it claims (None if it is)."""
    p, attractor = cert.p, np.asarray(cert.attractor, float)
    d = gmr.in_dim
    if p.shape != (d, d) or not np.all(np.isfinite(p)):
        return "the LPV Lyapunov matrix P has the wrong shape or non-finite values"
    if not np.allclose(p, p.T, rtol=0, atol=1e-12 * max(1.0, float(np.abs(p).max()))):
        return "the LPV Lyapunov matrix P is not symmetric"
    if float(np.linalg.eigvalsh(0.5 * (p + p.T)).min()) <= 0:
        return "the LPV Lyapunov matrix P is not positive definite"
    if not (np.isfinite(cert.alpha) and cert.alpha > 0):
        return "the LPV decay rate alpha must be positive"
    if attractor.shape != (d,) or not np.all(np.isfinite(attractor)):
        return "the LPV attractor has the wrong shape or non-finite values"
    # f(x) = sum h_k (A_k x + b_k) must vanish at x*: b_k = -A_k x*
    offsets = gmr.offsets + np.einsum("kij,j->ki", gmr.gains, attractor)
    scale = max(1.0, float(np.abs(gmr.gains).max()) * max(1.0, float(np.abs(attractor).max())))
    if float(np.abs(offsets).max()) > 1e-8 * scale:
        return (f"the LPV systems do not all vanish at the attractor (offset "
                f"{float(np.abs(offsets).max()):.3g})")
    sigma, _ = contraction(gmr.gains, 0.5 * (p + p.T))
    if not sigma >= cert.alpha * (1 - 1e-6):
        return f"an LPV system contracts at {sigma:.3g}, less than alpha = {cert.alpha:.3g}"
    if not (0 < cert.step <= euler_step(gmr.gains, 0.5 * (p + p.T)) * (1 + 1e-6)):
        return f"the LPV Euler step {cert.step!r} is not within the certified bound"
    return None
