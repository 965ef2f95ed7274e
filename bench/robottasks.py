"""Imitation benchmark on real demonstrations with orientation (RoboTasks9, Franka Panda).

Data: the six RoboTasks9 tasks of the shared folder (Auddy et al., MIT licence), NumPy
arrays ``[9, 1000, 7]``:
positions in cm in the robot's base frame, then the unit quaternion ``qw, qx, qy, qz``.  The
data are not part of dsmp: this script reads them from ``--data`` (default
``../shared/data/robottasks`` beside the repository) and stops with one line when they are
missing.

Protocol (the data's README): 10 s per demonstration (100 Hz); demonstrations 0-5 train, 6-8
test (``--protocol cv``: three folds, every demonstration tested once, for choosing
defaults on nine starts rather than three).  Each variant of :data:`VARIANTS` is fitted with
``dsmp fit``'s defaults plus its own options (ingest's defaults before: one position frame),
then reproduced from the first sample of each test demonstration towards the model's reference
target (the training demonstrations' mean final pose, what ``dsmp reproduce`` uses by
default), on the ideal end effector (the DS alone, 200 Hz) and on the Panda (``panda``, the arm
the data were recorded on, in its base frame: the IK of Eq. 9-10 in the closed loop, 500 Hz).
Against the test demonstration:

* position DTW: both paths resampled to 1000 points, DTW on position (Euclidean, cm), the sum
  of distances along the warping path;
* orientation tracking: the mean geodesic angle (rad) between the orientations paired by that
  same warping path;
* each also divided by the same measure between the test demonstration and its nearest
  training demonstration (the "floor");
* first reach: the first time within 2 mm and 1 degree of the target (the rollout stops there;
  budget ``--duration`` s); the rollout compared is the one up to that time;
* path-length ratio: rollout path length over the test demonstration's;
* fit time: wall time of :func:`dsmp.learn.fit.fit_policy` (s), single process.

Writes ``--out`` (default ``bench/results/robottasks``): ``robottasks.json`` (every number),
``robottasks.md`` (the tables, also printed) and one figure per task.

    python bench/robottasks.py --data PATH --variants default decoupled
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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from dsmp.metrics import resample

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "robottasks"
TASKS = ("pouring", "openbox", "pan2stove", "wineglass", "bottle2shelf",
         "platestandingtolying")
TRAIN, TEST = range(0, 6), range(6, 9)
DEMO_DURATION = 10.0  # s, the protocol's
POS_TOL, ORI_TOL = 2e-3, math.radians(1.0)

# name: FitOptions keyword arguments on top of dsmp fit's defaults (dsmp.learn.fit.CLI_DEFAULTS)
VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},  # dsmp fit's defaults
    "decoupled": {"orientation_coupling": "none"},  # the paper's independent orientation DS
    "position": {"orientation_coupling": "position"},  # the orientation on the position (r_d(x))
    # the orientation on the position DS's phase s = sqrt(V / V_0) (dsmp.learn.coupling; the
    # default)
    "progress": {"orientation_coupling": "progress"},
    "hybrid": {"orientation_coupling": "hybrid"},  # ... on [x; s]
    # ... on s = log(max(w, w_f) / w_f), w = sqrt(V / V_0): the last per cent spread out
    "progress-log": {"orientation_coupling": "progress", "progress_floor": 0.01},
    "hybrid-log": {"orientation_coupling": "hybrid", "progress_floor": 0.01},
    # ... the tracking error also shrinking with the progress (beta = 1), the time gain lower
    "progress-pace": {"orientation_coupling": "progress", "progress_pace": 1.0,
                      "coupling_gain": 2.0},
    "progress-pace10": {"orientation_coupling": "progress", "progress_pace": 1.0},
    "progress-k20": {"orientation_coupling": "progress", "coupling_gain": 20.0},  # tighter
    "global": {"stability": "global"},  # only the repaired GMR
    "lpv": {"stability": "lpv"},  # only the mixture of stable linear systems
    "diffeo": {"stability": "diffeo"},  # only the straightening diffeomorphism
    # --stability auto choosing among the three constructions (held-out rollouts)
    "auto3": {"auto_modes": ("global", "lpv", "diffeo")},
    "bic": {"selection": "bic", "stability": "global"},  # K by BIC (cannot choose a mode)
    # before this work: BIC, repaired GMR, decoupled, every sample, no background, old rates
    "paper": {"selection": "bic", "stability": "global", "orientation_coupling": "none",
              "samples_per_demo": 0, "background": 0.0, "decay_rate_factor": 3.0,
              "near_fraction": 0.01, "tol": 1e-6},
}
ROBOTS = ("none", "panda")


@njit(cache=True)
def dtw_alignment(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray]:
    """DTW of ``a`` (N, d) and ``b`` (M, d), Euclidean cost: the distance (sum along the
    optimal monotone path) and the path as ``(L, 2)`` index pairs."""
    n, m = a.shape[0], b.shape[0]
    acc = np.full((n, m), np.inf)
    for i in range(n):
        for j in range(m):
            c = 0.0
            for k in range(a.shape[1]):
                c += (a[i, k] - b[j, k]) ** 2
            c = math.sqrt(c)
            if i == 0 and j == 0:
                acc[i, j] = c
                continue
            best = np.inf
            if i > 0 and j > 0:
                best = acc[i - 1, j - 1]
            if i > 0 and acc[i - 1, j] < best:
                best = acc[i - 1, j]
            if j > 0 and acc[i, j - 1] < best:
                best = acc[i, j - 1]
            acc[i, j] = c + best
    path = np.empty((n + m, 2), np.int64)
    i, j, length = n - 1, m - 1, 0
    while True:
        path[length, 0], path[length, 1] = i, j
        length += 1
        if i == 0 and j == 0:
            break
        if i == 0:
            j -= 1
        elif j == 0:
            i -= 1
        else:
            d, up, left = acc[i - 1, j - 1], acc[i - 1, j], acc[i, j - 1]
            if d <= up and d <= left:
                i, j = i - 1, j - 1
            elif up <= left:
                i -= 1
            else:
                j -= 1
    return acc[n - 1, m - 1], path[:length][::-1].copy()


def _resample_quat(q: np.ndarray, n: int = 1000) -> np.ndarray:
    q = q.copy()
    for i in range(1, len(q)):  # sign-continuous before interpolating
        if q[i] @ q[i - 1] < 0:
            q[i] = -q[i]
    out = resample(q, n)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def imitation(p_a: np.ndarray, q_a: np.ndarray, p_b: np.ndarray,
              q_b: np.ndarray) -> tuple[float, float]:
    """Position DTW (cm) and mean orientation tracking angle (rad) of path a against path b."""
    pa, pb = resample(p_a * 100.0, 1000), resample(p_b * 100.0, 1000)
    qa, qb = _resample_quat(q_a), _resample_quat(q_b)
    dist, path = dtw_alignment(pa, pb)
    dots = np.abs(np.einsum("ij,ij->i", qa[path[:, 0]], qb[path[:, 1]]))
    return float(dist), float(np.mean(2.0 * np.arccos(np.clip(dots, 0.0, 1.0))))


def path_length(p: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def load_task(path: Path) -> np.ndarray:
    data = np.load(path)
    if data.ndim != 3 or data.shape[0] < 9 or data.shape[2] != 7:
        raise SystemExit(f"error: {path}: expected an array [9, N, 7], got {data.shape}")
    return data


def raw_demos(data: np.ndarray, which: Sequence[int], name: str) -> list[Any]:
    from dsmp.formats.demo_csv import RawDemonstration

    n = data.shape[1]
    t = np.arange(n) * (DEMO_DURATION / n)
    out = []
    for i in which:
        q = data[i, :, 3:] / np.linalg.norm(data[i, :, 3:], axis=1, keepdims=True)
        out.append(RawDemonstration(source=f"{name}.npy", demo_id=str(i), rows=(0, n - 1), t=t,
                                    position=data[i, :, :3] / 100.0, quaternion=q,
                                    target_position=None, target_quaternion=None,
                                    orientation_columns="quaternion"))
    return out


def make_dataset(raws: list[Any]) -> Any:
    from dsmp.demonstrations import IngestOptions, process_demonstrations
    from dsmp.formats.dataset import Dataset

    demos = process_demonstrations(raws, IngestOptions())
    return Dataset(demos=demos, position_dim=3, has_orientation=True, provenance={})


@dataclass(frozen=True)
class Job:
    task: str
    data_path: str
    variant: str
    options: dict[str, Any]
    duration: float
    robots: tuple[str, ...]
    train: tuple[int, ...] = tuple(TRAIN)
    test: tuple[int, ...] = tuple(TEST)


def splits(protocol: str) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    """``split``: the data's protocol (0-5 train, 6-8 test); ``cv``: three folds, every
    demonstration tested once (for choosing defaults on more than three test starts)."""
    if protocol == "split":
        return [(tuple(TRAIN), tuple(TEST))]
    return [(tuple(i for i in range(9) if i % 3 != f), tuple(i for i in range(9) if i % 3 == f))
            for f in range(3)]


def run_job(job: Job) -> dict[str, Any]:
    """Fit one variant on one task and reproduce every test demonstration on every robot."""
    from threadpoolctl import threadpool_limits

    from dsmp.learn.fit import fit_options, fit_policy
    from dsmp.rotations import quat_conjugate, quat_multiply
    from dsmp.sim import reproduce as rp
    from dsmp.sim.loop import LoopOptions, run

    data = load_task(Path(job.data_path))
    dataset = make_dataset(raw_demos(data, job.train, job.task))
    started = time.perf_counter()
    options = dict(job.options)
    factor = options.pop("decay_rate_factor", None)
    if factor is not None:  # a rate given per demonstration duration
        options["decay_rate"] = factor / DEMO_DURATION
    try:
        with threadpool_limits(limits=1):
            policy = fit_policy(dataset, fit_options(seed=1, **options))
    except Exception as exc:  # a variant failing is a result, not a crash of the benchmark
        return {"task": job.task, "variant": job.variant, "error": str(exc)}
    fit_time = time.perf_counter() - started
    out: dict[str, Any] = {"task": job.task, "variant": job.variant, "fit_time_s": fit_time,
                           "components": {ds.name: int(ds.info.get("n_components",
                                                                   ds.gmr.n_components))
                                          for ds in policy.systems},
                           "stability": {ds.name: ds.stability for ds in policy.systems},
                           "rollouts": []}
    rng = np.random.default_rng(0)
    for robot in job.robots:
        kin, _ = rp.load_kinematics(robot, None)
        dt = 0.005 if robot == "none" else 0.002
        for i in job.test:
            p_demo = data[i, :, :3] / 100.0
            q_demo = data[i, :, 3:] / np.linalg.norm(data[i, :, 3:], axis=1, keepdims=True)
            tp, tq = rp.default_target(policy, job.task)  # the training demos' mean end
            record: dict[str, Any] = {"robot": robot, "demo": i}
            try:
                q0 = rp.check_reachable(kin, p_demo[0], q_demo[0], "the start", rng)
            except Exception as exc:
                record["error"] = str(exc)
                out["rollouts"].append(record)
                continue
            options = LoopOptions(dt=dt, duration=job.duration)
            r = run(policy, kin, q0, tp, tq, options)
            a = r.arrays()
            p_roll, q_roll = a["ee_position"], a["ee_quaternion"]
            dtw, ori = imitation(p_roll, q_roll, p_demo, q_demo)
            floors = [imitation(data[j, :, :3] / 100.0, data[j, :, 3:], p_demo, q_demo)
                      for j in job.train]
            nearest = min(floors, key=lambda f: f[0])
            rel = quat_multiply(quat_conjugate(tq), q_roll[-1])
            record.update({
                "converged": r.converged_time is not None,
                "outcome": r.outcome, "homings": sum(1 for e in r.stalls if e.get("homing")),
                "first_reach_s": r.converged_time,
                "final_position_error_mm": 1000 * float(np.linalg.norm(p_roll[-1] - tp)),
                "final_orientation_error_deg": math.degrees(
                    2 * math.acos(min(1.0, abs(float(rel[0]))))),
                "position_dtw_cm": dtw, "position_dtw_floor_cm": nearest[0],
                "orientation_tracking_rad": ori, "orientation_floor_rad": min(
                    f[1] for f in floors),
                "path_length_ratio": path_length(p_roll) / path_length(p_demo),
                "joint_limit_violations": int(a["violations"].sum()),
            })
            if robot == "none":  # for the figure
                pick = np.unique(np.linspace(0, len(p_roll) - 1, 200).round().astype(int))
                dots = np.clip(np.abs(q_roll[pick] @ q_demo[-1]), 0.0, 1.0)
                record["path"] = p_roll[pick].tolist()
                record["angle_time"] = a["time"][pick].tolist()
                record["angle"] = (2.0 * np.arccos(dots)).tolist()
            record["position_dtw_ratio"] = dtw / nearest[0]
            record["orientation_ratio"] = ori / record["orientation_floor_rad"]
            out["rollouts"].append(record)
    return out


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


def summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per variant, robot and task: means over the test demos (of every fold)."""
    table: dict[str, Any] = {}
    groups: dict[tuple[str, str, str], list[tuple[dict[str, Any], dict[str, Any]]]] = {}
    for res in results:
        if "error" in res:
            table.setdefault(res["variant"], {})["error"] = res["error"]
            continue
        for r in res["rollouts"]:
            if "error" not in r:
                groups.setdefault((res["variant"], r["robot"], res["task"]), []).append((res, r))
    for (variant, robot, task), pairs in groups.items():
        rows = [r for _, r in pairs]
        fits = {id(res): res for res, _ in pairs}.values()
        table.setdefault(variant, {}).setdefault(robot, {})[task] = {
            "position_dtw_ratio": float(np.mean([r["position_dtw_ratio"] for r in rows])),
            "orientation_ratio": float(np.mean([r["orientation_ratio"] for r in rows])),
            "first_reach_s": [r["first_reach_s"] for r in rows],
            "path_length_ratio": float(np.mean([r["path_length_ratio"] for r in rows])),
            "converged": sum(r["converged"] for r in rows),
            "rollouts": len(rows),
            "fit_time_s": float(np.mean([f["fit_time_s"] for f in fits])),
            "components": next(iter(fits))["components"],
        }
    return table


