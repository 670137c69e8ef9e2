"""The recorded-session format: names, records and the checks both the writer and reader apply.

A session is a folder (see docs/session-format.md). This module holds what the writer and the
reader must agree on: file names, the frames.csv columns, the two record types and the value
checks, so that anything the writer accepts the reader accepts too.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from stripescan.utils.validation import FieldError, is_finite_real, is_int, is_positive_finite

# A session is written as the oldest version that holds it: 2 adds colour images, 3 a
# CLOCK_REALTIME stamp beside each frame's capture time (frames.csv's t_realtime_ns), 4 frames
# taken with every laser on together (laser ALL_LASERS), 5 images stored as Netpbm.
FORMAT_VERSION = 5
NETPBM_FORMAT_VERSION = 5
TOGETHER_FORMAT_VERSION = 4
REALTIME_FORMAT_VERSION = 3
COLOUR_FORMAT_VERSION = 2
GREY_FORMAT_VERSION = 1

SESSION_YAML = "session.yaml"
FRAMES_CSV = "frames.csv"
CALIBRATION_DIR = "calibration"
TRUTH_DIR = "truth"
MODEL_DIR = "model"  # the model grown during a scan (stripescan.workflows.live_model)

POSE_COLUMNS = tuple("x y z qx qy qz qw".split())  # x y z (mm) qx qy qz qw: T_world_flange
FRAMES_COLUMNS = ("seq", "sweep", "t_ns", "t_realtime_ns", "camera", "laser", "exposure_us",
                  *POSE_COLUMNS, "file")  # fmt: skip
# Versions 1 and 2 have no t_realtime_ns.
FRAMES_COLUMNS_WITHOUT_REALTIME = tuple(c for c in FRAMES_COLUMNS if c != "t_realtime_ns")


def frames_columns(version: int) -> tuple[str, ...]:
    """frames.csv's columns in a session of format ``version``."""
    return FRAMES_COLUMNS if version >= REALTIME_FORMAT_VERSION else FRAMES_COLUMNS_WITHOUT_REALTIME


STATUSES = ("recording", "complete", "aborted")
AMBIENT_LASER = -1  # the laser index of a frame taken with every laser off
ALL_LASERS = -2  # the laser index of a frame taken with all the session's lasers on together

# Only lossless wire formats: a stripe's sub-pixel centre is computed from grey levels that
# MJPG's block compression would smear. GREY and YUYV are stored as their luma, BGR3 (24-bit
# B, G, R) in colour.
PIXEL_FORMATS = ("GREY", "YUYV", "BGR3")
COLOUR_FORMATS = ("BGR3",)

# A camera id names a folder and a frames.csv field, so it must be a safe file name without
# commas, and it must not shadow the session's own folders.
_CAMERA_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")
_RESERVED_IDS = (CALIBRATION_DIR, TRUTH_DIR, MODEL_DIR)

# Robot controllers report quaternions rounded to a few decimals; 1e-4 accepts those and still
# catches a pose with a missing or swapped component.
QUATERNION_NORM_TOLERANCE = 1e-4

# A robot cell is metres across: a flange more than 10 km from the world origin is a unit
# mistake or a corrupt pose (a legal 1e308 once made the replay's points unwritable).
MAX_POSITION_MM = 1e7


class SessionFormatError(FieldError):
    """A session (or a frame about to be written into one) breaks the format.

    A :class:`FieldError` whose ``path`` is where the problem is (a file, with its line where
    there is one), and whose message reads ``where: field: expected …, found …``, the form the
    session format has always used.
    """

    def _message(self) -> str:
        return f"{self.path}: {self.field}: expected {self.expected}, found {self.got}"


def format_error(where: object, field: str, expected: str, found: str) -> SessionFormatError:
    """The session format's error: ``where: field: expected …, found …``.

    ``found`` is text: pass ``repr(value)`` for a raw value, a description otherwise.
    """
    return SessionFormatError(field, expected, found, path=str(where))


@dataclass(frozen=True)
class CameraSpec:
    """One camera of the rig as recorded.

    ``pixel_format`` is the camera's wire format; images on disk are 8-bit, single channel for
    GREY and YUYV (the luma plane), three channels (B, G, R) for BGR3. ``exposure_us`` is the
    nominal exposure in µs.
    """

    id: str
    width: int
    height: int
    pixel_format: str = "GREY"
    exposure_us: float = 10000.0

    def __post_init__(self) -> None:
        where = f"camera {self.id!r}"
        if not isinstance(self.id, str) or not _CAMERA_ID.fullmatch(self.id):
            raise format_error(
                where, "id", "letters, digits, '_' or '-' (e.g. 'cam0')", repr(self.id)
            )
        if self.id in _RESERVED_IDS:
            raise format_error(where, "id", f"a name other than {_RESERVED_IDS}", repr(self.id))
        for name in ("width", "height"):
            value = getattr(self, name)
            if not is_int(value) or value <= 0:
                raise format_error(where, name, "a positive integer (pixels)", repr(value))
        if self.pixel_format not in PIXEL_FORMATS:
            expected = f"a lossless format, one of {PIXEL_FORMATS}"
            raise format_error(where, "pixel_format", expected, repr(self.pixel_format))
        if not is_positive_finite(self.exposure_us):
            raise format_error(
                where, "exposure_us", "a positive finite number (µs)", repr(self.exposure_us)
            )

    @property
    def colour(self) -> bool:
        """Whether its images on disk are colour (B, G, R)."""
        return self.pixel_format in COLOUR_FORMATS

    @property
    def shape(self) -> tuple[int, ...]:
        """The shape of its images on disk: (H, W), or (H, W, 3) for colour."""
        if self.colour:
            return (self.height, self.width, 3)
        return (self.height, self.width)


