"""The recorded session: round trip, crash tolerance, and refusals with precise messages."""

from __future__ import annotations

import datetime
import functools
import importlib.metadata
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image
from scipy.spatial.transform import Rotation

from stripescan.drivers.session import (
    FORMAT_VERSION,
    CameraSpec,
    FrameRecord,
    SessionFormatError,
    SessionReader,
    SessionWriter,
)
from stripescan.drivers.session.session_format import MAX_POSITION_MM
from stripescan.utils.fault_points import KILL_AT
from tests.conftest import ROOT

CAMERAS = (CameraSpec("cam0", 8, 6), CameraSpec("cam1", 8, 6, "YUYV", 2500.0))
LASERS = (0, 1, 2)
POSE = (100.0, -20.5, 300.25, 0.0, 0.0, 0.0, 1.0)


def image_for(seq: int, shape: tuple[int, int] = (6, 8)) -> np.ndarray:
    """A distinct, reproducible 8-bit test image per frame."""
    return np.random.default_rng(seq).integers(0, 256, size=shape, dtype=np.uint8)


def record_session(
    path: Path, sweeps: int = 2, *, close: bool = True, images: str = "png"
) -> list[FrameRecord]:
    """A session of ``sweeps`` sweeps: per camera an ambient frame and one per laser."""
    writer = SessionWriter(path, rig_name="bench", cameras=CAMERAS, lasers=LASERS, images=images)
    records = []
    for sweep in range(sweeps):
        for camera in ("cam0", "cam1"):
            for laser in (-1, *LASERS):
                seq = len(records)
                records.append(
                    writer.write_frame(
                        image_for(seq),
                        sweep=sweep,
                        camera=camera,
                        laser=laser,
                        t_ns=1_700_000_000_000_000_000 + seq * 1_000_000,
                        exposure_us=1000.0,
                        pose=(POSE[0] + sweep, *POSE[1:]),
                    )
                )
    if close:
        writer.close()
    return records


def test_a_realtime_session_keeps_each_frames_clock_realtime_stamp_and_its_clocks(tmp_path):
    """Format 3: t_realtime_ns beside t_ns (empty where unknown), kept across a resume, and
    session.yaml's clocks as recorded."""
    session = tmp_path / "s"
    frame = {"sweep": 0, "laser": 0, "exposure_us": 1.0, "pose": POSE}
    writer = SessionWriter(session, rig_name="r", cameras=CAMERAS, lasers=[0], realtime=True)
    writer.set_clocks({"realtime_minus_monotonic_ns": 17, "poses": {"offset_ns": -4}})
    writer.write_frame(image_for(0), camera="cam0", t_ns=10, t_realtime_ns=1_766_000_000, **frame)
    writer.write_frame(image_for(1), camera="cam1", t_ns=11, **frame)
    writer.close("aborted")
    header = (session / "frames.csv").read_text().splitlines()[0]
    assert header.startswith("seq,sweep,t_ns,t_realtime_ns,camera,")
    with SessionWriter.resume(session) as resumed:
        resumed.write_frame(image_for(2), camera="cam0", t_ns=20, t_realtime_ns=9, **{
            **frame, "laser": -1})  # fmt: skip
    reader = SessionReader(session)
    assert reader.info["format_version"] == 3 and reader.complete
    assert [f.t_realtime_ns for f in reader.frames] == [1_766_000_000, None, 9]
    assert reader.clocks == {"realtime_minus_monotonic_ns": 17, "poses": {"offset_ns": -4}}


def test_realtime_stamps_are_refused_where_the_session_has_no_room_or_they_are_not_integers(
    tmp_path,
):
    frame = {"sweep": 0, "camera": "cam0", "laser": 0, "exposure_us": 1.0, "pose": POSE}
    with SessionWriter(tmp_path / "grey", rig_name="r", cameras=CAMERAS, lasers=[0]) as writer:
        with pytest.raises(SessionFormatError, match=r"t_realtime_ns: expected None: the sessi"):
            writer.write_frame(image_for(0), t_ns=1, t_realtime_ns=5, **frame)
    session = tmp_path / "live"
    with SessionWriter(session, rig_name="r", cameras=CAMERAS, lasers=[0], realtime=True) as w:
        w.write_frame(image_for(0), t_ns=1, t_realtime_ns=5, **frame)
        with pytest.raises(SessionFormatError, match=r"t_realtime_ns: expected an integer"):
            w.write_frame(image_for(0), t_ns=1, t_realtime_ns=5.5, **{**frame, "laser": -1})
        w.write_frame(image_for(0), t_ns=2, t_realtime_ns=6, **{**frame, "laser": -1})
    csv = session / "frames.csv"
    csv.write_text(csv.read_text().replace(",1,5,cam0,", ",1,5s,cam0,"))
    with pytest.raises(SessionFormatError, match=r"frames.csv line 2: t_realtime_ns: expected"):
        SessionReader(session)


def test_a_session_with_the_lasers_together_holds_frames_of_all_of_them_on(tmp_path):
    """Format 4: laser -2 (every laser on together) beside -1, written, resumed and read
    back; a laser of the session alone is still a laser, another value is refused."""
    session = tmp_path / "s"
    frame = {"sweep": 0, "exposure_us": 1.0, "pose": POSE, "t_ns": 1}
    writer = SessionWriter(
        session, rig_name="r", cameras=CAMERAS, lasers=LASERS, lasers_together=True
    )
    writer.write_frame(image_for(0), camera="cam0", laser=-1, t_realtime_ns=3, **frame)
    writer.write_frame(image_for(1), camera="cam0", laser=-2, **frame)
    with pytest.raises(SessionFormatError, match=r"laser: expected -1 \(all off\), -2 \(all on "):
        writer.write_frame(image_for(2), camera="cam1", laser=-3, **frame)
    writer.close("aborted")
    with SessionWriter.resume(session) as resumed:
        resumed.write_frame(image_for(3), camera="cam1", laser=-2, **frame)
    reader = SessionReader(session)
    assert reader.info["format_version"] == 4 and reader.complete
    assert [(f.camera, f.laser, f.t_realtime_ns) for f in reader.frames] == [
        ("cam0", -1, 3), ("cam0", -2, None), ("cam1", -2, None)]  # fmt: skip
    assert np.array_equal(reader.read_image(reader.frames[2]), image_for(3))


