"""A FabScanPi turntable scan as a session: per-laser folders of JPEG frames and the scanner's
``config.json``.

Layout read::

    SCAN_DIR/laser0/<anything>_<k>.jpg    laser 0's frames; k, the last digits, is the frame
    SCAN_DIR/laser1/<anything>_<k>.jpg    number, taken at turntable angle k x degrees_per_frame
    CONFIG.json                           the scanner's configuration

From ``config.json``: ``calibration.camera_matrix`` and ``distortion_vector`` (the camera, for
frames as the scanner turns them), ``calibration.laser_planes[i]`` (``normal``, ``distance`` in
mm: laser i's plane {x : normal · x = distance} in the camera frame),
``calibration.platform_rotation`` R and ``platform_translation`` t (a camera-frame point X is
Rᵀ(X − t) on the turntable, mm), ``camera.rotate``/``hflip``/``vflip`` (how the scanner turns
its frames: transpose, then mirror left-right, then top-bottom), ``camera.undistort`` (whether
it undistorted them; where it did not, its planes were fitted without undistortion, and the
imported camera keeps no distortion either, so the geometry stays the scanner's), ``laser.color``
(the channel the stripe is read from) and ``turntable.radius``/``height`` (mm).

The session: one camera ``cam0`` (colour, BGR3, the frames as the scanner turns them), one sweep
per frame number holding each laser's frame, no laser-off frames (the scanner takes its laser
frames in the dark). The world frame is the turntable's at angle 0: frame k's flange pose is the
turntable's rotation by k x degrees_per_frame about its axis, and the hand–eye transform is the
camera's pose on the turntable. Each laser's image region is where its plane meets the
turntable's cylinder (radius × height, from 5 mm below its top), widened by a margin. The
source is marked lossy: the frames were JPEG.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.laser_imaging import NAMED_INTENSITIES, Intensity, propose_region
from stripescan.calibration.planes import Plane
from stripescan.calibration.rig_calibration import LaserPlane, RigCalibration
from stripescan.interop.imported_session import ImportSummary, SourceFrame, write_imported_session
from stripescan.utils.validation import FieldError
from stripescan.utils.yaml_fields import FieldReader

IMPORTER = "fabscanpi"
CAMERA = "cam0"
DEGREES_PER_FRAME = 1.8  # FabScanPi's 200 frames a turn (its dummy camera's, and this data's)
REGION_MARGIN_PX = 20.0  # past where the plane meets the cylinder: a wide stripe's flanks
BELOW_TABLE_MM = 5.0  # the cylinder reaches this far below the turntable's top
NOMINAL_FRAME_NS = 1_000_000_000  # the frames carry no times: one a second, in frame order

_FRAME_NUMBER = re.compile(r"(\d+)$")
_LASER_FOLDER = re.compile(r"laser(\d+)")
_COLOURS = {"R": "red", "G": "green", "B": "blue"}


def import_fabscanpi(
    scan_dir: str | os.PathLike[str],
    config: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    degrees_per_frame: float = DEGREES_PER_FRAME,
    region_margin_px: float = REGION_MARGIN_PX,
    progress: Callable[[int, int], None] | None = None,
) -> ImportSummary:
    """Import the FabScanPi scan in ``scan_dir`` with the scanner's ``config`` (config.json)
    into the new session ``out``; see the module docstring."""
    scan_dir, config = Path(scan_dir), Path(config)
    settings = _read_config(config)
    frames = _scan_frames(scan_dir, settings["planes"], degrees_per_frame)
    first = _decode(frames[0].path, settings["turn"])
    rig = _rig(settings, first.shape[1], first.shape[0], region_margin_px)
    return write_imported_session(
        out,
        rig,
        frames,
        decode=lambda path: _decode(path, settings["turn"]),
        source={"importer": IMPORTER, "from": str(scan_dir), "lossy": True},
        metadata={
            "config": str(config),
            "degrees_per_frame": float(degrees_per_frame),
            "undistorted": settings["undistort"],
            "t_ns": "nominal: the frame's number in the scan, one a second",
        },
        progress=progress,
    )


def _read_config(path: Path) -> dict:
    """What the import needs of config.json, every field checked."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as error:
        raise FieldError("", "a JSON document", str(error), path=path) from None
    top = FieldReader(path, data)
    calibration = top.child("calibration")
    camera = top.child("camera")
    turntable = top.child("turntable")
    planes = [
        (item.numbers("normal", (3,)), item.number("distance"))
        for item in calibration.items("laser_planes")
    ]
    colour = top.child("laser").text("color", default="").strip()[:1].upper()
    return {
        "K": calibration.numbers("camera_matrix", (3, 3)),
        "dist": calibration.numbers("distortion_vector"),
        "planes": planes,
        "R": calibration.numbers("platform_rotation", (3, 3)),
        "t": calibration.numbers("platform_translation", (3,)),
        "turn": tuple(_flag(camera, key) for key in ("rotate", "hflip", "vflip")),
        "undistort": _flag(camera, "undistort"),
        "intensity": _COLOURS.get(colour, "grey"),
        "radius_mm": turntable.number("radius"),
        "height_mm": turntable.number("height"),
    }


