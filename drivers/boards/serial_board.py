"""A laser board on a serial line: what every dialect shares, whatever its lines look like.

:class:`SerialLaserBoard` opens any pyserial port or URL (``serial_for_url``), holds one lock over
all serial access (so the heartbeat thread and one caller may use the board together), reads
lines with a deadline on every read, runs the heartbeat thread while armed, and closes with
every laser off. A dialect subclass (one per dialect, see ``board_dialects``) speaks its lines:
the handshake, the switching commands and their retries, status and the heartbeat.

Every read has a timeout. A command whose reply is missing, garbled or stale is sent again, up to
``retries`` times (commands are idempotent, so that is safe), before ``BoardTimeout``.
"""

from __future__ import annotations

import threading
import time
from abc import abstractmethod
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import serial

from stripescan.drivers.boards.board_lines import MAX_LINE_BYTES
from stripescan.drivers.boards.laser_board import (
    MAX_LASERS,
    MAX_ON_MS_RANGE,
    WATCHDOG_MS_RANGE,
    BoardDisconnected,
    BoardError,
    BoardStatus,
    BoardTimeout,
    LaserBoard,
)
from stripescan.utils.validation import FieldError, check_int_range, is_int, is_positive_finite

try:
    import termios

    # pyserial lets termios.error through from reset_input_buffer() on a hung-up tty.
    _LINE_ERRORS: tuple[type[Exception], ...] = (serial.SerialException, OSError, termios.error)
except ImportError:  # not POSIX: there pyserial reports line failures as SerialException
    _LINE_ERRORS = (serial.SerialException, OSError)

_MAX_BUFFERED = 4 * MAX_LINE_BYTES  # bytes without a newline before they count as garbage