def test_a_colour_session_holds_its_frames_and_says_where_they_came_from(tmp_path: Path):
    """BGR3 frames are stored in colour, byte for byte, in a version 2 session; an imported
    session marks its lossy source."""
    session = tmp_path / "s"
    colour = np.random.default_rng(3).integers(0, 256, size=(6, 8, 3), dtype=np.uint8)
    source = {"importer": "fabscanpi", "from": "/scans/bust", "lossy": True}
    cameras = [CameraSpec("cam0", 8, 6, "BGR3")]
    with SessionWriter(session, rig_name="r", cameras=cameras, lasers=[0], source=source) as w:
        frame = {"camera": "cam0", "laser": 0, "exposure_us": 1.0, "pose": POSE}
        record = w.write_frame(colour, sweep=0, t_ns=1, **frame)
        with pytest.raises(SessionFormatError, match=r"\(6, 8, 3\) \(HxWx3, B G R\)"):
            w.write_frame(colour[..., 0], sweep=1, t_ns=2, **frame)
    reader = SessionReader(session)
    assert reader.info["format_version"] == 2 and reader.source == source
    np.testing.assert_array_equal(reader.read_image(record), colour)
    with pytest.raises(SessionFormatError, match="source.lossy: expected true or false"):
        SessionWriter(tmp_path / "t", rig_name="r", cameras=cameras, lasers=[0],
                      source={**source, "lossy": "yes"})  # fmt: skip
    assert not (tmp_path / "t").exists()


def csv_lines(session: Path) -> list[str]:
    return (session / "frames.csv").read_text().splitlines()


def set_csv_field(session: Path, line: int, column: str, value: str) -> None:
    """Replace one field of frames.csv (line numbers start at 1, the header)."""
    lines = csv_lines(session)
    index = lines[0].split(",").index(column)
    fields = lines[line - 1].split(",")
    fields[index] = value
    lines[line - 1] = ",".join(fields)
    (session / "frames.csv").write_text("\n".join(lines) + "\n")


def edit_info(session: Path, **changes: object) -> None:
    info = yaml.safe_load((session / "session.yaml").read_text())
    for key, value in changes.items():
        if value is None:
            del info[key]
        else:
            info[key] = value
    (session / "session.yaml").write_text(yaml.safe_dump(info, sort_keys=False))


def assert_images_match(reader: SessionReader, records: list[FrameRecord]) -> None:
    for frame in reader:
        np.testing.assert_array_equal(reader.read_image(frame), image_for(frame.seq))
    assert list(reader.frames) == records


# --- round trip -----------------------------------------------------------------------------

position_mm = st.floats(-MAX_POSITION_MM, MAX_POSITION_MM)
unit_quaternion = (
    st.tuples(*[st.floats(-1.0, 1.0)] * 4)
    .filter(lambda q: math.sqrt(sum(v * v for v in q)) > 0.1)
    .map(lambda q: tuple(float(v) for v in np.asarray(q) / np.linalg.norm(q)))
)
frame_metadata = st.fixed_dictionaries(
    {
        "sweep": st.integers(0, 10**6),
        "camera": st.sampled_from(["cam0", "cam1"]),
        "laser": st.sampled_from([-1, *LASERS]),
        "t_ns": st.integers(-(2**63), 2**63 - 1),
        "exposure_us": st.floats(1e-3, 1e7),
        "pose": st.tuples(position_mm, position_mm, position_mm).flatmap(
            lambda xyz: unit_quaternion.map(lambda q: xyz + q)
        ),
    }
)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    frames=st.lists(
        frame_metadata, max_size=10, unique_by=lambda f: (f["sweep"], f["camera"], f["laser"])
    )
)
def test_round_trip_is_exact(frames: list[dict]) -> None:
    with tempfile.TemporaryDirectory() as folder:
        session = Path(folder) / "s"
        with SessionWriter(session, rig_name="bench", cameras=CAMERAS, lasers=LASERS) as writer:
            records = [writer.write_frame(image_for(i), **meta) for i, meta in enumerate(frames)]
        assert [r.seq for r in records] == list(range(len(frames)))
        for record, meta in zip(records, frames, strict=True):
            assert record.file == f"{meta['camera']}/{record.seq:06d}.png"
            assert record.pose == meta["pose"]

        reader = SessionReader(session)
        assert reader.complete and reader.status == "complete" and reader.warnings == ()
        assert reader.cameras == CAMERAS and reader.lasers == LASERS and reader.rig_name == "bench"
        assert len(reader) == len(frames)
        assert_images_match(reader, records)
        groups = reader.sweeps()
        assert list(groups) == sorted({f["sweep"] for f in frames})
        for sweep, group in groups.items():
            assert list(group) == [r for r in records if r.sweep == sweep]
        counts = reader.info["counts"]
        assert counts["frames"] == len(frames) and counts["sweeps"] == len(groups)


