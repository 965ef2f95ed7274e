"""The learned motion policy: a position DS and an orientation DS (paper Eq. 8).

``x_dot = f_x(x)`` and ``o_dot = f_o(o)``, each a GMR over its own state, coupled only through
the inverse kinematics.  State spaces:

* ``cartesian``: ``x`` in the target frame (m), attractor at the origin;
* ``rotvec``: rotation vector of the end-effector's orientation relative to the target (rad),
  attractor at the origin (the identity);
* ``axis-angle``: the paper's ``[s; phi]``; its attractor is ``[s*; 0]`` where ``s*`` is the
  normalised mean of the demonstrations' final (held) axes — at ``phi = 0`` any axis is the
  identity, so ``s*`` only fixes where in the degenerate set the DS is anchored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dsmp.boxes import DEFAULT_TOLERANCE
from dsmp.learn.coupling import OrientationCoupling, ProgressCoupling
from dsmp.learn.gmr import GaussianMixtureRegression
from dsmp.learn.stability import ARRIVAL_REGION, StableField, certified_arrival_bound
from dsmp.rotations import Array

REPRESENTATIONS = ("cartesian", "rotvec", "axis-angle")
VARIABLES = {
    "cartesian": (["x", "y", "z"], ["x_dot", "y_dot", "z_dot"]),
    "cartesian2": (["x", "y"], ["x_dot", "y_dot"]),
    "rotvec": (["rx", "ry", "rz"], ["rx_dot", "ry_dot", "rz_dot"]),
    "axis-angle": (["sx", "sy", "sz", "phi"], ["sx_dot", "sy_dot", "sz_dot", "phi_dot"]),
}


# a planar (x, y) position DS is reproduced in 3-D, its plane the target frame's x-y: the
# lifted field is [f(x, y); -PLANAR_RATE z] (z held at the plane, exponentially stable), the
# covariance block-diagonal with the z variance the mean of the planar ones
PLANAR_RATE = 2.0  # 1/s


def lift_planar(x: Array) -> Array:
    """Positions ``(..., 2)`` of a planar task as ``(..., 3)`` on its plane (``z = 0``);
    3-D positions unchanged."""
    x = np.asarray(x, float)
    if x.shape[-1] != 2:
        return x
    return np.concatenate([x, np.zeros((*x.shape[:-1], 1))], axis=-1)


@dataclass
class DynamicalSystem:
    """One learned DS ``xi_dot = f(xi)``: a GMR, its stability repair, what it was learned from.

    ``field`` is what the DS outputs: the GMR of Eq. 7 (``stability none``) or its repaired
    version (:mod:`dsmp.learn.stability`); the covariance is always the GMR's.
    """

    name: str  # "position" | "orientation"
    representation: str
    gmr: GaussianMixtureRegression
    attractor: Array
    bounding_box: Array  # (2, d): min and max of the demonstrated states
    info: dict[str, Any] = field(default_factory=dict)
    field: StableField | None = None

    def __post_init__(self) -> None:
        if self.field is None:
            self.field = StableField(self.gmr)

    @property
    def dim(self) -> int:
        return self.gmr.in_dim

    @property
    def stability(self) -> str:
        assert self.field is not None
        return self.field.mode

    @property
    def components_label(self) -> str:
        """K as every output shows it: the fitted components, ``+ background`` when the
        mixture also holds the broad background component (``8 + background``)."""
        fitted = int(self.info.get("n_components", self.gmr.n_components))
        return f"{fitted} + background" if self.gmr.n_components > fitted else f"{fitted}"

    def arrival_bound(self, factor: float = ARRIVAL_REGION,
                      tolerance: float | None = None) -> float | None:
        """The certificate's time (s) within which every start in the bounding box scaled by
        ``factor`` comes within ``tolerance`` (default: the representation's) of the
        attractor (:func:`dsmp.learn.stability.certified_arrival_bound`); None for ``none``
        and ``local``, which certify no rate."""
        assert self.field is not None
        if self.field.mode not in ("global", "lpv", "diffeo"):
            return None
        tol = DEFAULT_TOLERANCE[self.representation] if tolerance is None else tolerance
        return certified_arrival_bound(self.field, self.attractor, self.bounding_box, factor,
                                       tol)

    def velocity(self, state: Array) -> Array:
        """``f(state)`` (Eq. 7, repaired by the stability mode)."""
        return self.field.velocity(state)  # type: ignore[union-attr]

    def velocity_and_covariance(self, state: Array) -> tuple[Array, Array]:
        """``f(state)`` and the conditional covariance of the velocity."""
        return self.field.velocity_and_covariance(state)  # type: ignore[union-attr]

    def velocity_batch(self, states: Array) -> Array:
        return self.field.velocity_batch(states)  # type: ignore[union-attr]

    def task_velocity_and_covariance(self, x: Array) -> tuple[Array, Array]:
        """:meth:`velocity_and_covariance` at a 3-D position ``x``: a planar DS lifted,
        ``[f(x, y); -k z]`` with ``k`` :data:`PLANAR_RATE` and ``Var z_dot`` the mean of the
        planar variances."""
        if self.dim != 2:
            return self.velocity_and_covariance(x)
        f, cov = self.velocity_and_covariance(np.asarray(x, float)[:2])
        lifted = np.zeros((3, 3))
        lifted[:2, :2] = cov
        lifted[2, 2] = 0.5 * float(np.trace(cov))
        return np.array([f[0], f[1], -PLANAR_RATE * float(x[2])]), lifted

    def integrate(self, x0: Array, dt: float, steps: int, method: str = "euler") -> Array:
        """Roll the DS out from ``x0``: ``(steps + 1, d)`` states (explicit Euler or RK4)."""
        return integrate(self.velocity, x0, dt, steps, method)


def integrate(f: Any, x0: Array, dt: float, steps: int, method: str = "euler") -> Array:
    """Integrate ``x_dot = f(x)`` with a fixed step."""
    if method not in ("euler", "rk4"):
        raise ValueError(f"unknown integration method {method!r}")
    out = np.empty((steps + 1, len(x0)))
    x = np.array(x0, dtype=float)
    out[0] = x
    for i in range(steps):
        if method == "euler":
            x = x + dt * f(x)
        else:
            k1 = f(x)
            k2 = f(x + 0.5 * dt * k1)
            k3 = f(x + 0.5 * dt * k2)
            k4 = f(x + dt * k3)
            x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[i + 1] = x
    return out


@dataclass
class Policy:
    """The position and orientation DS of one task (either may be absent)."""

    position: DynamicalSystem | None
    orientation: DynamicalSystem | None
    provenance: dict[str, Any] = field(default_factory=dict)
    # orientation in step with position or progress (dsmp.learn.coupling); None: the paper's
    # decoupled DS
    coupling: OrientationCoupling | ProgressCoupling | None = None

    @property
    def systems(self) -> list[DynamicalSystem]:
        return [ds for ds in (self.position, self.orientation) if ds is not None]

    @property
    def state_dim(self) -> int:
        return sum(ds.dim for ds in self.systems)

    def split(self, state: Array) -> list[Array]:
        """Cut a concatenated state ``[position; orientation]`` into the DS' states."""
        cuts = np.cumsum([ds.dim for ds in self.systems])[:-1]
        return np.split(np.asarray(state, float), cuts, axis=-1)

    def velocity(self, state: Array) -> Array:
        """Concatenated ``[f_x(x); f_o(o)]``."""
        return np.concatenate(
            [ds.velocity(s) for ds, s in zip(self.systems, self.split(state), strict=True)]
        )

    def integrate(self, x0: Array, dt: float, steps: int, method: str = "euler") -> Array:
        """Roll both DS out from the concatenated state ``x0`` (they are uncoupled, Eq. 8)."""
        parts = [
            ds.integrate(s, dt, steps, method)
            for ds, s in zip(self.systems, self.split(x0), strict=True)
        ]
        return np.hstack(parts)
