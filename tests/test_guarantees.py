"""Promises that must survive every change: old model files still load and predict the same,
and random perturbation rollouts never send NaN, cross a limit or leave a QP failure unhandled.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dsmp.formats.model import read_model
from dsmp.sim import reproduce as rp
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


def test_soak_random_perturbation_rollouts_on_the_ur5() -> None:
    """120 seeded random scenarios (0.5 s each, starts anywhere in the joint ranges): no NaN,
    no joint-limit violation on any step, no QP failure (a failure would be handled by the safe
    command, and counted).  ``make soak`` runs 400 longer ones on each of six arms."""
    policy = read_model(FIXTURES / "katana_brick_model_v1.h5")
    results = run_jobs(rp.random_perturbation_rollout,
                       [(policy, "ur5", seed, 0.5) for seed in range(120)], n_jobs=2,
                       progress=False)
    assert len(results) == 120
    assert sum(r["joint_limit_violations"] for r in results) == 0
    assert sum(r["qp_failures"] for r in results) == 0
    assert all(r["finite"] for r in results)
