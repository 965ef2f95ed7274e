"""The bad-input corpus (``tests/bad_inputs/``): every command on every file it could be given.

``tests/bad_inputs/cases.toml`` maps each damaged or mistaken file to the exact error line of
every command that reads files of its kind.  Each case runs in a fresh copy of the corpus, from
inside it (so the line names the file as the user typed it), and checks the whole contract:

* exactly one stderr line, and it is the recorded one (it names the file and the fix);
* no traceback, nothing on stdout, a non-zero exit;
* nothing written: the ``out/`` folder stays empty (no output, no temporary);
* no input file created, changed or removed.

Positive controls show that the commands succeed on ``good/`` with the same arguments, so a
case fails for its file, not for its command line.  ``python tests/bad_inputs/generate.py``
rebuilds the corpus files.
"""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

import pytest
from conftest import run_captured

CORPUS = Path(__file__).resolve().parent / "bad_inputs"
OUT = "out"

# The command lines, with FILE standing for the corpus file under test.
COMMANDS: dict[str, list[str]] = {
    "ingest": ["ingest", "FILE", "-o", f"{OUT}/dataset.h5"],
    "fit": ["fit", "FILE", "-o", f"{OUT}/model.h5", "--components", "2"],
    "inspect": ["inspect", "FILE"],
    "validate": ["validate", "FILE"],
    "reproduce": ["reproduce", "FILE", "--robot", "none", "--duration", "0.2",
                  "-o", f"{OUT}/rollout.h5"],
    "reproduce-scenario": ["reproduce", "good/model.h5", "--robot", "none", "--duration", "0.2",
                           "--scenario", "FILE", "-o", f"{OUT}/rollout.h5"],
    "reproduce-urdf": ["reproduce", "good/model.h5", "--robot", "FILE", "--ee-frame", "tool",
                       "--position-only", "--target-pose", "auto", "--duration", "0.2",
                       "-o", f"{OUT}/rollout.h5"],
    "evaluate": ["evaluate", "FILE", "-o", f"{OUT}/metrics.json"],
    "evaluate-dataset": ["evaluate", "good/rollout.h5", "--dataset", "FILE",
                         "-o", f"{OUT}/metrics.json"],
    "evaluate-model": ["evaluate", "--model", "FILE", "--starts", "2", "--time-budget", "0.5",
                       "-o", f"{OUT}/region.json"],
    "plot": ["plot", "FILE", "-o", f"{OUT}/figures"],
    "plot-dataset": ["plot", "--dataset", "FILE", "-o", f"{OUT}/figures"],
    "plot-model": ["plot", "--model", "FILE", "-o", f"{OUT}/figures"],
}

# The commands that read each kind of file (a file of no kind goes to every HDF5 reader).
READERS: dict[str, list[str]] = {
    "csv": ["ingest"],
    "scenario": ["reproduce-scenario"],
    "urdf": ["reproduce-urdf"],
    "dataset": ["fit", "inspect", "validate", "evaluate-dataset", "plot-dataset"],
    "model": ["reproduce", "inspect", "validate", "evaluate-model", "plot-model"],
    "rollout": ["evaluate", "inspect", "validate", "plot"],
}
READERS["hdf5"] = list(dict.fromkeys(READERS["dataset"] + READERS["model"] + READERS["rollout"]))

# A good file of each kind, for the positive controls.
GOOD = {"csv": "good/demo.csv", "dataset": "good/dataset.h5", "model": "good/model.h5",
        "rollout": "good/rollout.h5", "scenario": "good/scenario.toml",
        "urdf": "good/arm.urdf"}


def kind_of(relative: str) -> str:
    """The kind of a corpus file, from its folder and (for HDF5) its name."""
    folder, name = relative.split("/", 1)
    if folder == "hdf5":
        prefix = name.split("_", 1)[0]
        return prefix if prefix in ("dataset", "model", "rollout") else "hdf5"
    return {"csv": "csv", "scenarios": "scenario", "urdf": "urdf"}[folder]


def corpus_files() -> list[str]:
    return sorted(str(p.relative_to(CORPUS)) for folder in ("csv", "hdf5", "scenarios", "urdf")
                  for p in (CORPUS / folder).iterdir() if p.is_file())


def load_cases() -> dict[str, dict[str, str]]:
    with open(CORPUS / "cases.toml", "rb") as f:
        return tomllib.load(f)


def argv_for(command: str, file: str) -> list[str]:
    return [file if a == "FILE" else a for a in COMMANDS[command]]


def snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


run = run_captured  # in-process: exit code, stdout, stderr


@pytest.fixture
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh copy of the corpus with an empty ``out/``, as the current directory."""
    root = tmp_path / "corpus"
    shutil.copytree(CORPUS, root, ignore=shutil.ignore_patterns("*.py", "cases.toml"))
    (root / OUT).mkdir()
    monkeypatch.chdir(root)
    return root


CASES = load_cases()
PARAMS = [pytest.param(file, command, id=f"{file}:{command}")
          for file in corpus_files() for command in READERS[kind_of(file)]]


def test_corpus_is_complete() -> None:
    """Every file has its lines, for exactly the commands that read its kind; 40 files at least."""
    files = corpus_files()
    assert len(files) >= 40
    assert sorted(CASES) == files
    for file in files:
        assert sorted(CASES[file]) == sorted(READERS[kind_of(file)]), file


@pytest.mark.parametrize(("file", "command"), PARAMS)
def test_bad_input(file: str, command: str, workdir: Path,
                   capsys: pytest.CaptureFixture[str]) -> None:
    before = snapshot(workdir)
    code, out, err = run(argv_for(command, file), capsys)
    assert "Traceback" not in err, err
    assert code != 0, f"exit 0 for {file}; stderr={err!r}"
    assert out == "", out
    assert err == f"error: {CASES[file][command]}\n"
    assert list((workdir / OUT).iterdir()) == [], "something was written"
    assert snapshot(workdir) == before, "an input changed"


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_command_works_on_good_input(command: str, workdir: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    kind = next(k for k, readers in READERS.items() if k != "hdf5" and command in readers)
    code, _, err = run(argv_for(command, GOOD[kind]), capsys)
    assert code == 0, err
