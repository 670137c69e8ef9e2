"""The rig file of a scanning session: which devices to open, how to sweep, where poses come from.

Paths inside the file are relative to the file's folder. Layout (times in ms, exposures in µs)::

    format_version: 1
    name: hand-scanner-1            # recorded as the session's rig name
    calibration: calibration/rig.yaml   # copied into every session it records
    lasers: [0, 1, 2]               # switched in this order in every sweep (or all together)
    cameras:
    - id: cam0
      backend: v4l2                 # a camera backend: playback | v4l2 | simulated
      device: /dev/v4l/by-id/usb-Example_Cam_0001-video-index0
      width: 640
      height: 480
      pixel_format: GREY            # GREY | YUYV | BGR3 (lossless only)
      exposure_us: 4000
    board:
      port: /dev/ttyACM0            # a device path or a pyserial URL
      dialect: stripescan           # a board dialect: stripescan | horus
    sweep: {settle_ms: 30, interval_ms: 0, count: 20, mode: sequential}   # or mode: together
    images: png                     # how sessions store their images: png | netpbm
    poses: {source: fixed, pose: {position_mm: [0, 0, 1000], rotation_deg: [180, 0, 0]}}
    robot:                          # optional: a robot that scan moves before every sweep
      backend: tcp                  # a robot backend: tcp (the JSON-lines protocol)
      address: 192.168.0.10:30010
      path:                         # T_world_flange of each sweep, in order
      - {position_mm: [390, 250, 1000], rotation_deg: [155, 0, 0]}
      - {position_mm: [400, 250, 1000], rotation_deg: [155, 0, 0]}

A camera's other keys are its backend's options, and the board's other keys its dialect's: the
keyword arguments of the backend's constructor (``CAMERA_BACKENDS`` and ``BOARD_DIALECTS`` list
the backends; ``stripescan.drivers.backends`` says how the options are read off them). So
``v4l2`` takes ``device`` and optionally ``open_attempts``, ``read_timeout_s``,
``stale_frames``, ``buffer_size``, ``reopen_delay_s``, ``gain``, ``auto_gain``,
``frame_rate``; ``playback`` takes ``session`` and optionally ``source_camera``,
``start_frame``; ``simulated`` takes ``scene`` and ``robot`` (host:port) and optionally
``source_camera``, ``seed``; a board takes ``baudrate``, ``timeout_s``, ``retries``,
``watchdog_ms``, ``max_on_ms``, ``heartbeat_s``. A path option is relative to the
rig file's folder. Pose sources: ``fixed`` (``pose``), ``log`` (``file``, a CSV
``t_ns,x,y,z,qx,qy,qz,qw``, and ``clock_offset_ns``; with ``follow: true`` the file is
followed as the controller appends to it, waiting up to ``wait_s`` for a frame's time),
``session`` (``session``: the poses a recorded session was taken at), ``stream`` (``address``
host:port of a robot streaming JSON lines; ``wait_s``, ``clock_samples``) and ``robot`` (the
poses the ``robot`` reports). A robot's other keys are its backend's options (``tcp``:
``tolerance_mm``, ``tolerance_deg``, ``settle_s``, ``timeout_s``, ``wait_s``,
``clock_samples``); with a robot, the sweep count defaults to the path's length. A sweep's
``mode`` is ``sequential`` (an ambient frame, then one frame per laser: 1 + lasers frames per
camera) or ``together`` (an ambient frame and one with every laser on: 2 frames per camera;
the stripes are told apart in the triangulation). ``images`` is how a session stores its
images: ``png`` (the default: small, 5.5 ms to encode a 640x480 frame) or ``netpbm`` (PGM/PPM:
five times the disk, under 0.1 ms each way).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stripescan.calibration.rig_calibration import RigCalibration, load_rig_calibration
from stripescan.drivers.backends import Backends, Option
from stripescan.drivers.boards.board_dialects import BOARD_DIALECTS
from stripescan.drivers.boards.laser_board import LaserBoard
from stripescan.drivers.cameras.camera import Camera
from stripescan.drivers.cameras.camera_backends import CAMERA_BACKENDS
from stripescan.drivers.image_storage import IMAGE_FORMATS
from stripescan.drivers.pose_sources import FixedPose, FollowedPoseLog, Pose, PoseLog, PoseSource
from stripescan.drivers.robots.pose_stream import PoseStream
from stripescan.drivers.robots.robot import ROBOT_BACKENDS, Robot
from stripescan.drivers.session.session_format import PIXEL_FORMATS
from stripescan.utils.transforms import matrix_to_pose
from stripescan.utils.validation import FieldError, is_int, is_positive_finite, is_real
from stripescan.utils.yaml_fields import FieldReader

RIG_FORMAT_VERSION = 1
POSE_SOURCES = ("fixed", "log", "session", "stream", "robot")
_POSE_KEYS = {
    "fixed": ("pose",),
    "log": ("file", "clock_offset_ns", "follow", "wait_s"),
    "session": ("session",),
    "stream": ("address", "wait_s", "clock_samples"),
    "robot": (),
}

SWEEP_MODES = ("sequential", "together")
_TOP_KEYS = (
    "format_version",
    "name",
    "calibration",
    "lasers",
    "cameras",
    "board",
    "sweep",
    "images",
    "poses",
    "robot",
)
_CAMERA_KEYS = ("id", "backend", "width", "height", "pixel_format", "exposure_us")
_BOARD_KEYS = ("port", "dialect")
_ROBOT_KEYS = ("backend", "path")
_KIND_WORDS = {
    bool: "true or false",
    int: "an integer",
    float: "a number",
    str: "a non-empty string",
    Path: "a path (relative to the rig file's folder)",
    type(None): "null",
}


@dataclass(frozen=True)
class CameraConfig:
    """One camera: its id, backend (a name of ``CAMERA_BACKENDS``), the settings to apply
    (pixels, a lossless pixel format, µs) and the backend's own options."""

    id: str
    backend: str
    width: int
    height: int
    pixel_format: str
    exposure_us: float
    options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for side in ("width", "height"):
            if not is_int(getattr(self, side)) or getattr(self, side) <= 0:
                raise FieldError(side, "a positive whole number (px)", getattr(self, side))
        if self.pixel_format not in PIXEL_FORMATS:
            expected = f"a lossless format, one of {', '.join(PIXEL_FORMATS)}"
            raise FieldError("pixel_format", expected, self.pixel_format)
        if not is_positive_finite(self.exposure_us):
            raise FieldError("exposure_us", "a positive number (µs)", self.exposure_us)

    def camera(self) -> Camera:
        """The camera this describes, built, not opened."""
        return CAMERA_BACKENDS.make(self.backend, self.id, **self.options)


