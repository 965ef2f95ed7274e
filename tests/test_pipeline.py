"""ingest -> fit on the sample tasks and on synthetic CSVs: content, schemas, determinism."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import ROOT, SAMPLE, TASKS, run_cli

from dsmp.formats.dataset import read_dataset
from dsmp.formats.hdf5 import describe
from dsmp.formats.model import read_model
from dsmp.region import region_of_applicability
from dsmp.rotations import quat_multiply, quat_rotate, rotation_angle, rotvec_to_quat
from dsmp.summary import model_summary
from dsmp.validate import check, validate_file


def write_csv(path: Path, header: list[str], rows: np.ndarray) -> Path:
    lines = [",".join(header)] + [",".join(f"{v:.9g}" for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def synthetic_demo(seed: int, n: int = 120, dt: float = 0.02) -> dict[str, np.ndarray]:
    """A smooth curved approach to a target pose, world frame, with its target."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    s = t / t[-1]
    ease = 10 * s**3 - 15 * s**4 + 6 * s**5
    start = np.array([0.2, -0.1, 0.15]) + 0.02 * rng.normal(size=3)
    rel = (1 - ease)[:, None] * start + 0.05 * np.sin(np.pi * ease)[:, None] * [0, 0, 1]
    rel_rv = (1 - ease)[:, None] * np.array([0.3, -0.5, 0.8])
    target_p = np.array([0.4, 0.1, 0.2])
    target_q = rotvec_to_quat(np.array([0.0, 0.2, 0.4]))
    pos = target_p + quat_rotate(np.broadcast_to(target_q, (n, 4)), rel)
    quat = quat_multiply(np.broadcast_to(target_q, (n, 4)), rotvec_to_quat(rel_rv))
    return {"t": t, "pos": pos, "quat": quat, "target_p": target_p, "target_q": target_q,
            "rel": rel, "rel_rv": rel_rv}


FULL_HEADER = ["t", "x", "y", "z", "qw", "qx", "qy", "qz", "target_x", "target_y", "target_z",
               "target_qw", "target_qx", "target_qy", "target_qz"]


def full_rows(d: dict[str, np.ndarray]) -> np.ndarray:
    n = len(d["t"])
    return np.hstack([d["t"][:, None], d["pos"], d["quat"], np.tile(d["target_p"], (n, 1)),
                      np.tile(d["target_q"], (n, 1))])


# ---- the sample tasks -------------------------------------------------------------------------
@pytest.mark.parametrize("task", sorted(TASKS))
def test_sample_files_match_their_schemas(sample_files, task: str) -> None:
    files = sample_files[task]
    assert validate_file(files["dataset"]) == "dsmp-dataset"
    assert validate_file(files["model"]) == "dsmp-model"
    check(describe(files["model"]), "model.schema.json", files["model"])
    for csv in TASKS[task][0]:
        assert validate_file(csv) == "demo-csv"


@pytest.mark.parametrize("task", sorted(TASKS))
def test_dataset_is_in_the_target_frame(sample_files, task: str) -> None:
    dataset = read_dataset(sample_files[task]["dataset"])
    assert len(dataset.demos) == 4 and dataset.position_dim == 3 and dataset.has_orientation
    for demo in dataset.demos:
        assert np.linalg.norm(demo.position[-1]) < 0.006  # ends at the target (noise, trim)
        assert np.linalg.norm(demo.position[0]) > 0.05
        assert np.degrees(rotation_angle(demo.quaternion[-1])) < 5
        assert demo.quaternion[-1, 0] > 0  # anchored at +identity
        dots = np.einsum("ij,ij->i", demo.quaternion[1:], demo.quaternion[:-1])
        assert dots.min() > 0.99  # sign-continuous
        np.testing.assert_allclose(np.linalg.norm(demo.axis_angle[:, :3], axis=1), 1, atol=1e-9)
        assert demo.trimmed[0] > 0 and demo.trimmed[1] == 0  # the still head only (default)
        assert np.all(np.diff(demo.t) > 0) and demo.t[0] == 0


