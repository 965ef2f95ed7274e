"""What a new user meets: reproduce's defaults and options, validate, robots, the shipped
samples (in the wheel, usable by name)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, run_cli

from dsmp.formats.model import read_model
from dsmp.formats.rollout import read_rollout
from dsmp.region import region_of_applicability
from dsmp.sim.reproduce import AUTO_BOUND_FACTOR, parse_duration


@pytest.mark.parametrize("task", ["katana_brick", "hoap3_grasp"])
def test_duration_auto_covers_the_certified_region(sample_files, task: str) -> None:
    """``--duration auto`` is 1.5 x the largest certified arrival-time bound at least, that
    bound is the region study's budget, and every start of the 2x region arrives within it
    (its slowest arrival below the bound: the bound is true, and the duration has room)."""
    policy = read_model(sample_files[task]["model"])
    auto = parse_duration("auto", policy)
    for ds in policy.systems:
        bound = ds.arrival_bound()
        assert bound is not None and bound == pytest.approx(ds.info["arrival_time_bound"])
        result = region_of_applicability(ds, 2.0, 20, 0)
        assert result["time_budget_from"] == "arrival_time_bound"
        assert result["reached_fraction"] == 1.0, result
        assert result["slowest_arrival_s"] <= bound <= auto / AUTO_BOUND_FACTOR * (1 + 1e-12)


def test_reproduce_defaults_tell_the_truth(sample_files, tmp_path: Path, capsys) -> None:
    """--duration auto (10 x the demonstrations' duration), tolerances, --settle, and
    --require-success failing with the file written."""
    model = sample_files["katana_brick"]["model"]
    policy = read_model(model)
    demo = max(float(ds.info["demo_duration"]) for ds in policy.systems)
    bound = max(float(ds.info.get("arrival_time_bound", 0.0)) for ds in policy.systems)
    out = tmp_path / "tight.h5"
    assert run_cli(["reproduce", model, "--robot", "katana", "--pos-tol", "0.0005",
                    "--ori-tol", "0.5", "--settle", "0.5", "-o", out]) == 0
    arrays, attrs = read_rollout(out)
    result = attrs["summary"]
    assert attrs["provenance"]["options"]["duration"] == pytest.approx(
        max(10.0, 10 * demo, 1.5 * bound))
    assert attrs["position_tolerance"] == 0.0005
    assert attrs["orientation_tolerance"] == pytest.approx(math.radians(0.5))
    reached = result["converged_time_s"]
    assert reached is not None and result["final_position_error_m"] <= 0.0005
    assert result["final_orientation_error_deg"] <= 0.5
    assert arrays["time"][-1] == pytest.approx(reached + 0.5, abs=0.003)  # ran on 0.5 s
    capsys.readouterr()
    missed = tmp_path / "missed.h5"
    code = run_cli(["reproduce", model, "--robot", "katana", "--duration", "0.3",
                    "--require-success", "-o", missed])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and err[-1].startswith("error:") and "timeout" in err[-1], err
    assert "file is written" in err[-1] and missed.exists()
    sweep = tmp_path / "sweep"
    code = run_cli(["reproduce", model, "--robot", "katana", "--starts", "2", "--duration",
                    "0.3", "--require-success", "-o", sweep])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and err[-1].startswith("error:") and "2 of 2" in err[-1], err
    assert (sweep / "summary.json").exists()


def test_an_auto_target_is_printed_and_stored(sample_files, tmp_path: Path, capsys) -> None:
    out = tmp_path / "auto.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "ur5",
                    "--target-pose", "auto", "--duration", "0.2", "-o", out]) == 0
    err = capsys.readouterr().err.splitlines()
    line = next(t for t in err if t.startswith("target pose (auto): "))
    pose = line.removeprefix("target pose (auto): ")
    printed = [float(v) for v in pose.split(",")]
    arrays, attrs = read_rollout(out)
    assert np.allclose(printed, attrs["provenance"]["options"]["target_pose"], atol=1e-5)
    # with the start posture it printed too, the same run again, bit for bit
    start_q = next(t for t in err if t.startswith("start q: ")).removeprefix("start q: ")
    again = tmp_path / "again.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "ur5",
                    "--target-pose", pose, "--start-q", start_q.split(" (")[0],
                    "--duration", "0.2", "-o", again]) == 0
    np.testing.assert_array_equal(read_rollout(again)[0]["q"], arrays["q"])


def test_validate_accepts_every_json_dsmp_writes_and_checks_every_file(
        sample_files, tmp_path: Path, capsys) -> None:
    model = sample_files["katana_brick"]["model"]
    region = tmp_path / "region.json"
    assert run_cli(["evaluate", "--model", model, "--region", "1.0", "--starts", "4",
                    "--format", "json", "-o", region]) == 0
    sweep = tmp_path / "sweep"
    assert run_cli(["reproduce", model, "--robot", "none", "--starts", "2", "-o", sweep]) == 0
    metrics = tmp_path / "metrics.json"
    assert run_cli(["evaluate", *sorted(sweep.glob("rollout_*.h5")), "-o", metrics]) == 0
    broken = tmp_path / "broken.json"
    report = json.loads((sweep / "summary.json").read_text())
    report["outcomes"] = {"teleported": 2}
    broken.write_text(json.dumps(report))
    capsys.readouterr()
    code = run_cli(["validate", broken, region, sweep / "summary.json", metrics,
                    tmp_path / "missing.json"])
    out, err = capsys.readouterr()
    assert code != 0
    assert f"{region}: valid dsmp-region" in out and "valid dsmp-sweep" in out
    assert "valid dsmp-metrics" in out
    lines = err.strip().splitlines()  # one error line per bad file, every file checked
    assert len(lines) == 2 and all(line.startswith("error:") for line in lines), lines
    assert "broken.json" in lines[0] and "outcomes" in lines[0]
    assert "missing.json" in lines[1]


def test_robots_describes_a_urdf_and_a_named_arm(capsys) -> None:
    from dsmp.robots import example_robot_data_robots_dir

    urdf = example_robot_data_robots_dir() / "ur_description/urdf/ur3_robot.urdf"
    capsys.readouterr()
    assert run_cli(["robots", urdf, "--json"]) == 0
    described = json.loads(capsys.readouterr().out)
    assert described["nv"] == 6 and len(described["joints"]) == 6
    assert described["ee_frame"] is None and described["suggested_ee_frame"] in described["links"]
    assert all(j["type"] == "revolute" and j["lower"] < j["upper"] for j in described["joints"])
    assert run_cli(["robots", "kinova"]) == 0
    text = capsys.readouterr().out
    assert "continuous" in text and "end-effector frame: j2s6s200_end_effector" in text
    assert run_cli(["robots", "r2d2"]) != 0
    assert capsys.readouterr().err.startswith("error: unknown robot 'r2d2'")



def test_the_wheel_ships_the_samples_and_schemas_usable_by_name(tmp_path: Path) -> None:
    """Built as pip builds it; the unpacked wheel (what an install puts in site-packages)
    finds its scenarios by name and its sample CSVs."""
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps",
                    "--no-build-isolation", "-q", "-w", str(tmp_path)], check=True)
    wheel = next(tmp_path.glob("dsmp-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for needed in ("dsmp/sample_data/scenarios/push.toml", "dsmp/sample_data/hoap3_grasp/demos.csv",
                   "dsmp/sample_data/katana_brick/demo_1.csv", "dsmp/schemas/sweep.schema.json",
                   "dsmp/schemas/region.schema.json", "dsmp/robots/urdf/katana_6dof.urdf"):
        assert needed in names, needed
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    probe = ("from dsmp.samples import resolve_scenario, sample_files;"
             "from dsmp.sim.scenario import load_scenario;"
             "print(resolve_scenario('push'));"
             "print(len(load_scenario(resolve_scenario('push')).events));"
             "print(len(sample_files()['katana_brick']))")
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                            env={"PYTHONPATH": str(site), "PATH": ""}, cwd=tmp_path, check=True)
    push, events, csvs = result.stdout.split()
    assert Path(push).is_relative_to(site) and int(events) >= 1 and int(csvs) == 4, result.stdout


def test_scenarios_by_name_and_the_samples_command(sample_files, tmp_path: Path,
                                                   capsys) -> None:
    out = tmp_path / "pushed.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "none",
                    "--scenario", "push", "-o", out]) == 0
    _, attrs = read_rollout(out)
    assert attrs["events"] and attrs["events"][0]["type"] == "push"
    capsys.readouterr()
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "none",
                    "--scenario", "shove", "-o", tmp_path / "x.h5"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "shove" in err[0] and "push" in err[0], err
    assert not (tmp_path / "x.h5").exists()
    assert run_cli(["samples", "nope"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no sample 'nope'"), err
    assert run_cli(["samples", "katana_brick"]) == 0
    paths = capsys.readouterr().out.split()
    assert len(paths) == 4 and all(Path(p).is_file() for p in paths)
    dataset = tmp_path / "d.h5"
    assert run_cli(["ingest", *paths, "-o", dataset]) == 0


@pytest.mark.parametrize("robot", ["ur3", "ur10", "xarm7", "z1"])
def test_more_example_robot_data_arms_by_name(sample_files, tmp_path: Path, robot: str) -> None:
    out = tmp_path / f"{robot}.h5"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", robot,
                    "--target-pose", "auto", "--require-success", "-o", out]) == 0
    _, attrs = read_rollout(out)
    assert attrs["summary"]["outcome"] == "converged"
    assert attrs["summary"]["joint_limit_violations"] == 0


def test_the_kernel_cache_is_found(tmp_path: Path) -> None:
    """The first-run note looks for numba's index files of every control kernel."""
    from dsmp.cli import kernels_cached

    assert not kernels_cached([tmp_path])
    (tmp_path / "kernel.task-300.py311.nbi").write_bytes(b"")
    assert not kernels_cached([tmp_path])
    (tmp_path / "qp_kernel.qp_data-60.py311.nbi").write_bytes(b"")
    assert not kernels_cached([tmp_path])  # the compiled loop is not there yet
    (tmp_path / "fast_loop.run_steps-337.py311.nbi").write_bytes(b"")
    assert kernels_cached([tmp_path])


def _call_signatures(dispatcher, argtypes: tuple) -> dict[str, tuple]:
    """The argument types with which a compiled kernel, typed for ``argtypes``, calls each
    compiled kernel it calls (numba's type inference alone: no code generated)."""
    from numba.core import compiler, registry, typed_passes, types

    typing, target = registry.cpu_target.typing_context, registry.cpu_target.target_context
    typing.refresh()
    typed = typed_passes.type_inference_stage(
        typing, target, compiler.run_frontend(dispatcher.py_func), argtypes, None)
    calls: dict[str, tuple] = {}
    for expr, signature in typed.calltypes.items():
        if getattr(expr, "op", None) != "call":
            continue
        function = typed.typemap.get(expr.func.name)
        if isinstance(function, types.Dispatcher):
            calls[function.dispatcher.py_func.__name__] = tuple(signature.args)
    return calls


def test_the_kernels_compiled_apart_are_the_ones_the_controller_step_calls() -> None:
    """``dsmp compile`` compiles the step's largest callees by name in one process while the
    other compiles the step: the step loads them from the cache only if it calls them with
    the very signatures compiled (else it compiles second ones, on the critical path). The
    QP is compiled through the NumPy loop's IK, so its signature must be the IK's."""
    from numba import types

    from dsmp import compile as c
    from dsmp.sim import fast_loop, kernel

    f1, i1 = types.float64[::1], types.int64[::1]
    step_calls = _call_signatures(fast_loop.control_step, (f1, i1, f1, f1, types.int64,
                                                           types.int64))
    task_calls = _call_signatures(kernel.task, step_calls["task"])
    leaves = c._leaf_signatures()
    assert step_calls["chain_pose_jacobian"] == leaves["chain_pose_jacobian"]
    assert task_calls["_ds_query"] == leaves["ds_query"]
    assert task_calls["progress_rate"] == leaves["progress_rate"]
    assert task_calls["coupled_rate"] == leaves["coupled_rate"]
    # a process of its own: another test in this worker may have called the QP otherwise
    script = ("from dsmp import compile as c\n"
              "from dsmp.control.box_qp import solve_box_qp\n"
              "from dsmp.control.qp_kernel import qp_data\n"
              "c._qp_part('katana')\n"
              "print(repr([str(s) for s in qp_data.signatures]))\n"
              "print(repr([str(s) for s in solve_box_qp.signatures]))\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True)
    qp, box = (eval(line) for line in done.stdout.splitlines())
    assert qp == [str(step_calls["qp_data"])]
    assert box == [str(step_calls["solve_box_qp"])]


def _tiny_png(path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(1, 1))
    fig.savefig(path)
    plt.close(fig)


def test_report_escapes_values_and_refuses_what_is_not_its_input(sample_files, tmp_path: Path,
                                                                 capsys) -> None:
    """Values from metrics.json reach the page escaped; a malformed region.json, a linked or
    fake PNG are one error line and no page."""
    folder = tmp_path / "task"
    folder.mkdir()
    sweep = tmp_path / "sweep"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "none",
                    "--starts", "1", "-o", sweep]) == 0
    assert run_cli(["evaluate", sweep / "rollout_000.h5", "-o", folder / "metrics.json"]) == 0
    metrics = json.loads((folder / "metrics.json").read_text())
    # no slash: a robot name holding one is a URDF path, shown by its file stem
    metrics["rollouts"][0]["robot"] = "<script>alert(1)"
    (folder / "metrics.json").write_text(json.dumps(metrics))
    _tiny_png(folder / "fig.png")
    page = tmp_path / "report.html"
    assert run_cli(["report", folder, "-o", page]) == 0
    text = page.read_text()
    assert "<script" not in text and "&lt;script&gt;alert(1)" in text
    secret = tmp_path / "secret.txt"
    secret.write_text("password")
    for name, make, phrase in (
            ("region.json", lambda p: p.write_text(json.dumps(
                {"model": "m.h5", "region": [{"system": "position", "starts": "<b>"}]})),
             "region.schema.json"),
            ("leak.png", lambda p: p.symlink_to(secret), "symbolic link"),
            ("fake.png", lambda p: p.write_text("not an image"), "not a PNG")):
        bad = folder / name
        make(bad)
        capsys.readouterr()
        out = tmp_path / f"r-{name}.html"
        code = run_cli(["report", folder, "-o", out])
        err = capsys.readouterr().err.strip().splitlines()
        assert code != 0 and len(err) == 1 and err[0].startswith("error:"), err
        assert phrase in err[0] and name in err[0], err[0]
        assert not out.exists()
        bad.unlink()


