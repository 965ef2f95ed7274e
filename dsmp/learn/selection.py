r"""Model selection on what matters for a motion: held-out rollouts (``--select rollout``).

BIC keeps falling with ``K`` on densely sampled trajectories (neighbouring samples are not
independent), so it picks the top of its range; and the likelihood says nothing about where a
DS *goes*.  Here each candidate (a number of components and a stability mode) is fitted on
part of the demonstrations and rolled out from the first sample of each left-out one, and
scored against it::

    score = DTW(rollout, demo) / (n |demo|) + 0.05 |ln(T / T_demo)|
            + 0.2 mean_i |f(x_i) - x_dot_i| / mean_i |x_dot_i|       (+ 1 if not arrived)

``DTW`` on both paths resampled to ``n = 100`` points (the recursion of
:func:`dsmp.metrics.dtw_distance`, here compiled: :func:`dtw`),
divided by ``n`` and the demonstration's path length (so 0.05 is a mean distance of 5 % of
the path); ``T`` the time the rollout first comes within 1 % of its start distance of the
target, against the demonstration's duration (twice too fast or too slow costs 0.035); the
last term the field's velocity error at the demonstration's own samples (its speed profile,
which a path distance does not see); a rollout that has not arrived within 3x the duration
scores 1 more.  Folds: leave one demonstration out (each fold trains on all the others, so
its model is close to the final one), dealt round-robin into ``min(10, n_demos)`` groups
when there are more than ten (one demonstration: fitted and scored on itself).  Three folds
of two thirds, the previous rule, chose candidates whose test measure ranks against their
score (``bench/selection.py``: Spearman -0.16 in position on RoboTasks9).
The candidate with the lowest mean score is refitted on all demonstrations; every score is
stored in the model.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from dsmp.metrics import direction_error, resample
from dsmp.rotations import Array

N_POINTS = 100
MAX_FOLDS = 10  # leave-one-out up to ten demonstrations, then ten round-robin folds
STEPS = 400  # Heun steps over 3x the demonstration's duration
TIME_WEIGHT = 0.05  # of |ln(arrival time / demonstration duration)|
# of the field's mean velocity error on the demonstration, relative: 0.2 keeps a construction
# whose path is close but whose field runs against the demonstrations (diffeo on LASA's
# WShape, global with a small K) from winning; 0.4, 0.15, 0.1 and 0.05 measured worse
# on LASA's RMSE (README, bench/selection.py)
VELOCITY_WEIGHT = 0.2


@njit(cache=True, nogil=True)
def dtw(a: Array, b: Array) -> float:
    """Dynamic time warping distance of ``a`` (N, d) and ``b`` (M, d), no band:
    ``D(i, j) = |a_i - b_j| + min(D(i-1, j-1), D(i-1, j), D(i, j-1))``, ``D(0, 0) = |a_0 -
    b_0|``, the result ``D(N-1, M-1)``: the same arithmetic as
    :func:`dsmp.metrics.dtw_distance` (so the same number), one row at a time."""
    n, m = a.shape[0], b.shape[0]
    prev = np.full(m, np.inf)
    cur = np.empty(m)
    for i in range(n):
        for j in range(m):
            c = 0.0
            for k in range(a.shape[1]):
                delta = a[i, k] - b[j, k]
                c += delta * delta
            c = math.sqrt(c)
            if i == 0 and j == 0:
                cur[j] = c
                continue
            best = prev[j]  # D(i-1, j), inf on the first row
            if j > 0:
                best = min(best, prev[j - 1], cur[j - 1])
            cur[j] = c + best
        prev, cur = cur, prev
    return prev[m - 1]


@dataclass(frozen=True)
class RolloutScore:
    """One held-out rollout's score (module doc), kept in its parts: ``path`` the DTW term,
    ``time`` ``|ln(T / T_demo)|`` (0 when it did not arrive), ``velocity`` the field's
    relative velocity error, ``direction`` its direction error alone (the mean ``|1 - cos|``
    of :func:`dsmp.metrics.direction_error`, kept for studies of the score, not in it);
    ``float()`` of it is the score."""

    path: float
    time: float
    velocity: float
    arrived: bool
    direction: float = 0.0

    def __float__(self) -> float:
        if not math.isfinite(self.path):
            return math.inf
        total = self.path + VELOCITY_WEIGHT * self.velocity
        return total + (TIME_WEIGHT * self.time if self.arrived else 1.0)


def rollout_score(ds: Any, demo: Array, duration: float,
                  velocity: Array | None = None) -> RolloutScore:
    """Score of the DS ``ds``'s rollout from ``demo[0]`` against ``demo`` (see above),
    in its parts; the rollout runs in the compiled kernel
    (:func:`dsmp.sim.kernel.heun_rollout`)."""
    from dsmp.sim.kernel import heun_rollout, pack_ds

    attractor = np.asarray(ds.attractor, float)
    dt = 3.0 * duration / STEPS
    steps = STEPS
    x0 = np.array(demo[0], float)
    start = float(np.linalg.norm(x0 - attractor))
    states, n, finite = heun_rollout(x0, attractor, dt, steps, 0.01 * start, *pack_ds(ds))
    if not finite:
        return RolloutScore(math.inf, 0.0, 0.0, False)
    path = states[:n]
    arrived = float(np.linalg.norm(path[-1] - attractor)) <= 0.01 * start
    length = float(np.linalg.norm(np.diff(demo, axis=0), axis=1).sum())
    scale = length if length > 0 else max(start, 1e-12)
    distance = dtw(np.ascontiguousarray(resample(path, N_POINTS)),
                   np.ascontiguousarray(resample(demo, N_POINTS))) / (N_POINTS * scale)
    error = turn = 0.0
    if velocity is not None and len(velocity):
        predicted = ds.velocity_batch(demo)
        speed = float(np.mean(np.linalg.norm(velocity, axis=1)))
        if speed > 0:
            error = float(np.mean(np.linalg.norm(predicted - velocity, axis=1))) / speed
        turn = direction_error(predicted, velocity)
    late = abs(math.log(max((n - 1) * dt, dt) / duration)) if arrived else 0.0
    return RolloutScore(distance, late, error, arrived, turn)


def folds(n_demos: int) -> list[tuple[list[int], list[int]]]:
    """``(train, test)`` demonstration indices, round-robin."""
    if n_demos < 2:
        return [([0], [0])]
    k = min(MAX_FOLDS, n_demos)
    return [([i for i in range(n_demos) if i % k != f], [i for i in range(n_demos)
                                                         if i % k == f]) for f in range(k)]


def select(candidates: Sequence[tuple[int, str]], n_demos: int,
           fit: Callable[[list[int], int, str], Any],
           score: Callable[[Any, int], float | RolloutScore]
           ) -> tuple[tuple[int, str], list[dict[str, Any]]]:
    """The candidate ``(K, mode)`` with the lowest mean held-out score, and every score.

    ``fit(train_demos, K, mode)`` returns a model or raises (the candidate is then out);
    ``score(model, demo)`` scores it on one left-out demonstration.
    """
    splits = folds(n_demos)

    def evaluate(k: int, mode: str, fold: int) -> list[float | RolloutScore] | Exception:
        train, test = splits[fold]
        try:
            model = fit(train, k, mode)
        except Exception as exc:
            return exc
        return [score(model, i) for i in test]

    return tally(candidates, len(splits), evaluate)


def tally(candidates: Sequence[tuple[int, str]], n_folds: int,
          evaluate: Callable[[int, str, int], Sequence[float | RolloutScore] | Exception]
          ) -> tuple[tuple[int, str], list[dict[str, Any]]]:
    """:func:`select` from the folds' results: ``evaluate(K, mode, fold)`` gives the scores of
    that fold's left-out demonstrations, or the exception that fitting raised (the candidate
    is then out, its later folds unused).  The results may have been computed in any order,
    side by side: the choice depends only on them (ties: the fewer components, then the
    earlier candidate)."""
    record = []
    for k, mode in candidates:
        scores: list[float | RolloutScore] = []
        for fold in range(n_folds):
            result = evaluate(k, mode, fold)
            if isinstance(result, Exception):
                record.append({"components": k, "stability": mode, "score": None,
                               "error": str(result)[:200]})
                break
            scores += result
        else:
            value = float(np.mean([float(x) for x in scores])) if scores else math.inf
            entry: dict[str, Any] = {"components": k, "stability": mode,
                                     "score": value if math.isfinite(value) else None}
            parts = [x for x in scores if isinstance(x, RolloutScore)]
            if parts and len(parts) == len(scores) and entry["score"] is not None:
                # the score's terms, each a mean over the left-out demonstrations
                entry["parts"] = {name: float(np.mean([getattr(x, name) for x in parts]))
                                  for name in ("path", "time", "velocity", "arrived",
                                               "direction")}
            record.append(entry)
    valid = [r for r in record if r.get("score") is not None]
    if not valid:
        raise ValueError("no candidate model could be fitted and rolled out")
    best = min(valid, key=lambda r: (r["score"], r["components"]))
    return (int(best["components"]), str(best["stability"])), record
