"""``dsmp ingest`` against hostile or mistaken CSVs: strict numbers, the cost of large files and
wide windows, option values, and the plausibility of units (``--allow-implausible``).

The exact error lines of single files and command lines are in the corpus
(``tests/bad_inputs/cases.toml`` and ``tests/bad_inputs/commands/ingest.toml``); here: the
classes behind them, the vectorised reader against the line-by-line one, the memory of a large
ingest and of a wide derivative window, and that each unit fix named actually works.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tracemalloc
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import run_captured
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dsmp.formats.demo_csv as demo_csv
from dsmp.demonstrations import PLAUSIBLE, IngestOptions, Plausibility, process_demonstrations
from dsmp.derivatives import local_polynomial_fit
from dsmp.errors import DsmpError

ROOT = Path(__file__).resolve().parent.parent
GOOD = ROOT / "tests" / "bad_inputs" / "good" / "demo.csv"
SAMPLE = ROOT / "sample_data"
ROBOTTASKS = ROOT.parent / "shared" / "data" / "robottasks"  # real Franka demonstrations
HEADER = "t,x,y,z,qw,qx,qy,qz"


run = run_captured  # in-process: exit code, stdout, stderr


def fails(argv: list[str | Path], capsys: pytest.CaptureFixture[str], out: Path) -> str:
    """The one error line of a command that must fail without writing ``out``."""
    code, stdout, err = run(argv, capsys)
    lines = err.splitlines()
    assert code != 0 and stdout == "" and len(lines) == 1, (code, stdout, err)
    assert lines[0].startswith("error: ") and "Traceback" not in err, err
    assert not out.exists()
    return lines[0][len("error: "):]


def good_rows() -> list[list[str]]:
    return [line.split(",") for line in GOOD.read_text().splitlines()[1:]]


def write_table(path: Path, rows: list[list[str]], header: str = HEADER) -> Path:
    path.write_text("\n".join([header, *(",".join(r) for r in rows)]) + "\n", encoding="utf-8")
    return path


def with_cell(path: Path, line: int, column: str, value: str) -> Path:
    rows = good_rows()
    rows[line - 2][HEADER.split(",").index(column)] = value
    return write_table(path, rows)


# ---- 1. strict numbers --------------------------------------------------------------------

NOT_NUMBERS = ["1_000", "0x1p-2", "0X10", "1e5_0", "\u0661", "\uff11", "\U0001d7cf.5",
               '" 0.5"', '"0.5 "', "1 000", "+-1", "1e", ".", "e5", "1.2.3", "0.5f", "1d3",
               "½", "--1", "0b1", "1e+", "∞"]
NOT_FINITE = ["nan", "-inf", "Infinity", "+NaN", "-infinity", "1e999", "-1e400"]


@pytest.mark.parametrize("cell", NOT_NUMBERS)
def test_only_plain_decimals_are_numbers(cell: str, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    """What Python's float() also reads (underscores, other scripts' digits, spaces inside
    the quotes) is 'not a number', with the line, the column and the fix."""
    csv = with_cell(tmp_path / "demo.csv", 9, "y", cell)
    line = fails(["ingest", csv, "-o", tmp_path / "out.h5"], capsys, tmp_path / "out.h5")
    assert line.startswith(f"{csv}: line 9, column 'y': ")
    assert line.endswith("is not a number; give a decimal number such as 0.25"), line


@pytest.mark.parametrize("cell", NOT_FINITE)
def test_non_finite_numbers_keep_their_message(cell: str, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    csv = with_cell(tmp_path / "demo.csv", 7, "qx", cell)
    line = fails(["ingest", csv, "-o", tmp_path / "out.h5"], capsys, tmp_path / "out.h5")
    assert line == (f"{csv}: line 7, column 'qx': {cell} is not a finite number; remove or "
                    "fill the sample")


@pytest.mark.parametrize("cell", ["0.25", "+.25", "25e-2", "2.5E-1", "0.250", "  0.25\t",
                                  '"0.25"', '""0.25"', " \u00a00.25", "000.25"])
def test_plain_decimals_are_read_exactly(cell: str, tmp_path: Path) -> None:
    """Padding (white space, double quotes) around a plain decimal is fine."""
    csv = with_cell(tmp_path / "demo.csv", 9, "y", cell)
    raw = demo_csv.read_demo_csv(csv).demonstrations[0]
    assert raw.position[7, 1] == 0.25


# the vectorised reader (blocks of lines through numpy) against the line-by-line one
ODD_CELLS = ["", " ", "nan", "inf", "1e999", "1_0", "0x1p-2", '"0.5"', " 0.5 ", "\t1", "1.",
             ".5", "+.5e-3", "e", "1e", "\u0663", "\u00a00.3", "1 0", "#1", '"', "a", "é",
             "\x00", "1\x0b2", "1\x1f", "\u2028", "1.2.3", "+1", "1E5", '" 0.5"', "Infinity"]
LINE_BREAKS = ["\n", "\r\n", "\r", "\x0b", "\x0c", "\x1c", "\x85", "\u2028"]


@st.composite
def csv_bytes(draw: st.DrawFn) -> bytes:
    """A valid table (with or without a demo column) with a few damaged cells or lines."""
    with_demo = draw(st.booleans())
    n = draw(st.integers(0, 40))
    header = ["t", *(["demo"] if with_demo else []), "x", "y", "z", "qw", "qx", "qy", "qz"]
    lines = [",".join(header)]
    for i in range(n):
        s, a = i / max(n - 1, 1), 0.5 * (1 - i / max(n - 1, 1))
        values = [i * 0.05, 0.3 - 0.2 * s, 0.1 * s, 0.2, math.cos(a / 2), 0, 0, math.sin(a / 2)]
        cells = [repr(float(v)) if draw(st.booleans()) else f"{v:.6f}" for v in values]
        if with_demo:
            cells.insert(1, draw(st.sampled_from(["1", "2", "b", '"b"', " 3", "d\u00e9mo"]))
                         if draw(st.integers(0, 9)) == 0 else str(1 + 3 * i // max(n, 1)))
        lines.append(",".join(cells))
    for _ in range(draw(st.integers(0, 3))):
        i = draw(st.integers(0, len(lines) - 1))
        kind = draw(st.sampled_from(["cell", "blank", "cut", "spaces"]))
        if kind == "cell":
            fields = lines[i].split(",")
            fields[draw(st.integers(0, len(fields) - 1))] = draw(st.sampled_from(ODD_CELLS))
            lines[i] = ",".join(fields)
        elif kind == "blank":
            lines.insert(i, draw(st.sampled_from(["", "  ", "\t", ",,,"])))
        elif kind == "cut":
            lines[i] = lines[i][:draw(st.integers(0, len(lines[i])))]
        else:
            lines[i] = lines[i].replace(",", ", ")
    brk = draw(st.sampled_from(LINE_BREAKS))
    text = brk.join(lines) + draw(st.sampled_from(["", brk]))
    return (b"\xef\xbb\xbf" if draw(st.booleans()) else b"") + text.encode("utf-8")


def outcome(path: Path) -> tuple[str, object]:
    try:
        f = demo_csv.read_demo_csv(path)
    except DsmpError as exc:
        return "error", str(exc)
    return "ok", [(d.demo_id, d.rows, d.t.tolist(), d.position.tolist(),
                   d.quaternion.tolist(), d.line_numbers.tolist()) for d in f.demonstrations]


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=csv_bytes(), block=st.sampled_from([1, 3, 7, 1 << 15]))
def test_vectorised_reader_agrees_with_line_by_line(data: bytes, block: int, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """Same samples, same line numbers and the same first error, whatever the block size."""
    csv = tmp_path / "fuzzed.csv"
    csv.write_bytes(data)
    with monkeypatch.context() as m:
        m.setattr(demo_csv, "BLOCK_LINES", block)
        fast = outcome(csv)
    with monkeypatch.context() as m:
        m.setattr(demo_csv, "_fast_block", lambda *args: None)
        slow = outcome(csv)
    assert fast == slow


def test_first_bad_cell_of_a_large_file_is_exact(tmp_path: Path) -> None:
    """The vectorised path finds the block; the line-by-line path words the defect."""
    rows = ["0.5,0.3,0.0,0.15,1,0,0,0"] * 100_000
    rows[69_998] = "0.5,0.3,1_0,0.15,1,0,0,0"  # line 70000
    csv = tmp_path / "big.csv"
    csv.write_text(HEADER + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    with pytest.raises(DsmpError) as info:
        demo_csv.read_demo_csv(csv)
    assert str(info.value) == (f"{csv}: line 70000, column 'y': '1_0' is not a number; give a "
                               "decimal number such as 0.25")


# ---- 2. cost: a large file and a wide window ----------------------------------------------


def write_motion_csv(path: Path, rows: int, per_demo: int = 2000) -> Path:
    """``rows`` samples at 100 Hz of smooth reaches with a turn, ``per_demo`` a demo."""
    with open(path, "w", encoding="utf-8") as f:
        f.write("demo," + HEADER + "\n")
        for k, first in enumerate(range(0, rows, per_demo)):
            n = min(per_demo, rows - first)
            t = np.arange(n) / 100.0
            s = t / t[-1]
            ease = 10 * s**3 - 15 * s**4 + 6 * s**5
            pos = np.array([0.4, 0.0, 0.2]) + (1 - ease)[:, None] * [0.15, 0.1 * np.sin(k), 0.1]
            angle = 0.8 * (1 - ease) + 0.3
            quat = np.column_stack([np.cos(angle / 2), np.sin(angle / 2)[:, None]
                                    * np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])])
            table = np.char.mod("%.6f", np.column_stack([t, pos, quat]))
            f.write("\n".join(f"{k + 1}," + ",".join(r) for r in table) + "\n")
    return path


PEAK_RSS = """
import resource, subprocess, sys
done = subprocess.run(sys.argv[1:], capture_output=True, text=True)
print(done.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, repr(done.stderr))
"""


def ingest_peak_rss(csv: Path, out: Path) -> int:
    """Peak RSS (bytes) of ``dsmp ingest CSV -o OUT`` in a subprocess of its own."""
    argv = [sys.executable, "-c", PEAK_RSS, sys.executable, "-m", "dsmp", "ingest", str(csv),
            "-o", str(out)]
    code, kib, err = subprocess.run(argv, capture_output=True, text=True,
                                    check=True).stdout.split(" ", 2)
    assert code == "0", err
    return int(kib) * 1024  # ru_maxrss is in KiB on Linux


@pytest.mark.skipif(sys.platform != "linux", reason="ru_maxrss is KiB on Linux")
def test_large_csv_peak_memory_budget(tmp_path: Path) -> None:
    """A 20 MB CSV (265k rows) ingests within the interpreter's own footprint plus 20x the
    CSV's size (the budget; tens of GB before).  The baseline is a 30-row ingest's peak RSS:
    at this size, subtracting nothing, the HDF5 writer's in-memory file image puts the ratio
    at ~20x (it stays below 20x from ~40 MB files on, see bench/ingest_cost.py)."""
    small = write_motion_csv(tmp_path / "small.csv", 30, 30)
    big = write_motion_csv(tmp_path / "big.csv", 265_000)
    size = big.stat().st_size
    assert size > 19e6
    baseline = ingest_peak_rss(small, tmp_path / "small.h5")
    peak = ingest_peak_rss(big, tmp_path / "big.h5")
    assert peak <= baseline + 20 * size, (
        f"peak RSS {peak / 2**20:.0f} MiB: {(peak - baseline) / size:.1f}x the CSV's "
        f"{size / 2**20:.1f} MiB beyond the {baseline / 2**20:.0f} MiB baseline")
    with h5py.File(tmp_path / "big.h5", "r") as f:
        assert int(f.attrs["n_demos"]) == 133


def test_derivative_memory_does_not_grow_with_the_window() -> None:
    """A 2001-sample window on 20,000 samples: O(samples x window) would be 320 MB per
    array; the fit stays within its fixed block of temporaries (and is exact on a
    quadratic)."""
    t = np.sort(np.random.default_rng(0).uniform(0.0, 200.0, 20_000))
    y = np.column_stack([t**2, 3 * t, np.ones_like(t)])
    tracemalloc.start()
    try:
        smooth, rate = local_polynomial_fit(t, y, 2001, 2, (0, 1))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 48 * 2**20, f"{peak / 2**20:.0f} MiB"
    np.testing.assert_allclose(rate, np.column_stack([2 * t, np.full_like(t, 3), 0 * t]),
                               rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(smooth, y, rtol=1e-9, atol=1e-6)


def test_suggested_window_fits(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The window an over-long --window's error suggests ingests."""
    out = tmp_path / "out.h5"
    line = fails(["ingest", GOOD, "--window", "30", "-o", out], capsys, out)
    assert "demo '1': --window 30 s covers 601 samples" in line, line
    suggested = line.rsplit("use --window ", 1)[1].split(" ")[0]
    code, _, err = run(["ingest", GOOD, "--window", suggested, "-o", out], capsys)
    assert code == 0, err


