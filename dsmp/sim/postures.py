"""Arm postures that reach a pose with the joints away from their stops: the searches the
start placement (:mod:`dsmp.sim.reproduce`) and the stall recovery (:mod:`dsmp.sim.recovery`)
share, below both."""

from __future__ import annotations

import math

import numpy as np

from dsmp.rotations import Array
from dsmp.sim.kinematics import FRACTION_SCORE_STEP, ArmKinematics, rounded_score

UNREACHABLE_POSITION = 2e-3  # m: an IK solution farther than this from the pose misses it
UNREACHABLE_ANGLE = math.radians(2.0)


CENTRED_ENOUGH = 0.7  # |zeta| (0 middle, 1 limit) below which a start posture is taken at once


def centred_solution(kin: ArmKinematics, position: Array, quat: Array | None, q_seed: Array,
                      rng: np.random.Generator, attempts: int = 6,
                      angle_tolerance: float | None = None) -> Array | None:
    """A configuration reaching ``position`` (and ``quat``: within ``angle_tolerance``, or
    without one as closely as the arm allows), its joints as far from their limits as the
    attempts find: IK from ``q_seed`` first, then from seeded random postures; the reaching
    solution with the smallest ``max |zeta|`` is kept (a person places the arm in a
    comfortable posture, not against its stops).  ``max |zeta|`` is ranked rounded to
    :data:`FRACTION_SCORE_STEP`, the earliest attempt winning a tie, so a 1e-12 change of the
    inputs keeps the choice."""
    from dsmp.robots import random_configuration

    best: tuple[float, Array] | None = None
    for attempt in range(attempts):
        start = q_seed if attempt == 0 else random_configuration(kin.robot, rng, 0.2)
        q, err_p, err_r = kin.solve_pose(position, quat, start, rng, restarts=0,
                                         iterations=150)
        if angle_tolerance is not None:
            if err_p > UNREACHABLE_POSITION or err_r > angle_tolerance:
                continue
        elif err_p > UNREACHABLE_POSITION and quat is not None:
            q, err_p, _ = kin.solve_pose(position, None, q, rng, restarts=0, iterations=150)
        if err_p > UNREACHABLE_POSITION:
            continue
        worst = rounded_score(float(np.max(np.abs(kin.joint_position_fraction(q)),
                                           initial=0.0)), FRACTION_SCORE_STEP)
        if best is None or worst < best[0]:
            best = (worst, q)
        if worst <= CENTRED_ENOUGH / FRACTION_SCORE_STEP:
            break
    return None if best is None else best[1]
