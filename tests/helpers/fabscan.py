"""The real FabScanPi recordings of ../shared/data: the laser-plane frames of
fabscanpi_laserplanes (red-laser stripes 7-25 px wide, clipped and speckled, over a 10 × 8
chessboard, with the scanner's own camera and laser calibration), and the two-laser turntable
scan of fabscanpi_scan with the data set's plain reference pipeline and its check: how close
each laser's points lie to the other laser's cloud."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.laser_planes import PlaneView
from stripescan.calibration.rig_calibration import LaserPlane
from stripescan.calibration.targets import Board, board_pose, detect
from stripescan.drivers.session import SessionReader, SessionWriter
from stripescan.drivers.session.session_format import ALL_LASERS, CALIBRATION_DIR
from tests.conftest import SHARED_DATA
from tests.helpers.calibration_views import stripe_pixels

FABSCAN = SHARED_DATA / "fabscanpi_laserplanes"
FABSCAN_SCAN = SHARED_DATA / "fabscanpi_scan"
needs_fabscan_scan = pytest.mark.skipif(
    not FABSCAN_SCAN.is_dir(), reason=f"real FabScanPi scan not found at {FABSCAN_SCAN}"
)
# The data set's check: a laser's points more than 3 mm above the turntable, inside its 70 mm
# cylinder, against the other laser's.
ABOVE_TABLE_MM = 3.0
TURNTABLE_RADIUS_MM = 70.0
FABSCAN_PATTERNS = range(67, 116, 3)  # each followed by laser 0 (+1) and laser 1 (+2)
FABSCAN_OFF_BOARD = 68  # laser 0 misses the board: only a few rows above and below it are lit
needs_fabscan = pytest.mark.skipif(
    not FABSCAN.is_dir(), reason=f"real FabScanPi frames not found at {FABSCAN}"
)
FABSCAN_BOARD = Board("chessboard", (10, 8), 7.0)


def fabscan_image(number: int) -> np.ndarray:
    """FabScanPi frame ``number`` as BGR 1640 rows × 1232 columns, its stripes vertical."""
    path = FABSCAN / "images" / f"calibration_{number:03d}.jpg"
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(path)
    return cv2.flip(cv2.transpose(image), 1)


def red_laser_difference(bgr: np.ndarray) -> np.ndarray:
    """The stripe image of a red-laser colour frame taken without an ambient frame.

    The FabScanPi's laser frames are taken in the dark (background about 1 DN), so no ambient
    is subtracted, and the lit pattern frame cannot stand in for one. The red channel is used:
    its centres lie closer to a smooth curve than the luma (grey) image's (median residual
    0.35 against 0.40 px for Steger). Red minus the other channels' maximum does worse still
    (0.60 px): it cuts out the stripe's white,
    saturated core along with the background.
    """
    return np.ascontiguousarray(bgr[:, :, 2])


def board_rows(pattern: np.ndarray) -> tuple[float, float]:
    """The image rows (px) spanned by the 10 × 8 inner chessboard corners of a pattern frame."""
    grey = cv2.cvtColor(pattern, cv2.COLOR_BGR2GRAY)
    found, corners = cv2.findChessboardCorners(cv2.resize(grey, None, fx=0.5, fy=0.5), (10, 8))
    if not found:
        raise ValueError("no 10 × 8 chessboard in the pattern frame")
    v = 2.0 * corners.reshape(-1, 2)[:, 1] + 0.5  # half-scale pixel centres to full scale
    return float(v.min()), float(v.max())


def fabscan_frames() -> list[tuple[int, np.ndarray, tuple[float, float]]]:
    """(frame number, red stripe image, board rows) for each laser frame of the data set."""
    out = []
    for number in FABSCAN_PATTERNS:
        rows = board_rows(fabscan_image(number))
        for laser in (number + 1, number + 2):
            out.append((laser, red_laser_difference(fabscan_image(laser)), rows))
    return out


def fabscan_camera() -> tuple[CameraModel, LaserPlane]:
    """The scanner's camera and its laser 0 plane (camera frame) from its own configuration.

    Its principal point (625.5, 808.4) is near the centre of the turned 1232 × 1640 image
    (615.5, 819.5), not of the stored 1640 × 1232 one (819.5, 615.5): the matrix is for the
    frames as the scanner processes them, turned, as ``fabscan_image`` returns them.
    """
    config = json.loads((FABSCAN / "reference_dummy.config.json").read_text())["calibration"]
    camera = CameraModel(
        "fabscan", 1232, 1640, np.array(config["camera_matrix"]), config["distortion_vector"]
    )
    plane = config["laser_planes"][0]
    return camera, LaserPlane(0, plane["normal"], plane["distance"])


def load_fabscan_views() -> dict[int, list[PlaneView]]:
    """Per laser, a PlaneView for each FabScanPi pattern frame, with its detected board pose and
    its stripe found with the default settings."""
    camera, _ = fabscan_camera()
    views: dict[int, list[PlaneView]] = {0: [], 1: []}
    for number in FABSCAN_PATTERNS:
        detection = detect(FABSCAN_BOARD, fabscan_image(number), f"{number:03d}")
        assert detection is not None, number
        T_cam_board = board_pose(detection, camera)
        for laser in (0, 1):
            views[laser].append(
                PlaneView(
                    name=f"{number + 1 + laser:03d}",
                    camera_index=0,
                    camera=camera,
                    T_sensor_cam=np.eye(4),  # the scanner's planes are in its camera's frame
                    T_cam_board=T_cam_board,
                    pixels=stripe_pixels(
                        red_laser_difference(fabscan_image(number + 1 + laser)), None
                    ),
                )
            )
    return views


def in_turntable_cylinder(points_mm: np.ndarray) -> np.ndarray:
    """(N,) bool: the turntable-frame points (N, 3) mm the data set's check takes."""
    radius = np.hypot(points_mm[:, 0], points_mm[:, 1])
    return (points_mm[:, 2] > ABOVE_TABLE_MM) & (radius < TURNTABLE_RADIUS_MM)