def test_sweeps_group_frames_in_write_order(tmp_path: Path) -> None:
    records = record_session(tmp_path / "s", sweeps=3)
    groups = SessionReader(tmp_path / "s").sweeps()
    assert list(groups) == [0, 1, 2]
    for sweep, group in groups.items():
        assert list(group) == [r for r in records if r.sweep == sweep]
        assert {(f.camera, f.laser) for f in group} == {
            (c, laser) for c in ("cam0", "cam1") for laser in (-1, *LASERS)
        }


def test_T_world_flange_is_the_pose() -> None:
    quaternion = Rotation.from_euler("xyz", [10, -20, 30], degrees=True).as_quat()
    record = FrameRecord(0, 0, 0, "cam0", -1, 1.0, (1.0, 2.0, 3.0, *quaternion), "cam0/0.png")
    transform = record.T_world_flange
    np.testing.assert_allclose(transform[:3, :3], Rotation.from_quat(quaternion).as_matrix())
    np.testing.assert_array_equal(transform[:3, 3], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(transform[3], [0, 0, 0, 1])


def test_session_yaml_describes_the_recording(tmp_path: Path) -> None:
    session = tmp_path / "s"
    writer = SessionWriter(
        session, rig_name="bench", cameras=CAMERAS, lasers=LASERS, metadata={"operator": "kim"}
    )
    assert writer.calibration_dir == session / "calibration" and writer.calibration_dir.is_dir()
    assert not (session / "truth").exists()
    assert writer.truth_dir.is_dir()
    opened = yaml.safe_load((session / "session.yaml").read_text())
    assert opened["status"] == "recording" and opened["counts"]["frames"] == 0
    writer.write_frame(
        image_for(0), sweep=0, camera="cam1", laser=2, t_ns=5, exposure_us=9.5, pose=POSE
    )
    writer.close()

    info = SessionReader(session).info
    try:
        installed = importlib.metadata.version("stripescan")
    except importlib.metadata.PackageNotFoundError:
        installed = "unknown"
    assert info["format_version"] == 1  # grey images only: the oldest version that holds them
    assert info["rig"] == {"name": "bench"}
    assert info["cameras"][1] == {
        "id": "cam1",
        "width": 8,
        "height": 6,
        "pixel_format": "YUYV",
        "exposure_us": 2500.0,
    }
    assert info["lasers"] == [0, 1, 2] and info["status"] == "complete"
    assert info["counts"] == {"frames": 1, "sweeps": 1, "per_camera": {"cam0": 0, "cam1": 1}}
    assert info["software_version"] == installed
    created = datetime.datetime.fromisoformat(info["created"])
    assert created.utcoffset() == datetime.timedelta(0)
    assert info["metadata"] == {"operator": "kim"}
    assert not list(session.glob(".*.tmp"))


def test_explicit_software_version_is_recorded(tmp_path: Path) -> None:
    SessionWriter(
        tmp_path / "s", rig_name="r", cameras=CAMERAS, lasers=LASERS, software_version="9.9"
    ).close()
    assert SessionReader(tmp_path / "s").info["software_version"] == "9.9"


def test_reader_sees_a_session_still_being_written(tmp_path: Path) -> None:
    session = tmp_path / "s"
    records = record_session(session, sweeps=1, close=False)
    reader = SessionReader(session)
    assert reader.status == "recording" and not reader.complete
    assert_images_match(reader, records)


# --- closing --------------------------------------------------------------------------------


@pytest.mark.parametrize("exception", [RuntimeError("camera lost"), KeyboardInterrupt()])
def test_exception_in_with_block_aborts(tmp_path: Path, exception: BaseException) -> None:
    session = tmp_path / "s"
    with pytest.raises(type(exception)):
        with SessionWriter(session, rig_name="r", cameras=CAMERAS, lasers=LASERS) as writer:
            record = writer.write_frame(
                image_for(0), sweep=0, camera="cam0", laser=-1, t_ns=1, exposure_us=1.0, pose=POSE
            )
            raise exception
    reader = SessionReader(session)
    assert reader.status == "aborted" and not reader.complete
    assert any("aborted" in w for w in reader.warnings)
    assert reader.frames == (record,)


def test_close_is_idempotent_and_final(tmp_path: Path) -> None:
    writer = SessionWriter(tmp_path / "s", rig_name="r", cameras=CAMERAS, lasers=LASERS)
    writer.close("aborted")
    writer.close()
    assert SessionReader(tmp_path / "s").status == "aborted"
    with pytest.raises(ValueError, match="closed"):
        writer.write_frame(
            image_for(0), sweep=0, camera="cam0", laser=-1, t_ns=1, exposure_us=1.0, pose=POSE
        )
    with pytest.raises(SessionFormatError, match="status"):
        writer.close("done")


# --- refusing to overwrite ------------------------------------------------------------------


def test_refuses_a_non_empty_folder(tmp_path: Path) -> None:
    session = tmp_path / "s"
    session.mkdir()
    (session / "notes.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match=str(session)):
        SessionWriter(session, rig_name="r", cameras=CAMERAS, lasers=LASERS)
    assert [p.name for p in session.iterdir()] == ["notes.txt"]
    assert (session / "notes.txt").read_text() == "keep me"


def test_refuses_an_existing_file(tmp_path: Path) -> None:
    target = tmp_path / "s"
    target.write_text("x")
    with pytest.raises(FileExistsError, match="not an empty folder"):
        SessionWriter(target, rig_name="r", cameras=CAMERAS, lasers=LASERS)
    assert target.read_text() == "x"


def test_accepts_an_empty_folder(tmp_path: Path) -> None:
    (tmp_path / "s").mkdir()
    SessionWriter(tmp_path / "s", rig_name="r", cameras=CAMERAS, lasers=LASERS).close()
    assert SessionReader(tmp_path / "s").complete


# --- refusing bad frames and specs ----------------------------------------------------------

GOOD_FRAME = dict(sweep=0, camera="cam0", laser=-1, t_ns=1, exposure_us=1.0, pose=POSE)


@pytest.mark.parametrize(
    ("image", "change", "field", "found"),
    [
        (image_for(0).astype(np.float32), {}, "image", "float32"),
        (np.zeros((8, 6), np.uint8), {}, "image", "(8, 6)"),
        (np.zeros((6, 8, 3), np.uint8), {}, "image", "(6, 8, 3)"),
        (image_for(0), {"camera": "cam9"}, "camera", "'cam9'"),
        (image_for(0), {"laser": 7}, "laser", "7"),
        (image_for(0), {"sweep": -1}, "sweep", "-1"),
        (image_for(0), {"t_ns": 1.5}, "t_ns", "1.5"),
        (image_for(0), {"exposure_us": 0.0}, "exposure_us", "0.0"),
        (image_for(0), {"pose": POSE[:6]}, "pose", "6 values"),
        (image_for(0), {"pose": (*POSE[:6], 2.0)}, "pose", "norm 2.0"),
        (image_for(0), {"pose": (math.nan, *POSE[1:])}, "pose", "nan"),
        (image_for(0), {"pose": (1e308, *POSE[1:])}, "pose", "within 1e+07 mm"),
        (image_for(0), {"pose": (*POSE[:3], 1e308, *POSE[4:])}, "pose", "norm 1e+308"),
    ],
)
def test_write_frame_refuses_bad_input(
    tmp_path: Path, image: np.ndarray, change: dict, field: str, found: str
) -> None:
    session = tmp_path / "s"
    with SessionWriter(session, rig_name="r", cameras=CAMERAS, lasers=LASERS) as writer:
        with pytest.raises(SessionFormatError) as error:
            writer.write_frame(image, **{**GOOD_FRAME, **change})
    message = str(error.value)
    assert str(session / f"{change.get('camera', 'cam0')}/000000.png") in message
    assert f": {field}: expected" in message and found in message
    assert csv_lines(session) == [csv_lines(session)[0]]
    assert not list((session / "cam0").iterdir())


def test_write_frame_refuses_a_second_frame_for_the_same_laser(tmp_path: Path) -> None:
    with SessionWriter(tmp_path / "s", rig_name="r", cameras=CAMERAS, lasers=LASERS) as writer:
        writer.write_frame(image_for(0), **GOOD_FRAME)
        with pytest.raises(SessionFormatError, match="laser: expected one frame per camera"):
            writer.write_frame(image_for(1), **GOOD_FRAME)


@pytest.mark.parametrize(
    ("args", "field", "found"),
    [
        (("cam0", 8, 6, "MJPG"), "pixel_format", "'MJPG'"),
        (("cam,0", 8, 6), "id", "'cam,0'"),
        (("truth", 8, 6), "id", "'truth'"),
        (("cam0", 0, 6), "width", "0"),
        (("cam0", 8, 6.0), "height", "6.0"),
        (("cam0", 8, 6, "GREY", -1.0), "exposure_us", "-1.0"),
    ],
)
def test_camera_spec_refuses_bad_values(args: tuple, field: str, found: str) -> None:
    with pytest.raises(SessionFormatError, match=f"{field}: expected .*, found {found}"):
        CameraSpec(*args)


def test_mjpg_is_refused_as_lossy() -> None:
    with pytest.raises(SessionFormatError, match="lossless"):
        CameraSpec("cam0", 8, 6, "MJPG")


# --- crash tolerance ------------------------------------------------------------------------


def test_cut_off_session_serves_every_whole_frame(tmp_path: Path) -> None:
    session = tmp_path / "s"
    records = record_session(session, sweeps=1)
    edit_info(session, status="recording")
    csv = session / "frames.csv"
    csv.write_bytes(csv.read_bytes()[:-10])  # the last row loses its tail and line end
    (session / "cam1" / ".000008.png.tmp").write_bytes(b"\x89PNG half")

    reader = SessionReader(session)
    assert not reader.complete and reader.status == "recording"
    assert "frames.csv line 9: torn last row ignored (no line end)" in reader.warnings
    assert "cam1/.000008.png.tmp: stale temporary file ignored (a write was cut off)" in (
        reader.warnings
    )
    assert any("status is 'recording'" in w for w in reader.warnings)
    assert_images_match(reader, records[:-1])


def test_torn_last_row_with_line_end_is_dropped(tmp_path: Path) -> None:
    session = tmp_path / "s"
    records = record_session(session, sweeps=1)
    lines = csv_lines(session)
    lines[-1] = lines[-1].rsplit(",", 3)[0]
    (session / "frames.csv").write_text("\n".join(lines) + "\n")

    reader = SessionReader(session)
    assert not reader.complete, "a complete session that lost a row is not complete"
    assert any(
        w.startswith("frames.csv line 9: torn last row ignored (row: expected 14")
        for w in reader.warnings
    )
    assert any("counts 8 frames but frames.csv serves 7" in w for w in reader.warnings)
    assert_images_match(reader, records[:-1])


def _write_rest(writer: SessionWriter, records: list[FrameRecord], start: int) -> None:
    """Write records[start:] again through ``writer``, as the interrupted writer would have."""
    for record in records[start:]:
        writer.write_frame(
            image_for(record.seq),
            sweep=record.sweep,
            camera=record.camera,
            laser=record.laser,
            t_ns=record.t_ns,
            exposure_us=record.exposure_us,
            pose=record.pose,
        )


def test_resume_after_a_torn_row_continues_in_its_place(tmp_path: Path) -> None:
    whole = record_session(tmp_path / "whole", sweeps=2)
    session = tmp_path / "s"
    record_session(session, sweeps=2, close=False)
    csv = session / "frames.csv"
    csv.write_bytes(csv.read_bytes()[:-10])  # cut off mid-row, status still "recording"

    with SessionWriter.resume(session) as writer:
        assert (1, "cam1", 2) not in writer.recorded and (1, "cam1", 1) in writer.recorded
        _write_rest(writer, whole, start=len(whole) - 1)
    reader = SessionReader(session)
    assert reader.complete and reader.warnings == ()
    assert_images_match(reader, whole)
    assert len(reader.info["resumed"]) == 1
    assert (session / "frames.csv").read_bytes() == (tmp_path / "whole" / "frames.csv").read_bytes()


def test_resume_of_an_aborted_session_appends_and_refuses_duplicates(tmp_path: Path) -> None:
    whole = record_session(tmp_path / "whole", sweeps=2)
    session = tmp_path / "s"
    with pytest.raises(KeyboardInterrupt):
        with SessionWriter(session, rig_name="bench", cameras=CAMERAS, lasers=LASERS) as first:
            _write_rest(first, whole[:5], start=0)
            raise KeyboardInterrupt
    assert SessionReader(session).status == "aborted"

    with SessionWriter.resume(session) as writer:
        assert writer.cameras == CAMERAS and writer.lasers == LASERS
        with pytest.raises(SessionFormatError, match="a second frame for camera 'cam0', laser 0"):
            _write_rest(writer, whole, start=1)
        _write_rest(writer, whole, start=5)
    assert_images_match(SessionReader(session), whole)


def test_resume_refuses_a_complete_session_and_changes_nothing(tmp_path: Path) -> None:
    session = tmp_path / "s"
    record_session(session, sweeps=1)
    before = {p: p.read_bytes() for p in session.rglob("*") if p.is_file()}
    with pytest.raises(SessionFormatError, match="'complete': the session was closed normally"):
        SessionWriter.resume(session)
    assert {p: p.read_bytes() for p in session.rglob("*") if p.is_file()} == before


def test_torn_middle_row_is_an_error(tmp_path: Path) -> None:
    session = tmp_path / "s"
    record_session(session, sweeps=1)
    lines = csv_lines(session)
    lines[2] = lines[2][:20]
    (session / "frames.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(SessionFormatError) as error:
        SessionReader(session)
    message = str(error.value)
    assert f"{session / 'frames.csv'} line 3: row: expected 14 comma-separated fields" in message
    assert "found 3 fields" in message


@pytest.mark.parametrize(
    ("column", "value", "expected"),
    [
        ("seq", "x", "seq: expected an integer, found 'x'"),
        ("seq", "0", "seq: expected more than 0, found 0"),
        ("t_ns", "1.5e9", "t_ns: expected an integer, found '1.5e9'"),
        ("qx", "abc", "qx: expected a number, found 'abc'"),
        ("x", "inf", "x: expected a finite number, found 'inf'"),
        ("camera", "cam7", "camera: expected one of ('cam0', 'cam1'), found 'cam7'"),
        ("laser", "5", "laser: expected -1 (all off) or one of the session's lasers (0, 1, 2)"),
        ("laser", "-2", "laser: expected -1 (all off) or one of the session's lasers (0, 1, 2)"),
        ("exposure_us", "-3.0", "exposure_us: expected a positive number (µs), found -3.0"),
        ("qw", "0.5", "pose: expected a unit quaternion"),
        (
            "qw",
            "1e308",
            "pose: expected a unit quaternion (norm within 0.0001 of 1), found norm 1e+308",
        ),
        ("x", "1e308", "pose: expected a position within 1e+07 mm of the origin"),
        (
            "file",
            "cam0/\0.png",
            "file: expected a relative posix path inside the session folder (no NUL",
        ),
        ("laser", "-1", "laser: expected one frame per camera and laser in sweep 0"),
    ],
)
def test_bad_field_names_line_and_field(
    tmp_path: Path, column: str, value: str, expected: str
) -> None:
    session = tmp_path / "s"
    record_session(session, sweeps=1)
    set_csv_field(session, 3, column, value)
    with pytest.raises(SessionFormatError, match="frames.csv line 3: ") as error:
        SessionReader(session)
    assert expected in str(error.value)


def test_missing_image_of_the_last_row_is_dropped(tmp_path: Path) -> None:
    session = tmp_path / "s"
    records = record_session(session, sweeps=1)
    (session / records[-1].file).unlink()
    reader = SessionReader(session)
    assert "frames.csv line 9: last row ignored, its image 'cam1/000007.png' is missing" in (
        reader.warnings
    )
    assert not reader.complete
    assert_images_match(reader, records[:-1])


def test_missing_image_of_a_middle_row_is_reported_and_refused_when_read(tmp_path: Path) -> None:
    session = tmp_path / "s"
    records = record_session(session, sweeps=1)
    (session / records[2].file).unlink()
    reader = SessionReader(session)
    assert "frames.csv line 4: image 'cam0/000002.png' is missing" in reader.warnings
    assert not reader.complete and len(reader) == len(records)
    with pytest.raises(SessionFormatError, match="cam0/000002.png: image: expected a readable"):
        reader.read_image(reader.frames[2])
    assert list(reader.frames) == records
    for frame in reader.frames[3:]:
        np.testing.assert_array_equal(reader.read_image(frame), image_for(frame.seq))


WRITER_SCRIPT = """
import os, sys
import numpy as np
from stripescan.drivers.session import CameraSpec, SessionWriter

writer = SessionWriter(sys.argv[1], rig_name="kill", cameras=[CameraSpec("cam0", 320, 240)],
                       lasers=[0])
stop = int(sys.argv[2])
seq = 0
while stop < 0 or seq < stop:
    image = np.random.default_rng(seq).integers(0, 256, size=(240, 320), dtype=np.uint8)
    writer.write_frame(image, sweep=seq // 2, camera="cam0", laser=seq % 2 - 1, t_ns=seq,
                       exposure_us=100.0, pose=(seq, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
    seq += 1
os._exit(3)  # a hard exit: no close, no flushing of Python buffers
"""


def start_writer(session: Path, stop: int) -> subprocess.Popen:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    return subprocess.Popen(
        [sys.executable, "-c", WRITER_SCRIPT, str(session), str(stop)],
        env=env,
        stderr=subprocess.PIPE,
    )


def assert_every_row_served(session: Path) -> None:
    whole_rows = (session / "frames.csv").read_bytes().count(b"\n") - 1
    reader = SessionReader(session)
    assert reader.status == "recording" and not reader.complete
    assert len(reader) == whole_rows > 0
    for frame in reader:
        expected = np.random.default_rng(frame.seq).integers(0, 256, (240, 320), dtype=np.uint8)
        np.testing.assert_array_equal(reader.read_image(frame), expected)


def test_writer_exiting_hard_leaves_a_readable_session(tmp_path: Path) -> None:
    process = start_writer(tmp_path / "s", stop=7)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 3, stderr.decode()
    assert_every_row_served(tmp_path / "s")
    assert len(SessionReader(tmp_path / "s")) == 7


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL")
def test_writer_killed_mid_run_leaves_a_readable_session(tmp_path: Path) -> None:
    session = tmp_path / "s"
    process = start_writer(session, stop=-1)
    csv = session / "frames.csv"
    deadline = time.monotonic() + 60
    try:
        while not (csv.exists() and csv.read_bytes().count(b"\n") > 25):
            assert process.poll() is None, process.stderr.read().decode()
            assert time.monotonic() < deadline, "the writer produced no frames"
            time.sleep(0.005)
    finally:
        process.kill()  # SIGKILL, at whatever point of a frame the writer is
        process.communicate()
    assert process.returncode == -signal.SIGKILL
    assert_every_row_served(session)


# --- refusing paths that leave the session --------------------------------------------------


@pytest.mark.parametrize("line", [3, 9], ids=["middle", "last"])
@pytest.mark.parametrize(
    "file", ["../x.png", "/etc/passwd", "cam0/../../x.png", "C:/x.png", "cam0\\000001.png", ""]
)
def test_paths_leaving_the_session_are_refused(tmp_path: Path, file: str, line: int) -> None:
    session = tmp_path / "s"
    record_session(session, sweeps=1)
    image_for(0).tofile(tmp_path / "x.png")
    set_csv_field(session, line, "file", file)
    with pytest.raises(SessionFormatError) as error:
        SessionReader(session)
    assert f"frames.csv line {line}: file: expected a relative posix path inside" in str(
        error.value
    )


def test_symlink_out_of_the_session_is_refused(tmp_path: Path) -> None:
    session = tmp_path / "s"
    records = record_session(session, sweeps=1)
    outside = tmp_path / "outside.png"
    os.replace(session / records[1].file, outside)
    (session / records[1].file).symlink_to(outside)
    with pytest.raises(SessionFormatError) as error:
        SessionReader(session)
    assert "frames.csv line 3: file: expected a relative posix path inside" in str(error.value)
    assert f"resolves to {outside}" in str(error.value)


def test_symlink_within_the_session_is_accepted(tmp_path: Path) -> None:
    session = tmp_path / "s"
    records = record_session(session, sweeps=1)
    os.replace(session / records[1].file, session / "calibration" / "kept.png")
    (session / records[1].file).symlink_to(Path("..") / "calibration" / "kept.png")
    assert_images_match(SessionReader(session), records)


# --- session.yaml ---------------------------------------------------------------------------


def test_missing_format_version_is_refused(tmp_path: Path) -> None:
    record_session(tmp_path / "s", sweeps=1)
    edit_info(tmp_path / "s", format_version=None)
    with pytest.raises(SessionFormatError) as error:
        SessionReader(tmp_path / "s")
    message = str(error.value)
    assert f"{tmp_path / 's' / 'session.yaml'}: format_version: expected an integer" in message
    assert "no format_version field" in message


def test_newer_format_version_is_refused(tmp_path: Path) -> None:
    record_session(tmp_path / "s", sweeps=1)
    edit_info(tmp_path / "s", format_version=FORMAT_VERSION + 1)
    with pytest.raises(SessionFormatError) as error:
        SessionReader(tmp_path / "s")
    message = str(error.value)
    assert "session.yaml: format_version: " in message
    assert f"from 1 to {FORMAT_VERSION} (the versions this software reads)" in message
    assert f"found {FORMAT_VERSION + 1}" in message


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"format_version": "1"}, "format_version: expected an integer"),
        ({"status": "done"}, "status: expected one of ('recording', 'complete', 'aborted')"),
        ({"lasers": [0, 0]}, "lasers: expected a list of distinct integers"),
        ({"rig": None}, "rig: expected a mapping with a non-empty 'name'"),
        ({"cameras": [{"id": "cam0", "width": 8}]}, "cameras[0]: expected id, width, height"),
        (
            {
                "cameras": [
                    {
                        "id": "cam0",
                        "width": 8,
                        "height": 6,
                        "pixel_format": "MJPG",
                        "exposure_us": 1.0,
                    }
                ]
            },
            "cameras[0]: camera 'cam0': pixel_format: expected a lossless format",
        ),
        ({"counts": None}, "counts: expected a mapping with 'frames' >= 0"),
    ],
)
def test_bad_session_yaml_names_the_field(tmp_path: Path, changes: dict, expected: str) -> None:
    record_session(tmp_path / "s", sweeps=1)
    edit_info(tmp_path / "s", **changes)
    with pytest.raises(SessionFormatError) as error:
        SessionReader(tmp_path / "s")
    assert f"session.yaml: {expected}" in str(error.value)


