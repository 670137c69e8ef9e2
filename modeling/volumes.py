"""The volumes a planner checks collisions against, for one obstacle: its fitted primitive as a
closed mesh, its oriented bounding box and the convex hull of its points.

Positions in mm in the frame of the points (world); every mesh is closed and wound outward
(Open3D's constructions), as STL and collision checkers expect.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from stripescan.modeling.primitives import Primitive

# A plane, or a box or cylinder seen too little to have depth, is given at least this thickness
# (mm) where a solid is needed: a wall seen from one side.
PLANE_THICKNESS_MM = 10.0
_CYLINDER_SEGMENTS = 48  # around a cylinder's mesh: the chord stays within 0.2 % of the radius


@dataclass(frozen=True, eq=False)
class Volumes:
    """An obstacle's collision volumes: each (vertices (V, 3) mm, triangles (T, 3)), and the
    oriented bounding box as centre (3,) mm, axes (3, 3) unit rows and size (3,) mm."""

    primitive: tuple[np.ndarray, np.ndarray]
    box: tuple[np.ndarray, np.ndarray]
    hull: tuple[np.ndarray, np.ndarray]
    box_centre_mm: np.ndarray
    box_axes: np.ndarray
    box_size_mm: np.ndarray


def obstacle_volumes(points_mm: np.ndarray, primitive: Primitive) -> Volumes:
    """The volumes of the obstacle whose (N, 3) points (mm) ``primitive`` was fitted to."""
    points = np.asarray(points_mm, dtype=np.float64)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    obb = cloud.get_minimal_oriented_bounding_box(robust=True)
    if not np.any(np.asarray(obb.extent) > 0):  # Open3D's minimal box fails on flat points
        obb = cloud.get_oriented_bounding_box(robust=True)
    obb.extent = np.maximum(np.asarray(obb.extent), PLANE_THICKNESS_MM)  # a flat one a slab
    box_mesh = o3d.geometry.TriangleMesh.create_from_oriented_bounding_box(obb)
    hull, _ = cloud.compute_convex_hull(joggle_inputs=True)
    hull.orient_triangles()
    return Volumes(
        primitive=_arrays(primitive_mesh(primitive)),
        box=_arrays(box_mesh),
        hull=_outward(*_arrays(hull)),
        box_centre_mm=np.asarray(obb.center),
        box_axes=np.asarray(obb.R).T.copy(),
        box_size_mm=np.asarray(obb.extent),
    )


def solid_size_mm(primitive: Primitive) -> np.ndarray:
    """The primitive's size (3,) mm as a solid: no side thinner than :data:`PLANE_THICKNESS_MM`
    (a plane's 0 included)."""
    return np.maximum(np.asarray(primitive.size_mm, dtype=np.float64), PLANE_THICKNESS_MM)


def primitive_mesh(primitive: Primitive) -> o3d.geometry.TriangleMesh:
    """The primitive as a closed Open3D mesh in the points' frame (mm), of
    :func:`solid_size_mm`; a plane as a slab."""
    size = solid_size_mm(primitive)
    if primitive.kind == "cylinder":
        mesh = o3d.geometry.TriangleMesh.create_cylinder(
            radius=size[0] / 2, height=size[2], resolution=_CYLINDER_SEGMENTS
        )
    else:
        mesh = o3d.geometry.TriangleMesh.create_box(*size)
        mesh.translate(-size / 2)
    mesh.rotate(primitive.axes.T, center=(0.0, 0.0, 0.0))
    mesh.translate(primitive.centre_mm)
    return mesh


def _arrays(mesh: o3d.geometry.TriangleMesh) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(mesh.vertices).copy(), np.asarray(mesh.triangles, dtype=np.int64).copy()


def _outward(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A closed, consistently wound mesh turned inside out if its volume comes out negative."""
    corners = vertices[triangles]
    volume = np.einsum("ij,ij->", corners[:, 0], np.cross(corners[:, 1], corners[:, 2])) / 6
    return (vertices, triangles if volume >= 0 else triangles[:, [0, 2, 1]])
