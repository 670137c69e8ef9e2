"""Firmware emulator of the laser board, served on a real pseudo-terminal.

``BoardEmulator(...).start()`` opens a pty and returns its slave device path (``/dev/pts/N``),
which any serial client opens like a USB CDC port. A daemon thread plays the board's firmware on
the master side, in either dialect:

- ``"stripescan"``: everything docs/protocol.md specifies — checksums, command ids, error codes,
  arming, the watchdog and the maximum on-time with their latched faults.
- ``"horus"``: the Horus/Ciclop grbl-based firmware — the banner after Ctrl-X (and once at
  start), ``M71Tn`` / ``M70Tn``, ``ok`` / ``error``; plus, unlike a stock board, a watchdog
  (lasers off when no line at all arrives for ``watchdog_ms`` while any is on) and a maximum
  on-time, as modified firmware would have.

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

from stripescan.drivers import laser_protocol as lp

EVENT_LOG_HEADER = "t_s,mask,reason"
_POLL_S = 0.002  # the serve loop's longest sleep: how late the watchdog and max-on may act, s
_READ_BYTES = 4096
_HORUS_VERSION = "0.2"
_HORUS_MAX_LINE = 80  # grbl's LINE_BUFFER_SIZE
_GARBAGE_BYTES = bytes(b for b in range(256) if b != 0x0A)  # anything but the terminator


@dataclass(frozen=True)
class LaserEvent:
    """The laser mask after an event at ``t_s`` (time.monotonic() seconds), and why."""

    t_s: float
    mask: int
    reason: str  # "start", "command", "reset", "watchdog", "max-on", "hangup", "stop"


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
    """The laser board's firmware on a pseudo-terminal; see the module docstring.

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
        if dialect not in lp.DIALECTS:
            raise ValueError(f"unknown dialect {dialect!r}; choose one of {', '.join(lp.DIALECTS)}")
        if isinstance(lasers, bool) or not isinstance(lasers, int):
            raise ValueError(f"lasers must be an integer, got {lasers!r}")
        if not 1 <= lasers <= lp.MAX_LASERS:
            raise ValueError(f"lasers must be in 1..{lp.MAX_LASERS}, got {lasers}")
        _check_range("watchdog_ms", watchdog_ms, lp.WATCHDOG_MS_RANGE)
        _check_range("max_on_ms", max_on_ms, lp.MAX_ON_MS_RANGE)
        # Fails now, with a ValueError, for a name HELLO could not carry.
        lp.encode_reply(lp.HelloReply(1, name, lp.PROTOCOL_VERSION, lasers))
        self._dialect = dialect
        self._lasers = lasers
        self._name = name
        self._watchdog_ms = watchdog_ms
        self._max_on_ms = max_on_ms
        self._log_path = None if log_path is None else Path(log_path)
        self._rng = random.Random(seed)

        self._lock = threading.Lock()
        self._mask = 0
        self._armed = False
        self._fault: str | None = None
        self._on_since: dict[int, float] = {}  # laser -> when it last went on, monotonic s
        self._last_heard = 0.0  # when the watchdog was last fed, monotonic s
        self._events: list[LaserEvent] = []
        self._commands: list[str] = []
        self._drop = self._garble = self._truncate = 0
        self._rx = bytearray()
        self._overflow = False
        self._after_cr = False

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
            self._log = open(self._log_path, "w", encoding="ascii")  # closed by stop()
            self._log.write(EVENT_LOG_HEADER + "\n")
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no CR/LF translation: bytes pass as sent
        os.set_blocking(self._master, False)
        self._wake_r, self._wake_w = os.pipe()
        self._device = os.ttyname(self._slave)
        now = time.monotonic()
        with self._lock:
            self._last_heard = now
            self._record(now, "start")
            if self._dialect == "horus":
                self._write(b"\r\n" + self._banner())  # grbl greets at power-up too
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
            return self._mask

    @property
    def armed(self) -> bool:
        with self._lock:
            return self._armed

    @property
    def fault(self) -> str | None:
        """The latched fault ("watchdog", "max-on") or None; stripescan dialect only."""
        with self._lock:
            return self._fault

    def events(self) -> list[LaserEvent]:
        """A copy of the log of laser states, in order."""
        with self._lock:
            return list(self._events)

    def commands(self) -> list[str]:
        """Every line received, in order, without its terminator (Ctrl-X as "\\x18")."""
        with self._lock:
            return list(self._commands)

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
                if self._master in readable:
                    self._receive(os.read(self._master, _READ_BYTES))
                with self._lock:
                    self._tick(time.monotonic())
        finally:
            with self._lock:
                self._power_down(self._quit_reason or "stop")
            os.close(self._master)
            os.close(self._slave)

    def _receive(self, data: bytes) -> None:
        now = time.monotonic()
        with self._lock:
            if self._dialect == "stripescan":
                self._receive_stripescan(data, now)
            else:
                self._receive_horus(data, now)

    def _tick(self, now: float) -> None:
        watchdog_s = self._watchdog_ms / 1000
        if self._dialect == "stripescan":
            watched = self._armed
        else:
            watched = self._mask != 0
        if watched and now - self._last_heard > watchdog_s:
            self._trip("watchdog", now)
        max_on_s = self._max_on_ms / 1000
        if any(now - since > max_on_s for since in self._on_since.values()):
            self._trip("max-on", now)

    def _trip(self, fault: str, now: float) -> None:
        self._set_mask(0, fault, now)
        if self._dialect == "stripescan":
            self._armed = False
            self._fault = fault

    def _power_down(self, reason: str) -> None:
        self._mask = 0
        self._armed = False
        self._on_since.clear()
        self._record(time.monotonic(), reason)

    def _set_mask(self, mask: int, reason: str, now: float) -> None:
        for laser in range(self._lasers):
            if mask >> laser & 1:
                self._on_since.setdefault(laser, now)  # on-time runs from the off->on switch
            else:
                self._on_since.pop(laser, None)
        if mask != self._mask:
            self._mask = mask
            self._record(now, reason)

    def _record(self, now: float, reason: str) -> None:
        event = LaserEvent(now, self._mask, reason)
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

    # --- stripescan dialect ---

    def _receive_stripescan(self, data: bytes, now: float) -> None:
        for byte in data:
            if byte == 0x0A:
                line, overflow = bytes(self._rx), self._overflow
                self._rx.clear()
                self._overflow = False
                self._stripescan_line(line, overflow, now)
            elif len(self._rx) > lp.MAX_LINE_BYTES:  # one byte of slack for a "\r"
                self._overflow = True
            else:
                self._rx.append(byte)

    def _stripescan_line(self, line: bytes, overflow: bool, now: float) -> None:
        line = line.removesuffix(b"\r")
        if not line and not overflow:
            return  # blank lines are ignored: a host sends one to end a partial line
        self._commands.append(line.decode("ascii", "replace"))
        if overflow:
            code = lp.ErrorCode.LINE_TOO_LONG
            reply: lp.Reply = lp.ErrorReply(lp.UNATTRIBUTED_ID, code, lp.REASONS[code])
        else:
            reply = self._execute(lp.parse_command(line), now)
        self._reply(lp.encode_reply(reply))

    def _execute(self, parsed: lp.Command | lp.CommandError, now: float) -> lp.Reply:
        if isinstance(parsed, lp.CommandError):
            if parsed.verb is not None:  # a known verb with a bad argument still feeds the dog
                self._last_heard = now
            return lp.ErrorReply(parsed.id, parsed.code, lp.REASONS[parsed.code])
        self._last_heard = now
        cid, verb, arg = parsed.id, parsed.verb, parsed.arg
        if verb == "HELLO":
            return lp.HelloReply(cid, self._name, lp.PROTOCOL_VERSION, self._lasers)
        if verb == "STATUS":
            return lp.StatusReply(
                cid, self._armed, self._mask, self._watchdog_ms, self._max_on_ms, self._fault
            )
        if verb == "WDG":
            self._watchdog_ms = arg
            return lp.ValueReply(cid, verb, arg)
        if verb == "MAXON":
            self._max_on_ms = arg
            return lp.ValueReply(cid, verb, arg)
        if verb in ("LASER", "MASK"):
            refusal = self._refuse_switch(verb, arg)
            if refusal is not None:
                return lp.ErrorReply(cid, refusal, lp.REASONS[refusal])
            self._set_mask(1 << arg if verb == "LASER" else arg, "command", now)
        elif verb == "ARM":
            self._armed = True
            self._fault = None
        elif verb == "DISARM":
            self._set_mask(0, "command", now)
            self._armed = False
        elif verb == "OFF":
            self._set_mask(0, "command", now)
        return lp.StateReply(cid, verb, self._armed, self._mask)

    def _refuse_switch(self, verb: str, arg: int) -> lp.ErrorCode | None:
        mask = 1 << arg if verb == "LASER" else arg
        if mask >> self._lasers:
            return lp.ErrorCode.LASER_OUT_OF_RANGE
        if mask and not self._armed:
            if self._fault == "watchdog":
                return lp.ErrorCode.WATCHDOG_FAULT
            if self._fault == "max-on":
                return lp.ErrorCode.MAX_ON_FAULT
            return lp.ErrorCode.NOT_ARMED
        return None

    # --- horus dialect ---

    def _banner(self) -> bytes:
        return lp.encode_horus_reply(lp.HorusBanner(lp.HORUS_FIRMWARE, _HORUS_VERSION))

    def _receive_horus(self, data: bytes, now: float) -> None:
        for byte in data:
            if byte == 0x18:
                self._commands.append("\x18")
                self._last_heard = now
                self._set_mask(0, "reset", now)
                self._rx.clear()
                self._overflow = self._after_cr = False
                self._write(b"\r\n" + self._banner())
                # grbl empties its receive buffer as it resets: what came with the Ctrl-X (the
                # "\r\n" of the reset sequence) is lost.
                return
            if byte in (0x0A, 0x0D):
                if byte == 0x0A and self._after_cr:
                    self._after_cr = False  # "\r\n" ends one line, not two
                    continue
                self._after_cr = byte == 0x0D
                line, overflow = bytes(self._rx), self._overflow
                self._rx.clear()
                self._overflow = False
                self._horus_line(line, overflow, now)
                continue
            self._after_cr = False
            if len(self._rx) >= _HORUS_MAX_LINE:
                self._overflow = True
            else:
                self._rx.append(byte)

    def _horus_line(self, line: bytes, overflow: bool, now: float) -> None:
        self._last_heard = now  # a stock board has no watchdog; ours counts any line at all
        self._commands.append(line.decode("ascii", "replace"))
        command = lp.parse_horus_command(line)
        if overflow:
            reply: lp.HorusReply = lp.HorusError(text="Line overflow")
        elif not line.strip():
            reply = lp.HorusOk()  # grbl acknowledges an empty line, for syncing
        elif command is None:
            reply = lp.HorusError(text="Unsupported statement")
        elif command.laser >= self._lasers:
            reply = lp.HorusError(text="Invalid laser")
        else:
            bit = 1 << command.laser
            self._set_mask(self._mask | bit if command.on else self._mask & ~bit, "command", now)
            reply = lp.HorusOk()
        self._reply(lp.encode_horus_reply(reply))


def _check_range(what: str, value: object, bounds: tuple[int, int]) -> None:
    lo, hi = bounds
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{what} must be an integer in {lo}..{hi} ms, got {value!r}")


def _count(n: int) -> int:
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise ValueError(f"n must be a non-negative integer, got {n!r}")
    return n
