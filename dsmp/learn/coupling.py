r"""Orientation in step with position (``dsmp fit --orientation-coupling position``).

The paper's orientation DS (Eq. 8) runs on its own clock: from a start the demonstrations
never made, or when the position is slowed or pushed, the hand turns on time while it
travels late.  After Shukla & Billard's coupled dynamical systems (2012), the orientation
is instead made a learned function of the position, tracked by a stable DS:

* the *desired orientation* ``r_d(x)``: Gaussian Mixture Regression of the rotation vector on
  the position, ``E[r | x]``, from a GMM over ``[x; r]`` of the demonstrations (both in the
  target's frame), shifted so that ``r_d(0) = 0``
  (``r_d(x) = E[r | x] - E[r | 0]``) and capped at the largest demonstrated angle
  (``|r_d| <= max_angle``: no extrapolated spin far from the demonstrations);
* the *tracking DS*: ``r_dot = J_d(x) x_dot - k (r - r_d(x))`` with ``J_d x_dot`` the rate of
  change of ``r_d`` along the position's motion (feed-forward) and ``k > 0`` the gain.

Then the tracking error ``e = r - r_d(x)`` obeys ``e_dot = -k e`` exactly: it decays as
``exp(-k t)`` whatever the position does (while ``|r_dot|`` stays below ``max_rate``, twice
the fastest demonstrated turn; beyond it the command is scaled down).  The position DS
converges to ``x = 0`` (its own certificate), ``r_d`` is continuous with ``r_d(0) = 0``, so
``r = r_d(x) + e -> 0``: the orientation reaches the target, at the pace of the position.

The covariance the IK weights by (Eq. 9) is propagated through the same expression:
``Cov[r_dot] = J_d Cov[x_dot] J_d^T + k^2 Cov[r | x]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dsmp.learn.gmr import GaussianMixtureRegression
from dsmp.learn.stability import StableField
from dsmp.rotations import Array

# none | position (OrientationCoupling) | progress, hybrid (ProgressCoupling)
KINDS = ("none", "position", "progress", "hybrid")
PROGRESS_KINDS = ("progress", "hybrid")


@dataclass
class OrientationCoupling:
    """``r_d(x)`` and the tracking DS ``r_dot = J_d(x) x_dot - k (r - r_d(x))``."""

    gmr: GaussianMixtureRegression  # E[r | x]: in = position (3), out = rotation vector (3)
    offset: Array  # E[r | 0], subtracted so that r_d(0) = 0
    gain: float  # k (1/s)
    max_angle: float  # rad: |r_d| is capped here
    step: float  # m: finite-difference step of the feed-forward term
    max_rate: float = np.inf  # rad/s: |r_dot| is capped here

    def desired(self, x: Array) -> Array:
        """``r_d(x)``, capped at ``max_angle`` (non-finite only for non-finite inputs or a
        damaged model; the control loop turns a non-finite command into the safe one)."""
        with np.errstate(over="ignore", invalid="ignore"):
            return self._capped(self.gmr.predict(np.asarray(x, float)) - self.offset)[0]

    def _capped(self, r: Array) -> tuple[Array, bool]:
        """``r`` scaled down to ``max_angle`` if longer, and whether it was."""
        angle = float(np.sqrt(r @ r))
        if angle > self.max_angle:
            return r * (self.max_angle / angle), True
        return r, False

    def rate(self, x: Array, x_dot: Array, r: Array, cov_x: Array) -> tuple[Array, Array]:
        """``r_dot`` and its covariance at position ``x`` moving at ``x_dot``, orientation ``r``.

        The feed-forward ``J_d x_dot`` uses the GMR's analytic Jacobian (a central difference
        of the capped ``r_d``, ``step`` long, where the cap is active); so does the
        covariance.  ``|r_dot|`` is capped at ``max_rate``.
        """
        x = np.asarray(x, float)
        x_dot = np.asarray(x_dot, float)
        with np.errstate(over="ignore", invalid="ignore"):
            mean, cond = self.gmr.predict_with_covariance(x)
            jac = self.gmr.jacobian(x)
            r_d, capped = self._capped(mean - self.offset)
        if capped:
            speed = float(np.sqrt(x_dot @ x_dot))
            feed = np.zeros(3)
            if speed > 0.0:
                u = (self.step / speed) * x_dot
                feed = (self.desired(x + u) - self.desired(x - u)) * (speed / (2.0 * self.step))
        else:
            feed = jac @ x_dot
        cov = jac @ cov_x @ jac.T + self.gain**2 * cond
        r_dot = feed - self.gain * (np.asarray(r, float) - r_d)
        rate = float(np.sqrt(r_dot @ r_dot))
        if rate > self.max_rate:
            r_dot = r_dot * (self.max_rate / rate)
        return r_dot, 0.5 * (cov + cov.T)


RATE_FACTOR = 2.0  # |r_dot| <= RATE_FACTOR x the fastest demonstrated turn


def make_coupling(gmr: GaussianMixtureRegression, positions: Array, rotvecs: Array,
                  rotvec_rates: Array, duration: float,
                  gain_factor: float) -> OrientationCoupling:
    """The coupling for a GMR of ``r`` on ``x`` fitted to the demonstrations' samples.

    ``k = gain_factor / duration`` (the tracking error decays ``gain_factor`` e-folds over a
    demonstration's duration); ``max_angle`` the largest demonstrated angle (at least 1e-6);
    ``max_rate`` twice the fastest demonstrated ``|r_dot|``, and at least the rate that
    turns ``max_angle`` in a duration: where ``r_d`` changes steeply in space (between
    components, away from the data) the feed-forward would demand a spin no demonstration
    made; the command is scaled down to it (the tracking then decays more slowly, and
    exponentially again once the position slows near the target).
    """
    positions = np.asarray(positions, float)
    scale = float(np.sqrt(np.mean(np.sum(positions**2, axis=1))))
    angle = max(float(np.max(np.linalg.norm(np.asarray(rotvecs, float), axis=1),
                             initial=0.0)), 1e-6)
    fastest = float(np.max(np.linalg.norm(np.asarray(rotvec_rates, float), axis=1),
                           initial=0.0))
    return OrientationCoupling(gmr=gmr, offset=gmr.predict(np.zeros(3)),
                               gain=gain_factor / duration, max_angle=angle,
                               step=max(1e-4 * scale, 1e-12),
                               max_rate=max(RATE_FACTOR * fastest, angle / duration))


def check_coupling(c: OrientationCoupling) -> str | None:
    """Why a loaded coupling cannot be used (None if it can)."""
    if c.gmr.in_dim != 3 or c.gmr.out_dim != 3:
        return "the coupling GMR must map a 3-D position to a 3-D rotation vector"
    if c.offset.shape != (3,) or not np.all(np.isfinite(c.offset)):
        return "the coupling offset must be 3 finite numbers"
    for name, value, top in (("gain", c.gain, 1e4), ("max_angle", c.max_angle, 4 * np.pi),
                             ("step", c.step, 1e3), ("max_rate", c.max_rate, 1e4)):
        if not (np.isfinite(value) and 0.0 < value <= top):
            return f"the coupling {name} must be in (0, {top:g}], got {value!r}"
    if float(np.linalg.norm(c.desired(np.zeros(3)))) > 1e-9:
        return "the desired orientation at the target is not the identity"
    return None


def certificate(field: StableField, x: Array) -> tuple[float, Array]:
    """``V(x)`` and ``grad V`` of a position field's certificate: ``|phi(x) - phi(x*)|^2``
    (diffeo), the learned ``V`` (global), ``(x - x*)^T P (x - x*)`` (lpv); ``|x|^2`` for
    ``none`` and ``local``, which have none (the attractor is the origin)."""
    x = np.asarray(x, float)
    if field.diffeo is not None:
        y, jac = field.diffeo.forward_and_jacobian_batch(x[None])
        return float(y[0] @ y[0]), 2.0 * jac[0].T @ y[0]
    if field.lyapunov is not None:
        return field.lyapunov.value_and_gradient(x)
    p, centre = quadratic_metric(field, len(x))
    dx = x - centre
    return float(dx @ p @ dx), (p + p.T) @ dx


def certificate_values(field: StableField, x: Array) -> Array:
    """:func:`certificate`'s ``V`` at rows of ``x``."""
    x = np.atleast_2d(np.asarray(x, float))
    if field.diffeo is not None or field.lyapunov is not None:
        return np.asarray(field.lyapunov_value(x), float)
    p, centre = quadratic_metric(field, x.shape[1])
    dx = x - centre
    return np.einsum("ni,ij,nj->n", dx, p, dx)


def quadratic_metric(field: StableField, dim: int) -> tuple[Array, Array]:
    """``(P, x*)`` of a field whose certificate is quadratic (lpv) or absent (identity)."""
    if field.lpv is not None:
        return np.asarray(field.lpv.p, float), np.asarray(field.lpv.attractor, float)
    return np.eye(dim), np.zeros(dim)


@dataclass
class ProgressCoupling:
    r"""The orientation conditioned on progress (``--orientation-coupling progress|hybrid``).

    The phase is the position DS's own certificate, normalised, optionally logarithmic, and
    clamped: with ``w(x) = sqrt(V(x) / V_0)``::

        s(x) = min(w, s_max)                      (floor w_f = 0)
        s(x) = min(log(max(w, w_f) / w_f), s_max)  (floor w_f > 0)

    ``V`` as :func:`certificate` (``V_0`` the median ``V`` of the demonstrated starts, so
    ``w`` is about 1 there; ``s_max`` the largest demonstrated phase: a start farther out
    than any demonstration asks for the orientation of the demonstrations' beginning, not an
    extrapolation).  The logarithm spreads the last few per cent of the approach, where
    demonstrations often still turn the hand while the position barely moves (pouring);
    within ``w_f`` of the target ``s = 0``.  Within the arrival tolerance ``d_tol`` of the
    target the phase is also scaled by ``|x| / d_tol`` (continuous, ``0`` at the target): an
    arm that rests there, within tolerance but short of the target, still gets ``r_d -> 0``.
    With ``global``, ``lpv`` and ``diffeo``
    ``dV/dt < 0`` along every rollout of the position DS, so ``s`` is monotone along every
    rollout, from any start: a position detour back through earlier positions does not bring
    back an earlier orientation.  (``none`` and ``local`` certify nothing; ``|x|`` is their
    phase, monotone only where their motion approaches the target.)

    ``r_d = g(u) - g(u_0)``, ``g`` the GMR ``E[r | u]`` with ``u = s`` (``progress``) or
    ``u = [x; s]`` (``hybrid``: the phase separates positions passed twice), ``u_0`` its value
    at the target, capped at ``max_angle``; tracked as :class:`OrientationCoupling`::

        r_dot = J_d x_dot - k (r - r_d(x)),  J_d = dg/dx + dg/ds (grad s)^T

    so again ``e = r - r_d`` obeys ``e_dot = -k e`` (while ``|r_dot| <= max_rate``).  With a
    pace ``beta > 0`` the error also shrinks with the progress made::

        r_dot = J_d x_dot - (k + beta max(0, -w_dot / w)) (r - r_d(x)),
        w_dot / w = grad V . x_dot / (2 V)

    (``k = 0``, ``beta = 1``: ``e`` in proportion to ``w``, a start's orientation offset kept
    along the way and gone at the target); ``e_dot = -k_e e`` with ``k_e >= k > 0``.  As
    ``x -> 0`` gives ``s -> 0`` and ``r_d -> 0`` (``s`` and ``r_d`` continuous; with a
    floor ``r_d = 0`` exactly once ``w <= w_f``), ``r = r_d + e -> 0``.
    ``Cov[r_dot] = J_d Cov[x_dot] J_d^T + k^2 Cov[r | u]``.
    """

    gmr: GaussianMixtureRegression  # E[r | u]: u = s (1) or [x; s] (4), out = r (3)
    offset: Array  # g(u_0), subtracted so that r_d(0) = 0
    gain: float  # k (1/s)
    max_angle: float  # rad: |r_d| is capped here
    step: float  # m: finite-difference step of the feed-forward term where capped
    max_rate: float  # rad/s: |r_dot| is capped here
    scale: float  # V_0
    top: float  # s_max
    field: StableField  # the position DS's (its certificate is the phase)
    floor: float = 0.0  # w_f: 0 a linear phase, else logarithmic, 0 within w_f
    pace: float = 0.0  # beta: the tracking error's decay per unit of relative progress
    tolerance: float = 0.0  # m, d_tol: the phase ramps to 0 within it (0: no ramp)

    @property
    def kind(self) -> str:
        return "progress" if self.gmr.in_dim == 1 else "hybrid"

    def phase(self, x: Array) -> tuple[float, Array]:
        """``s(x)`` and ``grad s`` (zero where clamped and at the target)."""
        return self._phase(x)[:2]

    def _phase(self, x: Array) -> tuple[float, Array, Array]:
        """``s``, ``grad s`` and ``grad V / (2 V)`` (so ``w_dot / w`` is its product with
        ``x_dot``; zero at the target)."""
        x = np.asarray(x, float)
        v, grad = certificate(self.field, x)
        rel = grad / (2.0 * v) if v > 0.0 else np.zeros(3)
        w = math.sqrt(max(v, 0.0) / self.scale)
        if not (v > 0.0 and w > self.floor):
            return 0.0, np.zeros(3), rel
        if self.floor > 0.0:
            s, grad = math.log(w / self.floor), rel
        else:
            s, grad = w, grad / (2.0 * math.sqrt(v * self.scale))
        if s >= self.top:
            s, grad = self.top, np.zeros(3)
        d = float(np.sqrt(x @ x))
        if not d > 0.0:
            return 0.0, np.zeros(3), rel
        if d < self.tolerance:  # s |x| / d_tol
            grad = (d / self.tolerance) * grad + (s / self.tolerance) * (x / d)
            s *= d / self.tolerance
        return s, grad, rel

    def _inputs(self, x: Array, s: float) -> Array:
        return np.array([s]) if self.gmr.in_dim == 1 else np.append(x, s)

    def desired(self, x: Array) -> Array:
        """``r_d(x)``, capped at ``max_angle``."""
        x = np.asarray(x, float)
        with np.errstate(over="ignore", invalid="ignore"):
            s, _ = self.phase(x)
            return _cap(self.gmr.predict(self._inputs(x, s)) - self.offset, self.max_angle)[0]

    def rate(self, x: Array, x_dot: Array, r: Array, cov_x: Array) -> tuple[Array, Array]:
        """``r_dot`` and its covariance (as :meth:`OrientationCoupling.rate`, through the
        phase: ``J_d`` the chain rule of the GMR's analytic Jacobian)."""
        x = np.asarray(x, float)
        x_dot = np.asarray(x_dot, float)
        with np.errstate(over="ignore", invalid="ignore"):
            s, grad_s, rel = self._phase(x)
            u = self._inputs(x, s)
            mean, cond = self.gmr.predict_with_covariance(u)
            jac_u = self.gmr.jacobian(u)
            jac = np.outer(jac_u[:, -1], grad_s)
            if self.gmr.in_dim == 4:
                jac = jac + jac_u[:, :3]
            r_d, capped = _cap(mean - self.offset, self.max_angle)
        if capped:
            speed = float(np.sqrt(x_dot @ x_dot))
            feed = np.zeros(3)
            if speed > 0.0:
                h = (self.step / speed) * x_dot
                feed = (self.desired(x + h) - self.desired(x - h)) * (speed / (2.0 * self.step))
        else:
            feed = jac @ x_dot
        gain = self.gain + self.pace * max(0.0, -float(rel @ x_dot))
        cov = jac @ cov_x @ jac.T + gain**2 * cond
        r_dot = feed - gain * (np.asarray(r, float) - r_d)
        rate = float(np.sqrt(r_dot @ r_dot))
        if rate > self.max_rate:
            r_dot = r_dot * (self.max_rate / rate)
        return r_dot, 0.5 * (cov + cov.T)


def _cap(r: Array, top: float) -> tuple[Array, bool]:
    """``r`` scaled down to length ``top`` if longer, and whether it was."""
    angle = float(np.sqrt(r @ r))
    if angle > top:
        return r * (top / angle), True
    return r, False


def phase_inputs(field: StableField, positions: Array, scale: float, kind: str,
                 floor: float = 0.0) -> Array:
    """The GMR inputs ``u`` of the demonstrated positions: ``s`` or ``[x; s]`` (not clamped
    at ``s_max``)."""
    positions = np.asarray(positions, float)
    w = np.sqrt(np.maximum(certificate_values(field, positions), 0.0) / scale)
    s = np.log(np.maximum(w, floor) / floor) if floor > 0.0 else w
    return s[:, None] if kind == "progress" else np.hstack([positions, s[:, None]])


def start_scale(field: StableField, starts: Array) -> float:
    """``V_0``: the median ``V`` of the demonstrated starts (at least 1e-300)."""
    return max(float(np.median(certificate_values(field, starts))), 1e-300)


def make_progress_coupling(gmr: GaussianMixtureRegression, field: StableField, scale: float,
                           inputs: Array, positions: Array, rotvecs: Array,
                           rotvec_rates: Array, duration: float, gain_factor: float,
                           floor: float = 0.0, pace: float = 0.0,
                           tolerance: float = 0.0) -> ProgressCoupling:
    """The progress coupling for a GMR of ``r`` on ``u`` fitted to the demonstrations'
    samples: gains and caps as :func:`make_coupling`, ``s_max`` the largest demonstrated
    phase."""
    positions = np.asarray(positions, float)
    extent = float(np.sqrt(np.mean(np.sum(positions**2, axis=1))))
    angle = max(float(np.max(np.linalg.norm(np.asarray(rotvecs, float), axis=1),
                             initial=0.0)), 1e-6)
    fastest = float(np.max(np.linalg.norm(np.asarray(rotvec_rates, float), axis=1),
                           initial=0.0))
    top = max(float(np.max(np.asarray(inputs, float)[:, -1], initial=0.0)), 1e-6)
    at_target = np.zeros(gmr.in_dim)
    return ProgressCoupling(gmr=gmr, offset=gmr.predict(at_target), gain=gain_factor / duration,
                            max_angle=angle, step=max(1e-4 * extent, 1e-12),
                            max_rate=max(RATE_FACTOR * fastest, angle / duration),
                            scale=scale, top=top, field=field, floor=floor, pace=pace,
                            tolerance=tolerance)


def check_progress(c: ProgressCoupling) -> str | None:
    """Why a loaded progress coupling cannot be used (None if it can)."""
    if c.gmr.in_dim not in (1, 4) or c.gmr.out_dim != 3:
        return ("the progress coupling GMR must map the phase (or position and phase) to a "
                "3-D rotation vector")
    if c.offset.shape != (3,) or not np.all(np.isfinite(c.offset)):
        return "the coupling offset must be 3 finite numbers"
    for name, value, top in (("gain", c.gain, 1e4), ("max_angle", c.max_angle, 4 * np.pi),
                             ("step", c.step, 1e3), ("max_rate", c.max_rate, 1e4),
                             ("scale", c.scale, 1e300), ("top", c.top, 1e6)):
        if not (np.isfinite(value) and 0.0 < value <= top):
            return f"the coupling {name} must be in (0, {top:g}], got {value!r}"
    if not (np.isfinite(c.floor) and 0.0 <= c.floor < 1.0):
        return f"the coupling floor must be in [0, 1), got {c.floor!r}"
    if not (np.isfinite(c.pace) and 0.0 <= c.pace <= 100.0):
        return f"the coupling pace must be in [0, 100], got {c.pace!r}"
    if not (np.isfinite(c.tolerance) and 0.0 <= c.tolerance <= 1.0):
        return f"the coupling tolerance must be in [0, 1] m, got {c.tolerance!r}"
    if float(np.linalg.norm(c.desired(np.zeros(3)))) > 1e-9:
        return "the desired orientation at the target is not the identity"
    return None
