"""Read a recorded session, including one cut off by a crash, and say what was wrong with it.

What a crash of our writer can leave — a torn last frames.csv row, a hidden temporary image, a
session.yaml still saying "recording" — is accepted with a warning. Anything a crash cannot
explain (a bad row in the middle, a path leaving the session) is a SessionFormatError.
"""

from __future__ import annotations

import math
import os
import re
import threading
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path, PurePosixPath

import cv2
import numpy as np
import yaml

from stripescan.drivers.image_storage import IMAGE_FORMATS, image_description, is_image_file
from stripescan.drivers.session.session_format import (
    CALIBRATION_DIR,
    FORMAT_VERSION,
    FRAMES_CSV,
    NETPBM_FORMAT_VERSION,
    POSE_COLUMNS,
    SESSION_YAML,
    STATUSES,
    TRUTH_DIR,
    CameraSpec,
    FrameRecord,
    SessionFormatError,
    check_image,
    format_error,
    frames_columns,
    laser_problem,
    pose_problem,
    source_problem,
)
from stripescan.utils.atomic_files import TMP_SUFFIX
from stripescan.utils.validation import is_int

_INT_TEXT = re.compile(r"-?[0-9]+")
_INT_COLUMNS = ("seq", "sweep", "t_ns", "laser")
_CAMERA_KEYS = ("id", "width", "height", "pixel_format", "exposure_us")


class _Unparsable(Exception):
    """A frames.csv line that is not a row at all: what a write cut short would leave."""

    def __init__(self, field: str, expected: str, found: str) -> None:
        super().__init__(field, expected, found)
        self.field, self.expected, self.found = field, expected, found


