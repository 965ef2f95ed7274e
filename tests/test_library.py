"""The pipeline from Python (dsmp.ingest, fit, reproduce, evaluate, load): the same results
as the commands to the bit, the same files, and every argument the command refuses refused
by the function, naming the argument."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import dsmp
from dsmp.errors import DsmpError
from dsmp.pipeline import parameters as spec
from dsmp.validation import InvalidArgument
from tests.conftest import SAMPLE, TASKS, run_captured, run_cli

CSVS, INGEST_OPTS, _ = TASKS["katana_brick"]
FAST_FIT = {"stability": "global", "selection": "bic", "components": 3, "seed": 1}
FAST_FIT_ARGS = ["--stability", "global", "--select", "bic", "--components", "3", "--seed", "1"]


@pytest.fixture(scope="module")
def both(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The katana task through the commands and through Python, with the same settings."""
    cli = tmp_path_factory.mktemp("cli")
    assert run_cli(["ingest", *CSVS, "-o", cli / "dataset.h5"]) == 0
    assert run_cli(["fit", cli / "dataset.h5", *FAST_FIT_ARGS, "-o", cli / "model.h5"]) == 0
    assert run_cli(["reproduce", cli / "model.h5", "--robot", "katana", "--scenario", "push",
                    "--seed", "3", "-o", cli / "rollout.h5"]) == 0
    assert run_cli(["reproduce", cli / "model.h5", "--robot", "none", "--starts", "3",
                    "--jobs", "1", "-o", cli / "sweep"]) == 0
    assert run_cli(["evaluate", *sorted((cli / "sweep").glob("rollout_*.h5")), "--dataset",
                    cli / "dataset.h5", "--jobs", "1", "-o", cli / "metrics.json"]) == 0
    dataset = dsmp.ingest(CSVS)
    model = dsmp.fit(dataset, **FAST_FIT)
    rollout = dsmp.reproduce(model, "katana", scenario="push", seed=3)
    sweep = dsmp.reproduce(model, "none", starts=3, jobs=1)
    return {"cli": cli, "dataset": dataset, "model": model, "rollout": rollout,
            "sweep": sweep}


def test_python_pipeline_gives_the_commands_results_to_the_bit(both: dict[str, Any]) -> None:
    cli = both["cli"]
    shown = dsmp.load(cli / "rollout.h5")
    assert isinstance(shown, dsmp.Rollout)
    for key in ("q", "ee_position", "ee_quaternion", "command", "time"):
        np.testing.assert_array_equal(both["rollout"].arrays[key], shown.arrays[key])
    assert both["rollout"].summary["steps"] == shown.summary["steps"]
    sweep = dsmp.load(cli / "sweep")
    assert isinstance(sweep, dsmp.Sweep) and len(sweep) == 3
    for mine, theirs in zip(both["sweep"].rollouts, sweep.rollouts, strict=True):
        np.testing.assert_array_equal(mine.arrays["q"], theirs.arrays["q"])
    def untimed(report: dict[str, Any]) -> Any:  # the wall-clock step costs differ by run
        out = {k: v for k, v in report.items() if k not in ("model", "rollouts")}
        out["rollouts"] = [{k: v for k, v in r.items() if not k.endswith("_us")}
                           for r in report["rollouts"]]
        return json.loads(json.dumps(out))

    assert untimed(both["sweep"].report) == untimed(sweep.report)


def test_python_evaluate_gives_the_commands_metrics(both: dict[str, Any]) -> None:
    cli = both["cli"]
    files = sorted((cli / "sweep").glob("rollout_*.h5"))
    from_files = dsmp.evaluate(files, dataset=cli / "dataset.h5", jobs=1)
    assert from_files.json() == (cli / "metrics.json").read_text()
    in_memory = dsmp.evaluate(both["sweep"], dataset=both["dataset"], jobs=1)
    strip = ("file", "dataset")
    for a, b in zip(in_memory["rollouts"], from_files["rollouts"], strict=True):
        assert {k: v for k, v in a.items() if k not in strip} == \
            {k: v for k, v in b.items() if k not in strip}
    assert in_memory["aggregate"] == from_files["aggregate"]
    assert "rollouts within the tolerances" in repr(in_memory)
    assert "dist mm" in in_memory.table()


