"""Pinhole camera with OpenCV lens distortion: OpenCV's standard model (``plumb_bob``,
``rational_polynomial``) or its fisheye model (``equidistant``, ``cv2.fisheye``).

Frames and units: points are in the camera's optical frame in mm (x right, y down, z forward);
normalised coordinates are (x/z, y/z) before distortion; pixels are (u, v) = (column, row) with
integer coordinates at pixel centres, as in OpenCV, so the image spans -0.5 .. W-0.5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from stripescan.utils.validation import FieldError, is_int

#: Number of distortion coefficients per model, in the order of OpenCV and ROS:
#: plumb_bob [k1, k2, p1, p2, k3]; rational_polynomial [k1, k2, p1, p2, k3, k4, k5, k6];
#: equidistant [k1, k2, k3, k4] (OpenCV's fisheye model, ROS's "equidistant").
DISTORTION_MODELS: dict[str, int] = {"plumb_bob": 5, "rational_polynomial": 8, "equidistant": 4}

#: The model ``cv2.fisheye`` calibrates and projects; the others are ``cv2.calibrateCamera``'s.
FISHEYE = "equidistant"

# Newton's method converges quadratically: a handful of steps for mild distortion. A point still
# off by more than the tolerance after the cap has no inverse (past the fold of a strong radial
# term) and becomes nan rather than a wrong answer.
_NEWTON_MAX_STEPS = 20
_NEWTON_STEP_STOP = 1e-15
_UNDISTORT_TOL_PX = 1e-9


def _rows(values: ArrayLike, k: int, field: str) -> tuple[np.ndarray, bool]:
    """``values`` as an (N, k) float64 array, and whether it was a single (k,) point."""
    array = np.asarray(values, dtype=np.float64)
    single = array.shape == (k,)
    if single:
        array = array[np.newaxis]
    if array.ndim != 2 or array.shape[1] != k:
        raise ValueError(f"{field}: expected shape (N, {k}) or ({k},), got {array.shape}")
    return array, single


def _frozen_array(field: str, value: ArrayLike) -> np.ndarray:
    """A read-only float64 copy of ``value``, so a frozen model cannot change under its user."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FieldError(field, "an array of numbers", value) from exc
    if not np.all(np.isfinite(array)):
        raise FieldError(field, "finite numbers", array.tolist())
    array.flags.writeable = False
    return array


