"""How a laser's stripe shows in the images: the intensity it is read from, and the image region
of each camera outside which it cannot be.

``Intensity`` forms one grey level per pixel from a colour frame (OpenCV's B, G, R channel
order), so that a red, green or blue laser is read from the channel it lights; a grey frame is
its own intensity. A region is where, in one camera's image (px, pixel k's centre at k.0; u
along rows, v down), the laser's light plane can meet the working volume: a polygon, or the
half-plane on one side of a line. In rig.yaml, per laser::

    intensity: red                  # red | green | blue | grey, or {red: 1, green: -0.5}
    regions:
      cam0: {polygon: [[u, v], [u, v], [u, v], ...]}
      cam1: {half_plane: {through: [[u0, v0], [u1, v1]], keep: [u, v]}}
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike

from stripescan.utils.validation import FieldError
from stripescan.utils.yaml_fields import FieldReader

from .camera_model import CameraModel
from .planes import Plane, points_on_plane

CHANNELS = ("blue", "green", "red")  # OpenCV's channel order
# ITU-R BT.601 luma, the weights of OpenCV's BGR2GRAY.
_LUMA = (0.114, 0.587, 0.299)
NAMED_INTENSITIES = {
    "grey": _LUMA,
    "red": (0.0, 0.0, 1.0),
    "green": (0.0, 1.0, 0.0),
    "blue": (1.0, 0.0, 0.0),
}
REGION_KINDS = ("polygon", "half_plane")


@dataclass(frozen=True)
class Intensity:
    """A laser's intensity (DN) as a weighted sum of a colour frame's channels, ``weights`` in
    B, G, R order; the default is luma. Weights may be negative (a channel the laser does not
    light, subtracted to cancel white light), but some weight must be positive."""

    weights: tuple[float, float, float] = _LUMA

    def __post_init__(self) -> None:
        weights = tuple(float(w) for w in np.asarray(self.weights, dtype=np.float64).ravel())
        if len(weights) != 3 or not all(np.isfinite(weights)):
            raise FieldError("intensity", "3 finite channel weights (B, G, R)", self.weights)
        if max(weights) <= 0:
            raise FieldError("intensity", "a positive weight for some channel", weights)
        object.__setattr__(self, "weights", weights)

    @property
    def name(self) -> str | None:
        """The name this intensity has (grey, red, green, blue), or None for other weights."""
        for name, weights in NAMED_INTENSITIES.items():
            if weights == self.weights:
                return name
        return None

    def of(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The H×W uint8 intensity of a uint8 frame (H×W grey, or H×W×3 B, G, R), and the H×W
        uint8 frame its clipping is read in: the highest of the channels it weighs (a pixel
        at 255 there is clipped whatever the sum says)."""
        if image.dtype != np.uint8 or not (
            image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)
        ):
            raise ValueError(f"frame must be uint8 H×W or H×W×3, not {image.dtype} {image.shape}")
        if image.ndim == 2:
            return image, image
        used = [k for k, w in enumerate(self.weights) if w != 0.0]
        if len(used) == 1 and self.weights[used[0]] == 1.0:
            channel = np.ascontiguousarray(image[:, :, used[0]])
            return channel, channel
        intensity = cv2.transform(image, np.array([self.weights], np.float32))
        clip = image[:, :, used[0]] if len(used) == 1 else image[:, :, used].max(axis=2)
        return intensity, np.ascontiguousarray(clip)

    def to_yaml(self) -> str | dict[str, float]:
        """The rig.yaml value: the name where there is one, else the channel weights."""
        name = self.name
        if name is not None:
            return name
        return {c: w for c, w in zip(CHANNELS, self.weights, strict=True) if w != 0.0}


@dataclass(frozen=True, eq=False)
class PolygonRegion:
    """The image region inside a polygon of (N, 3+) vertices (u, v) px, in order round it."""

    vertices_px: np.ndarray

    def __post_init__(self) -> None:
        vertices = np.array(self.vertices_px, dtype=np.float64)
        if vertices.ndim != 2 or vertices.shape[1] != 2 or len(vertices) < 3:
            raise FieldError("polygon", "3 or more vertices [u, v] (px)", vertices.tolist())
        if not np.all(np.isfinite(vertices)):
            raise FieldError("polygon", "finite vertices", vertices.tolist())
        vertices.flags.writeable = False
        object.__setattr__(self, "vertices_px", vertices)

    def mask(self, height: int, width: int) -> np.ndarray:
        """(height, width) bool: the pixels whose centres lie inside (or on) the polygon."""
        canvas = np.zeros((height, width), np.uint8)
        # fillPoly takes fixed-point vertices: 8 fractional bits place them to 1/256 px.
        points = np.round(self.vertices_px * 256.0).astype(np.int32)
        cv2.fillPoly(canvas, [points], 1, lineType=cv2.LINE_8, shift=8)
        return canvas.astype(bool)

    def to_yaml(self) -> dict[str, list[list[float]]]:
        return {"polygon": [[float(u), float(v)] for u, v in self.vertices_px]}


