r"""Lyapunov function candidates learned from demonstrations (for ``--stability global``).

All candidates are weighted sums of asymmetric quadratic functions (WSAQF, after
Khansari-Zadeh & Billard's control-Lyapunov-function approach), in the coordinates
``u = (x - x*) / scale``:

``V(u) = u^T P_0 u + sum_l max(0, u^T P_l (u - mu_l))^2``

with ``P_0`` symmetric positive definite and every ``P_l`` symmetric positive semi-definite.
Then ``V(0) = 0``, ``V > 0`` elsewhere, ``V`` is continuously differentiable and radially
unbounded, and ``u . grad V(u) >= 2 u^T P_0 u > 0`` for ``u != 0`` (each active term adds
``2 s_l (s_l + u^T P_l u) >= 0``), so the attractor is the only critical point: ``grad V``
vanishes nowhere else.  That is what the on-line correction of :mod:`dsmp.learn.stability`
needs to make ``dV/dt < 0`` everywhere but the attractor.

Kinds: ``identity`` (``P_0 = I``, no terms: ``V = |u|^2``), ``quadratic`` (a learned
``P_0``), ``wsaqf`` (a learned ``P_0`` and ``n_terms`` asymmetric terms).  Learning minimises
``mean_i max(0, psi_i + m)^2`` over the demonstrations, with
``psi_i = grad V(u_i) . xdot_i / (|grad V(u_i)| |xdot_i|)`` the cosine between the gradient and
the demonstrated velocity: the demonstrations should run downhill.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from dsmp.learn.choices import LYAPUNOV_KINDS
from dsmp.rotations import Array

KINDS = LYAPUNOV_KINDS
_EPS_P0 = 0.05  # floor on P_0's eigenvalues, relative to their mean: condition number <~ 1/0.05
_MAX_POINTS = 600  # demonstration points used to learn V (evenly spaced subsample)


@dataclass
class Lyapunov:
    """``V(x) = u^T P0 u + sum_l max(0, u^T P_l (u - mu_l))^2``, ``u = (x - centre) / scale``."""

    kind: str
    p0: Array  # (d, d) SPD
    p: Array  # (L, d, d) PSD
    mu: Array  # (L, d)
    centre: Array  # (d,) the attractor
    scale: float
    agreement: float = float("nan")  # fraction of demonstrated velocities running downhill

    @property
    def dim(self) -> int:
        return len(self.centre)

    def value_and_gradient(self, x: Array) -> tuple[float, Array]:
        """``V(x)`` and ``grad_x V`` for one state."""
        u = (np.asarray(x, float) - self.centre) / self.scale
        value = float(u @ self.p0 @ u)
        grad = 2.0 * (self.p0 @ u)
        for p_l, mu_l in zip(self.p, self.mu, strict=True):
            s = float(u @ p_l @ (u - mu_l))
            if s > 0.0:
                value += s * s
                grad += 2.0 * s * (p_l @ (2.0 * u - mu_l))
        return value, grad / self.scale

    def _top_eigenvalues(self) -> tuple[float, Array]:
        cached = getattr(self, "_eig_cache", None)
        if cached is None:
            cached = (float(np.linalg.eigvalsh(self.p0).max()),
                      np.array([np.linalg.eigvalsh(p_l).max() for p_l in self.p]))
            object.__setattr__(self, "_eig_cache", cached)
        return cached

    def curvature_bound(self, x: Array) -> float:
        """Upper bound on the largest eigenvalue of the Hessian of ``V`` at ``x`` (x units).

        ``H = 2 P0 + sum_active (2 grad s_l grad s_l^T + 2 s_l (P_l + P_l^T))`` in ``u``.
        """
        top0, top = self._top_eigenvalues()
        u = (np.asarray(x, float) - self.centre) / self.scale
        bound = 2.0 * top0
        for p_l, mu_l, top_l in zip(self.p, self.mu, top, strict=True):
            s = float(u @ p_l @ (u - mu_l))
            if s > 0.0:
                grad_s = p_l @ (2.0 * u - mu_l)
                bound += 2.0 * float(grad_s @ grad_s) + 4.0 * s * float(top_l)
        return bound / self.scale**2

    def curvature_bound_batch(self, x: Array) -> Array:
        top0, top = self._top_eigenvalues()
        u = (np.atleast_2d(np.asarray(x, float)) - self.centre) / self.scale
        bound = np.full(len(u), 2.0 * top0)
        for p_l, mu_l, top_l in zip(self.p, self.mu, top, strict=True):
            s = np.einsum("ni,ij,nj->n", u, p_l, u - mu_l)
            grad_s = (2.0 * u - mu_l) @ p_l
            active = s > 0
            bound += active * (2.0 * np.einsum("ni,ni->n", grad_s, grad_s) + 4.0 * s * top_l)
        return bound / self.scale**2

    def value_and_gradient_batch(self, x: Array) -> tuple[Array, Array]:
        """``V`` (N,) and ``grad_x V`` (N, d) for rows of ``x``."""
        u = (np.atleast_2d(np.asarray(x, float)) - self.centre) / self.scale
        return _value_grad(u, self.p0, self.p, self.mu, self.scale)


def _value_grad(u: Array, p0: Array, p: Array, mu: Array, scale: float) -> tuple[Array, Array]:
    pu = u @ p0
    value = np.einsum("ni,ni->n", pu, u)
    grad = 2.0 * pu
    if len(p):
        pu_l = np.einsum("lij,nj->nli", p, u)  # P_l u
        pmu_l = np.einsum("lij,lj->li", p, mu)  # P_l mu_l
        s = np.einsum("nli,ni->nl", pu_l, u) - u @ pmu_l.T  # u^T P_l (u - mu_l)
        active = np.maximum(s, 0.0)
        value = value + (active**2).sum(axis=1)
        grad = grad + 2.0 * np.einsum("nl,nli->ni", active, 2.0 * pu_l - pmu_l[None])
    return value, grad / scale


def check_certificate(lyap: Lyapunov) -> str | None:
    """Why ``lyap`` is not a valid candidate (None if it is)."""
    if lyap.kind not in KINDS:
        return f"unknown Lyapunov kind {lyap.kind!r}"
    d = lyap.dim
    if lyap.p0.shape != (d, d) or lyap.p.ndim != 3 or lyap.p.shape[1:] != (d, d):
        return "Lyapunov matrices have the wrong shape"
    if lyap.mu.shape != (len(lyap.p), d):
        return "Lyapunov centres have the wrong shape"
    if not (np.isfinite(lyap.scale) and lyap.scale > 0):
        return "Lyapunov scale must be positive"
    for name, m in [("P0", lyap.p0), *((f"P{i + 1}", m) for i, m in enumerate(lyap.p))]:
        if not np.allclose(m, m.T, rtol=0, atol=1e-12 * max(1.0, np.abs(m).max())):
            return f"Lyapunov matrix {name} is not symmetric"
    if np.linalg.eigvalsh(lyap.p0).min() <= 0:
        return "Lyapunov matrix P0 is not positive definite"
    for i, m in enumerate(lyap.p):
        if np.linalg.eigvalsh(m).min() < -1e-12 * max(1.0, np.abs(m).max()):
            return f"Lyapunov matrix P{i + 1} is not positive semi-definite"
    return None


# ---- learning ---------------------------------------------------------------------------------
def _unpack(theta: Array, d: int, n_terms: int) -> tuple[Array, Array, Array, Array, Array]:
    """Parameters -> ``(L_0, P0, L_l, P_l, mu_l)``: ``P0 = L_0 L_0^T + eps tr/d I``,
    ``P_l = L_l L_l^T`` (``L`` lower triangular)."""
    tri = np.tril_indices(d)
    nt = len(tri[0])
    l0 = np.zeros((d, d))
    l0[tri] = theta[:nt]
    a0 = l0 @ l0.T
    p0 = a0 + (_EPS_P0 * np.trace(a0) / d + 1e-9) * np.eye(d)
    ls = np.zeros((n_terms, d, d))
    mu = np.empty((n_terms, d))
    i = nt
    for t in range(n_terms):
        ls[t][tri] = theta[i : i + nt]
        mu[t] = theta[i + nt : i + nt + d]
        i += nt + d
    return l0, p0, ls, ls @ ls.transpose(0, 2, 1), mu


_RIDGE = 1e-6  # keeps the parameters bounded (V's scale is otherwise free)


def _objective_and_gradient(
    theta: Array, u: Array, vdir: Array, d: int, terms: int, margin: float
) -> tuple[float, Array]:
    """``J = mean_i max(0, cos_i + m)^2 + ridge |theta|^2`` and ``dJ/dtheta`` (analytic).

    With ``g_i = grad V(u_i)`` and ``cos_i = g_i . v_i / |g_i|``, ``dJ/dg_i = G_i`` below; the
    chain rule then runs through ``g = 2 P0 u + sum_l 2 a_l P_l (2 u - mu_l)``,
    ``a_l = max(0, u^T P_l (u - mu_l))``, ``P_l = L_l L_l^T`` and
    ``P0 = A + eps tr(A)/d I``, ``A = L_0 L_0^T``.
    """
    n = len(u)
    tri = np.tril_indices(d)
    nt = len(tri[0])
    l0, p0, ls, ps, mus = _unpack(theta, d, terms)
    g = 2.0 * u @ p0
    cache = []
    for p_l, mu_l in zip(ps, mus, strict=True):
        w = 2.0 * u - mu_l
        s_l = np.einsum("ni,ij,nj->n", u, p_l, u - mu_l)
        a_l = np.maximum(s_l, 0.0)
        pw = w @ p_l
        g += 2.0 * a_l[:, None] * pw
        cache.append((w, s_l, a_l, pw))
    norm = np.linalg.norm(g, axis=1) + 1e-12
    cos = np.einsum("ni,ni->n", g, vdir) / norm
    hinge = np.maximum(cos + margin, 0.0)
    value = float(np.mean(hinge**2)) + _RIDGE * float(theta @ theta)
    r = 2.0 * hinge / n
    big_g = r[:, None] * (vdir - cos[:, None] * g / norm[:, None]) / norm[:, None]  # dJ/dg
    grad = np.empty_like(theta)
    m0 = 2.0 * big_g.T @ u
    ma = m0 + _EPS_P0 * np.trace(m0) / d * np.eye(d)
    grad[:nt] = ((ma + ma.T) @ l0)[tri]
    i = nt
    for ll, p_l, mu_l, (w, s_l, a_l, pw) in zip(ls, ps, mus, cache, strict=True):
        beta = np.einsum("ni,ni->n", big_g, pw) * (s_l > 0)
        m_l = 2.0 * (beta[:, None] * u).T @ (u - mu_l) + 2.0 * (a_l[:, None] * big_g).T @ w
        grad[i : i + nt] = ((m_l + m_l.T) @ ll)[tri]
        grad[i + nt : i + nt + d] = -2.0 * p_l @ ((beta[:, None] * u).sum(0)
                                                 + (a_l[:, None] * big_g).sum(0))
        i += nt + d
    return value, grad + 2.0 * _RIDGE * theta


def fit_lyapunov(
    states: Array,
    velocities: Array,
    attractor: Array,
    kind: str = "wsaqf",
    n_terms: int = 3,
    margin: float = 0.1,
    seed: int = 0,
    phase: Array | None = None,
    max_iter: int = 300,
) -> Lyapunov:
    """Learn a candidate ``V`` whose gradient opposes the demonstrated velocities."""
    if kind not in KINDS:
        raise ValueError(f"unknown Lyapunov kind {kind!r}; use one of {', '.join(KINDS)}")
    states = np.asarray(states, float)
    velocities = np.asarray(velocities, float)
    d = states.shape[1]
    centre = np.asarray(attractor, float)
    scale = float(np.sqrt(np.mean(np.sum((states - centre) ** 2, axis=1))))
    still = scale <= 1e-12  # the demonstrations never leave the attractor (rounding aside)
    scale = 1.0 if still else scale
    u = (states - centre) / scale
    speed = np.linalg.norm(velocities, axis=1)
    keep = speed > 1e-9 * max(float(speed.max()), 1e-300)
    if still or not keep.any():  # nothing to agree with: V = |x|^2
        kind = "identity"
        keep = np.ones(len(u), dtype=bool)
        speed = np.ones(len(u))
    u, vdir = u[keep], velocities[keep] / speed[keep, None]
    if phase is None:
        phase = np.linspace(0, 1, len(states))
    phase = np.asarray(phase, float)[keep]
    if len(u) > _MAX_POINTS:
        pick = np.linspace(0, len(u) - 1, _MAX_POINTS).round().astype(int)
        u, vdir, phase = u[pick], vdir[pick], phase[pick]

    def agreement(p0: Array, p: Array, mu: Array) -> float:
        _, g = _value_grad(u, p0, p, mu, 1.0)
        return float(np.mean(np.einsum("ni,ni->n", g, vdir) < 0))

    if kind == "identity":
        p0, p, mu = np.eye(d), np.zeros((0, d, d)), np.zeros((0, d))
        return Lyapunov(kind, p0, p, mu, centre, scale, agreement(p0, p, mu))
    terms = n_terms if kind == "wsaqf" else 0
    tri = np.tril_indices(d)
    rng = np.random.default_rng(seed)

    def objective(theta: Array) -> tuple[float, Array]:
        return _objective_and_gradient(theta, u, vdir, d, terms, margin)

    starts = []
    for restart in range(2 if terms else 1):
        theta = [np.eye(d)[tri]]
        for t in range(terms):
            # centres along the demonstrations (phase slices), small random shape
            inside = (phase >= t / terms) & (phase <= (t + 1) / terms)
            centre_t = u[inside].mean(axis=0) if inside.any() else u.mean(axis=0)
            shape = np.eye(d) * 0.5 + (0.1 if restart else 0.0) * rng.normal(size=(d, d))
            theta += [np.linalg.cholesky(shape @ shape.T + 1e-3 * np.eye(d))[tri], centre_t]
        starts.append(np.concatenate(theta))
    best = None
    for theta0 in starts:
        result = minimize(objective, theta0, jac=True, method="L-BFGS-B",
                          options={"maxiter": max_iter, "gtol": 1e-9})
        if best is None or result.fun < best.fun:
            best = result
    assert best is not None
    _, p0, _, p, mu = _unpack(best.x, d, terms)
    # V's scale is free: V -> c V (P0 -> c P0, P_l -> sqrt(c) P_l) with trace(P0) = d
    c = d / float(np.trace(p0))
    p0, p = c * p0, np.sqrt(c) * p
    p0 = 0.5 * (p0 + p0.T)
    p = 0.5 * (p + p.transpose(0, 2, 1))
    return Lyapunov(kind, p0, p, mu, centre, scale, agreement(p0, p, mu))
