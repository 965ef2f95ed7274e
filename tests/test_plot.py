"""Figures (dsmp.plot): every PNG decodes, has the fixed size and is not blank; events are
marked; bad input is refused clearly; files are written atomically and deterministically."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_cli
from matplotlib.image import imread

from dsmp import plot
from dsmp.formats.dataset import Dataset, read_dataset
from dsmp.formats.model import read_model
from dsmp.formats.rollout import read_rollout
from dsmp.learn.fit import FitOptions, fit_policy
from dsmp.policy import Policy
from dsmp.region import scaled_box, scaled_box_samples
from dsmp.robots import load_robot
from dsmp.sim.kinematics import ArmKinematics

SCENARIOS = ROOT / "sample_data" / "scenarios"
BLANK_STD = 0.03  # pixel std (RGB in [0, 1]) a figure must exceed; a white canvas has 0
MIN_COLOURED = 0.002  # fraction of coloured pixels; axes, text and grey lines have none


def coloured_fraction(path: Path) -> float:
    """Share of pixels with visible chroma (max - min channel > 0.15)."""
    rgb = np.asarray(imread(path), float)[..., :3]
    return float(np.mean(rgb.max(axis=-1) - rgb.min(axis=-1) > 0.15))


def check_png(path: Path) -> None:
    width, height, std = plot.png_stats(path)
    assert (width, height) == (plot.WIDTH_PX, plot.HEIGHT_PX)
    assert std > BLANK_STD, f"{path.name} looks blank (std {std:.4f})"
    assert coloured_fraction(path) > MIN_COLOURED, f"{path.name} has no coloured content"


@pytest.fixture(scope="module")
def katana(sample_files) -> tuple[Dataset, Policy]:
    files = sample_files["katana_brick"]
    return read_dataset(files["dataset"]), read_model(files["model"])


@pytest.fixture(scope="module")
def rollouts(sample_files, tmp_path_factory) -> dict[str, tuple[dict, dict]]:
    """An ideal-end-effector rollout of every event type (cut at 2.5 s: the spans of
    sensor_noise and target_motion are clipped) and a short KATANA rollout."""
    out = tmp_path_factory.mktemp("plot-rollouts")
    model = sample_files["katana_brick"]["model"]
    assert run_cli(["reproduce", model, "--robot", "none", "--scenario", SCENARIOS / "mixed.toml",
                    "--duration", "2.5", "-o", out / "mixed.h5"]) == 0
    assert run_cli(["reproduce", model, "--robot", "katana", "--scenario",
                    SCENARIOS / "push.toml", "--duration", "1", "-o", out / "katana.h5"]) == 0
    return {"mixed": read_rollout(out / "mixed.h5"), "katana": read_rollout(out / "katana.h5")}


@pytest.fixture(scope="module")
def axis_angle_policy(katana) -> Policy:
    dataset, _ = katana
    return fit_policy(dataset, FitOptions(components=3, orientation="axis-angle",
                                          which="orientation", seed=1))


@pytest.fixture(scope="module")
def planar(katana) -> tuple[Dataset, Policy]:
    """The KATANA demonstrations' x and y only: a 2-D dataset and its position DS."""
    dataset, _ = katana
    demos = [replace(d, position=d.position[:, :2], velocity=d.velocity[:, :2])
             for d in dataset.demos]
    flat = Dataset(demos=demos, position_dim=2, has_orientation=False, provenance={})
    return flat, fit_policy(flat, FitOptions(components=4, which="position", seed=1))


def test_blank_canvas_fails_the_checks(tmp_path: Path) -> None:
    white = plot.save_figure(plot.new_figure(), tmp_path / "white.png")
    width, height, std = plot.png_stats(white)
    assert (width, height) == (plot.WIDTH_PX, plot.HEIGHT_PX)
    assert std < BLANK_STD
    fig = plot.new_figure()
    fig.subplots(2, 2)  # empty axes: structure but no data
    empty = plot.save_figure(fig, tmp_path / "empty.png")
    assert coloured_fraction(empty) < MIN_COLOURED


@pytest.mark.parametrize("n_rollouts", [0, 2])
def test_paths_3d(katana, rollouts, tmp_path: Path, n_rollouts: int) -> None:
    dataset, _ = katana
    chosen = [rollouts["mixed"], rollouts["katana"]][:n_rollouts]
    out = plot.plot_paths_3d(dataset, chosen, tmp_path / "paths.png")
    assert out == tmp_path / "paths.png"
    check_png(out)


