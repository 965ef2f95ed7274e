"""Does the model selection choose what tests best?  (RoboTasks9, the six shared tasks, and
LASA's 26 shapes with ``--benchmark lasa``.)

``dsmp fit``'s default selection (``--select rollout``) scores each candidate ``(K,
stability)`` by held-out rollouts on the training demonstrations (its folds) and keeps the
lowest score; every score is stored in the model.  Here each candidate is then fitted on all
the training demonstrations (``--components K --stability MODE``, the rest ``dsmp fit``'s
defaults) and reproduced on the ideal end effector from each test demonstration's start, with
:mod:`robottasks`'s protocol and measures (position DTW and orientation tracking over the
demo-to-demo floor).  Per task and DS:

* Spearman's rank correlation between the candidates' selection scores and their test
  measure (position ratio for the position DS, orientation ratio for the orientation DS):
  1 means the selection orders the candidates as the test does;
* the chosen candidate's test measure against the best candidate's (the oracle) and the
  mean over candidates.

On LASA (``--benchmark lasa``: demonstrations 1-4 train, 5-7 test, :mod:`lasa`'s protocol)
the test measure of a candidate is its DTWD on the test demonstrations (mm; the benchmark's
path measure), the velocity RMSE and direction error beside it.

Writes ``--out`` (default ``bench/results/selection``): ``selection.json`` and
``selection.md`` (also printed; ``selection_lasa.*`` for LASA).

    python bench/selection.py --data PATH [--protocol cv] [--jobs N]
    python bench/selection.py --benchmark lasa [--jobs N]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from robottasks import (  # the benchmark's protocol, measures and data reader
    DEFAULT_DATA,
    TASKS,
    Job,
    load_task,
    make_dataset,
    raw_demos,
    run_job,
    splits,
)

ROOT = Path(__file__).resolve().parent.parent
MEASURE = {"position": "position_dtw_ratio", "orientation": "orientation_ratio"}


def selection_record(job: Job) -> dict[str, Any]:
    """The default fit's selection on the training demonstrations: per DS the candidates'
    scores and the chosen one."""
    from threadpoolctl import threadpool_limits

    from dsmp.learn.fit import fit_options, fit_policy

    data = load_task(Path(job.data_path))
    dataset = make_dataset(raw_demos(data, job.train, job.task))
    with threadpool_limits(limits=1):
        policy = fit_policy(dataset, fit_options(seed=1))
    out: dict[str, Any] = {"task": job.task, "train": job.train, "test": job.test}
    for ds in policy.systems:
        record = ds.info.get("selection") or {}
        out[ds.name] = {"chosen": record.get("chosen"),
                        "candidates": record.get("candidates", [])}
    return out


def spearman(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Spearman's rank correlation (ties: mean ranks); None with fewer than 3 pairs or no
    spread."""
    from scipy.stats import spearmanr

    if len(x) < 3 or len(set(x)) < 2 or len(set(y)) < 2:
        return None
    value = float(spearmanr(x, y).statistic)
    return value if math.isfinite(value) else None


def candidate_measures(result: dict[str, Any]) -> dict[str, float] | None:
    """Mean test measures of one candidate's rollouts (None if it failed)."""
    rows = [r for r in result.get("rollouts", []) if "error" not in r]
    if "error" in result or not rows:
        return None
    return {name: float(np.mean([r[key] for r in rows])) for name, key in MEASURE.items()}


def study(records: list[dict[str, Any]], results: dict[tuple[Any, ...], dict[str, Any]]
          ) -> list[dict[str, Any]]:
    """Per task, fold and DS: the rank correlation, the chosen and the oracle measure."""
    rows = []
    for rec in records:
        for system in MEASURE:
            if system not in rec:
                continue
            scores, measures, labels, parts = [], [], [], []
            for cand in rec[system]["candidates"]:
                if cand.get("score") is None:
                    continue
                key = (rec["task"], rec["train"], cand["components"], cand["stability"])
                got = candidate_measures(results.get(key, {"error": "not run"}))
                if got is None:
                    continue
                scores.append(float(cand["score"]))
                measures.append(got[system])
                labels.append(f"{cand['stability']} K={cand['components']}")
                parts.append(cand.get("parts"))
            chosen = rec[system]["chosen"] or {}
            key = (rec["task"], rec["train"], chosen.get("components"), chosen.get("stability"))
            chosen_measure = (candidate_measures(results[key]) or {}).get(system) \
                if key in results else None
            rows.append({
                "task": rec["task"], "test": list(rec["test"]), "system": system,
                "candidates": [{"candidate": lab, "score": s, "test": m, "parts": p}
                               for lab, s, m, p in zip(labels, scores, measures, parts,
                                                       strict=True)],
                "spearman": spearman(scores, measures),
                "chosen": f"{chosen.get('stability')} K={chosen.get('components')}",
                "chosen_test": chosen_measure,
                "oracle_test": min(measures) if measures else None,
                "mean_test": float(np.mean(measures)) if measures else None,
            })
    return rows


