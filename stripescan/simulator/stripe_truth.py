"""Exact stripe centres and 3D points: where camera rays meet the laser sheet's centre plane.

The simulated head's stripes run down the image, so the true centre is found per image row: a
sub-pixel column u where the ray through (u, v) hits a surface exactly on the laser plane, that
point being lit by the laser. Brackets come from the signs of the plane distance at neighbouring
pixel centres on the same surface; regula falsi on re-cast rays closes them to 1e-4 mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stripescan.simulator.render import Hits, LaserInWorld, Renderer

# Plane distance (mm) below which a refined crossing counts as on the sheet.
ON_PLANE_MM = 1e-3
REFINE_STEPS = 5


@dataclass(frozen=True, eq=False)
class StripeTruth:
    """True stripe centres of one image: per centre its row v (px), sub-pixel column u (px),
    world point (mm) and shape index."""

    rows: np.ndarray
    cols: np.ndarray
    points: np.ndarray
    shape: np.ndarray

    def __len__(self) -> int:
        return len(self.rows)


def _pixel_centres(hits: Hits, n_sub: int) -> Hits:
    """The hits of the centre sub-ray of each pixel (n_sub × n_sub rays per pixel, n_sub odd)."""
    k = (n_sub * n_sub - 1) // 2
    n2 = n_sub * n_sub
    return Hits(*(a[k::n2] for a in (hits.t, hits.points, hits.normals, hits.shape)))


def stripe_truth(
    renderer: Renderer, T_world_flange: np.ndarray, camera: int, laser: LaserInWorld, hits: Hits
) -> StripeTruth:
    """True centres of ``laser``'s stripe in ``camera``'s image, given that camera's hits."""
    cam = renderer.rig.cameras[camera]
    centre = _pixel_centres(hits, renderer.imaging.supersample)
    s = laser.signed_distance(centre.points).reshape(cam.height, cam.width)
    shape = centre.shape.reshape(cam.height, cam.width)
    t = centre.t.reshape(cam.height, cam.width)
    same = (shape[:, :-1] >= 0) & (shape[:, :-1] == shape[:, 1:])
    crosses = same & (np.sign(s[:, :-1]) != np.sign(s[:, 1:]))
    v, u = np.nonzero(crosses)
    empty = StripeTruth(np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3)), np.zeros(0, np.int64))
    if v.size == 0:
        return empty
    lo, hi = u.astype(float), u + 1.0
    s_lo, s_hi = s[v, u], s[v, u + 1]
    t_range = np.sort(np.column_stack([t[v, u], t[v, u + 1]]), axis=1)
    T_cam = renderer.T_world_cam(T_world_flange, camera)
    for _ in range(REFINE_STEPS):
        mid = lo + (hi - lo) * s_lo / (s_lo - s_hi)
        rays = cam.rays(np.column_stack([mid, v.astype(float)])) @ T_cam[:3, :3].T
        refined = renderer.cast(T_cam[:3, 3], rays)
        s_mid = np.where(refined.hit, laser.signed_distance(refined.points), np.nan)
        left = np.sign(s_mid) == np.sign(s_lo)
        lo, s_lo = np.where(left, mid, lo), np.where(left, s_mid, s_lo)
        hi, s_hi = np.where(left, hi, mid), np.where(left, s_hi, s_mid)
    # A crossing is a stripe centre when the ray stays on the same surface between its two
    # neighbours (not an occlusion edge), lands on the plane, and the laser lights it there.
    slack = 1e-3 * t_range[:, 1] + 1e-3
    keep = (
        (refined.shape == shape[v, u])
        & (np.abs(s_mid) < ON_PLANE_MM)
        & (refined.t >= t_range[:, 0] - slack)
        & (refined.t <= t_range[:, 1] + slack)
    )
    keep &= renderer.laser_irradiance(laser, refined) > 0
    if not np.any(keep):
        return empty
    return StripeTruth(v[keep], mid[keep], refined.points[keep], refined.shape[keep])
