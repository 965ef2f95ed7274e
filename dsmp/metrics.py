"""Metrics that compare a learned DS with demonstrations (pure numerics, no I/O).

Trajectories and velocity sets are arrays of shape ``(N, d)`` (one row per sample); a 1-D
array is read as ``N`` samples of a scalar.  Every function returns a plain ``float`` and never
NaN for finite inputs.

* :func:`velocity_rmse` and :func:`direction_error` compare the field ``f(x)`` with the
  demonstrated velocities at the demonstrated states (the LASA benchmark's RMSE and
  ``e_dot``);
* :func:`dtw_distance` and :func:`swept_area` compare a reproduced path with a demonstrated one
  (DTWD and the swept error area, SEA);
* :func:`imitation_distance` is the measure a person reads: the mean distance (and angle)
  between the points of two motions paired by DTW, both resampled by time;
* :func:`convergence` is the fraction of rollouts that end at the attractor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import ArrayLike

__all__ = [
    "convergence",
    "direction_error",
    "dtw_distance",
    "dtw_pairs",
    "imitation_distance",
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


IMITATION_SAMPLES = 1000  # the longer of two motions is resampled to this many points
MAX_DTW_CELLS = 25_000_000  # N * M of one alignment (a 200 MB cost matrix)


@njit(cache=True, nogil=True)
def _dtw_alignment(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Index pairs ``(L, 2)`` of the optimal DTW path of ``x`` (N, d) and ``y`` (M, d)."""
    n, m = x.shape[0], y.shape[0]
    acc = np.full((n + 1, m + 1), np.inf)  # acc[i+1, j+1] = D(i, j); borders inf, acc[0, 0] 0
    acc[0, 0] = 0.0
    for i in range(n):
        for j in range(m):
            c = 0.0
            for k in range(x.shape[1]):
                delta = x[i, k] - y[j, k]
                c += delta * delta
            best = min(acc[i, j], acc[i, j + 1], acc[i + 1, j])
            acc[i + 1, j + 1] = math.sqrt(c) + best
    path = np.empty((n + m, 2), np.int64)
    i, j, length = n, m, 0
    while i > 0 and j > 0:
        path[length, 0], path[length, 1] = i - 1, j - 1
        length += 1
        diag, up, left = acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1]
        if diag <= up and diag <= left:  # ties: the diagonal, then a step in x
            i, j = i - 1, j - 1
        elif up <= left:
            i -= 1
        else:
            j -= 1
    return path[:length][::-1].copy()


def dtw_pairs(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """The optimal DTW alignment of ``a`` (N, d) and ``b`` (M, d): index pairs ``(L, 2)``,
    from ``(0, 0)`` to ``(N-1, M-1)``, monotone, along which the sum of Euclidean distances
    is :func:`dtw_distance` (no band).  Ties prefer the diagonal step."""
    x = _rows(a, "a")
    y = _rows(b, "b")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"a and b differ in dimension ({x.shape[1]} vs {y.shape[1]})")
    if len(x) * len(y) > MAX_DTW_CELLS:
        raise ValueError(f"{len(x)} x {len(y)} samples is too many to align; resample first")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("cannot align trajectories with non-finite values")
    return _dtw_alignment(np.ascontiguousarray(x), np.ascontiguousarray(y))


def resample_in_time(t: ArrayLike, values: ArrayLike, period: float) -> np.ndarray:
    """``values`` (N, d) sampled at times ``t`` (N,), linearly interpolated at ``t_0, t_0 +
    h, ...`` up to and including ``t_{N-1}`` (``h = period``; the last point is the last
    sample even when ``h`` does not divide the duration)."""
    times = np.asarray(t, dtype=float)
    v = _rows(values, "values")
    if len(times) != len(v):
        raise ValueError(f"{len(times)} times for {len(v)} samples")
    span = float(times[-1] - times[0])
    if len(v) == 1 or span <= 0:
        return v[:1].copy()
    steps = max(1, math.ceil(span / period - 1e-9))
    grid = np.minimum(times[0] + period * np.arange(steps + 1), times[-1])
    return np.column_stack([np.interp(grid, times, v[:, i]) for i in range(v.shape[1])])


@dataclass(frozen=True)
class Imitation:
    """How far one motion is from another (see :func:`imitation_distance`)."""

    path_distance: float  # mean distance between paired points, in the positions' unit
    orientation_distance: float | None  # mean angle between paired orientations (rad)
    pairs: int  # length of the DTW path


def _angles(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Rotation angle between unit quaternions, row by row: ``2 acos |q_a . q_b|``."""
    dots = np.abs(np.einsum("ij,ij->i", qa, qb))
    return 2.0 * np.arccos(np.clip(dots, 0.0, 1.0))


def imitation_distance(t_a: ArrayLike, p_a: ArrayLike, t_b: ArrayLike, p_b: ArrayLike,
                       q_a: ArrayLike | None = None, q_b: ArrayLike | None = None,
                       samples: int = IMITATION_SAMPLES) -> Imitation:
    """Mean distance between the DTW-paired points of two motions, both resampled by time.

    Each motion ``(t, p)`` is resampled at one common period ``h = max(T_a, T_b) / (samples
    - 1)`` (``T`` a motion's duration), so the longer has ``samples`` points and a slower
    motion has proportionally more: ``a_i = p_a(t_a0 + i h)``, ``b_j`` alike.  With ``(i_k,
    j_k)``, ``k = 1..L``, the optimal DTW alignment of the resampled positions
    (:func:`dtw_pairs`)::

        path_distance        = (1/L) sum_k |a_{i_k} - b_{j_k}|
        orientation_distance = (1/L) sum_k angle(qa_{i_k}, qb_{j_k})

    the second with unit quaternions ``q_a``, ``q_b`` ([w, x, y, z], one per sample; made
    sign-continuous, interpolated linearly and normalised), ``angle = 2 acos|qa . qb|`` in rad.
    A perfect imitation scores 0; the mean is in the positions' unit, so it reads as "the
    reproduction stays this far from the demonstration".
    """
    if samples < 2:
        raise ValueError(f"samples must be >= 2, got {samples}")
    ta, tb = np.asarray(t_a, dtype=float), np.asarray(t_b, dtype=float)
    pa, pb = _rows(p_a, "p_a"), _rows(p_b, "p_b")
    if len(ta) != len(pa) or len(tb) != len(pb):
        raise ValueError("each motion needs one time per sample")
    span = max(float(ta[-1] - ta[0]), float(tb[-1] - tb[0]))
    period = span / (samples - 1) if span > 0 else 1.0
    ra, rb = resample_in_time(ta, pa, period), resample_in_time(tb, pb, period)
    pairs = dtw_pairs(ra, rb)
    gaps = np.linalg.norm(ra[pairs[:, 0]] - rb[pairs[:, 1]], axis=1)
    angle = None
    if q_a is not None and q_b is not None:
        from dsmp.rotations import make_continuous

        qa = resample_in_time(ta, make_continuous(_rows(q_a, "q_a")), period)
        qb = resample_in_time(tb, make_continuous(_rows(q_b, "q_b")), period)
        qa /= np.linalg.norm(qa, axis=1, keepdims=True)
        qb /= np.linalg.norm(qb, axis=1, keepdims=True)
        angle = float(np.mean(_angles(qa[pairs[:, 0]], qb[pairs[:, 1]])))
    return Imitation(float(np.mean(gaps)), angle, len(pairs))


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
