"""dsmp benchmarks: every figure is a ratio against a peer measured in the same run.

* GMR, one query and a batch of 10,000, against the ``gmr`` package (K = 4, 8, 16; 2-D, 3-D
  and 4-D states); batch time against its size (1 to 100,000 queries);
* fit time of the sample tasks (``dsmp fit`` numerics), against scikit-learn's
  ``GaussianMixture`` with its default initialisation at the same K; our EM against the
  ``gmr`` package's EM; fit time against the number of samples (1k to 100k: the slope);
* one DS query per stability mode, against plain GMR;
* the control step on ur5, panda and kinova (pose read to joint command, every call of
  ``dsmp.Controller.step`` timed): the compiled one-call step against the step built of parts
  with OSQP, against ``qpsolvers.solve_qp`` per call and against the NumPy loop; a loop
  iteration with the simulation, compiled against step by step;
* ``dsmp reproduce``'s simulated step as a black box (whole processes), compiled loop against
  ``--qp-solver osqp``;
* the fit of each RoboTasks9 task with ``dsmp fit``'s defaults (when the data are there);
* the cold start: ``dsmp reproduce`` with an empty kernel cache, after ``dsmp compile``, warm;
* coupled against sequential position/orientation control (simulated time to the target);
* sweeps: rollouts per second of 5 s reproductions on 1 and 2 processes.

Writes a JSON file and prints a Markdown table.  Times are medians of repeated runs on this
machine; only the ratios travel between machines.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
import timeit
from pathlib import Path

import gmr
import numpy as np
from sklearn.mixture import GaussianMixture

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from conftest import TASKS, random_mixture  # noqa: E402

import dsmp  # noqa: E402
from dsmp.cli import main as dsmp_main  # noqa: E402
from dsmp.formats.dataset import read_dataset  # noqa: E402
from dsmp.learn.fit import FitOptions, fit_policy  # noqa: E402
from dsmp.learn.gmr import GaussianMixtureRegression  # noqa: E402


def per_call(fn, min_time: float = 0.2, repeat: int = 7) -> float:
    """Median seconds per call of ``fn`` over ``repeat`` timing runs."""
    timer = timeit.Timer(fn)
    number, _ = timer.autorange()
    number = max(1, int(number * min_time / 0.2))
    return statistics.median(t / number for t in timer.repeat(repeat=repeat, number=number))


def bench_gmr_scaling() -> dict:
    """Time of a GMR batch against its size (K = 8, 3-D state), 1 to 100,000 queries."""
    rng = np.random.default_rng(1)
    priors, means, covs = random_mixture(rng, 8, 6)
    ours = GaussianMixtureRegression(priors, means, covs, in_dim=3)
    rows = []
    for n in (1, 10, 100, 1_000, 10_000, 100_000):
        x = rng.normal(size=(n, 3))
        rows.append({"queries": n, "s": per_call(lambda x=x: ours.predict_batch(x),
                                                 min_time=0.1, repeat=5)})
    big = [r for r in rows if r["queries"] >= 1_000]
    slope = float(np.polyfit(np.log([r["queries"] for r in big]),
                             np.log([r["s"] for r in big]), 1)[0])
    print(f"  GMR batch scaling slope (1k-100k) {slope:.2f}", file=sys.stderr)
    return {"rows": rows, "slope_1k_100k": slope}


def bench_gmr(quick: bool) -> list[dict]:
    rows = []
    rng = np.random.default_rng(0)
    for d in (2, 3, 4):
        for k in (4, 8, 16):
            priors, means, covs = random_mixture(rng, k, 2 * d)
            ours = GaussianMixtureRegression(priors, means, covs, in_dim=d)
            peer = gmr.GMM(n_components=k, priors=priors, means=means, covariances=covs)
            idx = np.arange(d)
            x = rng.normal(size=d)
            xs = rng.normal(size=(10_000, d))
            one_x = x[None, :]
            np.testing.assert_allclose(ours.predict(x), peer.predict(idx, one_x)[0], atol=1e-9)
            single_ours = per_call(lambda x=x, ours=ours: ours.predict(x))
            single_peer = per_call(lambda p=peer, i=idx, q=one_x: p.predict(i, q))
            cov_ours = per_call(lambda x=x, ours=ours: ours.predict_with_covariance(x))
            cov_peer = per_call(lambda p=peer, i=idx, x=x: p.condition(i, x).to_mvn())
            if quick:
                xs = xs[:1000]
            batch_ours = per_call(lambda o=ours, xs=xs: o.predict_batch(xs), repeat=3)
            batch_peer = per_call(lambda p=peer, i=idx, xs=xs: p.predict(i, xs), repeat=3)
            rows.append({
                "state_dim": d, "K": k,
                "single_us": single_ours * 1e6, "single_gmr_us": single_peer * 1e6,
                "single_speedup": single_peer / single_ours,
                "single_cov_us": cov_ours * 1e6, "single_cov_gmr_us": cov_peer * 1e6,
                "single_cov_speedup": cov_peer / cov_ours,
                "batch_n": len(xs), "batch_ms": batch_ours * 1e3,
                "batch_gmr_ms": batch_peer * 1e3, "batch_speedup": batch_peer / batch_ours,
            })
            print(f"  GMR d={d} K={k:2d}: single {single_ours * 1e6:6.1f} us "
                  f"({single_peer / single_ours:5.1f}x gmr), batch {batch_ours * 1e3:6.2f} ms "
                  f"({batch_peer / batch_ours:4.1f}x gmr)", file=sys.stderr)
    return rows


def bench_fit(workdir: Path, quick: bool) -> list[dict]:
    rows = []
    for task, (csvs, ingest_opts, fit_opts) in TASKS.items():
        dataset_path = workdir / f"{task}.h5"
        try:
            dsmp_main(["ingest", *map(str, csvs), *ingest_opts, "--force", "-o",
                       str(dataset_path)])
        except SystemExit as exc:
            if exc.code:
                raise
        dataset = read_dataset(dataset_path)
        orientation = fit_opts[1]
        data = dataset.stacked("position", "velocity")
        for components in (None, 8):
            options = FitOptions(components=components, orientation=orientation, seed=1)
            times = []
            for _ in range(1 if quick else 3):
                start = time.perf_counter()
                policy = fit_policy(dataset, options)
                times.append(time.perf_counter() - start)
            fit_s = statistics.median(times)
            k = policy.position.gmr.n_components
            row = {"task": task, "components": "auto (BIC 1-10)" if components is None else k,
                   "samples": dataset.n_samples, "fit_s": fit_s}
            if components is not None:  # the peer: sklearn's default k-means init, same K
                peer_times = []
                for _ in range(1 if quick else 3):
                    start = time.perf_counter()
                    GaussianMixture(k, covariance_type="full", random_state=1,
                                    reg_covar=1e-6).fit(data)
                    peer_times.append(time.perf_counter() - start)
                peer = statistics.median(peer_times)
                # ours fits two DS (position and orientation); compare per DS
                row.update({"sklearn_default_s_per_ds": peer, "ratio_vs_sklearn_per_ds":
                            (fit_s / len(policy.systems)) / peer})
            rows.append(row)
            print(f"  fit {task} K={row['components']}: {fit_s:.3f} s", file=sys.stderr)
    return rows


def bench_fit_peers(workdir: Path, quick: bool) -> dict:
    """Our EM against the ``gmr`` package's EM on the KATANA position data (K = 8), and how
    our fit time grows with the number of samples (1k to 100k, synthetic 6-D mixture)."""
    import warnings

    from sklearn.exceptions import ConvergenceWarning

    from dsmp.learn.gmm import fit_gmm

    warnings.filterwarnings("ignore", category=ConvergenceWarning)  # tol = 0: fixed iterations
    dataset = read_dataset(workdir / "katana_brick.h5")
    data = dataset.stacked("position", "velocity")
    repeats = 1 if quick else 3
    ours, peer = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        fit_gmm(data, 8, init="kmeans++", seed=1)
        ours.append(time.perf_counter() - start)
        start = time.perf_counter()
        gmr.GMM(n_components=8, random_state=1).from_samples(data, n_iter=100)
        peer.append(time.perf_counter() - start)
    versus = {"samples": len(data), "K": 8, "ours_s": statistics.median(ours),
              "gmr_em_s": statistics.median(peer)}
    versus["ratio"] = versus["gmr_em_s"] / versus["ours_s"]
    rng = np.random.default_rng(0)
    priors, means, covs = random_mixture(rng, 8, 6)
    scaling = []
    for n in (1_000, 3_000, 10_000, 30_000, 100_000):
        labels = rng.choice(8, size=n, p=priors)
        x = np.array([rng.multivariate_normal(means[k], covs[k]) for k in range(8)
                      for _ in range(int((labels == k).sum()))])
        start = time.perf_counter()
        result = fit_gmm(x, 8, init="kmeans++", seed=1, max_iter=100, tol=0.0)
        wall = time.perf_counter() - start
        scaling.append({"samples": n, "fit_s": wall, "iterations": int(result.n_iter)})
    n = np.log([r["samples"] for r in scaling])
    t = np.log([r["fit_s"] for r in scaling])
    slope = float(np.polyfit(n, t, 1)[0])
    print(f"  fit vs gmr EM: ours {versus['ours_s']:.2f} s, gmr {versus['gmr_em_s']:.2f} s; "
          f"scaling slope {slope:.2f}", file=sys.stderr)
    return {"versus_gmr": versus, "scaling": scaling, "scaling_slope": slope}


def bench_stable_query(workdir: Path) -> list[dict]:
    """One velocity query of the repaired field against plain GMR, same mixture (Eq. 7)."""
    rows = []
    dataset = read_dataset(workdir / "katana_brick.h5")
    for mode, lyapunov in (("none", "quadratic"), ("local", "quadratic"),
                           ("global", "quadratic"), ("global", "wsaqf")):
        policy = fit_policy(dataset, FitOptions(components=8, stability=mode, lyapunov=lyapunov,
                                                seed=1))
        ds = policy.position
        x = dataset.demos[0].position[len(dataset.demos[0].t) // 3]
        rows.append({"stability": mode, "lyapunov": lyapunov if mode == "global" else "-",
                     "query_us": per_call(lambda ds=ds, x=x: ds.velocity_and_covariance(x)) * 1e6})
    base = rows[0]["query_us"]
    for row in rows:
        row["ratio_vs_plain_gmr"] = row["query_us"] / base
        print(f"  velocity+covariance, stability {row['stability']} {row['lyapunov']}: "
              f"{row['query_us']:.1f} us", file=sys.stderr)
    return rows


def _timed_steps(controller, q0: np.ndarray, steps: int = 500, repeats: int = 5) -> np.ndarray:
    """Seconds of each ``controller.step(q)`` call (pose read to joint command) along
    ``repeats`` rollouts of ``steps`` steps from ``q0`` (the joints integrated in between)."""
    times = []
    for _ in range(repeats):
        q = q0.copy()
        controller.policy.reset()
        for _ in range(steps):
            start = time.perf_counter()
            v = controller.step(q)
            times.append(time.perf_counter() - start)
            q = controller.integrate(q, v)
    return np.asarray(times)


def _timed_twists(policy, p: np.ndarray, quat: np.ndarray, calls: int = 2000) -> np.ndarray:
    """Seconds of each ``policy.twist(p, quat)`` call, after 50 warm-up calls."""
    for _ in range(50):
        policy.twist(p, quat)
    times = []
    for _ in range(calls):
        started = time.perf_counter()
        policy.twist(p, quat)
        times.append(time.perf_counter() - started)
    return np.asarray(times)


def describe(policy) -> str:
    """``position diffeo K = 3, M = 101; ...``: each DS's construction and size."""
    parts = []
    for ds in policy.systems:
        size = f"K = {ds.gmr.n_components}"
        if ds.field is not None and getattr(ds.field, "diffeo", None) is not None:
            size += f", M = {ds.field.diffeo.n_kernels}"
        parts.append(f"{ds.name} {ds.stability} {size}")
    return "; ".join(parts)


