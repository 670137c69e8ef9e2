"""Rendering stripe and ambient images of a scene by ray casting (Open3D RaycastingScene).

Each pixel is seen through the distorted camera model: its ray (or n×n sub-pixel rays) is cast
into the scene, and the hit point is lit by the ambient light and by every laser sheet that
reaches it — within the sheet's fan, facing the laser, and with nothing in between (shadows).
Surfaces are Lambertian. All coordinates are world frame, mm, unless a name says otherwise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from stripescan.calibration.camera_model import CameraModel
from stripescan.config.scene import Scene
from stripescan.modeling.shapes import raycasting_scene
from stripescan.simulator.imaging import Imaging
from stripescan.simulator.simulated_rig import LaserProjector, SimulatedRig
from stripescan.simulator.texture import TargetTexture

# Grey level of a white surface facing a laser, at this distance, is the laser's peak_dn; a line
# laser spreads its power along the line, so irradiance falls as 1/distance.
REFERENCE_DISTANCE_MM = 500.0
# Shadow rays start this far off the surface towards the laser, clear of float32 round-off.
SHADOW_EPSILON_MM = 0.05


@dataclass(frozen=True, eq=False)
class Hits:
    """Where rays met the scene: per ray the distance (inf where nothing was hit), the hit point,
    the unit surface normal facing the ray, the shape index (-1 for none) and, where asked for,
    the albedo."""

    t: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    shape: np.ndarray
    albedo: np.ndarray | None = None

    @property
    def hit(self) -> np.ndarray:
        return self.shape >= 0


@dataclass(frozen=True, eq=False)
class LaserInWorld:
    """A laser projector's sheet expressed in the world frame for one sensor pose."""

    projector: LaserProjector
    origin: np.ndarray
    normal: np.ndarray
    direction: np.ndarray

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (mm) of world points from the sheet's plane."""
        return (points - self.origin) @ self.normal


