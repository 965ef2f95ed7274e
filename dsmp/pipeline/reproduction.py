"""``reproduce`` as a Python function: a model driven on an arm in closed loop (Table I), from
one start or a sweep of starts, with perturbations.  ``dsmp reproduce`` is this function
plus parsing, printing and the output files."""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dsmp.errors import DsmpWarning
from dsmp.formats.dataset import Dataset
from dsmp.jsontext import dumps
from dsmp.pipeline.learning import Model, as_dataset, as_model, file_reference
from dsmp.pipeline.parameters import REPRODUCE
from dsmp.policy import Policy
from dsmp.validation import AUTO, InvalidArgument, arg, check_auto, python_words

MIN_DT = 1e-5  # s: reproduce's shortest control period
MAX_STEPS = 1_000_000  # control steps one rollout records (about 0.3 GB of arrays)


def _arrival(summary: dict[str, Any]) -> float:
    """The time of the first reach (a rollout run on with ``settle`` lasts longer)."""
    arrived = summary.get("converged_time_s")
    return float(summary["duration_s"] if arrived is None else arrived)


@dataclass(repr=False)
class Rollout:
    """One closed-loop reproduction: the recorded arrays, the settings and the summary
    (``summary``: converged, times, final errors, limit violations, ...)."""

    arrays: dict[str, np.ndarray]
    attrs: dict[str, Any]
    provenance: dict[str, Any]
    path: str = ""
    notes: list[str] = field(default_factory=list)  # what the run chose, in words

    @property
    def summary(self) -> dict[str, Any]:
        return self.attrs["summary"]

    @property
    def converged(self) -> bool:
        return bool(self.summary["converged"])

    @python_words
    def save(self, path: str | Path, force: bool = False) -> None:
        """Write the file ``dsmp reproduce`` writes (an existing one only with ``force``)."""
        from dsmp.formats.files import check_save_path
        from dsmp.formats.rollout import write_rollout

        check_save_path(path, force)
        write_rollout(path, self.arrays, self.attrs, self.provenance, replace=force)
        self.path = str(path)

    def describe(self) -> str:
        """The outcome in one line: converged or why not, the final errors, the counts."""
        from dsmp.evaluation import describe_outcome

        s = self.summary
        state = (f"converged in {_arrival(s):.2f} s" if s["converged"] else
                 f"did not converge in {s['duration_s']:.2f} s ({describe_outcome(s)})")
        angle = ("(position only)" if self.attrs["position_only"]
                 else f"/ {s['final_orientation_error_deg']:.2f} deg")
        return (f"{state}, final error {s['final_position_error_m'] * 1000:.2f} mm {angle}, "
                f"{s['qp_failures']} QP fallbacks, {s['joint_limit_violations']} limit "
                "violations")

    def failure(self) -> str | None:
        """Why the rollout missed its tolerances, or None when it converged."""
        from dsmp.evaluation import describe_outcome

        if self.converged:
            return None
        return (f"did not converge to {self.attrs['position_tolerance'] * 1000:g} mm / "
                f"{math.degrees(self.attrs['orientation_tolerance']):g} deg within "
                f"{self.provenance['options']['duration']:g} s: "
                f"{describe_outcome(self.summary)} (the file is written)")

    def __repr__(self) -> str:
        s = self.summary
        state = (f"converged in {_arrival(s):.2f} s" if s["converged"]
                 else f"did not converge in {s['duration_s']:.2f} s")
        angle = s.get("final_orientation_error_deg")
        error = f"{s['final_position_error_m'] * 1000:.2f} mm" + (
            "" if angle is None else f" / {angle:.2f} deg")
        return (f"Rollout({state}, final error {error}, "
                f"robot {self.attrs['robot']!r})")


