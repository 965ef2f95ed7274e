"""``ingest`` and ``fit`` as Python functions: demonstration CSVs to a dataset, a dataset to a
model (the position and orientation DS, Eq. 4-8).  ``dsmp ingest`` and ``dsmp fit`` are these
functions plus parsing, printing and the output file."""

from __future__ import annotations

import hashlib
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dsmp.errors import DsmpError, DsmpWarning
from dsmp.formats.dataset import Dataset
from dsmp.pipeline.parameters import FIT, INGEST
from dsmp.policy import Policy
from dsmp.validation import InvalidArgument, arg, check_paths, python_words


def sha256(path: str | Path) -> str:
    """The SHA-256 of a file's bytes, as the provenance records its inputs."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def file_reference(path: str) -> dict[str, Any]:
    """``{"file": name, "sha256": ...}`` of an input read from ``path`` (``None`` for one made
    in memory)."""
    if not path or not Path(path).is_file():
        return {"file": None, "sha256": None}
    return {"file": Path(path).name, "sha256": sha256(path)}


def ingest(paths: Sequence[str | Path] | str | Path, **options: Any) -> Dataset:
    """Read demonstration CSVs (``-``: standard input) into one dataset, poses in the
    target's frame, velocities by local polynomials of degree ``order`` over ``window``
    seconds (``None``: 0.15 s, shortened where a demonstration is too short; a window given
    must fit every demonstration).  ``axis_hold_angle`` is in degrees.  Data an arm's end
    effector cannot have produced (a unit mistake, as a rule) are refused unless
    ``allow_implausible``.  The options and defaults are ``dsmp ingest``'s
    (:data:`dsmp.pipeline.parameters.INGEST`; its ``--help``).
    """
    from dsmp.demonstrations import (
        TARGET_SPREAD_WARNING,
        IngestOptions,
        check_consistent,
        check_plausible,
        check_window,
        process_demonstrations,
        target_offsets,
    )
    from dsmp.formats.demo_csv import read_demo_csv

    files_given = check_paths(paths, arg("paths"))
    if not files_given:
        raise InvalidArgument(f"{arg('paths')}: no CSV files given")
    window = options.get("window")
    given = {**INGEST.defaults(), "window": None,
             **INGEST.check(options, skip=("window",) if window is None else ())}
    length_unit, angle_unit, time_unit = (given[k] for k in ("length_unit", "angle_unit",
                                                             "time_unit"))
    trim, position_frame = given["trim"], given["position_frame"]
    allow_implausible = given["allow_implausible"]
    window_s = INGEST["window"].default if given["window"] is None else given["window"]
    options = IngestOptions(
        window=window_s, order=given["order"], trim=trim, still_speed=given["still_speed"],
        still_angular_speed=given["still_angular_speed"],
        axis_hold_angle=math.radians(given["axis_hold_angle"]), position_frame=position_frame)
    files = [read_demo_csv(str(p), length_unit, angle_unit, time_unit) for p in files_given]
    raws = [raw for f in files for raw in f.demonstrations]
    check_consistent(raws)
    if not allow_implausible:
        check_plausible(raws, length_unit, angle_unit, time_unit)
    if given["window"] is not None:  # the default window is clipped; one given must fit
        check_window(raws, options)
    first = raws[0]
    implicit = all(r.target_position is None and r.target_quaternion is None for r in raws)
    inputs = [{"file": Path(f.path).name, "sha256": f.sha256, "demos": len(f.demonstrations)}
              for f in files]
    demos = process_demonstrations(raws, options)
    del files, raws  # what the demonstrations do not hold is freed before the write
    provenance: dict[str, Any] = {
        "command": "ingest", "output": None, "inputs": inputs,
        "options": {
            "length_unit": length_unit, "angle_unit": angle_unit, "time_unit": time_unit,
            "window_s": window_s, "order": given["order"], "trim": trim,
            "still_speed": given["still_speed"],
            "still_angular_speed": given["still_angular_speed"],
            "axis_hold_angle_deg": given["axis_hold_angle"], "position_frame": position_frame,
            "allow_implausible": allow_implausible,
            "derivative": "local-polynomial (Savitzky-Golay)",
        },
    }
    dataset = Dataset(demos=demos,
                      position_dim=0 if first.position is None else first.position.shape[1],
                      has_orientation=first.quaternion is not None, provenance=provenance,
                      derivative_order=given["order"], derivative_window=window_s)
    # without target columns each demo's final pose is its target: a wide spread of them is
    # worth a word (with target columns, different targets are what was recorded)
    dist, angle = target_offsets(demos)
    limit_p, limit_r = TARGET_SPREAD_WARNING
    if implicit and (dist.max(initial=0.0) > limit_p or angle.max(initial=0.0) > limit_r):
        warnings.warn(f"the demonstrations' targets (their final poses) differ by up to "
                      f"{dist.max() * 1000:.1f} mm and {math.degrees(angle.max()):.1f} degrees "
                      "from their mean (the model's reference target); dsmp inspect shows "
                      "each", DsmpWarning, stacklevel=2)
    return dataset


@dataclass(repr=False)
class Model:
    """A fitted model: the learned :class:`dsmp.policy.Policy` (both DS, the coupling) and
    where it was read from or saved to."""

    policy: Policy
    path: str = ""
    notes: list[str] = field(default_factory=list)  # what the fit chose, in words

    @python_words
    def save(self, path: str | Path, force: bool = False) -> None:
        """Write the file ``dsmp fit`` writes (an existing one only with ``force``)."""
        from dsmp.formats.files import check_save_path
        from dsmp.formats.model import write_model

        check_save_path(path, force)
        write_model(path, self.policy, replace=force)
        self.path = str(path)

    def describe(self) -> str:
        """What was fitted: each DS's K and stability, and the coupling."""
        parts = [f"{ds.name} K = {ds.components_label} ({ds.stability})"
                 for ds in self.policy.systems]
        if self.policy.coupling is not None:
            kind = getattr(self.policy.coupling, "kind", "position")
            parts.append(f"orientation coupled to {kind}")
        return ", ".join(parts)

    def __repr__(self) -> str:
        where = f", {Path(self.path).name!r}" if self.path else ""
        return f"Model({self.describe()}{where})"