@pytest.mark.parametrize("task", sorted(TASKS))
def test_provenance_records_inputs_and_options(sample_files, task: str) -> None:
    dataset = read_dataset(sample_files[task]["dataset"])
    recorded = {i["file"]: i["sha256"] for i in dataset.provenance["inputs"]}
    for csv in TASKS[task][0]:
        assert recorded[csv.name] == hashlib.sha256(csv.read_bytes()).hexdigest()
    assert dataset.provenance["options"]["window_s"] == 0.15
    policy = read_model(sample_files[task]["model"])
    digest = hashlib.sha256(Path(sample_files[task]["dataset"]).read_bytes()).hexdigest()
    assert policy.provenance["dataset"]["sha256"] == digest
    assert policy.provenance["fit_options"]["seed"] == 1
    for ds in policy.systems:
        assert ds.info["reg_covar"] > 0 and len(ds.info["reg_diagonal"]) == 2 * ds.dim


@pytest.mark.parametrize("task", sorted(TASKS))
def test_position_rollout_follows_each_demonstration(sample_files, task: str) -> None:
    """The position DS rolled out from each demo's start stays near that demo's path."""
    dataset = read_dataset(sample_files[task]["dataset"])
    policy = read_model(sample_files[task]["model"])
    report = []
    for demo in dataset.demos:
        dt = float(np.median(np.diff(demo.t)))
        path = policy.position.integrate(demo.position[0], dt, len(demo.t) - 1)
        length = np.trapezoid(np.linalg.norm(demo.velocity, axis=1), demo.t)
        # distance from each rollout point to the demonstrated path, and time-aligned
        gaps = np.linalg.norm(path[:, None, :] - demo.position[None, :, :], axis=2).min(axis=1)
        aligned = np.linalg.norm(path - demo.position, axis=1)
        report.append((demo.name, gaps.mean() / length, aligned.mean() / length))
    message = "; ".join(f"{n}: path gap {a:.1%}, time-aligned {b:.1%} of path length"
                        for n, a, b in report)
    assert max(a for _, a, _ in report) < 0.04, message


@pytest.mark.parametrize("task", sorted(TASKS))
def test_gmr_explains_the_demonstrated_velocities(sample_files, task: str) -> None:
    dataset = read_dataset(sample_files[task]["dataset"])
    policy = read_model(sample_files[task]["model"])
    states = np.concatenate([d.position for d in dataset.demos])
    velocities = np.concatenate([d.velocity for d in dataset.demos])
    predicted = policy.position.velocity_batch(states)
    r2 = 1 - ((predicted - velocities) ** 2).sum() / ((velocities - velocities.mean(0)) ** 2).sum()
    # the demonstrated velocities carry tracker noise (worst at 50 Hz on the short HOAP-3 paths,
    # and in the still tail at the target, where the velocity is noise alone)
    assert r2 > 0.7, f"R^2 of the position GMR on its training data: {r2:.3f}"


def test_model_is_much_smaller_than_the_demonstrations(sample_files) -> None:
    summary = model_summary(sample_files["katana_brick"]["model"])
    assert summary["parameter_bytes"] * 5 < summary["demonstration_bytes"], summary


def test_ingest_and_fit_are_deterministic(tmp_path: Path) -> None:
    csvs, ingest_opts, _ = TASKS["katana_brick"]
    arrays = []
    for run in range(2):
        dataset, model = tmp_path / f"d{run}.h5", tmp_path / f"m{run}.h5"
        assert run_cli(["ingest", *csvs, "-o", dataset, *ingest_opts]) == 0
        assert run_cli(["fit", dataset, "--components", "auto", "--max-components", "4",
                        "--init", "kmeans++", "--seed", "7", "-o", model]) == 0
        found = {}
        for path in (dataset, model):
            with h5py.File(path) as f:
                f.visititems(lambda name, obj, found=found, path=path: found.__setitem__(
                    f"{path.stem[0]}/{name}", obj[()]) if isinstance(obj, h5py.Dataset) else None)
        arrays.append(found)
    assert arrays[0].keys() == arrays[1].keys() and len(arrays[0]) > 20
    for key in arrays[0]:
        np.testing.assert_array_equal(arrays[0][key], arrays[1][key], err_msg=key)


def test_seeds_change_kmeanspp_fits(tmp_path: Path, sample_files) -> None:
    dataset = sample_files["katana_brick"]["dataset"]
    means = []
    for seed in (1, 2):
        model = tmp_path / f"m{seed}.h5"
        assert run_cli(["fit", dataset, "--components", "6", "--init", "kmeans++",
                        "--seed", seed, "-o", model]) == 0
        means.append(read_model(model).position.gmr.means)
    assert not np.array_equal(means[0], means[1])


