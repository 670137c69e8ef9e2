"""Calibration views for tests and benchmarks: the bundled simulated calibration session view
by view, with the board's detected and true poses, and OpenCV's own sample views: the left
camera's, and the stereo pairs calibrated."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stripescan.calibration.intrinsics import calibrate_intrinsics
from stripescan.calibration.laser_planes import PlaneView
from stripescan.calibration.rig_calibration import LaserPlane, RigCalibration, load_rig_calibration
from stripescan.calibration.stereo import StereoResult, calibrate_stereo
from stripescan.calibration.targets import (
    Board,
    Detection,
    ViewSet,
    board_pose,
    detect,
    detect_views,
    load_board,
)
from stripescan.config.scene import load_scene
from stripescan.drivers.session import SessionReader
from stripescan.triangulation.stripes import StripeSettings, extract_stripe
from stripescan.utils.transforms import invert, pose_to_matrix
from stripescan.workflows.calibration_images import images_from_folder
from tests.conftest import ROOT, SESSIONS, SHARED_DATA

CALIBRATION = SESSIONS / "calibration"
SIM_BOARD = Board("chessboard", (12, 8), 28.0)
BOARDS = ROOT / "fixtures" / "boards"
OPENCV_STEREO = SHARED_DATA / "opencv_stereo"


def angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """Angle between two plane normals, whichever way each points (deg)."""
    return math.degrees(math.acos(min(1.0, abs(float(u @ v)))))


def plane_error(fitted: LaserPlane, truth: LaserPlane) -> tuple[float, float]:
    """(deg, mm): the normals' angle and the offsets' difference, the fitted normal signed
    like the true one."""
    sign = 1.0 if fitted.normal @ truth.normal >= 0 else -1.0
    return angle_deg(fitted.normal, truth.normal), abs(sign * fitted.offset_mm - truth.offset_mm)


@dataclass(frozen=True, eq=False)
class SimView:
    """One sweep and camera of the calibration session: the board's detection and its detected
    and true pose in the camera, the flange pose, and the ambient and laser frames (laser id
    -> image)."""

    name: str
    camera_index: int
    T_world_flange: np.ndarray
    detection: Detection
    T_cam_board: np.ndarray
    T_cam_board_true: np.ndarray
    ambient: np.ndarray
    lasers: dict[int, np.ndarray]


def calibration_session() -> tuple[RigCalibration, list[SimView]]:
    """The true rig and every (sweep, camera) view in which the board is detected, with the
    board pose from the ambient frame by ``board_pose`` on the true intrinsics."""
    session = SessionReader(CALIBRATION)
    rig = load_rig_calibration(CALIBRATION / "calibration" / "rig.yaml")
    target = load_scene(CALIBRATION / "truth" / "scene.yaml").target
    # The simulator's target frame has its origin at the board's centre; the board frame of
    # calibration.targets at corner 0, the axes alike.
    columns, rows = SIM_BOARD.inner_corners
    centre = [(columns - 1) * SIM_BOARD.square_mm / 2, (rows - 1) * SIM_BOARD.square_mm / 2, 0]
    T_world_board = target.T_world_target @ pose_to_matrix(-np.array(centre), [0, 0, 0, 1])
    views = []
    for sweep, frames in session.sweeps().items():
        for frame in (f for f in frames if f.laser == -1):
            k = rig.camera(frame.camera)
            ambient = session.read_image(frame)
            detection = detect(SIM_BOARD, ambient, f"{sweep}/{frame.camera}")
            assert detection is not None, detection
            T_world_cam = frame.T_world_flange @ rig.T_flange_cam(k)
            views.append(
                SimView(
                    name=detection.name,
                    camera_index=k,
                    T_world_flange=frame.T_world_flange,
                    detection=detection,
                    T_cam_board=board_pose(detection, rig.cameras[k]),
                    T_cam_board_true=invert(T_world_cam) @ T_world_board,
                    ambient=ambient,
                    lasers={
                        f.laser: session.read_image(f)
                        for f in frames
                        if f.camera == frame.camera and f.laser >= 0
                    },
                )
            )
    return rig, views


def stripe_pixels(
    laser: np.ndarray, ambient: np.ndarray | None, settings: StripeSettings | None = None
) -> np.ndarray:
    """The centres (N, 2) px of a laser frame's stripe, found as triangulation finds them."""
    return extract_stripe(laser, ambient, settings=settings or StripeSettings()).pixels()


def plane_views(rig: RigCalibration, views: list[SimView], laser: int, *, true_pose: bool) -> list:
    return [
        PlaneView(
            name=f"{view.name}/laser{laser}",
            camera_index=view.camera_index,
            camera=rig.cameras[view.camera_index],
            T_sensor_cam=rig.T_sensor_cam[view.camera_index],
            T_cam_board=view.T_cam_board_true if true_pose else view.T_cam_board,
            pixels=stripe_pixels(view.lasers[laser], view.ambient),
        )
        for view in views
    ]


def left_views() -> ViewSet:
    board = load_board(BOARDS / "opencv-chessboard.yaml")
    images = [(n, im) for n, im in images_from_folder(OPENCV_STEREO) if n.startswith("left")]
    # OpenCV's sample detects with findChessboardCorners + cornerSubPix; see calibration.targets.
    return detect_views(board, images, chessboard_method="subpix")


def opencv_stereo() -> StereoResult:
    """OpenCV's stereo pairs calibrated: each camera's intrinsics (fx = fy, as OpenCV's sample
    calibrates), then the pair, left02.jpg with right02.jpg and so on."""
    board = load_board(BOARDS / "opencv-chessboard.yaml")
    images = images_from_folder(OPENCV_STEREO)
    views, cameras = [], []
    for side in ("left", "right"):
        found = detect_views(board, [(n, im) for n, im in images if n.startswith(side)])
        views.append(found)
        cameras.append(calibrate_intrinsics(found, side, fix_aspect_ratio=True).camera)
    return calibrate_stereo(*views, *cameras, pair_names=lambda name: name.replace("left", "right"))
