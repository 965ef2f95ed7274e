"""The API reference (``docs/api.md``) is generated from the docstrings and kept current."""

from __future__ import annotations

import runpy
from pathlib import Path

DOCS = Path(__file__).resolve().parent.parent / "docs"


def test_the_api_reference_is_current() -> None:
    """``make docs`` after changing the API; this fails while the file is stale."""
    generator = runpy.run_path(str(DOCS / "generate_api.py"))
    assert (DOCS / "api.md").read_text(encoding="utf-8") == generator["render"](), \
        "docs/api.md is stale: run make docs"
