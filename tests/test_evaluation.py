"""Rollout metrics (dsmp.evaluation): hand-computed values on synthetic trajectories, and real
rollouts produced here (report schema, one entry per event, byte-stable JSON, bad input)."""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
from pathlib import Path
from typing import Any

import h5py
import jsonschema
import numpy as np
import pytest
from conftest import ROOT, run_cli

from dsmp.control.ik import JointSpace
from dsmp.demonstrations import Demonstration
from dsmp.errors import DsmpError
from dsmp.evaluation import (
    CSV_LEADING,
    SCALAR_METRICS,
    aggregate,
    evaluate_rollouts,
    event_size,
    fallback_episodes,
    format_csv,
    format_json,
    format_table,
    joint_limit_margins,
    mean_squared_jerk,
    path_length,
    qp_time_percentiles,
    recovery_time,
    rollout_metrics,
    time_to_converge,
)
from dsmp.formats.dataset import Dataset
from dsmp.formats.rollout import read_rollout

SCENARIOS = ROOT / "sample_data" / "scenarios"
SCHEMA = json.loads((ROOT / "schemas" / "metrics.schema.json").read_text(encoding="utf-8"))


def validate(report: dict[str, Any]) -> None:
    jsonschema.Draft202012Validator(SCHEMA).validate(json.loads(format_json(report)))


def synthetic(time: np.ndarray, e_p: np.ndarray, e_r: np.ndarray | None = None,
              events: list[dict[str, Any]] | None = None,
              position_only: bool = False) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """A rollout of the ideal end effector moving along x with position error ``e_p``."""
    n = len(time)
    rel = np.column_stack([e_p, np.zeros(n), np.zeros(n)])
    rotvec = np.zeros((n, 3)) if e_r is None else np.column_stack([e_r, np.zeros((n, 2))])
    arrays = {"time": time, "q": np.zeros((n, 7)), "ee_position": rel.copy(),
              "rel_position": rel, "rel_rotvec": rotvec, "qp_ok": np.ones(n, np.int8),
              "qp_time": np.zeros(n), "violations": np.zeros(n, np.int32)}
    attrs = {"robot": "none", "events": events or [], "position_only": position_only}
    return arrays, attrs


# --------------------------------------------------------------------------------------------
# hand-computed values
# --------------------------------------------------------------------------------------------

def test_a_simulated_push_ends_when_the_arm_made_it_and_an_obstacle_is_no_disturbance(
) -> None:
    """On the simulated arm a displacement push is carried out over ``duration_s`` (recorded
    in ``simulator_settings``): its window, peak and recovery run from there, as for the
    kinematic loop's instant push from its step; an obstacle constrains the motion from its
    time to the end, so it has no recovery and is not an unrecovered event."""
    dt, t0, tau = 1e-3, 1.0, 0.2
    time, e = step_response(dt, t0, tau)
    push = {"type": "push", "time": t0, "applied_at": t0, "displacement": [0.029, 0.0, 0.0],
            "rotation": [0.0, 0.0, 0.0]}
    box = {"type": "obstacle", "time": 0.0, "applied_at": 0.0, "position": [0.3, 0.0, 0.2],
           "size": [0.1, 0.1, 0.1]}
    arrays, attrs = synthetic(time, e, events=[box, push])
    attrs["simulator_settings"] = {"perturbations": [
        {"applied_at": t0, "type": "push", "time": t0, "given_as": "displacement",
         "duration_s": 0.1}]}
    m = rollout_metrics(arrays, attrs)
    obstacle, pushed = m["events"]
    assert pushed["end_s"] == pytest.approx(t0 + 0.1)
    assert pushed["recovery_time_s"] == pytest.approx(tau * math.log(15) - 0.1, abs=dt)
    assert obstacle["recovery_time_s"] is None and obstacle["reference_position_error_m"] is None
    assert m["unrecovered_events"] == 0
    assert m["worst_recovery_time_s"] == pushed["recovery_time_s"]


def test_path_length_of_a_polyline() -> None:
    points = np.array([[0, 0, 0], [3, 0, 0], [3, 4, 0], [3, 4, 12]], float)
    assert path_length(points) == pytest.approx(19.0)
    assert path_length(points, keep=[True, True, False]) == pytest.approx(7.0)
    assert path_length(points[:1]) == 0.0


