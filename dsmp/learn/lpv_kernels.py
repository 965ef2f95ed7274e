"""The compiled kernels of the LPV fit (:mod:`dsmp.learn.lpv`): its objective and the Euler
step bisection.  A module of their own so that reading a model (which checks an LPV
certificate in NumPy) does not load numba."""

from __future__ import annotations

import numpy as np
from numba import njit

from dsmp.rotations import Array

RIDGE = 1e-8  # on the parameters, relative to the data's velocity scale


@njit(cache=True, nogil=True)
def contraction_of(a: Array, root: Array, inv_root: Array) -> tuple[float, float]:
    """``(sigma, m)`` of one system: ``M = P^{1/2} A P^{-1/2}``, ``sigma = -max eig
    sym(M)``, ``m = |M|`` (spectral norm)."""
    mk = root @ np.ascontiguousarray(a) @ inv_root
    sigma = -np.linalg.eigvalsh(0.5 * (mk + mk.T)).max()
    _, singular, _ = np.linalg.svd(mk)
    return sigma, singular[0]


@njit(cache=True, nogil=True)
def step_of(a: Array, root: Array, inv_root: Array) -> float:
    """``sigma / m^2`` of one system (infinite for ``M = 0``)."""
    sigma, norm = contraction_of(a, root, inv_root)
    if norm > 0.0:
        return sigma / max(norm, 1e-300) ** 2
    return np.inf


@njit(cache=True, nogil=True)
def slow_down(gains: Array, root: Array, inv_root: Array, alpha: float,
              step: float) -> Array:
    """:func:`dsmp.learn.lpv.slow_down` with ``P^{1/2}``, ``P^{-1/2}`` given: per system,
    bisection (60 halvings) on the blend ``b`` of ``(1 - b) A + b (-alpha I)`` whose Euler
    step :func:`step_of` reaches ``step``."""
    out = gains.copy()
    d = out.shape[1]
    eye = np.eye(d)
    for i in range(out.shape[0]):
        a = out[i].copy()
        if step_of(a, root, inv_root) >= step:
            continue
        lo, hi = 0.0, 1.0
        for _ in range(60):  # bisection on the blend: the step grows toward 1 / alpha
            mid = 0.5 * (lo + hi)
            if step_of((1 - mid) * a - mid * alpha * eye, root, inv_root) >= step:
                hi = mid
            else:
                lo = mid
        out[i] = (1 - hi) * a - hi * alpha * eye
    return out


@njit(cache=True, nogil=True)
def gains(theta: Array, p: Array, p_inv: Array, alpha: float, k: int,
          d: int) -> tuple[Array, Array, Array]:
    """``(A, L, B)`` of the parameters: per system ``L_k`` (lower triangle, row by row),
    ``S_k`` (upper triangle row by row, ``S = -S^T``), ``B_k = S_k - L_k L_k^T - alpha P^{-1}``
    and ``A_k = B_k P``."""
    ls = np.zeros((k, d, d))
    b = np.empty((k, d, d))
    a = np.empty((k, d, d))
    skew = np.zeros((d, d))
    idx = 0
    for c in range(k):
        for i in range(d):
            for j in range(i + 1):
                ls[c, i, j] = theta[idx]
                idx += 1
        for i in range(d):
            for j in range(i + 1, d):
                skew[i, j] = theta[idx]
                skew[j, i] = -theta[idx]
                idx += 1
        for i in range(d):
            for j in range(d):
                llt = 0.0
                for m in range(min(i, j) + 1):
                    llt += ls[c, i, m] * ls[c, j, m]
                b[c, i, j] = skew[i, j] - llt - alpha * p_inv[i, j]
        for i in range(d):
            for j in range(d):
                s = 0.0
                for m in range(d):
                    s += b[c, i, m] * p[m, j]
                a[c, i, j] = s
    return a, ls, b


@njit(cache=True, nogil=True)
def objective(theta: Array, q: Array, cross: Array, vv: float, p: Array, p_inv: Array,
              alpha: float, k: int, d: int, norm: float) -> tuple[float, Array]:
    """``J = |W M - V|^2 / norm + ridge |theta|^2`` and ``dJ/dtheta``.

    ``W`` (N, K d) holds ``h_ik (x_i - x*)``, ``M`` (K d, d) stacks ``M[(k, b), a] =
    A_k[a, b]``, so that row ``i`` of ``W M`` is ``sum_k h_ik A_k (x_i - x*)``; with the
    precomputed ``q = W^T W``, ``cross = W^T V`` and ``vv = |V|^2``:
    ``|W M - V|^2 = tr(M^T q M) - 2 tr(M^T cross) + vv`` and ``dJ/dM = 2 (q M - cross) /
    norm``, a cost independent of N.  Then ``dJ/dB_k = dJ/dA_k P``, ``dJ/dL_k = -(G + G^T)
    L_k`` and ``dJ/dS_k = G - G^T`` with ``G = dJ/dB_k``.
    """
    a, ls, _ = gains(theta, p, p_inv, alpha, k, d)
    kd = k * d
    m = np.empty((kd, d))
    for c in range(k):
        for row in range(d):
            for col in range(d):
                m[c * d + col, row] = a[c, row, col]
    total = vv
    g_m = np.empty((kd, d))
    for r in range(kd):
        for col in range(d):
            s = 0.0
            for t in range(kd):
                s += q[r, t] * m[t, col]
            total += m[r, col] * (s - 2.0 * cross[r, col])
            g_m[r, col] = 2.0 * (s - cross[r, col]) / norm
    ridge = 0.0
    for i in range(theta.shape[0]):
        ridge += theta[i] * theta[i]
    value = total / norm + RIDGE * ridge
    grad = np.empty_like(theta)
    g_a = np.empty((d, d))
    g_b = np.empty((d, d))
    idx = 0
    for c in range(k):
        for row in range(d):
            for col in range(d):
                g_a[row, col] = g_m[c * d + col, row]
        for i in range(d):
            for j in range(d):
                s = 0.0
                for t in range(d):
                    s += g_a[i, t] * p[t, j]
                g_b[i, j] = s
        for i in range(d):  # dJ/dL = -(G + G^T) L, lower triangle
            for j in range(i + 1):
                s = 0.0
                for t in range(d):
                    s += (g_b[i, t] + g_b[t, i]) * ls[c, t, j]
                grad[idx] = -s + 2.0 * RIDGE * theta[idx]
                idx += 1
        for i in range(d):  # dJ/dS = G - G^T, upper triangle
            for j in range(i + 1, d):
                grad[idx] = g_b[i, j] - g_b[j, i] + 2.0 * RIDGE * theta[idx]
                idx += 1
    return value, grad
