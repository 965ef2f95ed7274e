"""Smoothed finite differences: local polynomial (Savitzky-Golay) derivatives.

For each sample ``i`` a polynomial of degree ``order`` is fitted by least squares to the
``window`` samples centred on ``i`` (shifted inwards at the ends), using the actual time
stamps, and its derivative at ``t_i`` is the estimate.  On a uniform grid this is exactly the
Savitzky-Golay filter; on a non-uniform grid it stays correct.

Cost: each fit is expanded in the polynomials orthogonal on its own window (no normal
equations), and each estimate is a weighted sum of the window's samples, computed a block of
samples (for a very wide window, a block of offsets) at a time: memory O(samples x (order +
columns)) whatever the window, plus at most :data:`BLOCK_ELEMENTS` floats of temporaries;
time O(samples x window x (order + columns)).
"""

from __future__ import annotations

import numpy as np

from dsmp.rotations import Array

METHOD_NAME = "local-polynomial (Savitzky-Golay)"
BLOCK_ELEMENTS = 1 << 19  # floats of the per-block temporaries (4 MB)
MIN_BLOCK_SAMPLES = 256  # a wider window is taken a block of offsets at a time


def window_samples(window_seconds: float, dt: float, order: int) -> int:
    """Odd window length in samples covering ``window_seconds``, at least ``order + 2``."""
    ratio = window_seconds / dt
    n = round(ratio) if ratio < 1e15 else 10**15  # (wider than any demonstration: clipped)
    n = max(n, order + 2)
    if n % 2 == 0:
        n += 1
    return n


def local_polynomial_derivative(
    t: Array, y: Array, window: int, order: int, deriv: int = 1
) -> Array:
    """Derivative ``d^deriv y / dt^deriv`` (``deriv`` in 0, 1, 2) of ``y`` (shape ``(N, d)``).

    ``deriv = 0`` returns the smoothed signal.  The window is clipped to ``N`` samples.
    """
    return local_polynomial_fit(t, y, window, order, (deriv,))[0]