@dataclass(frozen=True)
class BoardConfig:
    """The laser board: serial port (path or pyserial URL), dialect (a name of
    ``BOARD_DIALECTS``) and the dialect's own options."""

    port: str | None  # None: to be given on the command line
    dialect: str
    options: dict[str, Any] = field(default_factory=dict)

    def board(self, port: str, lasers: Sequence[int]) -> LaserBoard:
        """The board this describes on ``port`` with ``lasers``, built, not opened."""
        return BOARD_DIALECTS.make(self.dialect, port, lasers=lasers, **self.options)


@dataclass(frozen=True)
class PosesConfig:
    """Where frame poses come from: ``source`` and its arguments (see the module docstring;
    times in ns and s)."""

    source: str
    pose: tuple[float, ...] | None = None
    path: Path | None = None
    clock_offset_ns: int = 0
    follow: bool = False
    wait_s: float = 1.0
    address: str | None = None
    clock_samples: int = 16

    def open(self, robot: Robot | None = None) -> PoseSource:
        """The pose source this describes, built (a log read whole is read now; a followed
        log or a stream connects when opened). ``robot`` is the rig's robot, for ``robot``."""
        if self.source == "fixed":
            return FixedPose(self.pose)
        if self.source == "log" and self.follow:
            return FollowedPoseLog(
                self.path, clock_offset_ns=self.clock_offset_ns, wait_s=self.wait_s
            )
        if self.source == "log":
            return PoseLog.read_csv(self.path, clock_offset_ns=self.clock_offset_ns)
        if self.source == "stream":
            return PoseStream(self.address, wait_s=self.wait_s, clock_samples=self.clock_samples)
        if self.source == "robot":
            if robot is None:
                raise ValueError("poses: source robot needs the rig's robot")
            return robot.poses
        return PoseLog.from_session(self.path)


@dataclass(frozen=True)
class RobotConfig:
    """The robot scan moves: its backend (a name of ``ROBOT_BACKENDS``), the backend's options
    and the flange pose of each sweep (x y z mm, qx qy qz qw)."""

    backend: str
    path: tuple[Pose, ...]
    options: dict[str, Any] = field(default_factory=dict)

    def robot(self) -> Robot:
        """The robot this describes, built, not connected."""
        return ROBOT_BACKENDS.make(self.backend, **self.options)


