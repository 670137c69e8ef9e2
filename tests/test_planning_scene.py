"""Obstacles for a planner: MoveIt's .scene text, a URDF of collision links and STL meshes, in
metres in the world frame, and the volumes they come from."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import open3d as o3d
import pytest
from scipy.spatial.transform import Rotation

from stripescan.modeling.planning_scene import (
    PlannedObstacle,
    write_moveit_scene,
    write_stl,
    write_urdf,
)
from stripescan.modeling.primitives import Primitive
from stripescan.modeling.volumes import obstacle_volumes

TURN = Rotation.from_euler("z", 25.0, degrees=True)
BOX = Primitive("box", np.array([680.0, 480.0, 190.0]), TURN.as_matrix().T,
                np.array([350.0, 300.0, 200.0]), 1.0)  # fmt: skip
CYLINDER = Primitive("cylinder", np.array([320.0, 420.0, 257.0]), np.eye(3),
                     np.array([300.0, 300.0, 460.0]), 0.5)  # fmt: skip


def _scene_objects(text: str) -> dict[str, tuple[str, list[float], ...]]:
    """MoveIt's .scene text read line by line, as its loader reads it."""
    lines = text.splitlines()
    assert lines[-1] == "."
    objects, k = {}, 1
    while lines[k] != ".":
        assert lines[k].startswith("* ") and lines[k + 1] == "1"
        numbers = [[float(v) for v in lines[k + i].split()] for i in (3, 4, 5, 6)]
        objects[lines[k][2:]] = (lines[k + 2], *numbers)
        k += 7
    return objects


def test_the_scene_file_holds_each_primitive_in_metres(tmp_path):
    path = tmp_path / "cell.scene"
    write_moveit_scene(path, "cell", [PlannedObstacle("cube", BOX, (31, 119, 180)),
                                      PlannedObstacle("post", CYLINDER)])  # fmt: skip
    text = path.read_text()
    assert text.splitlines()[0] == "cell"
    objects = _scene_objects(text)
    shape, size, position, quaternion, colour = objects["cube"]
    assert shape == "box" and size == pytest.approx([0.35, 0.30, 0.20])
    assert position == pytest.approx([0.68, 0.48, 0.19])
    assert Rotation.from_quat(quaternion).as_euler("xyz", degrees=True)[2] == pytest.approx(25.0)
    assert colour == pytest.approx([31 / 255, 119 / 255, 180 / 255, 1.0])
    shape, dimensions, position, quaternion, _ = objects["post"]
    assert shape == "cylinder" and dimensions == pytest.approx([0.15, 0.46])
    assert position == pytest.approx([0.32, 0.42, 0.257]) and quaternion == pytest.approx(
        [0, 0, 0, 1]
    )


def test_the_urdf_has_a_fixed_collision_link_per_obstacle(tmp_path):
    path = tmp_path / "cell.urdf"
    write_urdf(path, "cell", [PlannedObstacle("cube", BOX), PlannedObstacle("post", CYLINDER)])
    robot = ET.parse(path).getroot()
    assert robot.tag == "robot" and robot.get("name") == "cell"
    links = {link.get("name"): link for link in robot.iter("link")}
    assert set(links) == {"world", "cube", "post"}
    origin = links["cube"].find("collision/origin")
    assert [float(v) for v in origin.get("xyz").split()] == pytest.approx([0.68, 0.48, 0.19])
    rpy = [float(v) for v in origin.get("rpy").split()]
    assert Rotation.from_euler("xyz", rpy).as_matrix() == pytest.approx(TURN.as_matrix())
    size = links["cube"].find("collision/geometry/box").get("size").split()
    assert [float(v) for v in size] == pytest.approx([0.35, 0.30, 0.20])
    cylinder = links["post"].find("collision/geometry/cylinder")
    assert float(cylinder.get("radius")) == pytest.approx(0.15)
    assert float(cylinder.get("length")) == pytest.approx(0.46)
    joints = {j.get("name"): j for j in robot.iter("joint")}
    assert {j.get("type") for j in joints.values()} == {"fixed"}
    assert {j.find("parent").get("link") for j in joints.values()} == {"world"}


def test_the_volumes_are_closed_outward_and_hold_the_points(tmp_path):
    rng = np.random.default_rng(0)
    local = rng.uniform(-1.0, 1.0, (3000, 3)) * [175.0, 150.0, 100.0]
    local[1000:, 2] = 100.0  # the top face and ...
    local[:1000, 0] = -175.0  # ... one side, as a scan sees a box
    points = local @ TURN.as_matrix().T + BOX.centre_mm
    volumes = obstacle_volumes(points, BOX)
    for kind in ("primitive", "box", "hull"):
        vertices, triangles = getattr(volumes, kind)
        solid = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices),
                                          o3d.utility.Vector3iVector(triangles))  # fmt: skip
        assert solid.is_watertight(), kind
        corners = vertices[triangles]
        signed = np.einsum("ij,ij->", corners[:, 0], np.cross(corners[:, 1], corners[:, 2])) / 6
        assert signed > 0, kind  # wound outward
        path = tmp_path / f"{kind}.stl"
        write_stl(path, vertices, triangles)
        read = o3d.io.read_triangle_mesh(str(path))
        assert len(read.triangles) == len(triangles), kind
        bounds = np.asarray(read.get_axis_aligned_bounding_box().get_box_points())
        expected = solid.get_axis_aligned_bounding_box().get_box_points()
        np.testing.assert_allclose(bounds, np.asarray(expected) / 1000, atol=1e-6)  # metres
    hull = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(volumes.hull[0]),
                                      o3d.utility.Vector3iVector(volumes.hull[1]))  # fmt: skip
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(hull))
    inside = scene.compute_signed_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()
    assert np.all(inside < 0.01)  # every point in or on the hull (mm; joggled, float32)
    local_box = (points - volumes.box_centre_mm) @ volumes.box_axes.T
    assert np.all(np.abs(local_box) <= volumes.box_size_mm / 2 + 1e-3)  # Open3D: float32
    # Flat points (a wall seen face on) still give closed volumes, a slab of 10 mm.
    flat = obstacle_volumes(points[1000:], BOX)
    assert min(flat.box_size_mm) == pytest.approx(10.0)
