"""Calibration targets: the board's geometry, its file, and finding it in an image.

Board frame (mm): the origin is corner (or dot) id 0, x along a row of the grid (increasing
column), y down the columns (increasing row), z = 0 on the printed face, so the grid's z axis
points into the board, away from a camera that sees the printed face. Ids run row by row:
``id = row * columns + column``, the order in which OpenCV's detectors report them.

A chessboard or symmetric circle grid looks the same after a half turn, so a detector may report
its corners starting from either end. :func:`detect` settles the order from the image (corner 0
is the end nearer the image's top-left, see :func:`_canonical_order`), which makes the order
agree across views of similar roll and across the two cameras of a rig; it cannot know which
physical end of the board is which. That is enough for intrinsics (``calibrateCamera`` takes each
view's pose as free) and for laser planes (only the board's plane matters); stereo checks each
pair itself (``calibration.stereo``). ChArUco corners carry their marker ids and have no such
ambiguity, and neither has ROS-Industrial's modified circle grid (``modified_circles``), whose
one larger dot marks the origin: corner 0 is that dot whatever the view, x runs along its row
and y along its column, and on a square grid x and y are told apart by keeping z into the board,
away from the camera. Both fix the board's frame for hand–eye and stereo across any views.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

from stripescan.utils.validation import FieldError, is_int, is_positive_finite
from stripescan.utils.yaml_fields import FieldReader

from .camera_model import FISHEYE, CameraModel

BOARD_KINDS = ("chessboard", "charuco", "circles", "asymmetric_circles", "modified_circles")

#: Kinds whose grid maps onto itself under a half turn (id k <-> N-1-k).
HALF_TURN_SYMMETRIC = ("chessboard", "circles")

#: Chessboard detection methods: "sb" (findChessboardCornersSB, the default) and "subpix"
#: (findChessboardCorners + cornerSubPix, as OpenCV's calibration sample does).
CHESSBOARD_METHODS = ("sb", "subpix")

_SB_FLAGS = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
# The settings of OpenCV's calibration sample (samples/cpp/calibration.cpp): with them its
# published result for left01..14.jpg is reproduced to 0.0003 px RMS (tests/test_intrinsics.py).
_CLASSIC_FLAGS = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
_SUBPIX_WINDOW = (11, 11)
_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.1)


@dataclass(frozen=True)
class Board:
    """A planar calibration target.

    ``inner_corners`` is (columns, rows): inner corners of a chessboard, squares - 1 of a ChArUco
    board (OpenCV's ``CharucoBoard((columns + 1, rows + 1), …)``), dots of a circle grid (a
    modified circle grid's larger origin dot among them). ``square_mm`` is the square side (mm)
    or, for circle grids, the dot pitch: the spacing of neighbouring dots along a column (an
    asymmetric grid's dots in one row are 2 * square_mm apart, its rows square_mm apart and
    offset by square_mm, as in OpenCV's calibration sample). ``marker_mm`` and ``dictionary``
    (an OpenCV name such as "DICT_4X4_50") are for ChArUco only.
    """

    kind: str
    inner_corners: tuple[int, int]
    square_mm: float
    marker_mm: float | None = None
    dictionary: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in BOARD_KINDS:
            raise FieldError("kind", f"one of {', '.join(BOARD_KINDS)}", self.kind)
        corners = tuple(self.inner_corners)
        if len(corners) != 2:
            raise FieldError("inner_corners", "[columns, rows]", repr(self.inner_corners))
        for k, n in enumerate(corners):
            if not is_int(n) or n < 2:
                raise FieldError(f"inner_corners[{k}]", "an integer >= 2", n)
        object.__setattr__(self, "inner_corners", (int(corners[0]), int(corners[1])))
        if not is_positive_finite(self.square_mm):
            raise FieldError("square_mm", "a positive length in mm", self.square_mm)
        object.__setattr__(self, "square_mm", float(self.square_mm))
        if self.kind == "charuco":
            if not (is_positive_finite(self.marker_mm) and self.marker_mm < self.square_mm):
                raise FieldError(
                    "marker_mm",
                    f"a length between 0 and square_mm ({self.square_mm})",
                    self.marker_mm,
                )
            if not (
                isinstance(self.dictionary, str)
                and self.dictionary.startswith("DICT_")
                and hasattr(cv2.aruco, self.dictionary)
            ):
                raise FieldError(
                    "dictionary",
                    "an OpenCV ArUco dictionary name such as DICT_4X4_50",
                    self.dictionary,
                )
            object.__setattr__(self, "marker_mm", float(self.marker_mm))
        else:
            for key in ("marker_mm", "dictionary"):
                if getattr(self, key) is not None:
                    raise FieldError(key, f"no {key} for a {self.kind} board", getattr(self, key))

    @property
    def count(self) -> int:
        """Number of corners (or dots) N."""
        return self.inner_corners[0] * self.inner_corners[1]

    def object_points(self) -> np.ndarray:
        """(N, 3) float64 mm in the board frame, row k being corner id k."""
        columns, rows = self.inner_corners
        row, column = np.divmod(np.arange(self.count), columns)
        x = column.astype(np.float64)
        if self.kind == "asymmetric_circles":
            x = 2.0 * column + row % 2
        points = np.column_stack((x, row.astype(np.float64), np.zeros(self.count)))
        return points * self.square_mm


def load_board(path: str | os.PathLike[str]) -> Board:
    """Read a board file: ``kind``, ``inner_corners: [columns, rows]``, ``square_mm`` and, for
    ChArUco, ``marker_mm`` and ``dictionary``.

    Any problem raises FieldError naming the file and the field.
    """
    top = FieldReader.load(path, ("kind", "inner_corners", "square_mm", "marker_mm", "dictionary"))
    return top.build(
        None,
        Board,
        kind=top.text("kind"),
        inner_corners=top.integers("inner_corners"),
        square_mm=top.number("square_mm"),
        marker_mm=top.number("marker_mm") if top.has("marker_mm") else None,
        dictionary=top.text("dictionary") if top.has("dictionary") else None,
    )


@dataclass(frozen=True, eq=False)
class Detection:
    """A board found in one view.

    ``image_points`` (M, 2) float64 px are distorted image coordinates (sub-pixel),
    ``object_points`` (M, 3) float64 mm the same corners in the board frame, ``ids`` (M,) which
    corners (0..N-1; all N, in order, for a chessboard or circle grid). ``image_size`` is
    (width, height) in px.
    """

    name: str
    image_points: np.ndarray
    object_points: np.ndarray
    ids: np.ndarray
    image_size: tuple[int, int]


def _grey(image: np.ndarray) -> np.ndarray:
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim != 2:
        raise ValueError(f"image: expected HxW or HxWx3, got shape {image.shape}")
    return image


def _canonical_order(board: Board, points: np.ndarray) -> np.ndarray:
    """``points`` (N, 2) px, reversed if needed so that corner 0 is the end of the grid nearer
    the image's top-left: the first-to-last diagonal then points down-right (positive u + v).

    Only for half-turn symmetric grids, where the detector's starting end is arbitrary.
    """
    if board.kind in HALF_TURN_SYMMETRIC and np.sum(points[-1] - points[0]) < 0:
        return points[::-1].copy()
    return points


def _from_the_big_dot(
    grey: np.ndarray, size: tuple[int, int], points: np.ndarray
) -> np.ndarray | None:
    """A modified circle grid's dots (N, 2) px, as found row by row, reordered so that the
    larger dot at one of the four corners is first, x along its row and y down its column;
    on a square grid, x and y chosen so that z = x × y points into the image (away from the
    camera). None when no corner dot is clearly the largest."""
    columns, rows = size
    grid = points.reshape(rows, columns, 2)
    corners = {
        (0, 0): grid[0, 0],
        (0, 1): grid[0, -1],
        (1, 0): grid[-1, 0],
        (1, 1): grid[-1, -1],
    }
    pitch = float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=2)))
    areas = {key: _dot_area(grey, point, pitch) for key, point in corners.items()}
    ranked = sorted(areas.values())
    if not ranked[-1] > 1.3 * ranked[-2]:
        return None
    flip_rows, flip_columns = max(areas, key=areas.get)
    grid = grid[::-1] if flip_rows else grid
    grid = grid[:, ::-1] if flip_columns else grid
    if columns == rows:
        x, y = grid[0, 1] - grid[0, 0], grid[1, 0] - grid[0, 0]
        if x[0] * y[1] - x[1] * y[0] < 0:  # y counter-clockwise of x: z towards the camera
            grid = grid.transpose(1, 0, 2)
    return np.ascontiguousarray(grid.reshape(-1, 2))


def _dot_area(grey: np.ndarray, centre: np.ndarray, pitch_px: float) -> int:
    """The area (px) of the dark dot round ``centre``: its connected pixels darker than halfway
    between the dot's centre and the paper round it, within half a pitch."""
    half = max(2, int(0.5 * pitch_px))
    u, v = int(round(centre[0])), int(round(centre[1]))
    height, width = grey.shape
    window = grey[
        max(0, v - half) : min(height, v + half + 1), max(0, u - half) : min(width, u + half + 1)
    ]
    level = 0.5 * (float(window.max()) + float(grey[v, u]))
    dark = (window < level).astype(np.uint8)
    _, labels = cv2.connectedComponents(dark)
    label = labels[v - max(0, v - half), u - max(0, u - half)]
    return 0 if label == 0 else int(np.count_nonzero(labels == label))


def _find_chessboard(
    grey: np.ndarray, size: tuple[int, int], method: str
) -> tuple[bool, np.ndarray | None]:
    if method == "sb":
        return cv2.findChessboardCornersSB(grey, size, flags=_SB_FLAGS)
    found, corners = cv2.findChessboardCorners(grey, size, flags=_CLASSIC_FLAGS)
    if not found:
        return False, None
    return True, cv2.cornerSubPix(grey, corners, _SUBPIX_WINDOW, (-1, -1), _SUBPIX_CRITERIA)


def _find_grid(board: Board, grey: np.ndarray, method: str) -> tuple[np.ndarray, np.ndarray] | None:
    """Image points (M, 2) and ids (M,) of a chessboard, ChArUco board or circle grid."""
    size = board.inner_corners
    if board.kind == "chessboard":
        found, corners = _find_chessboard(grey, size, method)
    elif board.kind in ("circles", "asymmetric_circles", "modified_circles"):
        flags = cv2.CALIB_CB_SYMMETRIC_GRID
        if board.kind == "asymmetric_circles":
            flags = cv2.CALIB_CB_ASYMMETRIC_GRID
        found, corners = cv2.findCirclesGrid(grey, size, flags=flags)
        if found and board.kind == "modified_circles":
            points = _from_the_big_dot(grey, size, corners.reshape(-1, 2).astype(np.float64))
            return None if points is None else (points, np.arange(board.count))
    else:
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, board.dictionary))
        charuco = cv2.aruco.CharucoBoard(
            (size[0] + 1, size[1] + 1), board.square_mm, board.marker_mm, dictionary
        )
        corners, ids, _, _ = cv2.aruco.CharucoDetector(charuco).detectBoard(grey)
        # Fewer than four corners do not fix a pose, nor help an intrinsic calibration.
        if ids is None or len(ids) < 4:
            return None
        return corners.reshape(-1, 2).astype(np.float64), ids.reshape(-1).astype(np.int64)
    if not found:
        return None
    points = _canonical_order(board, corners.reshape(-1, 2).astype(np.float64))
    return points, np.arange(board.count)