def bench_control_step(workdir: Path) -> list[dict]:
    """Pose read to joint command (``dsmp.Controller.step``: kinematics, Jacobian, both DS with
    their covariances, the QP data, the QP, the safe-command check), every call timed, on
    three arms: the compiled one-call step (active-set QP) against the same step assembled
    from its parts with a persistent OSQP, against ``qpsolvers.solve_qp`` per call and against
    the NumPy reference loop; and a loop iteration with the simulation (recording, stall
    monitor): the compiled loop against the step-by-step one with OSQP."""
    from dsmp.api import Controller, Policy
    from dsmp.formats.model import write_model
    from dsmp.robots import load_robot, random_configuration
    from dsmp.sim import reproduce as rp
    from dsmp.sim.kinematics import ArmKinematics
    from dsmp.sim.loop import LoopOptions, run

    dataset = read_dataset(workdir / "katana_brick.h5")
    policy = fit_policy(dataset, FitOptions(components=8, stability="global", seed=1))
    write_model(workdir / "katana_global.h5", policy)
    default = dsmp.fit(workdir / "katana_brick.h5", seed=1).policy  # `dsmp fit`'s defaults
    row_model = describe(default)
    rows = []
    for robot in ("ur5", "panda", "kinova"):
        kin = ArmKinematics(load_robot(robot))
        q0 = random_configuration(kin.robot, np.random.default_rng(1), 0.2)
        p, quat, _ = kin.pose_and_jacobian(q0)
        tp, tq = rp.target_for_start(p, quat, *rp.relative_start(policy))
        row: dict = {"robot": robot, "nv": kin.nv}
        for label, solver in (("compiled", "active-set"), ("osqp", "osqp"),
                              ("qpsolvers_osqp", "qpsolvers:osqp")):
            controller = Controller(Policy(policy, tp, tq), robot=robot, qp_solver=solver)
            _timed_steps(controller, q0, 50, 1)  # warm-up: imports, compilation, caches
            times = _timed_steps(controller, q0)
            row[f"{label}_p50_us"] = float(np.median(times) * 1e6)
            row[f"{label}_p99_us"] = float(np.percentile(times, 99) * 1e6)
        loops = (("loop_compiled", LoopOptions(duration=1.0, position_tolerance=0.0)),
                 ("loop_osqp", LoopOptions(duration=1.0, position_tolerance=0.0,
                                           qp_solver="osqp")),
                 ("loop_numpy", LoopOptions(duration=1.0, position_tolerance=0.0,
                                            qp_solver="osqp", compiled=False)))
        for label, options in loops:
            run(policy, kin, q0, tp, tq, options)  # warm-up
            per_step, control = [], []
            for _ in range(5):  # the median of 5 rollouts of 500 steps
                rollout = run(policy, kin, q0, tp, tq, options)
                per_step.append(rollout.wall_time / len(rollout.time))
                control += rollout.step_time
            row[f"{label}_step_us"] = float(np.median(per_step) * 1e6)
            if label == "loop_numpy":  # pose to command in the NumPy loop, every step
                row["numpy_p50_us"] = float(np.median(control) * 1e6)
        twist_policy = Policy(policy, tp, tq)  # the DS alone, as a custom loop calls it
        twist_times = _timed_twists(twist_policy, p, quat)
        row["twist_p50_us"] = float(np.median(twist_times) * 1e6)
        # the same two calls on the model `dsmp fit`'s defaults give this task (its
        # construction and size are the selection's: the diffeomorphism's kernels cost per call)
        default_policy = Policy(default, tp, tq)
        controller = Controller(default_policy, robot=robot)
        _timed_steps(controller, q0, 50, 1)
        row["default_step_p50_us"] = float(np.median(_timed_steps(controller, q0)) * 1e6)
        row["default_twist_p50_us"] = float(np.median(_timed_twists(default_policy, p, quat))
                                            * 1e6)
        row["qpsolvers_ratio"] = row["qpsolvers_osqp_p50_us"] / row["compiled_p50_us"]
        row["osqp_ratio"] = row["osqp_p50_us"] / row["compiled_p50_us"]
        row["numpy_ratio"] = row["numpy_p50_us"] / row["compiled_p50_us"]
        row["loop_ratio"] = row["loop_osqp_step_us"] / row["loop_compiled_step_us"]
        row["default_model"] = row_model
        rows.append(row)
        print(f"  control step {robot}: Policy.twist {row['twist_p50_us']:.1f} us, "
              f"compiled {row['compiled_p50_us']:.1f} us "
              f"(p99 {row['compiled_p99_us']:.0f}), parts + OSQP {row['osqp_p50_us']:.0f} us, "
              f"qpsolvers {row['qpsolvers_osqp_p50_us']:.0f} us, NumPy {row['numpy_p50_us']:.0f}"
              f" us; loop step {row['loop_compiled_step_us']:.1f} us against "
              f"{row['loop_osqp_step_us']:.0f} us", file=sys.stderr)
    return rows