# the selection score's weights (time, velocity; the path term's is 1), the default's first:
# the score is linear in its terms' means over the left-out demonstrations, which the model
# stores per candidate, so each weighting's choice is computed exactly from the default fit
WEIGHTINGS = {  # (time, velocity, direction) weights on top of the path term
    "path + 0.05 time + 0.2 velocity (default)": (0.05, 0.2, 0.0),
    "path + 0.05 time + 0.15 velocity": (0.05, 0.15, 0.0),
    "path + 0.05 time + 0.1 velocity": (0.05, 0.1, 0.0),
    "path + 0.05 time + 0.05 velocity": (0.05, 0.05, 0.0),
    "path + 0.05 time": (0.05, 0.0, 0.0),
    "path alone": (0.0, 0.0, 0.0),
    # the field's direction error (mean |1 - cos|) instead of its relative velocity error
    "path + 0.05 time + 0.2 direction": (0.05, 0.0, 0.2),
    "path + 0.05 time + 0.5 direction": (0.05, 0.0, 0.5),
    "path + 0.05 time + 1 direction": (0.05, 0.0, 1.0),
    "path + 0.05 time + 0.1 velocity + 0.2 direction": (0.05, 0.1, 0.2),
}


def reweighted(parts: dict[str, float], time_weight: float, velocity_weight: float,
               direction_weight: float = 0.0) -> float:
    """The selection score of a candidate's stored term means under other weights (a model
    that stored no direction term counts it as 0)."""
    return (parts["path"] + velocity_weight * parts["velocity"] + time_weight * parts["time"]
            + direction_weight * parts.get("direction", 0.0) + (1.0 - parts["arrived"]))


def weighting_choices(rows: list[dict[str, Any]], keys: Sequence[str]) -> dict[str, Any]:
    """Per weighting: the mean over rows of the chosen candidate's ``keys`` (test measures),
    and the mean rank correlation of that score with ``keys[0]``."""
    out: dict[str, Any] = {}
    for name, weights in WEIGHTINGS.items():
        picked: dict[str, list[float]] = {key: [] for key in keys}
        rho = []
        for r in rows:
            cands = [c for c in r["candidates"] if c.get("parts")]
            if not cands:
                continue
            scores = [reweighted(c["parts"], *weights) for c in cands]
            best = min(range(len(cands)), key=lambda i: (scores[i], i))
            for key in keys:
                picked[key].append(float(cands[best][key]))
            value = spearman(scores, [c[keys[0]] for c in cands])
            if value is not None:
                rho.append(value)
        out[name] = {**{key: float(np.mean(v)) if v else None for key, v in picked.items()},
                     "spearman": float(np.mean(rho)) if rho else None}
    return out


