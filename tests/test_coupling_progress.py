"""The orientation conditioned on the position DS's progress (``--orientation-coupling
progress|hybrid``): its phase, its tracking, the compiled twin, the model file."""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from dsmp.errors import DsmpError
from dsmp.formats.dataset import read_dataset
from dsmp.formats.demo_csv import RawDemonstration
from dsmp.formats.model import read_model, write_model
from dsmp.learn.coupling import ProgressCoupling, certificate, check_progress
from dsmp.learn.fit import fit_options, fit_policy
from dsmp.robots import load_robot, random_configuration
from dsmp.rotations import quat_multiply, quat_to_matrix, rotvec_to_quat
from dsmp.sim import kernel
from dsmp.sim.kinematics import ArmKinematics, IdealEndEffector
from dsmp.sim.loop import LoopOptions, run
from dsmp.sim.reproduce import relative_start, target_for_start
from tests.test_fidelity import curved_raws, dataset_of

MODES = ("none", "local", "global", "lpv", "diffeo")


@pytest.fixture(scope="module")
def curved() -> dict[tuple[str, str], object]:
    ds = dataset_of(curved_raws())
    out = {(mode, kind): fit_policy(ds, fit_options(stability=mode, components=4,
                                                    orientation_coupling=kind))
           for mode in MODES for kind in ("progress", "hybrid")}
    for mode in MODES:  # the logarithmic phase
        for kind in ("progress", "hybrid"):
            out[(mode, kind + "-log")] = fit_policy(ds, fit_options(
                stability=mode, components=4, orientation_coupling=kind, progress_floor=0.01))
        out[(mode, "progress-pace")] = fit_policy(ds, fit_options(  # error shrinks with w
            stability=mode, components=4, orientation_coupling="progress", progress_pace=1.0,
            coupling_gain=2.0))
    return out


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("kind", ["progress", "hybrid", "progress-log"])
def test_fit_builds_the_coupling_on_the_position_certificate(curved, mode: str,
                                                             kind: str) -> None:
    policy = curved[(mode, kind)]
    c = policy.coupling
    assert isinstance(c, ProgressCoupling) and c.kind == kind.removesuffix("-log")
    assert c.field is policy.position.field and check_progress(c) is None
    assert np.linalg.norm(c.desired(np.zeros(3))) < 1e-12
    # a start far beyond the demonstrations: the phase is clamped, the angle capped
    s, grad = c.phase(np.array([5.0, -4.0, 3.0]))
    assert s == c.top and not grad.any()
    assert np.linalg.norm(c.desired(np.array([5.0, -4.0, 3.0]))) <= c.max_angle * (1 + 1e-12)


def test_within_the_arrival_tolerance_the_phase_ramps_to_the_target(curved) -> None:
    """An arm resting within tolerance but short of the target still gets ``r_d -> 0``:
    inside ``d_tol`` the phase is ``s |x| / d_tol``, continuous at ``d_tol`` and 0 at 0."""
    c = curved[("global", "progress")].coupling
    assert c.tolerance == 2e-3
    u = np.array([0.6, -0.48, 0.64])
    outside = ProgressCoupling(**{**vars(c), "tolerance": 0.0})
    at = c.tolerance * u
    assert c.phase(at)[0] == pytest.approx(outside.phase(at)[0], rel=1e-9)
    for d in (1e-3, 1e-5, 1e-8):
        s_ramp, s_plain = c.phase(d * u)[0], outside.phase(d * u)[0]
        assert s_ramp == pytest.approx(s_plain * d / c.tolerance, rel=1e-9)
    # its gradient (the feed-forward's) is the ramped phase's: a central difference
    x, h = 1e-3 * u, 1e-9
    numeric = [(c.phase(x + h * e)[0] - c.phase(x - h * e)[0]) / (2 * h) for e in np.eye(3)]
    np.testing.assert_allclose(c.phase(x)[1], numeric, rtol=1e-5)


@pytest.mark.parametrize("mode", ["global", "lpv", "diffeo"])
def test_phase_falls_along_every_rollout_of_a_certified_field(curved, mode: str) -> None:
    """``s = sqrt(V / V_0)`` is monotone along rollouts from starts never demonstrated."""
    policy = curved[(mode, "progress")]
    c, pos = policy.coupling, policy.position
    rng = np.random.default_rng(4)
    box = pos.bounding_box
    for _ in range(5):
        x = box.mean(axis=0) + (box[1] - box[0]) * rng.uniform(-1.5, 1.5, 3)
        phases = []
        for _ in range(1500):
            phases.append(np.sqrt(certificate(pos.field, x)[0] / c.scale))
            x = x + 0.005 * pos.velocity(x)
        assert np.all(np.diff(phases) <= 1e-12), mode
        assert phases[-1] < phases[0]