def bench_black_box_step() -> dict:
    """Whole-process cost of a simulated step of ``dsmp reproduce`` on the UR5 (KATANA model):
    a run that settles for 20 s after its arrival minus one that stops at the arrival, divided
    by the steps between (start-up, fitting the target, the writing of the file cancel); the
    default (compiled loop) against ``--qp-solver osqp`` (step by step), in the same run."""
    import os
    import subprocess
    import tempfile

    model = ROOT / "out" / "katana_brick" / "model.h5"
    base = [sys.executable, "-m", "dsmp", "reproduce", str(model), "--robot", "ur5",
            "--duration", "40"]
    row: dict = {"robot": "ur5", "settle_s": 20.0}
    with tempfile.TemporaryDirectory() as tmp:
        for label, extra in (("compiled", []), ("osqp", ["--qp-solver", "osqp"])):
            walls, steps = {}, {}
            for settle in (0.0, 20.0):
                out = str(Path(tmp) / f"{label}{settle}.h5")
                argv = [*base, *extra, "--settle", str(settle), "-o", out, "--force"]
                best = math.inf
                for _ in range(3):  # the fastest of 3: the least disturbed by neighbours
                    start = time.perf_counter()
                    subprocess.run(argv, check=True, capture_output=True, env=os.environ)
                    best = min(best, time.perf_counter() - start)
                walls[settle] = best
                from dsmp.formats.rollout import read_rollout

                steps[settle] = len(read_rollout(out)[0]["time"])
            row[f"{label}_step_us"] = (walls[20.0] - walls[0.0]) / (steps[20.0] - steps[0.0]) * 1e6
            row[f"{label}_steps"] = steps[20.0] - steps[0.0]
    row["ratio"] = row["osqp_step_us"] / row["compiled_step_us"]
    print(f"  black-box step (dsmp reproduce, ur5): {row['compiled_step_us']:.1f} us, "
          f"--qp-solver osqp {row['osqp_step_us']:.0f} us", file=sys.stderr)
    return row