class Renderer:
    """Casts camera rays into a scene and shades them; built once per scene and rig."""

    def __init__(self, scene: Scene, rig: SimulatedRig, imaging: Imaging):
        self.scene, self.rig, self.imaging = scene, rig, imaging
        shapes = scene.all_shapes()
        self._raycaster = raycasting_scene(shapes)
        self._albedo = np.array([s.albedo for s in shapes])
        self._target_id = len(scene.shapes) if scene.target is not None else -1
        self._texture = TargetTexture(scene.target) if scene.target is not None else None
        self._T_target_world = (
            np.linalg.inv(scene.target.T_world_target) if scene.target is not None else None
        )
        self._ambient_to_light = -np.asarray(imaging.ambient_direction, float)
        self._sub_rays = [self._subpixel_rays(camera) for camera in rig.cameras]

    def _subpixel_rays(self, camera: CameraModel) -> np.ndarray:
        """Unit rays (H·W·n², 3) in the camera frame, n×n per pixel, pixel by pixel."""
        n = self.imaging.supersample
        offsets = (np.arange(n) - (n - 1) / 2) / n
        du, dv = np.meshgrid(offsets, offsets)
        sub = np.column_stack([du.ravel(), dv.ravel()])
        pixels = camera.pixel_grid()[:, None, :] + sub[None, :, :]
        return camera.rays(pixels.reshape(-1, 2))

    def T_world_cam(self, T_world_flange: np.ndarray, camera: int) -> np.ndarray:
        return T_world_flange @ self.rig.T_flange_sensor @ self.rig.T_sensor_cam[camera]

    def lasers_in_world(self, T_world_flange: np.ndarray) -> list[LaserInWorld]:
        T = T_world_flange @ self.rig.T_flange_sensor
        R = T[:3, :3]
        return [
            LaserInWorld(p, R @ p.origin + T[:3, 3], R @ p.normal, R @ p.direction)
            for p in self.rig.lasers
        ]

    def cast(self, origins: np.ndarray, directions: np.ndarray, *, albedo: bool = False) -> Hits:
        """Cast rays (N, 3) from origins along unit directions; the first surface they meet,
        with the albedo there if ``albedo``."""
        origins = np.broadcast_to(origins, directions.shape)
        rays = np.hstack([origins, directions]).astype(np.float32)
        result = self._raycaster.cast_rays(o3d.core.Tensor(rays))
        t = result["t_hit"].numpy().astype(np.float64)
        shape = result["geometry_ids"].numpy().astype(np.int64)
        shape[~np.isfinite(t)] = -1
        hit = shape >= 0
        points = origins + directions * np.where(hit, t, 0.0)[:, None]
        normals = result["primitive_normals"].numpy().astype(np.float64)
        normals *= -np.sign(np.sum(normals * directions, axis=1, keepdims=True) + 1e-300)
        hits = Hits(t, points, normals, shape)
        return Hits(t, points, normals, shape, self._albedo_at(hits)) if albedo else hits

    def _albedo_at(self, hits: Hits) -> np.ndarray:
        """Albedo per hit: the shape's own, or the printed pattern on the target's face."""
        albedo = np.where(hits.hit, self._albedo[np.clip(hits.shape, 0, None)], 0.0)
        if self._texture is None:
            return albedo
        on_target = np.flatnonzero(hits.shape == self._target_id)
        local = (
            hits.points[on_target] @ self._T_target_world[:3, :3].T + self._T_target_world[:3, 3]
        )
        printed = on_target[np.abs(local[:, 2]) < 1e-3 * self.scene.target.thickness_mm]
        if printed.size:
            albedo[printed] = self._texture.albedo(
                hits.points[printed] @ self._T_target_world[:2, :3].T + self._T_target_world[:2, 3]
            )
        return albedo

    def cast_camera(
        self, T_world_flange: np.ndarray, camera: int, rays_cam: np.ndarray | None = None
    ) -> Hits:
        """Cast camera ``camera``'s rays (default: its sub-pixel grid) at a flange pose."""
        T = self.T_world_cam(T_world_flange, camera)
        rays = self._sub_rays[camera] if rays_cam is None else rays_cam
        return self.cast(T[:3, 3], rays @ T[:3, :3].T, albedo=True)

    def laser_irradiance(self, laser: LaserInWorld, hits: Hits) -> np.ndarray:
        """Grey level (DN, per hit) a white surface would reach in this laser's light alone."""
        p = laser.projector
        sigma = p.sheet_sigma_mm
        s = laser.signed_distance(hits.points)
        near = np.flatnonzero(hits.hit & (np.abs(s) < 6.0 * sigma))
        irradiance = np.zeros(len(s))
        if near.size == 0:
            return irradiance
        to_laser = laser.origin - hits.points[near]
        r = np.linalg.norm(to_laser, axis=1)
        to_laser /= r[:, None]
        in_sheet = -to_laser - np.outer(-to_laser @ laser.normal, laser.normal)
        across = np.cross(laser.normal, laser.direction)
        angle = np.degrees(np.arctan2(np.abs(in_sheet @ across), in_sheet @ laser.direction))
        cosine = np.sum(hits.normals[near] * to_laser, axis=1)
        lit = (angle <= p.fan_deg / 2) & (cosine > 0)
        start = hits.points[near] + SHADOW_EPSILON_MM * to_laser
        blocker = self.cast(start, to_laser)
        lit &= blocker.t >= r - 2 * SHADOW_EPSILON_MM
        irradiance[near] = np.where(
            lit,
            p.peak_dn * np.exp(-0.5 * (s[near] / sigma) ** 2) * cosine * REFERENCE_DISTANCE_MM / r,
            0.0,
        )
        return irradiance

    def ambient_irradiance(self, hits: Hits) -> np.ndarray:
        """Grey level (DN, per hit) a white surface reaches in the ambient light (unshadowed)."""
        im = self.imaging
        directional = np.clip(hits.normals @ self._ambient_to_light, 0.0, None)
        return np.where(
            hits.hit,
            im.ambient_dn * (im.ambient_diffuse + (1 - im.ambient_diffuse) * directional),
            0.0,
        )

    def radiance(
        self, hits: Hits, camera: int, lasers: Sequence[LaserInWorld] | None
    ) -> np.ndarray:
        """Noiseless image (H, W, DN) of one camera's sub-pixel hits in the ambient light
        (``lasers`` None), or in the light of ``lasers`` alone (one, or several lit
        together)."""
        if lasers is None:
            light = self.ambient_irradiance(hits)
        else:
            light = np.zeros(len(hits.t))
            for laser in lasers:
                light += self.laser_irradiance(laser, hits)
        cam = self.rig.cameras[camera]
        n2 = self.imaging.supersample**2
        return (hits.albedo * light).reshape(cam.height, cam.width, n2).mean(axis=2)
