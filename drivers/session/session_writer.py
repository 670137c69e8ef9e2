"""Write a recorded session so that a crash at any instant leaves a readable folder.

A new session is built in a hidden staging folder beside its path and renamed into place
whole (``stripescan.utils.staged_folders``), so a kill while it is created leaves nothing a
user must clear by hand.

Crash-safety order per frame: the image goes to a hidden temporary name, is fsync'd and renamed
to its final name, the folder is fsync'd (``stripescan.utils.atomic_files``), and only then is
its frames.csv row appended, flushed and fsync'd. So every row names a whole image, even after a
power cut. Measured on the development machine (ext4 on a virtual disk, ``make bench``,
``benchmarks/bench_frames_in.py``), a 640x480 frame costs about 7 ms in all as PNG, 5.5 ms
of it the encoding, and 1.2-1.4 ms as Netpbm, nearly all of it the fsyncs: about 140-150 and
700-800 frames/s, 2.3-2.5 and 12-13.6 times what two cameras at 30 frames/s need. The fsyncs
are therefore kept per frame rather than deferred to close.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import os
import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, TextIO

import cv2
import numpy as np
import yaml

from stripescan.drivers.image_storage import IMAGE_FORMATS, image_suffix
from stripescan.drivers.session.session_format import (
    CALIBRATION_DIR,
    FRAMES_CSV,
    SESSION_YAML,
    SOURCE_KEYS,
    TRUTH_DIR,
    CameraSpec,
    FrameRecord,
    check_image,
    encode_float,
    format_error,
    format_version_of,
    frames_columns,
    laser_problem,
    pose_problem,
    source_problem,
)
from stripescan.drivers.session.session_reader import SessionReader
from stripescan.utils.atomic_files import sync_folder, write_bytes_atomic
from stripescan.utils.fault_points import reached
from stripescan.utils.staged_folders import remove_stale, staging_folder
from stripescan.utils.validation import is_int, is_positive_finite

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)

# Sensor noise makes deflate's string matching useless: Huffman-only coding is smaller on these
# images (85 KB against 98 KB for a noisy 640x480 stripe frame) and 30x faster (9 ms, not 270).
_PNG_PARAMS = [
    cv2.IMWRITE_PNG_COMPRESSION,
    9,
    cv2.IMWRITE_PNG_STRATEGY,
    cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
]


class SessionWriter:
    """Record frames into a new session folder (mm, s; timestamps in ns).

    ``path`` must not exist or be an empty folder: nothing is ever overwritten. The session
    appears there whole, with ``calibration`` (called with its calibration folder, to write
    the rig's files) already in it. Use as a context manager; leaving the block by an
    exception (KeyboardInterrupt too) closes the session as "aborted", leaving it normally as
    "complete". With ``realtime`` every frame may carry its CLOCK_REALTIME stamp (format 3);
    without, none does. With ``lasers_together`` frames may be taken with every laser on
    together (laser -2, format 4, whose frames may carry the stamp too). ``images`` is how the
    images are stored: ``"png"``, or ``"netpbm"`` (PGM and PPM, format 5), five times the disk
    and a twentieth of the time to read and decode (``drivers.image_storage``). Not thread-safe:
    write from one thread.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        rig_name: str,
        cameras: Sequence[CameraSpec],
        lasers: Sequence[int],
        software_version: str | None = None,
        metadata: Mapping | None = None,
        source: Mapping | None = None,
        calibration: Callable[[Path], object] | None = None,
        realtime: bool = False,
        lasers_together: bool = False,
        images: str = "png",
    ) -> None:
        self.path = Path(path)
        if images not in IMAGE_FORMATS:
            raise ValueError(f"images must be one of {IMAGE_FORMATS}, not {images!r}")
        self._cameras = {camera.id: camera for camera in cameras}
        self._lasers = tuple(lasers)
        _check_setup(self.path, rig_name, cameras, self._lasers)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise FileExistsError(
                f"{self.path}: a session is only written into a new or empty folder, "
                "and this path exists and is not an empty folder"
            )
        self._info: dict = {
            "format_version": format_version_of(
                cameras, realtime=realtime, lasers_together=lasers_together, images=images
            ),
            "rig": {"name": rig_name},
            "cameras": [_camera_entry(camera) for camera in cameras],
            "lasers": [int(laser) for laser in self._lasers],
            "status": "recording",
            "counts": {},  # filled in by _set_counts; placed here for the file's reading order
            "software_version": (
                _installed_version() if software_version is None else software_version
            ),
            "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds"),
        }
        if images != "png":  # PNG is what sessions before format 5 hold, unsaid
            self._info["images"] = images
        if metadata is not None:
            self._info["metadata"] = dict(metadata)
        if source is not None:
            self._info["source"] = _source_entry(source)
        self._start_counting(())
        # Fail on unrepresentable metadata before anything is on disk.
        session_text = _dump_yaml(self._info, self.path / SESSION_YAML)
        self.calibration_dir = self.path / CALIBRATION_DIR
        self._create(session_text, calibration)
        self._csv = _open_rows(self.path / FRAMES_CSV)

    @property
    def _version(self) -> int:
        """The session's format version, which says what its frames may hold."""
        return self._info["format_version"]

    @property
    def images(self) -> str:
        """How the session stores its images: "png" or "netpbm"."""
        return self._info.get("images", "png")

    @property
    def _realtime(self) -> bool:
        """Whether the session's frames may carry a CLOCK_REALTIME stamp."""
        return "t_realtime_ns" in frames_columns(self._version)

    def _create(self, session_text: str, calibration: Callable[[Path], object] | None) -> None:
        """Build the session's first files in a staging folder beside it and rename that into
        place: a session appears whole (frames.csv's header, the folders, the calibration,
        session.yaml) or not at all, and the next writer removes what a killed one left."""
        remove_stale(self.path)
        staging = staging_folder(self.path)
        try:
            with open(staging / FRAMES_CSV, "x", encoding="utf-8", newline="") as csv:
                header = ",".join(frames_columns(self._version))
                csv.write(header + "\n")
                csv.flush()
                os.fsync(csv.fileno())
            (staging / CALIBRATION_DIR).mkdir()
            for camera_id in self._cameras:
                (staging / camera_id).mkdir()
            if calibration is not None:
                calibration(staging / CALIBRATION_DIR)
            write_bytes_atomic(staging / SESSION_YAML, session_text.encode("utf-8"))
            reached("session-staged")
            try:
                # Onto nothing or an empty folder only: a writer that raced us there wins.
                os.rename(staging, self.path)
            except OSError as error:
                raise FileExistsError(
                    f"{self.path}: another session appeared there while this one was created"
                ) from error
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        sync_folder(self.path.parent)

    @classmethod
    def resume(cls, path: str | os.PathLike[str]) -> SessionWriter:
        """Reopen a session that was cut off ("recording" or "aborted") to append more frames.

        What the reader drops from a crash — a torn last frames.csv row, or a last row whose
        image never arrived — is cut from frames.csv, so the next frame takes that row's place
        (and its sequence number). Numbering of seq continues; the caller decides which sweep
        and laser come next (``recorded`` holds what is there). A complete session is refused:
        it was closed on purpose.
        """
        reader = SessionReader(path)
        if reader.status == "complete":
            raise format_error(
                reader.path / SESSION_YAML,
                "status",
                "'recording' or 'aborted' (a session that was cut off)",
                "'complete': the session was closed normally and is not resumed",
            )
        writer = cls.__new__(cls)
        writer.path = reader.path
        writer._cameras = {camera.id: camera for camera in reader.cameras}
        writer._lasers = reader.lasers
        writer._info = dict(reader.info)
        writer._info["status"] = "recording"
        stamp = datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds")
        writer._info["resumed"] = [*writer._info.get("resumed", []), stamp]
        writer._start_counting(reader.frames)
        _truncate_after_rows(reader.path / FRAMES_CSV, len(reader.frames))
        writer._csv = _open_rows(reader.path / FRAMES_CSV)
        writer.calibration_dir = reader.path / CALIBRATION_DIR
        text = _dump_yaml(writer._info, writer.path / SESSION_YAML)
        write_bytes_atomic(writer.path / SESSION_YAML, text.encode("utf-8"))
        return writer

    @property
    def cameras(self) -> tuple[CameraSpec, ...]:
        """The cameras of the session, as recorded in session.yaml."""
        return tuple(self._cameras.values())

    @property
    def lasers(self) -> tuple[int, ...]:
        """The laser indices of the session."""
        return self._lasers

    @property
    def recorded(self) -> frozenset[tuple[int, str, int]]:
        """(sweep, camera, laser) of every frame written so far, resumed ones included."""
        return frozenset(self._taken)

    @property
    def truth_dir(self) -> Path:
        """SESSION/truth, created on first access (simulated sessions only)."""
        truth = self.path / TRUTH_DIR
        truth.mkdir(exist_ok=True)
        return truth

    def write_frame(
        self,
        image: np.ndarray,
        *,
        sweep: int,
        camera: str,
        laser: int,
        t_ns: int,
        exposure_us: float,
        pose: Sequence[float],
        t_realtime_ns: int | None = None,
    ) -> FrameRecord:
        """Store one 8-bit HxW image and its row; return the row as recorded.

        ``t_ns`` is the capture time (ns), ``t_realtime_ns`` the same instant on CLOCK_REALTIME
        (ns; only in a ``realtime`` session, where None leaves it unknown), ``exposure_us`` the
        exposure (µs), ``laser`` -1 for the ambient frame, ``pose`` T_world_flange as x y z
        (mm) qx qy qz qw.
        """
        if self._closed:
            raise ValueError(f"{self.path}: the session is closed; no more frames can be written")
        pose = tuple(pose)
        spec = self._cameras.get(camera)  # an unknown camera is refused below, named as grey
        suffix = image_suffix(self.images, spec is not None and spec.colour)
        file = f"{camera}/{self._seq:06d}{suffix}"
        self._check_frame(
            image,
            file,
            sweep=sweep,
            camera=camera,
            laser=laser,
            t_ns=t_ns,
            exposure_us=exposure_us,
            pose=pose,
            t_realtime_ns=t_realtime_ns,
        )
        record = FrameRecord(
            seq=self._seq,
            sweep=int(sweep),
            t_ns=int(t_ns),
            camera=camera,
            laser=int(laser),
            exposure_us=float(exposure_us),
            pose=tuple(float(v) for v in pose),
            file=file,
            t_realtime_ns=None if t_realtime_ns is None else int(t_realtime_ns),
        )
        params = _PNG_PARAMS if suffix == ".png" else []
        ok, encoded = cv2.imencode(suffix, np.ascontiguousarray(image), params)
        if not ok:
            raise OSError(f"{self.path / file}: OpenCV could not encode the image as {suffix}")
        write_bytes_atomic(self.path / file, encoded.tobytes())
        # Should a signal land between the append and the count, close() finds the row.
        self._pending = record
        self._append_line(_csv_row(record, self._realtime))
        reached("row-appended")
        self._count(record)
        self._pending = None
        return record

    def set_clocks(self, clocks: Mapping[str, Any]) -> None:
        """Record how the session's clocks relate (session.yaml's ``clocks``: plain YAML
        values, e.g. a pose source's offset to the frame clock in ns) and write it now."""
        if self._closed:
            raise ValueError(f"{self.path}: the session is closed")
        self._info["clocks"] = dict(clocks)
        text = _dump_yaml(self._info, self.path / SESSION_YAML)
        write_bytes_atomic(self.path / SESSION_YAML, text.encode("utf-8"))

    def close(self, status: str = "complete") -> None:
        """Write the final status ("complete" or "aborted") and counts; later calls do nothing."""
        if status not in ("complete", "aborted"):
            raise format_error(
                self.path / SESSION_YAML, "status", "'complete' or 'aborted'", repr(status)
            )
        if self._closed:
            return
        self._closed = True
        self._csv.close()  # every row was already flushed and fsync'd as it was written
        if self._pending is not None and self._landed(self._pending):
            self._count(self._pending)
        self._info["status"] = status
        self._set_counts()
        text = _dump_yaml(self._info, self.path / SESSION_YAML)
        write_bytes_atomic(self.path / SESSION_YAML, text.encode("utf-8"))

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close("complete")
            return
        try:
            self.close("aborted")
        except OSError:
            # The disk that failed the frame may fail the status too: the session then stays
            # "recording", which readers take as cut off and --resume continues, and the
            # error that stopped the recording is the one to report.
            pass

    def _check_frame(
        self,
        image: np.ndarray,
        file: str,
        *,
        sweep: int,
        camera: str,
        laser: int,
        t_ns: int,
        exposure_us: float,
        pose: Sequence[float],
        t_realtime_ns: int | None,
    ) -> None:
        """Refuse a frame that the reader would refuse, before anything is written."""
        where = self.path / file
        if camera not in self._cameras:
            raise format_error(where, "camera", f"one of {tuple(self._cameras)}", repr(camera))
        spec = self._cameras[camera]
        image = np.asarray(image)
        check_image(where, image, spec)
        if not is_int(sweep) or sweep < 0:
            raise format_error(where, "sweep", "an integer >= 0", repr(sweep))
        expected = laser_problem(laser, self._version, self._lasers)
        if expected is not None:
            raise format_error(where, "laser", expected, repr(laser))
        if (sweep, camera, laser) in self._taken:
            raise format_error(
                where,
                "laser",
                f"one frame per camera and laser in sweep {sweep}",
                f"a second frame for camera {camera!r}, laser {laser}",
            )
        if not is_int(t_ns):
            raise format_error(where, "t_ns", "an integer (ns)", repr(t_ns))
        if t_realtime_ns is not None and not (self._realtime and is_int(t_realtime_ns)):
            expected = (
                "an integer (ns) or None"
                if self._realtime
                else "None: the session was created without realtime stamps"
            )
            raise format_error(where, "t_realtime_ns", expected, repr(t_realtime_ns))
        if not is_positive_finite(exposure_us):
            raise format_error(
                where, "exposure_us", "a positive finite number (µs)", repr(exposure_us)
            )
        problem = pose_problem(pose)
        if problem is not None:
            raise format_error(where, "pose", *problem)

    def _append_line(self, line: str) -> None:
        # One write call per row, so a crash leaves at most one torn row, at the end, without
        # its newline; the reader recognises and drops it.
        self._csv.write(line + "\n")
        self._csv.flush()
        os.fsync(self._csv.fileno())

    def _start_counting(self, frames: Sequence[FrameRecord]) -> None:
        """Set the running counts from the frames already in the session (none when new)."""
        self._seq = 0
        # (sweep, camera, laser) already written: the format allows one frame for each.
        self._taken: set[tuple[int, str, int]] = set()
        for frame in frames:
            self._count(frame)
        self._pending: FrameRecord | None = None
        self._closed = False
        self._set_counts()

    def _count(self, record: FrameRecord) -> None:
        """Count a written row; counting one twice changes nothing."""
        self._seq = max(self._seq, record.seq + 1)
        self._taken.add((record.sweep, record.camera, record.laser))

    def _landed(self, record: FrameRecord) -> bool:
        """Whether ``record``'s row is frames.csv's last line."""
        row = (_csv_row(record, self._realtime) + "\n").encode("utf-8")
        with open(self.path / FRAMES_CSV, "rb") as handle:
            handle.seek(max(0, handle.seek(0, os.SEEK_END) - len(row)))
            return handle.read() == row

    def _set_counts(self) -> None:
        per_camera = dict.fromkeys(self._cameras, 0)
        for _, camera, _ in self._taken:
            per_camera[camera] += 1
        self._info["counts"] = {
            "frames": self._seq,
            "sweeps": len({sweep for sweep, _, _ in self._taken}),
            "per_camera": per_camera,
        }