@pytest.mark.parametrize("mode", ["global", "diffeo"])
def test_with_a_pace_the_error_shrinks_with_the_progress(curved, mode: str) -> None:
    """``e_dot = -(k + beta max(0, -w_dot / w)) e``: with ``k`` small and ``beta = 1`` the
    error falls about as fast as ``w``, never slower than ``exp(-k t)``."""
    policy = curved[(mode, "progress-pace")]
    c, pos = policy.coupling, policy.position
    x = np.array([0.4, 0.05, 0.25])
    r = c.desired(x) + np.array([0.3, -0.2, 0.1])
    dt = 1e-3
    errors, ws = [], []
    for _ in range(2000):
        x_dot, cov = pos.velocity_and_covariance(x)
        r_dot, _ = c.rate(x, x_dot, r, cov)
        errors.append(np.linalg.norm(r - c.desired(x)))
        ws.append(np.sqrt(certificate(pos.field, x)[0] / c.scale))
        x, r = x + dt * x_dot, r + dt * r_dot
    errors, ws = np.asarray(errors), np.asarray(ws)
    assert np.all(errors[1:] <= errors[:-1] * (1 - c.gain * dt) * (1 + 1e-9))
    ratio = (errors / errors[0]) / (ws / ws[0] * np.exp(-c.gain * dt * np.arange(len(ws))))
    np.testing.assert_allclose(ratio, 1.0, rtol=0.05)


def test_progress_tracking_error_decays_at_the_gain(curved) -> None:
    policy = curved[("global", "progress")]
    c, pos = policy.coupling, policy.position
    x = np.array([0.4, 0.05, 0.25])
    r = c.desired(x) + np.array([0.3, -0.2, 0.1])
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


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("kind", ["progress", "hybrid", "progress-log", "hybrid-log",
                                  "progress-pace"])
def test_compiled_progress_rate_matches_the_reference(curved, mode: str, kind: str) -> None:
    policy = curved[(mode, kind)]
    c, pos = policy.coupling, policy.position
    assert c.floor == (0.01 if kind.endswith("-log") else 0.0)
    assert c.pace == (1.0 if kind.endswith("-pace") else 0.0)
    packed = kernel.pack_coupling(c)
    pos_packed = kernel.pack_ds(pos)
    rng = np.random.default_rng(3)
    box = pos.bounding_box
    for i in range(100):  # inside, around and far outside the demonstrations, and close in
        x = box.mean(axis=0) + (box[1] - box[0]) * rng.uniform(-2.0, 2.0, 3)
        if i < 10:
            x = 10.0 ** (-i) * rng.normal(0, 0.1, 3)  # down to the target itself
        if i == 0:
            x = np.zeros(3)
        x_dot, cov_x = pos.velocity_and_covariance(x)
        r = rng.normal(0, 0.5, 3)
        ref = c.rate(x, x_dot, r, cov_x)
        got = kernel.progress_rate(x, x_dot, r, cov_x, *packed, *pos_packed)
        assert all(np.all(np.isfinite(v)) for v in (*got, *ref)), x
        # close in, V = |phi(x) - phi(x*)|^2 cancels (the two sum in different orders) and
        # the pace's gain grad V . x_dot / 2V carries the round-off
        rtol = 1e-6 if 0 < i < 10 and c.pace > 0 else 1e-8
        for a, b in zip(got, ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=rtol, atol=1e-10)


@pytest.mark.parametrize("kind", ["progress", "hybrid-log", "progress-pace"])
def test_progress_model_round_trip(tmp_path: Path, curved, kind: str) -> None:
    policy = curved[("diffeo" if kind != "progress-pace" else "lpv", kind)]
    path = tmp_path / "m.h5"
    write_model(path, policy)
    loaded = read_model(path)
    assert isinstance(loaded.coupling, ProgressCoupling)
    assert loaded.coupling.kind == kind.split("-")[0]
    assert loaded.coupling.floor == policy.coupling.floor
    assert loaded.coupling.pace == policy.coupling.pace
    assert loaded.coupling.field is loaded.position.field
    rng = np.random.default_rng(0)
    for x in rng.normal(0, 0.2, (20, 3)):
        np.testing.assert_allclose(loaded.coupling.desired(x), policy.coupling.desired(x),
                                   atol=1e-12)
    bad = tmp_path / "bad.h5"
    shutil.copy(path, bad)
    with h5py.File(bad, "a") as f:
        f["coupling"].attrs["scale"] = 0.0
    with pytest.raises(DsmpError, match="coupling scale"):
        read_model(bad)
    with h5py.File(bad, "a") as f:
        del f["coupling"].attrs["top"]
    with pytest.raises(DsmpError, match="finite numbers"):
        read_model(bad)


