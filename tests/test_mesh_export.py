"""PLY meshes of the GNG model: the whole model with each vertex's cluster, and one per
obstacle, read back through Open3D."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from stripescan.modeling.mesh_export import write_model_mesh, write_obstacle_meshes
from stripescan.triangulation.ply import read_ply_fields

# Two obstacles: a tetrahedron (nodes 0, 2, 3, 5) and a square of two triangles (1, 4, 6, 7),
# and node 8 left out; positions far from the origin, in mm.
_NODES = np.array(
    [[1000.0, 0, 0], [0, 2000, 0], [1010, 0, 0], [1000, 10, 0], [10, 2000, 0],
     [1000, 0, 10], [10, 2010, 0], [0, 2010, 0], [500, 500, 500]]
)  # fmt: skip
_TRIANGLES = np.array([[0, 2, 3], [0, 2, 5], [0, 3, 5], [2, 3, 5], [1, 4, 6], [1, 6, 7]])
_CLUSTER = np.array([0, 1, 0, 0, 1, 0, 1, 1, -1])


def _read_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    mesh = o3d.io.read_triangle_mesh(str(path))
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)


def test_the_model_mesh_holds_every_node_its_cluster_and_the_patches(tmp_path):
    path = tmp_path / "model.ply"
    write_model_mesh(path, _NODES, _TRIANGLES, _CLUSTER)
    assert path.read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")
    vertices, triangles = _read_mesh(path)
    assert np.allclose(vertices, _NODES, atol=1e-3)  # float32
    assert np.array_equal(triangles, _TRIANGLES)
    positions, fields = read_ply_fields(path)
    assert np.allclose(positions, _NODES, atol=1e-3)
    assert fields.keys() == {"cluster"} and fields["cluster"].dtype == np.int32
    assert np.array_equal(fields["cluster"], _CLUSTER)
    assert [p.name for p in tmp_path.iterdir()] == ["model.ply"]  # no temporary file left


def test_each_obstacle_gets_a_mesh_of_its_nodes_and_patches(tmp_path):
    paths = write_obstacle_meshes(tmp_path, _NODES, _TRIANGLES, _CLUSTER, prefix="scan")
    assert [p.name for p in paths] == ["scan-000.ply", "scan-001.ply"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scan-000.ply", "scan-001.ply"]
    for c, path in enumerate(paths):
        vertices, triangles = _read_mesh(path)
        _, fields = read_ply_fields(path)
        node = fields["node"]
        assert np.array_equal(node, np.flatnonzero(_CLUSTER == c))
        assert np.allclose(vertices, _NODES[node], atol=1e-3)
        mine = _TRIANGLES[_CLUSTER[_TRIANGLES[:, 0]] == c]
        assert np.array_equal(node[triangles], mine)


def test_an_obstacle_without_patches_gets_its_vertices(tmp_path):
    (path,) = write_obstacle_meshes(tmp_path, _NODES[:2], np.empty((0, 3), int), [0, 0])
    positions, fields = read_ply_fields(path)
    assert np.allclose(positions, _NODES[:2], atol=1e-3)
    assert fields["node"].tolist() == [0, 1]


def test_a_mesh_replaces_an_older_file(tmp_path):
    path = tmp_path / "model.ply"
    path.write_text("old")
    write_model_mesh(path, _NODES, _TRIANGLES, _CLUSTER)
    assert len(_read_mesh(path)[1]) == len(_TRIANGLES)


def test_bad_input_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="no folder"):
        write_model_mesh(tmp_path / "missing" / "model.ply", _NODES, _TRIANGLES, _CLUSTER)
    with pytest.raises(ValueError, match="node indices"):
        write_model_mesh(tmp_path / "model.ply", _NODES, _TRIANGLES + 9, _CLUSTER)
    with pytest.raises(ValueError, match="cluster"):
        write_model_mesh(tmp_path / "model.ply", _NODES, _TRIANGLES, _CLUSTER[:-1])
    mixed = np.vstack([_TRIANGLES, [[0, 1, 2]]])
    with pytest.raises(ValueError, match="one cluster"):
        write_obstacle_meshes(tmp_path, _NODES, mixed, _CLUSTER)
    assert list(tmp_path.iterdir()) == []
