"""``dsmp.MotionLearner``: fitting from arrays in scikit-learn's style is ``ingest`` + ``fit``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli
from sklearn.base import clone

import dsmp
from dsmp.errors import DsmpError
from dsmp.formats.model import read_model
from dsmp.rotations import quat_multiply


def demonstrations(n: int = 3, samples: int = 120) -> list[np.ndarray]:
    """Smooth reaches (rest to rest) from nearby starts to one goal, turning about z."""
    out = []
    for i in range(n):
        s = np.linspace(0.0, 1.0, samples)[:, None]
        blend = 3 * s**2 - 2 * s**3
        start = np.array([0.5, 0.2 + 0.03 * i, 0.3])
        goal = np.array([0.4, -0.1, 0.1])
        angle = 0.6 * (1.0 - blend[:, 0]) + 0.1 * i * (1.0 - blend[:, 0])
        quat = np.stack([np.cos(angle / 2), 0 * angle, 0 * angle, np.sin(angle / 2)], axis=1)
        out.append(np.hstack([start + (goal - start) * blend, quat]))
    return out


def test_the_learner_is_ingest_plus_fit(tmp_path: Path) -> None:
    """The same arrays through CSV files and the CLI give the same mixtures; predict is the
    policy's world-frame linear velocity; save writes a model the CLI's readers take."""
    demos = demonstrations()
    learner = dsmp.MotionLearner(components=3, seed=1).fit(demos, dt=0.01)
    csvs = []
    for i, demo in enumerate(demos):
        path = tmp_path / f"demo_{i}.csv"
        rows = [f"{k * 0.01!r},{','.join(repr(float(v)) for v in row)}"
                for k, row in enumerate(demo)]
        path.write_text("t,x,y,z,qw,qx,qy,qz\n" + "\n".join(rows) + "\n")
        csvs.append(path)
    assert run_cli(["ingest", *csvs, "-o", tmp_path / "dataset.h5"]) == 0
    assert run_cli(["fit", tmp_path / "dataset.h5", "--components", "3", "--seed", "1",
                    "-o", tmp_path / "model.h5"]) == 0
    cli_model = read_model(tmp_path / "model.h5")
    for mine, theirs in zip(learner.model_.systems, cli_model.systems, strict=True):
        assert np.allclose(mine.gmr.means, theirs.gmr.means, atol=1e-9)
        assert np.allclose(mine.gmr.covariances, theirs.gmr.covariances, atol=1e-9)

    points = np.array([[0.5, 0.2, 0.3], [0.45, 0.05, 0.2], [0.4, -0.1, 0.1]])
    v = learner.predict(points)
    assert v.shape == (3, 3) and np.allclose(v[-1], 0.0, atol=1e-9)  # still at the target
    policy = dsmp.load_policy(tmp_path / "model.h5")
    for p, expected in zip(points, v, strict=True):
        policy.reset()
        assert np.allclose(policy.twist(p, policy.target_quaternion).linear, expected,
                           atol=1e-6)
    # poses: the whole twist, the orientation's part turning the hand towards the target's
    away = np.array([np.cos(0.2), 0.0, 0.0, np.sin(0.2)])  # 0.4 rad about z
    target_q = policy.target_quaternion
    poses = np.column_stack([points, np.tile(target_q, (3, 1))])
    poses[0, 3:] = quat_multiply(away, target_q)
    twist = learner.predict(poses)
    assert twist.shape == (3, 6)
    assert np.allclose(twist[:, :3], v, atol=1e-6)  # the same linear part
    policy.reset()
    assert np.allclose(policy.twist(poses[0, :3], poses[0, 3:]).angular, twist[0, 3:],
                       atol=1e-9)
    assert np.linalg.norm(twist[0, 3:]) > 1e-3
    with pytest.raises(ValueError, match="poses"):
        learner.predict(np.zeros((2, 5)))
    learner.save(tmp_path / "learned.h5")
    assert run_cli(["validate", tmp_path / "learned.h5"]) == 0
    before = (tmp_path / "learned.h5").read_bytes()
    with pytest.raises(DsmpError, match="exists"):  # as every other save: only with force
        learner.save(tmp_path / "learned.h5")
    assert (tmp_path / "learned.h5").read_bytes() == before
    learner.save(tmp_path / "learned.h5", force=True)


def test_the_learner_is_a_scikit_learn_estimator() -> None:
    learner = dsmp.MotionLearner(components=2, seed=3)
    twin = clone(learner)
    assert twin.get_params() == learner.get_params()
    assert twin.set_params(seed=4).get_params()["seed"] == 4
    with pytest.raises(ValueError, match="not fitted"):
        learner.predict([[0.0, 0.0, 0.0]])


@pytest.mark.parametrize(("demos", "kwargs", "message"), [
    ([np.zeros((10, 4))], {"dt": 0.01}, "shape"),
    ([np.full((10, 3), np.nan)], {"dt": 0.01}, "NaN"),
    ([np.zeros((10, 3))], {}, "sample times"),
    ([np.zeros((10, 3))], {"t": [np.zeros(10)]}, "increasing"),
    ([np.hstack([np.zeros((10, 3)), np.full((10, 4), 0.9)])], {"dt": 0.01}, "not unit"),
    ([], {"dt": 0.01}, "no demonstrations"),
])
def test_bad_arrays_are_one_clear_error(demos: list[np.ndarray], kwargs: dict[str, object],
                                        message: str) -> None:
    with pytest.raises(DsmpError, match=message):
        dsmp.MotionLearner().fit(demos, **kwargs)
