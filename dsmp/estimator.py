"""Fitting from arrays, in scikit-learn's style: the whole ``ingest`` + ``fit`` on NumPy data.

.. code-block:: python

    import dsmp

    learner = dsmp.MotionLearner(components="auto", seed=0)
    learner.fit(demos, dt=0.01)        # demos: list of (N_i, 3) or (N_i, 7) arrays
    v = learner.predict(positions)     # (M, 3) m/s, the position DS towards the target
    learner.save("model.h5")           # the same file as dsmp fit writes
    policy = learner.policy_           # dsmp.Policy: twist(p, q), for one's own loop

Each demonstration is one array of rows ``[x, y, z]`` (metres) or ``[x, y, z, qw, qx, qy,
qz]`` (a unit quaternion, scalar first), in the robot's base frame, sampled at the times
``t[i]`` (seconds) or every ``dt`` seconds; its last pose is its target, as for a CSV without
target columns.  The steps and their defaults are those of ``dsmp ingest`` and ``dsmp fit``
(velocities by local polynomials, motionless head trimmed, the DS fitted and certified);
``get_params``/``set_params`` and :func:`sklearn.base.clone` work as for any estimator.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator

from dsmp.errors import DsmpError
from dsmp.formats.demo_csv import LENGTH_UNITS
from dsmp.rotations import Array, quat_to_matrix
from dsmp.validation import (
    MAX_STATE,
    UNIT_TOLERANCE,
    Interval,
    InvalidArgument,
    check_number,
    in_api_words,
    python_words,
)


class MotionLearner(BaseEstimator):  # type: ignore[misc]
    """Learn the position (and orientation) DS of a task from demonstration arrays.

    ``length_unit``: the unit of the arrays' positions (``m``, ``cm``, ``mm``), converted to
    metres.  Data no arm's end effector can produce (a motion tens of metres long, speeds of
    km/s: typically millimetres read as metres) are refused, naming the fix, as ``dsmp
    ingest`` does, unless ``allow_implausible``."""

    def __init__(self, components: int | str = "auto", stability: str = "auto",
                 orientation_coupling: str = "progress", reg_covar: float = 1e-3,
                 samples_per_demo: int = 200, seed: int = 0, window: float = 0.15,
                 order: int = 2, trim: str = "head", length_unit: str = "m",
                 allow_implausible: bool = False) -> None:
        self.components = components
        self.stability = stability
        self.orientation_coupling = orientation_coupling
        self.reg_covar = reg_covar
        self.samples_per_demo = samples_per_demo
        self.seed = seed
        self.window = window
        self.order = order
        self.trim = trim
        self.length_unit = length_unit
        self.allow_implausible = allow_implausible
        self._check_params()

    def _check_params(self) -> None:
        """The parameters by ``dsmp ingest``'s and ``dsmp fit``'s rules (their declarations,
        :mod:`dsmp.pipeline.parameters`), named as here."""
        from dsmp.pipeline.parameters import FIT, INGEST

        FIT.check({k: getattr(self, k) for k in ("components", "stability",
                                                 "orientation_coupling", "reg_covar",
                                                 "samples_per_demo", "seed")})
        if self.samples_per_demo == 1:
            raise InvalidArgument("samples_per_demo: 1; give 0 (all) or at least 2")
        INGEST.check({k: getattr(self, k) for k in ("window", "order", "trim", "length_unit",
                                                    "allow_implausible")})

    @python_words
    def fit(self, X: Sequence[Array], y: None = None, t: Sequence[Array] | None = None,
            dt: float | None = None) -> MotionLearner:
        """Fit on demonstrations ``X`` sampled at times ``t`` (one vector per demo) or every
        ``dt`` seconds; sets ``model_`` (the fitted model), ``policy_`` and ``dataset_``."""
        from dsmp.api import Policy
        from dsmp.demonstrations import (
            IngestOptions,
            check_consistent,
            check_plausible,
            process_demonstrations,
        )
        from dsmp.formats.dataset import Dataset
        from dsmp.learn.fit import fit_options, fit_policy

        self._check_params()  # again: set_params does not pass through __init__
        raws = _raw_demonstrations(X, t, dt)
        for raw in raws:
            raw.position *= LENGTH_UNITS[self.length_unit]
        options = IngestOptions(window=float(self.window), order=int(self.order),
                                trim=str(self.trim))
        try:  # ingest's checks, worded with its flags and naming the 'file': say it of X
            if not self.allow_implausible:
                check_plausible(raws, self.length_unit)
            check_consistent(raws)
            demos = process_demonstrations(raws, options)
        except DsmpError as exc:
            # the arrays have no time unit to set: their times are seconds
            words = exc.message.replace("use --time-unit ms", "give t (or dt) in seconds")
            raise InvalidArgument(f"X: {in_api_words(words)}") from None
        provenance = {"command": "MotionLearner.fit", "inputs": [{"file": "arrays",
                                                                   "demos": len(raws)}],
                      "options": {"window_s": options.window, "order": options.order,
                                  "trim": options.trim}}
        self.dataset_ = Dataset(demos=demos, position_dim=raws[0].position.shape[1],
                                has_orientation=raws[0].quaternion is not None,
                                provenance=provenance)
        k = None if self.components == "auto" else int(self.components)
        fit_opts = fit_options(components=k, stability=self.stability, seed=int(self.seed),
                               reg_covar=float(self.reg_covar),
                               samples_per_demo=int(self.samples_per_demo),
                               orientation_coupling=self.orientation_coupling)
        self.model_ = fit_policy(self.dataset_, fit_opts)
        self.policy_ = Policy(self.model_)
        return self

    def predict(self, X: Array) -> Array:
        """The learned velocity towards the demonstrations' target, world frame.

        ``X`` (M, 3) world positions: the position DS's linear velocity, m/s (M, 3).
        ``X`` (M, 7) poses ``[x, y, z, qw, qx, qy, qz]``: the twist ``[v; omega]`` (M, 6),
        m/s and rad/s, as :meth:`dsmp.api.Policy.twist` gives it (the orientation coupled
        to the position when the model has the coupling); each row on its own."""
        policy = self._fitted()
        try:
            if np.iscomplexobj(X):
                raise TypeError("complex")
            x = np.atleast_2d(np.asarray(X, float))
        except (TypeError, ValueError):
            raise InvalidArgument("X: not an array of real numbers; give world positions (M, 3) "
                                  "or poses [x, y, z, qw, qx, qy, qz] (M, 7)") from None
        if x.size and np.isfinite(x).all() and np.abs(x[..., :3]).max() > MAX_STATE:
            raise InvalidArgument(f"X: a position of magnitude {np.abs(x[..., :3]).max():g} m, "
                                  f"beyond {MAX_STATE:g} m (a unit mistake?)")
        if self.model_.position is not None and self.model_.position.dim == 2:
            if x.ndim != 2 or x.shape[1] != 2 or not np.all(np.isfinite(x)):
                raise InvalidArgument("X: this model is planar: predict takes finite positions "
                                      "(M, 2)")
            return np.asarray(self.model_.position.velocity_batch(x - policy.target_position[:2]))
        if x.ndim != 2 or x.shape[1] not in (3, 7) or not np.all(np.isfinite(x)):
            raise InvalidArgument("X: predict takes finite world positions (M, 3) or poses "
                             "[x, y, z, qw, qx, qy, qz] (M, 7)")
        if x.shape[1] == 7:
            if self.model_.orientation is None:
                raise InvalidArgument("X: this model has no orientation DS: predict positions "
                                      "(M, 3)")
            _unit_quaternions(x[:, 3:], "X: a pose's quaternions")
            out = np.empty((len(x), 6))
            for i, row in enumerate(x):
                policy.reset()  # each pose on its own: no quaternion-sign history
                twist = policy.twist(row[:3], row[3:])
                out[i, :3], out[i, 3:] = twist.linear, twist.angular
            return out
        rotation = quat_to_matrix(policy.target_quaternion)  # target frame -> world
        rel = (x - policy.target_position) @ rotation
        return np.asarray(self.model_.position.velocity_batch(rel)) @ rotation.T

    def save(self, path: str | Path, force: bool = False) -> None:
        """Write the model as ``dsmp fit`` would (HDF5, ``schemas/model.schema.json``); an
        existing file only with ``force``, as every other ``save``."""
        from dsmp.formats.files import check_save_path
        from dsmp.formats.model import write_model

        self._fitted()
        check_save_path(path, force)
        write_model(path, self.model_, replace=force)

    def _fitted(self) -> Any:
        if not hasattr(self, "policy_"):
            raise ValueError("this MotionLearner is not fitted yet: call fit first")
        return self.policy_


def _raw_demonstrations(X: Sequence[Array], t: Sequence[Array] | None,
                        dt: float | None) -> list[Any]:
    """The arrays as the raw demonstrations a CSV would give (checked, SI units)."""
    from dsmp.formats.demo_csv import ARRAYS, RawDemonstration

    if (t is None) == (dt is None):
        raise InvalidArgument("t, dt: give the sample times: t (one vector per demonstration) "
                              "or dt")
    if isinstance(X, str | bytes) or not isinstance(X, Sequence | np.ndarray):
        raise InvalidArgument(f"X: {type(X).__name__}; give a list of arrays, one per "
                              "demonstration")
    if len(X) == 0:
        raise InvalidArgument("X: no demonstrations given")
    if t is not None and (isinstance(t, str | bytes) or not isinstance(t, Sequence | np.ndarray)
                          or len(t) != len(X)):
        size = f"{len(t)} vectors" if isinstance(t, Sequence | np.ndarray) else type(t).__name__
        raise InvalidArgument(f"t: {size} for {len(X)} demonstrations; give one vector of "
                              "times per demonstration")
    raws = []
    for i, demo in enumerate(X):
        a = _numbers(demo, "X", i)
        if a.ndim != 2 or a.shape[1] not in (2, 3, 7) or len(a) < 5:
            raise InvalidArgument(f"X: demonstration {i} has shape {a.shape}; give (N, 3) "
                                  "positions, (N, 2) planar positions or (N, 7) poses [x, y, "
                                  "z, qw, qx, qy, qz] with N >= 5")
        if a.shape[1] != np.shape(X[0])[1]:
            raise InvalidArgument(f"X: demonstration {i} has {a.shape[1]} columns, demonstration "
                                  f"0 has {np.shape(X[0])[1]}; give every demonstration the same "
                                  "columns")
        if not np.all(np.isfinite(a)):
            raise InvalidArgument(f"X: demonstration {i} holds NaN or infinite values")
        times = (np.arange(len(a)) * check_number(dt, "dt", Interval(0.0, 1e4, open_low=True))
                 if t is None else _numbers(t[i], "t", i))
        if times.shape != (len(a),) or not np.all(np.diff(times) > 0):
            raise InvalidArgument(f"t: demonstration {i}: its times must be {len(a)} increasing "
                                  "values")
        quat = None
        if a.shape[1] == 7:
            quat = _unit_quaternions(a[:, 3:], f"X: demonstration {i}: the quaternions")
        raws.append(RawDemonstration(
            source=ARRAYS, demo_id=str(i), rows=(0, len(a) - 1), t=times - times[0],
            position=a[:, :min(a.shape[1], 3)].copy(), quaternion=quat, target_position=None,
            target_quaternion=None, orientation_columns=None if quat is None else "quaternion"))
    return raws


def _numbers(value: Any, name: str, i: int) -> np.ndarray:
    """Demonstration ``i`` of argument ``name`` as a float array (real numbers only)."""
    try:
        if np.iscomplexobj(value):
            raise TypeError("complex")
        return np.asarray(value, float)
    except (TypeError, ValueError):
        raise InvalidArgument(f"{name}: demonstration {i} is not an array of real numbers"
                              ) from None


def _unit_quaternions(q: Array, what: str) -> Array:
    """Rows ``q`` normalised, each of unit norm within ``UNIT_TOLERANCE`` (the rule of
    every quaternion given to dsmp), else refused as ``what`` ... ``are not unit``."""
    norms = np.linalg.norm(q, axis=1)
    if not np.all(np.abs(norms - 1.0) <= UNIT_TOLERANCE):
        raise InvalidArgument(f"{what} are not unit (norms {norms.min():.3g} to "
                              f"{norms.max():.3g}; within {UNIT_TOLERANCE:g} of 1)")
    return q / norms[:, None]
