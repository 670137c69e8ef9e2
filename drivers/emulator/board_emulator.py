"""Firmware emulator of the laser board, served on a real pseudo-terminal.

``BoardEmulator(...).start()`` opens a pty and returns its slave device path (``/dev/pts/N``),
which any serial client opens like a USB CDC port. A daemon thread plays the board's firmware on
the master side: the firmware of the dialect asked for, from :data:`FIRMWARES` (one
:class:`~stripescan.drivers.emulator.board_firmware.BoardFirmware` subclass per dialect).

Every change of the laser mask is logged as a :class:`LaserEvent` (and, with ``log_path``, as a
CSV row flushed and fsync'd as it happens, so another process can watch it), as are the
lifecycle events "start", "hangup" and "stop". Faults can be injected into the next replies, and
``hang_up()`` drops the line as an unplugged USB device would.

The emulator keeps its own slave descriptor open: otherwise the master would read EIO whenever
no host has the port open, and a host closing, reopening or dying (SIGKILL mid-command
included) would take the board down with it.
"""

from __future__ import annotations

import os
import random
import select
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from stripescan.drivers.backends import Backends
from stripescan.drivers.emulator.board_firmware import BoardFirmware
from stripescan.utils.validation import is_int

FIRMWARES = Backends(
    "board firmware",
    BoardFirmware,
    {
        "stripescan": "stripescan.drivers.emulator.stripescan_firmware:StripescanFirmware",
        "horus": "stripescan.drivers.emulator.horus_firmware:HorusFirmware",
    },
)
"""Dialect name -> the firmware the emulator plays for it."""

EVENT_LOG_HEADER = "t_s,mask,reason"
_POLL_S = 0.002  # the serve loop's longest sleep: how late the watchdog and max-on may act, s
_READ_BYTES = 4096
_GARBAGE_BYTES = bytes(b for b in range(256) if b != 0x0A)  # anything but the terminator


@dataclass(frozen=True)
class LaserEvent:
    """The laser mask after an event at ``t_s`` (time.monotonic() seconds), and why."""

    t_s: float
    mask: int
    reason: str  # "start", "command", "reset", "watchdog", "max-on", "hangup", "stop"


def _open_event_log(path: Path) -> TextIO:
    """``path`` opened to append events: a new log gets its header; an existing one must be an
    event log (ValueError else, and it is left as it was), and loses a torn last row."""
    if path.is_file() and path.stat().st_size > 0:
        read_event_log(path)  # refuses a file that is no event log
        data = path.read_bytes()
        whole = data.rfind(b"\n") + 1
        log = open(path, "r+", encoding="ascii")
        log.truncate(whole)
        log.seek(whole)
        return log
    log = open(path, "a", encoding="ascii")
    log.write(EVENT_LOG_HEADER + "\n")
    return log


def read_event_log(path: str | os.PathLike[str]) -> list[LaserEvent]:
    """The events of a ``log_path`` file; a torn last row (a writer mid-write) is left out.

    Raises ValueError for a file that is not an event log.
    """
    text = Path(path).read_text(encoding="ascii")
    rows = text.split("\n")
    if rows[0] != EVENT_LOG_HEADER:
        raise ValueError(f"{path}: not an event log (header {rows[0]!r})")
    events = []
    for number, row in enumerate(rows[1:-1], start=2):  # rows[-1]: "" or a torn row
        fields = row.split(",")
        if len(fields) != 3:
            raise ValueError(f"{path}:{number}: expected t_s,mask,reason, got {row!r}")
        events.append(LaserEvent(float(fields[0]), int(fields[1]), fields[2]))
    return events


