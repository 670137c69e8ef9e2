"""The rig file of a scanning session: which devices to open, how to sweep, where poses come from.

Paths inside the file are relative to the file's folder. Layout (times in ms, exposures in µs)::

    format_version: 1
    name: hand-scanner-1            # recorded as the session's rig name
    calibration: calibration/rig.yaml   # copied into every session it records
    lasers: [0, 1, 2]               # switched in this order in every sweep
    cameras:
    - id: cam0
      backend: v4l2                 # v4l2 | playback
      device: /dev/v4l/by-id/usb-Example_Cam_0001-video-index0
      width: 640
      height: 480
      pixel_format: GREY            # GREY | YUYV (lossless only)
      exposure_us: 4000
    board:
      port: /dev/ttyACM0            # a device path or a pyserial URL
      dialect: stripescan           # stripescan | horus
    sweep: {settle_ms: 30, interval_ms: 0, count: 20}
    poses: {source: fixed, pose: {position_mm: [0, 0, 1000], rotation_deg: [180, 0, 0]}}

Camera options per backend: ``v4l2`` takes ``device`` and optionally ``open_attempts``,
``read_timeout_s``, ``stale_frames``, ``buffer_size``; ``playback`` takes ``session`` and
optionally ``source_camera``. Board options: ``baudrate``, ``timeout_s``, ``retries``,
``watchdog_ms``, ``max_on_ms``. Pose sources: ``fixed`` (``pose``), ``log`` (``file``, a CSV
``t_ns,x,y,z,qx,qy,qz,qw``, and ``clock_offset_ns``), ``session`` (``session``: the poses a
recorded session was taken at).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stripescan.calibration.rig import Rig, load_rig
from stripescan.drivers.poses import FixedPose, PoseLog, PoseSource
from stripescan.drivers.session_format import PIXEL_FORMATS
from stripescan.utils.transforms import matrix_to_pose
from stripescan.utils.yaml_fields import FieldReader

RIG_FORMAT_VERSION = 1
CAMERA_BACKENDS = ("v4l2", "playback")
DIALECTS = ("stripescan", "horus")
POSE_SOURCES = ("fixed", "log", "session")

_CAMERA_COMMON = ("id", "backend", "width", "height", "pixel_format", "exposure_us")
_CAMERA_OPTIONS: dict[str, dict[str, type]] = {
    "v4l2": {
        "device": str,
        "open_attempts": int,
        "read_timeout_s": float,
        "stale_frames": int,
        "buffer_size": int,
    },
    "playback": {"session": Path, "source_camera": str},
}
_BOARD_OPTIONS = {
    "baudrate": int,
    "timeout_s": float,
    "retries": int,
    "watchdog_ms": int,
    "max_on_ms": int,
}


@dataclass(frozen=True)
class CameraConfig:
    """One camera: its id, backend, wanted settings and the backend's own options."""

    id: str
    backend: str
    width: int
    height: int
    pixel_format: str
    exposure_us: float
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class BoardConfig:
    """The laser board: serial port (path or pyserial URL), dialect and driver options."""

    port: str | None  # None: to be given on the command line
    dialect: str
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class PosesConfig:
    """Where frame poses come from: ``source`` and its one argument (a pose or a path)."""

    source: str
    pose: tuple[float, ...] | None = None
    path: Path | None = None
    clock_offset_ns: int = 0

    def open(self) -> PoseSource:
        """The pose source this describes (reads its file)."""
        if self.source == "fixed":
            return FixedPose(self.pose)
        if self.source == "log":
            return PoseLog.read_csv(self.path, clock_offset_ns=self.clock_offset_ns)
        return PoseLog.from_session(self.path)


@dataclass(frozen=True)
class RigConfig:
    """A whole rig file, validated; ``calibration`` is loaded and checked against the cameras."""

    path: Path
    name: str
    calibration_path: Path
    calibration: Rig
    lasers: tuple[int, ...]
    cameras: tuple[CameraConfig, ...]
    board: BoardConfig
    poses: PosesConfig
    settle_s: float
    interval_s: float
    sweeps: int | None