class SessionReader:
    """A recorded session opened for reading (mm, s; timestamps in ns).

    ``complete`` is True only when session.yaml says "complete" and frames.csv holds exactly the
    frames it counts. ``warnings`` lists what was tolerated (torn last row, stale temporary
    files, a missing final status).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._root = self.path.resolve()
        self.calibration_dir = self.path / CALIBRATION_DIR
        self.truth_dir = self.path / TRUTH_DIR
        warnings: list[str] = []
        self._check_no_link_out()

        self.info = _load_info(self.path / SESSION_YAML)
        self.status: str = self.info["status"]
        self.rig_name: str = self.info["rig"]["name"]
        self.cameras = _cameras(self.info, self.path / SESSION_YAML)
        self.lasers: tuple[int, ...] = tuple(self.info["lasers"])
        #: How the images are stored: "png" or "netpbm" (session.yaml's images, from version 5).
        self.images: str = self.info.get("images", "png")
        #: Where an imported session's frames came from (importer, from, lossy), or None.
        self.source: dict | None = self.info.get("source")
        #: How the session's clocks relate, as the recorder measured them, or None.
        self.clocks: dict | None = self.info.get("clocks")
        self._camera = {camera.id: camera for camera in self.cameras}

        self.frames = self._load_frames(warnings)
        warnings += self._stale_temporaries()
        if self.status == "recording":
            warnings.append(f"{SESSION_YAML} status is 'recording': the session was cut off")
        elif self.status == "aborted":
            warnings.append(f"{SESSION_YAML} status is 'aborted': the recording was stopped early")
        counted = self.info["counts"]["frames"]
        # While recording the counts are those of the opening (zero); only a closed session's
        # counts can be compared with the rows.
        counts_agree = self.status == "recording" or counted == len(self.frames)
        if not counts_agree:
            warnings.append(
                f"{SESSION_YAML} counts {counted} frames but {FRAMES_CSV} serves {len(self.frames)}"
            )
        images_missing = any("is missing" in warning for warning in warnings)
        self.complete = self.status == "complete" and counts_agree and not images_missing
        self.warnings = tuple(warnings)

    def read_image(self, frame: FrameRecord) -> np.ndarray:
        """The frame's image as uint8 HxW (HxWx3, B G R, for a colour camera), checked against
        its camera's size."""
        path = self.path / frame.file
        spec = self._camera.get(frame.camera)
        if spec is None:
            raise format_error(path, "camera", f"one of {tuple(self._camera)}", repr(frame.camera))
        try:
            data = _read_into_buffer(path)
        except OSError as error:
            raise format_error(path, "image", "a readable image file", error.strerror) from error
        expected = image_description(self.images, spec.colour)
        if not is_image_file(data, self.images, spec.colour):
            raise format_error(path, "image", expected, f"{len(data)} bytes that do not start so")
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise format_error(path, "image", expected, f"{len(data)} bytes OpenCV cannot decode")
        check_image(path, image, spec)
        return image

    def read_ahead(
        self, groups: Iterable[Sequence[FrameRecord]]
    ) -> Iterator[dict[int, np.ndarray | SessionFormatError]]:
        """Per group of frames (e.g. a sweep), each frame's image by seq, or the
        SessionFormatError that refused it; the next group is read and decoded in a
        background thread while the caller works on this one.

        OpenCV decodes without the GIL, so on two cores decoding is hidden behind what the
        caller computes; at most one group is held ahead.
        """

        def read(group: Sequence[FrameRecord]) -> dict[int, np.ndarray | SessionFormatError]:
            images: dict[int, np.ndarray | SessionFormatError] = {}
            for frame in group:
                try:
                    images[frame.seq] = self.read_image(frame)
                except SessionFormatError as error:
                    images[frame.seq] = error
            return images

        with ThreadPoolExecutor(1, thread_name_prefix="session-read-ahead") as pool:
            ahead = None
            for group in groups:
                upcoming = pool.submit(read, group)
                if ahead is not None:
                    yield ahead.result()
                ahead = upcoming
            if ahead is not None:
                yield ahead.result()

    def sweeps(self) -> dict[int, tuple[FrameRecord, ...]]:
        """The frames grouped by sweep, in sweep order; each group in seq (write) order."""
        groups: dict[int, list[FrameRecord]] = {}
        for frame in self.frames:
            groups.setdefault(frame.sweep, []).append(frame)
        return {sweep: tuple(groups[sweep]) for sweep in sorted(groups)}

    def __len__(self) -> int:
        return len(self.frames)

    def __iter__(self) -> Iterator[FrameRecord]:
        return iter(self.frames)

    def _load_frames(self, warnings: list[str]) -> tuple[FrameRecord, ...]:
        csv_path = self.path / FRAMES_CSV
        try:
            data = csv_path.read_bytes()
        except OSError as error:
            raise format_error(csv_path, "file", "a frames table", error.strerror) from error
        lines = data.split(b"\n")
        # A whole file ends with a line end, leaving an empty last piece; anything else there is
        # a row whose write was cut short.
        tail = lines.pop()
        columns = frames_columns(self.info["format_version"])
        header = ",".join(columns)
        if not lines or lines[0] != header.encode():
            found = repr(lines[0].decode("utf-8", "replace") if lines else tail)
            raise format_error(f"{csv_path} line 1", "header", repr(header), found)
        if tail:
            warnings.append(
                f"{FRAMES_CSV} line {len(lines) + 1}: torn last row ignored (no line end)"
            )

        # Rows are never skipped in the middle, so record i always comes from line i + 2.
        records: list[FrameRecord] = []
        taken: set[tuple[int, str, int]] = set()  # (sweep, camera, laser) already read
        for number, line in enumerate(lines[1:], start=2):
            where = f"{csv_path} line {number}"
            try:
                record = _parse_row(line, columns)
            except _Unparsable as error:
                if number < len(lines) or tail:
                    raise format_error(where, error.field, error.expected, error.found) from None
                warnings.append(
                    f"{FRAMES_CSV} line {number}: torn last row ignored "
                    f"({error.field}: expected {error.expected}, found {error.found})"
                )
                break
            self._check_record(record, where, records[-1].seq if records else None)
            key = (record.sweep, record.camera, record.laser)
            if key in taken:
                raise format_error(
                    where,
                    "laser",
                    f"one frame per camera and laser in sweep {record.sweep}",
                    f"a second frame for camera {record.camera!r}, laser {record.laser}",
                )
            taken.add(key)
            records.append(record)

        # A lost image in the middle is kept as a row, so replay can go on without it and say
        # which frame is missing: read_image refuses it, naming the file.
        for index, record in enumerate(records[:-1]):
            if not (self.path / record.file).is_file():
                warnings.append(f"{FRAMES_CSV} line {index + 2}: image {record.file!r} is missing")
        # Only the last row can name an image that never arrived, e.g. a copy cut short.
        if records and not (self.path / records[-1].file).is_file():
            warnings.append(
                f"{FRAMES_CSV} line {len(records) + 1}: last row ignored, "
                f"its image {records[-1].file!r} is missing"
            )
            records.pop()
        return tuple(records)

    def _check_record(self, record: FrameRecord, where: str, previous_seq: int | None) -> None:
        """Refuse a parsable row that no writer of this format could have written."""
        if record.seq < 0 or (previous_seq is not None and record.seq <= previous_seq):
            expected = "an integer >= 0" if previous_seq is None else f"more than {previous_seq}"
            raise format_error(where, "seq", expected, repr(record.seq))
        if record.sweep < 0:
            raise format_error(where, "sweep", "an integer >= 0", repr(record.sweep))
        if record.camera not in self._camera:
            raise format_error(
                where, "camera", f"one of {tuple(self._camera)}", repr(record.camera)
            )
        expected = laser_problem(record.laser, self.info["format_version"], self.lasers)
        if expected is not None:
            raise format_error(where, "laser", expected, repr(record.laser))
        if record.exposure_us <= 0:
            raise format_error(
                where, "exposure_us", "a positive number (µs)", repr(record.exposure_us)
            )
        problem = pose_problem(record.pose)
        if problem is not None:
            raise format_error(where, "pose", *problem)
        self._check_path(record.file, where)

    def _check_path(self, file: str, where: str) -> None:
        """Keep every image path inside the session folder, symlinks resolved."""
        expected = "a relative posix path inside the session folder"
        posix = PurePosixPath(file)
        if "\0" in file:
            raise format_error(where, "file", f"{expected} (no NUL byte)", repr(file))
        if not file or "\\" in file or posix.is_absolute() or re.match(r"[A-Za-z]:", file):
            raise format_error(where, "file", expected, repr(file))
        if ".." in posix.parts:
            raise format_error(where, "file", f"{expected} (no '..')", repr(file))
        resolved = (self.path / file).resolve()
        if not resolved.is_relative_to(self._root):
            raise format_error(where, "file", expected, f"{file!r}, which resolves to {resolved}")

    def _check_no_link_out(self) -> None:
        """Refuse a session whose own files or folders (session.yaml, frames.csv, the camera
        folders, the calibration folder and every file in it) are links leading out of it: a
        resumed recording writes there, and a replay reads the calibration from there. The
        frames' images are checked row by row (``_check_path``)."""
        if not self.path.is_dir():
            return  # _load_info says what is missing
        entries = [entry for entry in self.path.iterdir() if entry.name != TRUTH_DIR]
        if self.calibration_dir.is_dir():
            entries += list(self.calibration_dir.iterdir())
        for entry in entries:
            resolved = entry.resolve()
            if not resolved.is_relative_to(self._root):
                raise format_error(
                    entry,
                    "file",
                    "a file inside the session folder",
                    f"a link to {resolved}, outside it",
                )

    def _stale_temporaries(self) -> list[str]:
        folders = [self.path] + [self.path / camera.id for camera in self.cameras]
        return [
            f"{stale.relative_to(self.path).as_posix()}: stale temporary file ignored "
            "(a write was cut off)"
            for folder in folders
            if folder.is_dir()
            for stale in sorted(folder.glob(f"*{TMP_SUFFIX}"))
        ]