def markdown(table: dict[str, Any]) -> str:
    lines = ["| variant | robot | task | pos DTW / floor | ori track / floor | first reach (s) "
             "| path ratio | converged | fit (s) | K pos/ori |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for variant, by_robot in table.items():
        if "error" in by_robot:
            lines.append(f"| {variant} | - | - | error: {by_robot['error']} |||||||")
            continue
        for robot, by_task in by_robot.items():
            for task, e in by_task.items():
                reach = " / ".join(_fmt(t, ".1f") for t in e["first_reach_s"])
                k = e["components"]
                lines.append(
                    f"| {variant} | {robot} | {task} | {_fmt(e['position_dtw_ratio'])} | "
                    f"{_fmt(e['orientation_ratio'])} | {reach} | "
                    f"{_fmt(e['path_length_ratio'])} | {e['converged']}/{e['rollouts']} | "
                    f"{_fmt(e['fit_time_s'], '.1f')} | {k.get('position', '-')}/"
                    f"{k.get('orientation', '-')} |")
    return "\n".join(lines)


# SE(3) LPV-DS on the same protocol and measures, as the data's README reports it (mean of 3
# seeds, ideal integrator): position DTW / floor, orientation tracking / floor
PEER = {"pouring": (1.03, 3.66), "openbox": (1.25, 2.94), "pan2stove": (1.28, 0.68),
        "wineglass": (1.46, 0.79), "bottle2shelf": (1.02, 0.74),
        "platestandingtolying": (1.39, 1.45)}


def compact(table: dict[str, Any], tasks: Sequence[str]) -> str:
    """One row per variant and robot: position / orientation ratio per task and their mean
    over the tasks, the slowest first reach, rollouts converged and the mean fit time; then
    the peer's row (its published figures, where the data's README gives them)."""
    head = " | ".join(f"{t} pos / ori" for t in tasks)
    lines = [f"| variant | robot | {head} | mean pos / ori | slowest first reach (s) | "
             "converged | fit (s) |",
             "|---|---|" + "---|" * len(tasks) + "---|---|---|---|"]
    for variant, by_robot in table.items():
        for robot, by_task in by_robot.items():
            if robot == "error":
                continue
            cells = [f"{_fmt(by_task[t]['position_dtw_ratio'])} / "
                     f"{_fmt(by_task[t]['orientation_ratio'])}" if t in by_task else "-"
                     for t in tasks]
            have = [t for t in tasks if t in by_task]
            mean = "-"
            if len(have) == len(tasks):
                pos = float(np.mean([by_task[t]["position_dtw_ratio"] for t in have]))
                ori = float(np.mean([by_task[t]["orientation_ratio"] for t in have]))
                mean = f"{_fmt(pos)} / {_fmt(ori)}"
            reach = [r for t in have for r in by_task[t]["first_reach_s"]]
            slowest = "never" if any(r is None for r in reach) else _fmt(max(reach), ".1f")
            done = sum(by_task[t]["converged"] for t in have)
            total = sum(by_task[t]["rollouts"] for t in have)
            fit = np.mean([by_task[t]["fit_time_s"] for t in have])
            lines.append(f"| {variant} | {robot} | {' | '.join(cells)} | {mean} | {slowest} | "
                         f"{done}/{total} | {fit:.1f} |")
    if any(t in PEER for t in tasks):
        cells = [f"{PEER[t][0]:.2f} / {PEER[t][1]:.2f}" if t in PEER else "-" for t in tasks]
        mean = "-"
        if all(t in PEER for t in tasks):
            mean = (f"{np.mean([PEER[t][0] for t in tasks]):.2f} / "
                    f"{np.mean([PEER[t][1] for t in tasks]):.2f}")
        lines.append(f"| peer (SE(3) LPV-DS, the data's README) | none | {' | '.join(cells)} | "
                     f"{mean} | - | - | - |")
    return "\n".join(lines)


def figure(task: str, data: np.ndarray, results: list[dict[str, Any]], variant: str,
           out: Path) -> None:
    """Demos, the variant's reproductions (ideal end effector), orientation against time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = next((r for r in results if r["task"] == task and r["variant"] == variant
                and "error" not in r), None)
    if res is None:
        return
    fig = plt.figure(figsize=(12, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    for i in range(9):
        style = dict(color="0.6", lw=0.8) if i in TRAIN else dict(color="k", lw=1.0, ls="--")
        ax.plot(*(data[i, :, :3].T / 100.0), **style)
    for r in res["rollouts"]:
        if r["robot"] == "none" and "path" in r:
            ax.plot(*np.asarray(r["path"]).T, lw=1.5)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"{task}: training demos (grey), test demos (dashed),\n"
                 f"reproductions from the test starts ({variant}, colour)", fontsize=9)
    ax2 = fig.add_subplot(1, 2, 2)
    for r in res["rollouts"]:
        if r["robot"] == "none" and "angle" in r:
            ax2.plot(r["angle_time"], np.degrees(r["angle"]), lw=1.5,
                     label=f"reproduction from test demo {r['demo']}")
    for i in TEST:
        q = data[i, :, 3:]
        ang = 2 * np.arccos(np.clip(np.abs(q @ q[-1]), 0, 1))
        ax2.plot(np.arange(len(q)) * DEMO_DURATION / len(q), np.degrees(ang), "k--", lw=0.8)
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("angle to the test demo's final orientation (deg)")
    ax2.set_title("orientation against time: reproductions (colour), test demos (dashed)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / f"{task}.png", dpi=80)
    plt.close(fig)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA,
                        help="folder of the RoboTasks9 .npy files")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=list(ROBOTS))
    parser.add_argument("--duration", type=float, default=40.0, help="rollout budget (s)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "robottasks")
    parser.add_argument("--figure-variant", default="default")
    parser.add_argument("--protocol", choices=("split", "cv"), default="split",
                        help="split: the data's (0-5 train, 6-8 test); cv: 3 folds over all 9")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    missing = [t for t in args.tasks if not (args.data / f"{t}.npy").is_file()]
    if missing:
        names = ", ".join(f"{t}.npy" for t in missing)
        print(f"error: {args.data}: RoboTasks9 data not found ({names} missing); give the "
              "folder with --data (make bench-robottasks ROBOTTASKS=PATH)", file=sys.stderr)
        return 2
    jobs = [Job(task, str(args.data / f"{task}.npy"), v, VARIANTS[v], args.duration,
                tuple(args.robots), train, test)
            for task in args.tasks for v in args.variants for train, test in splits(args.protocol)]
    started = time.perf_counter()
    if args.jobs == 1:
        results = list(map(run_job, jobs))
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            results = list(pool.map(run_job, jobs))
    wall = time.perf_counter() - started
    table = summarise(results)
    text = compact(table, args.tasks) + "\n\n" + markdown(table)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    report = {"benchmark": f"RoboTasks9 imitation ({len(args.tasks)} tasks, demos 0-5 train, "
                           "6-8 test)",
              "command": shlex.join(["python", "bench/robottasks.py", *(argv or sys.argv[1:])]),
              "wall_s": wall, "variants": VARIANTS, "summary": table, "results": results}
    (args.out / "robottasks.json").write_text(json.dumps(report, indent=1, default=float))
    (args.out / "robottasks.md").write_text(text + "\n")
    for task in args.tasks:
        figure(task, load_task(args.data / f"{task}.npy"), results, args.figure_variant,
               args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