def test_session_yaml_is_loaded_safely(tmp_path: Path) -> None:
    record_session(tmp_path / "s", sweeps=1)
    yaml_path = tmp_path / "s" / "session.yaml"
    yaml_path.write_text(yaml_path.read_text() + "evil: !!python/object/apply:os.getcwd []\n")
    with pytest.raises(SessionFormatError, match="session.yaml: file: expected valid YAML"):
        SessionReader(tmp_path / "s")


# --- reading images -------------------------------------------------------------------------


def test_a_netpbm_session_stores_pgm_and_ppm_that_standard_tools_read(tmp_path: Path) -> None:
    """Format 5: images as binary PGM (grey) and PPM (colour, written R G B), read back
    exactly by the reader and by Pillow; session.yaml says how they are stored."""
    cameras = (CameraSpec("cam0", 8, 6), CameraSpec("rgb", 8, 6, "BGR3"))
    grey = image_for(3)
    colour = np.dstack([image_for(4), image_for(5), image_for(6)])
    session = tmp_path / "s"
    with SessionWriter(session, rig_name="r", cameras=cameras, lasers=[0], images="netpbm") as w:
        assert w.images == "netpbm"
        first = w.write_frame(grey, **GOOD_FRAME)
        second = w.write_frame(colour, **{**GOOD_FRAME, "camera": "rgb"})
    assert (first.file, second.file) == ("cam0/000000.pgm", "rgb/000001.ppm")
    info = yaml.safe_load((session / "session.yaml").read_text())
    assert (info["format_version"], info["images"]) == (5, "netpbm")
    reader = SessionReader(session)
    assert reader.images == "netpbm"
    np.testing.assert_array_equal(reader.read_image(reader.frames[0]), grey)
    np.testing.assert_array_equal(reader.read_image(reader.frames[1]), colour)
    with Image.open(session / first.file) as pgm, Image.open(session / second.file) as ppm:
        assert (pgm.format, pgm.mode, ppm.format, ppm.mode) == ("PPM", "L", "PPM", "RGB")
        np.testing.assert_array_equal(np.asarray(pgm), grey)
        np.testing.assert_array_equal(np.asarray(ppm), colour[:, :, ::-1])


