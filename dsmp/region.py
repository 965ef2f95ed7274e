"""Region of applicability (paper §IV-B): does the DS reach its attractor from starts filling
the demonstrations' bounding box scaled by a factor?

Starts are a seeded uniform sample of the box ``centre ± factor × half-extent``; every start is
rolled out by explicit Euler (all at once, vectorised) for a time budget, and the final
distance to the attractor is compared with a tolerance.

The budget of a certified DS (``global``, ``lpv``, ``diffeo``) is its certificate's arrival-time
bound from every state of that box into that tolerance (:meth:`DynamicalSystem.arrival_bound`,
computed from the checked rate law, not read from the file): each start must arrive within
it, so a start that misses is a broken certificate, never a slow start that floating point put
on the wrong side of a fixed budget.  Without a certified rate (``none``, ``local``) the budget
is :data:`UNCERTIFIED_BUDGET` x the median demonstration duration.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from dsmp import progress
from dsmp.boxes import DEFAULT_TOLERANCE as DEFAULT_TOLERANCE
from dsmp.boxes import scaled_box as scaled_box
from dsmp.boxes import scaled_box_samples
from dsmp.learn.stability import arrival_end_value
from dsmp.rotations import Array

if TYPE_CHECKING:
    from dsmp.policy import DynamicalSystem

MAX_STEP = 0.002  # s: the rollout step is at most the control period of a 500 Hz loop
MAX_STEPS = 20_000  # per rollout: bounds the time of a region study of a very slow motion
CERTIFIED_STEP_FRACTION = 5e-4  # a certified DS's coarsest step, of the median duration
UNCERTIFIED_BUDGET = 10.0  # x the median demonstration duration, without a certified bound


def region_starts(ds: DynamicalSystem, factor: float, n: int, seed: int) -> Array:
    """``n`` seeded uniform starts in the bounding box scaled by ``factor`` about its centre."""
    return scaled_box_samples(ds.bounding_box, factor, n, np.random.default_rng(seed))


def region_of_applicability(
    ds: DynamicalSystem,
    factor: float = 2.0,
    n_starts: int = 200,
    seed: int = 0,
    tolerance: float | None = None,
    time_budget: float | None = None,
) -> dict[str, Any]:
    """Fraction of starts in the scaled box that end within ``tolerance`` of the attractor,
    within ``time_budget`` (default: the certified arrival-time bound, module doc), and the
    slowest first arrival."""
    tol = DEFAULT_TOLERANCE[ds.representation] if tolerance is None else tolerance
    bound = ds.arrival_bound(factor, tol)
    duration = float(ds.info.get("demo_duration", 5.0))
    if time_budget is not None:
        budget, rule = time_budget, "given"
    elif bound is not None and bound > 0:
        budget, rule = bound, "arrival_time_bound"
    else:
        budget = UNCERTIFIED_BUDGET * duration
        rule = f"{UNCERTIFIED_BUDGET:g}x demo_duration"
    dt = min(float(ds.info.get("demo_dt", MAX_STEP)), MAX_STEP)
    if ds.field.step_margin > 0:
        dt = min(dt, ds.field.step_margin)  # within the certified Euler step
    steps = max(1, math.ceil(budget / dt))
    # a slow motion (minutes): coarser steps, still << 1 / decay rate; a certified one allows
    # more steps (coarser Euler steps can stall where the continuous field would not) and
    # stops once every start is inside the level set V <= V_end (the flow never leaves it)
    v_end = None if bound is None else arrival_end_value(ds.field, ds.attractor, tol)
    if steps > MAX_STEPS:
        coarse = budget / MAX_STEPS
        if v_end is not None:  # at most CERTIFIED_STEP_FRACTION of the demonstrations' duration
            coarse = min(coarse, CERTIFIED_STEP_FRACTION * duration)
        dt = max(dt, coarse)
        steps = max(1, math.ceil(budget / dt))
    x = region_starts(ds, factor, n_starts, seed)
    finite = np.ones(len(x), dtype=bool)
    arrival = np.full(len(x), np.inf)  # the first time within the tolerance
    for i in range(steps):
        if i % 100 == 0:
            progress.tick(min(100, steps - i))
            if (v_end is not None and np.isfinite(arrival).all()
                    and np.all(ds.field.lyapunov_value(x) <= v_end)):
                break
        x = x + dt * ds.velocity_batch(x)
        bad = ~np.all(np.isfinite(x), axis=1) | (np.abs(x).max(axis=1) > 1e12)
        if bad.any():
            finite &= ~bad
            x[bad] = ds.attractor + 1e12  # parked far away: counted as a failure
        inside = np.linalg.norm(x - ds.attractor, axis=1) <= tol
        arrival[inside & ~np.isfinite(arrival)] = (i + 1) * dt
    distance = np.linalg.norm(x - ds.attractor, axis=1)
    distance[~finite] = np.inf
    reached = distance <= tol
    shown = np.where(np.isfinite(distance), distance, np.nan)
    q = np.nanpercentile(shown, [0, 50, 90, 100]) if np.isfinite(shown).any() else [np.nan] * 4
    return {
        "system": ds.name,
        "representation": ds.representation,
        "stability": ds.stability,
        "factor": factor,
        "starts": n_starts,
        "seed": seed,
        "tolerance": tol,
        "time_budget_s": budget,
        "time_budget_from": rule,
        "arrival_time_bound_s": bound,
        "slowest_arrival_s": float(arrival.max()) if np.isfinite(arrival).all() else None,
        "dt_s": dt,
        "reached_fraction": float(reached.mean()),
        "diverged": int((~finite).sum()),
        "final_distance": {"min": float(q[0]), "median": float(q[1]), "p90": float(q[2]),
                           "max": float(q[3])},
    }


def region_unit(representation: str) -> tuple[str, float]:
    """The unit the region table shows a DS's state distances in, and its scale from SI."""
    if representation.startswith("cartesian"):
        return "mm", 1e3
    if representation == "rotvec":
        return "deg", 180.0 / math.pi
    return "state", 1.0  # axis-angle [s; phi]: a unit axis and an angle, no one unit


