"""``dsmp validate``: check a file against its schema in ``schemas/``.

HDF5 files are validated through their structural description
(:func:`dsmp.formats.hdf5.describe`) and then fully loaded (shapes, SPD covariances, priors);
a CSV's header is validated against ``demo-csv.schema.json`` and its rows are parsed.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema

from dsmp.errors import DsmpError

SCHEMAS = {
    "dsmp-dataset": "dataset.schema.json",
    "dsmp-model": "model.schema.json",
    "dsmp-rollout": "rollout.schema.json",
    "scenario": "scenario.schema.json",
    "demo-csv": "demo-csv.schema.json",
    "dsmp-metrics": "metrics.schema.json",
    "dsmp-region": "region.schema.json",
    "dsmp-sweep": "sweep.schema.json",
}


def schema_dir() -> Path:
    """Schemas ship inside the wheel (``dsmp/schemas``) and sit at the repository root."""
    packaged = Path(str(resources.files("dsmp"))) / "schemas"
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parent.parent / "schemas"


@cache
def load_schema(name: str) -> dict[str, Any]:
    with open(schema_dir() / name, encoding="utf-8") as f:
        return json.load(f)


def check(instance: Any, schema_name: str, path: str | Path) -> None:
    """Raise :class:`DsmpError` with the first schema violation, if any."""
    validator = jsonschema.Draft202012Validator(load_schema(schema_name))
    errors = sorted(validator.iter_errors(instance), key=lambda e: list(e.absolute_path))
    if errors:
        err = errors[0]
        where = "/".join(str(p) for p in err.absolute_path) or "(root)"
        raise DsmpError(f"does not match {schema_name} at {where}: {err.message}", path)


def validate_file(path: str | Path) -> str:
    """Validate one file; return its kind, raise :class:`DsmpError` if invalid."""
    from dsmp.formats.files import regular_input
    from dsmp.formats.hdf5 import describe, file_format

    p = regular_input(path, "a file to validate")
    if p.suffix.lower() == ".toml":
        import tomllib

        from dsmp.sim.scenario import load_scenario

        load_scenario(p)  # every rule, with one clear error line
        with open(p, "rb") as f:
            check(tomllib.load(f), SCHEMAS["scenario"], path)
        return "scenario"
    if p.suffix.lower() == ".json":
        try:
            report = json.loads(p.read_text(encoding="utf-8"))
        except RecursionError:
            raise DsmpError("is JSON nested too deeply to be a file dsmp wrote", path) from None
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise DsmpError(f"is not JSON ({exc})", path) from None
        kind = report.get("format") if isinstance(report, dict) else None
        if kind not in SCHEMAS:
            raise DsmpError("is not a dsmp JSON file (no known 'format'); dsmp writes "
                            "metrics.json (evaluate), region.json (evaluate --model) and "
                            "summary.json (reproduce --starts)", path)
        check(report, SCHEMAS[kind], path)
        return str(kind)
    if p.suffix.lower() == ".csv":
        from dsmp.formats.demo_csv import read_demo_csv, read_header

        check({"columns": read_header(p)}, SCHEMAS["demo-csv"], path)
        read_demo_csv(p)
        return "demo-csv"
    fmt = file_format(p)
    if fmt not in SCHEMAS:
        raise DsmpError(f"no schema for format '{fmt}'", path)
    check(describe(p), SCHEMAS[fmt], path)
    if fmt == "dsmp-dataset":
        from dsmp.formats.dataset import read_dataset

        read_dataset(p)
    elif fmt == "dsmp-rollout":
        from dsmp.formats.rollout import read_rollout

        read_rollout(p)
    else:
        from dsmp.formats.model import read_model

        read_model(p)
    return fmt
