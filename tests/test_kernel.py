"""The compiled hot path agrees with the NumPy reference (the definition) to 1e-9."""

from __future__ import annotations

import numpy as np
import pytest

from dsmp.control.ik import IkTask, QpIk
from dsmp.formats.dataset import read_dataset
from dsmp.learn.fit import FitOptions, fit_options, fit_policy
from dsmp.robots import load_robot, random_configuration
from dsmp.rotations import quat_normalize
from dsmp.sim import kernel
from dsmp.sim.kinematics import ArmKinematics
from dsmp.sim.loop import COVARIANCE_FLOOR, LoopOptions, run, task_reference
from dsmp.sim.reproduce import relative_start, target_for_start

VARIANTS = {
    "none": FitOptions(components=5, stability="none", seed=1),
    "local": FitOptions(components=5, stability="local", seed=1),
    "global-quadratic": FitOptions(components=5, stability="global", seed=1),
    "global-wsaqf": FitOptions(components=5, stability="global", lyapunov="wsaqf", seed=1),
    "axis-angle": FitOptions(components=5, stability="global", orientation="axis-angle",
                             seed=1),
    "coupled-lpv": fit_options(components=5, stability="lpv", seed=1,
                               orientation_coupling="position"),
    "coupled-global": fit_options(components=5, stability="global", seed=1,
                                  orientation_coupling="position"),
    "progress-lpv": fit_options(components=5, stability="lpv", seed=1),  # the default
    "diffeo": FitOptions(components=5, stability="diffeo", seed=1),
    "coupled-diffeo": fit_options(components=5, stability="diffeo", seed=1,
                                  orientation_coupling="position"),
}


@pytest.fixture(scope="module")
def policies(sample_files):
    dataset = read_dataset(sample_files["katana_brick"]["dataset"])
    return {name: fit_policy(dataset, options) for name, options in VARIANTS.items()}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_ds_query_matches_the_reference(policies, variant: str) -> None:
    rng = np.random.default_rng(0)
    for ds in policies[variant].systems:
        floats, ints = kernel.pack_ds(ds)
        box = ds.bounding_box
        centre, half = box.mean(axis=0), 0.5 * (box[1] - box[0]) + 1e-3
        for _ in range(200):  # inside, around and far outside the demonstrations
            x = centre + half * rng.uniform(-4.0, 4.0, ds.dim)
            f_ref, cov_ref = ds.velocity_and_covariance(x)
            f, cov = kernel._ds_query(x, floats, ints)
            np.testing.assert_allclose(f, f_ref, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(cov, cov_ref, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("variant", ["global-quadratic", "axis-angle"])
def test_task_matches_the_reference(policies, variant: str) -> None:
    policy = policies[variant]
    pos, ori = policy.position, policy.orientation
    packs = (*kernel.pack_ds(pos), *kernel.pack_ds(ori))
    axis = ori.attractor[:3] if ori.representation == "axis-angle" else np.zeros(3)
    rng = np.random.default_rng(1)
    for i in range(100):
        p, tp = rng.normal(0, 0.3, 3), rng.normal(0, 0.3, 3)
        quat, tq = quat_normalize(rng.normal(size=4)), quat_normalize(rng.normal(size=4))
        meas_p = p + rng.normal(0, 1e-3, 3)
        prev = quat_normalize(rng.normal(size=4))
        target_v, target_w = rng.normal(0, 0.02, 3), rng.normal(0, 0.1, 3)
        sequential, on = bool(i % 2), bool(i % 3)
        ref = task_reference(pos, ori, p, meas_p, quat, tp, tq, target_v, target_w, prev, on,
                             sequential, 0.05)
        got = kernel.task(p, meas_p, quat, tp, tq, target_v, target_w, prev, *packs, True, on,
                          sequential, 0.05, np.sin(0.1), COVARIANCE_FLOOR, axis,
                          *kernel.pack_coupling(None), False)
        for a, b in zip(got[:5], ref[:5], strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
        assert got[5] == ref[5]


@pytest.mark.parametrize("centering", ["nullspace", "paper"])
@pytest.mark.parametrize("robot", ["ur5", "kinova", "katana"])
def test_qp_data_matches_the_reference(robot: str, centering: str) -> None:
    kin = ArmKinematics(load_robot(robot))
    rng = np.random.default_rng(2)
    compiled = QpIk(kin.joints, 0.002, centering=centering, compiled=True)
    reference = QpIk(kin.joints, 0.002, centering=centering, compiled=False)
    for i in range(50):
        q = random_configuration(kin.robot, rng, 0.0)
        _, _, jac = kin.pose_and_jacobian(q)
        a = rng.normal(size=(3, 3))
        w_x = a @ a.T * 1e3 + np.eye(3)
        w_w = np.zeros((3, 3)) if i % 4 == 0 else np.eye(3) * 50.0
        task = IkTask(jac, rng.normal(0, 0.1, 3), rng.normal(0, 0.3, 3), w_x, w_w)
        theta = kin.theta(q)
        for got, ref in zip(compiled.data(task, theta), reference.data(task, theta),
                            strict=True):
            np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("variant", ["global-quadratic", "coupled-lpv", "coupled-global",
                                     "progress-lpv"])
def test_compiled_rollout_equals_the_numpy_rollout(policies, variant: str) -> None:
    policy = policies[variant]
    kin = ArmKinematics(load_robot("ur5"))
    q0 = random_configuration(kin.robot, np.random.default_rng(1), 0.2)
    p, quat, _ = kin.pose_and_jacobian(q0)
    tp, tq = target_for_start(p, quat, *relative_start(policy))
    runs = [run(policy, kin, q0, tp, tq, LoopOptions(duration=2.0, compiled=c)).arrays()
            for c in (True, False)]
    for key in ("q", "v", "rel_position", "rel_rotvec", "command"):
        np.testing.assert_allclose(runs[0][key], runs[1][key], rtol=1e-7, atol=1e-9,
                                   err_msg=key)


def test_coupled_rate_matches_the_reference(policies) -> None:
    policy = policies["coupled-global"]
    c, pos = policy.coupling, policy.position
    assert c is not None
    packed = kernel.pack_coupling(c)
    rng = np.random.default_rng(3)
    box = pos.bounding_box
    for _ in range(100):  # inside, around and far outside the demonstrations
        x = box.mean(axis=0) + (box[1] - box[0]) * rng.uniform(-2.0, 2.0, 3)
        x_dot, cov_x = pos.velocity_and_covariance(x)
        r = rng.normal(0, 0.5, 3)
        ref = c.rate(x, x_dot, r, cov_x)
        got = kernel.coupled_rate(x, x_dot, r, cov_x, *packed)
        for a, b in zip(got, ref, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)