def weightings_markdown(choices: dict[str, Any], keys: Sequence[str],
                        labels: Sequence[str]) -> str:
    lines = ["| selection score | Spearman (score, test) | "
             + " | ".join(f"chosen: {lab}" for lab in labels) + " |",
             "|---|---|" + "---|" * len(keys)]
    for name, c in choices.items():
        lines.append(f"| {name} | {_fmt(c['spearman'])} | "
                     + " | ".join(_fmt(c[k], ".3f") for k in keys) + " |")
    return "\n".join(lines)


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| task | test demos | DS | candidates | Spearman (score, test) | chosen | "
             "chosen test / floor | best candidate | mean of candidates |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['task']} | {','.join(map(str, r['test']))} | {r['system']} | "
                     f"{len(r['candidates'])} | {_fmt(r['spearman'])} | {r['chosen']} | "
                     f"{_fmt(r['chosen_test'])} | {_fmt(r['oracle_test'])} | "
                     f"{_fmt(r['mean_test'])} |")
    for system in MEASURE:
        mine = [r for r in rows if r["system"] == system]
        rho = [r["spearman"] for r in mine if r["spearman"] is not None]
        chosen = [r["chosen_test"] for r in mine if r["chosen_test"] is not None]
        best = [r["oracle_test"] for r in mine if r["oracle_test"] is not None]
        mean = [r["mean_test"] for r in mine if r["mean_test"] is not None]
        if mine:
            lines.append(f"| **mean** | | {system} | | "
                         f"{_fmt(float(np.mean(rho)) if rho else None)} | | "
                         f"{_fmt(float(np.mean(chosen)) if chosen else None)} | "
                         f"{_fmt(float(np.mean(best)) if best else None)} | "
                         f"{_fmt(float(np.mean(mean)) if mean else None)} |")
    return "\n".join(lines)


def lasa_shape(name: str) -> dict[str, Any]:
    """One LASA shape: the default fit's selection on the training demonstrations, then
    every candidate fitted on them and measured on the test ones (DTWD, RMSE, e_dot)."""
    import lasa
    from threadpoolctl import threadpool_limits

    from dsmp.learn.fit import fit_options, fit_policy
    from dsmp.metrics import direction_error, dtw_distance, velocity_rmse

    with threadpool_limits(limits=1):
        demos = lasa.load_shape(name)
        train = lasa.training_set(name, [demos[i] for i in lasa.TRAIN])
        test = [demos[i] for i in lasa.TEST]
        record = fit_policy(train, fit_options()).position.info.get("selection") or {}
        states = np.concatenate([d.position for d in test])
        reference = np.concatenate([d.velocity for d in test])
        candidates = []
        for cand in record.get("candidates", []):
            if cand.get("score") is None:
                continue
            k, mode = int(cand["components"]), str(cand["stability"])
            ds = fit_policy(train, fit_options(components=k, stability=mode)).position
            predicted = np.asarray(ds.velocity_batch(states), float)
            dtwd = []
            for d in test:
                rollout = ds.integrate(d.position[lasa.DTW_START], d.dt,
                                       len(d.t) - 1 - lasa.DTW_START)
                dtwd.append(dtw_distance(rollout, d.position[lasa.DTW_START:],
                                         band=lasa.DTW_BAND)
                            if np.all(np.isfinite(rollout)) else math.inf)
            candidates.append({"candidate": f"{mode} K={k}", "score": float(cand["score"]),
                               "parts": cand.get("parts"),
                               "test": float(np.mean(dtwd)),
                               "rmse": velocity_rmse(predicted, reference),
                               "e_dot": direction_error(predicted, reference)})
    chosen = record.get("chosen") or {}
    label = f"{chosen.get('stability')} K={chosen.get('components')}"
    mine = next((c for c in candidates if c["candidate"] == label), None)
    tests = [c["test"] for c in candidates]
    return {"task": name, "test": [i + 1 for i in lasa.TEST], "system": "position",
            "candidates": candidates,
            "spearman": spearman([c["score"] for c in candidates], tests),
            "chosen": label, "chosen_test": None if mine is None else mine["test"],
            "chosen_rmse": None if mine is None else mine["rmse"],
            "chosen_e_dot": None if mine is None else mine["e_dot"],
            "oracle_test": min(tests) if tests else None,
            "mean_test": float(np.mean(tests)) if tests else None}