def test_saved_objects_are_the_commands_files(both: dict[str, Any], tmp_path: Path) -> None:
    cli = both["cli"]
    both["dataset"].save(tmp_path / "dataset.h5")
    both["model"].save(tmp_path / "model.h5")
    for name in ("dataset.h5", "model.h5"):
        code, out, _ = run_captured_json(["inspect", "--format", "json", tmp_path / name])
        code2, out2, _ = run_captured_json(["inspect", "--format", "json", cli / name])
        assert code == code2 == 0
        assert _without_names(out) == _without_names(out2)
    assert run_cli(["validate", tmp_path / "dataset.h5", tmp_path / "model.h5"]) == 0
    with pytest.raises(DsmpError, match="exists"):
        both["model"].save(tmp_path / "model.h5")  # no silent replacement
    both["model"].save(tmp_path / "model.h5", force=True)
    for bad in ("-", str(tmp_path / ("x" * 300)), str(tmp_path / "missing" / "m.h5"), 5):
        with pytest.raises(DsmpError):  # as the command's -o refuses them, nothing written
            both["model"].save(bad)  # type: ignore[arg-type]
    assert not (tmp_path / "missing").exists() and not Path("-").exists()
    assert dsmp.load(tmp_path / "model.h5").describe() == both["model"].describe()
    both["sweep"].save(tmp_path / "sweep")
    assert sorted(p.name for p in (tmp_path / "sweep").iterdir()) == \
        sorted(p.name for p in (cli / "sweep").iterdir())


def _without_names(text: str) -> Any:
    """An inspect summary without the file names and paths (they differ by folder)."""
    def strip(value: Any) -> Any:
        if isinstance(value, dict):
            return {k: strip(v) for k, v in value.items()
                    if k not in ("file", "path", "output", "size_bytes", "sha256",
                                  "file_bytes")}
        if isinstance(value, list):
            return [strip(v) for v in value]
        return value
    return strip(json.loads(text))


def run_captured_json(argv: list[Any]) -> tuple[int, str, str]:
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = run_cli(argv)
    return code, out.getvalue(), err.getvalue()


def test_objects_read_well(both: dict[str, Any]) -> None:
    assert repr(both["dataset"]).startswith("Dataset(") and "demonstrations" in \
        repr(both["dataset"])
    assert "position K = 3 + background (global)" in repr(both["model"])
    assert repr(both["rollout"]).startswith("Rollout(converged in")
    assert repr(both["sweep"]).startswith("Sweep(3 of 3 converged")
    region = dsmp.evaluate(both["model"], starts=20)
    assert isinstance(region, dsmp.Region) and "reach the attractor" in repr(region)
    assert "position" in region.table()


def test_figures_from_python(both: dict[str, Any], tmp_path: Path) -> None:
    written = dsmp.draw_figures(tmp_path / "figures", both["rollout"],
                                dataset=both["dataset"], model=both["model"])
    names = {p.name for p in written}
    assert {"paths.png", "streamlines.png", "phase_position.png"} <= names
    assert all((tmp_path / "figures" / n).stat().st_size > 1000 for n in names)
    with pytest.raises(DsmpError, match="exists"):
        dsmp.draw_figures(tmp_path / "figures", both["rollout"], dataset=both["dataset"])


def test_messages_name_python_arguments(both: dict[str, Any]) -> None:
    with pytest.raises(ValueError, match=r"give starts or a single start \(start_q/start_pose"):
        dsmp.reproduce(both["model"], "none", starts=2, start_q=[0.0] * 6)
    with pytest.raises(ValueError, match=r"dt 0\.002 s over duration 1e"):
        dsmp.reproduce(both["model"], "none", duration=1e9)
    with pytest.raises(ValueError, match="need 1 <= min_components <= max_components"):
        dsmp.fit(both["dataset"], min_components=5, max_components=2)
    with pytest.raises(ValueError, match="start_q has 3 values"):
        dsmp.reproduce(both["model"], "katana", start_q=[0.0, 0.1, 0.2])
    with pytest.raises(TypeError, match="unexpected argument 'nonesuch'"):
        dsmp.fit(both["dataset"], nonesuch=1)


def _hostile(rule: spec.Rule) -> list[Any]:
    """Values the rule must refuse, from Python."""
    if isinstance(rule, spec.Real):
        i = rule.interval
        bad: list[Any] = [math.nan, math.inf, "abc", True]
        if i.high is not None:
            bad.append(i.high * 10 + 1)
        if i.low is not None:
            bad.append(i.low - 1)
        return bad
    if isinstance(rule, spec.Whole):
        return [rule.low - 1, rule.high + 1, 1.5, True, "x"]
    if isinstance(rule, spec.OneOf):
        return ["nonesuch", 3]
    if isinstance(rule, spec.Flag):
        return ["yes", 1]
    if isinstance(rule, spec.Setting):
        return [math.nan, -1.0, "x"]
    if isinstance(rule, spec.Degree):
        return [0, 6, 2.5, True]
    if isinstance(rule, spec.Components):
        return [0, -3, "many", 2.5]
    return ["", "   ", 5]


