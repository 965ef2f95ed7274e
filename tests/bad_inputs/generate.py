"""Write the bad-input corpus: ``python tests/bad_inputs/generate.py`` (from the repository root).

Every file here is a mistake a user could make or a file damaged on disk; ``cases.toml`` holds
the exact error line each command must give for it (``tests/test_bad_inputs.py`` runs them).
The text files are small and deterministic; the HDF5 files are derived from ``good/`` (a valid
demonstration, the dataset and model dsmp makes of it, a short rollout) by the damage written
below, so re-running this script reproduces the corpus (the HDF5 ``created`` stamps aside).
"""

from __future__ import annotations

import math
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np

HERE = Path(__file__).resolve().parent
HEADER = "t,x,y,z,qw,qx,qy,qz"


def demo_rows(n: int = 30, dt: float = 0.05) -> list[list[str]]:
    """A smooth 3-D reach that keeps moving and turns to the identity orientation."""
    rows = []
    for i in range(n):
        s = i / (n - 1)
        pos = (0.30 - 0.20 * s, 0.10 * math.sin(math.pi * s), 0.05 + 0.10 * (1 - s))
        half = 0.4 * (1 - s)
        quat = (math.cos(half), 0.0, 0.6 * math.sin(half), 0.8 * math.sin(half))
        rows.append([f"{i * dt:.4f}", *(f"{v:.6f}" for v in (*pos, *quat))])
    return rows


def table(rows: list[list[str]], header: str = HEADER) -> str:
    return "\n".join([header, *(",".join(r) for r in rows)]) + "\n"


def edited(line: int, column: str, value: str, header: str = HEADER) -> str:
    """The valid table with one cell changed (``line`` as in the file: header is line 1)."""
    rows = demo_rows()
    rows[line - 2][header.split(",").index(column)] = value
    return table(rows, header)


def axis_angle_table(bad_axis_line: int | None = None,
                     bad_axis: tuple[str, str, str] = ("0", "0", "0")) -> str:
    rows = []
    for i, r in enumerate(demo_rows()):
        w = float(r[4])
        phi = 2.0 * math.acos(min(1.0, w))
        axis = ("0", "0.6", "0.8") if bad_axis_line != i + 2 else bad_axis
        rows.append([*r[:4], *axis, f"{phi:.6f}"])
    return table(rows, "t,x,y,z,sx,sy,sz,phi")


def target_table(jump_line: int, target: str = "0.1,0,0.05,1,0,0,0",
                 jumped: str = "5.1,0,0.05,1,0,0,0") -> str:
    """The valid table with a held target, which is ``jumped`` at one line only."""
    header = HEADER + ",target_x,target_y,target_z,target_qw,target_qx,target_qy,target_qz"
    return table([[*r, jumped if i + 2 == jump_line else target]
                  for i, r in enumerate(demo_rows())], header)


def interleaved() -> str:
    rows = []
    for demo in ("a", "b", "a"):
        rows += [[r[0], demo, *r[1:]] for r in demo_rows(10)]
    return table(rows, "t,demo,x,y,z,qw,qx,qy,qz")