def bench_robottasks_fit(data: Path) -> list[dict]:
    """``dsmp fit``'s defaults on each RoboTasks9 task (demonstrations 0-5, as
    ``make bench-robottasks``): the median wall time of 3 fits in this process (after one to
    warm up), and of 3 whole ``dsmp fit`` commands on the task's dataset file (a new
    process each: start-up, imports, loading the compiled kernels, reading and writing the
    files); empty without the data."""
    import subprocess
    import tempfile

    if not data.is_dir():
        print(f"  RoboTasks9 fit: no data folder {data}; skipped", file=sys.stderr)
        return []
    sys.path.insert(0, str(ROOT / "bench"))
    import robottasks

    from dsmp.formats.dataset import write_dataset
    from dsmp.learn.fit import fit_options

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for task in robottasks.TASKS:
            path = data / f"{task}.npy"
            if not path.exists():
                continue
            dataset = robottasks.make_dataset(robottasks.raw_demos(robottasks.load_task(path),
                                                                   robottasks.TRAIN, task))
            times = []
            for _ in range(4):
                start = time.perf_counter()
                policy = fit_policy(dataset, fit_options(seed=1))
                times.append(time.perf_counter() - start)
            file = Path(tmp) / f"{task}.h5"
            write_dataset(file, dataset, 1, 0.05)
            command = []
            for _ in range(3):
                start = time.perf_counter()
                subprocess.run([sys.executable, "-m", "dsmp", "fit", str(file), "--seed", "1",
                                "--force", "-o", str(Path(tmp) / "model.h5")], check=True,
                               capture_output=True)
                command.append(time.perf_counter() - start)
            rows.append({"task": task, "samples": dataset.n_samples,
                         "fit_s": statistics.median(times[1:]),
                         "command_s": statistics.median(command),
                         "position_K": policy.position.gmr.n_components,
                         "orientation_K": policy.orientation.gmr.n_components})
            print(f"  fit {task}: {rows[-1]['fit_s']:.2f} s in process, the whole command "
                  f"{rows[-1]['command_s']:.2f} s", file=sys.stderr)
    return rows


