r"""Gaussian Mixture Regression (paper Eq. 7): velocity and its covariance given the state.

With each component split as ``mu_k = [mu_x; mu_y]`` and
``Sigma_k = [[S_xx, S_xy], [S_yx, S_yy]]``, the conditional ``P(y | x)`` is a mixture of
Gaussians with

* weights ``h_k(x) = pi_k N(x; mu_x, S_xx) / sum_j pi_j N(x; mu_x^j, S_xx^j)``,
* means ``y_k(x) = mu_y + S_yx S_xx^{-1} (x - mu_x) = A_k x + b_k``,
* covariances ``C_k = S_yy - S_yx S_xx^{-1} S_xy``.

The regression is its mean ``f(x) = sum_k h_k y_k`` (Eq. 7) and its covariance is the exact
mixture covariance (law of total covariance)
``Sigma(x) = sum_k h_k (C_k + y_k y_k^T) - f f^T``.

Everything state-independent (``A_k``, ``b_k``, ``C_k``, the inverse Cholesky factors of
``S_xx`` and the log normalisers) is computed once; a query is a few matrix-vector products and
a log-sum-exp, so far-away states never underflow to NaN.
"""

from __future__ import annotations

import math

import numpy as np

from dsmp.rotations import Array

_BATCH_CHUNK = 4096


