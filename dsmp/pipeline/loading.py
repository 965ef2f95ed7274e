"""``dsmp.load``: any file dsmp writes, as the object the pipeline function returns."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from dsmp.errors import DsmpError
from dsmp.formats.dataset import Dataset
from dsmp.pipeline.assessment import Metrics, Region
from dsmp.pipeline.learning import Model
from dsmp.pipeline.reproduction import Rollout, Sweep
from dsmp.validation import InvalidArgument, check_paths

STAMP = ("format", "format_version", "dsmp_version", "provenance")  # written by every save


def load_rollout(path: str | Path) -> Rollout:
    """A rollout file as a :class:`Rollout`."""
    from dsmp.formats.rollout import read_rollout

    arrays, attrs = read_rollout(path)
    provenance = attrs.get("provenance") or {}
    return Rollout(arrays, {k: v for k, v in attrs.items() if k not in STAMP}, provenance,
                   str(path))


def load(path: str | Path) -> Dataset | Model | Rollout | Sweep | Metrics | Region:
    """The dataset, model or rollout of an HDF5 file, the sweep of a folder (with its
    ``summary.json``), or the metrics or region report of a JSON file, by its ``format``."""
    paths = check_paths(path, "path")
    if len(paths) != 1 or not isinstance(path, str | os.PathLike):
        raise InvalidArgument(f"path: a {type(path).__name__} of {len(paths)}; dsmp.load reads "
                              "one file or folder: give its path (and call it for each)")
    p = Path(paths[0])
    if p.is_dir():
        summary = p / "summary.json"
        if not summary.is_file():
            raise DsmpError("is a folder without a summary.json; give a sweep folder written "
                            "by dsmp reproduce --starts, or a file", p)
        report = _json(summary)
        rollouts = [load_rollout(p / r["file"]) for r in report.get("rollouts", [])]
        return Sweep(rollouts, report, str(p))
    if p.suffix.lower() == ".json":
        data = _json(p)
        kinds: dict[str, Any] = {"dsmp-metrics": Metrics, "dsmp-region": Region}
        if data.get("format") == "dsmp-sweep":
            return load(p.parent)
        if data.get("format") not in kinds:
            raise DsmpError(f"holds no dsmp report (format {data.get('format')!r}); give a "
                            "metrics, region or sweep summary JSON file", p)
        return kinds[data["format"]](data, str(p))
    from dsmp.formats import dataset, model, rollout
    from dsmp.formats.hdf5 import file_format, reader

    fmt = reader(file_format)(p)
    if fmt == dataset.FORMAT:
        return dataset.read_dataset(p)
    if fmt == model.FORMAT:
        return Model(model.read_model(p), str(p))
    if fmt == rollout.FORMAT:
        return load_rollout(p)
    raise DsmpError(f"dsmp.load does not know the format '{fmt}'", p)


def _json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DsmpError(f"is not a readable JSON file ({exc})", path) from None
    if not isinstance(data, dict):
        raise DsmpError("holds no dsmp report (not a JSON object)", path)
    return data
