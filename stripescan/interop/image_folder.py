"""A folder of per-laser frames as a session, with a pose per frame and the camera's
calibration: a recording from any scanner whose frames are plain image files.

Layout read::

    FOLDER/laser0/NAME.png     laser 0's frame NAME (PNG or JPEG, grey or colour)
    FOLDER/laser1/NAME.png     laser 1's frame of the same pose
    FOLDER/ambient/NAME.png    optional: the frame with every laser off
    POSES.csv                  frame,x,y,z,qx,qy,qz,qw: per NAME the camera's pose in the
                               world, T_world_cam (mm, a unit quaternion x y z w)
    CAMERA.yaml                the camera's ROS camera_info (its size is the frames')
    PLANES.yaml                lasers: the lasers as rig.yaml lists them (id, normal, offset_mm
                               in the camera's frame; optionally intensity and regions)

Each NAME is one sweep, in the order of POSES.csv; the camera is the sensor and the hand–eye
transform the identity, so a frame's flange pose is its camera pose. A JPEG frame marks the
source lossy.
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from stripescan.calibration.camera_info import read_camera_info
from stripescan.calibration.rig_calibration import RigCalibration, read_lasers
from stripescan.drivers.session.session_format import AMBIENT_LASER, pose_problem
from stripescan.interop.imported_session import ImportSummary, SourceFrame, write_imported_session
from stripescan.utils.yaml_fields import FieldReader

IMPORTER = "images"
AMBIENT_FOLDER = "ambient"
POSE_COLUMNS = ("frame", "x", "y", "z", "qx", "qy", "qz", "qw")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
_LOSSY_SUFFIXES = (".jpg", ".jpeg")
_LASER_FOLDER = re.compile(r"laser(\d+)")
NOMINAL_FRAME_NS = 1_000_000_000  # image files carry no times: one a second, in POSES.csv order


def import_image_folder(
    folder: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    poses: str | os.PathLike[str],
    camera_info: str | os.PathLike[str],
    planes: str | os.PathLike[str],
    orientation: str = "vertical",
    progress: Callable[[int, int], None] | None = None,
) -> ImportSummary:
    """Import the frames of ``folder`` with their ``poses`` (CSV), ``camera_info`` and the
    laser ``planes`` (YAML) into the new session ``out``; see the module docstring."""
    folder = Path(folder)
    camera = read_camera_info(camera_info)
    lasers = read_lasers(FieldReader.load(planes, ("lasers",)))
    rig = RigCalibration(IMPORTER, (camera,), (np.eye(4),), lasers, np.eye(4), orientation)
    by_name = _read_poses(Path(poses))
    frames = _frames(folder, by_name, {laser.id for laser in lasers})
    return write_imported_session(
        out,
        rig,
        frames,
        decode=_decode,
        source={
            "importer": IMPORTER,
            "from": str(folder),
            "lossy": any(f.path.suffix.lower() in _LOSSY_SUFFIXES for f in frames),
        },
        metadata={"poses": str(poses), "t_ns": "nominal: the frame's place in the poses, 1/s"},
        progress=progress,
    )


def _read_poses(path: Path) -> dict[str, tuple[int, tuple[float, ...]]]:
    """NAME → (its sweep, its pose) from POSES.csv; a bad row is an error naming its line."""
    try:
        with open(path, newline="", encoding="utf-8") as stream:
            rows = list(csv.reader(stream))
    except OSError as error:
        raise FileNotFoundError(f"{path}: {error.strerror}") from None
    if not rows or tuple(cell.strip() for cell in rows[0]) != POSE_COLUMNS:
        found = ",".join(rows[0]) if rows else "an empty file"
        header = ",".join(POSE_COLUMNS)
        raise ValueError(f"{path} line 1: expected the header {header}, found {found}")
    poses: dict[str, tuple[int, tuple[float, ...]]] = {}
    for number, row in enumerate(rows[1:], start=2):
        where = f"{path} line {number}"
        if len(row) != len(POSE_COLUMNS):
            raise ValueError(f"{where}: expected {len(POSE_COLUMNS)} fields, found {len(row)}")
        name = row[0].strip()
        if not name or name in poses:
            raise ValueError(f"{where}: frame: expected a name no other row has, found {name!r}")
        try:
            pose = tuple(float(cell) for cell in row[1:])
        except ValueError:
            raise ValueError(f"{where}: x..qw: expected 7 numbers, found {row[1:]}") from None
        problem = pose_problem(pose)
        if problem is not None or not all(math.isfinite(v) for v in pose):
            expected, found = problem or ("finite numbers", repr(pose))
            raise ValueError(f"{where}: pose: expected {expected}, found {found}")
        poses[name] = (len(poses), pose)
    if not poses:
        raise ValueError(f"{path}: expected a row per frame, found none")
    return poses


def _frames(
    folder: Path, poses: dict[str, tuple[int, tuple[float, ...]]], lasers: set[int]
) -> list[SourceFrame]:
    """The frames of the laser folders (and ambient/) whose names POSES.csv gives."""
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder of frames")
    folders: dict[int, Path] = {}
    for child in sorted(folder.iterdir()):
        match = _LASER_FOLDER.fullmatch(child.name)
        if child.is_dir() and match:
            if int(match[1]) not in lasers:
                raise ValueError(f"{child}: the planes have no laser {int(match[1])}")
            folders[int(match[1])] = child
        elif child.is_dir() and child.name == AMBIENT_FOLDER:
            folders[AMBIENT_LASER] = child
    if not any(laser != AMBIENT_LASER for laser in folders):
        raise FileNotFoundError(f"{folder}: expected laser0/, laser1/ … folders of frames")
    frames = []
    for laser, path in folders.items():
        for image in sorted(path.iterdir()):
            if image.suffix.lower() not in IMAGE_SUFFIXES:
                continue
            if image.stem not in poses:
                raise ValueError(f"{image}: POSES.csv has no row for frame {image.stem!r}")
            sweep, pose = poses[image.stem]
            frames.append(SourceFrame(image, sweep, laser, pose, sweep * NOMINAL_FRAME_NS))
    return frames


def _decode(path: Path) -> np.ndarray:
    """An 8-bit frame as it is stored: grey, or colour as B, G, R (an alpha channel dropped)."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"{path}: expected an image OpenCV can decode")
    if image.dtype != np.uint8:
        raise ValueError(f"{path}: expected 8-bit levels, found {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, :3]
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    return np.ascontiguousarray(image)