def _distort_normalised(
    c: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """OpenCV's distortion of normalised (x, y), and its Jacobian.

    ``c`` holds the eight rational-polynomial coefficients (plumb_bob padded with zeros). The
    Jacobian is symmetric; it is returned as (d xd/dx, d xd/dy = d yd/dx, d yd/dy). Computing
    both in one place keeps the forward model and its inverse from drifting apart.
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = c
    r2 = x * x + y * y
    numerator = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    denominator = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    radial = numerator / denominator
    d_numerator = k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3)
    d_denominator = k4 + r2 * (2.0 * k5 + r2 * 3.0 * k6)
    d_radial = (d_numerator * denominator - numerator * d_denominator) / denominator**2
    xy = x * y
    xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy
    j_xx = radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x
    j_xy = 2.0 * xy * d_radial + 2.0 * p1 * x + 2.0 * p2 * y
    j_yy = radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x
    return xd, yd, (j_xx, j_xy, j_yy)


def _equidistant(c: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's fisheye distortion of the angle from the axis: theta_d = theta (1 + k1 theta^2
    + k2 theta^4 + k3 theta^6 + k4 theta^8), and d theta_d / d theta (radians)."""
    k1, k2, k3, k4 = c
    t2 = theta * theta
    theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    slope = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))
    return theta_d, slope


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A pinhole camera with OpenCV distortion, in pixel units.

    ``K`` is the 3x3 intrinsic matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels (no skew:
    OpenCV's projection ignores it); ``dist`` holds the coefficients of ``distortion_model`` (see
    :data:`DISTORTION_MODELS`). Both are stored as read-only float64 copies; ``dist`` may be
    given as (n,), (1, n) or (n, 1) and is stored as (n,).

    Methods take (N, k) arrays and also a single (k,) point, returning the matching shape.
    """

    name: str
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    distortion_model: str = "plumb_bob"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise FieldError("name", "a non-empty string", self.name)
        for field in ("width", "height"):
            value = getattr(self, field)
            if not is_int(value) or value < 1:
                raise FieldError(field, "an integer >= 1", value)
            object.__setattr__(self, field, int(value))
        if self.distortion_model not in DISTORTION_MODELS:
            raise FieldError(
                "distortion_model", f"one of {', '.join(DISTORTION_MODELS)}", self.distortion_model
            )
        K = _frozen_array("K", self.K)
        pinhole = "a pinhole matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0"
        if K.shape != (3, 3):
            raise FieldError("K", pinhole, f"shape {K.shape}")
        if K[2].tolist() != [0.0, 0.0, 1.0]:
            raise FieldError("K", pinhole, f"last row {K[2].tolist()}")
        if K[0, 1] != 0.0 or K[1, 0] != 0.0:
            raise FieldError("K", f"{pinhole} (no skew)", f"K[0,1] {K[0, 1]}, K[1,0] {K[1, 0]}")
        if not (K[0, 0] > 0.0 and K[1, 1] > 0.0):
            raise FieldError("K", pinhole, f"fx {K[0, 0]}, fy {K[1, 1]}")
        dist = _frozen_array("dist", self.dist)
        if dist.ndim == 2 and 1 in dist.shape:
            dist = dist.reshape(-1)
        count = DISTORTION_MODELS[self.distortion_model]
        if dist.shape != (count,):
            raise FieldError(
                "dist", f"{count} coefficients for {self.distortion_model}", f"shape {dist.shape}"
            )
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)

    @classmethod
    def from_fov(
        cls,
        name: str,
        width: int,
        height: int,
        hfov_deg: float,
        dist: ArrayLike | None = None,
        distortion_model: str = "plumb_bob",
    ) -> CameraModel:
        """A camera with horizontal field of view ``hfov_deg`` (degrees, of the undistorted
        pinhole), square pixels and the principal point at the image centre
        ((W-1)/2, (H-1)/2). ``dist`` defaults to no distortion."""
        if not 0.0 < hfov_deg < 180.0:
            raise ValueError(f"hfov_deg: expected a value in (0, 180), got {hfov_deg!r}")
        focal = width / (2.0 * math.tan(math.radians(hfov_deg) / 2.0))
        K = np.array(
            [[focal, 0.0, (width - 1) / 2.0], [0.0, focal, (height - 1) / 2.0], [0.0, 0.0, 1.0]]
        )
        if dist is None:
            # An unknown model gets no coefficients here and is reported by the constructor.
            dist = np.zeros(DISTORTION_MODELS.get(distortion_model, 0))
        return cls(name, width, height, K, dist, distortion_model)

    @property
    def fov_deg(self) -> tuple[float, float]:
        """(horizontal, vertical) field of view in degrees of the undistorted pinhole, from
        the outer edges of the border pixels (-0.5 and W-0.5) through the principal point."""
        (fx, _, cx), (_, fy, cy), _ = self.K
        horizontal = math.atan((cx + 0.5) / fx) + math.atan((self.width - 0.5 - cx) / fx)
        vertical = math.atan((cy + 0.5) / fy) + math.atan((self.height - 0.5 - cy) / fy)
        return math.degrees(horizontal), math.degrees(vertical)

    def _coefficients8(self) -> np.ndarray:
        """``dist`` as the eight rational-polynomial coefficients (plumb_bob is k4..k6 = 0)."""
        return np.concatenate([self.dist, np.zeros(8 - self.dist.size)])

    def distort(self, xy: ArrayLike) -> np.ndarray:
        """Undistorted normalised coordinates (N, 2) -> distorted pixels (N, 2).

        The same model as ``cv2.projectPoints`` (``cv2.fisheye.projectPoints`` for equidistant).
        """
        xy, single = _rows(xy, 2, "xy")
        x, y = xy[:, 0], xy[:, 1]
        if self.distortion_model == FISHEYE:
            r = np.hypot(x, y)
            theta_d, _ = _equidistant(self.dist, np.arctan(r))
            with np.errstate(divide="ignore", invalid="ignore"):
                scale = np.where(r > 0.0, theta_d / r, 1.0)
            xd, yd = x * scale, y * scale
        else:
            xd, yd, _ = _distort_normalised(self._coefficients8(), x, y)
        (fx, _, cx), (_, fy, cy), _ = self.K
        pixels = np.column_stack((fx * xd + cx, fy * yd + cy))
        return pixels[0] if single else pixels

    def project(self, points_cam: ArrayLike) -> np.ndarray:
        """Points (N, 3) in mm in the camera frame -> distorted pixels (N, 2).

        Points with z <= 0 (behind or on the camera plane) give nan.
        """
        points, single = _rows(points_cam, 3, "points_cam")
        z = points[:, 2:3]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = np.where(z > 0.0, points[:, :2] / z, np.nan)
        pixels = self.distort(xy)
        return pixels[0] if single else pixels

    def undistort(self, pixels: ArrayLike) -> np.ndarray:
        """Distorted pixels (N, 2) -> undistorted normalised coordinates (N, 2).

        Inverts :meth:`distort` by Newton's method, starting from the distorted normalised
        coordinates; ``distort`` of the result is within 1e-9 px of ``pixels`` (about 1e-13 px
        for mild distortion). Pixels with no inverse (beyond the fold of a strong distortion,
        or at 90 degrees or more from the axis of a fisheye lens) or where the iteration does
        not converge give nan.
        """
        pixels, single = _rows(pixels, 2, "pixels")
        (fx, _, cx), (_, fy, cy), _ = self.K
        target_x = (pixels[:, 0] - cx) / fx
        target_y = (pixels[:, 1] - cy) / fy
        # A singular Jacobian or a diverging point makes inf/nan, caught by the final check.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            if self.distortion_model == FISHEYE:
                xy, error = self._undistort_fisheye(target_x, target_y)
            else:
                xy, error = self._undistort_standard(target_x, target_y)
        lost = ~(error * max(fx, fy) <= _UNDISTORT_TOL_PX)
        xy[lost] = np.nan
        return xy[0] if single else xy

    def _undistort_standard(
        self, target_x: np.ndarray, target_y: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """OpenCV's standard model inverted by 2D Newton steps: normalised (N, 2) and each
        point's remaining error in normalised units."""
        c = self._coefficients8()
        x, y = target_x.copy(), target_y.copy()
        for _ in range(_NEWTON_MAX_STEPS):
            xd, yd, (j_xx, j_xy, j_yy) = _distort_normalised(c, x, y)
            rx, ry = xd - target_x, yd - target_y
            det = j_xx * j_yy - j_xy * j_xy
            step_x = (j_yy * rx - j_xy * ry) / det
            step_y = (j_xx * ry - j_xy * rx) / det
            x -= step_x
            y -= step_y
            # nan compares False, so a lost point does not keep the others iterating.
            if not np.any(
                (np.abs(step_x) > _NEWTON_STEP_STOP) | (np.abs(step_y) > _NEWTON_STEP_STOP)
            ):
                break
        xd, yd, _ = _distort_normalised(c, x, y)
        return np.column_stack((x, y)), np.hypot(xd - target_x, yd - target_y)

    def _undistort_fisheye(
        self, target_x: np.ndarray, target_y: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The fisheye model inverted along the radius: theta from theta_d by 1D Newton steps,
        then r = tan(theta). Normalised (N, 2) and each point's remaining error (normalised);
        an angle past 90 degrees or past the fold (d theta_d / d theta <= 0) is infinite."""
        theta_d = np.hypot(target_x, target_y)
        theta = theta_d.copy()
        for _ in range(_NEWTON_MAX_STEPS):
            value, slope = _equidistant(self.dist, theta)
            step = (value - theta_d) / slope
            theta -= step
            if not np.any(np.abs(step) > _NEWTON_STEP_STOP):
                break
        value, slope = _equidistant(self.dist, theta)
        error = np.abs(value - theta_d)
        error[(theta < 0.0) | (theta >= 0.5 * math.pi) | ~(slope > 0.0)] = np.inf
        scale = np.where(theta_d > 0.0, np.tan(theta) / theta_d, 1.0)
        return np.column_stack((target_x * scale, target_y * scale)), error

    def rays(self, pixels: ArrayLike) -> np.ndarray:
        """Distorted pixels (N, 2) -> unit direction vectors (N, 3) in the camera frame."""
        xy = self.undistort(pixels)
        directions = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        return directions / np.linalg.norm(directions, axis=-1, keepdims=True)

    def pixel_grid(self) -> np.ndarray:
        """Pixel-centre coordinates (H*W, 2) as (u, v), row-major: row v = index // W."""
        u, v = np.meshgrid(
            np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64)
        )
        return np.column_stack((u.ravel(), v.ravel()))
