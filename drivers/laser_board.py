"""The laser board: the ``LaserBoard`` interface and its pyserial implementation.

``LaserBoard`` is the one interface the rest of the suite uses, in the manner of python-can's
``Bus``: a context manager whose ``close()`` is the shutdown and always leaves the lasers off.
``SerialLaserBoard`` speaks either dialect of docs/protocol.md over any pyserial port or URL.

Every read has a timeout. A command whose reply is missing, garbled or stale is sent again, up to
``retries`` times (commands are idempotent, so that is safe), before ``BoardTimeout``. While
armed, a daemon thread sends heartbeats so that the board's watchdog stays fed; all serial access
is under one lock, so the heartbeat thread and one caller may use the board together.
"""

from __future__ import annotations

import math
import random
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Self

import serial

from stripescan.drivers import laser_protocol as lp

try:
    import termios

    # pyserial lets termios.error through from reset_input_buffer() on a hung-up tty.
    _LINE_ERRORS: tuple[type[Exception], ...] = (serial.SerialException, OSError, termios.error)
except ImportError:  # not POSIX: there pyserial reports line failures as SerialException
    _LINE_ERRORS = (serial.SerialException, OSError)

DIALECTS = lp.DIALECTS
_MAX_BUFFERED = 4 * lp.MAX_LINE_BYTES  # bytes without a newline before they count as garbage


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


