"""Points and voxels to binary PLY files through Open3D, with one scalar property per field.

Files are ``format binary_little_endian 1.0`` with ``double`` x, y, z in mm (world frame: a
point read back is the point written, so a model of a replay's voxel file is that replay's
model) and each field as its own vertex property, which CloudCompare shows as a scalar field. Open3D
0.20 writes attributes of five dtypes only — uint8 (``uchar``), uint16 (``uint16``), int32
(``int``), float32 (``float``) and float64 (``double``) — and refuses int64, so fields are
stored as: bool → uint8; uint8 and uint16 as they are; other integers → int32 when every
value fits (ValueError otherwise); float32 and float64 as they are, other floats → float64. Open3D
chooses the order of the properties in the file, not the order of the fields.

A file is written whole or not at all (``stripescan.utils.atomic_files``), so a crash never
leaves half a PLY under the final name.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import open3d as o3d

from stripescan.triangulation.voxels import Voxels
from stripescan.utils.atomic_files import atomic_path

# Open3D reads these PLY properties (and writes these attribute names) as positions, normals
# and colours, so a field of that name would not come back as itself.
_RESERVED = {"x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"}
_RESERVED |= {"positions", "normals", "colors"}
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_INT32 = np.iinfo(np.int32)


def write_points_ply(
    path: str | os.PathLike, points_mm: np.ndarray, fields: Mapping[str, np.ndarray]
) -> None:
    """Write world points (N, 3) in mm to the binary PLY ``path`` with ``fields``: name → (N,)
    values per point, e.g. camera, laser and sweep. At least one point (Open3D writes no
    empty cloud); bad names, shapes or values raise ValueError naming the file and field."""
    path = Path(path)
    points = np.asarray(points_mm)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"{path}: points must be (N, 3) with N ≥ 1, got shape {points.shape}")
    stored = points.astype(np.float64)
    if not np.all(np.isfinite(stored)):
        bad = points[~np.all(np.isfinite(stored), axis=1)][0]
        raise ValueError(f"{path}: points must be finite (mm), got {bad.tolist()}")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: no folder {path.parent} to write into")
    cloud = o3d.t.geometry.PointCloud()
    cloud.point.positions = o3d.core.Tensor(stored)
    for name, values in fields.items():
        cloud.point[name] = o3d.core.Tensor(_stored(path, name, values, len(points))[:, None])
    # The temporary name ends in .ply: Open3D picks the format by the extension.
    with atomic_path(path, suffix=".ply") as temporary:
        if not o3d.t.io.write_point_cloud(str(temporary), cloud, write_ascii=False):
            raise OSError(f"{path}: Open3D could not write the PLY file")


def write_voxels_ply(path: str | os.PathLike, voxels: Voxels) -> None:
    """Write one vertex per occupied voxel, at its centroid (world, mm), with the fields
    ``hits``, ``i``, ``j`` and ``k`` (int32). The voxel centres are not stored: they follow
    from i, j, k and the lattice (``Lattice.centres``)."""
    fields = {"hits": voxels.hits, "i": voxels.ijk[:, 0], "j": voxels.ijk[:, 1]}
    write_points_ply(path, voxels.centroid_mm, {**fields, "k": voxels.ijk[:, 2]})


def read_ply_fields(path: str | os.PathLike) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read a PLY point cloud through Open3D: the (N, 3) float64 points (mm) and every other
    vertex attribute by name, (N,) for a scalar field, in the dtype it was stored in."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such PLY file")
    vertices = _vertex_count(path)
    cloud = o3d.t.io.read_point_cloud(str(path), format="ply")
    # Open3D reads a cut-off body as far as it goes, or not at all, and says nothing.
    if "positions" not in cloud.point or len(cloud.point.positions) != vertices:
        raise ValueError(
            f"{path}: expected the {vertices} vertices its header declares, Open3D read "
            f"{len(cloud.point.positions) if 'positions' in cloud.point else 0}"
        )
    fields = {}
    for name in cloud.point:
        if name != "positions":
            values = cloud.point[name].numpy()
            fields[name] = values[:, 0] if values.shape[1:] == (1,) else values
    points = cloud.point.positions.numpy().astype(np.float64)
    if not np.all(np.isfinite(points)):
        row = int(np.flatnonzero(~np.all(np.isfinite(points), axis=1))[0])
        raise ValueError(f"{path}: vertex {row}: expected finite x, y, z (mm), got {points[row]}")
    return points, fields


# Bytes per value of each PLY property type, by its names in the PLY specification.
_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2,
              "int16": 2, "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4,
              "float": 4, "float32": 4, "double": 8, "float64": 8}  # fmt: skip
_HEADER_LIMIT = 1 << 16  # bytes: far beyond any header this suite reads


def _vertex_count(path: Path) -> int:
    """The vertex count a PLY file's header declares, checked against the file's size when
    the body is binary and the vertices come first with fixed-size properties; ValueError
    naming the file for a missing or broken header or a body shorter than declared."""
    with open(path, "rb") as handle:
        head = handle.read(_HEADER_LIMIT)
    end = head.find(b"end_header\n")
    if not head.startswith(b"ply\n") or end < 0:
        raise ValueError(f"{path}: expected a PLY header (ply ... end_header), found none")
    lines = head[:end].decode("ascii", "replace").splitlines()
    body_start = end + len(b"end_header\n")
    binary = any(line.startswith("format binary") for line in lines)
    vertices, row_bytes, element = None, 0, None
    for line in lines:
        words = line.split()
        if words[:1] == ["element"]:
            element = words[1] if len(words) == 3 else None
            if element == "vertex":
                if not words[2].isdigit():
                    raise ValueError(f"{path}: element vertex: expected a count, got {words[2]!r}")
                vertices = int(words[2])
            elif vertices is None:
                binary = False  # vertices not first: their bytes cannot be located here
        elif words[:1] == ["property"] and element == "vertex":
            size = _PLY_SIZES.get(words[1]) if len(words) == 3 else None
            if size is None:
                binary = False  # a list property: rows of varying size
            row_bytes += size or 0
    if vertices is None:
        raise ValueError(f"{path}: expected an 'element vertex N' line in the header")
    if binary and path.stat().st_size < body_start + vertices * row_bytes:
        raise ValueError(
            f"{path}: the header declares {vertices} vertices of {row_bytes} bytes, but the "
            f"file ends {body_start + vertices * row_bytes - path.stat().st_size} bytes short"
        )
    return vertices


def _stored(path: Path, name: str, values: np.ndarray, n: int) -> np.ndarray:
    """``values`` of field ``name`` as an (n,) array of a dtype Open3D writes."""
    if not isinstance(name, str) or not _NAME.fullmatch(name) or name in _RESERVED:
        raise ValueError(
            f"{path}: field name {name!r} must be letters, digits and _ (not first a digit), "
            f"and not one of {sorted(_RESERVED)}"
        )
    values = np.asarray(values)
    if values.shape != (n,):
        raise ValueError(f"{path}: field {name!r} has shape {values.shape}, expected ({n},)")
    kind = values.dtype
    if kind == np.bool_:
        return values.astype(np.uint8)
    if kind in (np.uint8, np.uint16, np.float32, np.float64):
        return values
    if np.issubdtype(kind, np.floating):
        return values.astype(np.float64)
    if np.issubdtype(kind, np.integer):
        if len(values) and (values.min() < _INT32.min or values.max() > _INT32.max):
            raise ValueError(
                f"{path}: field {name!r} has values from {values.min()} to {values.max()}, "
                f"beyond int32 (PLY int), the widest integer Open3D writes"
            )
        return values.astype(np.int32)
    raise ValueError(f"{path}: field {name!r} has dtype {kind}, expected integers or floats")