@dataclass(repr=False)
class Sweep:
    """Reproductions from many starts and their summary (``summary.json``'s content)."""

    rollouts: list[Rollout]
    report: dict[str, Any]
    path: str = ""
    notes: list[str] = field(default_factory=list)

    @property
    def converged(self) -> int:
        return int(self.report["converged"])

    @python_words
    def save(self, folder: str | Path, force: bool = False) -> None:
        """Write the folder ``dsmp reproduce --starts`` writes: every rollout and
        ``summary.json``, or nothing (an existing folder is replaced only with ``force``)."""
        from dsmp.formats.files import atomic_directory, check_sweep_dir

        check_sweep_dir(folder, [], force)
        with atomic_directory(Path(folder), replace=force) as out:
            for rollout, entry in zip(self.rollouts, self.report["rollouts"], strict=True):
                rollout.save(out / entry["file"], force=True)
            (out / "summary.json").write_text(dumps(self.report) + "\n", encoding="utf-8")
        for rollout, entry in zip(self.rollouts, self.report["rollouts"], strict=True):
            rollout.path = str(Path(folder) / entry["file"])
        self.path = str(folder)

    def describe(self) -> str:
        """The outcome: the counts in one line, then each miss and why."""
        from dsmp.evaluation import describe_outcome

        r, n = self.report, len(self.rollouts)
        lines = [f"{r['converged']} of {n} rollouts converged, {r['joint_limit_violations']} "
                 f"limit violations, {r['qp_failures']} QP fallbacks, {r['homed']} needed a "
                 "homing"]
        if r["converged"] < n:
            lines.append("outcomes: " + ", ".join(f"{k} {v}" for k, v in r["outcomes"].items()))
            lines += [f"  {e['file']}: {describe_outcome(e)}" for e in r["rollouts"]
                      if not e["converged"]]
        return "\n".join(lines)

    def failure(self) -> str | None:
        """How many rollouts missed their tolerances, or None when all converged."""
        n, first = len(self.rollouts), self.rollouts[0]
        if self.converged == n:
            return None
        return (f"{n - self.converged} of {n} rollouts did not converge to "
                f"{first.attrs['position_tolerance'] * 1000:g} mm / "
                f"{math.degrees(first.attrs['orientation_tolerance']):g} deg within "
                f"{first.provenance['options']['duration']:g} s (the files are written; the "
                "outcomes above say why)")

    def __len__(self) -> int:
        return len(self.rollouts)

    def __getitem__(self, i: int) -> Rollout:
        return self.rollouts[i]

    def __repr__(self) -> str:
        r = self.report
        return (f"Sweep({r['converged']} of {r['starts']} converged, "
                f"{r['joint_limit_violations']} limit violations, robot {r['robot']!r})")


def _text(value: Any, name: str) -> str | None:
    """A pose or configuration as the command line's text (numbers: their exact repr)."""
    if value is None or isinstance(value, str):
        return value
    try:
        numbers = np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        raise InvalidArgument(f"{name}: not a sequence of numbers") from None
    return ",".join(repr(float(v)) for v in numbers)


def reproduce(model: Model | Policy | str | Path, robot: str, **options: Any) -> Rollout | Sweep:
    """Drive ``model`` on ``robot`` (a registry name, ``'none'``: the ideal end effector, or
    a URDF path) with the Eq. 9-10 IK: one rollout, or a :class:`Sweep` when ``starts`` (N
    seeded starts in the ``region`` box) or ``starts_from`` (each demonstration's first pose
    of a dataset) is given.  ``target_pose``, ``start_pose`` (7 numbers x, y, z, qw, qx, qy,
    qz), ``start_q`` accept sequences or the command line's text; ``scenario`` a shipped
    name or a TOML path.  The options and defaults are ``dsmp reproduce``'s
    (:data:`dsmp.pipeline.parameters.REPRODUCE`; its ``--help``)."""
    for key in ("target_pose", "start_pose", "start_q"):
        options[key] = _text(options.get(key), arg(key))
    duration = options.get("duration")
    if duration is not None and not check_auto(duration, arg("duration"),
                                               "a number of seconds > 0"):
        if isinstance(duration, bool | np.bool_) or not isinstance(
                duration, str | int | float | np.integer | np.floating):
            raise InvalidArgument(f"{arg('duration')}: {duration!r}; give 'auto' or a number "
                                  "of seconds > 0")
        if not isinstance(duration, str):
            options["duration"] = repr(float(duration))
    from dsmp.sim.scenario import Scenario

    objects = {key: options[key] for key, kind in (("starts_from", Dataset),
                                                   ("scenario", Scenario))
               if isinstance(options.get(key), kind)}
    o = {**REPRODUCE.defaults(),
         **REPRODUCE.check({"robot": robot, **options}, skip=tuple(objects)), **objects}
    REPRODUCE.check_needs(o, REPRODUCE.explicit(options))
    return _reproduce(as_model(model), o)


