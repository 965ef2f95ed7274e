"""Metrics that compare a learned DS with demonstrations (pure numerics, no I/O).

Trajectories and velocity sets are arrays of shape ``(N, d)`` (one row per sample); a 1-D
array is read as ``N`` samples of a scalar.  Every function returns a plain ``float`` and never
NaN for finite inputs.

* :func:`velocity_rmse` and :func:`direction_error` compare the field ``f(x)`` with the
  demonstrated velocities at the demonstrated states (the LASA benchmark's RMSE and
  ``e_dot``);
* :func:`dtw_distance` and :func:`swept_area` compare a reproduced path with a demonstrated one
  (DTWD and the swept error area, SEA);
* :func:`convergence` is the fraction of rollouts that end at the attractor.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    "convergence",
    "direction_error",
    "dtw_distance",
    "swept_area",
    "velocity_rmse",
]


def _rows(x: ArrayLike, name: str) -> np.ndarray:
    """``x`` as a float array of shape ``(N, d)`` with ``N >= 1``."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise ValueError(f"{name} must be (N, d), got shape {arr.shape}")
    if len(arr) == 0:
        raise ValueError(f"{name} holds no samples")
    return arr


def _pair(predicted: ArrayLike, reference: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    p = _rows(predicted, "predicted")
    r = _rows(reference, "reference")
    if p.shape != r.shape:
        raise ValueError(f"predicted {p.shape} and reference {r.shape} differ in shape")
    return p, r


def velocity_rmse(predicted: ArrayLike, reference: ArrayLike) -> float:
    """Mean over points of the per-point root-mean-square velocity error.

    ``(1/N) sum_n sqrt((1/d) sum_i (f_i(x_n) - xdot_ref_{n,i})^2)``, in the velocities' unit.
    """
    p, r = _pair(predicted, reference)
    return float(np.mean(np.sqrt(np.mean((p - r) ** 2, axis=1))))


def direction_error(predicted: ArrayLike, reference: ArrayLike) -> float:
    """``e_dot`` of the LASA benchmark: mean over points of ``|1 - cos(f, xdot_ref)|``.

    ``cos(f, r) = f . r / (|f| |r|)``, so the error is 0 for the same direction, 1 for
    orthogonal and 2 for opposite velocities.  Zero norms: points whose reference velocity is
    exactly zero have no direction and are left out of the mean; a zero prediction where the
    reference moves counts as ``cos = 0`` (error 1).  If every reference velocity is zero the
    result is 0.0 (nothing to compare).  Never NaN.
    """
    p, r = _pair(predicted, reference)
    r_norm = np.linalg.norm(r, axis=1)
    keep = r_norm > 0.0
    if not keep.any():
        return 0.0
    p, r, r_norm = p[keep], r[keep], r_norm[keep]
    p_norm = np.linalg.norm(p, axis=1)
    denom = p_norm * r_norm
    moving = denom > 0.0
    cos = np.zeros(len(p))
    cos[moving] = np.einsum("ij,ij->i", p[moving], r[moving]) / denom[moving]
    cos = np.clip(cos, -1.0, 1.0)  # rounding can push |cos| a hair above 1
    return float(np.mean(np.abs(1.0 - cos)))


def dtw_distance(a: ArrayLike, b: ArrayLike, band: int | None = None) -> float:
    """Dynamic time warping distance between trajectories ``a`` (N, d) and ``b`` (M, d).

    ``D(i, j) = c(i, j) + min(D(i-1, j-1), D(i-1, j), D(i, j-1))`` with ``D(0, 0) = c(0, 0)``
    and the Euclidean point cost ``c(i, j) = |a_i - b_j|``; the result is ``D(N-1, M-1)``, the
    sum of the costs along the optimal monotone path (both ends matched, every sample used,
    no normalisation by length).

    ``band``: a Sakoe-Chiba constraint.  With ``a`` the shorter trajectory (the arguments are
    swapped otherwise; DTW is symmetric), a cell is allowed when ``|j - i s| <= w`` where
    ``s = (M-1)/(N-1)`` is the slope of the line from the first to the last cell and
    ``w = max(band, s/2)``: the band is ``band`` samples of the longer trajectory around that
    line, widened to ``s/2`` when needed so that a monotone path always exists.  For equal
    lengths this is the usual ``|i - j| <= band`` (``band = 0``: the pointwise sum).
    ``None``: no constraint.

    Computed one anti-diagonal ``i + j = k`` at a time (each depends only on the previous
    two), so the work is vectorised and only cells inside the band are evaluated; the
    arithmetic is the same as the textbook double loop.
    """
    x = _rows(a, "a")
    y = _rows(b, "b")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"a and b differ in dimension ({x.shape[1]} vs {y.shape[1]})")
    if band is not None and band < 0:
        raise ValueError(f"band must be >= 0, got {band}")
    if len(x) > len(y):
        x, y = y, x
    n, m = len(x), len(y)
    if n == 1:  # the only path runs along the single row
        return float(np.sqrt(((y - x[0]) ** 2).sum(axis=1)).sum())
    slope = (m - 1) / (n - 1)
    if band is None:
        width = math.inf
    else:
        width = max(float(band), 0.5 * slope) + 1e-9  # tolerance: keep cells on the edge
    inf = math.inf
    # D values of diagonals k-2, k-1, k indexed by i + 1 (index 0 is the i = -1 border)
    older = np.full(n + 1, inf)
    prev = np.full(n + 1, inf)
    cur = np.full(n + 1, inf)
    prev[1] = math.sqrt(float(((x[0] - y[0]) ** 2).sum()))  # diagonal k = 0
    for k in range(1, n + m - 1):
        lo = max(0, k - (m - 1))
        hi = min(n - 1, k)
        if width != inf:  # |k - i - i s| <= w  <=>  (k - w)/(1 + s) <= i <= (k + w)/(1 + s)
            lo = max(lo, math.ceil((k - width) / (1.0 + slope)))
            hi = min(hi, math.floor((k + width) / (1.0 + slope)))
        cur.fill(inf)
        if lo <= hi:
            diff = x[lo:hi + 1] - y[k - hi:k - lo + 1][::-1]  # cells (i, k - i), i = lo..hi
            cost = np.sqrt(np.einsum("ij,ij->i", diff, diff))
            best = np.minimum(np.minimum(older[lo:hi + 1], prev[lo:hi + 1]), prev[lo + 1:hi + 2])
            cur[lo + 1:hi + 2] = cost + best
        older, prev, cur = prev, cur, older
    result = float(prev[n])
    if not math.isfinite(result):  # cannot happen for finite inputs: the band keeps a path
        raise ValueError("no warping path inside the band (non-finite trajectory values?)")
    return result