def _flag(reader: FieldReader, key: str) -> bool:
    """A FabScanPi flag: JSON true/false, or the strings "True"/"False" it writes."""
    value = reader.data.get(key, False)
    if isinstance(value, bool):
        return value
    if value in ("True", "False"):
        return value == "True"
    reader.fail(key, 'true, false, "True" or "False"', repr(value))


def _scan_frames(scan_dir: Path, planes: list, degrees_per_frame: float) -> list[SourceFrame]:
    """Every laser folder's JPEG frames, each at its frame number's turntable angle."""
    if not scan_dir.is_dir():
        raise FileNotFoundError(f"{scan_dir}: no such scan folder")
    folders = {
        int(match[1]): folder
        for folder in sorted(scan_dir.iterdir())
        if folder.is_dir() and (match := _LASER_FOLDER.fullmatch(folder.name))
    }
    if not folders:
        raise FileNotFoundError(f"{scan_dir}: expected laser0/, laser1/ … folders of JPEG frames")
    frames = []
    for laser, folder in folders.items():
        if laser >= len(planes):
            raise ValueError(
                f"{folder}: config.json's calibration.laser_planes has no laser {laser} "
                f"({len(planes)} planes)"
            )
        for path in sorted(folder.glob("*.jp*g")):
            number = _FRAME_NUMBER.search(path.stem)
            if number is None:
                raise ValueError(f"{path}: expected a file name ending in its frame number")
            k = int(number[1])
            rotation = Rotation.from_euler("z", k * degrees_per_frame, degrees=True)
            pose = (0.0, 0.0, 0.0, *(float(q) for q in rotation.as_quat()))
            frames.append(SourceFrame(path, k, laser, pose, k * NOMINAL_FRAME_NS))
    if not frames:
        where = ", ".join(str(folder) for folder in folders.values())
        raise FileNotFoundError(f"{scan_dir}: no JPEG frames in {where}")
    return frames


def _decode(path: Path, turn: tuple[bool, bool, bool]) -> np.ndarray:
    """A frame as the scanner turns it (B, G, R)."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"{path}: expected a JPEG image OpenCV can decode")
    rotate, hflip, vflip = turn
    if rotate:
        image = cv2.transpose(image)
    if hflip:
        image = cv2.flip(image, 1)
    if vflip:
        image = cv2.flip(image, 0)
    return np.ascontiguousarray(image)


def _rig(settings: dict, width: int, height: int, margin_px: float) -> RigCalibration:
    """The scanner as a rig: the camera is the sensor frame, the turntable the flange."""
    dist = settings["dist"] if settings["undistort"] else np.zeros(5)
    camera = CameraModel(CAMERA, width, height, settings["K"], dist)
    R, t = settings["R"], settings["t"]
    T_table_cam = np.eye(4)
    T_table_cam[:3, :3], T_table_cam[:3, 3] = R.T, -R.T @ t
    radius, top = settings["radius_mm"], settings["height_mm"]

    def on_turntable(points_cam: np.ndarray) -> np.ndarray:
        on_table = (points_cam - t) @ R
        return (np.hypot(on_table[:, 0], on_table[:, 1]) <= radius) & (
            (on_table[:, 2] >= -BELOW_TABLE_MM) & (on_table[:, 2] <= top)
        )

    intensity = Intensity(NAMED_INTENSITIES[settings["intensity"]])
    lasers = []
    for laser, (normal, distance) in enumerate(settings["planes"]):
        norm = float(np.linalg.norm(normal))
        plane = Plane(normal / norm, distance / norm)
        region = propose_region(camera, plane, on_turntable, margin_px=margin_px)
        regions = {} if region is None else {CAMERA: region}
        lasers.append(LaserPlane(laser, plane.normal, plane.offset_mm, intensity, regions))
    return RigCalibration(IMPORTER, (camera,), (np.eye(4),), tuple(lasers), T_table_cam)
