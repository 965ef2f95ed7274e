"""Long soak (``make soak``): many random-perturbation rollouts on every arm, nothing may break.

Each rollout starts anywhere in the joint ranges, under a random scenario (pushes, joint
knocks, target shifts and motions, holds, sensor noise).  Counted over all of them: joint-limit
violations, QP failures (each handled by the safe zero-velocity command) and non-finite joint
or task commands.  The promise is zero of each; the script exits non-zero otherwise.
``make test`` runs a 1,000-rollout version on the UR5 (``tests/test_guarantees.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from dsmp.formats.model import read_model
from dsmp.sim.reproduce import random_perturbation_rollout
from dsmp.sweep import default_jobs, run_jobs

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = ("katana", "katana-6m180", "ur5", "panda", "kinova", "hoap3-arm")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rollouts", type=int, default=400, help="per robot")
    parser.add_argument("--duration", type=float, default=3.0, help="s per rollout")
    parser.add_argument("--model", default=str(ROOT / "tests/fixtures/katana_brick_model_v1.h5"))
    parser.add_argument("--output", default=str(ROOT / "bench/soak.json"))
    args = parser.parse_args()
    policy = read_model(args.model)
    jobs = [(policy, robot, seed, args.duration) for robot in ROBOTS
            for seed in range(args.rollouts)]
    start = time.perf_counter()
    results = run_jobs(random_perturbation_rollout, jobs, default_jobs(), None, label="soak")
    elapsed = time.perf_counter() - start
    per_robot = {}
    for robot in ROBOTS:
        mine = [r for r in results if r["robot"] == robot]
        per_robot[robot] = {
            "rollouts": len(mine),
            "joint_limit_violations": sum(r["joint_limit_violations"] for r in mine),
            "qp_failures": sum(r["qp_failures"] for r in mine),
            "non_finite_rollouts": sum(not r["finite"] for r in mine),
        }
    report = {"duration_s_per_rollout": args.duration, "rollouts_per_robot": args.rollouts,
              "wall_time_s": round(elapsed, 1), "robots": per_robot}
    Path(args.output).write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    bad = 0
    print(f"{'robot':<14} {'rollouts':>8} {'violations':>10} {'QP failures':>11} "
          f"{'non-finite':>10}")
    for robot, r in per_robot.items():
        print(f"{robot:<14} {r['rollouts']:>8} {r['joint_limit_violations']:>10} "
              f"{r['qp_failures']:>11} {r['non_finite_rollouts']:>10}")
        bad += r["joint_limit_violations"] + r["qp_failures"] + r["non_finite_rollouts"]
    print(f"{len(results)} rollouts of {args.duration:g} s in {elapsed:.0f} s; wrote {args.output}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
