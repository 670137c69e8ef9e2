"""A simulated robot controller on a real TCP socket, speaking the JSON-lines protocol.

``RobotEmulator(...).start()`` listens on ``host:port`` (port 0: any free one) and returns the
address. To every client it streams the flange pose at ``rate_hz``, stamped on the robot's own
clock (CLOCK_MONOTONIC plus ``clock_offset_ns``: a controller whose clock is its own, as a
real one's is), and it answers the protocol's requests. A ``move_to`` starts a motion from
wherever the flange is, position along a straight line and rotation by SLERP, at
``speed_mm_s`` and ``speed_deg_s`` (the slower one sets the duration), with a smooth start and
stop. Every accepted target is kept in :meth:`moves`, and ``on_move(index, target)``, when
given, is called as each is accepted, before the flange starts to move (a test moves an
object in the simulated cell there, while the robot is away).
"""

from __future__ import annotations

import socket
import socketserver
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import TracebackType

from stripescan.drivers.pose_sources import Pose, between
from stripescan.drivers.robots.robot import pose_distance
from stripescan.drivers.robots.robot_lines import decode, encode, pose_fields, read_pose
from stripescan.drivers.session.session_format import SessionFormatError, pose_problem

# A controller's wall clock, set by hand, a few seconds off the host's: the offset the host
# must measure rather than assume.
DEFAULT_CLOCK_OFFSET_NS = time.time_ns() - time.monotonic_ns() + 2_345_678_901


@dataclass(frozen=True)
class _Motion:
    """A move from ``start`` to ``end`` beginning at ``t0_ns`` (monotonic) over ``duration_ns``."""

    t0_ns: int
    duration_ns: int
    start: Pose
    end: Pose

    def pose(self, t_ns: int) -> Pose:
        if self.duration_ns <= 0 or t_ns >= self.t0_ns + self.duration_ns:
            return self.end
        u = max(0.0, (t_ns - self.t0_ns) / self.duration_ns)
        # Smoothstep: zero speed at both ends.
        return between(self.start, self.end, u * u * (3.0 - 2.0 * u))


class RobotEmulator:
    """The simulated controller (see the module docstring). Use as a context manager, or
    ``start()`` and ``stop()``."""

    def __init__(
        self,
        start_pose: Sequence[float],
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        rate_hz: float = 125.0,
        speed_mm_s: float = 250.0,
        speed_deg_s: float = 60.0,
        clock_offset_ns: int = DEFAULT_CLOCK_OFFSET_NS,
        on_move: Callable[[int, Pose], None] | None = None,
    ) -> None:
        problem = pose_problem(tuple(start_pose))
        if problem is not None:
            raise ValueError(f"robot emulator: start_pose: expected {problem[0]}, got {problem[1]}")
        if not (rate_hz > 0 and speed_mm_s > 0 and speed_deg_s > 0):
            raise ValueError("robot emulator: rate_hz, speed_mm_s and speed_deg_s must be > 0")
        self.host, self.port = host, port
        self.period_s = 1.0 / rate_hz
        self.speed_mm_s, self.speed_deg_s = speed_mm_s, speed_deg_s
        self.clock_offset_ns = int(clock_offset_ns)
        self.on_move = on_move
        pose = tuple(float(v) for v in start_pose)
        self._motion = _Motion(time.monotonic_ns(), 0, pose, pose)  # type: ignore[arg-type]
        self._lock = threading.Lock()
        self._moves: list[Pose] = []
        self._server: socketserver.ThreadingTCPServer | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()

    @property
    def address(self) -> str:
        """``host:port`` the emulator listens on (after ``start()``)."""
        if self._server is None:
            raise RuntimeError("robot emulator: not started")
        host, port = self._server.server_address[:2]
        return f"{host}:{port}"

    def robot_time_ns(self, monotonic_ns: int | None = None) -> int:
        """The robot's clock at ``monotonic_ns`` (default: now)."""
        now = time.monotonic_ns() if monotonic_ns is None else monotonic_ns
        return now + self.clock_offset_ns

    def pose_now(self, monotonic_ns: int | None = None) -> Pose:
        """Where the flange is at ``monotonic_ns`` (default: now)."""
        with self._lock:
            motion = self._motion
        return motion.pose(time.monotonic_ns() if monotonic_ns is None else monotonic_ns)

    def moves(self) -> list[Pose]:
        """Every target a ``move_to`` was accepted for, in order."""
        with self._lock:
            return list(self._moves)

    def move_to(self, pose: Sequence[float]) -> None:
        """Start a motion to ``pose`` from where the flange is now."""
        target = tuple(float(v) for v in pose)
        if self.on_move is not None:
            self.on_move(len(self._moves), target)  # type: ignore[arg-type]
        now = time.monotonic_ns()
        start = self.pose_now(now)
        distance_mm, angle_deg = pose_distance(start, target)
        seconds = max(distance_mm / self.speed_mm_s, angle_deg / self.speed_deg_s)
        # Smoothstep peaks at 1.5 times the mean speed: stretch the move to keep the peak.
        with self._lock:
            self._motion = _Motion(now, round(1.5 * seconds * 1e9), start, target)  # type: ignore[arg-type]
            self._moves.append(target)  # type: ignore[arg-type]

    def start(self) -> str:
        emulator = self

        class Handler(socketserver.BaseRequestHandler):
            def handle(self) -> None:
                emulator._serve(self.request)

        socketserver.ThreadingTCPServer.allow_reuse_address = True
        self._server = socketserver.ThreadingTCPServer((self.host, self.port), Handler)
        self._server.daemon_threads = True
        self._thread = threading.Thread(
            target=self._server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
        )
        self._thread.start()
        return self.address

    def stop(self) -> None:
        self._stopping.set()
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def __enter__(self) -> RobotEmulator:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.stop()

    def _serve(self, connection: socket.socket) -> None:
        """One client: poses out at the rate, requests answered as they come."""
        connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        send_lock = threading.Lock()
        gone = threading.Event()

        def send(message: dict) -> None:
            with send_lock:
                connection.sendall(encode(message))

        def answer() -> None:
            try:
                for number, line in enumerate(connection.makefile("rb"), start=1):
                    send(self._reply(decode(line, f"client line {number}")))
            except (OSError, SessionFormatError):
                pass  # a client that hangs up or talks nonsense is dropped
            finally:
                gone.set()

        threading.Thread(target=answer, daemon=True).start()
        next_tick = time.monotonic()
        try:
            while not gone.is_set() and not self._stopping.is_set():
                now = time.monotonic_ns()
                send({"t_ns": self.robot_time_ns(now), **pose_fields(self.pose_now(now))})
                next_tick += self.period_s
                time.sleep(max(0.0, next_tick - time.monotonic()))
        except OSError:
            pass
        finally:
            connection.close()

    def _reply(self, request: dict) -> dict:
        reply: dict = {"id": request.get("id")}
        op = request.get("op")
        now = time.monotonic_ns()
        if op == "clock":
            reply["t_ns"] = self.robot_time_ns(now)
        elif op == "pose":
            reply.update({"t_ns": self.robot_time_ns(now), **pose_fields(self.pose_now(now))})
        elif op == "move_to":
            try:
                _, target = read_pose({**request, "t_ns": 0}, "move_to")
            except SessionFormatError as error:
                reply["error"] = str(error)
            else:
                self.move_to(target)
                reply["ok"] = True
        else:
            reply["error"] = f"unknown op {op!r}; expected clock, pose or move_to"
        return reply