def test_mean_squared_jerk_of_a_cubic_is_its_constant_jerk_squared() -> None:
    dt, a = 0.01, 0.7
    t = np.arange(0.0, 1.0, dt)
    # p = a t^3 (1, 2, 0) + lower-order terms: jerk 6 a (1, 2, 0), |j|^2 = 36 a^2 * 5
    p = np.column_stack([a * t**3 + 0.5 * t**2 - t, 2 * a * t**3 + 3.0, np.zeros_like(t)])
    assert mean_squared_jerk(p, dt) == pytest.approx(36 * a**2 * 5, rel=1e-6)
    line = np.column_stack([t, 2 * t, 0 * t])
    assert mean_squared_jerk(line, dt) == pytest.approx(0.0, abs=1e-6)
    assert mean_squared_jerk(p[:3], dt) is None
    # a jump between samples 50 and 51: the stencils over it are dropped, the rest exact
    jumped = p.copy()
    jumped[51:] += [0.3, 0.0, 0.0]
    keep = np.ones(len(t) - 1, bool)
    keep[50] = False
    assert mean_squared_jerk(jumped, dt, keep) == pytest.approx(36 * a**2 * 5, rel=1e-6)
    assert mean_squared_jerk(jumped, dt) > 1e6


def step_response(dt: float = 1e-3, t0: float = 1.0, tau: float = 0.2,
                  duration: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """1 mm error decaying slowly; at t0 a push raises it to 30 mm, then exp(-(t - t0)/tau)."""
    time = np.arange(round(duration / dt) + 1) * dt
    e = 1e-3 * np.exp(-time / 10.0)
    after = time >= t0 - 1e-12
    e[after] = 30e-3 * np.exp(-(time[after] - t0) / tau)
    return time, e


def test_recovery_time_of_an_exponential_step_matches_the_analytic_value() -> None:
    dt, t0, tau = 1e-3, 1.0, 0.2
    time, e = step_response(dt, t0, tau)
    # reference: max(error just before (1 mm), tolerance 2 mm) = 2 mm
    rec = recovery_time(time, e, None, t0, t0, 2e-3, math.radians(1))
    assert rec["reference_position_error_m"] == pytest.approx(2e-3)
    assert rec["recovery_time_s"] == pytest.approx(tau * math.log(30 / 2), abs=dt)
    assert rec["peak_position_error_m"] == pytest.approx(30e-3)
    # a tighter tolerance: the reference is the 1 mm before the push
    rec = recovery_time(time, e, None, t0, t0, 0.5e-3, math.radians(1))
    before = 1e-3 * math.exp(-(t0 - dt) / 10.0)
    assert rec["reference_position_error_m"] == pytest.approx(before)
    assert rec["recovery_time_s"] == pytest.approx(tau * math.log(30e-3 / before), abs=dt)
    # an interval event: counted from its end
    rec = recovery_time(time, e, None, t0, t0 + 0.1, 2e-3, math.radians(1))
    assert rec["recovery_time_s"] == pytest.approx(tau * math.log(15) - 0.1, abs=dt)
    # the rollout ends before the error is back: None
    short = time <= t0 + 0.3
    assert recovery_time(time[short], e[short], None, t0, t0, 2e-3, 1.0)["recovery_time_s"] \
        is None


def test_recovery_and_convergence_through_rollout_metrics() -> None:
    dt, t0, tau = 1e-3, 1.0, 0.2
    time, e = step_response(dt, t0, tau)
    push = {"type": "push", "time": t0, "applied_at": t0, "displacement": [0.029, 0.0, 0.0],
            "rotation": [0.0, 0.0, 0.1]}
    hold = {"type": "hold", "time": 2.0, "applied_at": 2.0, "duration": 0.25}
    arrays, attrs = synthetic(time, e, events=[push, hold])
    m = rollout_metrics(arrays, attrs)
    first, second = m["events"]
    assert first["type"] == "push" and first["end_s"] == t0
    assert first["size"] == {"displacement_m": pytest.approx(0.029),
                             "rotation_deg": pytest.approx(math.degrees(0.1))}
    assert first["recovery_time_s"] == pytest.approx(tau * math.log(15), abs=dt)
    assert second["end_s"] == pytest.approx(2.25) and second["recovery_time_s"] == 0.0
    assert m["worst_recovery_time_s"] == first["recovery_time_s"]
    assert m["unrecovered_events"] == 0
    # converged after the last event's end (2.25 s), the error long within 2 mm by then
    assert m["converge_time_s"] == pytest.approx(2.25)
    assert m["success"] is True
    assert m["final_position_error_m"] == pytest.approx(e[-1])
    # the push's jump is not motion: path length is the smooth decay only
    expected = (e[0] - e[999]) + (e[1000] - e[-1])
    assert m["motion"]["path_length_m"] == pytest.approx(expected, rel=1e-9)
    assert m["motion"]["peak_speed_m_s"] == pytest.approx(30e-3 / tau, rel=0.01)


def test_time_to_converge() -> None:
    time = np.round(np.arange(0, 1.01, 0.1), 10)
    e_p = np.array([9, 1, 1, 9, 9, 9, 9, 1, 1, 1, 1], float) * 1e-3
    assert time_to_converge(time, e_p, None, 2e-3, 0.1) == pytest.approx(0.7)
    assert time_to_converge(time, e_p, None, 2e-3, 0.1, after=0.85) == pytest.approx(0.9)
    e_r = np.where(time >= 0.8 - 1e-9, 0.01, 0.5)
    assert time_to_converge(time, e_p, e_r, 2e-3, 0.1) == pytest.approx(0.8)
    e_p[-1] = 5e-3
    assert time_to_converge(time, e_p, None, 2e-3, 0.1) is None


def test_position_only_rollouts_ignore_the_orientation() -> None:
    time = np.arange(0, 1.001, 0.01)
    e_p = np.full(len(time), 1e-3)
    e_r = np.full(len(time), 0.5)  # far outside 1 degree
    m = rollout_metrics(*synthetic(time, e_p, e_r))
    assert m["success"] is False and m["converge_time_s"] is None
    m = rollout_metrics(*synthetic(time, e_p, e_r, position_only=True))
    assert m["success"] is True and m["converge_time_s"] == 0.0
    assert m["final_orientation_error_deg"] is None  # never controlled: nothing to report
    row = format_table({"rollouts": [{**m, "file": "r.h5"}]}).splitlines()[2].split()
    assert row[:4] == ["r.h5", "yes", "1.00", "-"]  # the table's ori deg: not applicable


def test_joint_limit_margins_on_a_synthetic_trajectory() -> None:
    t = np.linspace(0.0, 2 * np.pi, 401)
    theta = np.column_stack([np.sin(t), 5 * np.cos(t), 0.2 + np.sin(t)])
    lower = np.array([-1.5, -np.inf, -1.0])
    upper = np.array([2.0, np.inf, 1.0])
    bounded = np.array([True, False, True])
    margins, overall = joint_limit_margins(theta, lower, upper, bounded)
    assert margins[0] == pytest.approx(0.5)  # sin reaches -1, 0.5 above -1.5
    assert math.isnan(margins[1])
    assert margins[2] == pytest.approx(-0.2)  # 1.2 is 0.2 beyond the upper limit
    assert overall == pytest.approx(-0.2)
    assert joint_limit_margins(theta, lower, upper, np.zeros(3, bool))[1] is None


class FakeArm:
    """The parts of ArmKinematics that the margins use; theta = q."""

    nv = nq = 3
    joint_names = ("base", "free", "elbow")

    def __init__(self) -> None:
        self.joints = JointSpace(lower=np.array([-1.5, -np.inf, -1.0]),
                                 upper=np.array([2.0, np.inf, 1.0]),
                                 velocity_limit=np.ones(3), middle=np.zeros(3),
                                 bounded=np.array([True, False, True]))

    def theta(self, q: np.ndarray) -> np.ndarray:
        return q

    def joint_velocity_index(self, joint: int) -> int:
        return joint


def test_joint_limits_block_of_rollout_metrics() -> None:
    time = np.linspace(0.0, 1.0, 201)
    arrays, attrs = synthetic(time, np.full(len(time), 1e-3))
    arrays["q"] = np.column_stack([np.sin(6 * time), time, 0.7 - time])  # elbow 0.7 .. -0.3
    arrays["violations"][-3:] = 1
    block = rollout_metrics(arrays, attrs, joints=FakeArm())["joint_limits"]  # type: ignore[arg-type]
    assert block["available"] is True and block["note"] is None
    assert [j["name"] for j in block["joints"]] == ["base", "elbow"]
    assert block["min_margin_rad"] == pytest.approx(0.3)  # elbow at 0.7: 0.3 below 1
    assert block["min_margin_joint"] == "elbow"
    assert block["violations"] == 3
    none = rollout_metrics(arrays, attrs, joints_note="why")["joint_limits"]
    assert none["available"] is False and none["note"] == "why"
    assert none["min_margin_rad"] is None and none["violations"] == 3


def test_qp_statistics() -> None:
    times = np.concatenate([[0.0, 0.0], np.arange(1, 101) * 1e-6])
    stats = qp_time_percentiles(times)
    assert stats["p50"] == pytest.approx(50.5)
    assert stats["p90"] == pytest.approx(90.1)
    assert stats["p99"] == pytest.approx(99.01)
    assert stats["max"] == pytest.approx(100.0)
    assert qp_time_percentiles(np.zeros(5)) == {"p50": None, "p90": None, "p99": None,
                                                "max": None}
    qp_ok = np.array([1, 0, 0, 1, 0, 1, 1, 0], np.int8)
    assert fallback_episodes(qp_ok) == 3
    assert fallback_episodes(np.ones(4)) == 0
    assert fallback_episodes(np.zeros(4)) == 1
    time = np.arange(len(qp_ok)) * 0.01
    arrays, attrs = synthetic(time, np.full(len(time), 1e-3))
    arrays["qp_ok"] = qp_ok
    qp = rollout_metrics(arrays, attrs)["qp"]
    assert qp["failures"] == 4 and qp["fallback_episodes"] == 3 and qp["timed_steps"] == 0


def test_event_sizes() -> None:
    assert event_size({"type": "joint_push", "delta": -0.15}) == {"delta_rad": 0.15}
    motion = event_size({"type": "target_motion", "duration": 2.0, "velocity": [0.03, 0.04, 0],
                         "angular_velocity": [0, 0, 0.1]})
    assert motion["speed_m_s"] == pytest.approx(0.05)
    assert motion["distance_m"] == pytest.approx(0.1)
    assert motion["rotation_deg"] == pytest.approx(math.degrees(0.2))
    assert event_size({"type": "hold", "duration": 0.4}) == {"duration_s": 0.4}
    noise = event_size({"type": "sensor_noise", "duration": 1, "position_std": 0.001,
                        "angle_std": 0.01})
    assert noise == {"position_std_m": 0.001, "angle_std_deg": pytest.approx(0.5729577951)}
    shift = event_size({"type": "target_shift", "displacement": [0.03, 0.04, 0.0]})
    assert shift == {"displacement_m": pytest.approx(0.05), "rotation_deg": 0.0}


class FakeArmWithSlide(FakeArm):
    """FakeArm whose middle joint is a bounded prismatic slide (m)."""

    units = ("rad", "m", "rad")

    def __init__(self) -> None:
        super().__init__()
        self.joints = JointSpace(lower=np.array([-1.5, 0.0, -1.0]),
                                 upper=np.array([2.0, 0.3, 1.0]),
                                 velocity_limit=np.ones(3), middle=np.zeros(3),
                                 bounded=np.ones(3, bool))


def test_a_prismatic_margin_is_in_metres_and_apart_from_the_revolute_ones() -> None:
    time = np.linspace(0.0, 1.0, 201)
    arrays, attrs = synthetic(time, np.full(len(time), 1e-3))
    # the slide comes within 46 mm of its end, the elbow within 0.3 rad of its limit
    arrays["q"] = np.column_stack([np.zeros_like(time), 0.1 + 0.154 * time, 0.7 - time])
    block = rollout_metrics(arrays, attrs, joints=FakeArmWithSlide())["joint_limits"]  # type: ignore[arg-type]
    assert block["min_margin_m"] == pytest.approx(0.046) and block["min_margin_m_joint"] == "free"
    assert block["min_margin_rad"] == pytest.approx(0.3) and block["min_margin_joint"] == "elbow"
    slide = next(j for j in block["joints"] if j["name"] == "free")
    assert slide["unit"] == "m" and slide["upper"] == 0.3
    table = format_table({"rollouts": [{"file": "r.h5", "joint_limits": block}]})
    assert "margin mm" in table and "46.0" in table


def test_aggregate_mean_std_worst_with_a_missing_value() -> None:
    entries = [
        {"success": True, "final_position_error_m": 1.0, "joint_limits": {"min_margin_rad": 0.3}},
        {"success": False, "final_position_error_m": 2.0, "joint_limits": {"min_margin_rad": 0.1}},
        {"success": True, "final_position_error_m": None, "joint_limits": None},
    ]
    agg = aggregate(entries)
    assert agg["count"] == 3 and agg["successes"] == 2
    assert agg["success_rate"] == pytest.approx(2 / 3)
    err = agg["metrics"]["final_position_error_m"]
    assert err == {"n": 2, "missing": 1, "mean": 1.5, "std": 0.5, "worst": 2.0,
                   "worst_is": "max", "worst_index": 1, "unit": "m"}
    margin = agg["metrics"]["joint_limits.min_margin_rad"]
    assert margin["worst_is"] == "min" and margin["worst"] == 0.1 and margin["worst_index"] == 1
    assert margin["mean"] == pytest.approx(0.2) and margin["std"] == pytest.approx(0.1)
    nothing = agg["metrics"]["converge_time_s"]
    assert nothing["n"] == 0 and nothing["missing"] == 3 and nothing["mean"] is None
    assert set(agg["metrics"]) == {c for c, _, _, _ in SCALAR_METRICS}
    assert aggregate([])["success_rate"] is None


def line_demo(name: str, offset: float = 0.0) -> Demonstration:
    """0.5 m along x at 0.5 m/s in the plane z = 0, sampled at 100 Hz."""
    t = np.arange(101) * 0.01
    position = np.column_stack([0.5 * t - 0.5, np.full_like(t, offset), np.zeros_like(t)])
    velocity = np.tile([0.5, 0.0, 0.0], (len(t), 1))
    return Demonstration(name, "line.csv", name, t, position=position, velocity=velocity)


def test_waiting_at_the_target_changes_no_imitation_measure() -> None:
    """A rollout that arrives and then waits at the target (``--settle``) is measured up to
    its arrival: path distance, velocity RMSE, e_dot, swept area and the duration ratio are
    those of the same motion without the wait (the wait once made the swept area 10x and the
    RMSE half)."""
    def rollout(wait_s: float) -> dict[str, Any]:
        time = np.arange(round((1.0 + wait_s) / 0.002) + 1) * 0.002
        moving = np.minimum(time, 1.0)  # 1 cm beside the line, then at the target
        rel = np.column_stack([0.5 * moving - 0.5, 0.01 * (1.0 - moving) ** 0.5,
                               np.zeros_like(time)])
        arrays, attrs = synthetic(time, np.zeros(len(time)))
        arrays["rel_position"] = rel
        dataset = Dataset([line_demo("a"), line_demo("b", 0.05)], 3, False, {}, "line.h5")
        return rollout_metrics(arrays, attrs, dataset)["dataset"]

    quick, waited = rollout(0.0), rollout(3.0)
    for key in ("path_distance_m", "velocity_rmse_m_s", "direction_error", "swept_area_m2",
                "velocity_samples", "duration_ratio", "compared_until_s"):
        assert waited[key] == pytest.approx(quick[key], rel=1e-9, abs=1e-12), key
    assert quick["swept_area_m2"] > 0 and quick["velocity_samples"] > 100


def test_the_duration_ratio_is_over_the_demonstrations_own_arrival() -> None:
    """A demonstration that rests 0.5 s at its end (the trim keeps a still tail) arrives when
    it comes within the tolerances of its last pose, not when its recording ends; without a
    tail it is its duration."""
    from dsmp.evaluation import demo_arrival

    demo = line_demo("a")  # within 2 mm of its end from its last sample (5 mm a step)
    assert demo_arrival(demo, 0.002, math.radians(1.0)) == pytest.approx(1.0)
    t = np.arange(151) * 0.01
    moving = np.minimum(t, 1.0)
    resting = Demonstration("r", "r.csv", "r", t, position=np.column_stack(
        [0.5 * moving - 0.5, np.zeros_like(t), np.zeros_like(t)]))
    assert demo_arrival(resting, 0.002, math.radians(1.0)) == pytest.approx(1.0)  # not 1.5
    # a turn that ends after the position: the orientation decides, unless it is left out
    angle = np.minimum(t, 1.4) / 1.4 * 0.5
    resting.quaternion = np.column_stack([np.cos(angle / 2), np.zeros_like(t),
                                          np.zeros_like(t), np.sin(angle / 2)])
    assert demo_arrival(resting, 0.002, math.radians(1.0)) == pytest.approx(1.36)
    assert demo_arrival(resting, 0.002, math.radians(1.0),
                        orientation=False) == pytest.approx(1.0)


def test_dataset_comparison_on_a_planar_line() -> None:
    dataset = Dataset([line_demo("a"), line_demo("b", 0.05)], 3, False, {}, "line.h5")
    time = np.arange(501) * 0.002  # the same motion at 500 Hz, 1 cm beside demo "a"
    rel = np.column_stack([0.5 * time - 0.5, np.full_like(time, 0.01), np.zeros_like(time)])
    arrays, attrs = synthetic(time, np.zeros(len(time)))
    arrays["rel_position"] = rel
    block = rollout_metrics(arrays, attrs, dataset)["dataset"]
    assert block["stride"] == 5 and block["demos"] == 2
    # the same timing: the points pair up one to one, each pair the offset apart
    assert block["per_demo"][0] == {"demo": "a", "path_distance_m": pytest.approx(0.01),
                                    "orientation_distance_deg": None}
    assert block["per_demo"][1]["path_distance_m"] == pytest.approx(0.04)
    assert block["path_distance_m"] == pytest.approx(0.01)
    assert block["closest_demo"] == "a"
    # it never arrives (it ends 1 cm from the target): compared whole, no duration ratio
    assert block["compared_until_s"] == pytest.approx(1.0) and block["duration_ratio"] is None
    assert block["velocity_samples"] == 500
    assert block["velocity_rmse_m_s"] == pytest.approx(0.0, abs=1e-9)
    assert block["direction_error"] == pytest.approx(0.0, abs=1e-12)
    assert block["planar"] is True
    assert block["swept_area_m2"] == pytest.approx(0.5 * 0.01)  # 0.5 m long, 1 cm apart
    # a 3-D demonstration: no swept area
    lifted = line_demo("c")
    lifted.position[:, 2] = np.linspace(0.0, 0.1, 101)
    block = rollout_metrics(arrays, attrs, Dataset([lifted], 3, False, {}, "c.h5"))["dataset"]
    assert block["planar"] is False and block["swept_area_m2"] is None
    # positions of another dimension: an error naming the dataset
    flat = Demonstration("d", "d.csv", "d", np.arange(3) * 0.1, position=np.zeros((3, 2)),
                         velocity=np.zeros((3, 2)))
    with pytest.raises(DsmpError, match=r"2-D positions.*3-D") as err:
        rollout_metrics(arrays, attrs, Dataset([flat], 2, False, {}, "flat.h5"))
    assert err.value.path == "flat.h5"


def test_held_out_demonstrations_give_ratios_to_the_demo_to_demo_floor() -> None:
    training = Dataset([line_demo("a"), line_demo("b", 0.05)], 3, False, {}, "train.h5")
    held_out = Dataset([line_demo("far", 0.2), line_demo("c", 0.02)], 3, False, {}, "test.h5")
    time = np.arange(501) * 0.002
    rel = np.column_stack([0.5 * time - 0.5, np.full_like(time, 0.01), np.zeros_like(time)])
    arrays, attrs = synthetic(time, np.zeros(len(time)))
    arrays["rel_position"] = rel
    h = rollout_metrics(arrays, attrs, training, held_out=held_out)["dataset"]["held_out"]
    # paired with the held-out demo starting nearest (c, 1 cm away), whose nearest training
    # demo (a) is 2 cm away: half the floor
    assert h["demo"] == "c" and h["start_gap_m"] == pytest.approx(0.01)
    assert h["path_distance_m"] == pytest.approx(0.01)
    assert h["floor_path_distance_m"] == pytest.approx(0.02)
    assert h["path_distance_ratio"] == pytest.approx(0.5)
    assert h["orientation_distance_ratio"] is None  # no orientation in these demos
    # a held-out demonstration that is a training one has no floor: no ratio, not a huge one
    same = rollout_metrics(arrays, attrs, training, held_out=training)["dataset"]["held_out"]
    assert same["floor_path_distance_m"] == 0.0 and same["path_distance_ratio"] is None
    with pytest.raises(ValueError, match="give the dataset too"):
        rollout_metrics(arrays, attrs, held_out=held_out)


def test_non_finite_values_become_null() -> None:
    time = np.arange(10) * 0.1
    e = np.full(10, 1e-3)
    e[-1] = np.nan
    m = rollout_metrics(*synthetic(time, e))
    assert m["final_position_error_m"] is None and m["success"] is False
    assert "NaN" not in format_json({"rollouts": [m]})


# --------------------------------------------------------------------------------------------
# real rollouts
# --------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def rollouts(sample_files, tmp_path_factory) -> dict[str, Path]:
    task = sample_files["katana_brick"]
    base = tmp_path_factory.mktemp("evaluation")
    out = {"none": base / "none-mixed.h5", "katana": base / "katana-push.h5"}
    assert run_cli(["reproduce", task["model"], "--robot", "none", "--scenario",
                    SCENARIOS / "mixed.toml", "--duration", "12", "-o", out["none"]]) == 0
    assert run_cli(["reproduce", task["model"], "--robot", "katana", "--scenario",
                    SCENARIOS / "push.toml", "--duration", "12", "-o", out["katana"]]) == 0
    return out


@pytest.fixture(scope="module")
def report(rollouts, sample_files) -> dict[str, Any]:
    return evaluate_rollouts([rollouts["none"], rollouts["katana"]],
                             sample_files["katana_brick"]["dataset"])


def test_report_of_real_rollouts_matches_the_schema_and_the_files(report, rollouts) -> None:
    validate(report)
    assert report["format"] == "dsmp-metrics" and report["format_version"] == 2
    assert [r["file"] for r in report["rollouts"]] == [str(rollouts["none"]),
                                                      str(rollouts["katana"])]
    for entry, path in zip(report["rollouts"], (rollouts["none"], rollouts["katana"]),
                           strict=True):
        _, attrs = read_rollout(path)
        applied = attrs["events"]
        assert len(entry["events"]) == len(applied) > 0
        assert [e["type"] for e in entry["events"]] == [e["type"] for e in applied]
        assert [e["applied_at_s"] for e in entry["events"]] == [e["applied_at"] for e in applied]
        s = attrs["summary"]
        # the loop stops at the first sample within tolerance after the last event: the same
        # tolerances give the same convergence time and final errors as its own summary
        assert entry["success"] is s["converged"] is True
        assert entry["converge_time_s"] == pytest.approx(s["converged_time_s"])
        assert entry["final_position_error_m"] == pytest.approx(s["final_position_error_m"])
        assert entry["joint_limits"]["violations"] == s["joint_limit_violations"]
        assert entry["qp"]["failures"] == s["qp_failures"]
        assert entry["motion"]["path_length_m"] > 0.1
        d = entry["dataset"]
        assert d["demos"] == 4
        assert d["path_distance_m"] == min(e["path_distance_m"] for e in d["per_demo"])
        assert d["compared_until_s"] == pytest.approx(entry["converge_time_s"])
        assert 0.0 < d["path_distance_m"] < 0.05 and 0.0 < d["orientation_distance_deg"] < 20
        assert 0.5 < d["duration_ratio"] < 3.0
        assert d["planar"] is False and d["swept_area_m2"] is None
        assert 0.0 <= d["direction_error"] <= 2.0
    none, katana = report["rollouts"]
    assert none["joint_limits"]["available"] is False
    assert "ideal end effector" in none["joint_limits"]["note"]
    assert none["qp"]["time_us"]["p99"] is None  # the ideal end effector runs no QP
    assert {e["type"] for e in none["events"]} == {"sensor_noise", "hold", "push", "joint_push",
                                                   "target_shift", "target_motion"}
    limits = katana["joint_limits"]
    assert limits["available"] is True and len(limits["joints"]) == 6
    assert limits["min_margin_rad"] == min(j["min_margin"] for j in limits["joints"]) > 0
    assert {j["unit"] for j in limits["joints"]} == {"rad"} and limits["min_margin_m"] is None
    _, attrs = read_rollout(rollouts["katana"])
    # the compiled loop times no QP on its own (the rollout's loop_step_us times the steps)
    assert katana["qp"]["timed_steps"] == 0 and katana["qp"]["time_us"]["p99"] is None
    assert attrs["summary"]["qp_time_us"]["p99"] is None and attrs["summary"]["loop_step_us"] > 0
    assert report["aggregate"]["count"] == 2 and report["aggregate"]["success_rate"] == 1.0


def test_the_solve_times_of_a_step_by_step_rollout_are_reported(sample_files, tmp_path) -> None:
    out = tmp_path / "osqp.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "katana",
                    "--qp-solver", "osqp", "--duration", "12", "-o", out]) == 0
    entry = evaluate_rollouts([out], sample_files["katana_brick"]["dataset"])["rollouts"][0]
    _, attrs = read_rollout(out)
    times = entry["qp"]["time_us"]
    assert entry["qp"]["timed_steps"] == attrs["summary"]["steps"]
    assert times["p99"] == pytest.approx(attrs["summary"]["qp_time_us"]["p99"])
    assert 0 < times["p50"] <= times["p90"] <= times["p99"] <= times["max"]


