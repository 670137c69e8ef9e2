"""The quality gates of the calibration routine: what each figure must keep, why, and the gates
file that sets them (``stripescan calibrate --gates FILE``; ``--print-gates`` writes the
defaults with their reasons).

Reprojection limits (``*_px``) are stated for an image of 800 px diagonal (640 × 480) and
scale with the camera's diagonal: a corner found to the same fraction of a pixel of a 4× finer
sensor is 4× as many pixels off, and so is every reprojection figure. The rest are lengths (mm),
angles (deg) and fractions, which do not depend on the resolution.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass

import numpy as np

from stripescan.utils.validation import FieldError, is_positive_finite
from stripescan.utils.yaml_fields import FieldReader

GATES_FORMAT_VERSION = 1
REFERENCE_DIAGONAL_PX = 800.0  # the image the *_px limits are stated for: 640 × 480


@dataclass(frozen=True)
class Gate:
    """One quality figure of a calibration and the limit it must keep (``at_most`` or not)."""

    quantity: str
    value: float
    limit: float
    unit: str
    at_most: bool = True

    @property
    def passed(self) -> bool:
        if not np.isfinite(self.value):
            return False
        return self.value <= self.limit if self.at_most else self.value >= self.limit

    def row(self) -> str:
        sign = "<=" if self.at_most else ">="
        verdict = "pass" if self.passed else "FAIL"
        value = f"{self.value:>10.4g} {self.unit:<4}"
        return f"{self.quantity:<40} {value} {sign} {self.limit:<8.4g} {verdict}"


#: Why each default is what it is: the gates file's comments.
REASONS = {
    "intrinsics_rms_px": "corner reprojection RMS of one camera; a good chessboard calibration "
    "lands at 0.1-0.4 px at 640 x 480 (OpenCV's own sample 0.39), a real 1640 x 1232 camera "
    "at 0.74, which this scales to 1.28",
    "coverage": "share of a 10 x 10 grid of image cells holding a corner: distortion is only "
    "known where corners were",
    "stereo_rms_px": "stereo reprojection RMS with both cameras' intrinsics fixed",
    "epipolar_px": "distance of a corner from its epipolar line in the other camera, and the "
    "row difference of a corner and its partner in the rectified images (ROS "
    "camera_calibration's epipolar figure)",
    "laser_residual_mm": "RMS distance of the stripe's points on the board from the fitted plane",
    "board_spread_deg": "least angle between the board's poses in the laser views: planes "
    "through one board pose are not fixed",
    "laser_cameras_deg": "angle between the planes each camera alone finds",
    "laser_cameras_mm": "offset between the planes each camera alone finds",
    "handeye_px": "corner reprojection RMS of the hand-eye solution over all views; it holds "
    "the robot's own pose error too, so it is looser than one camera's",
    "handeye_mm": "mean distance between the target pose the hand-eye predicts in each view "
    "and that view's own PnP pose; ROS-Industrial's test of a real robot's set asks 6 mm",
    "handeye_deg": "the same, the angle between them; that test asks 1.5 deg",
}


@dataclass(frozen=True)
class GateLimits:
    """The limits of the quality gates (px at 800 px of image diagonal, mm, deg, fractions);
    :data:`REASONS` says why each default is what it is."""

    intrinsics_rms_px: float = 0.5
    coverage: float = 0.2
    stereo_rms_px: float = 1.0
    epipolar_px: float = 0.5
    laser_residual_mm: float = 0.3
    board_spread_deg: float = 10.0
    laser_cameras_deg: float = 0.2
    laser_cameras_mm: float = 0.5
    handeye_px: float = 1.5
    handeye_mm: float = 6.0
    handeye_deg: float = 1.5

    def __post_init__(self) -> None:
        for item in dataclasses.fields(self):
            value = getattr(self, item.name)
            if not is_positive_finite(value):
                raise FieldError(item.name, "a positive number", value)
        if self.coverage > 1.0:
            raise FieldError("coverage", "a share of the image's cells, at most 1", self.coverage)

    def px(self, name: str, width: int, height: int) -> float:
        """The pixel limit ``name`` for an image of ``width`` × ``height`` px: the stated limit
        scaled by the image's diagonal over :data:`REFERENCE_DIAGONAL_PX`."""
        return getattr(self, name) * math.hypot(width, height) / REFERENCE_DIAGONAL_PX


def load_gate_limits(path: str | os.PathLike[str]) -> GateLimits:
    """A gates file over the defaults: ``format_version: 1`` and any of :class:`GateLimits`'s
    fields; an unknown field or a bad value is an error naming the file and the field."""
    names = tuple(item.name for item in dataclasses.fields(GateLimits))
    top = FieldReader.load(path, ("format_version", *names))
    top.format_version(GATES_FORMAT_VERSION)
    values = {name: top.number(name) for name in names if top.has(name)}
    return top.build(None, GateLimits, **values)


def gates_text(limits: GateLimits = GateLimits()) -> str:  # noqa: B008 - frozen, a safe default
    """The YAML of ``limits``, each with its reason as a comment: what ``--print-gates``
    writes."""
    lines = [
        "# stripescan calibrate gates: a calibration is written only when every figure keeps its",
        "# limit. *_px limits are for an image of 800 px diagonal (640 x 480) and scale with the",
        "# camera's diagonal; keep the keys you change.",
        f"format_version: {GATES_FORMAT_VERSION}",
    ]
    for item in dataclasses.fields(limits):
        lines += [f"# {REASONS[item.name]}", f"{item.name}: {getattr(limits, item.name):g}"]
    return "\n".join(lines) + "\n"