# ---- synthetic CSVs: units, frames, layouts ---------------------------------------------------
def test_target_frame_and_units(tmp_path: Path) -> None:
    d = synthetic_demo(0)
    rows = full_rows(d)
    write_csv(tmp_path / "m.csv", FULL_HEADER, rows)
    mm = rows.copy()
    mm[:, [1, 2, 3, 8, 9, 10]] *= 1000
    write_csv(tmp_path / "mm.csv", FULL_HEADER, mm)
    for name, unit in (("m", "m"), ("mm", "mm")):
        assert run_cli(["ingest", tmp_path / f"{name}.csv", "--length-unit", unit, "--trim",
                        "none", "-o", tmp_path / f"{name}.h5"]) == 0
    a = read_dataset(tmp_path / "m.h5").demos[0]
    b = read_dataset(tmp_path / "mm.h5").demos[0]
    np.testing.assert_allclose(a.position, d["rel"], atol=1e-8)
    np.testing.assert_allclose(a.rotvec, d["rel_rv"], atol=1e-8)
    np.testing.assert_allclose(b.position, a.position, atol=1e-8)
    np.testing.assert_allclose(b.velocity, a.velocity, atol=1e-6)


def test_without_target_columns_the_final_sample_is_the_target(tmp_path: Path) -> None:
    d = synthetic_demo(1)
    write_csv(tmp_path / "a.csv", FULL_HEADER[:8], full_rows(d)[:, :8])
    assert run_cli(["ingest", tmp_path / "a.csv", "--trim", "none", "-o", tmp_path / "a.h5"]) == 0
    demo = read_dataset(tmp_path / "a.h5").demos[0]
    np.testing.assert_allclose(demo.position[-1], 0, atol=1e-12)
    np.testing.assert_allclose(demo.rotvec[-1], 0, atol=1e-12)
    np.testing.assert_allclose(demo.position, d["rel"] - d["rel"][-1], atol=1e-8)


def test_moving_target_is_followed_sample_by_sample(tmp_path: Path) -> None:
    d = synthetic_demo(2)
    rows = full_rows(d)
    shift = np.outer(d["t"], [0.05, -0.02, 0.01])
    rows[:, 1:4] += shift  # the object slides and the hand follows it
    rows[:, 8:11] += shift
    write_csv(tmp_path / "a.csv", FULL_HEADER, rows)
    assert run_cli(["ingest", tmp_path / "a.csv", "--trim", "none", "-o", tmp_path / "a.h5"]) == 0
    demo = read_dataset(tmp_path / "a.h5").demos[0]
    np.testing.assert_allclose(demo.position, d["rel"], atol=1e-8)


def test_axis_angle_and_quaternion_inputs_agree(tmp_path: Path) -> None:
    d = synthetic_demo(3)
    rows = full_rows(d)
    write_csv(tmp_path / "q.csv", FULL_HEADER, rows)
    q = d["quat"] * np.sign(d["quat"][:, :1])
    phi = rotation_angle(q)
    axis = q[:, 1:] / np.linalg.norm(q[:, 1:], axis=1, keepdims=True)
    aa_header = [*FULL_HEADER[:4], "sx", "sy", "sz", "phi", *FULL_HEADER[8:]]
    aa_rows = np.hstack([rows[:, :4], axis, np.degrees(phi)[:, None], rows[:, 8:]])
    write_csv(tmp_path / "aa.csv", aa_header, aa_rows)
    assert run_cli(["ingest", tmp_path / "q.csv", "-o", tmp_path / "q.h5"]) == 0
    assert run_cli(["ingest", tmp_path / "aa.csv", "--angle-unit", "deg",
                    "-o", tmp_path / "aa.h5"]) == 0
    a = read_dataset(tmp_path / "q.h5").demos[0]
    b = read_dataset(tmp_path / "aa.h5").demos[0]
    np.testing.assert_allclose(b.rotvec, a.rotvec, atol=1e-6)
    np.testing.assert_allclose(b.quaternion, a.quaternion, atol=1e-6)