def detect(
    board: Board, image: np.ndarray, name: str, *, chessboard_method: str = "sb"
) -> Detection | None:
    """Find ``board`` in a uint8 grey (or BGR) image; None when it is not found.

    Chessboards: ``cv2.findChessboardCornersSB`` (NORMALIZE_IMAGE | EXHAUSTIVE | ACCURACY),
    already sub-pixel; with ``chessboard_method="subpix"``, ``cv2.findChessboardCorners`` then
    ``cv2.cornerSubPix`` (11x11 px window) instead. ChArUco: ``cv2.aruco.CharucoDetector`` (at
    least four corners); circle grids: ``cv2.findCirclesGrid``.
    """
    if chessboard_method not in CHESSBOARD_METHODS:
        raise ValueError(
            f"chessboard_method: expected one of {', '.join(CHESSBOARD_METHODS)}, "
            f"got {chessboard_method!r}"
        )
    grey = _grey(image)
    found = _find_grid(board, grey, chessboard_method)
    if found is None:
        return None
    points, ids = found
    return Detection(
        name=name,
        image_points=points,
        object_points=board.object_points()[ids],
        ids=ids,
        image_size=(grey.shape[1], grey.shape[0]),
    )


def board_pose(detection: Detection, camera: CameraModel) -> np.ndarray:
    """T_cam_board (4x4, mm): maps board-frame points into the camera's optical frame.

    ``solvePnP`` (IPPE for the planar board), refined by Levenberg-Marquardt on the camera's
    K and distortion; for a fisheye camera, which OpenCV's PnP does not model, on the corners
    undistorted by the camera (normalised coordinates). Raises ValueError when no pose is found.
    """
    objects = detection.object_points.reshape(-1, 1, 3)
    pixels = detection.image_points.reshape(-1, 1, 2)
    K, dist = camera.K, camera.dist
    if camera.distortion_model == FISHEYE:
        pixels = camera.undistort(detection.image_points).reshape(-1, 1, 2)
        K, dist = np.eye(3), None
        if not np.all(np.isfinite(pixels)):
            raise ValueError(f"{detection.name}: corners outside {camera.name}'s lens model")
    ok, rvec, tvec = cv2.solvePnP(objects, pixels, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise ValueError(f"{detection.name}: solvePnP found no board pose")
    rvec, tvec = cv2.solvePnPRefineLM(objects, pixels, K, dist, rvec, tvec)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.reshape(3)
    return T


@dataclass(frozen=True)
class ViewSet:
    """One camera's detections over many views, and the names of views where the board was
    not found."""

    detections: tuple[Detection, ...]
    not_found: tuple[str, ...]


def detect_views(
    board: Board, images: Iterable[tuple[str, np.ndarray]], *, chessboard_method: str = "sb"
) -> ViewSet:
    """Run :func:`detect` on each (name, image), in order."""
    detections: list[Detection] = []
    not_found: list[str] = []
    for name, image in images:
        detection = detect(board, image, name, chessboard_method=chessboard_method)
        if detection is None:
            not_found.append(name)
        else:
            detections.append(detection)
    return ViewSet(tuple(detections), tuple(not_found))