def _reproduce(model: Model, o: dict[str, Any]) -> Rollout | Sweep:
    from dsmp.sim import reproduce as rp
    from dsmp.sim.loop import LoopOptions

    policy, model_file = model.policy, model.path
    robot, ee_frame, seed, factor = o["robot"], o["ee_frame"], o["seed"], o["region"]
    n_starts, starts_from, position_only = o["starts"], o["starts_from"], o["position_only"]
    sweep = n_starts is not None or starts_from is not None
    if not sweep and (o["jobs"] is not None or o["dask"]):
        raise InvalidArgument(f"{arg('jobs')} and {arg('dask')} parallelise a sweep; give "
                              f"{arg('starts')} N")
    if n_starts is not None and starts_from is not None:
        raise InvalidArgument(f"give {arg('starts')} N (region starts) or {arg('starts_from')} "
                              "DATASET.h5 (the demonstrations' starts), not both")
    if sweep and (o["start_q"] or o["start_pose"]):
        raise InvalidArgument(f"give {arg('starts')} or a single start ({arg('start_q')}/"
                              f"{arg('start_pose')}), not both")
    if o["dask"]:
        from dsmp.sweep import check_dask_address

        check_dask_address(o["dask"])
    duration_text, dt = o["duration"], o["dt"]
    auto_duration = duration_text == AUTO
    duration = 1.0 if auto_duration else rp.parse_duration(duration_text, None)
    if not (math.isfinite(duration) and duration > 0):
        raise InvalidArgument(f"{arg('duration')} must be a positive, finite number of seconds "
                              f"or 'auto', got '{duration_text}'")
    if dt < MIN_DT:
        raise InvalidArgument(f"{arg('dt')} {dt:g} s is shorter than dsmp's shortest control "
                              f"period ({MIN_DT:g} s); raise {arg('dt')}")
    if auto_duration:
        duration = rp.parse_duration(duration_text, policy)
    if duration / dt > MAX_STEPS:
        raise InvalidArgument(
            f"{arg('dt')} {dt:g} s over {arg('duration')} {duration:g} s is "
            f"{duration / dt:.3g} steps; dsmp records at most {MAX_STEPS:,} ({arg('dt')} at "
            f"least {MIN_DT:g} s): raise {arg('dt')} or lower {arg('duration')}")
    if o["scenario"] and o["perturb"]:
        raise InvalidArgument(f"give {arg('scenario')} or {arg('perturb')} random, not both")
    from dsmp.control.ik import check_qp_solver

    qp_solver = check_qp_solver(o["qp_solver"])
    rp.check_control_period(policy, dt, model_file)
    if policy.position is None or policy.position.dim not in (2, 3):
        raise InvalidArgument("has no position DS; reproduce needs one (fit a dataset with "
                              "positions, x,y,z or planar x,y)", model_file or None)
    planar = policy.position.dim == 2
    if planar and policy.orientation is None:
        position_only = True  # the plane's task has no orientation to control
    if policy.orientation is None and not position_only:
        raise InvalidArgument(f"has no orientation DS; to control the position only, pass "
                              f"{arg('position_only')} (or fit a dataset with orientation)",
                              model_file or None)
    kin, frame = rp.load_kinematics(robot, ee_frame)
    rng = np.random.default_rng(seed)
    use_orientation = not position_only
    target_pose, start_q, start_pose = o["target_pose"], o["start_q"], o["start_pose"]
    # every pose and configuration given is checked before the searches (IK, auto target)
    if target_pose != "auto":
        tp, tq = (rp.parse_pose(target_pose, "--target-pose") if target_pose
                  else rp.default_target(policy, model_file))
    q_given = rp.parse_start_q(start_q, kin) if start_q else None
    pose_given = rp.parse_pose(start_pose, "--start-pose") if start_pose else None
    notes = []
    if target_pose == "auto":
        tp, tq, q_target = rp.place_target(kin, policy, seed, factor,
                                           use_orientation=use_orientation)
        notes.append("target pose (auto): " + ",".join(f"{v:.17g}" for v in (*tp, *tq)))
    else:
        q_target = rp.check_reachable(kin, tp, tq if use_orientation else None,
                                      "the target pose", rng,
                                      source=None if target_pose else model_file,
                                      full_pose=True)
    start_demos: list[str] = []
    if starts_from is not None:
        shown = as_dataset(starts_from, "starts_from")
        starts = rp.demonstration_start_configurations(kin, shown, tp, tq, seed,
                                                       use_orientation, q_seed=q_target)
        start_demos = [d.name for d in shown.demos]
        n_starts = len(starts)
    elif n_starts is not None:
        starts = rp.region_start_configurations(kin, policy, tp, tq, n_starts, factor, seed,
                                                use_orientation, q_seed=q_target)
    elif q_given is not None:
        starts = [q_given]
    else:
        if pose_given is not None:
            sp, sq = pose_given
        else:
            sp, sq = rp.to_world(tp, tq, *rp.relative_start(policy))
        fix = ("give another --start-pose or --start-q, or use another robot"
               if target_pose == "auto" else None)
        starts = [rp.check_reachable(kin, sp, sq if use_orientation else None,
                                     "the start pose", rp.search_rng(seed, rp.POSE_SEARCH),
                                     q_target, source=None if start_pose else model_file,
                                     **({"fix": fix} if fix else {}))]
    if target_pose == "auto" and len(starts) == 1:  # both, so that the run can be repeated
        notes.append("start q: " + ",".join(f"{v:.17g}" for v in starts[0])
                     + f" (the same run: {arg('target_pose')} and {arg('start_q')} as printed)")
    loaded = _scenario(o, policy, auto_duration, duration)
    if loaded is not None:  # (the ideal end effector's joints are its 6 motion coordinates)
        loaded.check_joints(len(kin.joint_names), list(kin.joint_names))
    options = LoopOptions(dt=dt, duration=duration, ik=o["ik"], coupling=o["coupling"],
                          qp_solver=qp_solver, motor_lag=o["motor_lag"], seed=seed,
                          use_orientation=use_orientation, recovery=o["recovery"],
                          position_tolerance=o["pos_tol"],
                          orientation_tolerance=math.radians(o["ori_tol"]), settle=o["settle"],
                          simulator=o["simulator"])
    from dsmp.sim.simulators import check as check_simulator

    check_simulator(options)
    if loaded is not None:  # an impulse push needs the simulated arm
        loaded.check_simulator(options.simulator)
        late = loaded.late_events(duration)
        if late is not None:
            warnings.warn(late, DsmpWarning, stacklevel=2)
    attrs = {
        "robot": robot, "ee_frame": frame, "dt": dt, "ik": o["ik"], "coupling": o["coupling"],
        "qp_solver": qp_solver, "motor_lag": o["motor_lag"], "position_only": position_only,
        "planar": planar, "recovery": o["recovery"],
        "position_tolerance": options.position_tolerance,
        "orientation_tolerance": options.orientation_tolerance,
        "scenario": loaded.to_dict() if loaded is not None else None,
    }
    provenance = {"command": "reproduce",
                  "model": {**file_reference(model_file), "provenance": policy.provenance},
                  "options": {"duration": duration, "duration_option": duration_text,
                              "seed": seed, "settle": o["settle"],
                              "target_pose": [*tp, *tq]}}

    def rollout(q_start: np.ndarray, arrays: dict[str, Any], events: list[dict[str, Any]],
                result: dict[str, Any]) -> Rollout:
        options_of = {**provenance["options"], "start_q": [float(v) for v in q_start]}
        return Rollout(arrays, {**attrs, "events": events, "summary": result},
                       {**provenance, "options": options_of}, notes=notes)

    if not sweep:
        from dsmp.sim.simulators import run, summary

        recorded = run(policy, kin, starts[0], tp, tq, options, loaded)
        return rollout(starts[0], recorded.arrays(), recorded.events,
                       summary(recorded, options))
    from dsmp.sweep import run_jobs

    jobs = [rp.RolloutJob(policy, robot, ee_frame, q_start, (tp, tq), options, loaded)
            for q_start in starts]
    outcomes = run_jobs(rp.run_rollout_job, jobs, o["jobs"], o["dask"], label="rollouts")
    rollouts = [rollout(q, *outcome) for q, outcome in zip(starts, outcomes, strict=True)]
    report = _sweep_report(rollouts, start_demos, model_file, robot, factor, seed, starts_from)
    return Sweep(rollouts, report, notes=notes)


