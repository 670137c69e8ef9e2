"""Obstacles for a motion planner: a MoveIt planning-scene file, a URDF of collision links and
STL meshes, all in the world frame and in metres (ROS's unit, REP 103), from each obstacle's
fitted primitive and volumes (``modeling.primitives``, ``modeling.volumes``).

The ``.scene`` file is MoveIt's text format as ``moveit_ros_planning``'s scene loader reads it
(the form without a per-object pose line): the scene's name, then per object ``* NAME``, the
number of shapes (1), the shape (``box`` with its three sides, or ``cylinder`` with radius and
length), its position, its orientation as a quaternion x y z w and a colour r g b a, and a
closing ``.``. The URDF holds a ``world`` link and one fixed link per obstacle whose collision
is its primitive. Every file is written whole or not at all.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation

from stripescan.modeling.primitives import Primitive
from stripescan.modeling.volumes import solid_size_mm
from stripescan.utils.atomic_files import atomic_path, write_text_atomic

M_PER_MM = 1e-3


@dataclass(frozen=True)
class PlannedObstacle:
    """One obstacle as a planner gets it: its ``name`` (a link and file name) and fitted
    ``primitive`` (mm, world frame), with an sRGB ``colour`` (0-255)."""

    name: str
    primitive: Primitive
    colour: tuple[int, int, int] = (200, 200, 200)


def _shape(primitive: Primitive) -> tuple[str, list[float]]:
    """MoveIt's / URDF's shape and its dimensions in metres."""
    size = solid_size_mm(primitive) * M_PER_MM
    if primitive.kind == "cylinder":
        return "cylinder", [size[0] / 2, size[2]]
    return "box", size.tolist()


def _pose(primitive: Primitive) -> tuple[np.ndarray, Rotation]:
    """Position (m) and orientation of the primitive's frame (its axes as columns)."""
    return np.asarray(primitive.centre_mm) * M_PER_MM, Rotation.from_matrix(primitive.axes.T)


def write_moveit_scene(
    path: str | os.PathLike[str], name: str, obstacles: Sequence[PlannedObstacle]
) -> None:
    """Write the obstacles to the MoveIt ``.scene`` file ``path`` (metres, world frame)."""
    lines = [name]
    for obstacle in obstacles:
        shape, dimensions = _shape(obstacle.primitive)
        position, rotation = _pose(obstacle.primitive)
        rgba = [*(c / 255 for c in obstacle.colour), 1.0]
        lines += [
            f"* {obstacle.name}",
            "1",
            shape,
            " ".join(repr(float(v)) for v in dimensions),
            " ".join(repr(float(v)) for v in position),
            " ".join(repr(float(v)) for v in rotation.as_quat()),  # x y z w
            " ".join(repr(float(v)) for v in rgba),
        ]
    lines.append(".")
    write_text_atomic(path, "\n".join(lines) + "\n")


def write_urdf(
    path: str | os.PathLike[str], name: str, obstacles: Sequence[PlannedObstacle]
) -> None:
    """Write a URDF ``path`` of a ``world`` link and one fixed collision link per obstacle,
    its origin the primitive's pose (metres, roll-pitch-yaw about fixed x, y, z)."""
    robot = ET.Element("robot", name=name)
    ET.SubElement(robot, "link", name="world")
    for obstacle in obstacles:
        link = ET.SubElement(robot, "link", name=obstacle.name)
        collision = ET.SubElement(link, "collision")
        position, rotation = _pose(obstacle.primitive)
        rpy = rotation.as_euler("xyz")
        ET.SubElement(collision, "origin", xyz=_text(position), rpy=_text(rpy))
        geometry = ET.SubElement(collision, "geometry")
        shape, dimensions = _shape(obstacle.primitive)
        if shape == "box":
            ET.SubElement(geometry, "box", size=_text(dimensions))
        else:
            radius, length = (repr(float(v)) for v in dimensions)
            ET.SubElement(geometry, "cylinder", radius=radius, length=length)
        joint = ET.SubElement(robot, "joint", name=f"world_to_{obstacle.name}", type="fixed")
        ET.SubElement(joint, "parent", link="world")
        ET.SubElement(joint, "child", link=obstacle.name)
    ET.indent(robot)
    text = ET.tostring(robot, encoding="unicode", xml_declaration=True)
    write_text_atomic(path, text + "\n")


def write_stl(path: str | os.PathLike[str], vertices_mm: np.ndarray, triangles: np.ndarray) -> None:
    """Write a closed mesh (vertices (V, 3) mm, triangles (T, 3)) to the binary STL ``path``,
    in metres, through Open3D."""
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.asarray(vertices_mm, dtype=np.float64) * M_PER_MM),
        o3d.utility.Vector3iVector(np.asarray(triangles, dtype=np.int32)),
    )
    mesh.compute_triangle_normals()
    with atomic_path(Path(path), suffix=".stl") as temporary:
        if not o3d.io.write_triangle_mesh(str(temporary), mesh, write_ascii=False):
            raise OSError(f"{path}: Open3D could not write the STL file")


def _text(values: Sequence[float]) -> str:
    return " ".join(repr(float(v)) for v in values)