def bench_coupling() -> list[dict]:
    """Simulated time to reach 2 mm / 1 deg: coupled DS (the paper) against sequential."""
    from dsmp.formats.model import read_model
    from dsmp.sim import reproduce as rp
    from dsmp.sim.loop import LoopOptions, run, summary

    rows = []
    for task, robot in (("katana_brick", "katana"), ("hoap3_grasp", "hoap3-arm")):
        model = ROOT / "out" / task / "model.h5"
        if not model.exists():  # made by make demo; bench depends on it
            continue
        policy = read_model(model)
        for name in ("none", robot):
            kin, _ = rp.load_kinematics(name, None)
            tp, tq = rp.default_target(policy, str(model))
            sp, sq = rp.to_world(tp, tq, *rp.relative_start(policy))
            q0 = rp.check_reachable(kin, sp, sq, "start", np.random.default_rng(0))
            row = {"task": task, "robot": name}
            for coupling in ("coupled", "sequential"):
                options = LoopOptions(duration=20.0, coupling=coupling)
                result = summary(run(policy, kin, q0, tp, tq, options), options)
                row[coupling] = result["converged_time_s"]
            rows.append(row)
            print(f"  coupling {task} on {name}: coupled {row['coupled']} s, sequential "
                  f"{row['sequential']} s", file=sys.stderr)
    return rows


