"""Shared fixtures: paths of the bundled scenes and sessions, and small simulated sessions."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "fixtures" / "scenes"
SESSIONS = ROOT / "fixtures" / "sessions"
SHARED_DATA = ROOT.parent / "shared" / "data"

# Tests check results, not speed (benchmarks/ measures that): no per-example deadline, which a
# cold first run — imports, caches — can overrun without anything being wrong.
settings.register_profile("stripescan", deadline=None)
settings.load_profile("stripescan")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--hardware",
        action="store_true",
        help="also run tests that need a real camera or laser board",
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--hardware"):
        return
    skip = pytest.mark.skip(reason="needs real hardware (run with --hardware)")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)