def test_json_is_byte_stable(report, rollouts, sample_files) -> None:
    again = evaluate_rollouts([rollouts["none"], rollouts["katana"]],
                              sample_files["katana_brick"]["dataset"])
    assert format_json(again) == format_json(report)
    assert format_csv(again) == format_csv(report)
    text = format_json(report)
    assert json.loads(text) == report and text.endswith("\n")


def test_table_and_csv(report, rollouts) -> None:
    table = format_table(report)
    lines = table.splitlines()
    assert lines[0] == "tolerances: 2.00 mm, 1.00 deg"
    assert lines[1].split()[:2] == ["file", "ok"]
    assert any(line.startswith(str(rollouts["katana"])) and " yes " in line for line in lines)
    assert "2 rollouts: 2 succeeded (100.0 %)" in table
    rows = list(csv.reader(io.StringIO(format_csv(report))))
    assert rows[0] == [*CSV_LEADING, *(c for c, _, _, _ in SCALAR_METRICS)]
    assert len(rows) == 3 and all(len(r) == len(rows[0]) for r in rows)
    col = rows[0].index("final_position_error_m")
    assert float(rows[2][col]) == report["rollouts"][1]["final_position_error_m"]
    assert rows[1][rows[0].index("qp.time_us.p99")] == ""  # None: an empty cell