def bench_sweep() -> list[dict]:
    """Rollouts per second: 5 s reproductions at 500 Hz on the UR5, on 1 and 2 processes."""
    from dsmp.formats.model import read_model
    from dsmp.robots import load_robot, random_configuration
    from dsmp.sim import reproduce as rp
    from dsmp.sim.kinematics import ArmKinematics
    from dsmp.sim.loop import LoopOptions
    from dsmp.sweep import run_jobs

    policy = read_model(ROOT / "out" / "katana_brick" / "model.h5")
    kin = ArmKinematics(load_robot("ur5"))
    rng = np.random.default_rng(4)
    jobs = []
    for _ in range(8):
        q0 = random_configuration(kin.robot, rng, 0.2)
        p, quat, _ = kin.pose_and_jacobian(q0)
        target = rp.target_for_start(p, quat, *rp.relative_start(policy))
        # the full 5 s: tolerances no rollout reaches, so none stops early
        options = LoopOptions(duration=5.0, position_tolerance=0.0, orientation_tolerance=0.0)
        jobs.append(rp.RolloutJob(policy, "ur5", None, q0, target, options, None))
    run_jobs(rp.run_rollout_job, jobs[:1], 1, progress=False)  # warm-up: compilation, caches
    rows = []
    for workers in (1, 2):
        start = time.perf_counter()
        run_jobs(rp.run_rollout_job, jobs, workers, progress=False)
        wall = time.perf_counter() - start
        rows.append({"jobs": workers, "rollouts": len(jobs), "rollout_s": 5.0, "wall_s": wall,
                     "rollouts_per_s": len(jobs) / wall})
    rows[1]["speedup"] = rows[1]["rollouts_per_s"] / rows[0]["rollouts_per_s"]
    print(f"  sweep: {rows[0]['rollouts_per_s']:.2f} rollouts/s on 1 process, "
          f"{rows[1]['rollouts_per_s']:.2f} on 2", file=sys.stderr)
    return rows


def bench_cold_start() -> dict:
    """Whole-process seconds of one short ``dsmp reproduce`` on the KATANA: with an empty
    numba cache (cold), the first run after ``dsmp compile`` into a fresh cache, and the next
    (warm); each cache is its own folder (``NUMBA_CACHE_DIR``), so nothing is shared."""
    import os
    import subprocess
    import tempfile

    dsmp = [sys.executable, "-m", "dsmp"]
    model = ROOT / "out" / "katana_brick" / "model.h5"

    def timed(argv: list[str], cache: str, out: str) -> float:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        start = time.perf_counter()
        subprocess.run([*dsmp, *argv, *(["-o", out, "--force"] if out else [])], env=env,
                       check=True, capture_output=True)
        return time.perf_counter() - start

    reproduce = ["reproduce", str(model), "--robot", "katana", "--duration", "2"]
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "r.h5")
        cold = timed(reproduce, str(Path(tmp) / "cold"), out)
        compile_s = timed(["compile"], str(Path(tmp) / "compiled"), "")
        first = timed(reproduce, str(Path(tmp) / "compiled"), out)
        warm = timed(reproduce, str(Path(tmp) / "compiled"), out)
    row = {"cold_s": cold, "compile_s": compile_s, "first_after_compile_s": first,
           "warm_s": warm, "first_minus_warm_s": first - warm, "cold_minus_warm_s": cold - warm}
    print(f"  cold start: cold {cold:.1f} s, after dsmp compile ({compile_s:.1f} s) "
          f"{first:.1f} s, warm {warm:.1f} s", file=sys.stderr)
    return row


