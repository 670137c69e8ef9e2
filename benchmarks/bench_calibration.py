"""Calibration accuracy: the whole routine on the bundled calibration session against its
truth, OpenCV's left sample camera against OpenCV's published calibration (the peer, measured
by OpenCV on the same images) and its stereo pairs (rectified row error: ROS
camera_calibration's epipolar figure), the FabScanPi's laser 0 against the scanner's own plane, and
the hand–eye of a real robot's ChArUco set (eye-to-hand) against the limits of ROS-Industrial's
own test of that set (its "baseline" here: sqrt(cost per observation) 1.5 px, 6 mm and 1.5°
between each view's predicted and PnP target pose on average) and its README's base -> camera
position."""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.spatial.transform import Rotation

from benchmarks.figures import Figure
from stripescan.calibration.handeye import calibrate_handeye
from stripescan.calibration.intrinsics import calibrate_intrinsics
from stripescan.calibration.laser_planes import calibrate_laser_plane
from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.calibration.targets import load_board
from stripescan.drivers.session import SessionReader
from stripescan.workflows.calibration_routine import CalibrationData, calibrate
from tests.conftest import ROOT, SESSIONS, SHARED_DATA
from tests.helpers.calibration_views import left_views, opencv_stereo, plane_error
from tests.helpers.charuco_handeye import BASE_TO_CAMERA_MM, CHARUCO, charuco_views
from tests.helpers.fabscan import FABSCAN_BOARD, fabscan_camera, load_fabscan_views

SESSION = SESSIONS / "calibration"
OPENCV_RMS_PX, OPENCV_FX = 0.39259, 535.9157  # OpenCV's published left-camera calibration


def _simulated() -> list[Figure]:
    truth = load_rig_calibration(SESSION / "calibration" / "rig.yaml")
    board = load_board(ROOT / "fixtures" / "boards" / "calibration-chessboard.yaml")
    started = time.perf_counter()
    run = calibrate(CalibrationData.open(SessionReader(SESSION), board), truth)
    seconds = time.perf_counter() - started
    rig = run.rig
    focal = max(
        abs(f.K[0, 0] / t.K[0, 0] - 1) for f, t in zip(rig.cameras, truth.cameras, strict=True)
    )
    centre = max(
        np.abs(f.K[:2, 2] - t.K[:2, 2]).max()
        for f, t in zip(rig.cameras, truth.cameras, strict=True)
    )
    planes = [plane_error(f, t) for f, t in zip(rig.lasers, truth.lasers, strict=True)]
    error = np.linalg.inv(truth.T_flange_sensor) @ rig.T_flange_sensor
    return [
        Figure("calibration_sim_focal_error", 100 * focal, "%"),
        Figure("calibration_sim_principal_point_error", float(centre), "px"),
        Figure("calibration_sim_laser_normal_error", max(d for d, _ in planes), "deg"),
        Figure("calibration_sim_laser_offset_error", max(mm for _, mm in planes), "mm"),
        Figure(
            "calibration_sim_handeye_rotation_error",
            float(np.degrees(Rotation.from_matrix(error[:3, :3]).magnitude())),
            "deg",
        ),
        Figure(
            "calibration_sim_handeye_translation_error",
            float(np.linalg.norm(truth.T_flange_sensor[:3, 3] - rig.T_flange_sensor[:3, 3])),
            "mm",
        ),
        Figure("calibration_sim_all_steps_time", seconds, "s"),
    ]


def _real() -> list[Figure]:
    if not (SHARED_DATA / "opencv_stereo").is_dir():
        return []
    left = calibrate_intrinsics(
        left_views(), "left", fix_aspect_ratio=True, outlier_factor=math.inf
    )
    _, reference = fabscan_camera()
    views = load_fabscan_views()
    laser0 = calibrate_laser_plane(0, views[0], board=FABSCAN_BOARD)
    degrees, mm = plane_error(laser0.plane, reference)
    stereo = opencv_stereo()
    return [
        Figure("calibration_opencv_left_rms", left.rms_px, "px", baseline=OPENCV_RMS_PX),
        Figure("calibration_opencv_left_fx", float(left.camera.K[0, 0]), "px", baseline=OPENCV_FX),
        Figure("calibration_opencv_stereo_rms", stereo.rms_px, "px"),
        Figure("calibration_opencv_stereo_rectified_row_error", stereo.rectified_row_px, "px"),
        Figure("calibration_opencv_stereo_baseline", stereo.baseline_mm, "mm"),
        Figure("calibration_fabscan_laser0_normal_error", degrees, "deg"),
        Figure("calibration_fabscan_laser0_offset_error", mm, "mm"),
    ]


def _charuco() -> list[Figure]:
    if not CHARUCO.is_dir():
        return []
    started = time.perf_counter()
    result = calibrate_handeye(charuco_views(), mount="eye_to_hand")
    seconds = time.perf_counter() - started
    off = float(np.linalg.norm(result.T_mount_sensor[:3, 3] - BASE_TO_CAMERA_MM))
    return [
        # Ceres's cost per observation: half the squared residuals over their count (u, v apart)
        Figure("calibration_charuco_sqrt_cost_per_obs", result.rms_px / 2.0, "px", 1.5),
        Figure("calibration_charuco_pose_error_mean", result.mean_pose_error_mm, "mm", 6.0),
        Figure("calibration_charuco_pose_error_mean_rotation", result.mean_pose_error_deg, "deg",
               1.5),
        Figure("calibration_charuco_base_to_camera_from_reference", off, "mm"),
        Figure("calibration_charuco_dropped_views", len(result.dropped), "views"),
        Figure("calibration_charuco_time", seconds, "s"),
    ]  # fmt: skip


def run() -> list[Figure]:
    return _simulated() + _real() + _charuco()