def resample(curve: np.ndarray, n: int) -> np.ndarray:
    """``curve`` linearly interpolated at ``n`` points evenly spaced in sample index."""
    if len(curve) == n:
        return curve
    src = np.linspace(0.0, 1.0, len(curve))
    dst = np.linspace(0.0, 1.0, n)
    return np.column_stack([np.interp(dst, src, curve[:, i]) for i in range(curve.shape[1])])


def _cross(o: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """z of ``(p - o) x (q - o)`` for rows: twice the signed area of triangle ``o p q``."""
    return (p[:, 0] - o[:, 0]) * (q[:, 1] - o[:, 1]) - (p[:, 1] - o[:, 1]) * (q[:, 0] - o[:, 0])


def _quad_areas(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> np.ndarray:
    """Enclosed area of each quadrilateral ``p0 p1 p2 p3`` (rows), bow-ties included.

    A simple quadrilateral: ``|shoelace|``.  A self-intersecting one (edge ``p0p1`` crosses
    ``p2p3``, or ``p1p2`` crosses ``p3p0``) encloses two triangles meeting at the crossing
    point ``X``; its area is the sum of their areas (the shoelace formula would give their
    difference).
    """
    area = 0.5 * np.abs(_cross(p0, p1, p2) + _cross(p0, p2, p3))
    for a0, a1, b0, b1 in ((p0, p1, p2, p3), (p1, p2, p3, p0)):
        d1 = _cross(a0, a1, b0)
        d2 = _cross(a0, a1, b1)
        d3 = _cross(b0, b1, a0)
        d4 = _cross(b0, b1, a1)
        crossing = (d1 * d2 < 0) & (d3 * d4 < 0)
        if crossing.any():
            t = d3[crossing] / (d3[crossing] - d4[crossing])
            s0, s1, q0, q1 = a0[crossing], a1[crossing], b0[crossing], b1[crossing]
            xpt = s0 + t[:, None] * (s1 - s0)
            # the lobes: (a0, X, b1) and (X, a1, b0), edges in quadrilateral order
            area[crossing] = 0.5 * (np.abs(_cross(s0, xpt, q1)) + np.abs(_cross(xpt, s1, q0)))
    return area


def swept_area(a: ArrayLike, b: ArrayLike) -> float:
    """Swept error area (SEA) between two planar curves ``a`` (N, 2) and ``b`` (M, 2).

    Both curves are first resampled, by linear interpolation evenly in sample index (i.e. in
    time for uniformly sampled trajectories), to ``max(N, M)`` points (unchanged when the
    lengths agree).  The result is ``sum_i area(a_i, a_{i+1}, b_{i+1}, b_i)``, the area of the
    quadrilateral between consecutive matched pairs; where the curves (or the two rungs) cross
    inside a quadrilateral, its area is that of the two triangles meeting at the crossing.
    In squared length units.
    """
    p = _rows(a, "a")
    q = _rows(b, "b")
    if p.shape[1] != 2 or q.shape[1] != 2:
        raise ValueError(f"swept_area needs planar curves (N, 2), got {p.shape} and {q.shape}")
    n = max(len(p), len(q))
    if n < 2:
        return 0.0
    p, q = resample(p, n), resample(q, n)
    return float(_quad_areas(p[:-1], p[1:], q[1:], q[:-1]).sum())


def convergence(final_points: ArrayLike, attractor: ArrayLike, tol: float) -> float:
    """Fraction of ``final_points`` (R, d) within Euclidean distance ``tol`` of ``attractor``.

    ``(1/R) #{r : |x_r - x*| <= tol}``; a non-finite point (a diverged rollout) never counts.
    A single point may be given as a 1-D array of length ``d``.
    """
    pts = np.asarray(final_points, dtype=float)
    target = np.asarray(attractor, dtype=float).reshape(-1)
    if pts.ndim == 1:
        pts = pts[None, :]
    if pts.ndim != 2 or len(pts) == 0:
        raise ValueError(f"final_points must be (R, d) with R >= 1, got shape {pts.shape}")
    if pts.shape[1] != len(target):
        raise ValueError(f"final_points are {pts.shape[1]}-D, attractor is {len(target)}-D")
    dist = np.linalg.norm(pts - target, axis=1)
    return float(np.mean(np.isfinite(dist) & (dist <= tol)))
