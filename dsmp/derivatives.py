"""Smoothed finite differences: local polynomial (Savitzky-Golay) derivatives.

For each sample ``i`` a polynomial of degree ``order`` is fitted by least squares to the
``window`` samples centred on ``i`` (shifted inwards at the ends), using the actual time
stamps, and its derivative at ``t_i`` is the estimate.  On a uniform grid this is exactly the
Savitzky-Golay filter; on a non-uniform grid it stays correct.
"""

from __future__ import annotations

import numpy as np

from dsmp.rotations import Array

METHOD_NAME = "local-polynomial (Savitzky-Golay)"


def window_samples(window_seconds: float, dt: float, order: int) -> int:
    """Odd window length in samples covering ``window_seconds``, at least ``order + 2``."""
    n = round(window_seconds / dt)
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
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(t)
    window = min(window, n if n % 2 == 1 else n - 1)
    order = min(order, window - 1)
    half = window // 2
    starts = np.clip(np.arange(n) - half, 0, n - window)
    idx = starts[:, None] + np.arange(window)[None, :]  # (N, w)
    tau = t[idx] - t[:, None]  # time offsets from the evaluation point
    scale = np.maximum(np.abs(tau).max(axis=1, keepdims=True), 1e-12)
    u = tau / scale  # well conditioned in [-1, 1]
    vander = u[..., None] ** np.arange(order + 1)  # (N, w, p+1)
    # least squares per sample: coefficients = pinv(V) y_window
    pinv = np.linalg.pinv(vander)  # (N, p+1, w)
    coeffs = np.einsum("npw,nwd->npd", pinv, y[idx])
    factorial = float(np.prod(np.arange(1, deriv + 1))) if deriv > 0 else 1.0
    return coeffs[:, deriv, :] * factorial / scale ** deriv