@pytest.mark.parametrize(
    ("columns", "position_dim", "has_orientation"),
    [([0, 1, 2, 3], 3, False), ([0, 4, 5, 6, 7], 0, True), ([0, 1, 2], 2, False)],
    ids=["position-only", "orientation-only", "planar"],
)
def test_partial_layouts_ingest_and_fit(tmp_path: Path, columns, position_dim,
                                        has_orientation) -> None:
    csvs = []
    for seed in range(3):
        d = synthetic_demo(10 + seed)
        rows = full_rows(d)
        csvs.append(write_csv(tmp_path / f"d{seed}.csv", [FULL_HEADER[c] for c in columns],
                              rows[:, columns]))
    assert run_cli(["ingest", *csvs, "-o", tmp_path / "d.h5"]) == 0
    dataset = read_dataset(tmp_path / "d.h5")
    assert dataset.position_dim == position_dim and dataset.has_orientation == has_orientation
    assert run_cli(["fit", tmp_path / "d.h5", "--max-components", "3",
                    "-o", tmp_path / "m.h5"]) == 0
    policy = read_model(tmp_path / "m.h5")
    assert (policy.position is not None) == bool(position_dim)
    assert (policy.orientation is not None) == has_orientation
    assert validate_file(tmp_path / "m.h5") == "dsmp-model"
    assert run_cli(["fit", tmp_path / "d.h5", "--orientation", "axis-angle",
                    "--components", "2", "-o", tmp_path / "m2.h5"]) == 0


def test_fit_only_one_system(tmp_path: Path, sample_files) -> None:
    dataset = sample_files["hoap3_grasp"]["dataset"]
    assert run_cli(["fit", dataset, "--only", "position", "--components", "3",
                    "-o", tmp_path / "p.h5"]) == 0
    policy = read_model(tmp_path / "p.h5")
    # K = 3 fitted components, and the broad background one (--background, default 1e-3)
    assert policy.orientation is None and policy.position.info["n_components"] == 3
    assert policy.position.gmr.n_components == 4


def test_axis_angle_model_has_a_documented_attractor(sample_files, tmp_path: Path) -> None:
    model = tmp_path / "aa.h5"
    assert run_cli(["fit", sample_files["hoap3_grasp"]["dataset"], "--orientation", "axis-angle",
                    "--components", "4", "-o", model]) == 0
    policy = read_model(model)
    ds = policy.orientation
    assert ds.representation == "axis-angle" and ds.dim == 4
    assert ds.attractor[3] == 0.0
    assert abs(np.linalg.norm(ds.attractor[:3]) - 1.0) < 1e-12


def test_inspect_json_is_stable(sample_files, capsys) -> None:
    outputs = []
    for _ in range(2):
        assert run_cli(["inspect", "--json", sample_files["katana_brick"]["model"]]) == 0
        outputs.append(capsys.readouterr().out)
    assert outputs[0] == outputs[1]
    summary = json.loads(outputs[0])
    assert set(summary["systems"]) == {"position", "orientation", "coupling"}
    assert SAMPLE.exists()


@pytest.mark.parametrize("task", sorted(TASKS))
def test_global_reaches_the_target_from_the_2x_region(sample_files, task: str) -> None:
    """The default fit (a certified mode for each DS) converges from every start in the 2x
    region."""
    policy = read_model(sample_files[task]["model"])
    for ds in policy.systems:
        assert ds.stability in ("global", "lpv", "diffeo")
        result = region_of_applicability(ds, factor=2.0, n_starts=40, seed=0)
        assert result["reached_fraction"] == 1.0, result


def test_evaluate_region_cli(sample_files, tmp_path: Path, capsys) -> None:
    model = sample_files["hoap3_grasp"]["model"]
    assert run_cli(["evaluate", "--model", model, "--region", "2.0", "--starts", "20"]) == 0
    table = capsys.readouterr().out
    assert "position" in table and "100.0%" in table
    out = tmp_path / "region.json"
    assert run_cli(["evaluate", "--model", model, "--starts", "20", "--format", "json",
                    "-o", out]) == 0
    report = json.loads(out.read_text())
    assert [r["system"] for r in report["region"]] == ["position", "orientation"]
    assert all(r["reached_fraction"] == 1.0 for r in report["region"])
    # the same inputs give the same bytes
    again = tmp_path / "again.json"
    assert run_cli(["evaluate", "--model", model, "--starts", "20", "--format", "json",
                    "-o", again]) == 0
    assert again.read_bytes() == out.read_bytes()


