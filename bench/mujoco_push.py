"""How far a push moves and turns the hand on the simulated arm (``--simulator mujoco``).

The sample task (``out/katana_brick/model.h5``, ``make demo``) from its demonstrations' start
on each arm, at the target ``--target-pose auto`` places, pushed once at 0.8 s: a 3 cm push,
a pure 0.2 rad turn about z and about x, and the demo's push (3 cm and 0.2 rad, the first
event of ``sample_data/scenarios/push.toml``).  Per push: the hand's displacement (mm) and
rotation vector (rad) from the push's start to its end (``push_duration`` later), against what
was asked; the largest distance (mm) and angle (rad) of the hand from its unpushed path over the
2 s; the impulse the push applied (N s, N m s).  Prints a Markdown table; nothing is written.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from dsmp.formats.model import read_model
from dsmp.rotations import quat_conjugate, quat_multiply, quat_to_rotvec
from dsmp.sim import reproduce as rp
from dsmp.sim.loop import LoopOptions
from dsmp.sim.mujoco_sim import PhysicsSettings
from dsmp.sim.scenario import Push, Scenario
from dsmp.sim.simulators import run

ROOT = Path(__file__).resolve().parent.parent
PUSHES = {"3 cm along y": ((0.0, 0.03, 0.0), (0.0, 0.0, 0.0)),
          "0.2 rad about z": ((0.0, 0.0, 0.0), (0.0, 0.0, 0.2)),
          "0.2 rad about x": ((0.0, 0.0, 0.0), (0.2, 0.0, 0.0)),
          "demo (3 cm, 0.2 rad)": ((0.0, 0.03, 0.0), (0.0, 0.0, 0.2))}
AT = 0.8  # s


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    rel = quat_multiply(a, quat_conjugate(b))
    return float(np.linalg.norm(quat_to_rotvec(rel if rel[0] >= 0 else -rel)))


def _vector(v: np.ndarray, digits: int) -> str:
    """``[x, y, z]`` rounded, without negative zeros."""
    return "[" + ", ".join(f"{round(float(x), digits) + 0.0:.{digits}f}" for x in v) + "]"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", default="ur5,panda,xarm7")
    args = parser.parse_args()
    policy = read_model(ROOT / "out" / "katana_brick" / "model.h5")
    span = PhysicsSettings().push_duration
    print("| robot | push | moved mm | turned rad | off path max mm | off path max rad "
          "| impulse N s | angular impulse N m s |")
    print("|---|---|---|---|---:|---:|---:|---:|")
    for robot in args.robots.split(","):
        kin, _ = rp.load_kinematics(robot, None)
        tp, tq, q_target = rp.place_target(kin, policy, 0)
        start = rp.to_world(tp, tq, *rp.relative_start(policy))
        q0 = rp.check_reachable(kin, *start, "the start", rp.search_rng(0, rp.POSE_SEARCH),
                                q_target)
        options = LoopOptions(duration=2.0, simulator="mujoco", position_tolerance=1e-9)
        plain = run(policy, kin, q0, tp, tq, options, None).arrays()
        for name, (d, r) in PUSHES.items():
            rollout = run(policy, kin, q0, tp, tq, options,
                          Scenario("push", events=(Push(AT, d, r),)))
            a = rollout.arrays()
            i0, i1 = (int(np.argmin(np.abs(a["time"] - t))) for t in (AT, AT + span))
            moved = 1e3 * (a["ee_position"][i1] - a["ee_position"][i0])
            rel = quat_multiply(a["ee_quaternion"][i1], quat_conjugate(a["ee_quaternion"][i0]))
            turned = quat_to_rotvec(rel if rel[0] >= 0 else -rel)
            n = min(len(plain["time"]), len(a["time"]))
            off = np.linalg.norm(a["ee_position"][:n] - plain["ee_position"][:n], axis=1)
            angle = max(_angle(a["ee_quaternion"][i], plain["ee_quaternion"][i])
                        for i in range(n))
            (record,) = rollout.simulator["perturbations"]
            print(f"| {robot} | {name} | {_vector(moved, 1)} | {_vector(turned, 3)} | "
                  f"{1e3 * off.max():.1f} | {angle:.3f} | "
                  f"{np.linalg.norm(record['impulse_Ns']):.1f} | "
                  f"{np.linalg.norm(record['angular_impulse_Nms']):.2f} |", flush=True)


if __name__ == "__main__":
    main()
