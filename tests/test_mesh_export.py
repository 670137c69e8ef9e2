"""PLY meshes of the GNG model: the whole model with each vertex's cluster, normal and colour,
its patches and its graph's edges, and one per obstacle, read back through Open3D."""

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
# The graph: the tetrahedron's six edges, the square's five, and one between the obstacles.
_EDGES = np.array(
    [[0, 2], [0, 3], [0, 5], [2, 3], [2, 5], [3, 5], [1, 4], [1, 6], [1, 7], [4, 6], [6, 7],
     [0, 1]]
)  # fmt: skip


def _edge_element(path) -> np.ndarray:
    """The (E, 2) ``edge`` element of one of these files, read from its bytes."""
    data = path.read_bytes()
    header = data[: data.index(b"end_header\n")].decode("ascii").splitlines()
    counts = {line.split()[1]: int(line.split()[2]) for line in header if line.startswith("elem")}
    vertex_bytes = counts["vertex"] * (6 * 4 + 3 + 4)
    face_bytes = counts["face"] * (1 + 3 * 4)
    start = data.index(b"end_header\n") + len(b"end_header\n") + vertex_bytes + face_bytes
    edges = np.frombuffer(data[start:], dtype="<i4").reshape(-1, 2)
    assert len(edges) == counts["edge"]
    return edges


def _read_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    mesh = o3d.io.read_triangle_mesh(str(path))
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)


def test_the_model_mesh_holds_every_node_its_cluster_and_the_patches(tmp_path):
    path = tmp_path / "model.ply"
    write_model_mesh(path, _NODES, _TRIANGLES, _CLUSTER, _EDGES)
    assert path.read_bytes().startswith(b"ply\nformat binary_little_endian 1.0\n")
    vertices, triangles = _read_mesh(path)
    assert np.allclose(vertices, _NODES, atol=1e-3)  # float32
    assert np.array_equal(triangles, _TRIANGLES)
    positions, fields = read_ply_fields(path)
    assert np.allclose(positions, _NODES, atol=1e-3)
    assert fields.keys() == {"cluster", "normals", "colors"}
    assert fields["cluster"].dtype == np.int32
    assert np.array_equal(fields["cluster"], _CLUSTER)
    assert np.array_equal(_edge_element(path), _EDGES)
    mesh = o3d.io.read_triangle_mesh(str(path))
    colours = np.round(np.asarray(mesh.vertex_colors) * 255).astype(int)
    assert len({tuple(c) for c in colours[_CLUSTER == 0]}) == 1
    assert tuple(colours[0]) != tuple(colours[1]) and tuple(colours[8]) == (200, 200, 200)
    normals = np.asarray(mesh.vertex_normals)
    np.testing.assert_allclose(np.linalg.norm(normals[:8], axis=1), 1.0, atol=1e-6)
    assert np.all(normals[8] == 0)  # a node in no triangle
    np.testing.assert_allclose(normals[[1, 4, 6, 7]], [[0, 0, 1]] * 4, atol=1e-6)  # the square
    assert [p.name for p in tmp_path.iterdir()] == ["model.ply"]  # no temporary file left


def test_each_obstacle_gets_a_mesh_of_its_nodes_and_patches(tmp_path):
    paths = write_obstacle_meshes(tmp_path, _NODES, _TRIANGLES, _CLUSTER, _EDGES, prefix="scan")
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
        links = _EDGES[np.all(_CLUSTER[_EDGES] == c, axis=1)]  # not the one between them
        assert np.array_equal(node[_edge_element(path)], links)


def test_an_obstacle_without_patches_gets_its_vertices(tmp_path):
    (path,) = write_obstacle_meshes(
        tmp_path, _NODES[:2], np.empty((0, 3), int), [0, 0], np.array([[0, 1]])
    )
    positions, fields = read_ply_fields(path)
    assert np.allclose(positions, _NODES[:2], atol=1e-3)
    assert fields["node"].tolist() == [0, 1]


def test_a_mesh_replaces_an_older_file(tmp_path):
    path = tmp_path / "model.ply"
    path.write_text("old")
    write_model_mesh(path, _NODES, _TRIANGLES, _CLUSTER, _EDGES)
    assert len(_read_mesh(path)[1]) == len(_TRIANGLES)


def test_bad_input_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="no folder"):
        write_model_mesh(tmp_path / "missing" / "m.ply", _NODES, _TRIANGLES, _CLUSTER, _EDGES)
    with pytest.raises(ValueError, match="node indices"):
        write_model_mesh(tmp_path / "model.ply", _NODES, _TRIANGLES + 9, _CLUSTER, _EDGES)
    with pytest.raises(ValueError, match="cluster"):
        write_model_mesh(tmp_path / "model.ply", _NODES, _TRIANGLES, _CLUSTER[:-1], _EDGES)
    with pytest.raises(ValueError, match="edges must be node index pairs"):
        write_model_mesh(tmp_path / "model.ply", _NODES, _TRIANGLES, _CLUSTER, _EDGES + 9)
    mixed = np.vstack([_TRIANGLES, [[0, 1, 2]]])
    with pytest.raises(ValueError, match="one cluster"):
        write_obstacle_meshes(tmp_path, _NODES, mixed, _CLUSTER, _EDGES)
    assert list(tmp_path.iterdir()) == []
