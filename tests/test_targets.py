"""Calibration targets: board geometry and files, detection, board poses."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.calibration.targets import (
    BOARD_KINDS,
    Board,
    Detection,
    board_pose,
    detect,
    detect_views,
    load_board,
)
from stripescan.drivers.session import SessionReader
from stripescan.utils.validation import FieldError
from tests.conftest import ROOT, SESSIONS

BOARDS = ROOT / "fixtures" / "boards"


def _chessboard_image(columns: int, rows: int, square_px: int, margin_px: int) -> np.ndarray:
    """A white-bordered chessboard of (columns, rows) inner corners, black top-left square."""
    height = (rows + 1) * square_px + 2 * margin_px
    width = (columns + 1) * square_px + 2 * margin_px
    image = np.full((height, width), 255, np.uint8)
    for r in range(rows + 1):
        for c in range(columns + 1):
            if (r + c) % 2 == 0:
                y, x = margin_px + r * square_px, margin_px + c * square_px
                image[y : y + square_px, x : x + square_px] = 0
    return image


def test_object_points_are_row_major_in_mm() -> None:
    points = Board("chessboard", (4, 3), 25.0).object_points()
    assert points.shape == (12, 3)
    np.testing.assert_array_equal(points[1], [25.0, 0.0, 0.0])
    np.testing.assert_array_equal(points[4], [0.0, 25.0, 0.0])
    np.testing.assert_array_equal(points[-1], [75.0, 50.0, 0.0])


def test_asymmetric_rows_are_offset_by_one_pitch() -> None:
    points = Board("asymmetric_circles", (4, 3), 10.0).object_points()
    np.testing.assert_array_equal(points[:5, :2], [[0, 0], [20, 0], [40, 0], [60, 0], [10, 10]])


@pytest.mark.parametrize(
    ("arguments", "field"),
    [
        (("hexagons", (4, 3), 25.0), "kind"),
        (("chessboard", (1, 3), 25.0), "inner_corners"),
        (("chessboard", (4, 3), -1.0), "square_mm"),
        (("charuco", (4, 3), 25.0, 30.0, "DICT_4X4_50"), "marker_mm"),
        (("charuco", (4, 3), 25.0, 18.0, "DICT_NONE"), "dictionary"),
        (("chessboard", (4, 3), 25.0, 18.0), "marker_mm"),
    ],
)
def test_board_rejects_bad_fields(arguments: tuple, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        Board(*arguments)


def test_bundled_board_files() -> None:
    """One file per kind, each documenting it."""
    assert load_board(BOARDS / "calibration-chessboard.yaml") == Board("chessboard", (12, 8), 28)
    assert load_board(BOARDS / "opencv-chessboard.yaml") == Board("chessboard", (9, 6), 25)
    assert load_board(BOARDS / "ros-industrial-charuco.yaml") == Board(
        "charuco", (4, 6), 36.195, 18.256, "DICT_6X6_250"
    )
    assert load_board(BOARDS / "ros-industrial-modified-circles.yaml") == Board(
        "modified_circles", (10, 10), 25
    )
    assert load_board(BOARDS / "opencv-asymmetric-circles.yaml") == Board(
        "asymmetric_circles", (4, 11), 20
    )
    assert load_board(BOARDS / "circles.yaml") == Board("circles", (7, 6), 30)
    kinds = {load_board(path).kind for path in BOARDS.glob("*.yaml")}
    assert kinds == set(BOARD_KINDS)


@pytest.mark.parametrize(
    ("text", "field"),
    [
        ("kind: hexagons\ninner_corners: [4, 3]\nsquare_mm: 20\n", "kind"),
        ("kind: chessboard\ninner_corners: [4]\nsquare_mm: 20\n", "inner_corners"),
        ("kind: chessboard\ninner_corners: [4, 1]\nsquare_mm: 20\n", "inner_corners[1]"),
        ("kind: chessboard\ninner_corners: [4, 3]\nsquare_mm: 0\n", "square_mm"),
        ("kind: chessboard\ninner_corners: [4, 3]\n", "square_mm"),
        ("kind: charuco\ninner_corners: [4, 3]\nsquare_mm: 20\nmarker_mm: 15\n", "dictionary"),
        ("kind: circles\ninner_corners: [4, 3]\nsquare_mm: 20\nmarker_mm: 15\n", "marker_mm"),
    ],
)
def test_board_file_errors_name_file_and_field(tmp_path, text: str, field: str) -> None:
    path = tmp_path / "board.yaml"
    path.write_text(text)
    with pytest.raises(FieldError) as caught:
        load_board(path)
    assert caught.value.path == path
    assert caught.value.field == field
    assert str(path) in str(caught.value)


def test_charuco_board_file(tmp_path) -> None:
    path = tmp_path / "board.yaml"
    path.write_text(
        "kind: charuco\ninner_corners: [4, 3]\nsquare_mm: 20\nmarker_mm: 15\n"
        "dictionary: DICT_4X4_50\n"
    )
    assert load_board(path) == Board("charuco", (4, 3), 20.0, 15.0, "DICT_4X4_50")


def test_chessboard_detection_orders_corners_from_the_top_left() -> None:
    board = Board("chessboard", (6, 4), 10.0)
    image = _chessboard_image(6, 4, square_px=30, margin_px=40)
    expected = np.array(
        [[40 + 30 * (c + 1) - 0.5, 40 + 30 * (r + 1) - 0.5] for r in range(4) for c in range(6)]
    )
    for turned in (image, np.ascontiguousarray(image[::-1, ::-1])):
        detection = detect(board, turned, "view")
        assert detection is not None
        assert detection.image_size == (image.shape[1], image.shape[0])
        np.testing.assert_array_equal(detection.ids, np.arange(24))
        np.testing.assert_array_equal(detection.object_points, board.object_points())
        # A half-turned board is the same grid; corner 0 stays at the image's top-left end.
        np.testing.assert_allclose(detection.image_points, expected, atol=0.1)


def test_bgr_image_is_accepted() -> None:
    image = cv2.cvtColor(_chessboard_image(6, 4, 30, 40), cv2.COLOR_GRAY2BGR)
    assert detect(Board("chessboard", (6, 4), 10.0), image, "bgr") is not None


def test_charuco_detection_gives_ids_and_their_object_points() -> None:
    board = Board("charuco", (5, 4), 30.0, 22.0, "DICT_4X4_50")
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    charuco = cv2.aruco.CharucoBoard((6, 5), 30.0, 22.0, dictionary)
    # 40 px per square, 60 px margin: inner corner (c, r) at 60 + 40 (c + 1) px.
    image = charuco.generateImage((6 * 40 + 120, 5 * 40 + 120), marginSize=60)
    detection = detect(board, image, "charuco")
    assert detection is not None
    assert len(detection.ids) == 20
    order = np.argsort(detection.ids)
    np.testing.assert_array_equal(detection.ids[order], np.arange(20))
    np.testing.assert_array_equal(detection.object_points, board.object_points()[detection.ids])
    row, column = np.divmod(detection.ids, 5)
    expected = np.column_stack((60 + 40 * (column + 1), 60 + 40 * (row + 1))) - 0.5
    np.testing.assert_allclose(detection.image_points, expected, atol=0.5)


def test_circle_grid_detection() -> None:
    board = Board("circles", (5, 4), 10.0)
    image = np.full((300, 360), 255, np.uint8)
    for r in range(4):
        for c in range(5):
            cv2.circle(image, (60 + 60 * c, 60 + 60 * r), 15, 0, -1, cv2.LINE_AA)
    detection = detect(board, image, "dots")
    assert detection is not None
    np.testing.assert_allclose(detection.image_points[0], [60, 60], atol=0.5)
    np.testing.assert_allclose(detection.image_points[-1], [300, 240], atol=0.5)


def test_blank_view_is_not_found_by_name() -> None:
    board = Board("chessboard", (6, 4), 10.0)
    views = detect_views(
        board,
        [
            ("board.png", _chessboard_image(6, 4, 30, 40)),
            ("blank.png", np.zeros((240, 320), np.uint8)),
        ],
    )
    assert [d.name for d in views.detections] == ["board.png"]
    assert views.not_found == ("blank.png",)


def test_board_pose_recovers_a_projected_pose() -> None:
    camera = CameraModel.from_fov("cam", 640, 480, 60.0, dist=[-0.1, 0.02, 0.001, -0.001, 0.0])
    board = Board("chessboard", (9, 6), 25.0)
    rotation = cv2.Rodrigues(np.array([0.3, -0.2, 0.1]))[0]
    T_true = np.eye(4)
    T_true[:3, :3] = rotation
    T_true[:3, 3] = [-90.0, -50.0, 600.0]
    objects = board.object_points()
    pixels = camera.project(objects @ rotation.T + T_true[:3, 3])
    T = board_pose(Detection("synthetic", pixels, objects, np.arange(54), (640, 480)), camera)
    np.testing.assert_allclose(T, T_true, atol=1e-6)


def test_simulated_board_order_and_pose_agree_across_views() -> None:
    """Every ambient view of both cameras puts corner 0 at the same world point, with the
    board's x along world x and its z into the table: a stable order and correct poses."""
    session = SessionReader(SESSIONS / "calibration")
    rig = load_rig_calibration(session.calibration_dir / "rig.yaml")
    board = load_board(BOARDS / "calibration-chessboard.yaml")
    poses = []
    for frame in session.frames:
        if frame.laser != -1:
            continue
        detection = detect(board, session.read_image(frame), frame.file)
        assert detection is not None, frame.file
        k = rig.camera(frame.camera)
        poses.append(
            frame.T_world_flange @ rig.T_flange_cam(k) @ board_pose(detection, rig.cameras[k])
        )
    assert len(poses) == 16
    poses = np.array(poses)
    # The scene puts the board's centre at (500, 500, 14) mm, x along world x, y along -y.
    origin = np.array([500 - 5.5 * 28, 500 + 3.5 * 28, 14.0])
    assert np.max(np.linalg.norm(poses[:, :3, 3] - origin, axis=1)) < 0.5
    np.testing.assert_allclose(poses[:, :3, 0], np.tile([1.0, 0.0, 0.0], (16, 1)), atol=2e-3)
    np.testing.assert_allclose(poses[:, :3, 2], np.tile([0.0, 0.0, -1.0], (16, 1)), atol=2e-3)