def markdown(results: dict) -> str:
    lines = ["| GMR state dim | K | one query (us) | vs `gmr` | with covariance (us) | vs `gmr` "
             "| batch 10k (ms) | vs `gmr` |", "|---|---|---|---|---|---|---|---|"]
    for r in results["gmr"]:
        lines.append(
            f"| {r['state_dim']} | {r['K']} | {r['single_us']:.1f} | {r['single_speedup']:.0f}x "
            f"| {r['single_cov_us']:.1f} | {r['single_cov_speedup']:.0f}x | {r['batch_ms']:.2f} "
            f"| {r['batch_speedup']:.1f}x |")
    gs = results.get("gmr_scaling")
    if gs:
        lines += ["", "| GMR batch, K = 8, 3-D | " + " | ".join(f"{r['queries']:,}"
                                                         for r in gs["rows"])
                  + " | log-log slope (1k-100k) |", "|---|" + "---|" * (len(gs["rows"]) + 1),
                  "| time (ms) | " + " | ".join(f"{r['s'] * 1e3:.3g}" for r in gs["rows"])
                  + f" | {gs['slope_1k_100k']:.2f} |"]
    lines += ["", "| fit | K | samples | time (s, both DS) | per DS vs sklearn default init |",
              "|---|---|---|---|---|"]
    for r in results["fit"]:
        ratio = f"{r['ratio_vs_sklearn_per_ds']:.2f}x the time" if "ratio_vs_sklearn_per_ds" in r \
            else "–"
        lines.append(f"| {r['task']} | {r['components']} | {r['samples']} | {r['fit_s']:.2f} | "
                     f"{ratio} |")
    fp = results.get("fit_peers")
    if fp:
        v = fp["versus_gmr"]
        lines += ["", "| fit, K = 8 | samples | ours (s) | `gmr` EM (s) | ratio |",
                  "|---|---|---|---|---|",
                  f"| katana_brick position | {v['samples']} | {v['ours_s']:.2f} | "
                  f"{v['gmr_em_s']:.2f} | {v['ratio']:.1f}x faster |",
                  "", "| fit scaling, K = 8, 6-D, 100 EM iterations | " + " | ".join(
                      f"{r['samples']:,}" for r in fp["scaling"]) + " | log-log slope |",
                  "|---|" + "---|" * (len(fp["scaling"]) + 1),
                  "| time (s) | " + " | ".join(f"{r['fit_s']:.2f}" for r in fp["scaling"])
                  + f" | {fp['scaling_slope']:.2f} |"]
    lines += ["", "| one DS query (velocity + covariance), katana, K = 8 | us | vs plain GMR |",
              "|---|---|---|"]
    for r in results.get("stable_query", []):
        lines.append(f"| stability {r['stability']}, Lyapunov {r['lyapunov']} | "
                     f"{r['query_us']:.1f} | {r['ratio_vs_plain_gmr']:.2f}x |")
    lines += ["", "| pose to command, `Controller.step` (global, K = 8) | nv | `Policy.twist` "
              "p50 (us) | compiled p50 / p99 (us) "
              "| parts + OSQP (us) | ratio | `qpsolvers` per call (us) | ratio | NumPy (us) "
              "| ratio | loop step, compiled (us) | step by step, OSQP (us) | ratio "
              "| default fit: `Policy.twist` / `Controller.step` p50 (us) |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results.get("control_step", []):
        lines.append(
            f"| {r['robot']} | {r['nv']} | {r['twist_p50_us']:.1f} | {r['compiled_p50_us']:.1f} / "
            f"{r['compiled_p99_us']:.0f} | {r['osqp_p50_us']:.0f} | {r['osqp_ratio']:.1f}x | "
            f"{r['qpsolvers_osqp_p50_us']:.0f} | {r['qpsolvers_ratio']:.0f}x | "
            f"{r['numpy_p50_us']:.0f} | {r['numpy_ratio']:.0f}x | "
            f"{r['loop_compiled_step_us']:.1f} | {r['loop_osqp_step_us']:.0f} | "
            f"{r['loop_ratio']:.1f}x | {r['default_twist_p50_us']:.1f} / "
            f"{r['default_step_p50_us']:.1f} |")
    bb = results.get("black_box_step")
    if bb:
        lines += ["", "| `dsmp reproduce` on the UR5, per simulated step (whole process) "
                  "| default (compiled loop) | `--qp-solver osqp` (step by step) | ratio |",
                  "|---|---|---|---|",
                  f"| us | {bb['compiled_step_us']:.1f} | {bb['osqp_step_us']:.0f} | "
                  f"{bb['ratio']:.1f}x |"]
    rf = results.get("robottasks_fit")
    if rf:
        lines += ["", "| RoboTasks9 fit, `dsmp fit` defaults | " + " | ".join(
            r["task"] for r in rf) + " |", "|---|" + "---|" * len(rf),
            "| fit in process (s) | " + " | ".join(f"{r['fit_s']:.2f}" for r in rf) + " |",
            "| whole `dsmp fit` command (s) | " + " | ".join(
                f"{r['command_s']:.2f}" if "command_s" in r else "-" for r in rf) + " |"]
    lines += ["", "| time to reach 2 mm / 1 deg (simulated s) | robot | coupled | sequential |",
              "|---|---|---|---|"]
    for r in results.get("coupling", []):
        def fmt(v: float | None) -> str:
            return "not within 20 s" if v is None else f"{v:.2f}"
        lines.append(f"| {r['task']} | {r['robot']} | {fmt(r['coupled'])} | "
                     f"{fmt(r['sequential'])} |")
    lines += ["", "| sweep (ur5, 5 s at 500 Hz per rollout) | rollouts | wall (s) | rollouts/s "
              "| speed-up |", "|---|---|---|---|---|"]
    for r in results.get("sweep", []):
        speedup = f"{r['speedup']:.2f}x" if "speedup" in r else "1x"
        lines.append(f"| {r['jobs']} process{'es' if r['jobs'] > 1 else ''} | {r['rollouts']} | "
                     f"{r['wall_s']:.1f} | {r['rollouts_per_s']:.2f} | {speedup} |")
    cs = results.get("cold_start")
    if cs:
        lines += ["", "| one `reproduce` (katana, 2 s), whole process | cold cache | after "
                  "`dsmp compile` | warm | first after compile - warm |", "|---|---|---|---|---|",
                  f"| seconds | {cs['cold_s']:.1f} | {cs['first_after_compile_s']:.1f} "
                  f"(compile {cs['compile_s']:.1f}) | {cs['warm_s']:.1f} | "
                  f"{cs['first_minus_warm_s']:.1f} |"]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default=str(ROOT / "bench" / "results.json"))
    parser.add_argument("--quick", action="store_true", help="fewer repeats, smaller batches")
    parser.add_argument("--robottasks", type=Path, default=ROOT.parent / "shared" / "data" /
                        "robottasks", help="RoboTasks9 folder (the fit benchmark)")
    args = parser.parse_args()
    workdir = ROOT / "bench" / "results"
    workdir.mkdir(parents=True, exist_ok=True)
    print("benchmarking GMR ...", file=sys.stderr)
    gmr_rows = bench_gmr(args.quick)
    gmr_scaling = bench_gmr_scaling()
    print("benchmarking fit ...", file=sys.stderr)
    fit_rows = bench_fit(workdir, args.quick)
    print("benchmarking fit against gmr and its scaling ...", file=sys.stderr)
    fit_peer = bench_fit_peers(workdir, args.quick)
    print("benchmarking the repaired field ...", file=sys.stderr)
    stable_rows = bench_stable_query(workdir)
    print("benchmarking the control step ...", file=sys.stderr)
    control_rows = bench_control_step(workdir)
    print("benchmarking coupled against sequential ...", file=sys.stderr)
    coupling_rows = bench_coupling()
    print("benchmarking sweeps ...", file=sys.stderr)
    sweep_rows = bench_sweep()
    print("benchmarking dsmp reproduce's step as a black box ...", file=sys.stderr)
    black_box = bench_black_box_step()
    print("benchmarking the RoboTasks9 fit ...", file=sys.stderr)
    robottasks_fit = bench_robottasks_fit(args.robottasks)
    print("benchmarking the cold start ...", file=sys.stderr)
    cold_start = bench_cold_start()
    results = {
        "machine": {"python": platform.python_version(), "processor": platform.machine(),
                    "numpy": np.__version__, "gmr": getattr(gmr, "__version__", "?")},
        "command": "make bench",
        "gmr": gmr_rows,
        "gmr_scaling": gmr_scaling,
        "fit": fit_rows,
        "fit_peers": fit_peer,
        "stable_query": stable_rows,
        "control_step": control_rows,
        "coupling": coupling_rows,
        "sweep": sweep_rows,
        "black_box_step": black_box,
        "robottasks_fit": robottasks_fit,
        "cold_start": cold_start,
    }
    out = Path(args.output)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    tmp.replace(out)
    print(markdown(results))


if __name__ == "__main__":
    main()