# ---- 3. option values ---------------------------------------------------------------------


@pytest.mark.parametrize("option", ["--window", "--still-speed", "--still-angular-speed",
                                    "--axis-hold-angle"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1"])
def test_float_options_are_finite_and_in_range(option: str, value: str, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out.h5"
    line = fails(["ingest", GOOD, option, value, "-o", out], capsys, out)
    assert line.startswith(f"{option}: {value} is not "), line
    assert line.endswith("(the default)"), line


# ---- 4. plausibility of the units ---------------------------------------------------------


def scaled(rows: list[list[str]], columns: list[int], factor: float) -> list[list[str]]:
    return [[f"{float(c) * factor:.9g}" if j in columns else c for j, c in enumerate(r)]
            for r in rows]


# (how the good file is mistaken, the option that fixes it)
MISTAKES = {
    "mm-as-m": (lambda r: scaled(r, [1, 2, 3], 1000.0), ["--length-unit", "mm"]),
    "cm-as-m": (lambda r: scaled(r, [1, 2, 3], 100.0), ["--length-unit", "cm"]),
    "ms-as-s": (lambda r: scaled(r, [0], 1000.0), ["--time-unit", "ms"]),
}


@pytest.mark.parametrize("mistake", sorted(MISTAKES))
def test_unit_mistakes_name_the_fix_that_works(mistake: str, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    change, fix = MISTAKES[mistake]
    csv = write_table(tmp_path / "demo.csv", change(good_rows()))
    out = tmp_path / "out.h5"
    line = fails(["ingest", csv, "-o", out], capsys, out)
    assert " ".join(fix) in line and line.endswith("or pass --allow-implausible"), line
    code, _, err = run(["ingest", csv, *fix, "-o", out], capsys)
    assert code == 0, err


def test_phi_in_degrees_names_the_angle_unit(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    rows = [f"{0.05 * i:.2f},{0.3 - 0.007 * i:.4f},0.0,0.15,0,0.6,0.8,{45 - 1.5 * i:g}"
            for i in range(30)]
    csv = tmp_path / "aa.csv"
    csv.write_text("t,x,y,z,sx,sy,sz,phi\n" + "\n".join(rows) + "\n", encoding="utf-8")
    out = tmp_path / "out.h5"
    line = fails(["ingest", csv, "-o", out], capsys, out)
    assert "phi = 45 rad" in line and "--angle-unit deg" in line, line
    code, _, err = run(["ingest", csv, "--angle-unit", "deg", "-o", out], capsys)
    assert code == 0, err


def test_time_unit_ms_on_seconds_names_the_fix(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out.h5"
    line = fails(["ingest", GOOD, "--time-unit", "ms", "-o", out], capsys, out)
    assert "m/s" in line and "use --time-unit s" in line, line


def test_a_unit_mix_across_files_names_both_demos(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    mm = write_table(tmp_path / "mm.csv", scaled(good_rows(), [1, 2, 3], 1000.0))
    out = tmp_path / "out.h5"
    line = fails(["ingest", GOOD, mm, "-o", out], capsys, out)
    assert line.startswith(f"{mm}: demo '1' reaches 335 m from the origin, demo '1' of {GOOD}")
    assert "1000x apart, like a mix of mm and m" in line, line


def test_allow_implausible_overrides_and_is_recorded(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    csv = write_table(tmp_path / "mm.csv", scaled(good_rows(), [1, 2, 3], 1000.0))
    out = tmp_path / "out.h5"
    fails(["ingest", csv, "-o", out], capsys, out)
    code, _, err = run(["ingest", csv, "--allow-implausible", "-o", out], capsys)
    assert code == 0, err
    with h5py.File(out, "r") as f:
        options = json.loads(f.attrs["provenance"])["options"]
    assert options["allow_implausible"] is True
    code, _, err = run(["ingest", GOOD, "-o", tmp_path / "plain.h5"], capsys)
    with h5py.File(tmp_path / "plain.h5", "r") as f:
        assert json.loads(f.attrs["provenance"])["options"]["allow_implausible"] is False


TARGET = ",target_x,target_y,target_z,target_qw,target_qx,target_qy,target_qz"


@pytest.mark.parametrize(("jumped", "what"), [("5.1,0,0.05,1,0,0,0", "target speed 100 m/s"),
                                              ("0.1,0,0.05,0,1,0,0", "target angular speed")])
def test_a_jumping_target_is_refused_as_a_fast_end_effector_is(
        jumped: str, what: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A target held still but 5 m (or half a turn) away at one line is refused like an end
    effector that fast, overridden by the same --allow-implausible; a target carried at an
    end effector's pace passes."""
    held = "0.1,0,0.05,1,0,0,0"
    rows = [[*r, jumped if i == 15 else held] for i, r in enumerate(good_rows())]
    csv = write_table(tmp_path / "jump.csv", rows, HEADER + TARGET)
    out = tmp_path / "out.h5"
    line = fails(["ingest", csv, "-o", out], capsys, out)
    assert line.startswith(f"{csv}: demo '1', line 17: {what}"), line
    assert line.endswith("check the target columns there (a jump in the tracking?); or pass "
                         "--allow-implausible"), line
    code, _, err = run(["ingest", csv, "--allow-implausible", "-o", out], capsys)
    assert code == 0, err
    carried = [[*r, f"{0.1 + 0.01 * i:.3f},0,0.05,1,0,0,0"] for i, r in enumerate(good_rows())]
    csv = write_table(tmp_path / "carried.csv", carried, HEADER + TARGET)
    code, _, err = run(["ingest", csv, "-o", tmp_path / "carried.h5"], capsys)
    assert code == 0, err


def test_the_time_step_limit_is_of_the_median_step_as_documented(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The 0.5 s limit finds a time column in another unit, so it bounds the median step (as
    the README says): one 1.05 s pause in a recording passes, steps of 0.6 s do not."""
    rows = good_rows()
    paused = [[f"{float(r[0]) + (1.0 if i >= 15 else 0.0):.4f}", *r[1:]]
              for i, r in enumerate(rows)]
    csv = write_table(tmp_path / "paused.csv", paused)
    code, _, err = run(["ingest", csv, "-o", tmp_path / "paused.h5"], capsys)
    assert code == 0, err
    slow = write_table(tmp_path / "slow.csv", scaled(rows, [0], 12.0))
    out = tmp_path / "slow.h5"
    assert "samples 0.6 s apart (median)" in fails(["ingest", slow, "-o", out], capsys, out)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "a median time step of at most 0.5 s" in readme
    assert "samples at most 0.5 s apart" not in readme


def test_the_library_does_not_check_plausibility() -> None:
    """The Python API (and bench/lasa.py, bench/robottasks.py) process data in any unit."""
    raw = demo_csv.read_demo_csv(GOOD).demonstrations[0]
    raw.position = raw.position * 1000.0  # mm, as LASA's
    demos = process_demonstrations([raw], IngestOptions())
    assert np.max(np.abs(demos[0].position)) > 100


def test_thresholds_are_stated_in_one_place() -> None:
    doc = Plausibility.__doc__ or ""
    for name, value in vars(PLAUSIBLE).items():
        if name != "speed_interval":
            assert f"``{name} = " in doc, name
        assert math.isfinite(value) and value > 0


@pytest.mark.parametrize(("files", "options"), [
    (sorted((SAMPLE / "katana_brick").glob("*.csv")), []),
    ([SAMPLE / "hoap3_grasp" / "demos.csv"], ["--length-unit", "mm"]),
])
def test_real_demonstrations_are_plausible(files: list[Path], options: list[str],
                                           tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(["ingest", *files, *options, "-o", tmp_path / "out.h5"], capsys)
    assert code == 0, err


@pytest.mark.skipif(not ROBOTTASKS.is_dir(), reason="RoboTasks9 data not beside the repository")
@pytest.mark.parametrize("task", ["pouring", "openbox", "pan2stove", "wineglass"])
def test_real_franka_demonstrations_are_plausible(task: str, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """Kinesthetic Franka Panda demonstrations (positions in cm, 100 Hz): no false alarm,
    one file with a demo column or one file per demonstration."""
    data = np.load(ROBOTTASKS / f"{task}.npy")
    t = np.arange(data.shape[1]) * (10.0 / data.shape[1])
    one = ["demo," + HEADER]
    files = []
    for i, demo in enumerate(data):
        rows = [",".join(f"{v:.6f}" for v in (t[k], *demo[k])) for k in range(len(t))]
        one += [f"{i},{r}" for r in rows]
        files.append(tmp_path / f"{task}_{i}.csv")
        files[-1].write_text("\n".join([HEADER, *rows]) + "\n", encoding="utf-8")
    (tmp_path / "all.csv").write_text("\n".join(one) + "\n", encoding="utf-8")
    for inputs in ([tmp_path / "all.csv"], files):
        code, _, err = run(["ingest", *inputs, "--length-unit", "cm", "-o",
                            tmp_path / "out.h5", "--force"], capsys)
        assert code == 0, err