@dataclass(frozen=True)
class RigConfig:
    """A whole rig file, validated; ``calibration`` is loaded and checked against the cameras."""

    path: Path
    name: str
    calibration_path: Path
    calibration: RigCalibration
    lasers: tuple[int, ...]
    cameras: tuple[CameraConfig, ...]
    board: BoardConfig
    poses: PosesConfig
    settle_s: float
    interval_s: float
    sweeps: int | None
    robot: RobotConfig | None = None
    together: bool = False  # the sweep's mode: every laser on at once
    images: str = "png"  # how sessions store their images (one of IMAGE_FORMATS)


def load_rig_config(path: str | Path) -> RigConfig:
    """Read and validate a rig file (see the module docstring for its layout)."""
    path = Path(path)
    top = FieldReader.load(path, _TOP_KEYS)
    top.format_version(RIG_FORMAT_VERSION)
    folder = path.parent
    calibration_path = folder / top.text("calibration")
    calibration = load_rig_calibration(calibration_path)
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
    sweep = top.child("sweep", ("settle_ms", "interval_ms", "count", "mode"), default={})
    count = sweep.integer("count") if sweep.has("count") else None
    if count is not None and count < 1:
        sweep.fail("count", "a whole number of sweeps >= 1", count)
    board = _read_board(top.child("board"), folder)
    settle_ms = sweep.number("settle_ms", default=30.0, low=0.0)
    # The board switches a laser off after its maximum on-time: a settle that long would take
    # every laser frame in the dark.
    max_on = BOARD_DIALECTS.options(board.dialect).get("max_on_ms")
    max_on_ms = board.options.get("max_on_ms", None if max_on is None else max_on.default)
    if max_on_ms is not None and settle_ms >= max_on_ms:
        sweep.fail("settle_ms", f"less than the board's max_on_ms ({max_on_ms} ms)", settle_ms)
    robot = _read_robot(top.child("robot"), folder) if top.has("robot") else None
    if robot is not None:
        if count is not None and count > len(robot.path):
            sweep.fail("count", f"at most the robot path's {len(robot.path)} poses", count)
        count = len(robot.path) if count is None else count
    poses = _read_poses(top.child("poses"), folder)
    if poses.source == "robot" and robot is None:
        top.fail("robot", "a robot, for poses from source robot", "nothing")
    return RigConfig(
        path=path,
        name=top.text("name"),
        calibration_path=calibration_path,
        calibration=calibration,
        lasers=lasers,
        cameras=cameras,
        board=board,
        poses=poses,
        settle_s=settle_ms / 1000.0,
        interval_s=sweep.number("interval_ms", default=0.0, low=0.0) / 1000.0,
        sweeps=count,
        robot=robot,
        together=sweep.choice("mode", SWEEP_MODES, default="sequential") == "together",
        images=top.choice("images", IMAGE_FORMATS, default="png"),
    )


def _read_lasers(top: FieldReader, calibration: RigCalibration) -> tuple[int, ...]:
    calibrated = [laser.id for laser in calibration.lasers]
    lasers = tuple(top.integers("lasers", default=calibrated))
    if len(set(lasers)) != len(lasers) or not lasers:
        top.fail("lasers", "distinct whole laser ids", list(lasers))
    unknown = [laser for laser in lasers if laser not in calibrated]
    if unknown:
        top.fail("lasers", f"laser ids calibrated in the rig's calibration: {calibrated}", lasers)
    return lasers


def _read_camera(item: FieldReader, folder: Path) -> CameraConfig:
    backend = item.choice("backend", tuple(CAMERA_BACKENDS))
    return item.build(
        None,
        CameraConfig,
        id=item.text("id"),
        backend=backend,
        width=item.integer("width"),
        height=item.integer("height"),
        pixel_format=item.text("pixel_format", default="GREY"),
        exposure_us=item.number("exposure_us"),
        options=_options(item, CAMERA_BACKENDS, backend, f"{backend} camera", _CAMERA_KEYS, folder),
    )


