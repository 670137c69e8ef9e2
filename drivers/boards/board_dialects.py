"""The laser-board dialects, by the name a rig file gives them: the one list of them.

Each is a :class:`~stripescan.drivers.boards.serial_board.SerialLaserBoard` subclass in a module
of its own, imported only when its name is asked for. A new dialect is one such module and one
line here; the README's "Extending" section shows one.
"""

from __future__ import annotations

from stripescan.drivers.backends import Backends
from stripescan.drivers.boards.laser_board import LaserBoard

BOARD_DIALECTS = Backends(
    "board dialect",
    LaserBoard,
    {
        "stripescan": "stripescan.drivers.boards.stripescan_board:StripescanBoard",
        "horus": "stripescan.drivers.boards.horus_board:HorusBoard",
    },
    given=("port", "lasers"),
)
"""Dialect name -> board class; ``port`` and ``lasers`` come from the rig file's board port and
lasers, the other constructor arguments are the board's options."""
