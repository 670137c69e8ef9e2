"""Solid shapes of a scene — boxes, cylinders, plates, spheres and mesh files — as triangle meshes.

Every shape is described in its own local frame and placed in the world by ``T_world_shape``
(4×4, mm). Local frames: a box and a plate are centred on the origin with their edges along the
axes (a plate's thickness along local z); a cylinder stands on its axis, local z, centred on the
origin; a sphere is centred on the origin; a mesh file keeps its own coordinates, scaled to mm.
The same meshes serve the simulator (ray casting) and CAD subtraction (distances).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d

from stripescan.utils.validation import FieldError

SHAPE_KINDS = ("box", "plate", "cylinder", "sphere", "mesh")
ROLES = ("cad", "obstacle")


@dataclass(frozen=True, eq=False)
class Shape:
    """One solid of a scene.

    ``size_mm`` means, by kind: box (x, y, z) edge lengths; plate (x, y, thickness); cylinder
    (radius, height); sphere (radius,); mesh (scale from file units to mm,).
    ``role`` is ``"cad"`` for known structure and ``"obstacle"`` for what the CAD lacks.
    ``albedo`` is the diffuse reflectance in [0, 1].
    """

    name: str
    kind: str
    size_mm: tuple[float, ...]
    T_world_shape: np.ndarray
    role: str = "cad"
    albedo: float = 0.6
    mesh_file: Path | None = None
    resolution: int = field(default=96)

    def __post_init__(self) -> None:
        if self.kind not in SHAPE_KINDS:
            raise FieldError("kind", f"one of {', '.join(SHAPE_KINDS)}", self.kind)
        if self.role not in ROLES:
            raise FieldError("role", f"one of {', '.join(ROLES)}", self.role)
        expected = {"box": 3, "plate": 3, "cylinder": 2, "sphere": 1, "mesh": 1}[self.kind]
        if len(self.size_mm) != expected or min(self.size_mm) <= 0:
            raise FieldError(
                "size_mm", f"{expected} positive numbers for a {self.kind}", list(self.size_mm)
            )
        if self.kind == "mesh" and self.mesh_file is None:
            raise FieldError("mesh_file", "a mesh file for a mesh shape", "none")
        if not 0.0 <= self.albedo <= 1.0:
            raise FieldError("albedo", "a reflectance in [0, 1]", self.albedo)

    def local_mesh(self) -> o3d.geometry.TriangleMesh:
        """The shape's triangle mesh in its local frame, mm."""
        size = self.size_mm
        if self.kind in ("box", "plate"):
            mesh = o3d.geometry.TriangleMesh.create_box(*size)
            mesh.translate(-0.5 * np.asarray(size, dtype=float))
        elif self.kind == "cylinder":
            mesh = o3d.geometry.TriangleMesh.create_cylinder(
                radius=size[0], height=size[1], resolution=self.resolution, split=1
            )
        elif self.kind == "sphere":
            mesh = o3d.geometry.TriangleMesh.create_sphere(
                radius=size[0], resolution=self.resolution
            )
        else:
            mesh = read_mesh(self.mesh_file)
            mesh.scale(size[0], center=np.zeros(3))
        return mesh

    def world_mesh(self) -> o3d.geometry.TriangleMesh:
        """The shape's triangle mesh in the world frame, mm."""
        mesh = self.local_mesh()
        mesh.transform(self.T_world_shape)
        mesh.compute_triangle_normals()
        return mesh


def read_mesh(path: Path) -> o3d.geometry.TriangleMesh:
    """Read an STL, OBJ or PLY triangle mesh; a missing, empty or unreadable file is an error."""
    path = Path(path)
    if path.suffix.lower() not in (".stl", ".obj", ".ply"):
        raise ValueError(f"{path}: a mesh file must be STL, OBJ or PLY, got {path.suffix!r}")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: mesh file not found")
    mesh = o3d.io.read_triangle_mesh(str(path))
    if len(mesh.triangles) == 0:
        raise ValueError(f"{path}: no triangles could be read from this mesh file")
    return mesh


def raycasting_scene(shapes: list[Shape]) -> o3d.t.geometry.RaycastingScene:
    """An Open3D ray-casting scene of the shapes; geometry id k is ``shapes[k]``."""
    scene = o3d.t.geometry.RaycastingScene()
    for k, shape in enumerate(shapes):
        gid = scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(shape.world_mesh()))
        if gid != k:  # ids index the shape list everywhere downstream
            raise RuntimeError(f"Open3D gave geometry id {gid} to shape {k}")
    return scene
