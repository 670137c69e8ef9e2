"""The real robot hand–eye set of ../shared/data/industrial_calibration_charuco: 16 images of a
ChArUco board on a robot's wrist seen by a camera fixed in the cell (eye-to-hand), with the
wrist poses, the camera's calibrated intrinsics and the board's geometry (cal_data.yaml)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.handeye import HandEyeView
from stripescan.calibration.targets import Board, detect
from stripescan.utils.transforms import pose_to_matrix
from tests.conftest import SHARED_DATA

CHARUCO = SHARED_DATA / "industrial_calibration_charuco"
needs_charuco = pytest.mark.skipif(
    not CHARUCO.is_dir(), reason=f"real ChArUco hand-eye set not found at {CHARUCO}"
)
# The data set's own figures (its README): base -> camera about (-19, 1269, 286) mm; view 15 is
# an outlier, its PnP pose 41 mm from the prediction; view 2 shows 4 corners.
BASE_TO_CAMERA_MM = (-19.0, 1269.0, 286.0)
OUTLIER_VIEW = "15"


def charuco_board() -> Board:
    """cal_data.yaml's target: 5 columns × 7 rows of 36.195 mm squares (4 × 6 inner corners),
    18.256 mm markers of dictionary 10, DICT_6X6_250."""
    finder = yaml.safe_load((CHARUCO / "cal_data.yaml").read_text())["target_finder"]
    assert finder["dictionary"] == cv2.aruco.DICT_6X6_250
    return Board(
        "charuco",
        (finder["cols"] - 1, finder["rows"] - 1),
        1000.0 * finder["chessboard_dim"],
        1000.0 * finder["aruco_marker_dim"],
        "DICT_6X6_250",
    )


def charuco_camera() -> CameraModel:
    """The camera of cal_data.yaml's intrinsics (calibrated, no distortion), 1600 × 1200 px."""
    intrinsics = yaml.safe_load((CHARUCO / "cal_data.yaml").read_text())["intrinsics"]
    K = np.array(
        [
            [intrinsics["fx"], 0, intrinsics["cx"]],
            [0, intrinsics["fy"], intrinsics["cy"]],
            [0, 0, 1],
        ]
    )
    return CameraModel("mako", 1600, 1200, K, np.zeros(5))


def charuco_views() -> list[HandEyeView]:
    """A view per image the board is found in, named by its number, with its wrist pose
    (base -> tool0, metres in the file, mm here)."""
    board, camera = charuco_board(), charuco_camera()
    views = []
    for item in yaml.safe_load((CHARUCO / "cal_data.yaml").read_text())["data"]:
        name = item["image"].removeprefix("images/").removesuffix(".png")
        detection = detect(board, cv2.imread(str(CHARUCO / item["image"])), name)
        pose = yaml.safe_load((CHARUCO / item["pose"]).read_text())
        T_base_tool0 = pose_to_matrix(
            [1000.0 * pose[axis] for axis in "xyz"], [pose[q] for q in ("qx", "qy", "qz", "qw")]
        )
        if detection is not None:
            views.append(HandEyeView(name, T_base_tool0, detection, camera, np.eye(4)))
    return views
