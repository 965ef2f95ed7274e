"""The sample data shipped with dsmp: demonstration CSVs and perturbation scenarios.

They ship inside the wheel (``dsmp/sample_data``) and sit at the repository root
(``sample_data/``) in a source checkout, like the schemas.  A scenario can be named by its
stem (``--scenario push``) wherever a scenario file is taken.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from dsmp.errors import DsmpError

SAMPLE_TASKS = ("katana_brick", "hoap3_grasp")


def sample_dir() -> Path:
    """``dsmp/sample_data`` of an installed wheel, else the checkout's ``sample_data``."""
    packaged = Path(str(resources.files("dsmp"))) / "sample_data"
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parent.parent / "sample_data"


def scenario_names() -> list[str]:
    """The shipped scenarios, by name."""
    return sorted(p.stem for p in (sample_dir() / "scenarios").glob("*.toml"))


def resolve_scenario(name_or_path: str) -> str:
    """A scenario file: the path itself if it exists or looks like a path, else the shipped
    scenario of that name (``push`` -> ``.../scenarios/push.toml``)."""
    path = Path(name_or_path)
    if path.exists() or path.suffix or len(path.parts) > 1:
        return name_or_path
    shipped = sample_dir() / "scenarios" / f"{name_or_path}.toml"
    if shipped.is_file():
        return str(shipped)
    raise DsmpError(f"no such file, and no shipped scenario of that name; the shipped ones: "
                    f"{', '.join(scenario_names())} (or give the path of a TOML file)",
                    name_or_path)


def sample_files() -> dict[str, list[Path]]:
    """``{task: [csv, ...], "scenarios": [toml, ...]}`` of the shipped sample data."""
    root = sample_dir()
    out = {task: sorted((root / task).glob("*.csv")) for task in SAMPLE_TASKS}
    out["scenarios"] = sorted((root / "scenarios").glob("*.toml"))
    return out
