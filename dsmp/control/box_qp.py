r"""An exact solver for the box-constrained QP of Eq. 9-10, compiled with numba.

.. math::  \min_x \tfrac12 x^T P x + q^T x \quad\text{s.t.}\quad lb \le x \le ub,
           \qquad P = P^T \succ 0

by a primal active-set method, warm-started from the previous control step's solution:

* start from the warm start clipped into the box; the working set is the bounds it sits on
  (``lb == ub`` fixes a coordinate for good);
* each iteration solves the equality-constrained subproblem on the free set ``F`` (Cholesky
  of ``P_FF``): ``x_F = -P_FF^{-1} (q_F + P_FA x_A)``;
* if that point leaves the box, step towards it as far as the box allows (ratio test) and add
  the blocking bound(s);
* otherwise compute the multipliers ``g = P x + q`` of the working set (``g_i >= 0`` at a
  lower bound, ``g_i <= 0`` at an upper one); stop when none is negative beyond rounding
  (KKT), else release the bound with the most negative scaled multiplier
  ``lambda_i / sqrt(P_ii)`` (the one whose release, the other coordinates held, lowers the
  objective most: by ``lambda_i^2 / (2 P_ii)``).

Every iterate is feasible and the objective never rises, so when the iteration cap stops it
the point handed back is the best found.  Against cycling by rounding (degenerate, zero
multipliers with an ill-conditioned ``P``): a multiplier counts as negative only beyond
``MULTIPLIER_TOL`` times the size of the terms summing to it; a release after which the
subproblem does not move the point inwards (its exact answer would) is undone and that bound
kept until the point moves; and a working set met again at a subproblem's solution (which
exact arithmetic rules out: the objective falls strictly between them) ends the solve, the
point being optimal to within rounding.  Cholesky is insensitive to diagonal scaling, so
very unequal task weights cost no accuracy beyond the conditioning of the scaled ``P``.

The loops are written out (no BLAS: at n = 6-7 a call costs more than the work), as in
:mod:`dsmp.control.qp_kernel`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

Array = np.ndarray

SOLVED, ITERATION_CAP, INVALID = 0, 1, 2
EPS = 2.220446049250313e-16
# a working-set multiplier below -MULTIPLIER_TOL x (sum_j |P_ij x_j| + |q_i|) is released
MULTIPLIER_TOL = 1e-12
# bounds reached within this fraction of the step length are added together (ties)
TIE_TOL = 1e-12
# how many of the last working sets solved exactly are remembered (to catch cycles)
RECENT = 64


@njit(cache=True)
def default_max_iter(n: int) -> int:
    """The iteration cap used when ``max_iter <= 0``: ``10 n + 20``."""
    return 10 * n + 20


@njit(cache=True)
def _safe_point(lb: Array, ub: Array, n: int) -> Array:
    """Zeros, clipped into the box coordinate by coordinate where that is finite."""
    x = np.zeros(n)
    m = min(n, lb.shape[0], ub.shape[0])
    for i in range(m):
        lo, hi = lb[i], ub[i]
        if lo <= hi:  # False for NaN
            v = min(max(0.0, lo), hi)
            if math.isfinite(v):
                x[i] = v
    return x


@njit(cache=True)
def _valid(p: Array, q: Array, lb: Array, ub: Array) -> bool:
    """Shapes agree; P, q and the bounds are finite; ``lb <= ub``."""
    n = q.shape[0]
    if p.shape[0] != n or p.shape[1] != n or lb.shape[0] != n or ub.shape[0] != n:
        return False
    for i in range(n):
        if not (math.isfinite(q[i]) and math.isfinite(lb[i]) and math.isfinite(ub[i])):
            return False
        if lb[i] > ub[i]:
            return False
        for j in range(n):
            if not math.isfinite(p[i, j]):
                return False
    return True


@njit(cache=True)
def _cholesky(a: Array, m: int, rel: float) -> bool:
    """``a[:m, :m] = L L^T`` in place (lower triangle); False if a pivot is not above ``rel``
    times its diagonal entry (a scale-free test: unequal weights do not trip it)."""
    for j in range(m):
        d = a[j, j]
        floor = rel * d
        for k in range(j):
            d -= a[j, k] * a[j, k]
        if not (d > floor and d > 0.0):  # also catches NaN
            return False
        d = math.sqrt(d)
        a[j, j] = d
        for i in range(j + 1, m):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / d
    return True


@njit(cache=True)
def _cholesky_solve(a: Array, m: int, b: Array) -> None:
    """``b[:m] <- (L L^T)^{-1} b[:m]`` with the factor from :func:`_cholesky`."""
    for i in range(m):
        s = b[i]
        for k in range(i):
            s -= a[i, k] * b[k]
        b[i] = s / a[i, i]
    for i in range(m - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, m):
            s -= a[k, i] * b[k]
        b[i] = s / a[i, i]


@njit(cache=True)
def solve_box_qp(p: Array, q: Array, lb: Array, ub: Array, x0: Array,
                 max_iter: int) -> tuple[Array, int, int]:
    """``argmin 1/2 x^T P x + q^T x`` over ``lb <= x <= ub``: ``(x, status, iterations)``.

    ``status``: 0 solved (KKT within rounding), 1 iteration cap hit (``x`` the best feasible
    point found), 2 invalid data (non-finite ``P``/``q``/bounds, shapes that disagree,
    ``lb > ub``, ``P`` not numerically positive definite, or data so large that the solve
    overflows): ``x`` is then zeros clipped into
    the box where it is valid, else zeros.  ``x`` is never NaN and always within
    ``[lb, ub]`` exactly.  ``x0`` is the warm start (clipped into the box; non-finite entries
    or a wrong length count as zeros); it is not modified.  ``max_iter <= 0`` means
    ``10 n + 20``.  One iteration is one subproblem solve; P's symmetric part is used.
    """
    n = q.shape[0]
    if not _valid(p, q, lb, ub):
        return _safe_point(lb, ub, n), INVALID, 0
    cap = max_iter if max_iter > 0 else default_max_iter(n)
    s = np.empty((n, n))
    work = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            v = 0.5 * (p[i, j] + p[j, i])
            s[i, j] = v
            work[i, j] = v
    # numerically positive definite: every Cholesky pivot above n eps times its diagonal
    # entry (the diagonally scaled P's condition number below about 1 / (n eps))
    if not _cholesky(work, n, n * EPS):
        return _safe_point(lb, ub, n), INVALID, 0
    full_factor = True  # work holds the factor of all of P (the all-free subproblem's)

    x = np.empty(n)
    y = np.empty(n)
    free = np.empty(n, dtype=np.int64)
    side = np.zeros(n, dtype=np.int8)  # 0 free, -1 at lb, +1 at ub, 2 fixed (lb == ub)
    held = np.zeros(n, dtype=np.bool_)  # releases undone as rounding, until the point moves
    seen = np.empty((RECENT, n), dtype=np.int8)  # the last working sets solved exactly
    n_seen = 0
    warm = x0.shape[0] == n
    for i in range(n):
        v = x0[i] if warm else 0.0
        if not math.isfinite(v):
            v = 0.0
        if lb[i] == ub[i]:
            x[i] = lb[i]
            side[i] = 2
        elif v <= lb[i]:
            x[i] = lb[i]
            side[i] = -1
        elif v >= ub[i]:
            x[i] = ub[i]
            side[i] = 1
        else:
            x[i] = v

    status = ITERATION_CAP
    iterations = 0
    released = -1  # the bound released last (its side kept in released_side)
    released_side = 0
    while iterations < cap:
        iterations += 1
        # the subproblem on the free set: P_FF x_F = -(q_F + P_FA x_A)
        nf = 0
        for i in range(n):
            if side[i] == 0:
                free[nf] = i
                nf += 1
        for a in range(nf):
            i = free[a]
            r = -q[i]
            for j in range(n):
                if side[j] != 0:
                    r -= s[i, j] * x[j]
            y[a] = r
        if not (full_factor and nf == n):
            for a in range(nf):
                i = free[a]
                for b in range(a + 1):
                    work[a, b] = s[i, free[b]]
            if not _cholesky(work, nf, 0.0):
                break  # a pivot lost to rounding: keep the best point so far
        full_factor = False
        _cholesky_solve(work, nf, y)
        finite = True
        for a in range(nf):
            if not math.isfinite(y[a]):
                finite = False
        if not finite:  # overflow: the data's scale is beyond double precision
            return _safe_point(lb, ub, n), INVALID, iterations
        if released >= 0:
            # the exact subproblem moves a released bound inwards (its multiplier was
            # negative); if it does not, the multiplier's sign was rounding: undo
            for a in range(nf):
                if free[a] == released:
                    d = y[a] - x[released]
                    if (released_side < 0 and d <= 0.0) or (released_side > 0 and d >= 0.0):
                        side[released] = released_side
                        held[released] = True
                        nf = -1  # x stays the subproblem's solution: choose again
                    break
            released = -1
        if nf >= 0:
            # ratio test: the longest step towards y within the box
            alpha = 1.0
            for a in range(nf):
                i = free[a]
                if y[a] > ub[i]:
                    alpha = min(alpha, (ub[i] - x[i]) / (y[a] - x[i]))
                elif y[a] < lb[i]:
                    alpha = min(alpha, (lb[i] - x[i]) / (y[a] - x[i]))
            if alpha < 1.0:
                reach = alpha + TIE_TOL * alpha + EPS
                for a in range(nf):
                    i = free[a]
                    d = y[a] - x[i]
                    v = x[i] + alpha * d
                    if y[a] > ub[i] and (v >= ub[i] or (ub[i] - x[i]) / d <= reach):
                        x[i] = ub[i]
                        side[i] = 1
                    elif y[a] < lb[i] and (v <= lb[i] or (lb[i] - x[i]) / d <= reach):
                        x[i] = lb[i]
                        side[i] = -1
                    else:
                        x[i] = min(max(v, lb[i]), ub[i])
                if alpha > 0.0:
                    for i in range(n):
                        held[i] = False
                continue
            moved = False
            for a in range(nf):
                i = free[a]
                if y[a] != x[i]:
                    moved = True
                x[i] = y[a]
            if moved:
                for i in range(n):
                    held[i] = False
            # the subproblem's solution depends on the working set alone, and in exact
            # arithmetic the objective falls strictly from one to the next: a working set met
            # again is rounding going round in circles, at the optimum to within it
            again = False
            for k in range(min(n_seen, RECENT)):
                same = True
                for i in range(n):
                    if seen[k, i] != side[i]:
                        same = False
                        break
                if same:
                    again = True
                    break
            if again:
                status = SOLVED
                break
            for i in range(n):
                seen[n_seen % RECENT, i] = side[i]
            n_seen += 1
        # x solves the subproblem: the working set's multipliers
        best = 0.0
        pick = -1
        for i in range(n):
            if side[i] == 1 or side[i] == -1:
                gi = q[i]
                scale = abs(q[i])
                for j in range(n):
                    t = s[i, j] * x[j]
                    gi += t
                    scale += abs(t)
                lam = gi if side[i] < 0 else -gi
                if not held[i] and lam < -MULTIPLIER_TOL * scale:
                    score = lam / math.sqrt(s[i, i])
                    if score < best:
                        best = score
                        pick = i
        if pick < 0:
            status = SOLVED
            break
        released = pick
        released_side = side[pick]
        side[pick] = 0
    for i in range(n):  # exactly within the box (every iterate already is)
        x[i] = min(max(x[i], lb[i]), ub[i])
    return x, status, iterations


def kkt_residual(p: Array, q: Array, lb: Array, ub: Array, x: Array) -> float:
    """Relative KKT violation of ``x`` for ``min 1/2 x^T P x + q^T x, lb <= x <= ub``.

    The larger of the primal infeasibility ``max(lb - x, x - ub, 0) / max(1, |x|_inf)`` and,
    per coordinate, the diagonally scaled projected-gradient residual
    ``P_ii |x_i - clip(x_i - g_i / P_ii, lb_i, ub_i)|`` (``g = P x + q``: ``|g_i|`` where
    ``x_i`` is free, the wrong-sign part of ``g_i`` at a bound) relative to the size of the
    terms summing to ``g_i``, ``sum_j |P_ij x_j| + |q_i|``.
    """
    p = np.asarray(p, float)
    s = 0.5 * (p + p.T)
    q, lb, ub, x = (np.asarray(a, float) for a in (q, lb, ub, x))
    primal = float(np.max(np.maximum(np.maximum(lb - x, x - ub), 0.0), initial=0.0))
    primal /= max(1.0, float(np.max(np.abs(x), initial=0.0)))
    g = s @ x + q
    d = np.maximum(np.diag(s), np.finfo(float).tiny)
    step = d * np.abs(x - np.clip(x - g / d, lb, ub))
    scale = np.abs(s) @ np.abs(x) + np.abs(q)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(step > 0.0, step / np.maximum(scale, np.finfo(float).tiny), 0.0)
    return max(primal, float(np.max(rel, initial=0.0)))