class SerialLaserBoard(LaserBoard):
    """A laser board on a serial line (a device path or any pyserial URL); see the module.

    ``timeout_s`` bounds each reply attempt: a reply must start within it, and an attempt ends
    once it has passed with no complete line (so at most about twice it when bytes trickle in).
    A command is sent at most ``1 + retries`` times. ``watchdog_ms`` is the board's watchdog
    period and ``max_on_ms`` the longest a laser may stay on (where the dialect has them as
    board settings, they are sent at ``open()``). Heartbeats go every ``heartbeat_s`` (default a
    quarter of the watchdog period) while armed.

    A subclass implements the ``_``-prefixed protocol methods below, each called with the lock
    held and the board open, and keeps ``_armed`` and ``_mask`` (bit i = laser i on) at what
    the board last acknowledged.
    """

    def __init__(
        self,
        port: str,
        *,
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
        self.lasers = _check_lasers(lasers)
        if not is_int(baudrate) or baudrate <= 0:
            raise FieldError("baudrate", "a positive integer", baudrate)
        if not is_positive_finite(timeout_s):
            raise FieldError("timeout_s", "a positive number of seconds", timeout_s)
        if not is_int(retries) or retries < 0:
            raise FieldError("retries", "a non-negative integer", retries)
        check_int_range("watchdog_ms", watchdog_ms, *WATCHDOG_MS_RANGE, unit="ms")
        check_int_range("max_on_ms", max_on_ms, *MAX_ON_MS_RANGE, unit="ms")
        if heartbeat_s is None:
            heartbeat_s = watchdog_ms / 4000
        elif not is_positive_finite(heartbeat_s) or heartbeat_s >= watchdog_ms / 1000:
            raise FieldError(
                "heartbeat_s",
                f"a positive number of seconds shorter than the watchdog period ({watchdog_ms} ms)",
                heartbeat_s,
            )
        self.port = port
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
        self._armed = False
        self._mask = 0
        self._lost: str | None = None  # why the line is gone, once it is
        self._heartbeat_error: BoardError | None = None
        self._heartbeat_stop = threading.Event()
        self._heartbeat_thread: threading.Thread | None = None

    # --- the dialect's part ---

    @abstractmethod
    def _handshake(self) -> None:
        """Check the board speaks the dialect (set ``firmware``), configure it, all off."""

    @abstractmethod
    def _shutdown(self) -> None:
        """Everything off and disarmed, as ``close()`` leaves the board."""

    @abstractmethod
    def _arm(self) -> None:
        """Allow lasers on."""

    @abstractmethod
    def _disarm(self) -> None:
        """Everything off, lasers forbidden."""

    @abstractmethod
    def _set_laser(self, laser: int) -> int:
        """Exactly ``laser`` on; the acknowledged mask."""

    @abstractmethod
    def _set_mask(self, mask: int) -> int:
        """The lasers of ``mask`` on, the others off; the acknowledged mask."""

    @abstractmethod
    def _all_off(self) -> None:
        """Every laser off."""

    @abstractmethod
    def _status(self) -> BoardStatus:
        """The board's state."""

    @abstractmethod
    def _heartbeat(self) -> None:
        """Feed the board's watchdog."""

    def _on_close(self) -> None:
        """Forget what the dialect knew of the open board (called as the port closes)."""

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
                self._handshake()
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
            self.off_acknowledged = False
            if self._lost is None:
                try:
                    self._shutdown()
                    self.off_acknowledged = True
                except BoardError:
                    pass  # best effort, as documented: close() must not raise
            self._close_port()

    def arm(self) -> None:
        """Allow lasers on and start the heartbeat thread."""
        with self._call():
            self._arm()
            self._armed = True
        self._start_heartbeat()

    def disarm(self) -> None:
        """Switch everything off and forbid lasers on; heartbeats stop even if that fails."""
        try:
            with self._call():
                self._disarm()
                self._armed = False
        finally:
            # Heartbeats must not keep lasers alive that could not be switched off: without
            # them the board's watchdog does it.
            self._stop_heartbeat()

    def set_laser(self, laser: int) -> int:
        """Exactly ``laser`` on, the others off (-1: all off); the acknowledged mask."""
        if laser == -1 and is_int(laser):
            self.all_off()
            return 0
        if not is_int(laser) or laser not in self.lasers:
            raise ValueError(f"laser must be -1 or one of {self.lasers}, got {laser!r}")
        with self._call():
            return self._set_laser(laser)

    def set_mask(self, mask: int) -> int:
        """The lasers of ``mask`` (bit i = laser i) on, the others off; the acknowledged mask."""
        allowed = sum(1 << laser for laser in self.lasers)
        if not is_int(mask) or mask < 0 or mask & ~allowed:
            raise ValueError(f"mask must only have bits of lasers {self.lasers}, got {mask!r}")
        with self._call():
            return self._set_mask(mask)

    def all_off(self) -> None:
        """Every laser off."""
        with self._call():
            self._all_off()

    def status(self) -> BoardStatus:
        """The board's state."""
        with self._call():
            return self._status()

    def heartbeat(self) -> None:
        """Feed the board's watchdog."""
        with self._call():
            self._heartbeat()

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
                    self._heartbeat()
                except BoardError as error:
                    error.add_note("(raised by the heartbeat thread, which then stopped)")
                    self._heartbeat_error = error
                    return

    def _close_port(self) -> None:
        port, self._serial = self._serial, None
        self._armed = False
        self._mask = 0
        self._on_close()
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

    def _next_line(self, deadline: float, what: str, received: list[bytes]) -> bytes | None:
        """The next whole line (with its "\\n") before ``deadline`` (monotonic s); None once it
        has passed, the bytes of a line it cut short noted in ``received``."""
        line = self._read_line(deadline, what)
        if line.endswith(b"\n"):
            return line
        if line:
            received.append(line)
        return None

    def _no_reply(self, what: str, lacking: str, received: list[bytes]) -> BoardTimeout:
        """The error of command ``what``, which got ``lacking`` ("no valid reply") in all its
        attempts; ``received`` are the bad lines that came instead."""
        return BoardTimeout(
            f"{self.port}: {what}: {lacking} after {1 + self._retries} attempts "
            f"of {self._timeout_s:g} s; received {received!r}",
            received,
        )


def _check_lasers(lasers: Sequence[int]) -> tuple[int, ...]:
    values = tuple(lasers)
    if not values:
        raise ValueError("lasers must name at least one laser")
    for laser in values:
        if not is_int(laser) or not 0 <= laser < MAX_LASERS:
            raise ValueError(f"laser ids must be integers in 0..{MAX_LASERS - 1}, got {laser!r}")
    if len(set(values)) != len(values):
        raise ValueError(f"laser ids must be distinct, got {values}")
    return values
