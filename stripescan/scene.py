"""Scene files for the simulator: the solids, the calibration target, the rig, imaging and path.

A scene YAML holds, all lengths in mm and angles in degrees, poses in the world frame::

    format_version: 1
    name: fig10
    seed: 7
    workspace: {origin_mm: [0, 0, 0], size_mm: [1000, 1000, 1000], voxel_mm: 10}
    shapes:
      - {name: floor, kind: plate, size_mm: [1000, 1000, 10], role: cad,
         pose: {position_mm: [500, 500, -5], rotation_deg: [0, 0, 0]}}
    target: {kind: chessboard, inner_corners: [9, 6], square_mm: 25,
             pose: {position_mm: [...], rotation_deg: [...]}}      # calibration scenes only
    rig: {...}        # stripescan.simulator.rig_model, defaults when absent
    imaging: {...}    # stripescan.simulator.imaging, defaults when absent
    path: {kind: raster, ...} or {kind: views, views: [...]}

``rotation_deg`` is extrinsic x-y-z Euler angles; ``quaternion_xyzw`` may be given instead.
Reading uses ``yaml.safe_load`` only; every problem names the file and the field.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from stripescan.calibration.transforms import pose_to_matrix
from stripescan.fields import FieldReader, SceneFileError
from stripescan.modeling.shapes import ROLES, SHAPE_KINDS, Shape

SCENE_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Workspace:
    """The scanned volume: an axis-aligned box in the world frame cut into cubic voxels (mm)."""

    origin_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    size_mm: tuple[float, float, float] = (1000.0, 1000.0, 1000.0)
    voxel_mm: float = 10.0

    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxel counts along world x, y, z."""
        return tuple(int(round(s / self.voxel_mm)) for s in self.size_mm)

    def voxel_index(self, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) int voxel indices of world points (mm), and the mask of those inside."""
        ijk = np.floor((points_world - np.asarray(self.origin_mm)) / self.voxel_mm).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < np.asarray(self.shape)), axis=1)
        return ijk, inside

    def voxel_centres(self, ijk: np.ndarray) -> np.ndarray:
        """World coordinates (mm) of the centres of voxels ``ijk`` (N, 3)."""
        return np.asarray(self.origin_mm) + (ijk + 0.5) * self.voxel_mm


@dataclass(frozen=True)
class Target:
    """A planar calibration target printed on a plate: local x along its columns, y along its
    rows, z into the plate (OpenCV's board convention), the printed face at z = 0.

    ``inner_corners`` is (columns, rows) of inner corners for a chessboard; a ChArUco board of
    (columns + 1) × (rows + 1) squares has the same inner corners. The board's local origin is
    its centre; the printed area has a white margin of ``margin_mm``.
    """

    kind: str
    inner_corners: tuple[int, int]
    square_mm: float
    T_world_target: np.ndarray
    marker_mm: float = 0.0
    dictionary: str = "DICT_4X4_50"
    margin_mm: float = 20.0
    thickness_mm: float = 4.0

    @property
    def squares(self) -> tuple[int, int]:
        return self.inner_corners[0] + 1, self.inner_corners[1] + 1

    @property
    def extent_mm(self) -> tuple[float, float]:
        """Width and height of the plate, mm."""
        nx, ny = self.squares
        return nx * self.square_mm + 2 * self.margin_mm, ny * self.square_mm + 2 * self.margin_mm

    def plate(self) -> Shape:
        w, h = self.extent_mm
        return Shape(
            name="target",
            kind="plate",
            size_mm=(w, h, self.thickness_mm),
            # The printed face is the plate's local z = 0 plane: shift the solid behind it.
            T_world_shape=self.T_world_target
            @ pose_to_matrix([0, 0, self.thickness_mm / 2], [0, 0, 0, 1]),
            role="cad",
            albedo=1.0,
        )


@dataclass(frozen=True)
class Scene:
    """A parsed scene file; ``source`` is the file it came from (for messages and truth)."""

    name: str
    seed: int
    workspace: Workspace
    shapes: tuple[Shape, ...]
    target: Target | None
    rig: Mapping[str, Any]
    imaging: Mapping[str, Any]
    path: Mapping[str, Any]
    source: Path | None = None
    raw: Mapping[str, Any] = field(default_factory=dict)

    def all_shapes(self) -> list[Shape]:
        """The solids to ray-cast: the scene's shapes, then the target plate if there is one."""
        return list(self.shapes) + ([self.target.plate()] if self.target else [])


def _read_shape(reader: FieldReader, folder: Path) -> Shape:
    kind = reader.choice("kind", SHAPE_KINDS)
    mesh_file = None
    if kind == "mesh":
        rel = reader.text("file")
        mesh_file = (folder / rel).resolve()
        if not mesh_file.is_file():
            reader.fail("file", "an existing STL, OBJ or PLY file", str(mesh_file))
        size = (reader.number("scale", default=1.0, positive=True),)
    else:
        count = {"box": 3, "plate": 3, "cylinder": 2, "sphere": 1}[kind]
        size = tuple(reader.vector("size_mm", count, positive=True))
    return Shape(
        name=reader.text("name"),
        kind=kind,
        size_mm=size,
        T_world_shape=reader.pose("pose"),
        role=reader.choice("role", ROLES),
        albedo=reader.number("albedo", default=0.6, low=0.0, high=1.0),
        mesh_file=mesh_file,
    )


def _read_target(reader: FieldReader) -> Target:
    kind = reader.choice("kind", ("chessboard", "charuco"))
    corners = reader.vector("inner_corners", 2, positive=True)
    if any(c != int(c) or c < 2 for c in corners):
        reader.fail("inner_corners", "two whole numbers of at least 2", list(corners))
    square = reader.number("square_mm", positive=True)
    marker = reader.number("marker_mm", default=0.7 * square if kind == "charuco" else 0.0)
    if kind == "charuco" and not 0 < marker < square:
        reader.fail("marker_mm", f"a marker size between 0 and square_mm ({square})", marker)
    return Target(
        kind=kind,
        inner_corners=(int(corners[0]), int(corners[1])),
        square_mm=square,
        T_world_target=reader.pose("pose"),
        marker_mm=marker,
        dictionary=reader.text("dictionary", default="DICT_4X4_50"),
        margin_mm=reader.number("margin_mm", default=20.0, low=0.0),
    )


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene YAML file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise SceneFileError(path, "", "an existing scene file", "no such file") from None
    except yaml.YAMLError as exc:
        raise SceneFileError(path, "", "valid YAML", str(exc).replace("\n", " ")) from None
    top = FieldReader(
        path,
        data,
        "",
        allowed={
            "format_version",
            "name",
            "seed",
            "workspace",
            "shapes",
            "target",
            "rig",
            "imaging",
            "path",
        },
    )
    top.format_version(SCENE_FORMAT_VERSION)
    ws = top.child("workspace", allowed={"origin_mm", "size_mm", "voxel_mm"}, default={})
    workspace = Workspace(
        origin_mm=tuple(ws.vector("origin_mm", 3, default=Workspace.origin_mm)),
        size_mm=tuple(ws.vector("size_mm", 3, default=Workspace.size_mm, positive=True)),
        voxel_mm=ws.number("voxel_mm", default=Workspace.voxel_mm, positive=True),
    )
    shapes = tuple(
        _read_shape(item, path.parent)
        for item in top.items(
            "shapes", allowed={"name", "kind", "size_mm", "file", "scale", "pose", "role", "albedo"}
        )
    )
    names = [s.name for s in shapes]
    for k, name in enumerate(names):
        if name in names[:k] or name == "target":
            top.fail(f"shapes[{k}].name", "a unique name other than 'target'", name)
    target = None
    if top.has("target"):
        target = _read_target(
            top.child(
                "target",
                allowed={
                    "kind",
                    "inner_corners",
                    "square_mm",
                    "marker_mm",
                    "dictionary",
                    "margin_mm",
                    "pose",
                },
            )
        )
    return Scene(
        name=top.text("name"),
        seed=top.integer("seed", default=0),
        workspace=workspace,
        shapes=shapes,
        target=target,
        rig=top.mapping("rig", default={}),
        imaging=top.mapping("imaging", default={}),
        path=top.mapping("path"),
        source=path,
        raw=data,
    )