class BoardEmulator:
    """The laser board's firmware of ``dialect`` (a name of :data:`FIRMWARES`) on a
    pseudo-terminal; see the module docstring.

    ``watchdog_ms`` and ``max_on_ms`` are the power-up values (the stripescan dialect's ``WDG``
    and ``MAXON`` change them); ``seed`` makes the injected garbage reproducible.
    """

    def __init__(
        self,
        *,
        dialect: str = "stripescan",
        lasers: int = 3,
        watchdog_ms: int = 500,
        max_on_ms: int = 2000,
        log_path: str | os.PathLike[str] | None = None,
        name: str = "stripescan-emulator",
        seed: int = 0,
    ) -> None:
        self._firmware = FIRMWARES.make(
            dialect,
            lasers=lasers,
            watchdog_ms=watchdog_ms,
            max_on_ms=max_on_ms,
            name=name,
            reply=self._reply,
            write=self._write,
            record=self._record,
        )
        self._log_path = None if log_path is None else Path(log_path)
        self._rng = random.Random(seed)

        self._lock = threading.Lock()
        self._events: list[LaserEvent] = []
        self._drop = self._garble = self._truncate = 0

        self._device: str | None = None
        self._master = self._slave = -1
        self._wake_r = self._wake_w = -1
        self._thread: threading.Thread | None = None
        self._quit_reason: str | None = None
        self._log = None

    # --- lifecycle ---

    def start(self) -> str:
        """Open the pty, power the board up (all off, disarmed) and serve; the slave path."""
        if self._thread is not None:
            raise RuntimeError("the emulator was already started")
        if self._log_path is not None:
            self._log = _open_event_log(self._log_path)  # closed by stop()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF translation: bytes pass as sent
        os.set_blocking(self._master, False)
        self._wake_r, self._wake_w = os.pipe()
        self._device = os.ttyname(self._slave)
        now = time.monotonic()
        with self._lock:
            self._record(now, 0, "start")
            self._firmware.power_up(now)
        self._thread = threading.Thread(
            target=self._serve, name=f"board-emulator {self._device}", daemon=True
        )
        self._thread.start()
        return self._device

    def stop(self) -> None:
        """Switch the lasers off (event "stop") and close the pty; idempotent."""
        self._quit("stop")
        if self._log is not None:
            self._log.close()
            self._log = None

    def hang_up(self) -> None:
        """Drop the line: close the pty as an unplugged device would; lasers off, "hangup"."""
        self._quit("hangup")

    def __enter__(self) -> BoardEmulator:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # --- state ---

    @property
    def device(self) -> str:
        """The slave device path, e.g. /dev/pts/7."""
        if self._device is None:
            raise RuntimeError("the emulator has not been started")
        return self._device

    @property
    def mask(self) -> int:
        """Lasers on now: bit i set = laser i on."""
        with self._lock:
            return self._firmware.mask

    @property
    def armed(self) -> bool:
        with self._lock:
            return self._firmware.armed

    @property
    def fault(self) -> str | None:
        """The latched fault ("watchdog", "max-on") or None; stripescan dialect only."""
        with self._lock:
            return self._firmware.fault

    def events(self) -> list[LaserEvent]:
        """A copy of the log of laser states, in order."""
        with self._lock:
            return list(self._events)

    def commands(self) -> list[str]:
        """Every line received, in order, without its terminator (Ctrl-X as "\\x18")."""
        with self._lock:
            return list(self._firmware.commands)

    # --- fault injection ---

    def drop_replies(self, n: int = 1) -> None:
        """Execute the next ``n`` commands but send no reply."""
        with self._lock:
            self._drop += _count(n)

    def garble_replies(self, n: int = 1) -> None:
        """Corrupt the next ``n`` replies: replaced by garbage, one byte changed or inserted."""
        with self._lock:
            self._garble += _count(n)

    def truncate_replies(self, n: int = 1) -> None:
        """Cut the next ``n`` replies short, terminator included, as a dropped-out line would."""
        with self._lock:
            self._truncate += _count(n)

    # --- the serve thread ---

    def _quit(self, reason: str) -> None:
        if self._thread is None or self._wake_w < 0:
            return  # never started, or already stopped
        if self._thread.is_alive():
            self._quit_reason = reason
            os.write(self._wake_w, b"!")
            self._thread.join()
        # The wake pipe is closed here, after the join, never by the serve thread: so the write
        # above cannot hit a descriptor that thread has just closed (or that was reused since).
        os.close(self._wake_r)
        os.close(self._wake_w)
        self._wake_r = self._wake_w = -1

    def _serve(self) -> None:
        try:
            while self._quit_reason is None:
                readable, _, _ = select.select([self._master, self._wake_r], [], [], _POLL_S)
                # Time acts first, as a firmware's timer does: a command that arrives after a
                # laser's maximum on-time is answered with that laser already off.
                with self._lock:
                    self._firmware.tick(time.monotonic())
                if self._master in readable:
                    self._receive(os.read(self._master, _READ_BYTES))
        finally:
            with self._lock:
                self._firmware.power_down(self._quit_reason or "stop", time.monotonic())
            os.close(self._master)
            os.close(self._slave)

    def _receive(self, data: bytes) -> None:
        now = time.monotonic()
        with self._lock:
            self._firmware.receive(data, now)

    def _record(self, now: float, mask: int, reason: str) -> None:
        event = LaserEvent(now, mask, reason)
        self._events.append(event)
        if self._log is not None:
            self._log.write(f"{event.t_s:.6f},{event.mask},{event.reason}\n")
            self._log.flush()
            os.fsync(self._log.fileno())

    def _reply(self, data: bytes) -> None:
        if self._drop:
            self._drop -= 1
            return
        if self._garble:
            self._garble -= 1
            data = self._garbled(data)
        elif self._truncate:
            self._truncate -= 1
            data = data[: self._rng.randrange(len(data))]
        self._write(data)

    def _garbled(self, data: bytes) -> bytes:
        body = bytearray(data[:-1])  # keep the final "\n": the host gets a whole, bad line
        mode = self._rng.randrange(3)
        if mode == 0:
            body = bytearray(self._rng.choice(_GARBAGE_BYTES) for _ in body)
        elif mode == 1:
            body[self._rng.randrange(len(body))] ^= self._rng.randrange(1, 256)
        else:
            body.insert(self._rng.randrange(len(body) + 1), self._rng.randrange(256))
        return bytes(body) + b"\n"

    def _write(self, data: bytes) -> None:
        try:
            os.write(self._master, data)
        except BlockingIOError:
            pass  # nobody drains the line and its buffer is full: a UART would drop bytes too


def _count(n: int) -> int:
    if not is_int(n) or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    return n