def _read_board(board: FieldReader, folder: Path) -> BoardConfig:
    dialect = board.choice("dialect", tuple(BOARD_DIALECTS), default="stripescan")
    config = BoardConfig(
        port=board.text("port") if board.has("port") else None,
        dialect=dialect,
        options=_options(board, BOARD_DIALECTS, dialect, f"{dialect} board", _BOARD_KEYS, folder),
    )
    # The board checks its options when built (a port is only opened later): a bad value is
    # the rig file's error, named by its field.
    try:
        config.board(config.port or "unopened", (0,))
    except FieldError as error:
        if error.field not in config.options:
            raise
        board.fail(error.field, error.expected, error.got)
    return config


def _options(
    item: FieldReader,
    backends: Backends,
    name: str,
    what: str,
    common: tuple[str, ...],
    folder: Path,
) -> dict[str, Any]:
    """The options of backend ``name`` (``what`` in messages) that ``item`` gives, each read as
    a kind of value its constructor takes; ``common`` are the item's keys that are no option."""
    options = backends.options(name)
    unknown = [key for key in item.data if key not in common and key not in options]
    if unknown:
        item.fail(unknown[0], f"a key of a {what}: {sorted((*common, *options))}")
    values = {}
    for option in options.values():
        if item.has(option.name):
            values[option.name] = _option_value(item, option, folder)
        elif option.required:
            item.fail(option.name, f"a value (a {what} needs it)", "nothing")
    return values


def _option_value(item: FieldReader, option: Option, folder: Path) -> Any:
    """The value of ``option`` in ``item``, as one of the kinds it takes; a path relative to
    ``folder``, and given as a string, as a device path is."""
    value, kinds = item.data[option.name], option.kinds
    if value is None and type(None) in kinds:
        return None
    if isinstance(value, bool):
        if bool in kinds:
            return value
    elif is_int(value) and int in kinds:
        return int(value)
    elif (is_real(value) or isinstance(value, str)) and float in kinds and str not in kinds:
        return item.number(option.name)  # also a YAML 1.2 exponent float such as 1e-3
    elif isinstance(value, str) and value:
        if Path in kinds:
            return str(folder / value)
        if str in kinds:
            return value
    words = [word for kind, word in _KIND_WORDS.items() if kind in kinds]
    item.fail(option.name, " or ".join(words), repr(value))


def _read_robot(robot: FieldReader, folder: Path) -> RobotConfig:
    backend = robot.choice("backend", tuple(ROBOT_BACKENDS), default="tcp")
    options = _options(robot, ROBOT_BACKENDS, backend, f"{backend} robot", _ROBOT_KEYS, folder)
    listed = robot.data.get("path")
    if not isinstance(listed, list) or not listed:
        robot.fail("path", "a list of one or more flange poses (one per sweep)", repr(listed))
    steps = FieldReader(robot.path, dict(enumerate(listed)), robot.field("path"))
    path = tuple(_pose_of(steps.pose(k)) for k in range(len(listed)))
    config = RobotConfig(backend, path, options)
    try:  # the backend checks its options when built (it connects only when opened)
        config.robot()
    except FieldError as error:
        if error.field not in options:
            raise
        robot.fail(error.field, error.expected, error.got)
    except ValueError as error:  # the address
        robot.fail("address", "host:port", str(error))
    return config


def _pose_of(T: Any) -> Pose:
    position, quaternion = matrix_to_pose(T)
    return (*map(float, position), *map(float, quaternion))  # type: ignore[return-value]


def _read_poses(poses: FieldReader, folder: Path) -> PosesConfig:
    source = poses.choice("source", POSE_SOURCES)
    allowed = _POSE_KEYS[source]
    unknown = [key for key in poses.data if key != "source" and key not in allowed]
    if unknown:
        poses.fail(unknown[0], f"a key of a {source} pose source: {list(allowed)}")
    if source == "fixed":
        return PosesConfig(
            source, pose=_pose_of(poses.pose("pose", default_rotation_deg=(0, 0, 0)))
        )
    if source == "log":
        return PosesConfig(
            source,
            path=folder / poses.text("file"),
            clock_offset_ns=poses.integer("clock_offset_ns", default=0),
            follow=poses.boolean("follow", default=False),
            wait_s=poses.number("wait_s", default=2.0, low=0.0),
        )
    if source == "stream":
        return PosesConfig(
            source,
            address=poses.text("address"),
            wait_s=poses.number("wait_s", default=1.0, low=0.0),
            clock_samples=poses.integer("clock_samples", default=16, minimum=1),
        )
    if source == "robot":
        return PosesConfig(source)
    return PosesConfig(source, path=folder / poses.text("session"))