@dataclass(frozen=True, eq=False)
class HalfPlaneRegion:
    """The image region on the side of the line through ``through_px`` (2, 2) (two points
    (u, v) px) that holds the point ``keep_px`` (u, v) px, the line included."""

    through_px: np.ndarray
    keep_px: np.ndarray

    def __post_init__(self) -> None:
        through = np.array(self.through_px, dtype=np.float64)
        keep = np.array(self.keep_px, dtype=np.float64)
        if through.shape != (2, 2) or not np.all(np.isfinite(through)):
            raise FieldError("through", "two points [[u0, v0], [u1, v1]] (px)", through.tolist())
        if not np.linalg.norm(through[1] - through[0]) > 0:
            raise FieldError("through", "two distinct points", through.tolist())
        if keep.shape != (2,) or not np.all(np.isfinite(keep)):
            raise FieldError("keep", "a point [u, v] (px)", keep.tolist())
        if self._side(keep[None, :])[0] == 0:
            raise FieldError("keep", "a point off the line", keep.tolist())
        through.flags.writeable = keep.flags.writeable = False
        object.__setattr__(self, "through_px", through)
        object.__setattr__(self, "keep_px", keep)

    def _side(self, points: np.ndarray) -> np.ndarray:
        """The cross product's sign of each (N, 2) point against the line's direction."""
        (u0, v0), (u1, v1) = self.through_px
        return np.sign((u1 - u0) * (points[:, 1] - v0) - (v1 - v0) * (points[:, 0] - u0))

    def mask(self, height: int, width: int) -> np.ndarray:
        """(height, width) bool: the pixels whose centres lie on the kept side or the line."""
        v, u = np.mgrid[0:height, 0:width]
        side = self._side(np.column_stack((u.ravel(), v.ravel()))).reshape(height, width)
        return (side == self._side(self.keep_px[None, :])[0]) | (side == 0)

    def to_yaml(self) -> dict[str, dict[str, list]]:
        return {
            "half_plane": {
                "through": [[float(u), float(v)] for u, v in self.through_px],
                "keep": [float(x) for x in self.keep_px],
            }
        }


ImageRegion = PolygonRegion | HalfPlaneRegion


def read_intensity(reader: FieldReader, key: str) -> Intensity:
    """The ``intensity`` field: a name of ``NAMED_INTENSITIES`` or a mapping of channel names
    to weights (channels left out weigh 0); absent is grey."""
    if not reader.has(key):
        return Intensity()
    value = reader.data[key]
    if isinstance(value, str):
        name = reader.choice(key, tuple(NAMED_INTENSITIES))
        return Intensity(NAMED_INTENSITIES[name])
    weights = reader.child(key, CHANNELS)
    return reader.build(
        key, Intensity, weights=tuple(weights.number(c, default=0.0) for c in CHANNELS)
    )


def read_region(reader: FieldReader) -> ImageRegion:
    """One region mapping: ``polygon`` (a list of [u, v]) or ``half_plane`` (``through``, two
    points, and ``keep``, a point on the kept side)."""
    kinds = [kind for kind in REGION_KINDS if reader.has(kind)]
    if len(kinds) != 1:
        reader.fail("", f"exactly one of {', '.join(REGION_KINDS)}", sorted(reader.data))
    if kinds[0] == "polygon":
        vertices = reader.data["polygon"]
        if not isinstance(vertices, list):
            reader.fail("polygon", "a list of vertices [u, v] (px)", repr(vertices))
        return reader.build(
            "polygon", PolygonRegion, vertices_px=reader.numbers("polygon", (len(vertices), 2))
        )
    half = reader.child("half_plane", ("through", "keep"))
    return half.build(
        None,
        HalfPlaneRegion,
        through_px=half.numbers("through", (2, 2)),
        keep_px=half.numbers("keep", (2,)),
    )


def region_around(pixels_px: ArrayLike, margin_px: float) -> PolygonRegion:
    """The convex polygon round image points (N, 2) (u, v) px, widened by ``margin_px``: the
    convex hull of each point's square of that half-size."""
    points = np.asarray(pixels_px, dtype=np.float64).reshape(-1, 2)
    if len(points) == 0:
        raise ValueError("no image points to put a region round")
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], np.float64) * margin_px
    grown = (points[:, None, :] + corners[None, :, :]).reshape(-1, 2)
    hull = cv2.convexHull(grown.astype(np.float32)).reshape(-1, 2)
    return PolygonRegion(hull.astype(np.float64))


def propose_region(
    camera: CameraModel,
    plane: Plane,
    inside_mm: Callable[[np.ndarray], np.ndarray],
    *,
    margin_px: float,
    step_px: int = 4,
) -> PolygonRegion | None:
    """The region of ``camera``'s image where its rays meet the laser's light ``plane`` (in the
    camera's frame) inside the working volume: ``inside_mm`` takes (N, 3) points in the camera
    frame (mm) and says which lie in it. Read on a grid of every ``step_px``-th pixel, and
    widened by ``margin_px`` (and the grid's step); None where no ray meets the volume."""
    v, u = np.mgrid[0 : camera.height : step_px, 0 : camera.width : step_px]
    pixels = np.column_stack((u.ravel(), v.ravel())).astype(np.float64)
    points = points_on_plane(pixels, camera, plane, 0.0)
    meets = np.isfinite(points[:, 0])
    meets[meets] = inside_mm(points[meets])
    if not meets.any():
        return None
    return region_around(pixels[meets], margin_px + step_px)
