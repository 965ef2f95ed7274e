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

from dataclasses import dataclass

import numpy as np

from dsmp.learn.gmr import GaussianMixtureRegression
from dsmp.rotations import Array

KINDS = ("none", "position")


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