def test_compiled_rollout_equals_the_numpy_rollout_with_progress(sample_files) -> None:
    dataset = read_dataset(sample_files["katana_brick"]["dataset"])
    kin = ArmKinematics(load_robot("ur5"))
    for kind in ("progress", "hybrid"):
        policy = fit_policy(dataset, fit_options(components=5, stability="global", seed=1,
                                                 orientation_coupling=kind))
        assert isinstance(policy.coupling, ProgressCoupling)
        q0 = random_configuration(kin.robot, np.random.default_rng(1), 0.2)
        p, quat, _ = kin.pose_and_jacobian(q0)
        tp, tq = target_for_start(p, quat, *relative_start(policy))
        runs = [run(policy, kin, q0, tp, tq, LoopOptions(duration=2.0, compiled=c)).arrays()
                for c in (True, False)]
        for key in ("q", "v", "rel_position", "rel_rotvec", "command"):
            np.testing.assert_allclose(runs[0][key], runs[1][key], rtol=1e-7, atol=1e-9,
                                       err_msg=f"{kind} {key}")


def loop_raws(n_demos: int = 4, n: int = 400, gap: float = 0.02) -> list[RawDemonstration]:
    """Out along y and back ``2 gap`` lower, near the positions passed on the way out, then in
    to the target, while the hand turns steadily about z."""
    out = []
    rng = np.random.default_rng(5)
    for i in range(n_demos):
        t = np.linspace(0.0, 6.0, n)
        u = t / t[-1]
        theta = np.pi * np.clip(2.0 * u, 0.0, 1.0)
        b = np.clip(2.0 * u - 1.0, 0.0, 1.0)
        ease = 10 * b**3 - 15 * b**4 + 6 * b**5
        pos = np.array([0.3, 0.0, 0.0]) + rng.normal(0, 0.005, 3) + np.stack(
            [np.zeros(n), 0.12 * np.sin(theta), gap * (np.cos(theta) - 1.0)], axis=1)
        pos = (1 - ease)[:, None] * pos
        quat = np.array([rotvec_to_quat(v) for v in np.outer(1.4 * (1.0 - u), [0, 0, 1.0])])
        out.append(RawDemonstration(source="synthetic", demo_id=str(i), rows=(0, n - 1), t=t,
                                    position=np.array([0.4, 0.0, 0.3]) + pos, quaternion=quat,
                                    target_position=None, target_quaternion=None,
                                    orientation_columns="quaternion"))
    return out


def test_a_detour_back_near_earlier_positions_does_not_turn_the_hand_back() -> None:
    """Reproduced from a demonstrated start on the ideal end effector (the diffeomorphism
    follows the loop): with the orientation on position the hand turns back a little on the
    way back past the earlier positions; on progress it only ever turns one way."""
    raws = loop_raws()
    ds = dataset_of(raws)
    target_p, target_q = raws[0].position[-1], raws[0].quaternion[-1]
    q0 = quat_multiply(target_q, rotvec_to_quat(ds.demos[0].rotvec[0]))
    p0 = target_p + quat_to_matrix(target_q) @ ds.demos[0].position[0]
    backwards = {}
    for kind in ("position", "progress"):
        policy = fit_policy(ds, fit_options(stability="diffeo", orientation_coupling=kind))
        out = run(policy, IdealEndEffector(), np.concatenate([p0, q0]), target_p, target_q,
                  LoopOptions(dt=0.005, duration=30.0))
        assert out.converged_time is not None
        angle = np.linalg.norm(out.arrays()["rel_rotvec"], axis=1)
        backwards[kind] = float(np.sum(np.maximum(np.diff(angle), 0.0)))  # turning back
    assert backwards["progress"] < 1e-3 < backwards["position"], backwards


def test_every_coupling_kind_is_a_choice_of_the_command_and_the_learner() -> None:
    from dsmp.cli import fit as fit_command
    from dsmp.learn.coupling import KINDS
    from dsmp.validation import COUPLINGS

    assert set(COUPLINGS) == set(KINDS)
    option = next(p for p in fit_command.params if p.name == "orientation_coupling")
    assert set(option.type.choices) == set(KINDS) and option.default == "progress"