def as_dataset(dataset: Dataset | str | Path, name: str = "dataset") -> Dataset:
    """A dataset, or the one read from a path."""
    if isinstance(dataset, Dataset):
        return dataset
    if isinstance(dataset, str | Path):
        from dsmp.formats.dataset import read_dataset

        return read_dataset(str(dataset))
    raise InvalidArgument(f"{arg(name)}: {type(dataset).__name__}; give a dsmp.Dataset or "
                          "the path of a dataset file")


def as_model(model: Model | Policy | str | Path) -> Model:
    """A model, or the one read from a path."""
    if isinstance(model, Model):
        return model
    if isinstance(model, Policy):
        return Model(model)
    if isinstance(model, str | Path):
        from dsmp.formats.model import read_model

        return Model(read_model(str(model)), str(model))
    raise InvalidArgument(f"{arg('model')}: {type(model).__name__}; give a dsmp.Model or the "
                          "path of a model file")


def fit(dataset: Dataset | str | Path, **options: Any) -> Model:
    """Learn the position and orientation DS (GMM + GMR, Eq. 4-7) of a dataset, with the
    stability construction and K chosen by held-out rollouts unless given.  The options and
    defaults are ``dsmp fit``'s (:data:`dsmp.pipeline.parameters.FIT`; its ``--help``)."""
    from dsmp.learn.fit import fit_options, fit_policy

    given = {**FIT.defaults(), **FIT.check(options)}
    FIT.check_needs(given, FIT.explicit(options))
    if not 1 <= given["min_components"] <= given["max_components"]:
        raise InvalidArgument(f"need 1 <= {arg('min_components')} <= {arg('max_components')}")
    if given["samples_per_demo"] == 1:
        raise InvalidArgument(f"{arg('samples_per_demo')} must be 0 (all) or at least 2, got 1")
    data = as_dataset(dataset)
    k = FIT["components"].rule.check(given.pop("components"), arg("components"))
    given["which"] = given.pop("only")
    settings = fit_options(components=k, **given)
    policy = fit_policy(data, settings)
    policy.provenance = {
        "command": "fit",
        "dataset": file_reference(data.path),
        "dataset_inputs": data.provenance.get("inputs", []),
        "fit_options": policy.provenance["fit_options"],
        "reference_target": policy.provenance["reference_target"],
    }
    return Model(policy)


__all__ = ["DsmpError", "Model", "as_dataset", "as_model", "fit", "ingest", "sha256"]
