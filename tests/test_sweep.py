"""Sweeps give the same results whatever runs them: one process, two, or a Dask cluster."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from dsmp.errors import DsmpError
from dsmp.formats.rollout import read_rollout
from dsmp.sweep import run_jobs

SWEEP = ["--robot", "katana", "--starts", "4", "--region", "2.0", "--seed", "3",
         "--perturb", "random", "--duration", "4"]


def _square(x: int) -> int:
    return x * x


def comparable(folder: Path) -> tuple[dict, dict]:
    """summary.json and every rollout's arrays, without the solver timings."""
    report = json.loads((folder / "summary.json").read_text())
    arrays = {}
    for entry in report["rollouts"]:
        entry.pop("qp_time_us")
        entry.pop("loop_step_us")
        data, _ = read_rollout(folder / entry["file"])
        data.pop("qp_time")
        arrays[entry["file"]] = data
    return report, arrays


def assert_same(a: tuple[dict, dict], b: tuple[dict, dict]) -> None:
    assert a[0] == b[0]
    for name, data in a[1].items():
        for key, value in data.items():
            np.testing.assert_array_equal(value, b[1][name][key], err_msg=f"{name}/{key}")


@pytest.fixture(scope="module")
def serial(sample_files, tmp_path_factory) -> tuple[dict, dict]:
    out = tmp_path_factory.mktemp("sweep") / "jobs1"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], *SWEEP, "--jobs", "1",
                    "-o", out]) == 0
    return comparable(out)


def test_two_processes_give_the_same_sweep(sample_files, serial, tmp_path) -> None:
    out = tmp_path / "jobs2"
    assert run_cli(["reproduce", sample_files["katana_brick"]["model"], *SWEEP, "--jobs", "2",
                    "-o", out]) == 0
    assert_same(serial, comparable(out))
    assert serial[0]["starts"] == 4 and len(serial[1]) == 4


def test_a_dask_cluster_gives_the_same_sweep(sample_files, serial, tmp_path) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        out = tmp_path / "dask"
        assert run_cli(["reproduce", sample_files["katana_brick"]["model"], *SWEEP, "--dask",
                        cluster.scheduler_address, "-o", out]) == 0
    assert_same(serial, comparable(out))


def test_results_come_back_in_job_order() -> None:
    assert run_jobs(_square, list(range(7)), n_jobs=2, progress=False) == [
        i * i for i in range(7)]
    with pytest.raises(DsmpError, match="--jobs"):
        run_jobs(_square, [1], n_jobs=0)


def test_an_unreachable_scheduler_is_one_clear_error(sample_files, tmp_path, capsys) -> None:
    out = tmp_path / "nowhere"
    code = run_cli(["reproduce", sample_files["katana_brick"]["model"], *SWEEP, "--dask",
                    "tcp://127.0.0.1:9", "-o", out])
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and "Dask scheduler" in err[-1], err
    assert not out.exists()
    code = run_cli(["reproduce", sample_files["katana_brick"]["model"], "--robot", "none",
                    "--jobs", "2", "-o", tmp_path / "one.h5"])
    assert code != 0 and "give --starts" in capsys.readouterr().err


ROLLOUTS = 24  # more than one chunk per worker; the long sweeps are `make soak`'s


def test_a_sweep_has_the_same_metrics_on_1_2_processes_and_dask(sample_files, tmp_path) -> None:
    """A sweep reproduced and evaluated with --jobs 1, --jobs 2 and --dask on a local cluster
    gives identical metrics (solver timings aside)."""
    distributed = pytest.importorskip("distributed")
    model = sample_files["katana_brick"]["model"]
    sweep = ["--robot", "none", "--starts", str(ROLLOUTS), "--region", "2.0", "--seed", "5",
             "--perturb", "random", "--duration", "1"]
    reports = {}
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        for name, runner in (("jobs1", ["--jobs", "1"]), ("jobs2", ["--jobs", "2"]),
                             ("dask", ["--dask", cluster.scheduler_address])):
            folder = tmp_path / name
            assert run_cli(["reproduce", model, *sweep, *runner, "-o", folder]) == 0
            files = sorted(folder.glob("rollout_*.h5"))
            assert len(files) == ROLLOUTS
            metrics = tmp_path / f"{name}.json"
            assert run_cli(["evaluate", *files, *runner, "--format", "json", "-o",
                            metrics]) == 0
            report = json.loads(metrics.read_text())
            for entry in report["rollouts"]:
                entry["file"] = Path(entry["file"]).name
                entry.pop("qp")
            report["aggregate"]["metrics"] = {k: v for k, v in
                                              report["aggregate"]["metrics"].items()
                                              if not k.startswith("qp.")}
            reports[name] = report
    assert reports["jobs1"] == reports["jobs2"] == reports["dask"]
    assert reports["jobs1"]["aggregate"]["count"] == ROLLOUTS