CASES = [(name, p.name, value) for name, s in (("ingest", spec.INGEST), ("fit", spec.FIT),
                                                ("reproduce", spec.REPRODUCE),
                                                ("evaluate", spec.EVALUATE))
         for p in s.params for value in _hostile(p.rule)
         if not (p.name == "duration" and value == 5)]  # seconds are a duration


@pytest.mark.parametrize(("step", "argument", "value"), CASES,
                         ids=[f"{s}-{a}-{v!r}" for s, a, v in CASES])
def test_every_declared_argument_refuses_bad_values_naming_it(
        both: dict[str, Any], step: str, argument: str, value: Any) -> None:
    call = {
        "ingest": lambda **kw: dsmp.ingest(CSVS, **kw),
        "fit": lambda **kw: dsmp.fit(both["dataset"], **kw),
        "reproduce": lambda **kw: dsmp.reproduce(both["model"], **{"robot": "none", **kw}),
        "evaluate": lambda **kw: dsmp.evaluate(both["rollout"], **kw),
    }[step]
    with pytest.raises((ValueError, TypeError)) as caught:
        call(**{argument: value})
    assert argument in str(caught.value), str(caught.value)


def test_the_command_refuses_what_python_refuses(capsys: pytest.CaptureFixture[str],
                                                 tmp_path: Path) -> None:
    """A sample of the same values on the command line: one error line naming the flag."""
    for flag, value in (("--reg-covar", "nan"), ("--min-components", "0"),
                        ("--stability", "nonesuch"), ("--components", "many"),
                        ("--background", "0.5")):
        code, out, err = run_captured(["fit", tmp_path / "missing.h5", flag, value, "-o",
                                       tmp_path / "m.h5"], capsys)
        assert code != 0 and out == "" and len(err.splitlines()) == 1, err
        assert flag in err, err
        with pytest.raises(ValueError, match=flag.removeprefix("--").replace("-", "_")):
            dsmp.fit(SAMPLE / "none.h5", **{flag.removeprefix("--").replace("-", "_"):
                                            value if flag == "--stability" else
                                            float(value) if flag != "--components" else value})


def test_cli_defaults_are_the_declared_ones() -> None:
    from dsmp.cli import evaluate, fit, ingest, reproduce

    for command, declared in ((ingest, spec.INGEST), (fit, spec.FIT),
                              (reproduce, spec.REPRODUCE), (evaluate, spec.EVALUATE)):
        defaults = {p.name: p.default for p in command.params}
        for p in declared.params:
            if not isinstance(p.rule, spec.Flag):  # (a flag is off unless given)
                assert defaults[p.name] == p.default, (command.name, p.name)
    from dsmp.learn.fit import FitOptions

    library = vars(FitOptions())
    assert spec.FIT["reg_covar"].default == library["reg_covar"]
    assert spec.FIT["coupling_gain"].default == library["coupling_gain"]


def test_load_names_what_it_cannot_read(tmp_path: Path) -> None:
    (tmp_path / "x.json").write_text("[1, 2]")
    with pytest.raises(DsmpError, match="not a JSON object"):
        dsmp.load(tmp_path / "x.json")
    (tmp_path / "folder").mkdir()
    with pytest.raises(DsmpError, match=r"summary\.json"):
        dsmp.load(tmp_path / "folder")
    (tmp_path / "y.h5").write_bytes(b"not hdf5")
    with pytest.raises(DsmpError):
        dsmp.load(tmp_path / "y.h5")
    with pytest.raises(InvalidArgument, match="model"):
        dsmp.reproduce(42, "none")  # type: ignore[arg-type]


def _import_graph() -> dict[str, set[str]]:
    """Module -> the dsmp modules it imports (anywhere in it: at the top, in a function, for
    type checking only)."""
    import ast

    root = Path(__file__).resolve().parent.parent / "dsmp"
    modules = {}
    for path in root.rglob("*.py"):
        name = ".".join(path.relative_to(root.parent).with_suffix("").parts)
        modules[name.removesuffix(".__init__")] = path
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*parts, *([node.module] if node.module else [])])
                for alias in node.names:
                    target = f"{base}.{alias.name}"
                    graph[name].add(target if target in modules else base)
            elif isinstance(node, ast.Import):
                graph[name].update(a.name for a in node.names)
    return {m: {d for d in deps if d in modules and d not in (m, "dsmp")}
            for m, deps in graph.items()}


