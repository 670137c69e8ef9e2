"""Binary PLY through Open3D: the header, the dtypes fields are stored in and read back as,
voxel files, errors naming the file and field, and writes that never leave half a file."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from stripescan.triangulation.ply import read_ply_fields, write_points_ply, write_voxels_ply
from stripescan.triangulation.voxels import VoxelGrid


def _header(path) -> list[str]:
    data = path.read_bytes()
    return data[: data.index(b"end_header\n")].decode("ascii").splitlines()


def _points(n: int = 7) -> np.ndarray:
    return np.random.default_rng(1).uniform(0.0, 1000.0, size=(n, 3))


def test_fields_are_binary_scalar_properties_in_the_documented_dtypes(tmp_path):
    points = _points()
    fields = {
        "camera": np.array([0, 1, 0, 1, 0, 1, 1]),  # int64 → int
        "laser": np.arange(7, dtype=np.int32) - 3,
        "sweep": np.arange(7, dtype=np.uint16) * 9000,
        "valid": np.array([True, False, True, True, False, True, False]),
        "grey": np.arange(250, 257, dtype=np.int64) % 256,
        "shade": np.arange(7, dtype=np.uint8) * 40,
        "range_mm": np.linspace(-1.5, 1e6, 7).astype(np.float32),
        "time_s": np.linspace(0.0, 1.0, 7) + 1e-12,
    }
    path = tmp_path / "points.ply"
    write_points_ply(path, points, fields)

    header = _header(path)
    assert header[:2] == ["ply", "format binary_little_endian 1.0"]
    assert "element vertex 7" in header
    properties = {line.split()[2]: line.split()[1] for line in header if line.startswith("prop")}
    assert properties == {
        "x": "double",
        "y": "double",
        "z": "double",
        "camera": "int",
        "laser": "int",
        "sweep": "uint16",
        "valid": "uchar",
        "grey": "int",
        "shade": "uchar",
        "range_mm": "float",
        "time_s": "double",
    }

    read, back = read_ply_fields(path)
    assert read.dtype == np.float64 and read.shape == (7, 3)
    np.testing.assert_array_equal(read, points)  # exactly the points written
    assert set(back) == set(fields)
    for name, values in fields.items():
        assert back[name].shape == (7,)
        np.testing.assert_array_equal(back[name], values, err_msg=name)
    expected = {"camera": np.int32, "sweep": np.uint16, "valid": np.uint8, "time_s": np.float64}
    for name, dtype in expected.items():
        assert back[name].dtype == dtype, name


def test_voxels_file_holds_centroids_hits_and_indices(tmp_path):
    points = np.array([[1.0, 2.0, 3.0], [3.0, 4.0, 5.0], [995.5, 0.5, 10.0]])
    voxels = VoxelGrid.from_points(points).voxels()
    path = tmp_path / "voxels.ply"
    write_voxels_ply(path, voxels)

    names = [line.split()[2] for line in _header(path) if line.startswith("property")]
    assert sorted(names) == ["hits", "i", "j", "k", "x", "y", "z"]
    centroids, fields = read_ply_fields(path)
    np.testing.assert_allclose(centroids, [[2.0, 3.0, 4.0], [995.5, 0.5, 10.0]], rtol=1e-7)
    np.testing.assert_array_equal(fields["hits"], [2, 1])
    ijk = np.stack([fields["i"], fields["j"], fields["k"]], axis=1)
    np.testing.assert_array_equal(ijk, voxels.ijk)


def test_open3d_itself_sees_the_fields_as_point_attributes(tmp_path):
    path = tmp_path / "points.ply"
    write_points_ply(path, _points(3), {"camera": np.array([0, 1, 1])})
    cloud = o3d.t.io.read_point_cloud(str(path))
    assert set(cloud.point) == {"positions", "camera"}
    assert cloud.point["camera"].shape == o3d.core.SizeVector([3, 1])


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"camera": np.zeros(6, np.int32)}, r"field 'camera' has shape \(6,\), expected \(7,\)"),
        ({"camera": np.zeros((7, 1), np.int32)}, "field 'camera' has shape"),
        ({"has space": np.zeros(7)}, "field name 'has space'"),
        ({"2nd": np.zeros(7)}, "field name '2nd'"),
        ({"x": np.zeros(7)}, "field name 'x'"),
        ({"red": np.zeros(7, np.uint8)}, "field name 'red'"),
        ({"normals": np.zeros(7)}, "field name 'normals'"),
        ({"seq": np.full(7, 2**31, np.int64)}, "field 'seq' has values .* beyond int32"),
        ({"seq": np.full(7, 2**31, np.uint32)}, "field 'seq' has values .* beyond int32"),
        ({"label": np.array(["a"] * 7)}, "field 'label' has dtype"),
    ],
)
def test_bad_fields_are_refused_naming_file_and_field(tmp_path, fields, message):
    path = tmp_path / "points.ply"
    with pytest.raises(ValueError, match=message) as error:
        write_points_ply(path, _points(), fields)
    assert str(path) in str(error.value)
    assert not any(tmp_path.iterdir())


def test_bad_points_are_refused_naming_the_file(tmp_path):
    path = tmp_path / "points.ply"
    for points in (np.empty((0, 3)), np.zeros((4, 2))):
        with pytest.raises(ValueError, match="points must be") as error:
            write_points_ply(path, points, {})
        assert str(path) in str(error.value)
    with pytest.raises(FileNotFoundError, match="no folder"):
        write_points_ply(tmp_path / "missing" / "points.ply", _points(), {})


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "points.ply"
    write_points_ply(path, _points(), {"camera": np.zeros(7, np.int32)})
    before = path.read_bytes()

    def crash_halfway(filename, cloud, write_ascii):
        with open(filename, "wb") as handle:
            handle.write(before[: len(before) // 2])
        raise RuntimeError("disk full")

    monkeypatch.setattr(o3d.t.io, "write_point_cloud", crash_halfway)
    with pytest.raises(RuntimeError, match="disk full"):
        write_points_ply(path, _points(), {"camera": np.ones(7, np.int32)})
    monkeypatch.setattr(o3d.t.io, "write_point_cloud", lambda *args, **kwargs: False)
    with pytest.raises(OSError, match="could not write"):
        write_points_ply(path, _points(), {"camera": np.ones(7, np.int32)})
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["points.ply"]


def test_an_existing_file_is_replaced_whole(tmp_path):
    path = tmp_path / "points.ply"
    write_points_ply(path, _points(7), {"camera": np.zeros(7, np.int32)})
    write_points_ply(path, _points(2), {"laser": np.array([4, 5])})
    points, fields = read_ply_fields(path)
    assert points.shape == (2, 3)
    assert list(fields) == ["laser"]
    assert [p.name for p in tmp_path.iterdir()] == ["points.ply"]


def test_reading_a_missing_or_foreign_file_says_so(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing.ply"):
        read_ply_fields(tmp_path / "nothing.ply")
    junk = tmp_path / "junk.ply"
    junk.write_bytes(b"not a ply file\n")
    with pytest.raises(ValueError, match="junk.ply"):
        read_ply_fields(junk)


def _cut(path, keep: int):
    data = path.read_bytes()
    path.write_bytes(data[:keep])


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda p: _cut(p, p.read_bytes().index(b"end_header\n") + 11), "ends 196 bytes short"),
        (lambda p: _cut(p, len(p.read_bytes()) - 5), "ends 5 bytes short"),
        (lambda p: _cut(p, 40), "expected a PLY header"),
        (lambda p: p.write_bytes(p.read_bytes().replace(b"vertex 7", b"vertex 9")), "short"),
    ],
    ids=["header only", "truncated", "torn header", "count too high"],
)
def test_a_damaged_file_is_refused_not_read_as_far_as_it_goes(tmp_path, damage, message):
    path = tmp_path / "voxels.ply"
    write_points_ply(path, _points(7), {"hits": np.ones(7, np.int32)})  # 28 bytes a vertex
    damage(path)
    with pytest.raises(ValueError, match=message) as error:
        read_ply_fields(path)
    assert str(path) in str(error.value)


def test_non_finite_points_are_refused_on_read_and_write(tmp_path):
    path = tmp_path / "points.ply"
    points = _points(3)
    write_points_ply(path, points, {})
    data = bytearray(path.read_bytes())
    start = data.index(b"end_header\n") + 11
    data[start + 24 : start + 32] = np.float64(np.nan).tobytes()  # vertex 1's x
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="vertex 1: expected finite"):
        read_ply_fields(path)
    points[2, 0] = np.inf
    with pytest.raises(ValueError, match="points must be finite"):
        write_points_ply(tmp_path / "huge.ply", points, {})
    assert not (tmp_path / "huge.ply").exists()
