"""Boxes of states: the demonstrations' bounding box scaled about its centre, and uniform
samples of it (the starts of the region of applicability and of the stability checks).

A leaf module (NumPy only), so that the learners below the policy and the region study above
it share one definition without an import circle.
"""

from __future__ import annotations

import math

import numpy as np

from dsmp.rotations import Array

# distance to the attractor that counts as reached, per state representation
DEFAULT_TOLERANCE = {"cartesian": 1e-3, "rotvec": math.radians(1.0),
                     "axis-angle": math.radians(1.0)}


def scaled_box(box: Array, factor: float) -> Array:
    """The box ``(2, d)`` (min and max) scaled by ``factor`` about its centre:
    ``centre +- factor x half-extent`` (a degenerate extent taken as ``1e-9``)."""
    box = np.asarray(box, float)
    centre = 0.5 * (box[0] + box[1])
    half = 0.5 * factor * np.maximum(box[1] - box[0], 1e-9)
    return np.stack([centre - half, centre + half])


def scaled_box_samples(box: Array, factor: float, n: int, rng: np.random.Generator) -> Array:
    """``n`` uniform samples of ``box`` scaled by ``factor`` (:func:`scaled_box`)."""
    lo, hi = scaled_box(box, factor)
    return lo + rng.uniform(size=(n, len(lo))) * (hi - lo)