def test_a_position_only_evaluation_without_dataset(rollouts) -> None:
    report = evaluate_rollouts([rollouts["katana"]], pos_tol=1e-4)
    validate(report)
    entry = report["rollouts"][0]
    assert entry["dataset"] is None and report["dataset"] is None
    assert entry["success"] is False and entry["converge_time_s"] is None  # 2 mm > 0.1 mm
    assert report["tolerances"]["position_m"] == 1e-4


def test_a_dataset_of_another_dimension_is_refused(rollouts, tmp_path) -> None:
    demo = tmp_path / "planar.csv"
    t = np.arange(0, 2, 0.01)
    demo.write_text("t,x,y\n" + "".join(f"{v:.2f},{0.3 * math.cos(v):.5f},"
                                        f"{0.2 * math.sin(v):.5f}\n" for v in t),
                    encoding="utf-8")
    planar = tmp_path / "planar.h5"
    assert run_cli(["ingest", demo, "--length-unit", "m", "-o", planar]) == 0
    with pytest.raises(DsmpError, match="2-D positions") as err:
        evaluate_rollouts([rollouts["none"]], planar)
    assert err.value.path == str(planar) and str(planar) in str(err.value)


def test_files_that_are_not_rollouts_are_refused(rollouts, sample_files, tmp_path) -> None:
    dataset = sample_files["katana_brick"]["dataset"]
    with pytest.raises(DsmpError, match="dsmp-dataset file, not a rollout") as err:
        evaluate_rollouts([rollouts["none"], dataset])
    assert err.value.path == str(dataset)
    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(DsmpError, match="not a dsmp file") as err:
        evaluate_rollouts([plain])
    assert err.value.path == str(plain)
    with pytest.raises(DsmpError, match="no such file"):
        evaluate_rollouts([tmp_path / "missing.h5"])