class SerialLaserBoard(LaserBoard):
    """A laser board on a serial line (a device path or any pyserial URL).

    ``timeout_s`` bounds each reply attempt: a reply must start within it, and an attempt ends
    once it has passed with no complete line (so at most about twice it when bytes trickle in).
    A command is sent at most ``1 + retries`` times. ``watchdog_ms`` and ``max_on_ms`` are sent to
    a stripescan board at ``open()``. A Horus board has neither setting: there ``watchdog_ms``
    only sets the heartbeat default, and the heartbeat enforces ``max_on_ms`` itself by switching
    off (``M70``) a laser on for longer. Heartbeats go every ``heartbeat_s`` (default a quarter of
    the watchdog period) while armed.

    Horus dialect: the board has no arming, no status and no watchdog command, so ``arm()`` and
    ``disarm()`` only start and stop the heartbeats (``disarm()`` also switches all off), and
    ``status()`` reports what the host last had acknowledged: the local armed flag, the mask of
    lasers whose ``M71`` got ``ok`` and that no ``M70`` has been sent for since, and None for
    the rest.
    """

    def __init__(
        self,
        port: str,
        *,
        dialect: str = "stripescan",
        lasers: Sequence[int] = (0, 1, 2),
        baudrate: int = 115200,
        timeout_s: float = 0.25,
        retries: int = 3,
        watchdog_ms: int = 500,
        max_on_ms: int = 2000,
        heartbeat_s: float | None = None,
    ) -> None:
        if not isinstance(port, str) or not port:
            raise ValueError(f"port must be a device path or pyserial URL, got {port!r}")
        if dialect not in DIALECTS:
            raise ValueError(f"unknown dialect {dialect!r}; choose one of {', '.join(DIALECTS)}")
        self.lasers = _check_lasers(lasers)
        if _not_int(baudrate) or baudrate <= 0:
            raise ValueError(f"baudrate must be a positive integer, got {baudrate!r}")
        if not _positive_finite(timeout_s):
            raise ValueError(f"timeout_s must be a positive number of seconds, got {timeout_s!r}")
        if _not_int(retries) or retries < 0:
            raise ValueError(f"retries must be a non-negative integer, got {retries!r}")
        _check_ms("watchdog_ms", watchdog_ms, lp.WATCHDOG_MS_RANGE)
        _check_ms("max_on_ms", max_on_ms, lp.MAX_ON_MS_RANGE)
        if heartbeat_s is None:
            heartbeat_s = watchdog_ms / 4000
        elif not _positive_finite(heartbeat_s) or heartbeat_s >= watchdog_ms / 1000:
            raise ValueError(
                f"heartbeat_s must be positive and shorter than the watchdog period "
                f"({watchdog_ms} ms), got {heartbeat_s!r}"
            )
        self.port = port
        self.dialect = dialect
        self.firmware: str | None = None  # what the board said it is, once open
        self._baudrate = baudrate
        self._timeout_s = float(timeout_s)
        self._retries = retries
        self._watchdog_ms = watchdog_ms
        self._max_on_ms = max_on_ms
        self._heartbeat_s = float(heartbeat_s)

        self._lock = threading.Lock()
        self._serial: serial.SerialBase | None = None
        self._rx = bytearray()
        # A random first id makes a previous session's late replies unlikely to pass as ours.
        self._next_id = random.randint(lp.MIN_COMMAND_ID, lp.MAX_COMMAND_ID)
        self._armed = False
        self._mask = 0
        self._on_since: dict[int, float] = {}  # horus: laser -> when its M71 was ok, monotonic s
        self._lost: str | None = None  # why the line is gone, once it is
        self._heartbeat_error: BoardError | None = None
        self._heartbeat_stop = threading.Event()
        self._heartbeat_thread: threading.Thread | None = None

    # --- the interface ---

    def open(self) -> None:
        """Connect and handshake; configure watchdog and max on-time; switch everything off.

        A no-op when already open.
        """
        if self._serial is not None:
            return
        try:
            self._serial = serial.serial_for_url(
                self.port,
                baudrate=self._baudrate,
                timeout=self._timeout_s,
                write_timeout=self._timeout_s,
            )
        except (serial.SerialException, OSError) as error:
            raise BoardDisconnected(f"{self.port}: cannot open: {error}") from error
        self._rx.clear()
        self.firmware = None
        self._lost = None
        self._heartbeat_error = None
        try:
            with self._lock:
                if self.dialect == "stripescan":
                    self._open_stripescan()
                else:
                    self._open_horus()
        except BaseException:
            self._close_port()
            raise

    def close(self) -> None:
        """All off and disarm (best effort), stop heartbeats, close the port; never raises.

        Idempotent. On a dead line nothing can be switched: the board's own watchdog is what
        switches its lasers off then.
        """
        if self._serial is None:
            return
        self._stop_heartbeat()
        with self._lock:
            if self._lost is None:
                try:
                    if self.dialect == "stripescan":
                        self._exchange("OFF")
                        self._exchange("DISARM")
                    else:
                        self._horus_all_off()
                except BoardError:
                    pass  # best effort, as documented: close() must not raise
            self._close_port()

    def arm(self) -> None:
        """Allow lasers on and start the heartbeat thread."""
        with self._call():
            if self.dialect == "stripescan":
                reply = self._exchange("ARM")
                self._armed, self._mask = reply.armed, reply.mask
                if not reply.armed:
                    raise BoardError(f"{self.port}: ARM: acknowledged, but the board is not armed")
            self._armed = True
        self._start_heartbeat()

    def disarm(self) -> None:
        """Switch everything off and forbid lasers on; heartbeats stop even if that fails."""
        try:
            with self._call():
                if self.dialect == "stripescan":
                    self._apply(self._exchange("DISARM"), "DISARM", 0)
                else:
                    self._horus_all_off()
                self._armed = False
        finally:
            # Heartbeats must not keep lasers alive that could not be switched off: without
            # them the board's watchdog does it.
            self._stop_heartbeat()

    def set_laser(self, laser: int) -> int:
        """Exactly ``laser`` on, the others off (-1: all off); the acknowledged mask."""
        if laser == -1 and not _not_int(laser):
            self.all_off()
            return 0
        if _not_int(laser) or laser not in self.lasers:
            raise ValueError(f"laser must be -1 or one of {self.lasers}, got {laser!r}")
        with self._call():
            if self.dialect == "stripescan":
                return self._apply(self._exchange("LASER", laser), f"LASER {laser}", 1 << laser)
            return self._horus_set_mask(1 << laser)

    def set_mask(self, mask: int) -> int:
        """The lasers of ``mask`` (bit i = laser i) on, the others off; the acknowledged mask."""
        allowed = sum(1 << laser for laser in self.lasers)
        if _not_int(mask) or mask < 0 or mask & ~allowed:
            raise ValueError(f"mask must only have bits of lasers {self.lasers}, got {mask!r}")
        with self._call():
            if self.dialect == "stripescan":
                return self._apply(self._exchange("MASK", mask), f"MASK {mask}", mask)
            return self._horus_set_mask(mask)

    def all_off(self) -> None:
        """Every laser off (a Horus board gets ``M70`` for each configured laser)."""
        with self._call():
            if self.dialect == "stripescan":
                self._apply(self._exchange("OFF"), "OFF", 0)
            else:
                self._horus_all_off()

    def status(self) -> BoardStatus:
        """The board's state (Horus: what the host last had acknowledged, see the class)."""
        with self._call():
            if self.dialect == "horus":
                return BoardStatus(self._armed, self._mask, None, None, None)
            reply = self._exchange("STATUS")
            self._armed, self._mask = reply.armed, reply.mask
            return BoardStatus(
                reply.armed, reply.mask, reply.watchdog_ms, reply.max_on_ms, reply.fault
            )

    def heartbeat(self) -> None:
        """Feed the watchdog: ``PING``; Horus: ``M71`` again for each laser on, but ``M70`` for
        one on for longer than ``max_on_ms``."""
        with self._call():
            self._heartbeat_locked()

    # --- calls, heartbeats, port ---

    @contextmanager
    def _call(self) -> Iterator[None]:
        """The lock, once the board is known usable; raises what a heartbeat ran into."""
        with self._lock:
            if self._serial is None:
                raise BoardError(f"{self.port}: the board is not open")
            if self._heartbeat_error is not None:
                error, self._heartbeat_error = self._heartbeat_error, None
                raise error
            if self._lost is not None:
                raise BoardDisconnected(self._lost)
            yield

    def _heartbeat_locked(self) -> None:
        if self.dialect == "stripescan":
            reply = self._exchange("PING")
            self._armed, self._mask = reply.armed, reply.mask
        else:
            now = time.monotonic()
            for laser in self.lasers:
                if self._mask >> laser & 1:
                    # A stock board has no maximum on-time: the heartbeat enforces it instead.
                    overdue = now - self._on_since[laser] > self._max_on_ms / 1000
                    self._horus_switch(laser, on=not overdue)

    def _start_heartbeat(self) -> None:
        if self._heartbeat_thread is not None and self._heartbeat_thread.is_alive():
            return  # (a thread that stopped on an error is replaced)
        self._heartbeat_stop = threading.Event()
        self._heartbeat_thread = threading.Thread(
            target=self._heartbeat_loop,
            args=(self._heartbeat_stop,),
            name=f"laser-heartbeat {self.port}",
            daemon=True,
        )
        self._heartbeat_thread.start()

    def _stop_heartbeat(self) -> None:
        """Stop and join the heartbeat thread; called without the lock held."""
        thread = self._heartbeat_thread
        if thread is None:
            return
        self._heartbeat_stop.set()
        thread.join()
        self._heartbeat_thread = None

    def _heartbeat_loop(self, stop: threading.Event) -> None:
        while not stop.wait(self._heartbeat_s):
            with self._lock:
                if stop.is_set() or self._serial is None:
                    return
                try:
                    self._heartbeat_locked()
                except BoardError as error:
                    error.add_note("(raised by the heartbeat thread, which then stopped)")
                    self._heartbeat_error = error
                    return

    def _close_port(self) -> None:
        port, self._serial = self._serial, None
        self._armed = False
        self._mask = 0
        self._on_since.clear()
        self._heartbeat_error = None
        try:
            port.close()
        except _LINE_ERRORS:
            pass  # the line is already gone; there is nothing left to release

    @contextmanager
    def _line(self, what: str) -> Iterator[None]:
        """Turn pyserial's failures during ``what`` into BoardTimeout / BoardDisconnected."""
        try:
            yield
        except serial.SerialTimeoutException as error:
            raise BoardTimeout(f"{self.port}: {what}: write timed out") from error
        except _LINE_ERRORS as error:
            self._lost = f"{self.port}: the line was lost during {what}: {error}"
            raise BoardDisconnected(self._lost) from error

    def _write(self, data: bytes, what: str) -> None:
        with self._line(what):
            self._serial.write(data)

    def _flush_input(self, what: str) -> None:
        with self._line(what):
            self._serial.reset_input_buffer()
        self._rx.clear()

    def _read_line(self, deadline: float, what: str) -> bytes:
        """One line with its "\\n"; or, once ``deadline`` (monotonic s) has passed, the bytes
        of an incomplete one (b"" for silence)."""
        while True:
            newline = self._rx.find(b"\n")
            if newline >= 0:
                line = bytes(self._rx[: newline + 1])
                del self._rx[: newline + 1]
                return line
            if len(self._rx) > _MAX_BUFFERED or time.monotonic() >= deadline:
                partial = bytes(self._rx)
                self._rx.clear()
                return partial
            with self._line(what):
                self._rx += self._serial.read(max(1, self._serial.in_waiting))

    # --- stripescan dialect ---

    def _open_stripescan(self) -> None:
        self._flush_input("HELLO")
        self._write(b"\n", "HELLO")  # ends any partial line a previous host left in the board
        try:
            hello = self._exchange("HELLO")
        except BoardTimeout as error:
            if not error.received:
                raise
            raise BoardHandshakeError(
                f"{self.port}: HELLO: the board does not speak the stripescan protocol; "
                f"received {list(error.received)!r}"
            ) from error
        if hello.version != lp.PROTOCOL_VERSION:
            raise BoardHandshakeError(
                f"{self.port}: HELLO: board {hello.name!r} speaks protocol version "
                f"{hello.version}, this driver {lp.PROTOCOL_VERSION}"
            )
        if max(self.lasers) >= hello.lasers:
            raise BoardHandshakeError(
                f"{self.port}: HELLO: board {hello.name!r} has {hello.lasers} lasers, "
                f"fewer than lasers {self.lasers} need"
            )
        self.firmware = f"{hello.name} (protocol {hello.version}, {hello.lasers} lasers)"
        self._apply(self._exchange("DISARM"), "DISARM", 0)  # off first, configure after
        for verb, value in (("WDG", self._watchdog_ms), ("MAXON", self._max_on_ms)):
            if self._exchange(verb, value).value != value:
                raise BoardError(f"{self.port}: {verb} {value}: the board kept another value")

    def _apply(self, reply: lp.StateReply, what: str, expected_mask: int) -> int:
        self._armed, self._mask = reply.armed, reply.mask
        if reply.mask != expected_mask:
            raise BoardError(
                f"{self.port}: {what}: acknowledged, but the board reports mask {reply.mask}, "
                f"not {expected_mask}"
            )
        return reply.mask

    def _take_id(self) -> int:
        command_id = self._next_id
        self._next_id = command_id % lp.MAX_COMMAND_ID + 1
        return command_id

    def _exchange(self, verb: str, arg: int | None = None) -> lp.Reply:
        """Send ``verb`` until a valid reply answers it; BoardRefused / BoardTimeout else."""
        what = verb if arg is None else f"{verb} {arg}"
        ids: set[int] = set()
        received: list[bytes] = []
        for _ in range(1 + self._retries):
            # A fresh id per attempt; a reply to any attempt answers the (idempotent) command.
            ids.add(command_id := self._take_id())
            self._write(lp.encode_command(lp.Command(command_id, verb, arg)), what)
            reply = self._await_reply(verb, ids, what, received)
            if reply is not None:
                return reply
        raise BoardTimeout(
            f"{self.port}: {what}: no valid reply after {1 + self._retries} attempts "
            f"of {self._timeout_s:g} s; received {received!r}",
            received,
        )

    def _await_reply(
        self, verb: str, ids: set[int], what: str, received: list[bytes]
    ) -> lp.Reply | None:
        """The reply to one attempt, or None to send again."""
        deadline = time.monotonic() + self._timeout_s
        while True:
            line = self._read_line(deadline, what)
            if not line.endswith(b"\n"):
                if line:
                    received.append(line)
                return None
            reply = lp.parse_reply(line)
            if isinstance(reply, lp.Unparsable):
                received.append(line)
                return None
            if isinstance(reply, lp.ErrorReply) and (
                reply.id == lp.UNATTRIBUTED_ID
                or (reply.id in ids and reply.code == lp.ErrorCode.CHECKSUM)
            ):
                received.append(line)  # the board got a garbled line, likely ours
                return None
            if reply.id not in ids or not _answers(reply, verb):
                received.append(line)  # stale: the reply to an earlier command
                continue
            if isinstance(reply, lp.ErrorReply):
                raise BoardRefused(
                    f"{self.port}: {what}: refused, error {reply.code} {reply.reason}",
                    code=reply.code,
                    reason=reply.reason,
                )
            return reply

    # --- horus dialect ---

    def _open_horus(self) -> None:
        seen: list[bytes] = []
        for _ in range(1 + self._retries):
            self._flush_input("reset")
            self._write(lp.HORUS_RESET, "reset (Ctrl-X)")
            deadline = time.monotonic() + self._timeout_s
            while (line := self._read_line(deadline, "reset")).endswith(b"\n"):
                if not line.strip():
                    continue  # grbl prints a blank line before its banner
                banner = lp.parse_horus_reply(line)
                if isinstance(banner, lp.HorusBanner):
                    if (
                        banner.firmware != lp.HORUS_FIRMWARE
                        or banner.version not in lp.HORUS_VERSIONS
                    ):
                        raise BoardHandshakeError(
                            f"{self.port}: reset: banner {line!r} is not a Horus firmware "
                            f"this driver knows (versions {', '.join(lp.HORUS_VERSIONS)})"
                        )
                    self.firmware = f"{banner.firmware} {banner.version}"
                    self._horus_all_off()
                    return
                seen.append(line)
            if line:
                seen.append(line)
        if seen:
            raise BoardHandshakeError(f"{self.port}: reset: no Horus banner; received {seen!r}")
        raise BoardTimeout(
            f"{self.port}: reset (Ctrl-X): no banner after {1 + self._retries} attempts "
            f"of {self._timeout_s:g} s"
        )

    def _horus_all_off(self) -> None:
        for laser in self.lasers:
            self._horus_switch(laser, on=False)

    def _horus_set_mask(self, mask: int) -> int:
        # Off before on, so that no more lasers than asked for are ever on together.
        for laser in self.lasers:
            if not mask >> laser & 1:
                self._horus_switch(laser, on=False)
        for laser in self.lasers:
            if mask >> laser & 1:
                self._horus_switch(laser, on=True)
        return self._mask

    def _horus_switch(self, laser: int, *, on: bool) -> None:
        """``M71Tn`` / ``M70Tn`` until ``ok``; a laser joins the mask once its M71 is ok."""
        command = lp.encode_horus_command(lp.HorusLaserCommand(laser, on))
        what = command.decode("ascii").strip()
        received: list[bytes] = []
        bit = 1 << laser
        if not on:
            # Off from the first attempt on, acknowledged or not: heartbeats re-send M71 for
            # the lasers in the mask and must never switch back on one being switched off.
            self._mask &= ~bit
            self._on_since.pop(laser, None)
        for _ in range(1 + self._retries):
            # No ids in this dialect: drop whatever is pending so only this reply can be read.
            self._flush_input(what)
            self._write(command, what)
            reply = self._horus_reply(what, received)
            if isinstance(reply, lp.HorusOk):
                if on and not self._mask & bit:
                    self._on_since[laser] = time.monotonic()
                    self._mask |= bit
                return
            if isinstance(reply, lp.HorusError):
                answer = lp.encode_horus_reply(reply).decode().strip()
                raise BoardRefused(
                    f"{self.port}: {what}: refused: {answer}",
                    code=reply.code,
                    reason=reply.text or "error",
                )
            if isinstance(reply, lp.HorusBanner):
                self._mask = 0  # the board reset itself: all its lasers are off
                self._on_since.clear()
                received.append(lp.encode_horus_reply(reply))
        raise BoardTimeout(
            f"{self.port}: {what}: no ok after {1 + self._retries} attempts "
            f"of {self._timeout_s:g} s; received {received!r}",
            received,
        )

    def _horus_reply(self, what: str, received: list[bytes]) -> lp.HorusReply | None:
        """The next non-blank line as a reply; None, noting the bad bytes, to send again."""
        deadline = time.monotonic() + self._timeout_s
        while True:
            line = self._read_line(deadline, what)
            if not line.endswith(b"\n"):
                if line:
                    received.append(line)
                return None
            if line.strip():
                reply = lp.parse_horus_reply(line)
                if isinstance(reply, lp.Unparsable):
                    received.append(line)
                    return None
                return reply