class GaussianMixtureRegression:
    """``f(x) = E[y | x]`` and ``Cov[y | x]`` of a joint mixture over ``[x; y]``."""

    def __init__(self, priors: Array, means: Array, covariances: Array, in_dim: int) -> None:
        priors = np.asarray(priors, float)
        means = np.asarray(means, float)
        covariances = np.asarray(covariances, float)
        k, dim = means.shape
        d, e = in_dim, dim - in_dim
        if not 0 < d < dim:
            raise ValueError(f"in_dim must be in 1..{dim - 1}, got {in_dim}")
        self.n_components, self.in_dim, self.out_dim = k, d, e
        self.priors, self.means, self.covariances = priors, means, covariances
        mu_x, mu_y = means[:, :d], means[:, d:]
        s_xx = covariances[:, :d, :d]
        s_yx = covariances[:, d:, :d]
        s_yy = covariances[:, d:, d:]
        chol = np.linalg.cholesky(s_xx)  # (K, d, d) lower
        eye = np.broadcast_to(np.eye(d), (k, d, d))
        inv_chol = np.linalg.solve(chol, eye)  # L^{-1}
        # z_k = L_k^{-1} (x - mu_x^k): stacked as one (K d, d) matrix and a (K d,) offset
        self._whiten = np.ascontiguousarray(inv_chol.reshape(k * d, d))
        self._whiten_offset = np.einsum("kij,kj->ki", inv_chol, mu_x).reshape(k * d)
        self._log_norm = (
            np.log(priors) - np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
            - 0.5 * d * math.log(2.0 * math.pi)
        )
        gain = np.linalg.solve(s_xx, s_yx.transpose(0, 2, 1)).transpose(0, 2, 1)  # S_yx S_xx^-1
        self.gains = gain  # A_k, (K, e, d)
        self.offsets = mu_y - np.einsum("kij,kj->ki", gain, mu_x)  # b_k, (K, e)
        self.conditional_covariances = s_yy - np.einsum("kij,klj->kil", gain, s_yx)  # C_k
        self._gain = np.ascontiguousarray(gain.reshape(k * e, d))
        self._offset = self.offsets.reshape(k * e).copy()
        self._cond_flat = self.conditional_covariances.reshape(k, e * e).copy()
        # preallocated buffers for the single-query path
        self._z = np.empty(k * d)
        self._y = np.empty(k * e)
        self._logw = np.empty(k)

    # -- one state ---------------------------------------------------------------------------
    def _weights(self, x: Array) -> Array:
        z = self._z
        np.dot(self._whiten, x, out=z)
        z -= self._whiten_offset
        z *= z
        logw = self._logw
        np.sum(z.reshape(self.n_components, self.in_dim), axis=1, out=logw)
        logw *= -0.5
        logw += self._log_norm
        logw -= logw.max()
        np.exp(logw, out=logw)
        logw /= logw.sum()
        return logw

    def weights(self, x: Array) -> Array:
        """Activation weights ``h_k(x)`` (sum to one)."""
        return self._weights(np.asarray(x, float)).copy()

    def predict(self, x: Array) -> Array:
        """``f(x)`` for one state ``x`` (shape ``(d,)``)."""
        x = np.asarray(x, float)
        h = self._weights(x)
        y = self._y
        np.dot(self._gain, x, out=y)
        y += self._offset
        return h @ y.reshape(self.n_components, self.out_dim)

    def predict_with_covariance(self, x: Array) -> tuple[Array, Array]:
        """``f(x)`` and ``Cov[y | x]`` for one state."""
        x = np.asarray(x, float)
        h = self._weights(x)
        y = self._y
        np.dot(self._gain, x, out=y)
        y += self._offset
        ys = y.reshape(self.n_components, self.out_dim)
        mean = h @ ys
        cov = (h @ self._cond_flat).reshape(self.out_dim, self.out_dim)
        cov += (ys.T * h) @ ys
        cov -= np.outer(mean, mean)
        return mean, 0.5 * (cov + cov.T)

    def jacobian(self, x: Array) -> Array:
        """``df/dx`` at one state, ``(e, d)``.

        ``J = sum_k h_k A_k + sum_k h_k y_k (g_k - sum_j h_j g_j)^T`` with
        ``g_k = -S_xx^{-1} (x - mu_x^k)`` the gradient of ``log N(x; mu_x^k, S_xx^k)``.
        """
        x = np.asarray(x, float)
        k, d, e = self.n_components, self.in_dim, self.out_dim
        h = self._weights(x).copy()
        whiten = self._whiten.reshape(k, d, d)
        z = (self._whiten @ x - self._whiten_offset).reshape(k, d)
        g = -np.einsum("kij,ki->kj", whiten, z)  # -W^T z = -S^{-1}(x - mu)
        ys = (self._gain @ x + self._offset).reshape(k, e)
        g_mean = h @ g
        return np.einsum("k,kij->ij", h, self.gains) + np.einsum(
            "k,ki,kj->ij", h, ys, g - g_mean
        )

    # -- many states -------------------------------------------------------------------------
    def predict_batch(
        self, x: Array, return_covariance: bool = False
    ) -> Array | tuple[Array, Array]:
        """``f`` for rows of ``x`` (``(N, d)``); optionally the covariances ``(N, e, e)``."""
        x = np.atleast_2d(np.asarray(x, float))
        n = len(x)
        means = np.empty((n, self.out_dim))
        covs = np.empty((n, self.out_dim, self.out_dim)) if return_covariance else None
        for start in range(0, n, _BATCH_CHUNK):
            chunk = x[start : start + _BATCH_CHUNK]
            h = self.weights_batch(chunk)
            ys = (chunk @ self._gain.T + self._offset).reshape(
                len(chunk), self.n_components, self.out_dim
            )
            mean = np.einsum("nk,nke->ne", h, ys)
            means[start : start + len(chunk)] = mean
            if covs is not None:
                cov = (h @ self._cond_flat).reshape(len(chunk), self.out_dim, self.out_dim)
                cov += np.einsum("nk,nki,nkj->nij", h, ys, ys)
                cov -= mean[:, :, None] * mean[:, None, :]
                covs[start : start + len(chunk)] = 0.5 * (cov + cov.transpose(0, 2, 1))
        if covs is not None:
            return means, covs
        return means

    def weights_batch(self, x: Array) -> Array:
        """``h_k`` for rows of ``x``: shape ``(N, K)``."""
        x = np.atleast_2d(np.asarray(x, float))
        z = (x @ self._whiten.T - self._whiten_offset).reshape(
            len(x), self.n_components, self.in_dim
        )
        logw = self._log_norm - 0.5 * np.einsum("nkd,nkd->nk", z, z)
        logw -= logw.max(axis=1, keepdims=True)
        h = np.exp(logw)
        h /= h.sum(axis=1, keepdims=True)
        return h
