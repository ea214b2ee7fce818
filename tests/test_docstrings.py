"""Module docstrings state the contract and the rule in a page at most: the history of a
rule is in the design notes (docs/design-notes.md)."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "rompla"
MODULES = sorted(PACKAGE.rglob("*.py"))
MAX_LINES = 30  # "about 25 lines of prose", with a formula or a table


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_a_module_docstring_is_short(path):
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    assert len(doc.splitlines()) <= MAX_LINES, f"{path.name}: move the history to the design notes"
