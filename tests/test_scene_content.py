"""Scene content beyond boxes and plates: mesh files and a ChArUco target."""

from __future__ import annotations

import cv2
import numpy as np
import open3d as o3d
import yaml

from stripescan.config.scene import load_scene
from stripescan.drivers.session import SessionReader
from stripescan.simulator.record import simulate
from tests.conftest import SCENES
from tests.helpers.simulated import floor_and, read_truth


def test_a_mesh_file_is_scanned_where_it_stands(tmp_path):
    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=0.12, resolution=60)
    sphere.compute_triangle_normals()
    o3d.io.write_triangle_mesh(str(tmp_path / "ball.stl"), sphere)  # metres, as CAD often is
    session = floor_and(
        tmp_path,
        {
            "name": "ball",
            "kind": "mesh",
            "file": "ball.stl",
            "scale": 1000.0,
            "role": "obstacle",
            "pose": {"position_mm": [440, 420, 135]},
        },
        sweeps=2,
    )
    points = np.vstack([t["points"] for t in read_truth(session).values()])
    on_ball = points[points[:, 2] > 20]
    radius = np.linalg.norm(on_ball - [440, 420, 135], axis=1)
    assert len(on_ball) > 500
    assert np.all(np.abs(radius - 120) < 0.5)  # a 60-segment sphere strays < 0.4 mm inside
    assert (session.truth_dir / "meshes" / "ball.stl").is_file()


def test_a_charuco_target_is_rendered_and_detected(tmp_path):
    scene = yaml.safe_load((SCENES / "calibration.yaml").read_text())
    scene["target"].update(kind="charuco", marker_mm=20, dictionary="DICT_4X4_100")
    scene["path"]["views"] = scene["path"]["views"][:1]
    path = tmp_path / "charuco.yaml"
    path.write_text(yaml.safe_dump(scene))
    simulate(load_scene(path), tmp_path / "session")
    session = SessionReader(tmp_path / "session")
    board = cv2.aruco.CharucoBoard(
        (13, 9), 28.0, 20.0, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_100)
    )
    detector = cv2.aruco.CharucoDetector(board)
    ambient = [f for f in session.frames if f.laser == -1]
    for frame in ambient:
        corners, ids, _, _ = detector.detectBoard(session.read_image(frame))
        assert ids is not None and len(ids) >= 0.8 * 12 * 8