def test_no_module_imports_itself_through_others() -> None:
    """0 import circles between dsmp's files (the package face, dsmp/__init__.py, hands
    names on lazily and is left out)."""
    graph = _import_graph()
    seen: dict[str, int] = {}  # 1: on the current path, 2: done
    circles = []

    def visit(module: str, path: list[str]) -> None:
        seen[module] = 1
        for dep in sorted(graph[module]):
            if seen.get(dep) == 1:
                circles.append([*path[path.index(dep):], dep])
            elif dep not in seen:
                visit(dep, [*path, dep])
        seen[module] = 2

    for module in sorted(graph):
        if module not in seen:
            visit(module, [module])
    assert circles == [], circles


@pytest.mark.parametrize("call", [
    lambda: dsmp.ingest(5), lambda: dsmp.ingest([]), lambda: dsmp.evaluate(5),
    lambda: dsmp.evaluate([]), lambda: dsmp.load(5), lambda: dsmp.report_page(5),
    lambda: dsmp.draw_figures(5, dataset="x.h5"), lambda: dsmp.fit(5),
    lambda: dsmp.fit("no-such-dataset.h5"), lambda: dsmp.reproduce("no-such-model.h5", "none"),
], ids=["ingest-int", "ingest-empty", "evaluate-int", "evaluate-empty", "load-int",
        "report-int", "figures-int", "fit-int", "fit-missing", "reproduce-missing"])
def test_wrong_kinds_of_input_are_value_or_type_errors(call: Any) -> None:
    """Never a bare TypeError from deep inside: a ValueError (also a DsmpError) that says
    what to give."""
    with pytest.raises(ValueError, match=r"give|no such|not found|does not exist"):
        call()


def test_the_region_study_is_the_same_on_one_or_two_processes(both: dict[str, Any]) -> None:
    one = dsmp.evaluate(both["model"], starts=20, time_budget=2.0, jobs=1)
    two = dsmp.evaluate(both["model"], starts=20, time_budget=2.0, jobs=2)
    assert one.json() == two.json()
    assert [r["system"] for r in one["region"]] == ["position", "orientation"]


GOOD = Path(__file__).resolve().parent / "bad_inputs" / "good"


@pytest.mark.parametrize(("call", "kwargs", "words"), [
    ("reproduce", {"model": GOOD / "model.h5", "robot": "none",
                   "start_pose": [0.3, 0, 0.15, 1, 0, 0, 0], "start_q": [0.3, 0, 0.15, 0, 0, 0]},
     "start_pose and start_q both set the start"),
    ("reproduce", {"model": GOOD / "model.h5", "robot": "none", "ee_frame": "tool0"},
     "ee_frame picks an arm's end-effector frame; robot none"),
    ("reproduce", {"model": GOOD / "model.h5", "robot": "none", "region": 3.0},
     "region scales the box of starts N (or of target_pose auto)"),
    ("fit", {"dataset": GOOD / "dataset.h5", "components": 2, "max_components": 4},
     "max_components bounds the K that components auto tries"),
    ("evaluate", {"rollouts": [GOOD / "rollout.h5"], "starts": 5},
     "starts is the region study's (model MODEL.h5, no rollouts)"),
    ("draw_figures", {"output_dir": "never-written", "dataset": GOOD / "dataset.h5",
                      "region": 3.0},
     "region sizes the box drawn on the streamlines of model"),
])
def test_options_without_effect_are_refused_in_python_too(call: str, kwargs: dict[str, Any],
                                                          words: str) -> None:
    """The CLI's rules for options that apply only with another (Spec.needs) hold for the
    functions, in Python's words; the default value passed explicitly is not refused."""
    fn = getattr(dsmp, call)
    with pytest.raises(InvalidArgument, match=words.replace("(", r"\(").replace(")", r"\)")):
        fn(**kwargs)


def test_a_default_passed_explicitly_is_not_refused(tmp_path: Path) -> None:
    """Python cannot tell a default typed from one left out: it passes (the command line
    refuses ``--region 2`` without ``--starts``, as it sees what was typed)."""
    rollout = dsmp.reproduce(GOOD / "model.h5", "none", region=2.0, duration=0.2)
    assert rollout.summary["duration_s"] > 0


def test_load_reads_one_path_and_says_so_for_a_list(tmp_path: Path) -> None:
    """``dsmp.load`` of a list read its first entry and dropped the rest without a word."""
    from dsmp.validation import InvalidArgument

    good = Path(__file__).parent / "bad_inputs" / "good"
    for paths in ([good / "model.h5"], [good / "model.h5", good / "dataset.h5"]):
        with pytest.raises(InvalidArgument, match="reads one file or folder"):
            dsmp.load(paths)
    assert dsmp.load(good / "model.h5").describe()