def _modified_grid_image(columns: int, rows: int, turn: int) -> np.ndarray:
    """A modified circle grid of (columns, rows) dots 50 px apart, the top-left dot (the
    origin) larger, turned by ``turn`` quarter turns (numpy's rot90, counter-clockwise)."""
    image = np.full((rows * 50 + 60, columns * 50 + 60), 255, np.uint8)
    for r in range(rows):
        for c in range(columns):
            radius = 17 if (r, c) == (0, 0) else 11
            cv2.circle(image, (55 + 50 * c, 55 + 50 * r), radius, 0, -1, cv2.LINE_AA)
    return np.ascontiguousarray(np.rot90(image, turn))


@pytest.mark.parametrize(
    ("size", "turn"),
    [((5, 4), 0), ((5, 4), 2), ((5, 5), 0), ((5, 5), 1), ((5, 5), 2), ((5, 5), 3)],
)
def test_a_modified_circle_grid_starts_at_its_big_dot_in_every_view(size, turn):
    """Corner 0 is the larger dot whichever way the board is turned, and the frame stays the
    board's own: x along the big dot's row, y down its column (so z into the image)."""
    columns, rows = size
    board = Board("modified_circles", size, 20.0)
    image = _modified_grid_image(columns, rows, turn)
    detection = detect(board, image, "view")
    assert detection is not None
    # where the big dot went from (55, 55) of the unturned image, height H and width W
    height, width = _modified_grid_image(columns, rows, 0).shape
    big = {0: (55, 55), 1: (55, width - 56), 2: (width - 56, height - 56), 3: (height - 56, 55)}
    np.testing.assert_allclose(detection.image_points[0], big[turn], atol=0.7)
    x = detection.image_points[1] - detection.image_points[0]
    y = detection.image_points[columns] - detection.image_points[0]
    assert np.linalg.norm(x) == pytest.approx(50, abs=1)
    assert np.linalg.norm(y) == pytest.approx(50, abs=1)
    assert x[0] * y[1] - x[1] * y[0] > 0  # z = x × y into the image


def test_a_modified_grid_without_a_big_dot_is_not_found():
    board = Board("modified_circles", (5, 4), 20.0)
    image = _modified_grid_image(5, 4, 0)
    cv2.circle(image, (55, 55), 17, 255, -1)
    cv2.circle(image, (55, 55), 11, 0, -1, cv2.LINE_AA)
    assert detect(board, image, "plain") is None