@pytest.mark.parametrize("kind", ["external_link", "external_storage", "virtual"])
def test_hdf5_files_never_make_dsmp_read_other_files(sample_files, tmp_path: Path, capsys,
                                                     kind: str) -> None:
    """External links, external raw storage and virtual datasets are refused by every reader
    (one error line naming the object), before anything of the other file is read."""
    import h5py

    secret = tmp_path / "secret.h5"
    with h5py.File(secret, "w") as f:
        f["data"] = np.arange(10.0)
    raw = tmp_path / "raw.bin"
    raw.write_bytes(bytes(80))
    for role, source, commands in (
            ("dataset", sample_files["katana_brick"]["dataset"],
             [["fit", "FILE", "-o", tmp_path / "m.h5"], ["inspect", "FILE"]]),
            ("model", sample_files["katana_brick"]["model"],
             [["reproduce", "FILE", "--robot", "none", "-o", tmp_path / "r.h5"],
              ["validate", "FILE"], ["evaluate", "--model", "FILE"]])):
        crafted = tmp_path / f"{role}-{kind}.h5"
        crafted.write_bytes(Path(source).read_bytes())
        with h5py.File(crafted, "r+") as f:
            if kind == "external_link":
                f["extra"] = h5py.ExternalLink(str(secret), "/data")
            elif kind == "external_storage":
                f.create_dataset("extra", shape=(10,), dtype="f8",
                                 external=[(str(raw), 0, 80)])
            else:
                layout = h5py.VirtualLayout(shape=(10,), dtype="f8")
                layout[:] = h5py.VirtualSource(str(secret), "data", shape=(10,))
                f.create_virtual_dataset("extra", layout)
        for command in commands:
            capsys.readouterr()
            argv = [crafted if a == "FILE" else a for a in command]
            code = run_cli(argv)
            err = capsys.readouterr().err.strip().splitlines()
            assert code != 0 and len(err) == 1 and err[0].startswith("error:"), (command, err)
            assert "'/extra'" in err[0] and crafted.name in err[0], err[0]
    assert not (tmp_path / "m.h5").exists() and not (tmp_path / "r.h5").exists()