def test_a_png_session_says_nothing_of_its_images_and_keeps_its_version(tmp_path: Path) -> None:
    record_session(tmp_path / "s", sweeps=1)
    info = yaml.safe_load((tmp_path / "s" / "session.yaml").read_text())
    assert "images" not in info and info["format_version"] == 1
    assert SessionReader(tmp_path / "s").images == "png"


def test_a_resumed_netpbm_session_goes_on_in_netpbm(tmp_path: Path) -> None:
    session = tmp_path / "s"
    record_session(session, sweeps=1, close=False, images="netpbm")
    writer = SessionWriter.resume(session)
    record = writer.write_frame(image_for(9), **{**GOOD_FRAME, "sweep": 1})
    writer.close()
    assert record.file.endswith(".pgm")
    reader = SessionReader(session)
    np.testing.assert_array_equal(reader.read_image(reader.frames[-1]), image_for(9))


@pytest.mark.parametrize(
    ("version", "images"), [(4, "netpbm"), (5, "tiff"), (5, None)], ids=["old", "unknown", "none"]
)
def test_an_images_field_outside_format_5_or_of_no_known_kind_is_refused(
    tmp_path: Path, version: int, images: object
) -> None:
    session = tmp_path / "s"
    record_session(session, sweeps=1, images="netpbm")
    info = yaml.safe_load((session / "session.yaml").read_text())
    info.update(format_version=version, images=images)
    (session / "session.yaml").write_text(yaml.safe_dump(info))
    with pytest.raises(SessionFormatError, match=r"session.yaml: images: expected one of \("):
        SessionReader(session)


