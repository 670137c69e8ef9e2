"""Poses as a live robot streams them: JSON lines over TCP, on the robot's own clock.

:class:`PoseStream` connects to a robot that sends its flange pose unprompted (see
:mod:`~stripescan.drivers.robots.robot_lines`), keeps the recent poses, and gives the pose at a
frame time by interpolating between the two streamed poses around it, waiting for the stream
to pass that time when it has not yet. The offset between the robot's clock and the frame
clock (CLOCK_MONOTONIC, that of V4L2 timestamps) is measured when the stream opens, as NTP
does: of ``clock_samples`` request–reply exchanges, the one with the shortest round trip gives
the offset, robot time minus the midpoint of the exchange, within half that round trip.
"""

from __future__ import annotations

import socket
import threading
import time
from typing import Any

from stripescan.drivers.pose_sources import ClockOffset, Pose, PoseOutOfRange, PoseSource, PoseTrack
from stripescan.drivers.robots.robot_lines import (
    RobotError,
    decode,
    encode,
    parse_address,
    read_pose,
)
from stripescan.drivers.session.session_format import SessionFormatError
from stripescan.utils.validation import is_int


class PoseStream(PoseSource):
    """The flange poses a robot at ``address`` (``host:port``) streams.

    ``wait_s`` (s) is how long :meth:`pose_at` waits for the stream to reach a frame time;
    ``history_s`` (s) how far back poses are kept; ``clock_samples`` the exchanges the clock
    offset is measured from; ``timeout_s`` (s) bounds connecting and every request.
    Thread-safe: a reader thread fills the track while callers ask for poses.
    """

    def __init__(
        self,
        address: str,
        *,
        wait_s: float = 1.0,
        history_s: float = 120.0,
        clock_samples: int = 16,
        timeout_s: float = 5.0,
    ) -> None:
        self.host, self.port = parse_address(address)
        self.address = f"{self.host}:{self.port}"
        if not (wait_s >= 0 and history_s > 0 and timeout_s > 0 and clock_samples >= 1):
            raise ValueError(
                f"robot {self.address}: wait_s >= 0, history_s > 0, timeout_s > 0 (s) and "
                "clock_samples >= 1"
            )
        self.wait_s = wait_s
        self.history_ns = round(history_s * 1e9)
        self.clock_samples = clock_samples
        self.timeout_s = timeout_s
        self.track = PoseTrack(f"robot {self.address}")
        self._changed = threading.Condition()
        self._replies: dict[int, dict[str, Any]] = {}
        self._next_id = 0
        self._error: BaseException | None = None
        self._socket: socket.socket | None = None
        self._reader: threading.Thread | None = None
        self._send_lock = threading.Lock()
        self._clock: ClockOffset | None = None

    def open(self) -> None:
        """Connect, start following the stream and measure the clock offset."""
        if self._socket is not None:
            return
        try:
            self._socket = socket.create_connection((self.host, self.port), self.timeout_s)
        except OSError as error:
            raise RobotError(f"robot {self.address}: cannot connect ({error})") from error
        self._socket.settimeout(None)
        self._socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._error = None
        self._reader = threading.Thread(
            target=self._follow, name=f"poses {self.address}", daemon=True
        )
        self._reader.start()
        try:
            self._clock = self.measure_clock(self.clock_samples)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        if self._socket is None:
            return
        try:
            self._socket.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass  # the robot hung up first
        self._socket.close()
        self._socket = None
        if self._reader is not None:
            self._reader.join(timeout=self.timeout_s)
            self._reader = None

    def clock(self) -> ClockOffset | None:
        return self._clock

    def remeasure(self) -> ClockOffset | None:
        """Measure the offset again and follow the stream by it from now on."""
        self._clock = self.measure_clock(self.clock_samples)
        return self._clock

    def measure_clock(self, samples: int) -> ClockOffset:
        """The robot's clock minus CLOCK_MONOTONIC (ns), from the exchange with the shortest
        round trip of ``samples``."""
        best: tuple[int, int] | None = None  # (round trip, offset) ns
        for _ in range(samples):
            sent = time.monotonic_ns()
            reply = self.request("clock")
            received = time.monotonic_ns()
            robot_ns = reply.get("t_ns")
            if not is_int(robot_ns):
                raise RobotError(
                    f"robot {self.address}: clock reply: t_ns: expected an integer (ns), "
                    f"found {robot_ns!r}"
                )
            exchange = (received - sent, robot_ns - (sent + received) // 2)
            best = exchange if best is None or exchange[0] < best[0] else best
        assert best is not None
        return ClockOffset(best[1], "measured", round_trip_ns=best[0], samples=samples)

    def request(self, op: str, **fields: Any) -> dict[str, Any]:
        """Send request ``op`` and return its reply; RobotError when the robot refuses it, the
        line fails, or no reply comes within ``timeout_s``."""
        if self._socket is None:
            raise RobotError(f"robot {self.address}: not connected")
        with self._changed:
            self._next_id += 1
            request_id = self._next_id
        with self._send_lock:
            try:
                self._socket.sendall(encode({"id": request_id, "op": op, **fields}))
            except OSError as error:
                raise RobotError(f"robot {self.address}: cannot send {op!r} ({error})") from error
        with self._changed:
            arrived = self._changed.wait_for(
                lambda: request_id in self._replies or self._error is not None, self.timeout_s
            )
            if request_id in self._replies:
                reply = self._replies.pop(request_id)
            else:
                raise self._failure(f"no reply to {op!r}" if not arrived else None)
        if "error" in reply:
            raise RobotError(f"robot {self.address}: {op!r} refused: {reply['error']}")
        return reply

    def pose_at(self, t_ns: int) -> Pose:
        """The flange pose at frame time ``t_ns`` (CLOCK_MONOTONIC ns), waiting up to
        ``wait_s`` for the stream to pass it; PoseOutOfRange when it does not, or when the
        time is older than the poses kept."""
        if self._clock is None:
            raise RobotError(f"robot {self.address}: the pose stream is not open")
        robot_ns = t_ns + self._clock.offset_ns
        with self._changed:
            self._changed.wait_for(
                lambda: (
                    self._error is not None
                    or (len(self.track) > 0 and self.track.times_ns[-1] >= robot_ns)
                ),
                self.wait_s,
            )
            if self._error is not None and not self.track.covers(robot_ns):
                raise self._failure(None)
            try:
                return self.track.pose_at(robot_ns)
            except PoseOutOfRange as error:
                raise PoseOutOfRange(
                    f"{error} on the robot's clock (frame time {t_ns} ns; waited {self.wait_s:g} s)"
                ) from None

    def _failure(self, what: str | None) -> RobotError:
        if what is not None:
            return RobotError(f"robot {self.address}: {what} within {self.timeout_s:g} s")
        return RobotError(f"robot {self.address}: the pose stream failed: {self._error}")

    def _follow(self) -> None:
        """The reader thread: every line into the track or the replies, until the line ends."""
        assert self._socket is not None
        stream = self._socket.makefile("rb")
        number = 0
        try:
            for line in stream:
                number += 1
                where = f"robot {self.address} line {number}"
                if not line.endswith(b"\n"):
                    raise RobotError(f"{where}: the line ended in the middle of a message")
                message = decode(line, where)
                with self._changed:
                    if "id" in message:
                        self._replies[message["id"]] = message
                    else:
                        t_ns, pose = read_pose(message, where)
                        self.track.append(t_ns, pose, where)
                        self.track.drop_before(t_ns - self.history_ns)
                    self._changed.notify_all()
            raise RobotError("the robot closed the connection")
        except (OSError, ValueError, SessionFormatError, RobotError) as error:
            with self._changed:
                self._error = error
                self._changed.notify_all()
        finally:
            stream.close()
