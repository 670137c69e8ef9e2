"""The README's table of promises and the tests that back them: every test it names exists,
so the table cannot point at a test that was renamed or removed."""

from __future__ import annotations

import ast
import re

from tests.conftest import ROOT


def _promised_tests() -> list[tuple[str, str]]:
    """(file, test name) of every test the README's promise table names; ``…::`` repeats the
    file named before it in the row."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    found = []
    for row in (line for line in text.splitlines() if line.startswith("| ") and "::" in line):
        file = None
        for path, name in re.findall(r"`(tests/[\w/]+\.py|…)::(\w+)`", row):
            file = file if path == "…" else path
            found.append((file, name))
    return found


def test_every_test_the_readme_promises_by_exists():
    promised = _promised_tests()
    assert len(promised) >= 15
    for file, name in promised:
        tree = ast.parse((ROOT / file).read_text(encoding="utf-8"))
        names = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
        assert name in names, f"README names {file}::{name}, which is not there"
