"""A bench check of a real laser board (``--hardware``).

The board is $STRIPESCAN_TEST_BOARD (default /dev/ttyACM0) speaking $STRIPESCAN_TEST_DIALECT
(default stripescan). Watch the diodes: each comes on briefly, one at a time.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from stripescan.drivers.boards.board_dialects import BOARD_DIALECTS

PORT = os.environ.get("STRIPESCAN_TEST_BOARD", "/dev/ttyACM0")
DIALECT = os.environ.get("STRIPESCAN_TEST_DIALECT", "stripescan")

pytestmark = pytest.mark.hardware


def test_each_laser_switches_on_alone_and_off():
    with BOARD_DIALECTS.make(DIALECT, PORT) as board:
        board.arm()
        for laser in board.lasers:
            assert board.set_laser(laser) == 1 << laser
            assert board.status().mask == 1 << laser
            time.sleep(0.2)
        board.all_off()
        assert board.status().mask == 0


def test_heartbeats_keep_a_laser_on_past_the_watchdog_period():
    with BOARD_DIALECTS.make(DIALECT, PORT, watchdog_ms=300) as board:
        board.arm()
        board.set_laser(board.lasers[0])
        time.sleep(0.9)
        assert board.status().mask == 1 << board.lasers[0]


@pytest.mark.skipif(DIALECT != "stripescan", reason="a stock Horus board has no watchdog")
def test_the_board_watchdog_switches_off_when_the_host_dies():
    host = (
        "import sys, time\n"
        "from stripescan.drivers.boards.board_dialects import BOARD_DIALECTS\n"
        f"board = BOARD_DIALECTS.make({DIALECT!r}, {PORT!r}, watchdog_ms=300)\n"
        "board.open(); board.arm(); board.set_laser(board.lasers[0])\n"
        "print('on', flush=True); time.sleep(60)\n"
    )
    process = subprocess.Popen([sys.executable, "-c", host], stdout=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "on"
    process.kill()
    process.wait(timeout=10)
    time.sleep(0.5)
    with BOARD_DIALECTS.make(DIALECT, PORT) as board:
        status = board.status()
    assert status.mask == 0 and status.fault == "watchdog"