_buffers = threading.local()


def _read_into_buffer(path: Path) -> memoryview:
    """The file's bytes, read into this thread's buffer and valid until its next call.

    A new bytes object per 300 kB frame made glibc hand the heap's top back to the system and
    fault it in again every frame: 0.5 ms of a 0.56 ms Netpbm frame's read and decode.
    """
    with open(path, "rb", buffering=0) as file:
        size = os.fstat(file.fileno()).st_size
        buffer = getattr(_buffers, "data", None)
        if buffer is None or len(buffer) < size:
            buffer = _buffers.data = bytearray(size)
        read = file.readinto(buffer)
    return memoryview(buffer)[:read]


def _parse_row(line: bytes, columns: tuple[str, ...]) -> FrameRecord:
    """One frames.csv line (of these ``columns``) as a record; raise _Unparsable naming the
    first bad field. An empty t_realtime_ns is a frame without one (a playback of an older
    recording)."""
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError:
        raise _Unparsable("row", "UTF-8 text", repr(line)) from None
    fields = text.split(",")
    if len(fields) != len(columns):
        expected = f"{len(columns)} comma-separated fields ({','.join(columns)})"
        raise _Unparsable("row", expected, f"{len(fields)} fields")
    row = dict(zip(columns, fields, strict=True))
    ints = {}
    for name in _INT_COLUMNS:
        if not _INT_TEXT.fullmatch(row[name]):
            raise _Unparsable(name, "an integer", repr(row[name]))
        ints[name] = int(row[name])
    realtime = row.get("t_realtime_ns", "")
    if realtime and not _INT_TEXT.fullmatch(realtime):
        raise _Unparsable("t_realtime_ns", "an integer (ns) or nothing", repr(realtime))
    floats = {}
    for name in ("exposure_us", *POSE_COLUMNS):
        try:
            floats[name] = float(row[name])
        except ValueError:
            raise _Unparsable(name, "a number", repr(row[name])) from None
        if not math.isfinite(floats[name]):
            raise _Unparsable(name, "a finite number", repr(row[name]))
    return FrameRecord(
        seq=ints["seq"],
        sweep=ints["sweep"],
        t_ns=ints["t_ns"],
        camera=row["camera"],
        laser=ints["laser"],
        exposure_us=floats["exposure_us"],
        pose=tuple(floats[name] for name in POSE_COLUMNS),
        file=row["file"],
        t_realtime_ns=int(realtime) if realtime else None,
    )