def csv_files() -> dict[str, str | bytes]:
    rows = demo_rows()
    still = [[r[0], *rows[0][1:]] for r in rows]
    files: dict[str, str | bytes] = {
        "empty.csv": "",
        "header_only.csv": HEADER + "\n",
        "no_time_column.csv": table([r[1:] for r in rows], HEADER[2:]),
        "unknown_column.csv": table([[*r, "0.1"] for r in rows], HEADER + ",speed"),
        "duplicate_column.csv": table([[*r, r[1]] for r in rows], HEADER + ",x"),
        "both_orientations.csv": table([[*r, "0", "0", "1", "0.1"] for r in rows],
                                       HEADER + ",sx,sy,sz,phi"),
        "half_quaternion.csv": table([r[:6] for r in rows], "t,x,y,z,qw,qx"),
        "only_z.csv": table([[r[0], r[3]] for r in rows], "t,z"),
        "not_a_number.csv": edited(12, "y", "abc"),
        "empty_cell.csv": edited(8, "x", ""),
        "nan_cell.csv": edited(13, "qx", "nan"),
        "infinite_cell.csv": edited(15, "z", "-inf"),
        "overflow_cell.csv": edited(16, "x", "1e999"),
        "decimal_comma.csv": edited(6, "y", '"0,5"'),
        "time_repeats.csv": edited(9, "t", rows[6][0]),
        "time_decreases.csv": edited(9, "t", "0.1000"),
        "four_samples.csv": table(rows[:4]),
        "zero_quaternion.csv": table([r if i != 8 else [*r[:4], "0", "0", "0", "0"]
                                      for i, r in enumerate(rows)]),
        "zero_axis.csv": axis_angle_table(bad_axis_line=11),
        "axis_not_unit.csv": axis_angle_table(bad_axis_line=9, bad_axis=("0", "0", "3")),
        "extra_field.csv": table([r if i != 5 else [*r, "0.5"] for i, r in enumerate(rows)]),
        "missing_field.csv": table([r if i != 10 else r[:-1] for i, r in enumerate(rows)]),
        "interleaved_demos.csv": interleaved(),
        "target_teleports.csv": target_table(jump_line=17),
        "target_flips.csv": target_table(jump_line=17, jumped="0.1,0,0.05,0,1,0,0"),
        "semicolons.csv": table([[";".join(r)] for r in rows], HEADER.replace(",", ";")),
        "never_moves.csv": table(still),
        "binary.csv": bytes(range(256)) * 4,
        "latin1.csv": (HEADER + ",\xe9tat\n").encode("latin-1")
        + "".join(",".join([*r, "1"]) + "\n" for r in rows).encode(),
        "spreadsheet.csv": b"PK\x03\x04" + bytes(60),
    }
    return files


def scenario_files() -> dict[str, str]:
    push = '[[event]]\ntype = "push"\ntime = 0.2\n'
    return {
        "syntax_error.toml": '[[event]]\ntype = "push"\ntime = 0.2\ndisplacement = [0.01, 0\n',
        "unknown_event.toml": '[[event]]\ntype = "shove"\ntime = 0.2\n',
        "negative_time.toml": '[[event]]\ntype = "hold"\ntime = -1.0\nduration = 0.1\n',
        "missing_duration.toml": '[[event]]\ntype = "hold"\ntime = 0.5\n',
        "wrong_type.toml": push + 'displacement = "0.01 0 0"\n',
        "short_vector.toml": push + "displacement = [0.01, 0.0]\n",
        "push_in_mm.toml": push + "displacement = [30.0, 0.0, 0.0]\n",
        "nan_time.toml": '[[event]]\ntype = "hold"\ntime = nan\nduration = 0.1\n',
        "unknown_field.toml": push + "displacement = [0.01, 0.0, 0.0]\nforce = 3.0\n",
        "event_not_table.toml": 'event = ["push"]\n',
        "binary.toml": "\x00\x01\x02 = \xff\n",
        "push_displacement_and_impulse.toml": push + "displacement = [0.01, 0.0, 0.0]\n"
                                                     "impulse_Ns = [0.0, 5.0, 0.0]\n",
        "impulse_in_mNs.toml": push + "impulse_Ns = [0.0, 5000.0, 0.0]\n",
        "impulse_on_kinematic.toml": push + "impulse_Ns = [0.0, 5.0, 0.0]\n",
    }


LINK = '  <link name="{name}"/>\n'
JOINT = ('  <joint name="{name}" type="{kind}">\n    <parent link="{parent}"/>\n'
         '    <child link="{child}"/>\n    <origin xyz="0 0 {z}"/>\n    <axis xyz="0 1 0"/>\n'
         '{limit}  </joint>\n')
LIMIT = '    <limit lower="{lower}" upper="{upper}" effort="10" velocity="2"/>\n'