@pytest.mark.parametrize(
    ("argv", "phrases"),
    [
        (["fit", "DATASET", "--decay-rate", "-1", "-o", "OUT"], ["--decay-rate"]),
        (["fit", "DATASET", "--lyapunov-terms", "-1", "-o", "OUT"], ["--lyapunov-terms"]),
        (["fit", "DATASET", "--local-radius", "0", "-o", "OUT"], ["--local-radius"]),
        (["fit", "DATASET", "--stability", "magic", "-o", "OUT"], ["--stability", "magic"]),
        (["evaluate", "--model", "DATASET", "-o", "OUT"], ["dataset.h5", "dsmp-model"]),
        (["evaluate", "--model", "MODEL", "--region", "0", "-o", "OUT"], ["--region"]),
        (["evaluate", "--model", "MODEL", "--time-budget", "-2", "-o", "OUT"], ["--time-budget"]),
        (["evaluate", "--model", "MODEL", "-o", "MISSING/region.json"], ["does not exist"]),
        (["reproduce", "MODEL", "--robot", "none", "--starts", "2", "-o", "MISSING/sweep"],
         ["does not exist"]),
        (["reproduce", "MODEL", "--robot", "none", "--starts", "0", "-o", "OUT"], ["--starts"]),
    ],
)
def test_stability_region_and_sweep_options_bad_input(sample_files, tmp_path: Path, capsys,
                                                      argv, phrases) -> None:
    names = {"DATASET": str(sample_files["katana_brick"]["dataset"]),
             "MODEL": str(sample_files["katana_brick"]["model"]),
             "OUT": str(tmp_path / "out.h5"),
             "MISSING/region.json": str(tmp_path / "missing" / "region.json"),
             "MISSING/sweep": str(tmp_path / "missing" / "sweep")}
    argv = [names.get(a, a) for a in argv]
    before = {p.name for p in tmp_path.iterdir()}
    code = run_cli(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and err[0].startswith("error:"), err
    for phrase in phrases:
        assert phrase in err[0], err[0]
    assert {p.name for p in tmp_path.iterdir()} == before  # nothing written


# ---- evaluate rollouts, plot, report ---------------------------------------------------------

@pytest.fixture(scope="module")
def katana_rollout(sample_files, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rollouts") / "push.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "katana",
                    "--scenario", ROOT / "sample_data" / "scenarios" / "push.toml", "-o",
                    out]) == 0
    return out


