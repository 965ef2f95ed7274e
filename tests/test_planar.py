"""A planar (x, y) task reproduced as a 3-D one: on the ideal end effector on its plane, on
an arm with the plane embedded in 3-D (z held by ``z_dot = -k z``), evaluated and plotted in
2-D; ``MotionLearner`` on (N, 2) arrays."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import run_captured

from dsmp.formats.rollout import read_rollout


def s_curves(n: int = 3, duration: float = 3.0, dt: float = 0.02) -> list[np.ndarray]:
    """Synthetic S-shaped reaches to the origin in the plane (m), min-jerk timed."""
    s = np.arange(0.0, duration + 1e-9, dt) / duration
    u = 10 * s**3 - 15 * s**4 + 6 * s**5
    return [np.c_[0.25 * (1 - u) * (1 + 0.03 * k),
                  (0.08 * np.sin(2 * math.pi * u) + 0.01 * k) * (1 - u)] for k in range(n)]


@pytest.fixture(scope="module")
def planar_model(tmp_path_factory):
    folder = tmp_path_factory.mktemp("planar")
    csvs = []
    for k, curve in enumerate(s_curves()):
        path = folder / f"s{k}.csv"
        path.write_text("t,x,y\n" + "".join(f"{i * 0.02:.3f},{x:.6f},{y:.6f}\n"
                                           for i, (x, y) in enumerate(curve)))
        csvs.append(path)
    from conftest import run_cli

    assert run_cli(["ingest", *csvs, "--length-unit", "m", "-o", folder / "ds.h5"]) == 0
    assert run_cli(["fit", folder / "ds.h5", "--seed", "1", "-o", folder / "m.h5"]) == 0
    return folder


def test_planar_task_on_the_ideal_end_effector(planar_model, capsys) -> None:
    """``--robot none``: no --position-only needed, converges on the plane z = 0, and
    evaluate and plot compare the rollout with the 2-D demonstrations."""
    out = planar_model / "none.h5"
    code, _, err = run_captured(["reproduce", planar_model / "m.h5", "--robot", "none",
                                 "-o", out], capsys)
    assert code == 0, err
    arrays, attrs = read_rollout(out)
    assert attrs["planar"] is True and attrs["summary"]["converged"]
    assert np.max(np.abs(arrays["rel_position"][:, 2])) < 1e-9
    code, stdout, err = run_captured(["evaluate", out, "--dataset", planar_model / "ds.h5",
                                      "--format", "json"], capsys)
    assert code == 0, err
    block = json.loads(stdout)["rollouts"][0]["dataset"]
    assert block["planar"] is True and block["swept_area_m2"] < 5e-3
    assert block["velocity_rmse_m_s"] < 0.05
    code, _, err = run_captured(["plot", out, "--dataset", planar_model / "ds.h5", "-o",
                                 planar_model / "fig"], capsys)
    assert code == 0, err
    assert list((planar_model / "fig").glob("*.png"))


def test_planar_task_on_an_arm_stays_on_its_plane(planar_model, capsys) -> None:
    """On the UR5 with ``--target-pose auto`` (a horizontal plane through the target): the
    hand converges and leaves the plane by under a millimetre."""
    out = planar_model / "ur5.h5"
    code, _, err = run_captured(["reproduce", planar_model / "m.h5", "--robot", "ur5",
                                 "--target-pose", "auto", "-o", out], capsys)
    assert code == 0, err
    arrays, attrs = read_rollout(out)
    assert attrs["summary"]["converged"] and attrs["summary"]["joint_limit_violations"] == 0
    assert np.max(np.abs(arrays["rel_position"][:, 2])) < 1e-3
    note = next(line for line in err.splitlines() if line.startswith("target pose (auto)"))
    assert [float(v) for v in note.split(": ")[1].split(",")][3:] == [1.0, 0.0, 0.0, 0.0]


def test_lifted_field_compiled_equals_the_definition(planar_model) -> None:
    """The compiled step's lift equals the NumPy one: ``[f(x, y); -k z]``."""
    from dsmp.formats.model import read_model
    from dsmp.policy import PLANAR_RATE
    from dsmp.sim.loop import CompiledTask, task_reference

    policy = read_model(planar_model / "m.h5")
    task = CompiledTask(policy.position, None, None)
    ident, zero = np.array([1.0, 0, 0, 0]), np.zeros(3)
    for p in ([0.2, 0.05, 0.03], [0.1, -0.02, -0.1], [0.0, 0.0, 0.0]):
        p = np.array(p)
        fast = task(p, p, ident, zero, ident, zero, zero, ident, False, False, 0.0)
        ref = task_reference(policy.position, None, p, p, ident, zero, ident, zero, zero,
                             ident, False, False, 0.0)
        assert np.allclose(fast[0], ref[0], atol=1e-9) and np.allclose(fast[2], ref[2])
        assert fast[0][2] == pytest.approx(-PLANAR_RATE * p[2])
        assert np.allclose(fast[0][:2], policy.position.velocity(p[:2]), atol=1e-9)


def test_motion_learner_takes_planar_arrays() -> None:
    import dsmp

    learner = dsmp.MotionLearner(seed=1).fit(s_curves(), dt=0.02)
    assert learner.model_.position.dim == 2
    v = learner.predict(np.array([[0.2, 0.0], [0.1, 0.05]]))
    assert v.shape == (2, 2) and v[0, 0] < 0  # towards the target at the origin
    with pytest.raises(ValueError, match="planar"):
        learner.predict(np.zeros((1, 3)))


def test_a_position_only_rollout_is_shown_without_an_orientation(planar_model, capsys,
                                                                  monkeypatch) -> None:
    """Its orientation was never controlled: the timeline has the position panel alone and
    the report states the position tolerance alone."""
    from dsmp import plot

    out = planar_model / "alone.h5"
    assert run_captured(["reproduce", planar_model / "m.h5", "--robot", "none", "-o", out],
                        capsys)[0] == 0
    arrays, attrs = read_rollout(out)
    assert attrs["position_only"] is True
    figures = []
    real = plot.save_figure
    monkeypatch.setattr(plot, "save_figure",
                        lambda fig, path: (figures.append(fig), real(fig, path))[1])
    plot.plot_timeline(arrays, attrs, planar_model / "alone_timeline.png")
    assert [ax.get_ylabel() for ax in figures[0].axes] == ["position error (mm)"]
    folder = planar_model / "alone"
    folder.mkdir()
    assert run_captured(["evaluate", out, "-o", folder / "metrics.json"], capsys)[0] == 0
    assert run_captured(["report", folder, "-o", planar_model / "alone.html"], capsys)[0] == 0
    text = (planar_model / "alone.html").read_text()
    assert "rollouts within 2 mm." in text and " deg." not in text.split("rollouts within")[1][:30]
    code, shown, _ = run_captured(["inspect", out], capsys)
    assert code == 0 and "position only" in shown and " deg;" not in shown, shown