def lasa_markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| shape | candidates | Spearman (score, DTWD) | chosen | chosen DTWD (mm) | "
             "best candidate (mm) | mean of candidates (mm) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['task']} | {len(r['candidates'])} | {_fmt(r['spearman'])} | "
                     f"{r['chosen']} | {_fmt(r['chosen_test'], '.0f')} | "
                     f"{_fmt(r['oracle_test'], '.0f')} | {_fmt(r['mean_test'], '.0f')} |")
    rho = [r["spearman"] for r in rows if r["spearman"] is not None]

    def mean(key: str) -> float | None:
        values = [r[key] for r in rows if r[key] is not None and math.isfinite(r[key])]
        return float(np.mean(values)) if values else None

    lines.append(f"| **mean** | | {_fmt(float(np.mean(rho)) if rho else None)} | | "
                 f"{_fmt(mean('chosen_test'), '.0f')} | {_fmt(mean('oracle_test'), '.0f')} | "
                 f"{_fmt(mean('mean_test'), '.0f')} |")
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA,
                        help="folder of the RoboTasks9 .npy files")
    parser.add_argument("--benchmark", choices=("robottasks", "lasa"), default="robottasks")
    parser.add_argument("--tasks", nargs="+", default=None,
                        help="RoboTasks9 tasks or LASA shapes (default: all)")
    parser.add_argument("--protocol", choices=("split", "cv"), default="split")
    parser.add_argument("--duration", type=float, default=40.0, help="rollout budget (s)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "selection")
    return parser.parse_args(argv)


def _map(fn: Any, items: list[Any], jobs: int) -> list[Any]:
    if jobs == 1:
        return list(map(fn, items))
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(fn, items))


def main_lasa(args: argparse.Namespace, argv: Sequence[str] | None) -> int:
    """``--benchmark lasa``: the study on LASA's shapes (module doc)."""
    import lasa

    lasa._lasa()  # fail early, with the install hint, if the data package is missing
    started = time.perf_counter()
    rows = _map(lasa_shape, list(args.tasks or lasa.SHAPES), args.jobs)
    keys = ("test", "rmse", "e_dot")
    choices = weighting_choices(rows, keys)
    text = lasa_markdown(rows) + "\n\n" + weightings_markdown(
        choices, keys, ("DTWD (mm)", "RMSE (mm/s)", "e_dot"))
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    report = {"benchmark": "model selection against the test measure (LASA, DTWD)",
              "command": shlex.join(["python", "bench/selection.py", *(argv or sys.argv[1:])]),
              "wall_s": time.perf_counter() - started, "rows": rows, "weightings": choices}
    (args.out / "selection_lasa.json").write_text(json.dumps(report, indent=1, default=float))
    (args.out / "selection_lasa.md").write_text(text + "\n")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.benchmark == "lasa":
        return main_lasa(args, argv)
    args.tasks = args.tasks or list(TASKS)
    missing = [t for t in args.tasks if not (args.data / f"{t}.npy").is_file()]
    if missing:
        print(f"error: {args.data}: RoboTasks9 data not found "
              f"({', '.join(t + '.npy' for t in missing)} missing); give the folder with --data",
              file=sys.stderr)
        return 2
    started = time.perf_counter()
    base = [Job(task, str(args.data / f"{task}.npy"), "default", {}, args.duration, ("none",),
                train, test)
            for task in args.tasks for train, test in splits(args.protocol)]
    records = _map(selection_record, base, args.jobs)
    wanted: dict[tuple[Any, ...], Job] = {}
    for rec, job in zip(records, base, strict=True):
        for system in MEASURE:
            for cand in (rec.get(system) or {}).get("candidates", []):
                k, mode = cand["components"], cand["stability"]
                wanted[(job.task, job.train, k, mode)] = Job(
                    job.task, job.data_path, f"{mode}-K{k}",
                    {"components": k, "stability": mode}, args.duration, ("none",),
                    job.train, job.test)
    keys = list(wanted)
    results = dict(zip(keys, _map(run_job, [wanted[k] for k in keys], args.jobs),
                       strict=True))
    rows = study(records, results)
    choices = weighting_choices([r for r in rows if r["system"] == "position"], ("test",))
    text = markdown(rows) + "\n\nPosition DS, other weights of the score:\n\n" + \
        weightings_markdown(choices, ("test",), ("position / floor",))
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    report = {"benchmark": "model selection against the test measure (RoboTasks9)",
              "command": shlex.join(["python", "bench/selection.py", *(argv or sys.argv[1:])]),
              "protocol": args.protocol, "wall_s": time.perf_counter() - started, "rows": rows,
              "weightings": choices}
    (args.out / "selection.json").write_text(json.dumps(report, indent=1, default=float))
    (args.out / "selection.md").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
