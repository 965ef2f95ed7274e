"""Write ``docs/api.md``, the reference of dsmp's Python API, from its docstrings.

Run ``python docs/generate_api.py`` (``make docs``) after changing the API; a test checks that
the committed file is what this prints.
"""

from __future__ import annotations

import inspect
import sys
from pathlib import Path

import dsmp
from dsmp.pipeline.parameters import EVALUATE, FIT, INGEST, PLOT, REPLAY, REPRODUCE, Spec

DECLARED = {"ingest": INGEST, "fit": FIT, "reproduce": REPRODUCE, "evaluate": EVALUATE,
            "draw_figures": PLOT, "replay_page": REPLAY}

OUT = Path(__file__).resolve().parent / "api.md"


def _doc(obj: object) -> str:
    return inspect.cleandoc(obj.__doc__ or "(no docstring)")


def _signature(name: str, obj: object) -> str:
    """``name(param: annotation = default, ...) -> return``, annotations as written."""
    try:
        sig = inspect.signature(obj)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return f"{name}(...)"
    params = []
    for p in sig.parameters.values():
        if p.name == "self":
            continue
        star = {p.VAR_POSITIONAL: "*", p.VAR_KEYWORD: "**"}.get(p.kind, "")
        text = star + (p.name if p.annotation is p.empty else f"{p.name}: {p.annotation}")
        params.append(text if p.default is p.empty else f"{text} = {p.default!r}")
    returns = "" if sig.return_annotation is sig.empty else f" -> {sig.return_annotation}"
    return f"{name}({', '.join(params)}){returns}"


def _arguments(spec: Spec) -> list[str]:
    """The declared arguments of a pipeline step as a Markdown table."""
    rows = ["| argument | default | flag | what |", "|---|---|---|---|"]
    for p in spec.params:
        text = p.help.replace("|", "\\|")
        rows.append(f"| `{p.name}` | `{p.default!r}` | `{p.option}` | {text} |")
    return [*rows, ""]


def render() -> str:
    """The whole reference as Markdown."""
    parts = ["# dsmp Python API", "",
             "Generated from the docstrings by `docs/generate_api.py` (`make docs`); the module "
             "overviews are in `dsmp/pipeline/__init__.py`, `dsmp/api.py` and "
             "`dsmp/estimator.py`. Units: metres, radians, seconds; quaternions scalar first "
             "`[w, x, y, z]`.", ""]
    for name in sorted(dsmp.__all__):
        obj = getattr(dsmp, name)
        kind = "class" if inspect.isclass(obj) else "function"
        parts += [f"## `dsmp.{_signature(name, obj)}`", "", f"*{kind}* — {_doc(obj)}", ""]
        if name in DECLARED:
            parts += ["The arguments after the first, their defaults and their flags:", "",
                      *_arguments(DECLARED[name])]
        if not inspect.isclass(obj):
            continue
        for member, value in sorted(vars(obj).items()):
            if member.startswith("_"):
                continue
            target = value.fget if isinstance(value, property) else value
            if not callable(target) or not getattr(target, "__doc__", None):
                continue
            label = member if isinstance(value, property) else _signature(member, target)
            parts += [f"### `{name}.{label}`", "", _doc(target), ""]
    return "\n".join(parts).rstrip() + "\n"


if __name__ == "__main__":
    text = render()
    if "--check" in sys.argv:
        sys.exit(0 if OUT.read_text(encoding="utf-8") == text else 1)
    OUT.write_text(text, encoding="utf-8")
    print(f"wrote {OUT.name}: {len(text.splitlines())} lines")