@dataclass(frozen=True)
class FrameRecord:
    """One image of a session, as one frames.csv row.

    ``t_ns`` is the capture time in ns (the frame clock: CLOCK_MONOTONIC for a live camera);
    ``t_realtime_ns`` the same instant on CLOCK_REALTIME (ns since the Unix epoch), None where
    the session does not carry it; ``laser`` is -1 for the ambient frame; ``pose`` is
    T_world_flange at capture as x, y, z (mm) and the quaternion qx, qy, qz, qw; ``file`` is a
    posix path relative to the session folder.
    """

    seq: int
    sweep: int
    t_ns: int
    camera: str
    laser: int
    exposure_us: float
    pose: tuple[float, ...]
    file: str
    t_realtime_ns: int | None = None

    @property
    def T_world_flange(self) -> np.ndarray:
        """The flange pose in the world frame as a 4x4 homogeneous matrix (mm)."""
        transform = np.eye(4)
        transform[:3, :3] = Rotation.from_quat(self.pose[3:]).as_matrix()
        transform[:3, 3] = self.pose[:3]
        return transform


def check_image(where: object, image: np.ndarray, spec: CameraSpec) -> None:
    """Raise a SessionFormatError naming ``where`` unless ``image`` is uint8 of ``spec``'s
    shape (HxW, or HxWx3 for a colour format)."""
    if image.dtype != np.uint8 or image.shape != spec.shape:
        layout = "HxWx3, B G R" if len(spec.shape) == 3 else "HxW"
        raise format_error(
            where,
            "image",
            f"uint8 of shape {spec.shape} ({layout}) for camera {spec.id!r}",
            f"{image.dtype} of shape {image.shape}",
        )


def format_version_of(
    cameras: Sequence[CameraSpec],
    *,
    realtime: bool = False,
    lasers_together: bool = False,
    images: str = "png",
) -> int:
    """The version a session of these cameras (with CLOCK_REALTIME stamps when ``realtime``,
    with frames of all lasers on together when ``lasers_together``, its images stored as
    ``images``) is written as: the oldest that holds it."""
    if images != "png":
        return NETPBM_FORMAT_VERSION
    if lasers_together:
        return TOGETHER_FORMAT_VERSION
    if realtime:
        return REALTIME_FORMAT_VERSION
    colour = any(camera.pixel_format in COLOUR_FORMATS for camera in cameras)
    return COLOUR_FORMAT_VERSION if colour else GREY_FORMAT_VERSION


def laser_problem(laser: object, version: int, lasers: Sequence[int]) -> str | None:
    """What a frame's ``laser`` should have been, in a session of format ``version`` with
    ``lasers``, when it is none of the values such a frame may carry (-1 for the ambient
    frame, a laser of the session, and from version 4 on -2 for all of them on together);
    None when it is one of them."""
    together = version >= TOGETHER_FORMAT_VERSION
    allowed = (AMBIENT_LASER, *((ALL_LASERS,) if together else ()), *lasers)
    if is_int(laser) and laser in allowed:
        return None
    on_together = ", -2 (all on together)" if together else ""
    return f"-1 (all off){on_together} or one of the session's lasers {tuple(lasers)}"


def pose_problem(pose: Sequence[float]) -> tuple[str, object] | None:
    """Check a pose (x y z mm, qx qy qz qw); return (expected, found) when it is bad, else None."""
    values = tuple(pose)
    if len(values) != 7:
        return "7 values (x y z qx qy qz qw)", f"{len(values)} values"
    if not all(is_finite_real(v) for v in values):
        return "7 finite numbers", repr(values)
    if not all(abs(v) <= MAX_POSITION_MM for v in values[:3]):
        return f"a position within {MAX_POSITION_MM:g} mm of the origin", repr(values[:3])
    norm = math.hypot(*(float(q) for q in values[3:]))  # no overflow, unlike a sum of squares
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        return f"a unit quaternion (norm within {QUATERNION_NORM_TOLERANCE} of 1)", f"norm {norm!r}"
    return None


SOURCE_KEYS = ("importer", "from", "lossy")


def source_problem(source: object) -> tuple[str, str, str] | None:
    """Check session.yaml's optional ``source`` (where an imported session's frames came from:
    ``importer`` the importer's name, ``from`` the path or name imported, ``lossy`` whether
    they passed through a lossy encoding such as JPEG); return (field, expected, found) when
    it is bad, else None."""
    if not isinstance(source, Mapping):
        return "source", "a mapping of importer, from, lossy", repr(source)
    if sorted(source) != sorted(SOURCE_KEYS):
        return "source", f"the keys {', '.join(SOURCE_KEYS)}", repr(sorted(source))
    for key in ("importer", "from"):
        if not isinstance(source[key], str) or not source[key]:
            return f"source.{key}", "a non-empty string", repr(source[key])
    if not isinstance(source["lossy"], bool):
        return "source.lossy", "true or false", repr(source["lossy"])
    return None


def encode_float(value: float) -> str:
    """Text for a float that parses back to the identical value (Python's shortest repr)."""
    return repr(float(value))