def _scenario(o: dict[str, Any], policy: Policy, auto_duration: bool, duration: float) -> Any:
    """The perturbation scenario of ``scenario`` (a name, a TOML path or a Scenario) or of
    ``perturb='random'``, or None."""
    from dsmp.sim import reproduce as rp
    from dsmp.sim.scenario import Scenario, load_scenario, random_scenario

    if isinstance(o["scenario"], Scenario):
        return o["scenario"]
    if o["scenario"]:
        from dsmp.samples import resolve_scenario

        return load_scenario(resolve_scenario(o["scenario"]))
    if o["perturb"] == "random":
        # events while the motion is under way: with duration auto, within 2 x the
        # demonstrations' duration (random_scenario puts them in the first 60 %)
        return random_scenario(o["seed"], rp.event_window(policy) if auto_duration
                               else duration)
    return None


def _sweep_report(rollouts: Sequence[Rollout], start_demos: list[str], model_file: str,
                  robot: str, factor: float, seed: int, starts_from: Any) -> dict[str, Any]:
    """``summary.json`` of a sweep (schemas/sweep.schema.json)."""
    from dsmp.evaluation import outcome_counts

    results = []
    for i, r in enumerate(rollouts):
        results.append({"file": f"rollout_{i:03d}.h5", **r.summary})
        if start_demos:
            results[-1]["start_demo"] = start_demos[i]
    n = len(results)
    converged = sum(r["converged"] for r in results)
    outcomes = outcome_counts(results)
    report = {"format": "dsmp-sweep", "format_version": 1,
              "model": Path(model_file).name if model_file else None, "robot": robot,
              "starts": n, "region": factor, "seed": seed, "converged": converged,
              "outcomes": outcomes, "reachable": n - outcomes.get("unreachable", 0),
              "joint_limit_violations": sum(r["joint_limit_violations"] for r in results),
              "qp_failures": sum(r["qp_failures"] for r in results),
              "homed": sum(1 for r in results
                           if any(st.get("homing") for st in r.get("stalls") or [])),
              "rollouts": results}
    if starts_from is not None:
        path = starts_from.path if isinstance(starts_from, Dataset) else str(starts_from)
        report["starts_from"] = Path(path).name if path else None
    return report
