r"""Stability at the attractor (``dsmp fit --stability none|local|global``).

Plain GMR (Eq. 7) neither puts a zero of the field exactly at the attractor ``x*`` nor makes
motions reach it.  Two repairs, both leaving the learned mixture untouched (so the conditional
covariance the IK needs is still the GMR's):

``local`` — the paper's intent (§IV-C): ``f(x*) = 0`` exactly and a Hurwitz Jacobian there::

    f_local(x) = f(x) - w(x) (f(x*) + D (x - x*)),   w(x) = exp(-1/2 sum_i ((x_i - x*_i)/r_i)^2)

with ``D = J_f(x*) - J*``: ``w(x*) = 1`` and ``grad w(x*) = 0`` give ``f_local(x*) = 0`` and
``J_local(x*) = J*``.  ``J* = J_f(x*)`` when its eigenvalues already have real parts
``<= -lambda``, else ``J_f(x*)`` shifted by ``-(max Re eig + lambda) I``.  The correction fades
out at a few radii ``r_i = local_radius x std_i`` of the demonstrated states.

``global`` — convergence from everywhere, with a certificate.  A Lyapunov candidate ``V``
(:mod:`dsmp.learn.lyapunov`, learned so the demonstrations run downhill) and a required decay
``rho(x) = 2 alpha V / (1 + sqrt(V / V_near))``: with ``w = sqrt V`` (a distance), near the
attractor ``w`` falls at least as fast as ``exp(-alpha t)``, far from it at least at the speed
``alpha sqrt(V_near)``, which leaves the demonstrations' own slow start alone); the policy outputs
the smallest change of ``f_local`` that decreases ``V`` at least that fast::

    f~(x) = f_local(x) - max(0, grad V . f_local + rho + tau kappa |f_T|^2) / |grad V|^2  grad V

so ``dV/dt = grad V . f~ <= -rho(x) < 0`` for every ``x != x*``
(``grad V`` vanishes only at ``x*``).  ``V`` is radially unbounded, so every motion converges
to ``x*``; and since ``dV/dt <= -rho``, ``V`` falls from ``V_0`` to ``V_eps`` within
``T = (ln(w_0 / w_eps) + (w_0 - w_eps) / w_near) / alpha``: arrival in bounded time,
recorded for the region of applicability.  Where the GMR already descends ``V`` fast enough
(wherever it agrees with the demonstrations), it is output unchanged.

The term ``tau kappa |f_T|^2`` (``f_T`` the part of ``f_local`` along the level set of ``V``,
``kappa`` a bound on the curvature of ``V``) adds the second-order rise of ``V`` that an explicit
Euler step of up to ``tau`` seconds would make, so that sampled-data rollouts and controllers at
that period still descend ``V`` instead of chattering across a level set.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dsmp.boxes import scaled_box, scaled_box_samples
from dsmp.learn.diffeo import Diffeomorphism, diffeo_velocity_batch
from dsmp.learn.gmr import GaussianMixtureRegression
from dsmp.learn.lpv import LpvCertificate, check_lpv
from dsmp.learn.lyapunov import Lyapunov, check_certificate
from dsmp.rotations import Array

MODES = ("none", "local", "global", "lpv", "diffeo")


@dataclass
class LocalFix:
    """``w(x) (offset + shift (x - x*))``, subtracted from the GMR near the attractor."""

    attractor: Array
    offset: Array  # f(x*)
    shift: Array  # D = J_f(x*) - J*
    radius: Array  # (d,) r_i
    eigenvalues: Array  # eigenvalues of J* (complex)

    def correction(self, x: Array) -> Array:
        dx = x - self.attractor
        z = dx / self.radius
        return np.exp(-0.5 * float(z @ z)) * (self.offset + self.shift @ dx)

    def correction_batch(self, x: Array) -> Array:
        dx = x - self.attractor
        z = dx / self.radius
        w = np.exp(-0.5 * np.einsum("ni,ni->n", z, z))
        return w[:, None] * (self.offset + dx @ self.shift.T)


def make_local_fix(
    gmr: GaussianMixtureRegression, attractor: Array, radius: Array, min_rate: float
) -> LocalFix:
    """The local repair for ``gmr`` at ``attractor`` with decay rate at least ``min_rate``."""
    attractor = np.asarray(attractor, float)
    offset = gmr.predict(attractor)
    jac = gmr.jacobian(attractor)
    worst = float(np.linalg.eigvals(jac).real.max())
    target = jac - max(0.0, worst + min_rate) * np.eye(len(attractor))
    return LocalFix(
        attractor=attractor,
        offset=offset,
        shift=jac - target,
        radius=np.asarray(radius, float),
        eigenvalues=np.linalg.eigvals(target),
    )


@dataclass
class StableField:
    """The velocity field a DS outputs: GMR, optionally repaired locally and globally."""

    gmr: GaussianMixtureRegression
    local: LocalFix | None = None
    lyapunov: Lyapunov | None = None
    decay_rate: float = 0.0  # alpha, 1/s
    v_near: float = float("inf")  # V below which the decay is exponential
    step_margin: float = 0.0  # tau (s): Euler steps up to tau keep the decrease
    # lpv: the GMR is itself a mixture of stable linear systems (dsmp.learn.lpv), no repair
    lpv: LpvCertificate | None = None
    # diffeo: J_phi^{-1} of a straight approach in y = phi(x) (dsmp.learn.diffeo), no repair;
    # V = |y|^2 falls at rho(V) (decay_rate, v_near = r_near^2), exactly without a speed
    # table, at least that fast with one
    diffeo: Diffeomorphism | None = None

    @property
    def mode(self) -> str:
        if self.diffeo is not None:
            return "diffeo"
        if self.lpv is not None:
            return "lpv"
        if self.lyapunov is not None:
            return "global"
        return "local" if self.local is not None else "none"

    def _repair(self, x: Array, f: Array) -> Array:
        if self.local is not None:
            f = f - self.local.correction(x)
        if self.lyapunov is not None:
            value, grad = self.lyapunov.value_and_gradient(x)
            norm2 = float(grad @ grad)
            slope = float(grad @ f)
            need = slope + self.margin(value)
            if self.step_margin > 0.0 and norm2 > 0.0:
                tangential = f - (slope / norm2) * grad
                curvature = self.lyapunov.curvature_bound(x)
                need += self.step_margin * curvature * float(tangential @ tangential)
            if need > 0.0:
                f = f - (need / norm2) * grad
        return f

    def margin(self, value: Array | float) -> Array | float:
        """Required decay ``rho = 2 alpha V / (1 + sqrt(V / V_near))``."""
        return 2.0 * self.decay_rate * value / (1.0 + np.sqrt(value / self.v_near))

    def velocity(self, x: Array) -> Array:
        x = np.asarray(x, float)
        if self.diffeo is not None:  # compiled (a Python loop over 150 kernels: 1 ms)
            return self.velocity_batch(x[None])[0]
        return self._repair(x, self.gmr.predict(x))

    def velocity_and_covariance(self, x: Array) -> tuple[Array, Array]:
        x = np.asarray(x, float)
        f, cov = self.gmr.predict_with_covariance(x)
        if self.diffeo is not None:
            return self.velocity_batch(x[None])[0], cov
        return self._repair(x, f), cov

    def velocity_batch(self, x: Array) -> Array:
        x = np.atleast_2d(np.asarray(x, float))
        phi = self.diffeo
        if phi is not None:  # compiled (the NumPy definition: Diffeomorphism.velocity_batch)
            if not np.all(np.isfinite(x)) or x.shape[1:] != phi.origin.shape:
                return phi.velocity_batch(x, self.decay_rate, math.sqrt(self.v_near))
            return diffeo_velocity_batch(np.ascontiguousarray(x), phi.centres, phi.shifts,
                                         phi.rhos, phi.origin, self.decay_rate,
                                         math.sqrt(self.v_near), phi.speeds, phi.speed_step,
                                         phi.speed_cap)
        f = self.gmr.predict_batch(x)
        assert isinstance(f, np.ndarray)
        if self.local is not None:
            f = f - self.local.correction_batch(x)
        if self.lyapunov is not None:
            value, grad = self.lyapunov.value_and_gradient_batch(x)
            slope = np.einsum("ni,ni->n", grad, f)
            need = slope + self.margin(value)
            norm2 = np.einsum("ni,ni->n", grad, grad)
            if self.step_margin > 0.0:
                safe = np.where(norm2 > 0, norm2, 1.0)
                tangential = f - (slope / safe)[:, None] * grad
                curvature = self.lyapunov.curvature_bound_batch(x)
                need = need + self.step_margin * curvature * np.einsum(
                    "ni,ni->n", tangential, tangential)
            scale = np.where(need > 0.0, need / np.where(norm2 > 0, norm2, 1.0), 0.0)
            f = f - scale[:, None] * grad
        return f

    def lyapunov_value(self, x: Array) -> Array:
        """``V`` at rows of ``x``: ``|phi(x) - phi(x*)|^2`` (diffeo) or the learned ``V``."""
        if self.diffeo is not None:
            y = self.diffeo.forward_batch(x)
            return np.einsum("ni,ni->n", y, y)
        assert self.lyapunov is not None
        return self.lyapunov.value_and_gradient_batch(x)[0]

    def lyapunov_rates(self, x: Array) -> tuple[Array, Array]:
        """``dV/dt`` of the output field and the required ``-rho`` at rows of ``x``."""
        if self.diffeo is not None:
            y, jac = self.diffeo.forward_and_jacobian_batch(x)
            rate = 2.0 * np.einsum("ni,nij,nj->n", y, jac, self.velocity_batch(x))
            return rate, -np.asarray(self.margin(np.einsum("ni,ni->n", y, y)))
        assert self.lyapunov is not None
        value, grad = self.lyapunov.value_and_gradient_batch(x)
        rate = np.einsum("ni,ni->n", grad, self.velocity_batch(x))
        return rate, -np.asarray(self.margin(value))

    def arrival_time_bound(self, v_start: float, v_end: float) -> float:
        """Time within which ``V`` falls from ``v_start`` to ``v_end`` (global mode)."""
        if v_start <= v_end:
            return 0.0
        w0, w1, wn = np.sqrt(v_start), np.sqrt(v_end), np.sqrt(self.v_near)
        return float((np.log(w0 / w1) + (w0 - w1) / wn) / self.decay_rate)


def lyapunov_upper_bound(lyap: Lyapunov, box: Array, factor: float) -> float:
    """An upper bound on ``V`` over ``box`` scaled by ``factor`` (:func:`dsmp.region.scaled_box`).

    With ``rho`` the largest ``|u|`` there (the farthest corner from the centre, over the
    scale): ``u^T P0 u <= lambda_max(P0) rho^2`` and ``u^T P_l (u - mu_l) <= lambda_max(P_l)
    rho^2 + |P_l mu_l| rho``, so ``V <= lambda_max(P0) rho^2 + sum_l max(0, ...)^2``.  What
    ``dsmp fit`` samples of ``V`` in that region (its arrival-time bound, ``V_near``) is below.
    """
    lo, hi = scaled_box(box, factor)
    far = np.maximum(np.abs(lo - lyap.centre), np.abs(hi - lyap.centre))
    rho = float(np.linalg.norm(far)) / lyap.scale
    bound = float(np.linalg.eigvalsh(0.5 * (lyap.p0 + lyap.p0.T)).max()) * rho**2
    for p_l, mu_l in zip(lyap.p, lyap.mu, strict=True):
        top = float(np.linalg.eigvalsh(0.5 * (p_l + p_l.T)).max())
        bound += max(0.0, top * rho**2 + float(np.linalg.norm(p_l @ mu_l)) * rho) ** 2
    return bound


def jacobian_numeric(field: StableField, x: Array, step: float) -> Array:
    """Central-difference Jacobian of the output field (for checking certificates)."""
    d = len(x)
    cols = []
    for i in range(d):
        e = np.zeros(d)
        e[i] = step
        cols.append((field.velocity(x + e) - field.velocity(x - e)) / (2 * step))
    return np.stack(cols, axis=1)


def check_field(field: StableField, box: Array, samples: int = 2000, seed: int = 0) -> str | None:
    """Re-check a field's certificate; return why it fails, or None.

    ``local``: ``f(x*) = 0`` and the Jacobian at ``x*`` Hurwitz.  ``global``: ``V`` a valid
    candidate, ``alpha > 0``, and ``dV/dt <= -rho < 0`` on ``samples`` seeded states
    in ``box`` scaled by 2 about its centre, plus a shell around the attractor.
    """
    if field.diffeo is not None:
        return _check_diffeo(field, box, samples, seed)
    if field.lpv is not None:
        why = check_lpv(field.gmr, field.lpv)
        if why:
            return why
        if not 0 < field.step_margin <= field.lpv.step * (1 + 1e-9):
            return "the step margin is not within the LPV certificate's Euler step"
        return None
    if field.local is not None:
        x_star = field.local.attractor
        extent = float(np.max(box[1] - box[0])) or 1.0
        f0 = field.velocity(x_star)
        if not np.all(np.isfinite(f0)) or np.abs(f0).max() > 1e-9 * max(1.0, extent):
            return f"f(attractor) = {np.abs(f0).max():.3g}, not 0"
        step = 1e-6 * float(np.min(field.local.radius))
        # the global repair is not differentiable where it switches on; check the local field
        local_only = StableField(field.gmr, field.local)
        eig = np.linalg.eigvals(jacobian_numeric(local_only, x_star, step))
        if eig.real.max() >= 0:
            return f"the Jacobian at the attractor is not Hurwitz (max Re eig {eig.real.max():.3g})"
        stored = np.sort_complex(field.local.eigenvalues)
        mismatch = np.abs(np.sort_complex(eig) - stored).max()
        if mismatch > 1e-4 * max(1.0, np.abs(stored).max()):
            return (f"the stored Jacobian eigenvalues {np.round(stored, 6)} do not match the "
                    f"field's {np.round(np.sort_complex(eig), 6)}")
    if field.lyapunov is not None:
        why = check_certificate(field.lyapunov) or _rate_problem(field)
        if why:
            return why
        rng = np.random.default_rng(seed)
        region = scaled_box_samples(box, 2.0, samples, rng)
        x_star = field.lyapunov.centre
        extent = np.maximum(box[1] - box[0], 1e-9)
        shell = x_star + 1e-3 * extent * rng.normal(size=(samples // 4, len(x_star)))
        states = np.vstack([region, shell])
        states = states[np.linalg.norm(states - x_star, axis=1) > 1e-12]
        rate, required = field.lyapunov_rates(states)
        if not np.all(np.isfinite(rate)):
            return "dV/dt is not finite on sampled states"
        tol = 1e-9 * (np.abs(required) + np.abs(rate)) + 1e-300
        bad = rate > required + tol
        if bad.any() or np.any(required >= 0):
            i = int(np.argmax(bad)) if bad.any() else int(np.argmax(required >= 0))
            return f"dV/dt = {rate[i]:.3g} is not below -rho = {required[i]:.3g} at a sampled state"
    return None


def _check_diffeo(field: StableField, box: Array, samples: int, seed: int) -> str | None:
    """A diffeo field's certificate: every kernel invertible (exact), ``alpha > 0``,
    ``V_near > 0``, and on sampled states of the 2x box ``dV/dt = -rho(V)`` to round-off."""
    assert field.diffeo is not None
    why = field.diffeo.check() or _rate_problem(field)
    if why:
        return why
    if field.diffeo.origin.shape[0] != field.gmr.in_dim:
        return "the diffeomorphism's dimension is not the DS's"
    states = scaled_box_samples(box, 2.0, samples, np.random.default_rng(seed))
    rate, required = field.lyapunov_rates(states)
    if not np.all(np.isfinite(rate)):
        return "dV/dt is not finite on sampled states"
    bad = np.abs(rate - required) > 1e-6 * np.abs(required) + 1e-300
    bad &= rate > required
    if bad.any():
        i = int(np.argmax(bad))
        return f"dV/dt = {rate[i]:.3g} is not below -rho = {required[i]:.3g} at a sampled state"
    return None


def _rate_problem(field: StableField) -> str | None:
    """Why the required decay ``rho`` of a certified field is not a decay, or None."""
    if not (np.isfinite(field.decay_rate) and field.decay_rate > 0):
        return "decay rate alpha must be positive"
    if not field.v_near > 0 or not field.step_margin >= 0:
        return "V_near must be positive and the step margin non-negative"
    return None