def test_paths_3d_of_planar_demonstrations(planar, tmp_path: Path) -> None:
    check_png(plot.plot_paths_3d(planar[0], [], tmp_path / "paths2d.png"))


@pytest.mark.parametrize("system", ["position", "orientation"])
def test_phase_cartesian_and_rotvec(katana, tmp_path: Path, system: str) -> None:
    dataset, policy = katana
    check_png(plot.plot_phase(dataset, policy, tmp_path / f"{system}.png", system=system))


def test_phase_axis_angle_and_planar(katana, axis_angle_policy, planar, tmp_path: Path) -> None:
    assert axis_angle_policy.orientation.representation == "axis-angle"
    check_png(plot.plot_phase(katana[0], axis_angle_policy, tmp_path / "aa.png",
                              system="orientation"))
    check_png(plot.plot_phase(planar[0], planar[1], tmp_path / "xy.png"))


def test_phase_refuses_a_missing_system(katana, axis_angle_policy, tmp_path: Path) -> None:
    dataset, policy = katana
    position_only = Policy(position=policy.position, orientation=None)
    with pytest.raises(ValueError, match="no orientation DS"):
        plot.plot_phase(dataset, position_only, tmp_path / "x.png", system="orientation")
    with pytest.raises(ValueError, match="no position DS"):
        plot.plot_phase(dataset, axis_angle_policy, tmp_path / "x.png", system="position")
    with pytest.raises(ValueError, match="unknown system 'wrist'"):
        plot.plot_phase(dataset, policy, tmp_path / "x.png", system="wrist")
    no_orientation = Dataset(demos=[replace(d, axis_angle=None) for d in dataset.demos],
                             position_dim=3, has_orientation=False, provenance={})
    with pytest.raises(ValueError, match="no axis_angle data"):
        plot.plot_phase(no_orientation, axis_angle_policy, tmp_path / "x.png",
                        system="orientation")
    assert not list(tmp_path.iterdir())


def test_streamlines(katana, planar, tmp_path: Path) -> None:
    dataset, policy = katana
    check_png(plot.plot_streamlines(policy, tmp_path / "s3.png", dataset=dataset))
    check_png(plot.plot_streamlines(planar[1], tmp_path / "s2.png", factor=1.5))
    with pytest.raises(ValueError, match="factor"):
        plot.plot_streamlines(policy, tmp_path / "bad.png", factor=0.0)


def test_region_box_is_the_one_region_samples() -> None:
    box = np.array([[-0.3, -0.2, 0.1], [0.1, 0.0, 0.1]])  # the last extent is degenerate
    scaled = scaled_box(box, 2.0)
    samples = scaled_box_samples(box, 2.0, 20000, np.random.default_rng(0))
    assert np.all(samples >= scaled[0] - 1e-12) and np.all(samples <= scaled[1] + 1e-12)
    np.testing.assert_allclose(samples.min(axis=0)[:2], scaled[0, :2], atol=1e-3)
    np.testing.assert_allclose(samples.max(axis=0)[:2], scaled[1, :2], atol=1e-3)


def test_joints(rollouts, tmp_path: Path) -> None:
    arrays, attrs = rollouts["katana"]
    kin = ArmKinematics(load_robot("katana"))
    check_png(plot.plot_joints(arrays, attrs, kin.joints, tmp_path / "j.png",
                               joint_names=kin.joint_names, theta=kin.theta))
    check_png(plot.plot_joints(arrays, attrs, None, tmp_path / "nolimits.png"))
    with pytest.raises(ValueError, match="7 joint names for 6 joints"):
        plot.plot_joints(arrays, attrs, kin.joints, tmp_path / "x.png", joint_names=["a"] * 7)
    four = ArmKinematics(load_robot("hoap3-arm"))
    with pytest.raises(ValueError, match="not of the same robot"):
        plot.plot_joints(arrays, attrs, four.joints, tmp_path / "x.png")


