"""Points and voxels to binary PLY files through Open3D, with one scalar property per field.

Files are ``format binary_little_endian 1.0`` with ``float`` x, y, z in mm (world frame) and
each field as its own vertex property, which CloudCompare shows as a scalar field. Open3D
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
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: no folder {path.parent} to write into")
    cloud = o3d.t.geometry.PointCloud()
    cloud.point.positions = o3d.core.Tensor(points.astype(np.float32))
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
    cloud = o3d.t.io.read_point_cloud(str(path), format="ply")
    if "positions" not in cloud.point:
        raise ValueError(f"{path}: Open3D could not read it as a PLY point cloud")
    fields = {}
    for name in cloud.point:
        if name != "positions":
            values = cloud.point[name].numpy()
            fields[name] = values[:, 0] if values.shape[1:] == (1,) else values
    return cloud.point.positions.numpy().astype(np.float64), fields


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
