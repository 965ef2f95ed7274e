"""Every user mistake is one ``error:`` line naming the file, a non-zero exit, nothing written.

The CLI is called in-process through :func:`dsmp.cli.main` (fast); two tests run the real
``dsmp`` console script in a subprocess to show the same holds end to end.  All bad inputs are
built in ``tmp_path`` from a small valid demonstration made here (no sample data).

The contract checked for every case (:func:`assert_user_error`):

* a non-zero exit code, and no exception other than ``SystemExit`` escapes ``main``
  (in a subprocess: no ``Traceback`` on stderr);
* stderr is exactly one line, beginning ``error:``, holding the file's name and key phrases
  (for CSVs the line number and the column name where one applies);
* nothing on stdout;
* no output file and no ``.<name>.*.tmp`` temporary in the output directory, and no file under
  ``tmp_path`` created, changed or removed (inputs byte-for-byte unchanged).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import valid_demo_rows

from dsmp.cli import main

# --------------------------------------------------------------------------------------------
# helpers: a valid demonstration CSV that a test can mutate
# --------------------------------------------------------------------------------------------

QUAT_HEADER = ["t", "x", "y", "z", "qw", "qx", "qy", "qz"]
AXIS_HEADER = ["t", "x", "y", "z", "sx", "sy", "sz", "phi"]


@dataclass
class DemoCsv:
    """A demonstration table as strings; line numbers are the file's (header = line 1)."""

    header: list[str]
    rows: list[list[str]]

    @classmethod
    def valid(cls, n: int = 30, dt: float = 0.05, orientation: str = "quaternion",
              t0: float = 0.0) -> DemoCsv:
        """A smooth 3-D reach that keeps moving (nothing trimmed) and turns to identity."""
        header = list(QUAT_HEADER if orientation == "quaternion" else AXIS_HEADER)
        rows = valid_demo_rows(n, dt, orientation, t0)
        return cls(header, rows)

    def row(self, line: int) -> list[str]:
        return self.rows[line - 2]

    def set(self, line: int, column: str, value: str) -> DemoCsv:
        self.row(line)[self.header.index(column)] = value
        return self

    def keep_columns(self, *names: str) -> DemoCsv:
        ix = [self.header.index(n) for n in names]
        self.header = list(names)
        self.rows = [[r[i] for i in ix] for r in self.rows]
        return self

    def add_column(self, name: str, value: str, at: int | None = None) -> DemoCsv:
        at = len(self.header) if at is None else at
        self.header.insert(at, name)
        for r in self.rows:
            r.insert(at, value)
        return self

    def text(self) -> str:
        return "\n".join(",".join(r) for r in [self.header, *self.rows]) + "\n"

    def write(self, path: Path) -> Path:
        path.write_text(self.text(), encoding="utf-8")
        return path


def multi_demo_csv(ids: list[str], n: int = 10) -> DemoCsv:
    """One file holding several demonstrations (a ``demo`` column), each its own time axis."""
    table = DemoCsv([], [])
    for demo_id in ids:
        one = DemoCsv.valid(n=n).add_column("demo", demo_id, at=1)
        table.header = one.header
        table.rows += one.rows
    return table


# --------------------------------------------------------------------------------------------
# running the CLI and checking the error contract
# --------------------------------------------------------------------------------------------


def run_ok(argv: list[str | Path]) -> None:
    """Run a command that must succeed (in-process ``main`` returns normally on success)."""
    main([str(a) for a in argv])


