"""The live robot over TCP: the pose stream, the clock offset measured between the robot's clock
and the frame clock, move_to and waiting until settled, all against the robot emulator (or, for
a robot that talks nonsense, a bare socket server) on real sockets."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import pytest

from stripescan.cli import main
from stripescan.drivers.emulator.robot_emulator import RobotEmulator
from stripescan.drivers.pose_sources import PoseOutOfRange
from stripescan.drivers.robots.pose_stream import PoseStream
from stripescan.drivers.robots.robot import TcpRobot, pose_distance
from stripescan.drivers.robots.robot_lines import RobotError, parse_address
from stripescan.drivers.session import SessionFormatError
from tests.conftest import ROOT

DOWN = (1.0, 0.0, 0.0, 0.0)  # the flange looking down: 180 deg about x
START = (500.0, 250.0, 1000.0, 1.0, 0.0, 0.0, 0.0)
OFFSET_NS = -3_210_987_654_321  # the robot's clock this far behind the frame clock


@pytest.fixture
def robot() -> Iterator[RobotEmulator]:
    with RobotEmulator(START, clock_offset_ns=OFFSET_NS, speed_mm_s=400.0) as emulator:
        yield emulator


def test_the_clock_offset_is_measured_within_half_the_best_round_trip(robot):
    with PoseStream(robot.address, clock_samples=32) as stream:
        clock = stream.clock()
        assert clock.method == "measured" and clock.samples == 32
        assert abs(clock.offset_ns - OFFSET_NS) <= clock.round_trip_ns // 2
        assert clock.record() == {
            "offset_ns": clock.offset_ns,
            "method": "measured",
            "round_trip_ns": clock.round_trip_ns,
            "samples": 32,
        }


def test_poses_at_frame_times_follow_the_robot_while_it_moves(robot):
    with PoseStream(robot.address) as stream:
        robot.move_to((700.0, 250.0, 1000.0, *DOWN))
        errors = []
        for _ in range(20):
            t_ns = time.monotonic_ns()
            # A frame time just taken is ahead of the stream: pose_at waits for the robot.
            streamed = stream.pose_at(t_ns)
            errors.append(pose_distance(streamed, robot.pose_now(t_ns))[0])
            time.sleep(0.02)
        moved = stream.pose_at(time.monotonic_ns())[0] - START[0]
    # 400 mm/s peak between poses 8 ms apart: the chord misses the smoothstep curve by µm;
    # the clock offset's error (half a round trip, ~50 µs) moves it by tens of µm.
    assert max(errors) < 0.1
    assert moved > 50.0


def test_times_the_stream_never_reaches_or_has_forgotten_are_refused(robot):
    with PoseStream(robot.address, wait_s=0.05, history_s=0.2) as stream:
        with pytest.raises(PoseOutOfRange, match=r"outside the logged span.*waited 0\.05 s"):
            stream.pose_at(time.monotonic_ns() + 5_000_000_000)
        old = time.monotonic_ns()
        time.sleep(0.5)
        with pytest.raises(PoseOutOfRange, match=r"on the robot's clock"):
            stream.pose_at(old)


def test_move_to_and_wait_settled_reach_the_target(robot):
    target = (560.0, 230.0, 990.0, *DOWN)
    with TcpRobot(robot.address, settle_s=0.05) as arm:
        started = time.monotonic()
        arm.move_to(target)
        settled = arm.wait_settled(target)
        seconds = time.monotonic() - started
    assert pose_distance(settled, target)[0] < 0.5
    assert robot.moves() == [pytest.approx(target)]
    # 64 mm at 400 mm/s is 0.16 s of motion, stretched 1.5x by the smooth start and stop.
    assert 0.24 <= seconds < 2.0


def test_a_robot_that_does_not_settle_in_time_is_an_error_naming_how_far_off_it_was(robot):
    with TcpRobot(robot.address, timeout_s=0.2) as arm:
        arm.move_to((500.0, 250.0, 500.0, *DOWN))  # 500 mm: 1.9 s away
        with pytest.raises(RobotError, match=r"did not settle .* within 0\.2 s \(last [0-9.]+ mm"):
            arm.wait_settled((500.0, 250.0, 500.0, *DOWN))


def test_a_bad_target_is_refused_before_it_is_sent_and_by_the_robot(robot):
    with TcpRobot(robot.address) as arm:
        with pytest.raises(SessionFormatError, match=r"move_to: pose: expected a unit quaternion"):
            arm.move_to((0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0))
        with pytest.raises(RobotError, match=r"'move_to' refused: .*position_mm"):
            arm.stream.request("move_to", position_mm=[1, 2], quaternion=list(DOWN))
        with pytest.raises(RobotError, match=r"'dance' refused: unknown op"):
            arm.stream.request("dance")
    assert robot.moves() == []


def _talking_server(lines: list[bytes]) -> tuple[socket.socket, threading.Thread]:
    """A TCP server that answers a clock request, then sends ``lines`` and hangs up."""
    server = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        connection, _ = server.accept()
        with connection:
            request = connection.makefile("rb").readline()
            assert b'"op":"clock"' in request
            connection.sendall(b'{"id":1,"t_ns":5}\n' + b"".join(lines))
            time.sleep(0.2)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return server, thread


@pytest.mark.parametrize(
    ("line", "message"),
    [
        (b"not json\n", r"line 2: line: expected a JSON object"),
        (b'{"t_ns": 1.5, "position_mm": [0,0,0], "quaternion": [0,0,0,1]}\n', r"line 2: t_ns"),
        (b'{"t_ns": 10, "position_mm": [0,0], "quaternion": [0,0,0,1]}\n', r"position_mm"),
        (b'{"t_ns": 10, "position_mm": [0,0,0], "quaternion": [0,0,0,3]}\n', r"unit quaternion"),
    ],
)
def test_a_robot_that_sends_nonsense_is_an_error_naming_the_line_and_field(line, message):
    server, thread = _talking_server([line])
    with server, PoseStream(f"127.0.0.1:{server.getsockname()[1]}", clock_samples=1) as stream:
        thread.join()
        with pytest.raises(RobotError, match=message):
            stream.pose_at(time.monotonic_ns())


def test_a_robot_that_hangs_up_or_is_not_there_is_named():
    server, thread = _talking_server([])
    with server, PoseStream(f"127.0.0.1:{server.getsockname()[1]}", clock_samples=1) as stream:
        thread.join()
        with pytest.raises(RobotError, match=r"robot 127\.0\.0\.1:\d+: .*closed the connection"):
            stream.pose_at(time.monotonic_ns())
    with pytest.raises(RobotError, match=r"robot 127\.0\.0\.1:9: cannot connect"):
        PoseStream("127.0.0.1:9", timeout_s=1.0).open()
    with pytest.raises(ValueError, match=r"expected host:port"):
        parse_address("localhost")


def test_emulate_robot_prints_an_address_a_robot_can_use_and_stops_on_sigterm():
    process = subprocess.Popen(
        [sys.executable, "-m", "stripescan.cli", "emulate-robot", "--port", "0"],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    try:
        address = process.stdout.readline().strip()
        target = (520.0, 500.0, 1100.0, *DOWN)
        with TcpRobot(address, settle_s=0.0) as arm:
            arm.move_to(target)
            arm.wait_settled(target)
        assert process.stdout.readline().strip() == "move to 520 500 1100 1 0 0 0"
    finally:
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=10) == 0


def test_emulate_robot_refuses_a_start_pose_that_is_not_one(capsys):
    status = main(["emulate-robot", "--port", "0", "--pose", "0", "0", "0", "0", "0", "0", "2"])
    assert status == 2
    assert "start_pose: expected a unit quaternion" in capsys.readouterr().err