def _load_info(path: Path) -> dict:
    """session.yaml, parsed with safe_load and checked field by field."""
    try:
        info = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise format_error(path, "file", "the session description", error.strerror) from error
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        raise format_error(path, "file", "valid YAML", str(error)) from error
    if not isinstance(info, dict):
        raise format_error(path, "file", "a mapping", type(info).__name__)
    _check_version(info, path)
    if "source" in info and (problem := source_problem(info["source"])) is not None:
        raise format_error(path, *problem)
    if "images" in info and (
        info["images"] not in IMAGE_FORMATS or info["format_version"] < NETPBM_FORMAT_VERSION
    ):
        expected = f"one of {IMAGE_FORMATS}, in a format {NETPBM_FORMAT_VERSION} session or later"
        raise format_error(path, "images", expected, repr(info["images"]))
    if "clocks" in info and not isinstance(info["clocks"], dict):
        raise format_error(path, "clocks", "a mapping", repr(info["clocks"]))
    rig = info.get("rig")
    if not isinstance(rig, dict) or not isinstance(rig.get("name"), str) or not rig["name"]:
        raise format_error(path, "rig", "a mapping with a non-empty 'name'", repr(rig))
    lasers = info.get("lasers")
    if (
        not isinstance(lasers, list)
        or any(not is_int(laser) or laser < 0 for laser in lasers)
        or len(set(lasers)) != len(lasers)
    ):
        raise format_error(path, "lasers", "a list of distinct integers >= 0", repr(lasers))
    if info.get("status") not in STATUSES:
        raise format_error(path, "status", f"one of {STATUSES}", repr(info.get("status")))
    counts = info.get("counts")
    if not isinstance(counts, dict) or not is_int(counts.get("frames")) or counts["frames"] < 0:
        raise format_error(path, "counts", "a mapping with 'frames' >= 0", repr(counts))
    return info


def _check_version(info: dict, path: Path) -> None:
    readable = f"an integer from 1 to {FORMAT_VERSION} (the versions this software reads)"
    if "format_version" not in info:
        raise format_error(path, "format_version", readable, "no format_version field")
    version = info["format_version"]
    if not is_int(version) or version < 1:
        raise format_error(path, "format_version", readable, repr(version))
    if version > FORMAT_VERSION:
        raise format_error(
            path,
            "format_version",
            f"{readable}; a newer stripescan is needed",
            repr(version),
        )


def _cameras(info: dict, path: Path) -> tuple[CameraSpec, ...]:
    entries = info.get("cameras")
    if not isinstance(entries, list) or not entries:
        raise format_error(path, "cameras", "a non-empty list of cameras", repr(entries))
    cameras = []
    for index, entry in enumerate(entries):
        field = f"cameras[{index}]"
        if not isinstance(entry, dict):
            raise format_error(path, field, "a mapping", repr(entry))
        missing = [key for key in _CAMERA_KEYS if key not in entry]
        if missing:
            raise format_error(path, field, ", ".join(_CAMERA_KEYS), f"no {', '.join(missing)}")
        try:
            cameras.append(CameraSpec(**{key: entry[key] for key in _CAMERA_KEYS}))
        except SessionFormatError as error:
            raise format_error(
                f"{path}: {field}: {error.path}", error.field, error.expected, error.got
            ) from None
    ids = [camera.id for camera in cameras]
    if len(set(ids)) != len(ids):
        raise format_error(path, "cameras", "distinct camera ids", repr(ids))
    return tuple(cameras)
