"""The QP data of Eq. 9-10 for one control step, compiled with numba.

The same math as :meth:`dsmp.control.ik._Objective.build` and :func:`dsmp.control.ik.
step_bounds` (the NumPy reference, kept for the baselines and for ``compiled=False``);
``tests/test_kernel.py`` checks they agree to 1e-9.
"""

from __future__ import annotations

import numpy as np
from numba import njit

Array = np.ndarray


@njit(cache=True, inline="always")
def _mv(a: Array, x: Array) -> Array:
    """Matrix times vector by loops (BLAS calls cost more than the work at these sizes)."""
    out = np.zeros(a.shape[0])
    for i in range(a.shape[0]):
        s = 0.0
        for j in range(a.shape[1]):
            s += a[i, j] * x[j]
        out[i] = s
    return out


@njit(cache=True, inline="always")
def _mtv(a: Array, x: Array) -> Array:
    """Transposed matrix times vector by loops."""
    out = np.zeros(a.shape[1])
    for j in range(a.shape[1]):
        s = 0.0
        for i in range(a.shape[0]):
            s += a[i, j] * x[i]
        out[j] = s
    return out


@njit(cache=True, inline="always")
def _mm(a: Array, b: Array) -> Array:
    """Matrix product by loops."""
    out = np.zeros((a.shape[0], b.shape[1]))
    for i in range(a.shape[0]):
        for k in range(a.shape[1]):
            aik = a[i, k]
            for j in range(b.shape[1]):
                out[i, j] += aik * b[k, j]
    return out


@njit(cache=True, inline="always")
def _dot(a: Array, b: Array) -> float:
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@njit(cache=True)
def qp_data(jac: Array, p_dot: Array, omega: Array, w_x: Array, w_w: Array, theta: Array,
            theta_limit: Array, lower: Array, upper: Array, velocity_limit: Array,
            middle: Array, bounded: Array, dt: float, centering_weight: float,
            centering_gain: float, nullspace: bool, power: int, floor: float, damping: float,
            spread: float, ns_damping: float,
            rows: Array, cols: Array) -> tuple:
    """Eq. 9-10's ``P`` (its upper triangle in OSQP's order), ``q`` and the step's bounds
    (the limits checked at ``theta_limit + v dt``: ``theta`` itself, or with a motor lag the
    position the lagged joint would come to rest at, see :func:`dsmp.control.ik.step_bounds`)."""
    n = len(theta)
    jl, ja = jac[:3], jac[3:]
    p_lin = _mm(_mm(jl.T, w_x), jl)
    p_ang = _mm(_mm(ja.T, w_w), ja)
    p = p_lin + p_ang
    q = -(_mtv(jl, _mv(w_x, p_dot)) + _mtv(ja, _mv(w_w, omega)))
    has_x = np.any(w_x != 0.0)
    has_w = np.any(w_w != 0.0)
    n_traces = 0
    task_scale = np.inf
    if has_x:
        task_scale = min(task_scale, np.trace(w_x) / 3.0)
        n_traces += 1
    if has_w:
        task_scale = min(task_scale, np.trace(w_w) / 3.0)
        n_traces += 1
    if n_traces == 0:
        task_scale = 1.0
    scale = centering_weight * max(task_scale, 1e-12)
    away = np.zeros(n)
    w = np.zeros(n)
    for i in range(n):
        if bounded[i]:
            half = 0.5 * (upper[i] - lower[i])
            zeta = (theta[i] - middle[i]) / half
            w[i] = scale * (floor + zeta**power)
            away[i] = centering_gain * (middle[i] - theta[i])
    centre = away
    if nullspace and n_traces > 0:
        if has_x and has_w:
            j = jac
        elif has_x:
            j = jl
        else:
            j = ja
        gram = _mm(j, j.T)
        for i in range(gram.shape[0]):
            gram[i, i] += ns_damping * ns_damping
        centre = away - _mtv(j, np.linalg.solve(gram, _mv(j, away)))
    weaker = np.inf  # the smaller mean diagonal of the two task terms present
    if has_x:
        weaker = min(weaker, np.trace(p_lin) / n)
    if has_w:
        weaker = min(weaker, np.trace(p_ang) / n)
    scale = 0.0
    if n_traces > 0:
        scale = min(np.trace(p) / n, spread * weaker)
    reg = damping * scale + 1e-9 * max(task_scale, 1.0)
    for i in range(n):
        p[i, i] += w[i] + reg
        q[i] -= w[i] * centre[i]
    p = 0.5 * (p + p.T)
    px = np.empty(len(rows))
    for m in range(len(rows)):
        px[m] = p[rows[m], cols[m]]
    lb = -velocity_limit.copy()
    ub = velocity_limit.copy()
    for i in range(n):
        if bounded[i]:
            lb[i] = max(lb[i], (lower[i] - theta_limit[i]) / dt)
            ub[i] = min(ub[i], (upper[i] - theta_limit[i]) / dt)
    for i in range(n):
        lo, hi = lb[i], ub[i]
        lb[i] = min(lo, max(hi, 0.0))
        ub[i] = max(hi, min(lo, 0.0))
    return p, px, q, lb, ub
