"""The firmware of an emulated laser board: its laser outputs, the watchdog and the maximum
on-time, which every dialect's firmware shares, and the hooks each dialect fills in.

:class:`~stripescan.drivers.emulator.board_emulator.BoardEmulator` plays a firmware on its
pseudo-terminal: it calls :meth:`BoardFirmware.receive` with the bytes that arrive and
:meth:`BoardFirmware.tick` as time passes, both under its lock, with ``time.monotonic()``
seconds. A firmware answers through ``reply`` (which the emulator's fault injection may drop,
garble or cut short) or ``write`` (bytes sent as they are: a banner), and reports every change
of its lasers through ``record(t_s, mask, reason)``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable

from stripescan.drivers.boards.laser_board import MAX_LASERS, MAX_ON_MS_RANGE, WATCHDOG_MS_RANGE
from stripescan.utils.validation import check_int_range

Send = Callable[[bytes], None]
Record = Callable[[float, int, str], None]


class BoardFirmware(ABC):
    """A board with ``lasers`` outputs that power up off; ``watchdog_ms`` and ``max_on_ms`` are
    its power-up watchdog period and maximum on-time, ``name`` what it calls itself.

    A dialect subclass implements :meth:`receive` and :meth:`watched`, and may extend
    :meth:`power_up` and :meth:`trip`. It changes its lasers only through :meth:`set_mask`.
    """

    def __init__(
        self,
        *,
        lasers: int,
        watchdog_ms: int,
        max_on_ms: int,
        name: str,
        reply: Send,
        write: Send,
        record: Record,
    ) -> None:
        check_int_range("lasers", lasers, 1, MAX_LASERS)
        check_int_range("watchdog_ms", watchdog_ms, *WATCHDOG_MS_RANGE, unit="ms")
        check_int_range("max_on_ms", max_on_ms, *MAX_ON_MS_RANGE, unit="ms")
        self.lasers = lasers
        self.watchdog_ms = watchdog_ms
        self.max_on_ms = max_on_ms
        self.name = name
        self.reply = reply
        self.write = write
        self._record = record
        self.mask = 0  # lasers on now: bit i set = laser i on
        self.armed = False
        self.fault: str | None = None  # the latched fault, where the dialect latches one
        self.commands: list[str] = []  # every line received, without its terminator
        self.last_heard = 0.0  # when the watchdog was last fed, monotonic s
        self._on_since: dict[int, float] = {}  # laser -> when it last went on, monotonic s

    @abstractmethod
    def receive(self, data: bytes, now: float) -> None:
        """Take the bytes that arrived at ``now``: read their lines and answer them."""

    @abstractmethod
    def watched(self) -> bool:
        """Whether the watchdog runs now (it trips when nothing feeds it for a period)."""

    def power_up(self, now: float) -> None:
        """The board is switched on at ``now``: every laser off."""
        self.last_heard = now

    def tick(self, now: float) -> None:
        """Time passes: the watchdog and the maximum on-time act."""
        if self.watched() and now - self.last_heard > self.watchdog_ms / 1000:
            self.trip("watchdog", now)
        max_on_s = self.max_on_ms / 1000
        if any(now - since > max_on_s for since in self._on_since.values()):
            self.trip("max-on", now)

    def trip(self, fault: str, now: float) -> None:
        """``fault`` ("watchdog", "max-on") switches every laser off."""
        self.set_mask(0, fault, now)

    def set_mask(self, mask: int, reason: str, now: float) -> None:
        """Lasers of ``mask`` on, the others off, at ``now``; a change is recorded with
        ``reason``. A laser's on-time runs from its switch from off to on."""
        for laser in range(self.lasers):
            if mask >> laser & 1:
                self._on_since.setdefault(laser, now)
            else:
                self._on_since.pop(laser, None)
        if mask != self.mask:
            self.mask = mask
            self._record(now, mask, reason)

    def power_down(self, reason: str, now: float) -> None:
        """The board loses power (or its line) at ``now``: every laser off, recorded."""
        self.mask = 0
        self.armed = False
        self._on_since.clear()
        self._record(now, 0, reason)