def format_table(results: list[dict[str, Any]]) -> str:
    """The region study, each distance in its DS's unit (mm or deg), and its time budget
    (``bound``: the certificate's arrival-time bound; ``10x``: of the demonstrations'
    duration; ``given``) against the slowest first arrival."""
    lines = [f"{'system':<12} {'state':<10} {'stability':<9} {'region':>6} {'starts':>6} "
             f"{'reached':>8} {'median final':>14} {'max final':>14} {'tolerance':>14} "
             f"{'slowest':>9} {'budget':>15}"]
    for r in results:
        fd = r["final_distance"]
        unit, scale = region_unit(str(r["representation"]))

        def cell(value: float, unit: str = unit, scale: float = scale) -> str:
            return f"{value * scale:.3g} {unit}"

        slowest = r.get("slowest_arrival_s")
        rule = str(r.get("time_budget_from", ""))
        tag = {"arrival_time_bound": "bound", "given": "given"}.get(rule, rule.split(" ")[0])
        budget = f"{r['time_budget_s']:.3g} s {tag}".rstrip()
        lines.append(f"{r['system']:<12} {r['representation']:<10} {r['stability']:<9} "
                     f"{r['factor']:>5.1f}x {r['starts']:>6} {r['reached_fraction']:>8.1%} "
                     f"{cell(fd['median']):>14} {cell(fd['max']):>14} "
                     f"{cell(r['tolerance']):>14} "
                     f"{'-' if slowest is None else f'{slowest:.3g} s':>9} {budget:>15}")
    return "\n".join(lines)


def format_csv(results: list[dict[str, Any]]) -> str:
    lines = ["system,representation,stability,factor,starts,reached_fraction,"
             "final_distance_median,final_distance_max,tolerance,slowest_arrival_s,"
             "time_budget_s,time_budget_from"]
    for r in results:
        fd = r["final_distance"]
        lines.append(",".join(str(v) for v in (
            r["system"], r["representation"], r["stability"], r["factor"], r["starts"],
            r["reached_fraction"], fd["median"], fd["max"], r["tolerance"],
            "" if r.get("slowest_arrival_s") is None else r["slowest_arrival_s"],
            r["time_budget_s"], r.get("time_budget_from", ""))))
    return "\n".join(lines)