def test_a_robot_that_cannot_be_loaded_skips_the_margins(rollouts, tmp_path) -> None:
    moved = tmp_path / "moved-urdf.h5"
    shutil.copy(rollouts["katana"], moved)
    with h5py.File(moved, "r+") as f:
        f.attrs["robot"] = "gone/arm.urdf"
    report = evaluate_rollouts([moved])
    validate(report)
    limits = report["rollouts"][0]["joint_limits"]
    assert limits["available"] is False and limits["min_margin_rad"] is None
    assert "not opened" in limits["note"]  # a path in the file is never followed
    report = evaluate_rollouts([moved], robot_urdf=str(tmp_path / "gone.urdf"))
    assert "could not be loaded" in report["rollouts"][0]["joint_limits"]["note"]


def test_a_urdf_path_in_a_rollout_is_opened_only_when_the_user_gives_it(rollouts,
                                                                        tmp_path) -> None:
    """A rollout file could name any path as its robot: evaluate does not open it."""
    from dsmp.robots import load_robot

    urdf = load_robot("katana").urdf
    crafted = tmp_path / "crafted.h5"
    shutil.copy(rollouts["katana"], crafted)
    with h5py.File(crafted, "r+") as f:
        f.attrs["robot"] = urdf  # a real, parseable URDF: still not opened on the file's word
    limits = evaluate_rollouts([crafted])["rollouts"][0]["joint_limits"]
    assert limits["available"] is False and "--robot-urdf" in limits["note"]
    limits = evaluate_rollouts([crafted], robot_urdf=urdf)["rollouts"][0]["joint_limits"]
    assert limits["available"] is True and limits["min_margin_rad"] is not None


