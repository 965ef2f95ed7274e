"""The notebook tutorial (examples/tutorial.ipynb) runs, cell by cell, as a reader runs it."""

from __future__ import annotations

import ast
import json
import os
from pathlib import Path

import pytest

NOTEBOOK = Path(__file__).resolve().parent.parent / "examples" / "tutorial.ipynb"


def code_cells() -> list[str]:
    cells = json.loads(NOTEBOOK.read_text())["cells"]
    return ["".join(c["source"]) for c in cells if c["cell_type"] == "code"]


def test_the_notebook_has_no_stale_outputs() -> None:
    cells = json.loads(NOTEBOOK.read_text())["cells"]
    assert all(not c.get("outputs") for c in cells if c["cell_type"] == "code")


def test_the_notebook_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "__main__"}
    for i, source in enumerate(code_cells()):
        tree = ast.parse(source, f"cell {i}")
        # a cell's last expression is what Jupyter shows: evaluate it apart, as Jupyter does
        last = tree.body.pop() if tree.body and isinstance(tree.body[-1], ast.Expr) else None
        exec(compile(tree, f"cell {i}", "exec"), namespace)
        if last is not None:
            shown = eval(compile(ast.Expression(last.value), f"cell {i}", "eval"), namespace)
            assert "object at 0x" not in repr(shown), (i, repr(shown))  # a readable repr
    assert namespace["rollout"].converged  # type: ignore[attr-defined]
    assert namespace["sweep"].converged == 6  # type: ignore[attr-defined]
    assert (tmp_path / "tutorial-out" / "figures" / "paths.png").is_file()
    assert os.path.getsize(tmp_path / "tutorial-out" / "metrics.json") > 0