def _answers(reply: lp.Reply, verb: str) -> bool:
    """Whether ``reply`` is the kind of reply ``verb`` gets (any command may get an error)."""
    if isinstance(reply, lp.ErrorReply):
        return True
    if verb == "HELLO":
        return isinstance(reply, lp.HelloReply)
    if verb == "STATUS":
        return isinstance(reply, lp.StatusReply)
    if verb in lp.VALUE_VERBS:
        return isinstance(reply, lp.ValueReply) and reply.verb == verb
    return isinstance(reply, lp.StateReply) and reply.verb == verb


def _not_int(value: object) -> bool:
    return isinstance(value, bool) or not isinstance(value, int)


def _positive_finite(value: object) -> bool:
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and value > 0
    )


def _check_ms(what: str, value: object, bounds: tuple[int, int]) -> None:
    lo, hi = bounds
    if _not_int(value) or not lo <= value <= hi:
        raise ValueError(f"{what} must be an integer in {lo}..{hi} ms, got {value!r}")


def _check_lasers(lasers: Sequence[int]) -> tuple[int, ...]:
    values = tuple(lasers)
    if not values:
        raise ValueError("lasers must name at least one laser")
    for laser in values:
        if _not_int(laser) or not 0 <= laser < lp.MAX_LASERS:
            raise ValueError(f"laser ids must be integers in 0..{lp.MAX_LASERS - 1}, got {laser!r}")
    if len(set(values)) != len(values):
        raise ValueError(f"laser ids must be distinct, got {values}")
    return values