def test_a_prismatic_joint_of_a_urdf_arm_is_reported_in_metres(sample_files, tmp_path) -> None:
    """TIAGo's torso (a prismatic joint along z, Pinocchio's ``JointModelPZ``) from its URDF:
    its margin in m, apart from the revolute joints' in rad, and a push of it sized in m."""
    from dsmp.robots.registry import example_robot_data_file

    urdf = example_robot_data_file("tiago_description/robots/tiago_no_hand.urdf")
    scenario = tmp_path / "torso.toml"
    scenario.write_text('[[event]]\ntype = "joint_push"\ntime = 0.2\n'
                        'joint = "torso_lift_joint"\ndelta = 0.02\n')
    out = tmp_path / "r.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", urdf,
                    "--ee-frame", "arm_tool_link", "--target-pose", "auto", "--scenario",
                    scenario, "--duration", "0.5", "-o", out]) == 0
    metrics = tmp_path / "metrics.json"
    assert run_cli(["evaluate", out, "--robot-urdf", urdf, "-o", metrics]) == 0
    entry = json.loads(metrics.read_text())["rollouts"][0]
    limits = entry["joint_limits"]
    units = {j["name"]: j["unit"] for j in limits["joints"]}
    assert units["torso_lift_joint"] == "m" and units["arm_1_joint"] == "rad"
    assert limits["min_margin_m_joint"] == "torso_lift_joint"
    assert limits["min_margin_joint"] != "torso_lift_joint"
    assert [e["size"] for e in entry["events"]] == [{"delta_m": 0.02}]
    assert run_cli(["validate", out, metrics]) == 0


def test_the_table_says_why_joint_margins_are_missing_once_per_reason() -> None:
    """A rollout on a URDF path evaluated without ``--robot-urdf`` shows ``-`` for its margin:
    the table says why, once for all such rollouts; the ideal end effector needs no note."""
    from dsmp.evaluation import evaluate_rollouts, format_table

    time = np.arange(11) * 0.1
    arrays, attrs = synthetic(time, np.linspace(0.1, 0.0, 11))
    urdf = {**attrs, "robot": "arms/tiago.urdf"}
    report = evaluate_rollouts([(f"r{i}.h5", arrays, urdf) for i in range(2)])
    notes = [line for line in format_table(report).splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and notes[0].startswith("note: 2 rollouts: robot 'arms/tiago.urdf'")
    assert "--robot-urdf" in notes[0]
    assert "note:" not in format_table(evaluate_rollouts([("r.h5", arrays, attrs)]))
