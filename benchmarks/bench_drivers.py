"""The drivers' speed: laser board round trips over a real pty, and recording a session.

Round trips are ``set_laser`` on the firmware emulator, our dialect (id, checksum, state in the
reply) beside the Horus G-code one. Recording replays the bundled Fig. 10 session through
playback cameras and the emulated board into a new session; the baseline is the floor under
it, the same frames read from the session and written by the session writer with no devices.
The laser on-time is how long each laser step keeps a diode on, from the emulator's log.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.figures import Figure
from stripescan.config.rig_config import load_rig_config
from stripescan.drivers.boards.board_dialects import BOARD_DIALECTS
from stripescan.drivers.emulator.board_emulator import BoardEmulator
from stripescan.drivers.session import SessionReader
from stripescan.workflows.scanning import scan
from tests.conftest import ROOT
from tests.helpers.rewritten import rewrite_session

FIXTURE = ROOT / "fixtures" / "sessions" / "fig10"
RIG = ROOT / "fixtures" / "rigs" / "fig10-playback.yaml"
ROUND_TRIPS = 300


def _round_trip_ms(dialect: str) -> float:
    with BoardEmulator(dialect=dialect) as emulator:
        with BOARD_DIALECTS.make(dialect, emulator.device) as board:
            board.arm()
            started = time.perf_counter()
            for k in range(ROUND_TRIPS):
                board.set_laser(k % 3)
            seconds = time.perf_counter() - started
    # A Horus switch is one M70 and one M71 exchange; ours is one LASER exchange.
    return 1000 * seconds / ROUND_TRIPS


def _writer_only_ms(out: Path) -> float:
    started = time.perf_counter()
    frames = len(rewrite_session(SessionReader(FIXTURE), out, images="png").frames)
    return 1000 * (time.perf_counter() - started) / frames


def _laser_on_ms(emulator: BoardEmulator) -> float:
    events = emulator.events()
    spans = [b.t_s - a.t_s for a, b in zip(events, events[1:], strict=False) if a.mask]
    return 1000 * float(np.mean(spans))


def run() -> list[Figure]:
    stripescan_ms = _round_trip_ms("stripescan")
    horus_ms = _round_trip_ms("horus")
    config = load_rig_config(RIG)
    with tempfile.TemporaryDirectory() as folder:
        floor_ms = _writer_only_ms(Path(folder) / "writer-only")
        with BoardEmulator() as emulator:
            summary = scan(config, Path(folder) / "scan", board_port=emulator.device)
            on_ms = _laser_on_ms(emulator)
    scan_ms = 1000 * summary.seconds / summary.frames_written
    return [
        Figure("board_set_laser_round_trip", stripescan_ms, "ms", baseline=horus_ms),
        Figure("scan_playback_per_frame", scan_ms, "ms", baseline=floor_ms),
        Figure("scan_laser_on_per_step", on_ms, "ms"),
    ]