def load_rig_config(path: str | Path) -> RigConfig:
    """Read and validate a rig file (see the module docstring for its layout)."""
    path = Path(path)
    top = FieldReader.load(
        path,
        ("format_version", "name", "calibration", "lasers", "cameras", "board", "sweep", "poses"),
    )
    top.format_version(RIG_FORMAT_VERSION)
    folder = path.parent
    calibration_path = folder / top.text("calibration")
    calibration = load_rig(calibration_path)
    lasers = _read_lasers(top, calibration)
    cameras = tuple(_read_camera(item, folder) for item in top.items("cameras"))
    ids = [camera.id for camera in cameras]
    if not ids:
        top.fail("cameras", "one or more cameras")
    for k, camera_id in enumerate(ids):
        if camera_id in ids[:k]:
            top.fail(f"cameras[{k}].id", "a camera id used once", camera_id)
    calibrated = [camera.name for camera in calibration.cameras]
    if sorted(ids) != sorted(calibrated):
        top.fail("cameras", f"the cameras of {calibration_path}: {calibrated}", ids)
    sweep = top.child("sweep", ("settle_ms", "interval_ms", "count"), default={})
    count = sweep.integer("count") if sweep.has("count") else None
    if count is not None and count < 1:
        sweep.fail("count", "a whole number of sweeps >= 1", count)
    return RigConfig(
        path=path,
        name=top.text("name"),
        calibration_path=calibration_path,
        calibration=calibration,
        lasers=lasers,
        cameras=cameras,
        board=_read_board(top.child("board", ("port", "dialect", *_BOARD_OPTIONS))),
        poses=_read_poses(top.child("poses"), folder),
        settle_s=sweep.number("settle_ms", default=30.0, low=0.0) / 1000.0,
        interval_s=sweep.number("interval_ms", default=0.0, low=0.0) / 1000.0,
        sweeps=count,
    )


def _read_lasers(top: FieldReader, calibration: Rig) -> tuple[int, ...]:
    calibrated = [laser.id for laser in calibration.lasers]
    lasers = tuple(top.integers("lasers", default=calibrated))
    if len(set(lasers)) != len(lasers) or not lasers:
        top.fail("lasers", "distinct whole laser ids", list(lasers))
    unknown = [laser for laser in lasers if laser not in calibrated]
    if unknown:
        top.fail("lasers", f"laser ids calibrated in the rig's calibration: {calibrated}", lasers)
    return lasers


def _read_camera(item: FieldReader, folder: Path) -> CameraConfig:
    backend = item.choice("backend", CAMERA_BACKENDS)
    options = _CAMERA_OPTIONS[backend]
    unknown = sorted(set(item.data) - set(_CAMERA_COMMON) - set(options))
    if unknown:
        keys = sorted((*_CAMERA_COMMON, *options))
        item.fail(unknown[0], f"a key of a {backend} camera: {keys}")
    required = "device" if backend == "v4l2" else "session"
    if not item.has(required):
        item.fail(required, f"a value (a {backend} camera needs it)", "nothing")
    return CameraConfig(
        id=item.text("id"),
        backend=backend,
        width=_positive_int(item, "width"),
        height=_positive_int(item, "height"),
        pixel_format=item.choice("pixel_format", PIXEL_FORMATS, default="GREY"),
        exposure_us=item.number("exposure_us", positive=True),
        options=_typed_options(item, options, folder),
    )


def _read_board(board: FieldReader) -> BoardConfig:
    return BoardConfig(
        port=board.text("port") if board.has("port") else None,
        dialect=board.choice("dialect", DIALECTS, default="stripescan"),
        options=_typed_options(board, _BOARD_OPTIONS, None),
    )


def _read_poses(poses: FieldReader, folder: Path) -> PosesConfig:
    source = poses.choice("source", POSE_SOURCES)
    allowed = {"fixed": {"pose"}, "log": {"file", "clock_offset_ns"}, "session": {"session"}}
    unknown = sorted(set(poses.data) - {"source"} - allowed[source])
    if unknown:
        poses.fail(unknown[0], f"a key of a {source} pose source: {sorted(allowed[source])}")
    if source == "fixed":
        position, quaternion = matrix_to_pose(poses.pose("pose", default_rotation_deg=(0, 0, 0)))
        return PosesConfig(source, pose=(*map(float, position), *map(float, quaternion)))
    if source == "log":
        offset = poses.integer("clock_offset_ns", default=0)
        return PosesConfig(source, path=folder / poses.text("file"), clock_offset_ns=offset)
    return PosesConfig(source, path=folder / poses.text("session"))


def _positive_int(reader: FieldReader, key: str) -> int:
    value = reader.integer(key)
    if value <= 0:
        reader.fail(key, "a positive whole number", value)
    return value


def _typed_options(reader: FieldReader, types: dict[str, type], folder: Path | None) -> dict:
    """The optional keys of ``types`` present in ``reader``, each read as its type."""
    options: dict[str, Any] = {}
    for key, kind in types.items():
        if not reader.has(key):
            continue
        if kind is int:
            options[key] = reader.integer(key)
        elif kind is float:
            options[key] = reader.number(key, positive=True)
        elif kind is Path:
            options[key] = folder / reader.text(key)
        else:
            options[key] = reader.text(key)
    return options
