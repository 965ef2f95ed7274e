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
``rho(V)``; with ``w = sqrt V`` (a distance) the rate law is::

    dw/dt <= -alpha w / (1 + w / w_near) - beta max(0, w - w_far)

i.e. ``rho(V) = 2 alpha V / (1 + sqrt(V / V_near)) + 2 beta sqrt V max(0, sqrt V - sqrt
V_far)``: near the attractor ``w`` falls at least as fast as ``exp(-alpha t)``, farther out at
least at the speed ``alpha w_near`` (which leaves the demonstrations' own slow start alone),
and beyond ``V_far`` (a margin above the demonstrations' largest ``V``) also at ``beta`` times
its excess, an exponential approach to the demonstrated level.  The policy outputs the
smallest change of ``f_local`` that decreases ``V`` at least that fast::

    f~(x) = f_local(x) - max(0, grad V . f_local + rho + tau kappa |f_T|^2) / |grad V|^2  grad V

so ``dV/dt = grad V . f~ <= -rho(V) < 0`` for every ``x != x*``
(``grad V`` vanishes only at ``x*``).  ``V`` is radially unbounded, so every motion converges
to ``x*``, and the rate law bounds the arrival time (:meth:`StableField.arrival_time_bound`):
from ``w_0`` into ``w_1`` within ``T(w_0) = (ln(w_0 / w_1) + (w_0 - w_1) / w_near) / alpha``
for ``w_0 <= w_far``, and ``ln(1 + beta (w_0 - w_far) / c) / beta + T(w_far)`` beyond (``c``
the first term's speed at ``w_far``).  From every state of the 2x region
(:func:`certified_arrival_bound`: ``V`` is convex, so its largest value over the box is at a
corner) it is stored, and it is the region study's budget.  Where the GMR already descends
``V`` fast enough (wherever it agrees with the demonstrations) it is output unchanged.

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
from dsmp.learn.lpv import LpvCertificate, check_lpv, contraction
from dsmp.learn.lyapunov import Lyapunov, check_certificate
from dsmp.rotations import Array

MODES = ("none", "local", "global", "lpv", "diffeo")
ARRIVAL_REGION = 2.0  # the stored arrival-time bound holds from every state of the bounding box
#                       scaled by this (the paper's region of applicability)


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
    # beyond V_far (above the demonstrations' largest V) sqrt V also falls at beta (1/s) times
    # its excess: an exponential approach to the demonstrated level (0: none, files before it)
    far_rate: float = 0.0
    v_far: float = float("inf")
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
        """Required decay ``rho = 2 alpha V / (1 + sqrt(V / V_near)) + 2 beta sqrt V
        max(0, sqrt V - sqrt V_far)``: with ``w = sqrt V``, ``dw/dt <= -alpha w / (1 + w /
        w_near) - beta max(0, w - w_far)``."""
        near = 2.0 * self.decay_rate * value / (1.0 + np.sqrt(value / self.v_near))
        if not self.far_rate:
            return near
        root = np.sqrt(value)
        return near + 2.0 * self.far_rate * root * np.maximum(root - np.sqrt(self.v_far), 0.0)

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
            gmr = (np.asarray(self.gmr.predict_batch(x), float) if phi.gmr_weight > 0
                   else np.zeros_like(x))
            if not np.all(np.isfinite(x)) or x.shape[1:] != phi.origin.shape:
                return phi.velocity_batch(x, self.decay_rate, math.sqrt(self.v_near),
                                          self.far_rate, math.sqrt(self.v_far), gmr)
            return diffeo_velocity_batch(np.ascontiguousarray(x), phi.centres, phi.shifts,
                                         phi.rhos, phi.origin, self.decay_rate,
                                         math.sqrt(self.v_near), phi.speeds, phi.speed_step,
                                         phi.speed_cap, self.far_rate, math.sqrt(self.v_far),
                                         np.ascontiguousarray(gmr), phi.gmr_weight,
                                         phi.gmr_radius, phi.gmr_rate, phi.gmr_near)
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
        """``V`` at rows of ``x``: ``|phi(x) - phi(x*)|^2`` (diffeo), ``(x - x*)^T P (x - x*)``
        (lpv) or the learned ``V`` (global)."""
        if self.diffeo is not None:
            y = self.diffeo.forward_batch(x)
            return np.einsum("ni,ni->n", y, y)
        if self.lpv is not None:
            dx = np.atleast_2d(np.asarray(x, float)) - self.lpv.attractor
            return np.einsum("ni,ij,nj->n", dx, self.lpv.p, dx)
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

    def certified_rate(self) -> float:
        """``alpha`` of the rate law ``dV/dt <= -rho(V)``: ``decay_rate`` (global, diffeo);
        for lpv the least contraction ``min_k sigma_k`` of its systems in the metric ``P``
        (``>= alpha`` by construction, computed exactly from the gains, :mod:`dsmp.learn.lpv`),
        since ``dV/dt = sum_k h_k 2 y^T sym(M_k) y <= -2 min_k sigma_k V``."""
        if self.lpv is not None:
            sigma, _ = contraction(self.gmr.gains, 0.5 * (self.lpv.p + self.lpv.p.T))
            return max(float(sigma), float(self.lpv.alpha))
        return float(self.decay_rate)

    def arrival_time_bound(self, v_start: float, v_end: float) -> float:
        """Time within which ``V`` falls from ``v_start`` to ``v_end`` under the rate law
        (:meth:`margin`): below ``w_f = sqrt V_far``, ``dw/dt <= -alpha w / (1 + w / w_near)``
        integrates to ``T(w_0) = (ln(w_0 / w_1) + (w_0 - w_1) / w_near) / alpha``; from beyond
        it, ``ln(1 + beta (w_0 - w_f) / c) / beta + T(w_f)``.  lpv: ``w_near`` infinite,
        ``T = ln(w_0 / w_1) / alpha``."""
        if v_start <= v_end:
            return 0.0
        alpha = self.certified_rate()
        w0, w1 = float(np.sqrt(v_start)), float(np.sqrt(v_end))
        if self.lpv is not None:
            return math.log(w0 / w1) / alpha
        wn = math.sqrt(self.v_near)
        wf = max(math.sqrt(self.v_far), w1)
        if self.far_rate > 0 and w0 > wf:
            # beyond w_f: dz/dt <= -c - beta z for z = w - w_f, c = alpha w_f / (1 + w_f / w_near)
            # (the first term grows with w), so z reaches 0 by ln(1 + beta z_0 / c) / beta
            c = alpha * wf / (1.0 + wf / wn)
            beyond = math.log1p(self.far_rate * (w0 - wf) / c) / self.far_rate
            return beyond + (math.log(wf / w1) + (wf - w1) / wn) / alpha
        return (math.log(w0 / w1) + (w0 - w1) / wn) / alpha


def lyapunov_upper_bound(lyap: Lyapunov, box: Array, factor: float) -> float:
    """The largest ``V`` over ``box`` scaled by ``factor`` (:func:`dsmp.region.scaled_box`),
    exactly: ``V`` is convex (``u^T P0 u`` is; each ``s_l = u^T P_l (u - mu_l)`` is a convex
    quadratic, so ``max(0, s_l)`` is convex and non-negative and its square convex), and a
    convex function's maximum over a box is at one of its ``2^d`` corners."""
    return float(lyap.value_and_gradient_batch(box_corners(scaled_box(box, factor)))[0].max())


def box_corners(box: Array) -> Array:
    """The ``2^d`` corners ``(2^d, d)`` of the box ``(2, d)``."""
    lo, hi = np.asarray(box, float)
    bits = (np.arange(2 ** len(lo))[:, None] >> np.arange(len(lo))) & 1
    return np.where(bits == 1, hi, lo)


def region_value_bound(field: StableField, attractor: Array, box: Array,
                       factor: float) -> float:
    """An upper bound of the certificate's ``V`` over every state of ``box`` scaled by
    ``factor``.  global and lpv: ``V`` is convex, its maximum at a corner (exact).  diffeo:
    ``phi = id + sum_j k_j v_j`` with kernels ``0 <= k_j <= 1``, so ``|y(x)| <= |x - x*| +
    sum_j |v_j| max(k*_j, 1 - k*_j)`` (``k*_j`` the kernels at ``x*``), ``|x - x*|`` convex:
    its maximum at a corner."""
    corners = box_corners(scaled_box(box, factor))
    if field.diffeo is not None:
        at = field.diffeo.activations(np.asarray(attractor, float))
        far = float(np.linalg.norm(corners - attractor, axis=1).max())
        moved = float(np.linalg.norm(field.diffeo.shifts, axis=1) @ np.maximum(at, 1.0 - at))
        return (far + moved) ** 2
    if field.lyapunov is not None:
        return lyapunov_upper_bound(field.lyapunov, box, factor)
    return float(field.lyapunov_value(corners).max())


def arrival_end_value(field: StableField, attractor: Array, tolerance: float) -> float:
    """``V_end``: ``V <= V_end`` puts the state within ``tolerance`` of ``x*``.  global:
    ``V >= lambda_min(P0) |u|^2``, so ``lambda_min(P0) (tol / scale)^2``; lpv
    ``lambda_min(P) tol^2``; diffeo ``(sigma_min(J_phi(x*)) tol / 2)^2`` (``|y| ~ J_phi(x*)
    (x - x*)`` close in; half: the map's curvature over that tiny ball)."""
    if field.diffeo is not None:
        jac = field.diffeo.forward_and_jacobian_batch(np.asarray(attractor, float)[None])[1][0]
        return (float(np.linalg.svd(jac, compute_uv=False).min()) * tolerance / 2.0) ** 2
    if field.lpv is not None:
        p = 0.5 * (field.lpv.p + field.lpv.p.T)
        return float(np.linalg.eigvalsh(p).min()) * tolerance**2
    assert field.lyapunov is not None
    lyap = field.lyapunov
    return float(np.linalg.eigvalsh(0.5 * (lyap.p0 + lyap.p0.T)).min()) * (
        tolerance / lyap.scale) ** 2


def certified_arrival_bound(field: StableField, attractor: Array, box: Array, factor: float,
                            tolerance: float) -> float:
    """The time within which every start in ``box`` scaled by ``factor`` comes within
    ``tolerance`` of ``x*``: :meth:`StableField.arrival_time_bound` from
    :func:`region_value_bound` to :func:`arrival_end_value`."""
    return field.arrival_time_bound(region_value_bound(field, attractor, box, factor),
                                    arrival_end_value(field, attractor, tolerance))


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
