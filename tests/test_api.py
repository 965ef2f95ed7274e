"""The Python API (dsmp.load_policy, dsmp.Controller) against the loop dsmp reproduce runs,
and the shipped example of a custom loop."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT

import dsmp
from dsmp.formats.model import read_model
from dsmp.sim import reproduce as rp
from dsmp.sim.loop import LoopOptions, run


@pytest.fixture(scope="module")
def katana(sample_files):
    model = sample_files["katana_brick"]["model"]
    policy = read_model(model)
    kin, _ = rp.load_kinematics("katana", None)
    tp, tq = rp.default_target(policy, "model")
    q0 = rp.check_reachable(kin, *rp.to_world(tp, tq, *rp.relative_start(policy)), "start",
                            np.random.default_rng(0))
    return model, policy, kin, (tp, tq), q0


def test_twist_is_the_loops_command(katana) -> None:
    model, policy, kin, (tp, tq), q0 = katana
    rollout = run(policy, kin, q0, tp, tq, LoopOptions(duration=1.0, recovery="none"))
    a = rollout.arrays()
    api = dsmp.load_policy(model)  # target: the recorded one
    assert np.allclose(api.target_position, tp) and np.allclose(api.target_quaternion, tq)
    for k in range(0, len(a["time"]), 25):
        twist = api.twist(a["ee_position"][k], a["ee_quaternion"][k])
        assert np.allclose(np.r_[twist.linear, twist.angular], a["command"][k], atol=1e-9)
    assert np.allclose(twist.linear_covariance @ twist.linear_weight, np.eye(3), atol=1e-6)


def test_controller_step_is_the_loops_step_and_converges(katana) -> None:
    model, policy, kin, (tp, tq), q0 = katana
    rollout = run(policy, kin, q0, tp, tq, LoopOptions(duration=0.5, recovery="none"))
    a = rollout.arrays()
    controller = dsmp.Controller(dsmp.load_policy(model), robot="katana")
    for k in range(0, 200, 20):
        assert np.allclose(controller.step(a["q"][k]), a["v"][k], atol=1e-5), k
    controller = dsmp.Controller(model, robot="katana")  # a path works too
    q = q0.copy()
    for _ in range(15000):
        q = controller.integrate(q, controller.step(q))
    p, _ = controller.pose(q)
    assert np.linalg.norm(p - tp) < 2e-3 and controller.last_ok


def test_controller_with_a_motor_lag_keeps_the_joints_inside(katana) -> None:
    model, _, kin, _, q0 = katana
    lag, dt = 0.3, 0.002
    controller = dsmp.Controller(model, robot="katana", motor_lag=lag)
    q, applied = q0.copy(), np.zeros(kin.nv)
    for _ in range(3000):
        command = controller.step(q, joint_velocity=applied)
        applied = applied + dt / lag * (command - applied)
        q = controller.integrate(q, applied)
        assert kin.violations(q) == 0


def test_api_refuses_what_it_cannot_do(katana) -> None:
    model, *_ = katana
    policy = dsmp.load_policy(model)
    target = policy.target_position.copy(), policy.target_quaternion.copy()
    with pytest.raises(ValueError, match=r"quaternion: the quaternion \[0, 0, 0, 0\] has norm 0"):
        policy.set_target([0.3, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="position"):
        policy.set_target([np.nan, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0])
    # a refused target leaves the old one whole
    np.testing.assert_array_equal(policy.target_position, target[0])
    np.testing.assert_array_equal(policy.target_quaternion, target[1])
    with pytest.raises(ValueError, match="arm"):
        dsmp.Controller(policy, robot="none")
    with pytest.raises(ValueError, match="finite"):
        dsmp.Controller(policy, robot="katana").step(np.full(6, np.nan))
    with pytest.raises(AttributeError):
        _ = dsmp.no_such_thing


def test_the_custom_loop_example_runs(sample_files) -> None:
    result = subprocess.run([sys.executable, str(ROOT / "examples" / "custom_loop.py"),
                             str(sample_files["katana_brick"]["model"])], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0 and "reached the target" in result.stdout, (
        result.stdout + result.stderr)