def arm(joints: list[tuple[str, str]], tool: str = "tool") -> str:
    """A serial arm of 0.2 m links: ``joints`` are ``(type, limit element)``."""
    links = ["base", *(f"link{i + 1}" for i in range(len(joints))), tool]
    body = "".join(LINK.format(name=n) for n in links)
    for i, (kind, limit) in enumerate(joints):
        body += JOINT.format(name=f"j{i + 1}", kind=kind, parent=links[i], child=links[i + 1],
                             z=0.2, limit=limit)
    body += JOINT.format(name="tool_joint", kind="fixed", parent=links[-2], child=tool, z=0.1,
                         limit="")
    return f'<?xml version="1.0"?>\n<robot name="arm">\n{body}</robot>\n'


def urdf_files() -> dict[str, str]:
    ok = LIMIT.format(lower=-2, upper=2)
    return {
        "not_xml.urdf": "this is not XML <robot\n",
        "not_robot.urdf": '<?xml version="1.0"?>\n<sdf version="1.6"><model name="m"/></sdf>\n',
        "no_tool_link.urdf": arm([("revolute", ok)] * 3, tool="hand"),
        "only_fixed_joints.urdf": arm([]),
        "floating_joint.urdf": arm([("revolute", ok), ("floating", "")]),
        "joint_to_missing_link.urdf": arm([("revolute", ok)] * 2).replace(
            '<child link="link2"/>', '<child link="elbow"/>'),
        "limits_reversed.urdf": arm([("revolute", ok), ("revolute", LIMIT.format(lower=1,
                                                                                upper=-1))]),
    }


# HDF5 damage: each takes the path of a copy of a good file and damages it in place
def _truncate(path: Path, keep: int) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:keep])


def _set_attr(name: str, value: object) -> Callable[[Path], None]:
    def damage(path: Path) -> None:
        with h5py.File(path, "a") as f:
            f.attrs[name] = value
    return damage


def _delete(node: str) -> Callable[[Path], None]:
    def damage(path: Path) -> None:
        with h5py.File(path, "a") as f:
            del f[node]
    return damage


def _edit(node: str, change: Callable[[np.ndarray], np.ndarray]) -> Callable[[Path], None]:
    def damage(path: Path) -> None:
        with h5py.File(path, "a") as f:
            data = change(f[node][()])
            del f[node]
            f[node] = data
    return damage


def _negative_last(covs: np.ndarray) -> np.ndarray:
    covs = covs.copy()
    covs[-1] = -np.eye(covs.shape[1])
    return covs


def _nan_first(a: np.ndarray) -> np.ndarray:
    a = a.astype(float).copy()
    a.flat[0] = np.nan
    return a


def hdf5_files() -> dict[str, tuple[str | None, Callable[[Path], None]]]:
    """``name: (good file it starts from or None, damage)``."""
    def text(path: Path) -> None:
        path.write_text("t,x,y,z\n0,1,2,3\n", encoding="utf-8")

    def foreign(path: Path) -> None:
        with h5py.File(path, "w") as f:
            f["x"] = np.arange(3.0)

    def empty(path: Path) -> None:
        path.write_bytes(b"")

    first_demo = "demos/demo_001"
    return {
        "empty.h5": (None, empty),
        "text.h5": (None, text),
        "foreign.h5": (None, foreign),
        "dataset_truncated.h5": ("dataset.h5", lambda p: _truncate(p, 3000)),
        "dataset_newer_version.h5": ("dataset.h5", _set_attr("format_version", np.int64(99))),
        "dataset_no_version.h5": ("dataset.h5", lambda p: _delete_attr(p, "format_version")),
        "dataset_no_demos.h5": ("dataset.h5", _delete("demos")),
        "dataset_missing_velocity.h5": ("dataset.h5", _delete(f"{first_demo}/velocity")),
        "dataset_nan_position.h5": ("dataset.h5", _edit(f"{first_demo}/position", _nan_first)),
        "dataset_short_time.h5": ("dataset.h5", _edit(f"{first_demo}/t", lambda a: a[:-3])),
        "model_truncated.h5": ("model.h5", lambda p: _truncate(p, 5000)),
        "model_negative_covariance.h5": ("model.h5", _edit("position/covariances",
                                                           _negative_last)),
        "model_priors_halved.h5": ("model.h5", _edit("position/priors", lambda a: a * 0.5)),
        "model_nan_mean.h5": ("model.h5", _edit("orientation/means", _nan_first)),
        "model_no_means.h5": ("model.h5", _delete("position/means")),
        "model_means_wrong_shape.h5": ("model.h5", _edit("position/means", lambda a: a[:, :4])),
        "model_format_is_number.h5": ("model.h5", _set_attr("format", np.int64(7))),
        "model_provenance_not_json.h5": ("model.h5", _set_attr("provenance", "{not json")),
        "dataset_has_orientation_text.h5": ("dataset.h5", _set_attr("has_orientation",
                                                                    "False")),
        "rollout_position_only_text.h5": ("rollout.h5", _set_attr("position_only", "no")),
        "rollout_truncated.h5": ("rollout.h5", lambda p: _truncate(p, 4000)),
        "rollout_no_q.h5": ("rollout.h5", _delete("q")),
        "rollout_nan_time.h5": ("rollout.h5", _edit("time", _nan_first)),
    }


