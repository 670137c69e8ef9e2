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
    rig: {...}        # stripescan.simulator.simulated_rig, defaults when absent
    imaging: {...}    # stripescan.simulator.imaging, defaults when absent
    path: {kind: raster, ...} or {kind: views, views: [...]}

Poses follow the suite's one grammar (``stripescan.utils.yaml_fields``): ``rotation_deg``
(extrinsic x-y-z Euler angles), ``quaternion_xyzw`` or a ``matrix``; a pose with a position
alone stands unrotated. Reading uses ``yaml.safe_load`` only; every problem names the file and
the field.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stripescan.modeling.shapes import Shape
from stripescan.triangulation.voxels import Lattice
from stripescan.utils.transforms import pose_to_matrix
from stripescan.utils.validation import FieldError, is_int, is_positive_finite
from stripescan.utils.yaml_fields import FieldReader

SCENE_FORMAT_VERSION = 1
TARGET_KINDS = ("chessboard", "charuco")
UPRIGHT = (0.0, 0.0, 0.0)  # the rotation (deg) of a pose that states none

_TOP_KEYS = (
    "format_version",
    "name",
    "seed",
    "workspace",
    "shapes",
    "target",
    "rig",
    "imaging",
    "path",
)
_SHAPE_KEYS = ("name", "kind", "size_mm", "file", "scale", "pose", "role", "albedo")
_TARGET_KEYS = (
    "kind",
    "inner_corners",
    "square_mm",
    "marker_mm",
    "dictionary",
    "margin_mm",
    "pose",
)


# The paper's grid has 100 voxels a side; a 4 m cell at 0.04 mm would need 100,000. More is a
# unit mistake (voxel_mm 1e-300 went through and made nothing of the scan).
MAX_VOXELS_PER_SIDE = 100_000


@dataclass(frozen=True)
class Workspace:
    """The scanned volume: an axis-aligned box in the world frame cut into cubic voxels (mm),
    on the lattice of ``voxel_mm`` cubes cornered at ``origin_mm``."""

    origin_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    size_mm: tuple[float, float, float] = (1000.0, 1000.0, 1000.0)
    voxel_mm: float = 10.0

    def __post_init__(self) -> None:
        if not all(is_positive_finite(side) for side in self.size_mm):
            raise FieldError("size_mm", "3 positive lengths (mm)", list(self.size_mm))
        if not is_positive_finite(self.voxel_mm):
            raise FieldError("voxel_mm", "a positive length (mm)", self.voxel_mm)
        if max(self.size_mm) / self.voxel_mm > MAX_VOXELS_PER_SIDE:
            raise FieldError(
                "voxel_mm",
                f"at most {MAX_VOXELS_PER_SIDE} voxels along the workspace's longest side "
                f"({max(self.size_mm):g} mm)",
                self.voxel_mm,
            )

    @property
    def lattice(self) -> Lattice:
        return Lattice(self.voxel_mm, self.origin_mm)

    @property
    def shape(self) -> tuple[int, int, int]:
        """Voxel counts along world x, y, z."""
        return tuple(int(round(s / self.voxel_mm)) for s in self.size_mm)

    def contains(self, ijk: np.ndarray) -> np.ndarray:
        """Which voxels (N, 3) of the lattice lie inside the volume: (N,) bool."""
        return np.all((ijk >= 0) & (ijk < np.asarray(self.shape)), axis=1)


@dataclass(frozen=True)
class Target:
    """A planar calibration target printed on a plate: local x along its columns, y along its
    rows, z into the plate (OpenCV's board convention), the printed face at z = 0.

    ``inner_corners`` is (columns, rows) of inner corners for a chessboard; a ChArUco board of
    (columns + 1) × (rows + 1) squares has the same inner corners, and markers of ``marker_mm``.
    The board's local origin is its centre; the printed area has a white margin of
    ``margin_mm``.
    """

    kind: str
    inner_corners: tuple[int, int]
    square_mm: float
    T_world_target: np.ndarray
    marker_mm: float = 0.0
    dictionary: str = "DICT_4X4_50"
    margin_mm: float = 20.0
    thickness_mm: float = 4.0

    def __post_init__(self) -> None:
        if self.kind not in TARGET_KINDS:
            raise FieldError("kind", f"one of {', '.join(TARGET_KINDS)}", self.kind)
        corners = tuple(self.inner_corners)
        if len(corners) != 2 or not all(is_int(n) and n >= 2 for n in corners):
            raise FieldError("inner_corners", "two whole numbers of at least 2", list(corners))
        object.__setattr__(self, "inner_corners", (int(corners[0]), int(corners[1])))
        if not is_positive_finite(self.square_mm):
            raise FieldError("square_mm", "a positive length (mm)", self.square_mm)
        if self.kind == "charuco" and not 0 < self.marker_mm < self.square_mm:
            raise FieldError(
                "marker_mm",
                f"a marker size between 0 and square_mm ({self.square_mm})",
                self.marker_mm,
            )
        if not self.margin_mm >= 0:
            raise FieldError("margin_mm", "a length >= 0 (mm)", self.margin_mm)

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
    kind = reader.text("kind")
    mesh_file = None
    if kind == "mesh":
        rel = reader.text("file")
        mesh_file = (folder / rel).resolve()
        if not mesh_file.is_file():
            reader.fail("file", "an existing STL, OBJ or PLY file", str(mesh_file))
        size = (reader.number("scale", default=1.0),)
    else:
        size = tuple(reader.numbers("size_mm"))
    return reader.build(
        None,
        Shape,
        {"size_mm": "scale" if kind == "mesh" else "size_mm", "mesh_file": "file"},
        name=reader.text("name"),
        kind=kind,
        size_mm=size,
        T_world_shape=reader.pose("pose", default_rotation_deg=UPRIGHT),
        role=reader.text("role"),
        albedo=reader.number("albedo", default=0.6),
        mesh_file=mesh_file,
    )


def _read_target(reader: FieldReader) -> Target:
    kind = reader.text("kind")
    square = reader.number("square_mm")
    return reader.build(
        None,
        Target,
        kind=kind,
        inner_corners=tuple(reader.integers("inner_corners")),
        square_mm=square,
        T_world_target=reader.pose("pose", default_rotation_deg=UPRIGHT),
        # A ChArUco board's markers fill 0.7 of a square unless the file says otherwise.
        marker_mm=reader.number("marker_mm", default=0.7 * square if kind == "charuco" else 0.0),
        dictionary=reader.text("dictionary", default="DICT_4X4_50"),
        margin_mm=reader.number("margin_mm", default=20.0),
    )


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene YAML file."""
    path = Path(path)
    top = FieldReader.load(path, _TOP_KEYS)
    top.format_version(SCENE_FORMAT_VERSION)
    ws = top.child("workspace", ("origin_mm", "size_mm", "voxel_mm"), default={})
    workspace = ws.build(
        None,
        Workspace,
        origin_mm=tuple(ws.numbers("origin_mm", (3,), default=Workspace.origin_mm)),
        size_mm=tuple(ws.numbers("size_mm", (3,), default=Workspace.size_mm)),
        voxel_mm=ws.number("voxel_mm", default=Workspace.voxel_mm),
    )
    shapes = tuple(_read_shape(item, path.parent) for item in top.items("shapes", _SHAPE_KEYS))
    names = [s.name for s in shapes]
    for k, name in enumerate(names):
        if name in names[:k] or name == "target":
            top.fail(f"shapes[{k}].name", "a unique name other than 'target'", name)
    target = _read_target(top.child("target", _TARGET_KEYS)) if top.has("target") else None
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
        raw=top.data,
    )
