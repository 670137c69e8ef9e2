"""Pose sources: fixed, a timestamped log interpolated with SLERP (read whole, or followed as a
controller appends to it), a recorded session's poses."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from stripescan.drivers.pose_sources import (
    ClockOffset,
    FixedPose,
    FollowedPoseLog,
    PoseLog,
    PoseOutOfRange,
)
from stripescan.drivers.session import SessionFormatError, SessionReader
from tests.conftest import SESSIONS

IDENTITY = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def _pose(position, rotation: Rotation) -> tuple[float, ...]:
    return (*map(float, position), *map(float, rotation.as_quat()))


def test_fixed_pose_is_returned_for_any_time_and_bad_poses_are_refused():
    source = FixedPose((1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0))
    assert source.pose_at(0) == source.pose_at(10**15) == (1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0)
    with pytest.raises(SessionFormatError, match="unit quaternion"):
        FixedPose((0, 0, 0, 0, 0, 0, 2.0))


def test_log_interpolates_position_linearly_and_rotation_by_slerp():
    start, end = Rotation.identity(), Rotation.from_euler("z", 90, degrees=True)
    log = PoseLog([1_000, 3_000], [_pose((0, 0, 0), start), _pose((100, -50, 20), end)])
    pose = log.pose_at(1_500)
    np.testing.assert_allclose(pose[:3], (25.0, -12.5, 5.0), atol=1e-12)
    expected = Rotation.from_euler("z", 22.5, degrees=True).as_quat(canonical=True)
    np.testing.assert_allclose(pose[3:], expected, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(
    st.integers(0, 10**6),
    st.floats(0.0, 1.0),
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
)
def test_slerp_rotates_at_constant_rate_about_one_axis(t0, fraction, rotvec):
    # SLERP moves along the shortest arc: the angle from the start grows in proportion to time.
    start = Rotation.from_rotvec([0.1, -0.2, 0.3])
    step = Rotation.from_rotvec(rotvec)
    log = PoseLog([t0, t0 + 1_000_000], [_pose((0, 0, 0), start), _pose((0, 0, 0), step * start)])
    t = t0 + round(fraction * 1_000_000)
    rotation = Rotation.from_quat(log.pose_at(t)[3:])
    angle = (rotation * start.inv()).magnitude()
    assert angle == pytest.approx(step.magnitude() * (t - t0) / 1_000_000, abs=1e-9)


def test_logged_times_return_the_logged_pose_exactly():
    rotation = Rotation.from_euler("xyz", [0.3, -1.1, 2.0])
    poses = [_pose((0.1, 0.2, 0.3), rotation), _pose((7.7, 8.8, 9.9), rotation.inv())]
    log = PoseLog([5, 9], poses)
    assert log.pose_at(5) == poses[0]
    assert log.pose_at(9) == poses[1]


def test_times_outside_the_log_are_refused_not_extrapolated():
    log = PoseLog([1_000, 2_000], [IDENTITY, IDENTITY], where="robot.csv")
    with pytest.raises(PoseOutOfRange, match=r"robot.csv: t_ns 999 is outside"):
        log.pose_at(999)
    with pytest.raises(PoseOutOfRange):
        log.pose_at(2_001)


def test_clock_offset_shifts_the_log_onto_the_frame_clock():
    log = PoseLog([0, 10], [IDENTITY, (10.0, 0, 0, 0, 0, 0, 1.0)], clock_offset_ns=1_000)
    assert log.pose_at(1_005)[0] == pytest.approx(5.0)


def test_log_must_increase_in_time():
    with pytest.raises(SessionFormatError, match="strictly increasing"):
        PoseLog([0, 5, 5], [IDENTITY] * 3)


def test_csv_log_is_read_and_bad_rows_name_the_line(tmp_path):
    path = tmp_path / "poses.csv"
    path.write_text("t_ns,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n100,10,0,0,0,0,0,1\n")
    assert PoseLog.read_csv(path).pose_at(50)[0] == pytest.approx(5.0)
    path.write_text("t_ns,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n100,ten,0,0,0,0,0,1\n")
    with pytest.raises(SessionFormatError, match=r"poses.csv line 3: pose: expected 7 numbers"):
        PoseLog.read_csv(path)
    path.write_text("time,x,y,z,qx,qy,qz,qw\n")
    with pytest.raises(SessionFormatError, match=r"line 1: header"):
        PoseLog.read_csv(path)
    path.write_text("t_ns,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,3\n")
    with pytest.raises(SessionFormatError, match=r"row 0: pose: expected a unit quaternion"):
        PoseLog.read_csv(path)


def test_session_poses_come_back_bit_for_bit_at_the_recorded_times():
    session = SessionReader(SESSIONS / "fig10")
    log = PoseLog.from_session(session)
    assert all(log.pose_at(frame.t_ns) == frame.pose for frame in session.frames)


def _log_line(t_ns: int, x: float) -> str:
    return f"{t_ns},{x},0,0,0,0,0,1\n"


def test_a_followed_log_gives_poses_the_controller_writes_after_the_frame_was_taken(tmp_path):
    path = tmp_path / "growing.csv"
    path.write_text("t_ns,x,y,z,qx,qy,qz,qw\n" + _log_line(0, 0.0))

    def controller() -> None:
        # The row for t = 100 arrives in two writes, as a controller flushing mid-row would.
        time.sleep(0.1)
        with open(path, "a") as log:
            log.write("100,10,0,0,")
            log.flush()
            time.sleep(0.05)
            log.write("0,0,0,1\n")

    with FollowedPoseLog(path, clock_offset_ns=1_000, wait_s=5.0) as source:
        writer = threading.Thread(target=controller)
        started = time.monotonic()
        writer.start()
        pose = source.pose_at(1_050)  # beyond the log when asked: waits for the controller
        writer.join()
        assert time.monotonic() - started >= 0.15
        assert pose[0] == pytest.approx(5.0)
        assert source.clock() == ClockOffset(1_000, "configured")


def test_a_followed_log_that_stops_short_or_goes_bad_says_so(tmp_path):
    path = tmp_path / "growing.csv"
    path.write_text("t_ns,x,y,z,qx,qy,qz,qw\n" + _log_line(0, 0.0) + _log_line(100, 1.0))
    with FollowedPoseLog(path, wait_s=0.05) as source:
        with pytest.raises(PoseOutOfRange, match=r"growing.csv: t_ns 500 is outside.*0\.05 s"):
            source.pose_at(500)
        with open(path, "a") as log:
            log.write(_log_line(50, 2.0))  # back in time
        with pytest.raises(
            SessionFormatError, match=r"growing.csv line 4: t_ns: expected strictly"
        ):
            source.pose_at(100)
    with pytest.raises(SessionFormatError, match=r"missing.csv: file: expected a pose log"):
        FollowedPoseLog(tmp_path / "missing.csv").open()