def cross_laser_agreement(laser0_mm: np.ndarray, laser1_mm: np.ndarray) -> dict[str, float]:
    """Nearest-neighbour distances (mm) from each laser's points (N, 3), in the turntable
    frame, to the other laser's cloud, over the points :func:`in_turntable_cylinder` keeps:
    median and 90th percentile each way, and the points each laser has there."""
    a, b = laser0_mm[in_turntable_cylinder(laser0_mm)], laser1_mm[in_turntable_cylinder(laser1_mm)]
    from_0, _ = cKDTree(b).query(a)
    from_1, _ = cKDTree(a).query(b)
    return {
        "points_0": len(a),
        "points_1": len(b),
        "median_0_to_1": float(np.median(from_0)),
        "p90_0_to_1": float(np.percentile(from_0, 90)),
        "median_1_to_0": float(np.median(from_1)),
        "p90_1_to_0": float(np.percentile(from_1, 90)),
    }


def reference_centres(image: np.ndarray, laser: int) -> tuple[np.ndarray, np.ndarray]:
    """The data set's plain reference pipeline on one turned B, G, R frame of laser 0 or 1:
    the red channel, a 5 × 5 Gaussian blur, pixels below 25 DN dropped, per row the centre of
    mass in the laser's image half (laser 0 the right, laser 1 the left). The rows with a
    centre, and the centres (px)."""
    red = cv2.GaussianBlur(image[:, :, 2], (5, 5), 0).astype(np.float64)
    red[red < 25] = 0
    half = red.shape[1] // 2
    if laser == 0:
        red[:, :half] = 0
    else:
        red[:, half:] = 0
    mass = red.sum(axis=1)
    rows = np.flatnonzero(mass > 0)
    return rows, red[rows] @ np.arange(red.shape[1]) / mass[rows]


def reference_scan_points() -> tuple[np.ndarray, np.ndarray]:
    """Each laser's turntable-frame points (N, 3) mm by the data set's plain reference
    pipeline: :func:`reference_centres`, the ray through each centre (no undistortion, as the
    scanner ran) met with the laser's plane, carried onto the turntable and turned back by the
    frame's angle (1.8° per frame number)."""
    config = json.loads((FABSCAN_SCAN / "config.json").read_text())["calibration"]
    K = np.array(config["camera_matrix"])
    R, t = np.array(config["platform_rotation"]), np.array(config["platform_translation"])
    clouds = []
    for laser in (0, 1):
        plane = config["laser_planes"][laser]
        normal, distance = np.array(plane["normal"]), plane["distance"]
        points = []
        for path in sorted((FABSCAN_SCAN / f"laser{laser}").glob("*.jpg")):
            image = cv2.flip(cv2.transpose(cv2.imread(str(path))), 1)
            rows, u = reference_centres(image, laser)
            xy = (np.column_stack((u, rows)) - K[:2, 2]) / np.diag(K)[:2]
            rays = np.column_stack((xy, np.ones(len(xy))))
            on_table = (rays * (distance / (rays @ normal))[:, None] - t) @ R
            turn = Rotation.from_euler("z", 1.8 * int(path.stem[-3:]), degrees=True)
            points.append(turn.apply(on_table))
        clouds.append(np.concatenate(points))
    return clouds[0], clouds[1]


def lasers_lit_together(session: Path, out: Path) -> Path:
    """The imported FabScanPi ``session`` as if both lasers had been lit at once: per turntable
    position one frame (laser -2), each pixel the brighter of the two lasers' frames. They were
    taken in the dark, so that is the light both stripes give together, up to its clipping."""
    reader = SessionReader(session)
    with SessionWriter(
        out,
        rig_name=reader.rig_name,
        cameras=reader.cameras,
        lasers=reader.lasers,
        lasers_together=True,
        calibration=lambda folder: shutil.copytree(
            session / CALIBRATION_DIR, folder, dirs_exist_ok=True
        ),
    ) as writer:
        for sweep, frames in reader.sweeps().items():
            first = frames[0]
            writer.write_frame(
                np.maximum.reduce([reader.read_image(frame) for frame in frames]),
                sweep=sweep,
                camera=first.camera,
                laser=ALL_LASERS,
                t_ns=first.t_ns,
                exposure_us=first.exposure_us,
                pose=first.pose,
            )
    return out