def test_joints_refuse_the_ideal_end_effector(rollouts, tmp_path: Path) -> None:
    arrays, attrs = rollouts["mixed"]
    with pytest.raises(ValueError, match=r"robot 'none'.*no joints"):
        plot.plot_joints(arrays, attrs, None, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_timeline_marks_every_applied_event(rollouts, tmp_path: Path) -> None:
    arrays, attrs = rollouts["mixed"]
    events = attrs["events"]
    assert {e["type"] for e in events} == {"sensor_noise", "hold", "push", "joint_push",
                                           "target_shift", "target_motion"}
    result = plot.plot_timeline(arrays, attrs, tmp_path / "t.png")
    assert result.path == tmp_path / "t.png"
    check_png(result.path)
    assert len(result.marks) == len(events)
    assert [m.type for m in result.marks] == [e["type"] for e in events]
    t_end = float(arrays["time"][-1])
    for mark, event in zip(result.marks, events, strict=True):
        assert mark.start == pytest.approx(event["applied_at"])
        assert mark.is_span == ("duration" in event)
        if mark.is_span:
            assert mark.end == pytest.approx(min(event["applied_at"] + event["duration"], t_end))
    noise = next(m for m in result.marks if m.type == "sensor_noise")
    assert t_end < 3.5 and noise.end == pytest.approx(t_end)  # clipped to the rollout
    assert plot.event_marks(attrs, t_end) == result.marks
    linear = plot.plot_timeline(arrays, attrs, tmp_path / "lin.png", log=False,
                                position_tolerance=0.01)
    check_png(linear.path)


def test_timeline_without_events(rollouts, tmp_path: Path) -> None:
    arrays, attrs = rollouts["mixed"]
    result = plot.plot_timeline(arrays, {**attrs, "events": []}, tmp_path / "t.png")
    assert result.marks == ()
    check_png(result.path)


def test_output_is_deterministic(rollouts, tmp_path: Path) -> None:
    arrays, attrs = rollouts["mixed"]
    a = plot.plot_timeline(arrays, attrs, tmp_path / "a.png").path
    b = plot.plot_timeline(arrays, attrs, tmp_path / "b.png").path
    assert a.read_bytes() == b.read_bytes()


def test_failed_write_leaves_no_temporary_and_keeps_the_old_file(tmp_path: Path) -> None:
    out = tmp_path / "fig.png"
    out.write_bytes(b"old")
    fig = plot.new_figure()
    fig.add_subplot().plot([0, 1], [0, 1])

    def broken(target, **kwargs):
        Path(target).write_bytes(b"partial")
        raise RuntimeError("disk full")

    fig.savefig = broken  # type: ignore[method-assign]
    with pytest.raises(RuntimeError, match="disk full"):
        plot.save_figure(fig, out)
    assert out.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png"]


def test_importing_the_module_leaves_pyplot_alone() -> None:
    code = ("import sys, dsmp.plot; "
            "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_figures_explain_themselves() -> None:
    """Axis labels carry units, events their size, legends short robot names."""
    from dsmp.plot import STATE_UNITS, event_size
    from dsmp.robots.registry import robot_label

    assert event_size({"type": "push", "displacement": [0.03, 0.0, -0.04],
                       "rotation": [0.0, 0.0, 0.3]}) == "50 mm 17 deg"
    assert event_size({"type": "joint_push", "delta": 0.15}) == "+0.15 rad"
    assert event_size({"type": "joint_push", "delta": -0.3, "unit": "m"}) == "-0.3 m"  # its way
    assert event_size({"type": "hold", "duration": 0.4}) == "0.4 s"
    assert event_size({"type": "target_motion", "velocity": [0.02, 0, 0]}) == "20 mm/s"
    assert event_size({"type": "push"}) == ""
    assert robot_label("/some/where/xarm7.urdf") == "xarm7" and robot_label("ur5") == "ur5"
    from dsmp.plot import rollout_label

    assert rollout_label(0, {"robot": "none"}) == ("reproduction 1: unperturbed, ideal end "
                                                    "effector", False)
    assert rollout_label(2, {"robot": "katana", "scenario": {"name": "push"}}) == \
        ("reproduction 3: push, katana", False)
    assert STATE_UNITS["cartesian"] == ["m"] * 3 and STATE_UNITS["rotvec"] == ["rad"] * 3


def test_a_sweep_summary_tells_outcomes_apart(tmp_path) -> None:
    from dsmp.plot import HEIGHT_PX, WIDTH_PX, plot_sweep_summary, png_stats

    def attrs(outcome: str, p_err: float, r_err: float) -> dict:
        return {"robot": "/x/arm.urdf", "position_tolerance": 0.002,
                "orientation_tolerance": 0.0175,
                "summary": {"outcome": outcome, "converged": outcome == "converged",
                            "final_position_error_m": p_err,
                            "final_orientation_error_deg": r_err}}

    rollouts = [(f"r{i}", attrs("converged", 0.0015, 0.3)) for i in range(5)]
    rollouts += [("r5", attrs("joint_stop", 0.12, 40.0)), ("r6", attrs("timeout", 0.01, 2.0))]
    out = plot_sweep_summary(rollouts, tmp_path / "sweep_summary.png")
    width, height, std = png_stats(out)
    assert (width, height) == (WIDTH_PX, HEIGHT_PX) and std > 0.03


def test_log_axes_label_their_ticks_as_plain_numbers() -> None:
    """Mathtext is off in the figures (names holding '$' are drawn as they are), so log
    ticks must not be matplotlib's default mathtext labels ('$\\mathdefault{10^{-1}}$')."""
    from dsmp.plot import _plain_log_ticks, _style, new_figure

    with _style():
        fig = new_figure()
        ax = fig.add_subplot()
        ax.plot([1e-3, 1.0], [1e-2, 1e2])
        ax.set_xscale("log")
        ax.set_yscale("log")
        _plain_log_ticks(ax.xaxis)
        _plain_log_ticks(ax.yaxis)
        fig.canvas.draw()
        labels = [t.get_text() for t in ax.get_xticklabels() + ax.get_yticklabels()]
    assert "0.01" in labels and "100" in labels
    assert not any("$" in text for text in labels), labels


def test_a_sweep_summary_axis_has_ticks_to_read_its_points_by() -> None:
    """Final errors within a decade (1.3-2 mm against a 2 mm tolerance) still get labelled
    ticks: the axis spans a third to three times the tolerance, and its 2s and 5s are labelled."""
    import matplotlib.pyplot as plt

    from dsmp.plot import _log_span, _plain_log_ticks

    low, high = _log_span([1.28, 2.0], 2.0)
    assert low <= 2.0 / 3.0 and high >= 6.0
    fig, ax = plt.subplots()
    ax.set_xscale("log")
    ax.set_xlim(low, high)
    _plain_log_ticks(ax.xaxis, label_2_and_5=True)
    fig.canvas.draw()
    shown = [t.get_text() for t in ax.xaxis.get_majorticklabels() + ax.xaxis.get_minorticklabels()
             if t.get_text() and low <= t.get_position()[0] <= high]
    plt.close(fig)
    assert {"1", "2", "5"} <= set(shown), shown


def test_a_urdf_path_is_shown_by_its_file_stem_in_the_report_table() -> None:
    """Where people read it, a robot given as a URDF path is its file's stem: the whole path
    would be cut off in a title and show the folders of the machine it ran on."""
    from dsmp.report import metrics_table

    table = metrics_table({"rollouts": [{"file": "r.h5", "robot": "/home/me/arms/tiago.urdf",
                                         "success": True}]})
    assert "tiago" in table and "/home/me" not in table


def test_counts_read_as_english() -> None:
    from dsmp.validation import counted

    assert counted(1, "demonstration") == "1 demonstration"
    assert counted(0, "figure") == "0 figures" and counted(3, "sample") == "3 samples"


def test_orientation_only_task_draws_its_phase_plot(tmp_path: Path) -> None:
    """A task recorded as t,qw,qx,qy,qz: with the dataset and the model its orientation phase
    plot is drawn (alone, either file is one error line: tests/bad_inputs/commands/plots.toml);
    the report embeds it, and the page passes the PNG check."""
    good = ROOT / "tests" / "bad_inputs" / "good"
    out = tmp_path / "figs"
    assert run_cli(["plot", "--dataset", good / "orientation_dataset.h5", "--model",
                    good / "orientation_model.h5", "-o", out]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["phase_orientation.png"]
    check_png(out / "phase_orientation.png")
    assert run_cli(["report", out, "-o", tmp_path / "report.html"]) == 0
    assert "phase_orientation.png" in (tmp_path / "report.html").read_text()
