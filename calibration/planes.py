"""Planes in a frame, and where rays from a camera meet them: the one ray–plane intersection
of the suite, for laser planes in triangulation and board planes in calibration.

A plane is {x : normal · x = offset_mm}, x in mm in the frame the plane is given in; a camera's
rays start at the origin of its optical frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .camera_model import CameraModel


class PlaneLike(Protocol):
    """What a plane is made from: a unit normal (3,) and an offset (mm)."""

    normal: np.ndarray
    offset_mm: float


@dataclass(frozen=True)
class Plane:
    """A plane {x : normal · x = offset_mm}: ``normal`` a unit (3,) vector, ``offset_mm`` in
    mm, in the frame it is given in."""

    normal: np.ndarray
    offset_mm: float

    @classmethod
    def of(cls, plane: PlaneLike, T_a_b: np.ndarray) -> Plane:
        """``plane``, given in frame a, in frame b, where ``T_a_b`` maps frame b's points into
        frame a's: with x_a = R x_b + t, n · x_a = d becomes (Rᵀn) · x_b = d − n · t."""
        R, t = T_a_b[:3, :3], T_a_b[:3, 3]
        return cls(R.T @ plane.normal, float(plane.offset_mm - plane.normal @ t))

    @classmethod
    def z0_of(cls, T_a_b: np.ndarray) -> Plane:
        """Frame b's z = 0 plane (a board's printed face) in frame a: normal b's z axis."""
        normal = T_a_b[:3, 2]
        return cls(normal, float(normal @ T_a_b[:3, 3]))


def intersect_rays(rays: np.ndarray, plane: Plane, min_incidence_deg: float) -> np.ndarray:
    """Where unit rays (N, 3) from the frame's origin (a camera centre) meet ``plane``: points
    (N, 3), mm. A ray within ``min_incidence_deg`` of the plane, whose point would move far
    for a small error in its direction, or meeting it behind the origin, gives nan."""
    along = rays @ plane.normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s = plane.offset_mm / along
    usable = (np.abs(along) >= np.sin(np.radians(min_incidence_deg))) & (s > 0)
    return np.where(usable[:, None], rays * s[:, None], np.nan)


def points_on_plane(
    pixels: np.ndarray, camera: CameraModel, plane: Plane, min_incidence_deg: float
) -> np.ndarray:
    """Distorted pixels (N, 2) (u, v) of ``camera`` → where their rays meet ``plane``, given
    in the camera's optical frame: points (N, 3) in that frame, mm; nan where a ray cannot be
    used (see :func:`intersect_rays`)."""
    if len(pixels) == 0:
        return np.empty((0, 3))
    return intersect_rays(camera.rays(pixels), plane, min_incidence_deg)
