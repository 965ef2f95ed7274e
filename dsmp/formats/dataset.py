"""``dataset.h5``: demonstrations in the target frame (schema: ``schemas/dataset.schema.json``).

Layout::

    /                      attrs: format="dsmp-dataset", format_version, dsmp_version, created,
                                  provenance (JSON: inputs with SHA-256, options),
                                  position_dim (0, 2 or 3), has_orientation,
                                  orientation_columns, n_demos,
                                  derivative_method, derivative_window, derivative_order
    /demos/<name>/         attrs: source, source_demo_id, n_samples, window_samples,
                                  trimmed_head, trimmed_tail
        t                  (N,)     s, from 0
        position           (N, d)   m, end effector in the target frame
        velocity           (N, d)   m/s
        quaternion         (N, 4)   relative orientation [w, x, y, z], sign-continuous
        rotvec             (N, 3)   rad, rotation vector of the relative orientation
        rotvec_velocity    (N, 3)
        axis_angle         (N, 4)   [s; phi] of the smoothed rotvec, axis held near phi = 0
        axis_angle_velocity(N, 4)
        angular_velocity   (N, 3)   rad/s, target frame
        world_position, world_quaternion, target_position, target_quaternion   (world frame)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dsmp.demonstrations import Demonstration
from dsmp.derivatives import METHOD_NAME
from dsmp.errors import DsmpError
from dsmp.formats.files import atomic_output, check_save_path
from dsmp.formats.hdf5 import (
    Damaged,
    create_hdf5,
    open_dsmp,
    provenance_of,
    read_array,
    reader,
    stamp_root,
    typed_attr,
    write_array,
)
from dsmp.validation import DERIVATIVE_ORDERS, python_words

FORMAT = "dsmp-dataset"
FORMAT_VERSION = 1
ARRAYS = (
    "position", "velocity", "quaternion", "rotvec", "rotvec_velocity", "axis_angle",
    "axis_angle_velocity", "angular_velocity", "world_position", "world_quaternion",
    "target_position", "target_quaternion",
)
UNIT_TOLERANCE = 1e-6  # |norm - 1| of a stored quaternion (ingest writes them normalised)
POSITION_ARRAYS = ("position", "velocity")  # what every reader of a position needs
ORIENTATION_ARRAYS = ("quaternion", "rotvec", "rotvec_velocity", "axis_angle",
                      "axis_angle_velocity", "angular_velocity")
WIDTH = {
    "quaternion": 4, "rotvec": 3, "rotvec_velocity": 3, "axis_angle": 4,
    "axis_angle_velocity": 4, "angular_velocity": 3, "world_quaternion": 4,
    "target_quaternion": 4,
}


@dataclass
class Dataset:
    """A set of demonstrations of one task, as stored in ``dataset.h5``."""

    demos: list[Demonstration]
    position_dim: int
    has_orientation: bool
    provenance: dict[str, Any]
    path: str = ""  # the file it was read from or last saved to ("" in memory only)
    derivative_order: int = 2  # the local polynomial's degree and window (s) of ingest
    derivative_window: float = 0.15

    @property
    def n_samples(self) -> int:
        return sum(d.n_samples for d in self.demos)

    @python_words
    def save(self, path: str | Path, force: bool = False) -> None:
        """Write the file ``dsmp ingest`` writes (an existing one only with ``force``); an
        ingest's provenance records the file's name."""
        check_save_path(path, force)
        if "output" in self.provenance:
            self.provenance["output"] = Path(path).name
        write_dataset(path, self, self.derivative_order, self.derivative_window,
                      replace=force)
        self.path = str(path)

    def __repr__(self) -> str:
        kind = (f"{self.position_dim}-D position" if self.position_dim else "no position") + (
            " and orientation" if self.has_orientation else "")
        where = f", {Path(self.path).name!r}" if self.path else ""
        return (f"Dataset({len(self.demos)} demonstrations, {self.n_samples} samples, "
                f"{kind}{where})")

    def stacked(self, state: str, velocity: str) -> np.ndarray:
        """``[state; velocity]`` rows of all demonstrations, shape ``(M, 2 d)``; each name one
        of :data:`ARRAYS` (``"position"``, ``"velocity"``, ``"rotvec"``, ...)."""
        from dsmp.validation import InvalidArgument, check_choice

        for name, value in (("state", state), ("velocity", velocity)):
            check_choice(value, name, ARRAYS)
            if any(getattr(d, value) is None for d in self.demos):
                raise InvalidArgument(f"{name}: this dataset holds no {value!r} (it has "
                                      f"{self._held()}); give one of those")
        return np.concatenate(
            [np.hstack([getattr(d, state), getattr(d, velocity)]) for d in self.demos]
        )

    def _held(self) -> str:
        """The arrays every demonstration holds, as text."""
        held = [a for a in ARRAYS if all(getattr(d, a) is not None for d in self.demos)]
        return ", ".join(held) or "none"


def write_dataset(path: str | Path, dataset: Dataset, derivative_order: int,
                  window_seconds: float, replace: bool = True) -> None:
    """Write ``dataset`` atomically to ``path`` (an existing file only if ``replace``)."""
    with atomic_output(path, replace) as tmp, create_hdf5(tmp) as f:
        stamp_root(f, FORMAT, FORMAT_VERSION, dataset.provenance)
        f.attrs["position_dim"] = np.int64(dataset.position_dim)
        f.attrs["has_orientation"] = bool(dataset.has_orientation)
        f.attrs["n_demos"] = np.int64(len(dataset.demos))
        f.attrs["derivative_method"] = METHOD_NAME
        f.attrs["derivative_window"] = float(window_seconds)
        f.attrs["derivative_order"] = np.int64(derivative_order)
        demos = f.create_group("demos")
        for demo in dataset.demos:
            g = demos.create_group(demo.name)
            g.attrs["source"] = Path(demo.source).name
            g.attrs["source_demo_id"] = demo.source_demo_id
            g.attrs["n_samples"] = np.int64(demo.n_samples)
            g.attrs["window_samples"] = np.int64(demo.window_samples)
            g.attrs["trimmed_head"] = np.int64(demo.trimmed[0])
            g.attrs["trimmed_tail"] = np.int64(demo.trimmed[1])
            # uncompressed: measured samples barely compress (272 MB to 220 MB for 10^6
            # rows) and deflate was half of a large ingest's time
            write_array(g, "t", demo.t, compress=False)
            for name in ARRAYS:
                value = getattr(demo, name)
                if value is not None:
                    write_array(g, name, value, compress=False)


@reader
def read_dataset(path: str | Path) -> Dataset:
    """Load and check a dataset file; raise :class:`DsmpError` naming what is wrong."""
    def damaged(what: str) -> DsmpError:
        return DsmpError(f"its attribute {what}; the file is damaged: ingest the CSVs again",
                         path)

    with open_dsmp(path, FORMAT, FORMAT_VERSION) as f:
        position_dim = typed_attr(f, "position_dim", "integer", damaged)
        has_orientation = typed_attr(f, "has_orientation", "boolean", damaged)
        provenance = provenance_of(f, damaged)
        if position_dim not in (0, 2, 3):
            raise DsmpError(f"position_dim {position_dim} is not 0, 2 or 3", path)
        if "demos" not in f or len(f["demos"]) == 0:
            raise DsmpError("holds no demonstrations ('/demos' is empty or missing)", path)
        demos = []
        for name in sorted(f["demos"]):
            g = f["demos"][name]
            t = read_array(g, "t", path)
            if t.ndim != 1:
                raise DsmpError(f"'/demos/{name}/t' has shape {t.shape}, not a time axis (N,); "
                                "the file is damaged: ingest the CSVs again", path)
            n = len(t)

            def damaged_demo(what: str, name: str = name) -> DsmpError:
                return damaged(f"{what} (of '/demos/{name}')")

            demo = Demonstration(
                name=name,
                source=typed_attr(g, "source", "string", damaged_demo, ""),
                source_demo_id=typed_attr(g, "source_demo_id", "string", damaged_demo, ""),
                t=t,
                window_samples=_count(g, "window_samples", damaged_demo),
                trimmed=(_count(g, "trimmed_head", damaged_demo),
                         _count(g, "trimmed_tail", damaged_demo)),
            )
            for key in ARRAYS:
                if key in g:
                    value = read_array(g, key, path)
                    width = WIDTH.get(key, position_dim)
                    if value.shape != (n, width):
                        raise DsmpError(
                            f"'/demos/{name}/{key}' has shape {value.shape}, expected "
                            f"({n}, {width}) like its time axis; the file is damaged",
                            path,
                        )
                    if key.endswith("quaternion") and np.any(
                            np.abs(np.linalg.norm(value, axis=1) - 1.0) > UNIT_TOLERANCE):
                        raise DsmpError(f"'/demos/{name}/{key}' holds quaternions that are not "
                                        "unit; the file is damaged: ingest the CSVs again", path)
                    setattr(demo, key, value)
            needed = (POSITION_ARRAYS if position_dim else ()) + (
                ORIENTATION_ARRAYS if has_orientation else ())
            for key in needed:
                if getattr(demo, key) is None:
                    raise DsmpError(f"missing dataset '/demos/{name}/{key}'; the file is "
                                    "damaged: ingest the CSVs again", path)
            if n < 2 or not np.all(np.diff(t) > 0):
                raise DsmpError(f"'/demos/{name}/t' is not a strictly increasing time axis; the "
                                "file is damaged: ingest the CSVs again", path)
            demos.append(demo)
        declared = typed_attr(f, "n_demos", "integer", damaged, len(demos))
        if declared != len(demos):
            raise damaged(f"n_demos says {declared:g} demonstrations, but '/demos' holds "
                          f"{len(demos)}")
        order = typed_attr(f, "derivative_order", "integer", damaged, 2)
        window = float(typed_attr(f, "derivative_window", "number", damaged, 0.15))
        if order not in DERIVATIVE_ORDERS or not 0.0 < window <= MAX_WINDOW:
            raise DsmpError(f"its derivative settings (order {order:g}, window {window:g} s) are "
                            "not ingest's (order 1 to 5, a window > 0); the file is damaged: "
                            "ingest the CSVs again", path)
        return Dataset(
            demos=demos,
            position_dim=position_dim,
            has_orientation=has_orientation,
            provenance=provenance,
            path=str(path),
            derivative_order=int(order),
            derivative_window=window,
        )


MAX_WINDOW = 1e5  # s: longer than any recording


def _count(g: Any, key: str, damaged: Damaged) -> int:
    """A count attribute of a demonstration: a whole number >= 0 (0 when absent)."""
    value = typed_attr(g, key, "integer", damaged, 0)
    if value < 0:
        raise damaged(f"{key} ({value}) is not a count >= 0")
    return int(value)
