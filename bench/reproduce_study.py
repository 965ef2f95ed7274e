"""Reproduction study: seeded starts in the 2x region x robots x perturbation types.

For each robot, 20 (``--starts``) seeded starts in the region twice the demonstrations' extent
(:func:`dsmp.sim.reproduce.region_start_configurations`), each reproduced without perturbation
and with one event of every perturbation type (a seeded draw of
:func:`dsmp.sim.scenario.random_scenario` restricted to that type, within the first 4.8 s).
Column ``motor_lag``: no perturbation, the joints behind a first-order lag of 50 ms.
Success: the end effector ends within 2 mm and 1 degree of the target after the last event
(5 mm, orientation reported only, on the 4-DOF HOAP-3 arm), with zero joint-limit violations
on every step.  Every rollout records its outcome (:mod:`dsmp.sim.recovery`); one whose final
target is out of the arm's reach (IK) is ``unreachable`` and not counted against the
controller.  Column ``ideal``: the same start pose on the ideal end effector (the DS alone,
no perturbation), to tell the arm's failures from the DS's.  ``katana`` and ``hoap3-arm``
reproduce their own sample task at its recorded target; ``ur5``, ``panda``, ``kinova`` and
``xarm7`` (loaded from its URDF path with ``ee_frame`` given, as a user loads an arm dsmp
does not name) reproduce ``katana_brick`` at a target placed in their
workspace by :func:`dsmp.sim.reproduce.place_target` (``--target-pose auto``).
``--recovery none`` runs the plain Eq. 9-10 step (no homing at stalls) for comparison.

Writes ``bench/reproduce_study.json`` (per-rollout records and the table) and prints a Markdown
table.  Needs the demo models (``make demo``).

``--simulator mujoco`` (:mod:`dsmp.sim.mujoco_sim`, needs ``dsmp[sim]``): the simulated arm
against the kinematic loop on the same starts, on ``ur5``, ``panda`` and ``xarm7`` (the URDF
path) by default: per start, no perturbation and the seeded push of column ``push`` above,
each on the kinematic loop and on the simulated arm (the push a force on the hand); success
rate, time to target (median and worst over the successes), the peak joint torque as a
fraction of its limit, the peak tracking error ``|q_r - q|`` and the peak
contact force.  Writes ``bench/reproduce_study_mujoco.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from dsmp.sweep import run_jobs

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = {  # robot: (sample task, position tolerance m, orientation checked)
    "katana": ("katana_brick", 2e-3, True),
    "ur5": ("katana_brick", 2e-3, True),
    "panda": ("katana_brick", 2e-3, True),
    "kinova": ("katana_brick", 2e-3, True),
    "hoap3-arm": ("hoap3_grasp", 5e-3, False),
    "xarm7": ("katana_brick", 2e-3, True),
}
# arms given by URDF path (outside the registry): relative path in example-robot-data, frame
URDF_ARMS = {"xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef")}
PERTURBATIONS = ("none", "push", "joint_push", "target_shift", "target_motion", "hold",
                 "sensor_noise")
MOTOR_LAG = 0.05  # s, column motor_lag
# "ideal": the same start pose on the ideal end effector; "motor_lag": no event, lagged joints
CASES = ("ideal", *PERTURBATIONS, "motor_lag")
EVENT_WINDOW = 8.0  # s: random_scenario's duration argument (events in its first 60 %)
DURATION = 40.0  # s: budget of one rollout


def setup(robot: str, n_starts: int, seed: int) -> dict[str, Any]:
    """Target and start configurations of one robot (deterministic given ``seed``)."""
    from dsmp.formats.model import read_model
    from dsmp.sim import reproduce as rp

    task, _, _ = ROBOTS[robot]
    model = ROOT / "out" / task / "model.h5"
    policy = read_model(model)
    kin, _ = rp.load_kinematics(*robot_spec(robot))
    if robot in ("katana", "hoap3-arm"):
        tp, tq = rp.default_target(policy, str(model))
        q_target = rp.check_reachable(kin, tp, tq, "the target", np.random.default_rng(seed))
    else:
        tp, tq, q_target = rp.place_target(kin, policy, seed)
    starts = rp.region_start_configurations(kin, policy, tp, tq, n_starts, 2.0, seed, True,
                                            q_seed=q_target)
    poses = [np.concatenate(kin.pose_and_jacobian(q)[:2]) for q in starts]  # for "ideal"
    return {"robot": robot, "model": str(model), "policy": policy, "target": (tp, tq),
            "starts": starts, "start_poses": poses}


def robot_spec(robot: str) -> tuple[str, str | None]:
    """``(name or URDF path, ee_frame)`` as ``dsmp reproduce --robot ... --ee-frame ...``."""
    if robot in URDF_ARMS:
        from dsmp.robots import example_robot_data_robots_dir

        relative, frame = URDF_ARMS[robot]
        return str(example_robot_data_robots_dir() / relative), frame
    return robot, None


MUJOCO_ROBOTS = ("ur5", "panda", "xarm7")
# (simulator, perturbation) of each start in the --simulator mujoco study
MUJOCO_CASES = (("kinematic", "none"), ("kinematic", "push"), ("mujoco", "none"),
                ("mujoco", "push"))


def one(job: tuple[Any, ...]) -> dict[str, Any]:
    """One rollout (:func:`dsmp.sim.reproduce.run_rollout_job`): its success and the numbers
    the table needs.  ``q0`` is the start pose ``[p; quat]`` for the ideal end effector; an
    eighth entry names the simulator (default kinematic)."""
    from dsmp.sim import reproduce as rp
    from dsmp.sim.loop import LoopOptions
    from dsmp.sim.scenario import random_scenario

    robot, policy, q0, target, index, kind, recovery = job[:7]
    simulator = job[7] if len(job) > 7 else "kinematic"
    _, pos_tol, check_orientation = ROBOTS[robot]
    scenario = None
    if kind in PERTURBATIONS and kind != "none":
        scenario = random_scenario(1000 * index + PERTURBATIONS.index(kind), EVENT_WINDOW,
                                   n_events=1, kinds=(kind,))
    options = LoopOptions(duration=DURATION, position_tolerance=pos_tol,
                          orientation_tolerance=math.radians(1.0) if check_orientation
                          else math.inf, seed=index, recovery=recovery,
                          motor_lag=MOTOR_LAG if kind == "motor_lag" else 0.0,
                          simulator=simulator)
    start = time.perf_counter()
    name, frame = ("none", None) if kind == "ideal" else robot_spec(robot)
    arrays, _, result = rp.run_rollout_job(rp.RolloutJob(
        policy, name, frame, q0, target, options, scenario))
    wall = time.perf_counter() - start
    success = result["converged"] and result["joint_limit_violations"] == 0
    detail = result["outcome_detail"]
    return {"robot": robot, "start": index, "perturbation": kind, "success": success,
            "outcome": result["outcome"] if result["joint_limit_violations"] == 0
            else "limit_violation",
            "stopped_joints": [j["joint"] for j in detail.get("joints_at_stop", [])],
            "homings": sum(1 for e in result["stalls"] if e.get("homing")),
            "converged_time_s": result["converged_time_s"],
            "final_position_error_mm": result["final_position_error_m"] * 1000,
            "final_orientation_error_deg": result["final_orientation_error_deg"],
            "start_orientation_error_deg": result["orientation_angle_deg_start"],
            "start_position_error_mm": float(np.linalg.norm(arrays["rel_position"][0])) * 1000,
            "joint_limit_violations": result["joint_limit_violations"],
            "qp_failures": result["qp_failures"], "steps": result["steps"],
            "wall_s": wall, "simulator": simulator,
            "torque_peak_fraction": result.get("torque_peak_fraction"),
            "torque_peak_nm": result.get("torque_peak_nm"),
            "tracking_error_max": result.get("tracking_error_max"),
            "contact_force_peak_n": result.get("contact_force_peak_n")}


def _cell(group: list[dict[str, Any]]) -> str:
    unreachable = sum(r["outcome"] == "unreachable" for r in group)
    text = f"{sum(r['success'] for r in group)}/{len(group)}"
    return text + (f" ({unreachable} unr.)" if unreachable else "")


def table(records: list[dict[str, Any]]) -> str:
    """Successes per robot and case (``unr.``: target out of reach), the success rate among
    the arm rollouts with a reachable target, the failures by cause, the hard guarantees."""
    robots = list(dict.fromkeys(r["robot"] for r in records))
    lines = ["| robot | " + " | ".join(CASES) + " | reachable: success | failures by cause "
             "| limit violations | QP fallbacks |",
             "|---|" + "---:|" * (len(CASES) + 1) + "---|---:|---:|"]
    for robot in robots:
        mine = [r for r in records if r["robot"] == robot]
        cells = [_cell([r for r in mine if r["perturbation"] == kind]) for kind in CASES]
        arm = [r for r in mine if r["perturbation"] != "ideal"]
        reachable = [r for r in arm if r["outcome"] != "unreachable"]
        ok = sum(r["success"] for r in reachable)
        causes = outcome_summary([r for r in reachable if not r["success"]])
        lines.append(f"| {robot} | " + " | ".join(cells)
                     + f" | {ok}/{len(reachable)} ({100 * ok / max(len(reachable), 1):.1f} %)"
                     f" | {causes or '-'}"
                     f" | {sum(r['joint_limit_violations'] for r in mine)}"
                     f" | {sum(r['qp_failures'] for r in mine)} |")
    return "\n".join(lines)


def outcome_summary(failed: list[dict[str, Any]]) -> str:
    """``joint_stop 3 (katana_motor2_lift_joint 2, ...), timeout 1``."""
    causes: dict[str, list[dict[str, Any]]] = {}
    for r in failed:
        causes.setdefault(r["outcome"], []).append(r)
    parts = []
    for cause, group in sorted(causes.items(), key=lambda kv: -len(kv[1])):
        joints: dict[str, int] = {}
        for r in group:
            for name in r.get("stopped_joints", []):
                joints[name] = joints.get(name, 0) + 1
        which = f" ({', '.join(f'{k} {v}' for k, v in joints.items())})" if joints else ""
        parts.append(f"{cause} {len(group)}{which}")
    return ", ".join(parts)


def mujoco_table(records: list[dict[str, Any]]) -> str:
    """Per robot and (simulator, perturbation): successes, time to target, torque peaks."""
    lines = ["| robot | simulator | perturbation | success | time to target s (median / "
             "max) | peak torque / limit (median / max) | tracking error max rad | contact "
             "force max N | limit violations | wall s per rollout (median) |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for robot in dict.fromkeys(r["robot"] for r in records):
        for simulator, kind in MUJOCO_CASES:
            group = [r for r in records if r["robot"] == robot and r["simulator"] == simulator
                     and r["perturbation"] == kind]
            if not group:
                continue
            ok = [r for r in group if r["success"]]
            times = [r["converged_time_s"] for r in ok]
            timing = (f"{np.median(times):.2f} / {max(times):.2f}" if times else "-")
            torque = [r["torque_peak_fraction"] for r in group
                      if r["torque_peak_fraction"] is not None]
            peaks = (f"{np.median(torque):.2f} / {max(torque):.2f}" if torque else "-")
            track = [r["tracking_error_max"] for r in group if r["tracking_error_max"] is not None]
            contact = [r["contact_force_peak_n"] for r in group
                       if r["contact_force_peak_n"] is not None]
            causes = outcome_summary([r for r in group if not r["success"]])
            rate = f"{len(ok)}/{len(group)} ({100 * len(ok) / len(group):.0f} %)"
            if causes:
                rate += f" ({causes})"
            tracking = f"{max(track):.3f}" if track else "-"
            force = f"{max(contact):.0f}" if contact else "-"
            violations = sum(r["joint_limit_violations"] for r in group)
            wall = float(np.median([r["wall_s"] for r in group]))
            lines.append(f"| {robot} | {simulator} | {kind} | {rate} | {timing} | {peaks} | "
                         f"{tracking} | {force} | {violations} | {wall:.2f} |")
    return "\n".join(lines)


def mujoco_study(args: argparse.Namespace) -> None:
    """The simulated arm against the kinematic loop on the same starts (module doc)."""
    jobs = []
    robots = args.robots.split(",") if args.robots else list(MUJOCO_ROBOTS)
    for robot in robots:
        s = setup(robot, args.starts, args.seed)
        print(f"{robot}: target and {len(s['starts'])} starts ready", file=sys.stderr)
        for index, q0 in enumerate(s["starts"]):
            for simulator, kind in MUJOCO_CASES:
                jobs.append((robot, s["policy"], q0, s["target"], index, kind, args.recovery,
                             simulator))
    start = time.perf_counter()
    records = run_jobs(one, jobs, args.jobs, label="rollouts")
    wall = time.perf_counter() - start
    text = mujoco_table(records)
    from importlib.metadata import version

    report = {"command": "make bench-reproduce (python bench/reproduce_study.py --simulator "
                         f"mujoco --starts {args.starts})",
              "starts": args.starts, "seed": args.seed, "recovery": args.recovery,
              "mujoco": version("mujoco"), "duration_s": DURATION,
              "event_window_s": EVENT_WINDOW, "wall_s": wall, "table": text,
              "records": records}
    out = Path(args.output or ROOT / "bench" / "reproduce_study_mujoco.json")
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    tmp.replace(out)
    print(text)
    print(f"\n{len(records)} rollouts ({wall:.0f} s wall, {args.jobs} jobs)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--starts", type=int, default=20)
    parser.add_argument("--robots", default=None,
                        help=f"default: {','.join(ROBOTS)} ({','.join(MUJOCO_ROBOTS)} with "
                             "--simulator mujoco)")
    parser.add_argument("--simulator", default="kinematic", choices=("kinematic", "mujoco"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--recovery", default="home", choices=("home", "none"))
    parser.add_argument("--output", default=None)
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if args.simulator == "mujoco":
        mujoco_study(args)
        return
    args.output = args.output or str(ROOT / "bench" / "reproduce_study.json")
    jobs = []
    for robot in (args.robots or ",".join(ROBOTS)).split(","):
        s = setup(robot, args.starts, args.seed)
        print(f"{robot}: target and {len(s['starts'])} starts ready", file=sys.stderr)
        for index, q0 in enumerate(s["starts"]):
            for kind in CASES:
                start = s["start_poses"][index] if kind == "ideal" else q0
                jobs.append((robot, s["policy"], start, s["target"], index, kind,
                             args.recovery))
    start = time.perf_counter()
    records = run_jobs(one, jobs, args.jobs, label="rollouts")
    wall = time.perf_counter() - start
    text = table(records)
    arm = [r for r in records if r["perturbation"] != "ideal"]
    reachable = [r for r in arm if r["outcome"] != "unreachable"]
    successes = sum(r["success"] for r in arm)
    report = {"command": "make bench-reproduce", "starts": args.starts, "seed": args.seed,
              "recovery": args.recovery, "motor_lag_s": MOTOR_LAG,
              "duration_s": DURATION, "event_window_s": EVENT_WINDOW, "wall_s": wall,
              "rollouts": len(arm), "successes": successes, "reachable": len(reachable),
              "joint_limit_violations": sum(r["joint_limit_violations"] for r in records),
              "qp_failures": sum(r["qp_failures"] for r in records),
              "ideal_successes": sum(r["success"] for r in records
                                     if r["perturbation"] == "ideal"),
              "table": text, "records": records}
    out = Path(args.output)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    tmp.replace(out)
    print(text)
    print(f"\n{successes} of {len(arm)} rollouts on the arms succeeded; {successes} of "
          f"{len(reachable)} with a reachable target "
          f"({100 * successes / max(len(reachable), 1):.1f} %); "
          f"{report['joint_limit_violations']} limit violations, {report['qp_failures']} QP "
          f"fallbacks ({wall:.0f} s wall, {args.jobs} jobs, recovery {args.recovery})")


if __name__ == "__main__":
    main()