def test_the_writer_refuses_an_unknown_image_format(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="images must be one of"):
        SessionWriter(tmp_path / "s", rig_name="r", cameras=CAMERAS, lasers=[], images="jpeg")
    assert not (tmp_path / "s").exists()


def test_an_image_of_the_other_format_is_refused_naming_the_file(tmp_path: Path) -> None:
    png, netpbm = tmp_path / "png", tmp_path / "netpbm"
    record_session(png, sweeps=1)
    records = record_session(netpbm, sweeps=1, images="netpbm")
    os.replace(png / "cam0" / "000000.png", netpbm / records[0].file)
    reader = SessionReader(netpbm)
    with pytest.raises(
        SessionFormatError,
        match=rf"{netpbm / records[0].file}: image: expected a binary PGM file \(P5\)",
    ):
        reader.read_image(reader.frames[0])


def test_read_ahead_gives_each_groups_images_in_order_and_refusals_in_place(
    tmp_path: Path,
) -> None:
    session = tmp_path / "s"
    records = record_session(session, sweeps=3)
    (session / records[5].file).write_bytes(b"not a png")
    reader = SessionReader(session)
    groups = list(reader.sweeps().values())
    read = list(reader.read_ahead(groups))
    assert [list(images) for images in read] == [[f.seq for f in group] for group in groups]
    for group, images in zip(groups, read, strict=True):
        for frame in group:
            if frame.seq == 5:
                assert isinstance(images[5], SessionFormatError)
                assert str(session / frame.file) in str(images[5])
            else:
                np.testing.assert_array_equal(images[frame.seq], image_for(frame.seq))
    assert list(reader.read_ahead([])) == []