def _check_setup(
    path: Path, rig_name: str, cameras: Sequence[CameraSpec], lasers: tuple[int, ...]
) -> None:
    where = f"session {path}"
    if not isinstance(rig_name, str) or not rig_name:
        raise format_error(where, "rig_name", "a non-empty string", repr(rig_name))
    ids = [camera.id for camera in cameras]
    if not ids or len(set(ids)) != len(ids):
        raise format_error(where, "cameras", "one or more cameras with distinct ids", repr(ids))
    if any(not is_int(laser) or laser < 0 for laser in lasers) or len(set(lasers)) != len(lasers):
        raise format_error(where, "lasers", "distinct integers >= 0", repr(lasers))


def _source_entry(source: Mapping) -> dict:
    problem = source_problem(source)
    if problem is not None:
        raise format_error("source", *problem)
    return {key: source[key] for key in SOURCE_KEYS}


def _camera_entry(camera: CameraSpec) -> dict:
    return {
        "id": camera.id,
        "width": int(camera.width),
        "height": int(camera.height),
        "pixel_format": camera.pixel_format,
        "exposure_us": float(camera.exposure_us),
    }


def _csv_row(record: FrameRecord, realtime: bool) -> str:
    """The frames.csv line of ``record``, with its t_realtime_ns column when ``realtime``."""
    fields = [str(record.seq), str(record.sweep), str(record.t_ns)]
    if realtime:
        fields.append("" if record.t_realtime_ns is None else str(record.t_realtime_ns))
    fields += [record.camera, str(record.laser), encode_float(record.exposure_us)]
    fields += [encode_float(v) for v in record.pose]
    fields.append(record.file)
    return ",".join(fields)


def _dump_yaml(info: dict, where: Path) -> str:
    try:
        return yaml.safe_dump(info, sort_keys=False, allow_unicode=True)
    except yaml.YAMLError as error:
        raise format_error(
            where,
            "metadata",
            "plain YAML values (str, int, float, bool, None, lists, mappings)",
            str(error),
        ) from error


def _installed_version() -> str:
    try:
        return importlib.metadata.version("stripescan")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _truncate_after_rows(csv_path: Path, rows: int) -> None:
    """Cut frames.csv after its header and first ``rows`` rows (a torn or orphan tail)."""
    data = csv_path.read_bytes()
    end = 0
    for _ in range(rows + 1):
        end = data.index(b"\n", end) + 1
    if end < len(data):
        fd = os.open(csv_path, os.O_WRONLY | _NOFOLLOW)
        try:
            os.ftruncate(fd, end)
            os.fsync(fd)
        finally:
            os.close(fd)


def _open_rows(csv_path: Path) -> TextIO:
    """frames.csv opened to append rows, never through a link planted in its place."""
    fd = os.open(csv_path, os.O_WRONLY | os.O_APPEND | _NOFOLLOW)
    return os.fdopen(fd, "a", encoding="utf-8", newline="")
