"""The laser board: the ``LaserBoard`` interface the rest of the suite uses, its errors and limits.

``LaserBoard`` is the one interface, in the manner of python-can's ``Bus``: a context manager
whose ``close()`` is the shutdown and always leaves the lasers off. Its implementations are the
board dialects of :data:`stripescan.drivers.boards.board_dialects.BOARD_DIALECTS`, each a
:class:`~stripescan.drivers.boards.serial_board.SerialLaserBoard` on a serial line.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Self

MAX_LASERS = 8
"""Laser outputs a board may have: ids 0..7, one bit each of a mask."""
WATCHDOG_MS_RANGE = (20, 60_000)
"""The watchdog periods (ms) a board keeps: heartbeats must come more often."""
MAX_ON_MS_RANGE = (20, 600_000)
"""The longest times (ms) a board lets one laser stay on without being switched again."""


class BoardError(RuntimeError):
    """A laser-board failure; the message names the port and the command."""


class BoardTimeout(BoardError):
    """No valid reply after the bounded retries; ``received`` holds the bad lines seen."""

    def __init__(self, message: str, received: Sequence[bytes] = ()) -> None:
        super().__init__(message)
        self.received = tuple(received)


class BoardDisconnected(BoardError):
    """The serial line hung up or the device vanished."""


class BoardRefused(BoardError):
    """The board answered with an error: ``code`` (None where the dialect has none), ``reason``."""

    def __init__(self, message: str, *, code: int | None, reason: str) -> None:
        super().__init__(message)
        self.code = code
        self.reason = reason


class BoardHandshakeError(BoardError):
    """The board is not one this driver can use: banner, protocol version or laser count."""


@dataclass(frozen=True)
class BoardStatus:
    armed: bool
    mask: int  # bit i set = laser i on
    watchdog_ms: int | None  # None where the board has no such setting (horus)
    max_on_ms: int | None
    fault: str | None  # "watchdog", "max-on", or None


class LaserBoard(ABC):
    """A board of laser line diodes, python-can ``Bus`` style: ``close()`` is the shutdown.

    ``with board:`` opens it and, however the block ends, closes it with every laser off.
    """

    lasers: tuple[int, ...]
    #: Whether the board acknowledged every laser off when it was last closed: None before
    #: that, False when it could not (a lost line, no reply: its watchdog acts then).
    off_acknowledged: bool | None = None

    @abstractmethod
    def open(self) -> None:
        """Connect, check the board is one we can use, configure it, switch everything off."""

    @abstractmethod
    def close(self) -> None:
        """All off and disarm (best effort), stop heartbeats, close the port; never raises."""

    @abstractmethod
    def arm(self) -> None:
        """Allow lasers on, and start heartbeats."""

    @abstractmethod
    def disarm(self) -> None:
        """Switch everything off and forbid lasers on; then stop heartbeats."""

    @abstractmethod
    def set_laser(self, laser: int) -> int:
        """Exactly ``laser`` on, the others off (-1: all off); the acknowledged mask."""

    @abstractmethod
    def set_mask(self, mask: int) -> int:
        """The lasers of ``mask`` (bit i = laser i) on, the others off; the acknowledged mask."""

    @abstractmethod
    def all_off(self) -> None:
        """Every laser off."""

    @abstractmethod
    def status(self) -> BoardStatus:
        """The board's state."""

    @abstractmethod
    def heartbeat(self) -> None:
        """Feed the board's watchdog."""

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