def test_read_image_names_the_file_on_failure(tmp_path: Path) -> None:
    session = tmp_path / "s"
    records = record_session(session, sweeps=1)
    reader = SessionReader(session)
    (session / records[0].file).unlink()
    with pytest.raises(SessionFormatError, match=f"{session / records[0].file}: image: expected"):
        reader.read_image(reader.frames[0])
    (session / records[1].file).write_bytes(b"not a png")
    with pytest.raises(
        SessionFormatError,
        match=rf"{session / records[1].file}: image: expected a PNG file \(images: png\), found 9",
    ):
        reader.read_image(reader.frames[1])
    (session / records[1].file).write_bytes(b"\x89PNG\r\n\x1a\n cut short")
    with pytest.raises(SessionFormatError, match=f"{session / records[1].file}: image: .*decode"):
        reader.read_image(reader.frames[1])
    other = tmp_path / "other"
    with SessionWriter(other, rig_name="r", cameras=[CameraSpec("cam0", 4, 4)], lasers=[]) as w:
        w.write_frame(np.zeros((4, 4), np.uint8), **GOOD_FRAME)
    os.replace(other / "cam0" / "000000.png", session / records[2].file)
    with pytest.raises(SessionFormatError, match=r"found uint8 of shape \(4, 4\)"):
        reader.read_image(reader.frames[2])


