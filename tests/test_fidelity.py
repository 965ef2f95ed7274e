"""Reproducing what was demonstrated: the lpv mode, the orientation coupling, model selection
by held-out rollouts, the background component, thinning and the common position frame."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from dsmp.demonstrations import IngestOptions, process_demonstrations
from dsmp.errors import DsmpError
from dsmp.formats.dataset import Dataset
from dsmp.formats.demo_csv import RawDemonstration
from dsmp.formats.model import read_model, write_model
from dsmp.learn.coupling import check_coupling
from dsmp.learn.fit import CLI_DEFAULTS, fit_options, fit_policy, thin
from dsmp.learn.lpv import contraction
from dsmp.learn.selection import TIME_WEIGHT, VELOCITY_WEIGHT, RolloutScore
from dsmp.learn.stability import check_field
from dsmp.rotations import quat_multiply, quat_to_matrix, rotvec_to_quat
from dsmp.sim.kinematics import IdealEndEffector
from dsmp.sim.loop import LoopOptions, run
from tests.test_stability import random_dataset


def curved_raws(n_demos: int = 4, n: int = 200, tilt: float = 0.2,
                seed: int = 0) -> list[RawDemonstration]:
    """Reaches along a bent path whose orientation turns with the position; each demo's final
    orientation is off by up to ``tilt`` rad about a random axis (as a person's are)."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n_demos):
        t = np.linspace(0.0, 3.0, n)
        s = t / t[-1]
        ease = 10 * s**3 - 15 * s**4 + 6 * s**5
        start = np.array([0.5, 0.1 * (i - 1.5) / 1.5, 0.3]) + rng.normal(0, 0.01, 3)
        pos = (1 - ease)[:, None] * start
        pos[:, 1] += 0.15 * np.sin(np.pi * ease)
        r = np.outer(1.0 - ease, [0.0, 0.9, 0.3])  # rotation vector shrinking to 0 with x
        off = rotvec_to_quat(tilt * rng.uniform(-1, 1) * np.array([0.0, 0.0, 1.0]))
        quat = np.array([quat_multiply(off, rotvec_to_quat(v)) for v in r])
        base = np.array([0.3, 0.0, 0.2])
        out.append(RawDemonstration(source="synthetic", demo_id=str(i), rows=(0, n - 1), t=t,
                                    position=base + pos, quaternion=quat,
                                    target_position=None, target_quaternion=None,
                                    orientation_columns="quaternion"))
    return out


def dataset_of(raws: list[RawDemonstration], frame: str = "mean") -> Dataset:
    demos = process_demonstrations(raws, IngestOptions(position_frame=frame))
    return Dataset(demos=demos, position_dim=3, has_orientation=True, provenance={},
                   path="synthetic")


# ---- the common position frame ---------------------------------------------------------------
def test_positions_share_one_frame_when_targets_are_the_final_poses() -> None:
    raws = curved_raws(tilt=0.4)
    mean = dataset_of(raws, "mean")
    own = dataset_of(raws, "demo")
    finals = np.stack([r.quaternion[-1] for r in raws])
    frame = quat_to_matrix(finals[0] if np.allclose(finals, finals[0]) else
                           _mean(finals))
    for raw, demo in zip(raws, mean.demos, strict=True):
        expected = (raw.position - raw.position[-1]) @ frame
        np.testing.assert_allclose(demo.position, expected[demo.trimmed[0]:len(expected)
                                                             - demo.trimmed[1]], atol=1e-12)
        assert np.linalg.norm(demo.rotvec[-1]) < 1e-9  # each orientation still ends at 0
    # in their own frames the starts scatter more (rotated apart by the final tilt)
    spread = [np.std(np.stack([d.position[0] for d in ds.demos]), axis=0).sum()
              for ds in (mean, own)]
    assert spread[0] < spread[1]


def _mean(quats: np.ndarray) -> np.ndarray:
    from dsmp.rotations import mean_quaternion

    return mean_quaternion(quats)


def test_thin_keeps_the_ends_and_at_most_n_samples() -> None:
    ds = dataset_of(curved_raws())
    thinned = thin(ds, 50)
    for a, b in zip(ds.demos, thinned.demos, strict=True):
        assert b.n_samples <= 50
        np.testing.assert_array_equal(b.position[[0, -1]], a.position[[0, -1]])
        np.testing.assert_array_equal(b.t[[0, -1]], a.t[[0, -1]])
        assert len(b.rotvec) == len(b.t) == len(b.velocity)
    assert thin(ds, 0) is ds


# ---- lpv: a mixture of stable linear systems ------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lpv_systems_all_contract_at_alpha(seed: int) -> None:
    ds = random_dataset(seed, dim=3)
    policy = fit_policy(ds, fit_options(stability="lpv", components=4, seed=seed,
                                        orientation_coupling="none"))
    field = policy.position.field
    assert field.mode == "lpv" and field.lpv is not None
    sigma, _ = contraction(field.gmr.gains, field.lpv.p)
    assert sigma >= field.lpv.alpha * (1 - 1e-9)
    assert check_field(field, policy.position.bounding_box) is None
    # f(x*) = 0 and V = x^T P x falls along Euler steps of the certified length
    np.testing.assert_allclose(field.velocity(np.zeros(3)), 0.0, atol=1e-12)
    rng = np.random.default_rng(seed)
    p = field.lpv.p
    for x in rng.normal(0, 1.0, (200, 3)):
        nxt = x + field.step_margin * field.velocity(x)
        assert nxt @ p @ nxt < x @ p @ x


def test_lpv_reaches_the_attractor_from_far_starts() -> None:
    ds = random_dataset(3, dim=3)
    policy = fit_policy(ds, fit_options(stability="lpv", components=3))
    dsys = policy.position
    for start in np.random.default_rng(0).normal(0, 2.0, (10, 3)):
        end = dsys.integrate(start, 0.01, 3000)[-1]
        assert np.linalg.norm(end) < 1e-3 * max(1.0, np.linalg.norm(start))


def test_lpv_model_round_trip_and_tampering(tmp_path: Path) -> None:
    ds = random_dataset(4, dim=3)
    policy = fit_policy(ds, fit_options(stability="lpv", components=3))
    path = tmp_path / "lpv.h5"
    write_model(path, policy)
    loaded = read_model(path)
    x = np.random.default_rng(1).normal(0, 0.3, (20, 3))
    np.testing.assert_allclose(loaded.position.velocity_batch(x),
                               policy.position.velocity_batch(x), rtol=1e-9, atol=1e-12)
    bad = tmp_path / "bad.h5"
    shutil.copy(path, bad)
    with h5py.File(bad, "a") as f:
        del f["position/stability/lpv_p"]
        f["position/stability"].create_dataset("lpv_p", data=-np.eye(3))
    with pytest.raises(DsmpError, match="certificate does not hold"):
        read_model(bad)


# ---- the orientation coupled to the position ------------------------------------------------
def test_coupling_desired_orientation_vanishes_at_the_target() -> None:
    policy = fit_policy(dataset_of(curved_raws()), fit_options(stability="global",
                                                              orientation_coupling="position"))
    c = policy.coupling
    assert c is not None and check_coupling(c) is None
    assert np.linalg.norm(c.desired(np.zeros(3))) < 1e-12
    far = 100.0 * np.ones(3)
    assert np.linalg.norm(c.desired(far)) <= c.max_angle * (1 + 1e-12)


def test_coupled_tracking_error_decays_at_the_gain() -> None:
    """``e = r - r_d(x)`` obeys ``e_dot = -k e``: along an Euler rollout it shrinks by
    ``(1 - k dt)`` per step whatever the position does."""
    policy = fit_policy(dataset_of(curved_raws()), fit_options(stability="global",
                                                              orientation_coupling="position"))
    c, pos = policy.coupling, policy.position
    x = np.array([0.4, 0.05, 0.25])
    r = c.desired(x) + np.array([0.3, -0.2, 0.1])  # start off the learned relation
    dt = 1e-3
    errors = []
    for _ in range(2000):
        x_dot, cov = pos.velocity_and_covariance(x)
        r_dot, _ = c.rate(x, x_dot, r, cov)
        errors.append(np.linalg.norm(r - c.desired(x)))
        x, r = x + dt * x_dot, r + dt * r_dot
    errors = np.asarray(errors)
    expected = errors[0] * (1 - c.gain * dt) ** np.arange(len(errors))
    np.testing.assert_allclose(errors, expected, rtol=0.02, atol=1e-4 * errors[0])


def test_coupled_rollout_reaches_the_target_and_follows_the_demonstrated_orientation() -> None:
    raws = curved_raws()
    ds = dataset_of(raws)
    coupled = fit_policy(ds, fit_options(stability="global"))
    target_p, target_q = raws[0].position[-1], raws[0].quaternion[-1]
    # a start the demonstrations never made: position off their path, orientation on it
    rel_p = ds.demos[0].position[0] + np.array([0.0, 0.05, -0.05])
    q0 = quat_multiply(target_q, rotvec_to_quat(ds.demos[0].rotvec[0]))
    p0 = target_p + quat_to_matrix(target_q) @ rel_p
    out = run(coupled, IdealEndEffector(), np.concatenate([p0, q0]), target_p, target_q,
              LoopOptions(dt=0.005, duration=30.0))
    assert out.converged_time is not None
    a = out.arrays()
    # the orientation error to the learned r_d(x) stays small once the tracking has settled
    c = coupled.coupling
    gap = [np.linalg.norm(r - c.desired(x)) for x, r in zip(a["rel_position"], a["rel_rotvec"],
                                                           strict=True)]
    settle = int(3.0 / c.gain / 0.005)
    assert max(gap[settle:]) < 0.1 * max(gap[0], 0.1) + 0.02


def test_coupled_model_round_trip(tmp_path: Path) -> None:
    policy = fit_policy(dataset_of(curved_raws()), fit_options())
    path = tmp_path / "m.h5"
    write_model(path, policy)
    loaded = read_model(path)
    assert loaded.coupling is not None
    x = np.array([0.2, 0.03, 0.1])
    np.testing.assert_allclose(loaded.coupling.desired(x), policy.coupling.desired(x),
                               atol=1e-12)
    with h5py.File(path, "r") as f:
        assert int(f.attrs["format_version"]) == 2
    bad = tmp_path / "bad.h5"
    shutil.copy(path, bad)
    with h5py.File(bad, "a") as f:
        f["coupling"].attrs["gain"] = -1.0
    with pytest.raises(DsmpError, match="coupling gain"):
        read_model(bad)


# ---- model selection by held-out rollouts ----------------------------------------------------
def test_selection_records_every_candidate_and_its_choice() -> None:
    policy = fit_policy(dataset_of(curved_raws(n_demos=4)), fit_options())
    for dsys in policy.systems:
        sel = dsys.info["selection"]
        chosen = sel["chosen"]
        scored = [c for c in sel["candidates"] if c.get("score") is not None]
        assert scored and chosen in [{"components": c["components"],
                                      "stability": c["stability"]} for c in scored]
        best = min(c["score"] for c in scored)
        assert any(c["score"] == best and c["components"] == chosen["components"]
                   and c["stability"] == chosen["stability"] for c in scored)
        assert dsys.stability == chosen["stability"]
        assert dsys.gmr.n_components == chosen["components"] + 1  # + the background
        # each score is its stored terms' means under the score's weights (module doc)
        for c in scored:
            p = c["parts"]
            assert 0.0 <= p["arrived"] <= 1.0 and p["path"] >= 0 and p["velocity"] >= 0
            assert 0.0 <= p["direction"] <= 2.0  # a mean |1 - cos|, stored, not scored
            assert c["score"] == pytest.approx(
                p["path"] + VELOCITY_WEIGHT * p["velocity"] + TIME_WEIGHT * p["time"]
                + 1.0 - p["arrived"], rel=1e-12, abs=1e-15)


def test_a_rollout_score_is_the_sum_of_its_terms() -> None:
    assert float(RolloutScore(0.1, 0.5, 0.3, True)) == pytest.approx(
        0.1 + VELOCITY_WEIGHT * 0.3 + TIME_WEIGHT * 0.5)
    assert float(RolloutScore(0.1, 0.0, 0.3, False)) == pytest.approx(
        0.1 + VELOCITY_WEIGHT * 0.3 + 1.0)
    assert float(RolloutScore(math.inf, 0.0, 0.0, False)) == math.inf
    # the direction error is kept beside the score, not in it
    assert float(RolloutScore(0.1, 0.5, 0.3, True, 0.7)) == float(RolloutScore(0.1, 0.5, 0.3,
                                                                              True))


def test_fit_is_deterministic_given_the_seed() -> None:
    ds = dataset_of(curved_raws(n_demos=3))
    a = fit_policy(ds, fit_options(seed=3))
    b = fit_policy(ds, fit_options(seed=3))
    for x, y in zip(a.systems, b.systems, strict=True):
        np.testing.assert_array_equal(x.gmr.means, y.gmr.means)
    np.testing.assert_array_equal(a.coupling.gmr.means, b.coupling.gmr.means)


# ---- away from the demonstrations ------------------------------------------------------------
@pytest.mark.parametrize("stability", ["global", "lpv", "local"])
def test_far_from_the_demonstrations_the_motion_heads_for_the_target(stability: str) -> None:
    ds = random_dataset(5, dim=3)
    policy = fit_policy(ds, fit_options(stability=stability, components=4))
    field = policy.position
    extent = float(np.max(field.bounding_box[1] - field.bounding_box[0]))
    rng = np.random.default_rng(2)
    for direction in rng.normal(size=(20, 3)):
        x = 6.0 * extent * direction / np.linalg.norm(direction)
        v = field.velocity(x)
        cos = float(-(v @ x) / (np.linalg.norm(v) * np.linalg.norm(x)))
        assert cos > 0.9, (stability, cos)


def test_cli_defaults_are_the_library_defaults() -> None:
    from dsmp.cli import fit as fit_command

    defaults = {p.name: p.default for p in fit_command.params}
    for key, value in CLI_DEFAULTS.items():
        if key in defaults:
            assert defaults[key] == value, key
    assert math.isclose(defaults["coupling_gain"], fit_options().coupling_gain)


def test_robottasks_benchmark_says_when_the_data_are_missing(tmp_path: Path) -> None:
    import subprocess
    import sys

    bench = Path(__file__).resolve().parent.parent / "bench" / "robottasks.py"
    done = subprocess.run([sys.executable, str(bench), "--data", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert lines[0].startswith("error:") and "--data" in lines[0] and "pouring.npy" in lines[0]
