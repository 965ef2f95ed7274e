"""Promises that must survive every change: old model files still load and predict the same,
and random perturbation rollouts never send NaN, cross a limit or leave a QP failure unhandled.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dsmp.formats.model import read_model
from dsmp.robots import load_robot, random_configuration
from dsmp.sim import reproduce as rp
from dsmp.sim.kinematics import ArmKinematics
from dsmp.sim.loop import LoopOptions
from dsmp.sim.scenario import random_scenario
from dsmp.sweep import run_jobs

FIXTURES = Path(__file__).parent / "fixtures"


def test_a_committed_version_1_model_loads_and_predicts_the_same_velocities() -> None:
    """``katana_brick_model_v1.h5`` was written by dsmp 0.1.0 (format_version 1): this version
    must read it and give the velocities recorded with it (to 1e-12)."""
    policy = read_model(FIXTURES / "katana_brick_model_v1.h5")
    expected = json.loads((FIXTURES / "katana_brick_model_v1_velocities.json").read_text())
    for ds in policy.systems:
        record = expected[ds.name]
        for state, velocity in zip(record["states"], record["velocities"], strict=True):
            np.testing.assert_allclose(ds.velocity(np.array(state)), velocity, rtol=1e-12,
                                       atol=1e-15)


def _soak_one(job: tuple[int, object, object]) -> tuple[int, int, bool]:
    """One short random-perturbation rollout on the UR5: (violations, QP failures, finite)."""
    seed, policy, _ = job
    kin = ArmKinematics(load_robot("ur5"))
    rng = np.random.default_rng(seed)
    q0 = random_configuration(kin.robot, rng, 0.05)
    p, quat, _ = kin.pose_and_jacobian(q0)
    target = rp.target_for_start(p, quat, *rp.relative_start(policy))
    options = LoopOptions(duration=0.5, seed=seed)
    scenario = random_scenario(seed, 0.5)
    arrays, _, summary = rp.run_rollout_job(rp.RolloutJob(policy, "ur5", None, q0, target,
                                                          options, scenario))
    finite = all(np.all(np.isfinite(arrays[k])) for k in ("q", "v", "command"))
    return summary["joint_limit_violations"], summary["qp_failures"], finite


def test_soak_1000_random_perturbation_rollouts_on_the_ur5() -> None:
    """1,000 seeded random scenarios (0.5 s each, starts anywhere in the joint ranges): no NaN,
    no joint-limit violation on any step, no QP failure (a failure would be handled by the safe
    command, and counted)."""
    policy = read_model(FIXTURES / "katana_brick_model_v1.h5")
    results = run_jobs(_soak_one, [(seed, policy, None) for seed in range(1000)], n_jobs=2,
                       progress=False)
    assert len(results) == 1000
    assert sum(r[0] for r in results) == 0
    assert sum(r[1] for r in results) == 0
    assert all(r[2] for r in results)