def test_unrepresentable_metadata_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    with pytest.raises(SessionFormatError, match="session.yaml: metadata: expected plain YAML"):
        SessionWriter(
            tmp_path / "s",
            rig_name="r",
            cameras=CAMERAS,
            lasers=LASERS,
            metadata={"gains": np.zeros(2)},
        )
    assert not (tmp_path / "s").exists()


def test_numpy_scalars_are_recorded_as_plain_numbers(tmp_path: Path) -> None:
    with SessionWriter(tmp_path / "s", rig_name="r", cameras=CAMERAS, lasers=LASERS) as writer:
        record = writer.write_frame(
            image_for(0),
            sweep=np.int64(3),
            camera="cam0",
            laser=np.int32(1),
            t_ns=np.int64(2**62),
            exposure_us=np.float32(0.1),
            pose=np.array(POSE, dtype=np.float32),
        )
    assert type(record.sweep) is int and type(record.t_ns) is int
    assert record.exposure_us == float(np.float32(0.1))
    assert SessionReader(tmp_path / "s").frames == (record,)


@pytest.mark.parametrize("name", ["frames.csv", "calibration/rig.yaml", "calibration", "cam0"])
def test_a_session_file_or_folder_linked_out_of_it_is_refused(tmp_path: Path, name: str) -> None:
    """A planted link would let a resume write, or a replay read, outside the session."""
    session = tmp_path / "s"
    record_session(session, sweeps=1)
    (session / "calibration" / "rig.yaml").write_text("name: r\n")
    outside = tmp_path / "elsewhere"
    os.replace(session / name, outside)
    (session / name).symlink_to(outside, target_is_directory=outside.is_dir())
    with pytest.raises(SessionFormatError) as error:
        SessionReader(session)
    assert f"{session / name}: file: expected a file inside the session folder" in str(error.value)
    assert f"a link to {outside}" in str(error.value)


def test_an_interrupt_right_after_a_row_is_appended_is_counted(tmp_path: Path, monkeypatch) -> None:
    """Ctrl-C between the row's append and its count: the aborted session's counts still
    agree with frames.csv."""
    session = tmp_path / "s"
    with SessionWriter(session, rig_name="r", cameras=CAMERAS, lasers=LASERS) as writer:
        writer.write_frame(image_for(0), **GOOD_FRAME)
        monkeypatch.setenv(KILL_AT, "row-appended:SIGINT")
        with pytest.raises(KeyboardInterrupt):
            writer.write_frame(image_for(1), **{**GOOD_FRAME, "laser": 0})
        monkeypatch.delenv(KILL_AT)
        writer.close("aborted")
    reader = SessionReader(session)
    assert len(reader) == 2 and reader.info["counts"]["frames"] == 2
    assert reader.info["counts"]["per_camera"] == {"cam0": 2, "cam1": 0}
    assert not any("counts" in warning for warning in reader.warnings)


# --- fuzzing the reader -------------------------------------------------------------------


@functools.cache
def _template_session() -> Path:
    """A small recorded session to damage (made once, never written to)."""
    folder = Path(tempfile.mkdtemp(prefix="stripescan-fuzz-"))
    record_session(folder / "s", sweeps=1)
    return folder / "s"


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    name=st.sampled_from(["frames.csv", "session.yaml"]),
    edits=st.lists(st.tuples(st.floats(0.0, 1.0), st.binary(max_size=12)), min_size=1, max_size=4),
)
def test_a_damaged_session_is_read_or_refused_by_name(name: str, edits) -> None:
    """Bytes of frames.csv or session.yaml replaced at random: the reader serves the session
    or raises SessionFormatError naming the file; nothing else escapes it. 15,000 examples
    run once found nothing more; 300 run in make test."""
    with tempfile.TemporaryDirectory() as folder:
        session = Path(folder) / "s"
        shutil.copytree(_template_session(), session)
        data = bytearray((session / name).read_bytes())
        for where, replacement in edits:
            start = int(where * len(data))
            data[start : start + len(replacement)] = replacement
        (session / name).write_bytes(bytes(data))
        try:
            reader = SessionReader(session)
            for frame in reader.frames[:2]:  # a row may now name an image that is not there
                reader.read_image(frame)
        except SessionFormatError as error:
            assert str(session) in str(error)