def local_polynomial_fit(t: Array, y: Array, window: int, order: int,
                         derivs: tuple[int, ...] = (0, 1)) -> list[Array]:
    """The derivatives ``derivs`` of ``y`` (shape ``(N, d)``) from one local fit per sample:
    ``[d^k y / dt^k for k in derivs]`` (``k <= order``; :func:`local_polynomial_derivative`
    for one).  The window is clipped to ``N`` samples and the order to ``window - 1``.

    Each window's least-squares fit is expanded in the polynomials orthogonal on that window's
    own scaled offsets ``u = (t_j - t_i) / h_i`` (``h_i`` the widest offset, so ``u`` is in
    [-1, 1]), built by the Stieltjes three-term recurrence: no normal equations to solve, as
    accurate as a QR fit even on clustered time stamps.  The estimate is a weighted sum of the
    window's samples; samples are taken a block at a time (interior ones as views of ``y``),
    and a window too wide for one block a block of offsets at a time.
    """
    t = np.ascontiguousarray(t, dtype=float)
    y = np.ascontiguousarray(y, dtype=float)
    n, d = y.shape
    window = min(window, n if n % 2 == 1 else n - 1)
    order = min(order, window - 1)
    half = window // 2
    starts = np.clip(np.arange(n) - half, 0, n - window)
    scale = np.maximum(np.maximum(t - t[starts], t[starts + window - 1] - t), 1e-12)
    per_offset = d + order + 6  # floats of temporaries per sample and window offset
    samples = max(MIN_BLOCK_SAMPLES, BLOCK_ELEMENTS // (window * per_offset))
    offsets = max(1, min(window, BLOCK_ELEMENTS // (samples * per_offset)))
    windows = _Windows(t, y, window, offsets)
    # the shifted windows at both ends together, so that every other block is consecutive
    ends = np.r_[0:min(half, n), max(n - half, half):n]
    blocks: list[np.ndarray | slice] = [ends[a:a + samples] for a in range(0, len(ends), samples)]
    blocks += [slice(a, min(a + samples, n - half)) for a in range(half, n - half, samples)]
    out = [np.empty((n, d)) for _ in derivs]
    for at in blocks:
        part = _orthogonal_fit(windows, at, starts[at], scale[at], order, derivs)
        for k, value in enumerate(part):
            out[k][at] = value
    return out


class _Windows:
    """The samples of the windows starting at ``starts``, by blocks of offsets: strided views
    of ``t`` and ``y`` where the windows follow one another, copies elsewhere."""

    def __init__(self, t: Array, y: Array, window: int, offsets: int) -> None:
        self.t, self.y, self.window, self.offsets = t, y, window, offsets
        self.t_views = np.lib.stride_tricks.sliding_window_view(t, window)
        self.y_views = np.lib.stride_tricks.sliding_window_view(y, window, axis=0)

    def blocks(self) -> range:
        return range(0, self.window, self.offsets)

    def _span(self, starts: np.ndarray, first: int) -> tuple[slice | np.ndarray, slice]:
        cols = slice(first, min(first + self.offsets, self.window))
        if np.all(np.diff(starts) == 1):  # consecutive windows
            return slice(int(starts[0]), int(starts[-1]) + 1), cols
        return starts, cols

    def times(self, starts: np.ndarray, first: int) -> Array:
        rows, cols = self._span(starts, first)
        return self.t_views[rows, cols]  # (n, b)

    def values(self, starts: np.ndarray, first: int) -> Array:
        rows, cols = self._span(starts, first)
        return self.y_views[rows, :, cols].transpose(0, 2, 1)  # (n, b, d)


def _orthogonal_fit(windows: _Windows, at: np.ndarray | slice, starts: np.ndarray,
                    scale: Array, order: int, derivs: tuple[int, ...]) -> list[Array]:
    """:func:`local_polynomial_fit` at the samples ``at`` (windows from ``starts``)."""
    n, p = len(starts), order + 1
    t_at = windows.t[at, None]

    def offsets(first: int) -> Array:
        return (windows.times(starts, first) - t_at) / scale[:, None]

    whole = offsets(0) if windows.offsets >= windows.window else None  # reused per degree
    # q_{k+1}(u) = (u - alpha_k) q_k(u) - beta_k q_{k-1}(u), q_0 = 1, q_{-1} = 0
    alpha, beta, norm = np.zeros((n, p)), np.zeros((n, p)), np.zeros((n, p))

    def basis(u: Array, degree: int) -> list[Array]:
        q = [np.ones_like(u)]
        for k in range(degree):
            nxt = (u - alpha[:, k, None]) * q[k]
            if k > 0:
                nxt -= beta[:, k, None] * q[k - 1]
            q.append(nxt)
        return q

    cached: list[Array] = [np.ones_like(whole)] if whole is not None else []
    for k in range(p):
        moment = np.zeros(n)  # sum over the window of u q_k(u)^2
        for first in windows.blocks():
            u = whole if whole is not None else offsets(first)
            qq = np.square(cached[k] if whole is not None else basis(u, k)[k])
            norm[:, k] += qq.sum(axis=1)
            moment += np.einsum("nb,nb->n", u, qq)
        alpha[:, k] = moment / norm[:, k]
        if k > 0:
            beta[:, k] = norm[:, k] / norm[:, k - 1]
        if whole is not None and k < p - 1:  # q_{k+1}, now that alpha_k and beta_k are known
            nxt = (whole - alpha[:, k, None]) * cached[k]
            if k > 0:
                nxt -= beta[:, k, None] * cached[k - 1]
            cached.append(nxt)
    # d^m/du^m q_k at u = 0, from the recurrence differentiated
    top = max(derivs)
    at_zero = [np.zeros((n, p)) for _ in range(top + 1)]  # at_zero[m][:, k] = q_k^(m)(0)
    at_zero[0][:, 0] = 1.0
    for k in range(p - 1):
        for m in range(top + 1):
            nxt = -alpha[:, k] * at_zero[m][:, k]
            if m > 0:
                nxt += m * at_zero[m - 1][:, k]
            if k > 0:
                nxt -= beta[:, k] * at_zero[m][:, k - 1]
            at_zero[m][:, k + 1] = nxt
    # the fit is sum_k q_k(u) <q_k, y> / norm_k: each estimate a weighted sum of the samples,
    # taken of y_j - y_i (the weights sum to 1 for the value, 0 for a derivative): exact for a
    # constant, and no offset to lose digits to
    y_at = windows.y[at]
    out = [np.zeros((n, windows.y.shape[1])) for _ in derivs]
    for first in windows.blocks():
        q = cached if whole is not None else basis(offsets(first), p - 1)
        y_window = windows.values(starts, first) - y_at[:, None, :]
        for i, m in enumerate(derivs):
            c = at_zero[m] / norm
            weights = sum(c[:, k, None] * q[k] for k in range(p))
            out[i] += np.einsum("nb,nbd->nd", weights, y_window)
    return [(value + y_at if m == 0 else value) / scale[:, None] ** m
            for value, m in zip(out, derivs, strict=True)]