def _delete_attr(path: Path, name: str) -> None:
    with h5py.File(path, "a") as f:
        del f.attrs[name]


def make_orientation_only(good: Path) -> None:
    """A demonstration of the orientation alone (``t,qw,qx,qy,qz``), its dataset and model:
    a dataset without positions and a model without a position DS."""
    from dsmp.cli import main

    header = "t,qw,qx,qy,qz"
    rows = [[r[0], *r[4:]] for r in demo_rows()]
    (good / "orientation.csv").write_text(table(rows, header), encoding="utf-8")
    for argv in (["ingest", good / "orientation.csv", "-o", good / "orientation_dataset.h5",
                  "--force"],
                 ["fit", good / "orientation_dataset.h5", "-o", good / "orientation_model.h5",
                  "--components", "2", "--force"]):
        try:
            main([str(a) for a in argv])
        except SystemExit as exc:
            if exc.code:
                raise


def make_good() -> None:
    """The valid files every case starts from, made by dsmp itself."""
    from dsmp.cli import main

    good = HERE / "good"
    good.mkdir(exist_ok=True)
    (good / "demo.csv").write_text(table(demo_rows()), encoding="utf-8")
    for name in ("dataset.h5", "model.h5", "rollout.h5"):
        (good / name).unlink(missing_ok=True)
    for argv in (["ingest", good / "demo.csv", "-o", good / "dataset.h5"],
                 ["fit", good / "dataset.h5", "-o", good / "model.h5", "--components", "2"],
                 ["reproduce", good / "model.h5", "--robot", "none", "--duration", "0.2",
                  "-o", good / "rollout.h5"]):
        try:
            main([str(a) for a in argv])
        except SystemExit as exc:
            if exc.code:
                raise
    make_orientation_only(good)
    (good / "scenario.toml").write_text(
        '[[event]]\ntype = "push"\ntime = 0.1\ndisplacement = [0.01, 0.0, 0.0]\n',
        encoding="utf-8")
    (good / "arm.urdf").write_text(arm([("revolute", LIMIT.format(lower=-2, upper=2))] * 3),
                                   encoding="utf-8")


def write(folder: str, files: dict[str, str | bytes] | dict[str, str]) -> None:
    root = HERE / folder
    shutil.rmtree(root, ignore_errors=True)
    root.mkdir()
    for name, content in files.items():
        if isinstance(content, bytes):
            (root / name).write_bytes(content)
        else:
            (root / name).write_text(content, encoding="utf-8", newline="\n")


def main() -> None:
    sys.path.insert(0, str(HERE.parent.parent))
    make_good()
    write("csv", csv_files())
    write("scenarios", scenario_files())
    write("urdf", urdf_files())
    write("hdf5", {})
    for name, (base, damage) in hdf5_files().items():
        target = HERE / "hdf5" / name
        if base is not None:
            shutil.copyfile(HERE / "good" / base, target)
        damage(target)


if __name__ == "__main__":
    main()
