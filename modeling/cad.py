"""Obstacle extraction by CAD subtraction: what the measurement has and the known structure has not.

The known structure (CAD) is a set of triangle meshes in the world frame (mm). A measured point
(or voxel centre) is an obstacle point when it lies farther than a threshold from every CAD
surface. The distance is unsigned, to the nearest surface, so a point deep inside a thick CAD
solid would count as an obstacle; the CAD of a workspace is plates and walls a voxel or two
thick, and the sensor sees surfaces, not insides, so this does not arise in practice.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d

from stripescan.modeling.shapes import Shape, read_mesh

DEFAULT_THRESHOLD_VOXELS = 1.5
"""The default threshold in voxels: 1.5 voxels (15 mm at 10 mm voxels) takes in a surface's
voxel layer and the half voxel by which a voxel centre can sit off the surface it holds."""


class CadModel:
    """The known structure as meshes in the world frame (mm), with point-to-surface distances
    by Open3D's RaycastingScene."""

    def __init__(self, meshes: Sequence[o3d.geometry.TriangleMesh]) -> None:
        """Build from legacy Open3D triangle meshes already in the world frame (mm)."""
        meshes = list(meshes)
        if not meshes:
            raise ValueError("a CAD model needs at least one mesh")
        self._scene = o3d.t.geometry.RaycastingScene()
        for k, mesh in enumerate(meshes):
            if len(mesh.triangles) == 0:
                raise ValueError(f"CAD mesh {k} has no triangles")
            self._scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
        self.mesh_count = len(meshes)
        offsets = np.cumsum([0] + [len(mesh.vertices) for mesh in meshes])
        self.vertices_mm = np.vstack([np.asarray(mesh.vertices) for mesh in meshes])
        """(V, 3) float64 vertices of all the meshes (world, mm)."""
        self.triangles = np.vstack(
            [
                np.asarray(mesh.triangles) + offset
                for mesh, offset in zip(meshes, offsets, strict=False)
            ]
        ).astype(np.int64)
        """(T, 3) int64 vertex indices into ``vertices_mm``."""

    @classmethod
    def from_shapes(cls, shapes: Sequence[Shape]) -> CadModel:
        """The CAD model of a scene's shapes: only those of role ``"cad"`` are taken, so a
        caller may pass all of a scene's shapes (obstacles are left out here)."""
        cad = [shape for shape in shapes if shape.role == "cad"]
        if not cad:
            raise ValueError("none of the shapes has role 'cad'")
        return cls([shape.world_mesh() for shape in cad])

    @classmethod
    def from_mesh_files(cls, paths: Sequence[str | Path]) -> CadModel:
        """The CAD model of STL, OBJ or PLY mesh files whose coordinates are world mm."""
        return cls([read_mesh(Path(path)) for path in paths])

    def distance(self, points_mm: np.ndarray) -> np.ndarray:
        """Unsigned distance (mm) from each of the (N, 3) world points (mm) to the nearest CAD
        surface, as an (N,) float64 array."""
        points = np.asarray(points_mm, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f"points must be (N, 3), got shape {points.shape}")
        if len(points) == 0:
            return np.zeros(0)
        # Open3D's ray casting works in float32: at workspace coordinates of ~1 m that is a
        # rounding of ~0.1 µm, far below any threshold of interest.
        query = o3d.core.Tensor(points.astype(np.float32))
        return self._scene.compute_distance(query).numpy().astype(np.float64)


@dataclass(frozen=True, eq=False)
class ObstacleSplit:
    """The split of points into obstacle and CAD: ``obstacle`` is an (N,) bool mask over the
    input points, ``kept`` the number of obstacle points, ``removed`` the number within
    ``threshold_mm`` (mm) of the CAD."""

    obstacle: np.ndarray
    kept: int
    removed: int
    threshold_mm: float


def subtract_cad(points_mm: np.ndarray, cad: CadModel, *, threshold_mm: float) -> ObstacleSplit:
    """Split (N, 3) world points (mm) into obstacle points — those farther than
    ``threshold_mm`` (mm) from every CAD surface — and the rest, which the CAD explains."""
    if not (np.isfinite(threshold_mm) and threshold_mm >= 0):
        raise ValueError(f"threshold_mm must be a non-negative number of mm, got {threshold_mm}")
    obstacle = cad.distance(points_mm) > threshold_mm
    kept = int(np.count_nonzero(obstacle))
    return ObstacleSplit(
        obstacle=obstacle,
        kept=kept,
        removed=len(obstacle) - kept,
        threshold_mm=float(threshold_mm),
    )
