"""Shared fixtures: paths of the bundled scenes and sessions, a short simulated session, and the
laser board's firmware emulator; the helpers they use are in tests/helpers/."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import settings

from stripescan.drivers.emulator.board_emulator import BoardEmulator

ROOT = Path(__file__).resolve().parents[1]
SCENES = ROOT / "fixtures" / "scenes"
SESSIONS = ROOT / "fixtures" / "sessions"
SHARED_DATA = ROOT.parent / "shared" / "data"

# Tests check results, not speed (benchmarks/ measures that): no per-example deadline, which a
# cold first run — imports, caches — can overrun without anything being wrong.
settings.register_profile("stripescan", deadline=None)
settings.load_profile("stripescan")

EMULATOR_WATCHDOG_MS = 200  # short, so the watchdog tests wait little


@pytest.fixture(scope="session")
def short_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three sweeps of the Fig. 10 scene (``tests.helpers.simulated.short_scene``), simulated
    once for the whole run: a test that changes the session changes a copy of it."""
    from stripescan.config.scene import load_scene
    from stripescan.simulator.record import simulate
    from tests.helpers.simulated import short_scene

    folder = tmp_path_factory.mktemp("short")
    simulate(load_scene(short_scene(folder, sweeps=3)), folder / "session")
    return folder / "session"


@pytest.fixture
def dialect() -> str:
    """The board dialect the ``emulator`` fixture plays; a test module overrides it (with
    params, to run on every dialect) or a test parametrizes it."""
    return "stripescan"


@pytest.fixture
def emulator(dialect: str) -> Iterator[BoardEmulator]:
    """The firmware emulator of ``dialect`` on a real pseudo-terminal."""
    with BoardEmulator(dialect=dialect, watchdog_ms=EMULATOR_WATCHDOG_MS) as emu:
        yield emu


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