def run_error(argv: list[str | Path], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Run a command that must fail; only ``SystemExit`` may leave ``main``."""
    capsys.readouterr()  # drop anything printed while building the inputs
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in argv])
    captured = capsys.readouterr()
    code = info.value.code
    return (code if isinstance(code, int) else 1 if code else 0), captured.out, captured.err


def snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def leftover_temporaries(output: Path) -> list[Path]:
    if not output.parent.is_dir():
        return []
    return sorted(output.parent.glob(f".{output.name}.*.tmp"))


def assert_user_error(code: int, out: str, err: str, output: Path | None,
                      expect: tuple[str, ...], lead: str | None = None) -> str:
    """The whole contract; returns the error line."""
    assert code != 0, f"exit code 0 for a user mistake; stderr={err!r}"
    assert "Traceback" not in err, err
    lines = err.splitlines()
    assert len(lines) == 1, f"expected exactly one stderr line, got {len(lines)}: {err!r}"
    line = lines[0]
    assert line.startswith("error: "), line
    assert err == line + "\n", repr(err)
    assert out == "", f"stdout should be empty on error, got {out!r}"
    if lead is not None:
        assert line.startswith(f"error: {lead}"), f"{line!r} should name {lead} first"
    for phrase in expect:
        assert phrase in line, f"{phrase!r} not in {line!r}"
    if output is not None:
        assert not output.exists(), f"{output} left behind"
        assert leftover_temporaries(output) == [], leftover_temporaries(output)
    return line


@dataclass
class Case:
    """One mistake: the command, where it would write, what the error line must say."""

    argv: list[str | Path]
    output: Path | None
    expect: tuple[str, ...]
    lead: str | None = None  # the file the line must name first, when several are mentioned
    inputs: list[Path] = field(default_factory=list)  # must exist and stay byte-identical


def out_path(tmp_path: Path, name: str = "result.h5") -> Path:
    d = tmp_path / "out"
    d.mkdir(exist_ok=True)
    return d / name


def check_case(case: Case, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    for p in case.inputs:
        assert p.exists(), f"test bug: input {p} was not created"
    before = snapshot(tmp_path)
    code, out, err = run_error(case.argv, capsys)
    line = assert_user_error(code, out, err, case.output, case.expect, case.lead)
    after = snapshot(tmp_path)
    assert after.keys() == before.keys(), f"files created/removed: {after.keys() ^ before.keys()}"
    changed = [k for k in before if before[k] != after[k]]
    assert changed == [], f"inputs modified: {changed}"
    return line


# --------------------------------------------------------------------------------------------
# shared valid files (built once through the CLI)
# --------------------------------------------------------------------------------------------


@dataclass
class Pipeline:
    csv: Path
    dataset: Path
    model: Path


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory: pytest.TempPathFactory) -> Pipeline:
    root = tmp_path_factory.mktemp("pipeline")
    csv = DemoCsv.valid().write(root / "demo.csv")
    dataset = root / "dataset.h5"
    model = root / "model.h5"
    run_ok(["ingest", csv, "-o", dataset])
    run_ok(["fit", dataset, "-o", model, "--components", "2"])
    return Pipeline(csv, dataset, model)


def copy_in(src: Path, tmp_path: Path, name: str | None = None) -> Path:
    dst = tmp_path / (name or src.name)
    shutil.copyfile(src, dst)
    return dst


# --------------------------------------------------------------------------------------------
# ingest mistakes
# --------------------------------------------------------------------------------------------


def ingest_case(tmp_path: Path, name: str, table: DemoCsv | str, expect: tuple[str, ...],
                extra: tuple[str, ...] = (), names_file: bool = True) -> Case:
    path = tmp_path / name
    if isinstance(table, str):
        path.write_text(table, encoding="utf-8")
    else:
        table.write(path)
    out = out_path(tmp_path, "dataset.h5")
    return Case(["ingest", path, "-o", out, *extra], out,
                (name, *expect) if names_file else expect, inputs=[path])


def c_empty(tmp_path: Path) -> Case:
    return ingest_case(tmp_path, "empty.csv", "", ("empty file",))


def c_header_only(tmp_path: Path) -> Case:
    return ingest_case(tmp_path, "header_only.csv", ",".join(QUAT_HEADER) + "\n",
                       ("header only",))


def c_missing_t(tmp_path: Path) -> Case:
    table = DemoCsv.valid().keep_columns(*QUAT_HEADER[1:])
    return ingest_case(tmp_path, "no_t.csv", table, ("missing column 't'",))


def c_unknown_column(tmp_path: Path) -> Case:
    table = DemoCsv.valid().add_column("speed", "0.1")
    return ingest_case(tmp_path, "unknown_col.csv", table, ("unknown column 'speed'",))


def c_both_orientations(tmp_path: Path) -> Case:
    table = DemoCsv.valid()
    for name, value in zip(("sx", "sy", "sz", "phi"), ("0", "0", "1", "0.1"), strict=True):
        table.add_column(name, value)
    return ingest_case(tmp_path, "both_ori.csv", table, ("both orientation formats",))


def c_non_numeric(tmp_path: Path) -> Case:
    table = DemoCsv.valid().set(12, "y", "abc")
    return ingest_case(tmp_path, "non_numeric.csv", table,
                       ("line 12", "column 'y'", "'abc'", "not a number"))


def c_nan(tmp_path: Path) -> Case:
    table = DemoCsv.valid().set(13, "qx", "nan")
    return ingest_case(tmp_path, "nan.csv", table,
                       ("line 13", "column 'qx'", "not a finite number"))


def c_inf(tmp_path: Path) -> Case:
    table = DemoCsv.valid().set(15, "z", "-inf")
    return ingest_case(tmp_path, "inf.csv", table,
                       ("line 15", "column 'z'", "not a finite number"))


def c_t_equal(tmp_path: Path) -> Case:
    table = DemoCsv.valid()
    table.set(9, "t", table.row(8)[0])
    return ingest_case(tmp_path, "t_equal.csv", table,
                       ("line 9", "column 't'", "does not increase"))


def c_t_decreasing(tmp_path: Path) -> Case:
    table = DemoCsv.valid().set(9, "t", "0.1000")
    return ingest_case(tmp_path, "t_decreasing.csv", table,
                       ("line 9", "column 't'", "does not increase"))


def c_too_few_samples(tmp_path: Path) -> Case:
    return ingest_case(tmp_path, "four_rows.csv", DemoCsv.valid(n=4), ("4 samples", "at least 5"))


def c_zero_quaternion(tmp_path: Path) -> Case:
    table = DemoCsv.valid()
    for column in ("qw", "qx", "qy", "qz"):
        table.set(10, column, "0")
    return ingest_case(tmp_path, "zero_quat.csv", table,
                       ("line 10", "zero-norm quaternion", "qw,qx,qy,qz"))


def c_zero_axis(tmp_path: Path) -> Case:
    table = DemoCsv.valid(orientation="axis-angle")
    for column in ("sx", "sy", "sz"):
        table.set(11, column, "0")
    return ingest_case(tmp_path, "zero_axis.csv", table,
                       ("line 11", "zero-norm rotation axis", "sx,sy,sz"))


def c_columns_differ(tmp_path: Path) -> Case:
    first = DemoCsv.valid().write(tmp_path / "first.csv")
    second = DemoCsv.valid().keep_columns("t", "x", "y", "z").write(tmp_path / "second.csv")
    out = out_path(tmp_path, "dataset.h5")
    return Case(["ingest", first, second, "-o", out], out,
                ("second.csv", "columns differ"), lead=str(second), inputs=[first, second])


def c_unknown_unit(tmp_path: Path) -> Case:
    # an option mistake: the line names the option and the value, not the (valid) CSV
    return ingest_case(tmp_path, "demo.csv", DemoCsv.valid(), ("'furlong'", "--length-unit"),
                       extra=("--length-unit", "furlong"), names_file=False)


def c_ingest_no_output_dir(tmp_path: Path) -> Case:
    csv = DemoCsv.valid().write(tmp_path / "demo.csv")
    out = tmp_path / "no_such_dir" / "dataset.h5"
    return Case(["ingest", csv, "-o", out], out, ("dataset.h5", "does not exist", "create it"),
                inputs=[csv])


def c_wrong_field_count(tmp_path: Path) -> Case:
    table = DemoCsv.valid()
    table.row(7).append("0.5")
    return ingest_case(tmp_path, "extra_field.csv", table, ("line 7", "9 fields", "has 8"))


def c_incomplete_group(tmp_path: Path) -> Case:
    table = DemoCsv.valid().keep_columns("t", "x", "y", "z", "qw", "qx")
    return ingest_case(tmp_path, "half_quat.csv", table,
                       ("incomplete quaternion columns", "qw,qx"))


def c_ingest_missing_file(tmp_path: Path) -> Case:
    out = out_path(tmp_path, "dataset.h5")
    return Case(["ingest", tmp_path / "absent.csv", "-o", out], out,
                ("absent.csv", "no such file"))


def c_demo_not_contiguous(tmp_path: Path) -> Case:
    # header line 1; demo a: lines 2-11, b: 12-21, a again from line 22
    table = multi_demo_csv(["a", "b", "a"])
    return ingest_case(tmp_path, "interleaved.csv", table,
                       ("line 22", "demo 'a'", "not contiguous"))


INGEST_CASES: list[Callable[[Path], Case]] = [
    c_empty, c_header_only, c_missing_t, c_unknown_column, c_both_orientations, c_non_numeric,
    c_nan, c_inf, c_t_equal, c_t_decreasing, c_too_few_samples, c_zero_quaternion, c_zero_axis,
    c_columns_differ, c_unknown_unit, c_ingest_no_output_dir, c_wrong_field_count,
    c_incomplete_group, c_ingest_missing_file, c_demo_not_contiguous,
]


@pytest.mark.parametrize("build", INGEST_CASES, ids=lambda f: f.__name__[2:])
def test_ingest_error(build: Callable[[Path], Case], tmp_path: Path,
                      capsys: pytest.CaptureFixture[str]) -> None:
    check_case(build(tmp_path), tmp_path, capsys)


# --------------------------------------------------------------------------------------------
# fit mistakes
# --------------------------------------------------------------------------------------------


def fit_case(tmp_path: Path, dataset: Path, expect: tuple[str, ...],
             extra: tuple[str, ...] = ()) -> Case:
    out = out_path(tmp_path, "model.h5")
    return Case(["fit", dataset, "-o", out, *extra], out, expect, inputs=[dataset])


def plain_hdf5(path: Path) -> Path:
    with h5py.File(path, "w") as f:
        f.create_dataset("x", data=np.arange(3.0))
    return path


def tiny_dataset(tmp_path: Path) -> Path:
    """Five samples (``--trim none``): ingest accepts it, but K = 1 needs 2*3 + 1 = 7."""
    csv = DemoCsv.valid(n=5).write(tmp_path / "five.csv")
    dataset = tmp_path / "tiny.h5"
    run_ok(["ingest", csv, "-o", dataset, "--trim", "none"])
    return dataset


def f_not_dsmp(tmp_path: Path, p: Pipeline) -> Case:
    src = plain_hdf5(tmp_path / "foreign.h5")
    return fit_case(tmp_path, src, ("foreign.h5", "not a dsmp file"))


def f_not_hdf5(tmp_path: Path, p: Pipeline) -> Case:
    src = tmp_path / "text.h5"
    src.write_text("t,x\n0,1\n", encoding="utf-8")
    return fit_case(tmp_path, src, ("text.h5", "not an HDF5 file"))


def f_newer_version(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.dataset, tmp_path, "future.h5")
    with h5py.File(src, "a") as f:
        f.attrs["format_version"] = np.int64(2)
    return fit_case(tmp_path, src, ("future.h5", "format_version 2", "newer", "upgrade"))


def f_model_as_dataset(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.model, tmp_path)
    return fit_case(tmp_path, src, ("model.h5", "dsmp-model", "expected dsmp-dataset"))


def f_components_zero(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.dataset, tmp_path)
    return fit_case(tmp_path, src, ("--components", "at least 1"), ("--components", "0"))


def f_components_abc(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.dataset, tmp_path)
    return fit_case(tmp_path, src, ("--components", "'abc'"), ("--components", "abc"))


def f_fit_no_output_dir(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.dataset, tmp_path)
    out = tmp_path / "no_such_dir" / "model.h5"
    return Case(["fit", src, "-o", out], out, ("model.h5", "does not exist", "create it"),
                inputs=[src])


def f_unknown_init(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.dataset, tmp_path)
    return fit_case(tmp_path, src, ("--init", "'random'"), ("--init", "random"))


def f_fit_missing_file(tmp_path: Path, p: Pipeline) -> Case:
    out = out_path(tmp_path, "model.h5")
    return Case(["fit", tmp_path / "absent.h5", "-o", out], out, ("absent.h5", "no such file"))


# the data set is what is at fault here, so the line must name it
def f_components_too_many(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.dataset, tmp_path, "small.h5")
    return fit_case(tmp_path, src, ("small.h5", "--components 500", "more than the data allow"),
                    ("--components", "500"))


def f_too_few_samples(tmp_path: Path, p: Pipeline) -> Case:
    return fit_case(tmp_path, tiny_dataset(tmp_path), ("tiny.h5", "too few"),
                    ("--components", "auto"))


def f_background_too_large(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.dataset, tmp_path)
    return fit_case(tmp_path, src, ("--background", ">= 0 and < 0.5", "0.7"),
                    ("--background", "0.7"))


def f_samples_per_demo_one(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.dataset, tmp_path)
    return fit_case(tmp_path, src, ("--samples-per-demo", "at least 2"),
                    ("--samples-per-demo", "1"))


def f_coupling_gain_zero(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.dataset, tmp_path)
    return fit_case(tmp_path, src, ("--coupling-gain", "> 0 and <= 1000"), ("--coupling-gain", "0"))


def f_unknown_select(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.dataset, tmp_path)
    return fit_case(tmp_path, src, ("--select", "'aic'"), ("--select", "aic"))


def f_lpv_axis_angle(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.dataset, tmp_path)
    return fit_case(tmp_path, src, ("--stability lpv", "--orientation rotvec"),
                    ("--stability", "lpv", "--orientation", "axis-angle", "--components", "2"))


FIT_CASES = [
    f_not_dsmp, f_not_hdf5, f_newer_version, f_model_as_dataset, f_components_zero,
    f_components_abc, f_fit_no_output_dir, f_unknown_init, f_fit_missing_file,
    f_components_too_many, f_too_few_samples, f_background_too_large, f_samples_per_demo_one,
    f_coupling_gain_zero, f_unknown_select, f_lpv_axis_angle,
]


def _case_id(f: object) -> str:
    return getattr(f, "__name__", "case")[2:]


@pytest.mark.parametrize("build", FIT_CASES, ids=_case_id)
def test_fit_error(build: Callable[[Path, Pipeline], Case], pipeline: Pipeline, tmp_path: Path,
                   capsys: pytest.CaptureFixture[str]) -> None:
    check_case(build(tmp_path, pipeline), tmp_path, capsys)


# --------------------------------------------------------------------------------------------
# inspect mistakes
# --------------------------------------------------------------------------------------------


def tampered_covariance(tmp_path: Path, p: Pipeline, group: str = "position") -> tuple[Path, int]:
    src = copy_in(p.model, tmp_path, "tampered.h5")
    with h5py.File(src, "a") as f:
        covs = f[f"{group}/covariances"][()]
        i = len(covs) - 1
        covs[i] = -np.eye(covs.shape[1])
        f[f"{group}/covariances"][...] = covs
    return src, i


def i_not_dsmp(tmp_path: Path, p: Pipeline) -> Case:
    src = plain_hdf5(tmp_path / "foreign.h5")
    return Case(["inspect", src], None, ("foreign.h5", "not a dsmp file"), inputs=[src])


def i_missing_file(tmp_path: Path, p: Pipeline) -> Case:
    return Case(["inspect", tmp_path / "absent.h5"], None, ("absent.h5", "no such file"))


def i_not_positive_definite(tmp_path: Path, p: Pipeline) -> Case:
    src, i = tampered_covariance(tmp_path, p, "position")
    return Case(["inspect", src], None,
                ("tampered.h5", "position", f"covariances[{i}]", "not positive definite"),
                inputs=[src])


def i_not_positive_definite_json(tmp_path: Path, p: Pipeline) -> Case:
    src, i = tampered_covariance(tmp_path, p, "orientation")
    return Case(["inspect", "--json", src], None,
                ("tampered.h5", "orientation", f"covariances[{i}]", "not positive definite"),
                inputs=[src])


def i_priors_sum(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.model, tmp_path, "priors.h5")
    with h5py.File(src, "a") as f:
        f["position/priors"][...] = f["position/priors"][()] * 0.5
    return Case(["inspect", src], None, ("priors.h5", "priors", "sum to one"), inputs=[src])


def i_coupling_without_offset(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.model, tmp_path, "coupling.h5")
    with h5py.File(src, "a") as f:
        del f["coupling/offset"]
    return Case(["inspect", src], None, ("coupling.h5", "offset"), inputs=[src])


def i_coupling_gain_nan(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.model, tmp_path, "gain.h5")
    with h5py.File(src, "a") as f:
        f["coupling"].attrs["max_rate"] = float("nan")
    return Case(["inspect", src], None, ("gain.h5", "'/coupling'", "finite numbers", "refit"),
                inputs=[src])


def i_coupling_offset_moved(tmp_path: Path, p: Pipeline) -> Case:
    src = copy_in(p.model, tmp_path, "moved.h5")
    with h5py.File(src, "a") as f:
        f["coupling/offset"][...] = f["coupling/offset"][()] + 0.1
    return Case(["inspect", src], None, ("moved.h5", "not the identity", "refit"), inputs=[src])


INSPECT_CASES = [i_not_dsmp, i_missing_file, i_not_positive_definite,
                 i_not_positive_definite_json, i_priors_sum, i_coupling_without_offset,
                 i_coupling_gain_nan, i_coupling_offset_moved]


@pytest.mark.parametrize("build", INSPECT_CASES, ids=_case_id)
def test_inspect_error(build: Callable[[Path, Pipeline], Case], pipeline: Pipeline,
                       tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    check_case(build(tmp_path, pipeline), tmp_path, capsys)


# --------------------------------------------------------------------------------------------
# positive controls: the bases of the mistakes above are valid
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "table",
    [
        pytest.param(lambda: DemoCsv.valid(), id="quaternion"),
        pytest.param(lambda: DemoCsv.valid(orientation="axis-angle"), id="axis-angle"),
        pytest.param(lambda: multi_demo_csv(["a", "b", "c"]), id="demo-column"),
    ],
)
def test_valid_csv_ingests(table: Callable[[], DemoCsv], tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    csv = table().write(tmp_path / "demo.csv")
    before = csv.read_bytes()
    out = out_path(tmp_path, "dataset.h5")
    run_ok(["ingest", csv, "-o", out])
    err = capsys.readouterr().err
    assert out.is_file()
    assert err.startswith(f"wrote {out}")
    assert leftover_temporaries(out) == []
    assert csv.read_bytes() == before


def test_valid_dataset_fits(pipeline: Pipeline, tmp_path: Path,
                            capsys: pytest.CaptureFixture[str]) -> None:
    dataset = copy_in(pipeline.dataset, tmp_path)
    out = out_path(tmp_path, "model.h5")
    run_ok(["fit", dataset, "-o", out, "--components", "1"])
    assert out.is_file()
    assert "position K = 1" in capsys.readouterr().err
    assert leftover_temporaries(out) == []
    assert dataset.read_bytes() == pipeline.dataset.read_bytes()


def test_tiny_dataset_ingests(tmp_path: Path) -> None:
    """The too-few-samples fit case fails in fit, not already in ingest."""
    assert tiny_dataset(tmp_path).is_file()


@pytest.mark.parametrize("which", ["dataset", "model"])
def test_inspect_text_and_json(which: str, pipeline: Pipeline,
                               capsys: pytest.CaptureFixture[str]) -> None:
    path = getattr(pipeline, which)
    run_ok(["inspect", path])
    text = capsys.readouterr().out
    assert f"dsmp-{which}" in text
    assert len(text.splitlines()) >= 2
    run_ok(["inspect", "--json", path])
    summary = json.loads(capsys.readouterr().out)
    assert summary["format"] == f"dsmp-{which}"
    assert Path(summary["file"]).name == path.name


# --------------------------------------------------------------------------------------------
# end to end: the real console script in a subprocess
# --------------------------------------------------------------------------------------------


def console_script() -> Path:
    beside = Path(sys.executable).parent / "dsmp"
    if beside.is_file():
        return beside
    found = shutil.which("dsmp")
    if found is None:
        pytest.skip("the dsmp console script is not installed")
    return Path(found)


def run_script(argv: list[str | Path]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(console_script()), *map(str, argv)], capture_output=True,
                          text=True, timeout=120, check=False)


@pytest.mark.parametrize("build", [c_non_numeric, c_columns_differ], ids=_case_id)
def test_console_script_ingest_error(build: Callable[[Path], Case], tmp_path: Path) -> None:
    case = build(tmp_path)
    before = snapshot(tmp_path)
    proc = run_script(case.argv)
    assert_user_error(proc.returncode, proc.stdout, proc.stderr, case.output, case.expect,
                      case.lead)
    assert snapshot(tmp_path) == before


def test_console_script_inspect_error_and_json(pipeline: Pipeline, tmp_path: Path) -> None:
    case = i_not_positive_definite(tmp_path, pipeline)
    before = snapshot(tmp_path)
    proc = run_script(case.argv)
    assert_user_error(proc.returncode, proc.stdout, proc.stderr, None, case.expect)
    assert snapshot(tmp_path) == before
    # and the untampered model works through the same script
    good = run_script(["inspect", "--json", pipeline.model])
    assert good.returncode == 0, good.stderr
    assert good.stderr == ""
    assert json.loads(good.stdout)["format"] == "dsmp-model"
