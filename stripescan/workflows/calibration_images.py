"""The images a calibration reads: board photographs in a folder, and the ambient frames of a
recorded calibration session with their board detections.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from stripescan.calibration.targets import Board, ViewSet, detect_views
from stripescan.drivers.session import SessionReader
from stripescan.drivers.session.session_format import AMBIENT_LASER

#: Image file suffixes read by :func:`images_from_folder` (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")

# OpenCV's classic chessboard detector with an 11x11 corner refinement: findChessboardCornersSB
# reads the simulated boards' focal lengths 0.3 % long, this 0.03 %, and it reproduces OpenCV's
# published calibration of its own sample images.
CORNER_DETECTOR = "subpix"


def images_from_folder(folder: str | os.PathLike[str]) -> list[tuple[str, np.ndarray]]:
    """(file name, uint8 grey image) of every png/jpg in ``folder``, sorted by name.

    Raises ValueError for a file OpenCV cannot decode.
    """
    images = []
    for path in sorted(Path(folder).iterdir()):
        if path.suffix.lower() not in IMAGE_SUFFIXES or not path.is_file():
            continue
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise ValueError(f"{path}: expected an image OpenCV can decode")
        images.append((path.name, image))
    return images


def images_from_session(
    session: SessionReader | str | os.PathLike[str], camera: str
) -> Iterator[tuple[str, np.ndarray]]:
    """(frame file, image) of the ambient frames (laser -1) of ``camera`` in a recorded
    session, in recording order, each decoded as it is taken; the name is the frame's file
    inside the session (``cam0/000000.png``). An open reader is used as it is."""
    reader = session if isinstance(session, SessionReader) else SessionReader(session)
    if camera not in (spec.id for spec in reader.cameras):
        known = ", ".join(spec.id for spec in reader.cameras)
        raise ValueError(f"{reader.path}: no camera {camera!r} (cameras: {known})")
    return (
        (frame.file, reader.read_image(frame))
        for frame in reader.frames
        if frame.camera == camera and frame.laser == AMBIENT_LASER
    )


def pairs_from_session(
    session: SessionReader | str | os.PathLike[str], camera0: str = "cam0", camera1: str = "cam1"
) -> dict[str, str]:
    """cam0 ambient frame file -> cam1 ambient frame file of the same sweep, in a session
    (the names :func:`images_from_session` gives); an open reader is used as it is."""
    reader = session if isinstance(session, SessionReader) else SessionReader(session)
    pairs = {}
    for frames in reader.sweeps().values():
        ambient = {f.camera: f.file for f in frames if f.laser == AMBIENT_LASER}
        if camera0 in ambient and camera1 in ambient:
            pairs[ambient[camera0]] = ambient[camera1]
    return pairs


def session_views(
    session: SessionReader, board: Board
) -> tuple[dict[str, ViewSet], dict[int, dict[str, object]]]:
    """Board detections in each camera's ambient frames, and per sweep the frames by camera and
    laser (``sweeps[s][camera][laser]`` → FrameRecord)."""
    sweeps: dict[int, dict] = {}
    for frame in session.frames:
        sweeps.setdefault(frame.sweep, {}).setdefault(frame.camera, {})[frame.laser] = frame
    views = {
        spec.id: detect_views(
            board, images_from_session(session, spec.id), chessboard_method=CORNER_DETECTOR
        )
        for spec in session.cameras
    }
    return views, sweeps