def test_one_format_option_and_json_on_stdout(sample_files, tmp_path: Path, capsys) -> None:
    """``--format table|json|csv`` on the commands that report (``--json`` stays as its
    alias), and ``evaluate -o -`` prints exactly the JSON report it would write."""
    import csv
    import io

    capsys.readouterr()
    assert run_cli(["robots", "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert {"katana", "ur5", "panda"} <= {r["name"] for r in rows}
    assert run_cli(["robots", "ur5", "--format", "csv"]) == 0
    joints = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert len(joints) == 6 and float(joints[0]["upper"]) > float(joints[0]["lower"])
    model = sample_files["katana_brick"]["model"]
    assert run_cli(["inspect", model, "--format", "json"]) == 0
    as_format = capsys.readouterr().out
    assert run_cli(["inspect", model, "--json"]) == 0
    assert capsys.readouterr().out == as_format and json.loads(as_format)
    dataset = sample_files["katana_brick"]["dataset"]
    assert run_cli(["inspect", dataset, model, "--format", "json"]) == 0
    both = json.loads(capsys.readouterr().out)
    assert [s["format"] for s in both] == ["dsmp-dataset", "dsmp-model"]
    rollout = tmp_path / "rollout.h5"
    assert run_cli(["reproduce", model, "--robot", "none", "--duration", "0.5", "-o",
                    rollout]) == 0
    written = tmp_path / "metrics.json"
    assert run_cli(["evaluate", rollout, "-o", written]) == 0
    capsys.readouterr()
    assert run_cli(["evaluate", rollout, "-o", "-"]) == 0
    printed = capsys.readouterr().out
    assert json.loads(printed) == json.loads(written.read_text())
    assert not (Path.cwd() / "-").exists()


def test_progress_bars_for_the_long_steps(sample_files, tmp_path: Path, capfd,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """fit, evaluate --model and plot show a bar on a terminal (forced here with
    DSMP_PROGRESS=1); without a terminal, stderr has only the result line."""
    dataset = sample_files["hoap3_grasp"]["dataset"]
    model = tmp_path / "model.h5"
    monkeypatch.setenv("DSMP_PROGRESS", "1")
    capfd.readouterr()
    assert run_cli(["fit", dataset, "--components", "2", "-o", model]) == 0
    assert "fitting" in capfd.readouterr().err
    assert run_cli(["evaluate", "--model", model, "--starts", "5", "-o",
                    tmp_path / "region.json"]) == 0
    assert "region of applicability" in capfd.readouterr().err
    assert run_cli(["plot", "--model", model, "-o", tmp_path / "figs"]) == 0
    assert "figures" in capfd.readouterr().err
    monkeypatch.setenv("DSMP_PROGRESS", "0")
    assert run_cli(["fit", dataset, "--components", "2", "-o", tmp_path / "m2.h5"]) == 0
    assert capfd.readouterr().err.strip().count("\n") == 0


def test_dsmp_compile_runs_every_kernel(capsys) -> None:
    """``dsmp compile`` (make setup runs it) leaves the kernels cached."""
    from dsmp.cli import kernels_cached

    assert run_cli(["compile"]) == 0
    assert "later runs start without compiling" in capsys.readouterr().err
    assert kernels_cached()


def _stub_compile_parts(monkeypatch, leaf) -> None:
    """``dsmp compile``'s two processes with every part stubbed but the leaves (``leaf``)."""
    from dsmp import compile as c

    for part in ("_qp_part", "_fit_part", "_control_part"):
        monkeypatch.setattr(c, part, lambda *args: None)
    monkeypatch.setattr(c, "_small_model", lambda: {"a": "model"})
    monkeypatch.setattr(c, "_compile_leaf", leaf)


def test_dsmp_compile_reports_an_error_of_its_second_process(monkeypatch) -> None:
    """An error in the process that compiles the controller's chain reaches the caller as one
    error naming it, and neither process waits for the other forever."""
    from dsmp import compile as c

    def leaf(name: str) -> None:
        if name == "progress_rate":
            raise ValueError("boom in the chain")

    _stub_compile_parts(monkeypatch, leaf)
    with pytest.raises(RuntimeError, match="boom in the chain"):
        c.compile_kernels(parallel=True)


def test_dsmp_compile_does_not_wait_for_a_second_process_that_died(monkeypatch) -> None:
    from dsmp import compile as c

    def leaf(name: str) -> None:
        if name == "ds_query":
            os._exit(3)  # the child dies before it says the DS query is cached

    _stub_compile_parts(monkeypatch, leaf)
    with pytest.raises(RuntimeError, match="exit code 3"):
        c.compile_kernels(parallel=True)


def test_ingest_reads_a_csv_piped_to_dash(tmp_path: Path) -> None:
    """``dsmp ingest -`` reads the CSV from standard input (named ``<stdin>``); a bad one is
    one error line naming ``<stdin>``."""
    csv = (ROOT / "sample_data" / "katana_brick" / "demo_1.csv").read_bytes()
    out = tmp_path / "dataset.h5"
    done = subprocess.run([sys.executable, "-m", "dsmp", "ingest", "-", "-o", str(out)],
                          input=csv, capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr.decode()
    from dsmp.formats.dataset import read_dataset

    assert read_dataset(out).demos[0].source.startswith("<stdin>")
    bad = subprocess.run([sys.executable, "-m", "dsmp", "ingest", "-", "-o",
                          str(tmp_path / "bad.h5")], input=b"t,x,y,z\n0,1_000,0,0\n",
                         capture_output=True, timeout=120)
    lines = bad.stderr.decode().strip().splitlines()
    assert bad.returncode != 0 and len(lines) == 1 and lines[0].startswith("error: <stdin>:")
    assert not (tmp_path / "bad.h5").exists()


def test_validate_reports_in_every_format(tmp_path: Path, capsys) -> None:
    """``validate --format json|csv`` lists every file with its verdict on stdout; the error
    lines stay on stderr and the exit is non-zero when one is bad."""
    import csv
    import io

    good = ROOT / "tests" / "bad_inputs" / "good" / "model.h5"
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z\n0,1_000,0,0\n")
    capsys.readouterr()
    assert run_cli(["validate", str(good), str(bad), "--format", "json"]) != 0
    captured = capsys.readouterr()
    rows = json.loads(captured.out)
    assert [r["valid"] for r in rows] == [True, False] and rows[0]["kind"] == "dsmp-model"
    assert captured.err.count("\n") == 1 and captured.err.startswith("error: ")
    assert run_cli(["validate", str(good), "--format", "csv"]) == 0
    assert next(iter(csv.DictReader(io.StringIO(capsys.readouterr().out))))["valid"] == "True"