def test_evaluate_rollouts_json_csv_table_and_require_success(sample_files, katana_rollout,
                                                              tmp_path, capsys) -> None:
    from dsmp.validate import validate_file

    dataset = sample_files["katana_brick"]["dataset"]
    out = tmp_path / "metrics.json"
    assert run_cli(["evaluate", katana_rollout, "--dataset", dataset, "--require-success",
                    "--format", "json", "-o", out]) == 0
    assert validate_file(out) == "dsmp-metrics"
    first = out.read_bytes()
    again = tmp_path / "again.json"
    assert run_cli(["evaluate", katana_rollout, "--dataset", dataset, "--format", "json",
                    "-o", again]) == 0
    assert again.read_bytes() == first  # byte-stable
    capsys.readouterr()
    assert run_cli(["evaluate", katana_rollout, "--format", "csv"]) == 0
    csv_lines = capsys.readouterr().out.strip().splitlines()
    assert len(csv_lines) == 2 and csv_lines[0].startswith("file,")
    assert run_cli(["evaluate", katana_rollout]) == 0
    assert "1 succeeded" in capsys.readouterr().out
    # a tolerance the rollout misses: the report is still written, the exit code says so
    strict = tmp_path / "strict.json"
    assert run_cli(["evaluate", katana_rollout, "--pos-tol", "1e-6", "--require-success",
                    "-o", strict]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1 of 1 rollouts missed" in err[0], err
    assert json.loads(strict.read_text())["aggregate"]["successes"] == 0


@pytest.mark.parametrize(
    ("extra", "phrases"),
    [
        (["DATASET"], ["dataset.h5", "not a rollout"]),
        (["ROLLOUT", "--dataset", "PLANAR"], ["planar.h5", "2-D"]),
        (["ROLLOUT", "--format", "xml"], ["xml"]),
        (["ROLLOUT", "--model", "MODEL"], ["not both"]),
        ([], ["ROLLOUT.h5"]),
    ],
)
def test_evaluate_rollouts_bad_input(sample_files, katana_rollout, tmp_path, capsys, extra,
                                     phrases) -> None:
    planar = tmp_path / "planar.h5"
    csv = tmp_path / "planar.csv"
    csv.write_text("t,x,y\n" + "".join(f"{i * 0.01},{0.1 - i * 0.001},{0.05 - i * 0.0005}\n"
                                       for i in range(101)))
    assert run_cli(["ingest", csv, "-o", planar]) == 0
    names = {"DATASET": sample_files["katana_brick"]["dataset"], "ROLLOUT": katana_rollout,
             "MODEL": sample_files["katana_brick"]["model"], "PLANAR": planar}
    capsys.readouterr()
    out = tmp_path / "metrics.json"
    code = run_cli(["evaluate", *[names.get(a, a) for a in extra], "-o", out])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and err[0].startswith("error:"), err
    for phrase in phrases:
        assert phrase in err[0], err[0]
    assert not out.exists() and not list(tmp_path.glob(".metrics.json.*"))


def test_plot_and_report_write_every_figure_into_one_page(sample_files, katana_rollout,
                                                          tmp_path) -> None:
    from dsmp.plot import HEIGHT_PX, WIDTH_PX, png_stats

    task = sample_files["katana_brick"]
    folder = tmp_path / "katana_brick"
    assert run_cli(["plot", katana_rollout, "--dataset", task["dataset"], "--model",
                    task["model"], "-o", folder]) == 0
    names = sorted(p.name for p in folder.glob("*.png"))
    assert names == ["paths.png", "phase_orientation.png", "phase_position.png",
                     "push_joints.png", "push_timeline.png", "streamlines.png"]
    for png in folder.glob("*.png"):
        width, height, std = png_stats(png)
        assert (width, height) == (WIDTH_PX, HEIGHT_PX) and std > 0.03, png.name
    assert run_cli(["evaluate", katana_rollout, "-o", folder / "metrics.json"]) == 0
    page = tmp_path / "report.html"
    assert run_cli(["report", folder, "-o", page]) == 0
    text = page.read_text()
    assert text.count("data:image/png;base64,") == len(names)
    assert "push.h5" in text and "1 of 1 rollouts" in text
    assert "<script" not in text and "src=\"http" not in text  # no network
    # figures in pipeline order, each with a caption; the version and date at the end
    order = [text.index(f"<code>{n}</code>") for n in
             ("paths.png", "phase_position.png", "phase_orientation.png", "streamlines.png",
              "push_timeline.png", "push_joints.png")]
    assert order == sorted(order)
    assert "Rollout &#x27;push&#x27;: joint trajectories against their limits." in text
    assert "Generated by dsmp " in text and " UTC." in text
    # with the dataset and the model beside the figures: their summaries, as inspect's
    shutil.copy(task["dataset"], folder / "dataset.h5")
    shutil.copy(task["model"], folder / "model.h5")
    assert run_cli(["report", folder, "-o", page, "--force"]) == 0
    text = page.read_text()
    assert text.count("<pre>") == 2 and "<h3>Model</h3>" in text
    # the region study's table: each distance with its DS's unit, as evaluate --model prints
    assert run_cli(["evaluate", "--model", task["model"], "--region", "2.0", "--starts", "4",
                    "-o", folder / "region.json"]) == 0
    assert run_cli(["report", folder, "-o", page, "--force"]) == 0
    rows = page.read_text().split("max final distance")[1].split("</table>")[0]
    assert re.search(r"<td>[0-9.e+-]+ mm</td>", rows) and re.search(r"<td>[0-9.e+-]+ deg</td>",
                                                                   rows), rows
    assert run_cli(["report", tmp_path / "missing", "-o", tmp_path / "r2.html"]) != 0
    assert not (tmp_path / "r2.html").exists()


@pytest.mark.parametrize(
    ("argv", "phrases"),
    [
        (["plot", "-o", "OUT/figs"], ["nothing to plot"]),
        (["plot", "--dataset", "DATASET", "-o", "OUT/missing/figs"], ["does not exist"]),
        (["plot", "--model", "DATASET", "-o", "OUT/figs"], ["dataset.h5", "dsmp-model"]),
        (["plot", "--model", "MODEL", "--region", "0", "-o", "OUT/figs"], ["--region"]),
        (["evaluate", "ROLLOUT", "--jobs", "0"], ["--jobs"]),
        (["report", "OUT/none", "-o", "OUT/r.html"], ["not a folder"]),
    ],
)
def test_plot_report_and_parallel_evaluate_bad_input(sample_files, katana_rollout, tmp_path,
                                                     capsys, argv, phrases) -> None:
    names = {"DATASET": str(sample_files["katana_brick"]["dataset"]),
             "MODEL": str(sample_files["katana_brick"]["model"]), "ROLLOUT": str(katana_rollout)}
    args = [names.get(a, a.replace("OUT", str(tmp_path))) for a in argv]
    capsys.readouterr()
    code = run_cli(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and err[0].startswith("error:"), err
    for phrase in phrases:
        assert phrase in err[0], err[0]
    assert not (tmp_path / "figs").exists() and not (tmp_path / "r.html").exists()
