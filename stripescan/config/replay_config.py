"""The configuration of offline replay: every stage's parameters in one YAML file.

``stripescan replay --print-config`` writes the defaults; a file given with ``--config`` holds
any subset of them, and what it leaves out keeps its default. Sections, in the order the stages
run::

    triangulation:   stripe extraction, geometry, cross-check and voxel lattice
                     (TriangulationSettings)
    voxels:          min_hits, the hits a voxel needs to count as occupied
    cad:             scene (a scene YAML whose ``role: cad`` shapes are the known structure;
                     null: the session's own truth/scene.yaml), threshold_voxels,
                     registration_error_mm (the CAD's expected misplacement, added to it)
    density:         neighbours (m, the points of each plane fit), floor (× the mean density)
    gng:             the GrowingNeuralGas parameters but max_nodes and random_state
    model:           nodes (the node counts to model), seed, clearance_voxels (GNG edges
                     through empty space farther than this from the data are cut), gap_voxels
                     (the cross-check's point clustering), min_obstacle_area_mm2 (smaller
                     objects are noise)
    pictures:        renderer (auto | open3d | matplotlib | none, which draws none)

Every key is checked: an unknown key, a value of the wrong type or one a stage refuses is an
error naming the file and the key path (``triangulation.stripes.method``).
"""

from __future__ import annotations

import dataclasses
import inspect
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stripescan.modeling.cad import DEFAULT_THRESHOLD_VOXELS
from stripescan.modeling.density import DEFAULT_FLOOR, DEFAULT_NEIGHBOURS
from stripescan.modeling.gng import GrowingNeuralGas
from stripescan.triangulation.consistency import ANGLE_TOLERANCE_DEG, RANGE_TOLERANCE_MM
from stripescan.triangulation.geometry import MIN_INCIDENCE_DEG
from stripescan.triangulation.stripes import StripeSettings
from stripescan.triangulation.voxels import Lattice
from stripescan.utils.yaml_fields import FieldReader
from stripescan.utils.yaml_text import dump_yaml, plain

RENDERERS = ("auto", "open3d", "matplotlib", "none")  # none: no pictures (batch runs)
# The estimator's own parameters that the model stage sets per run, not the configuration.
_GNG_SET_PER_RUN = ("max_nodes", "random_state")
_TWO_POINTS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class TriangulationSettings:
    """Every parameter of the triangulation stage: stripe extraction, geometry, the cameras'
    cross-check, the voxel grid and its bounds (``stripescan.workflows.session_triangulation``).
    """

    stripes: StripeSettings = field(default_factory=StripeSettings)
    min_incidence_deg: float = MIN_INCIDENCE_DEG
    cross_check: bool = True
    angle_tolerance_deg: float = ANGLE_TOLERANCE_DEG
    range_tolerance_mm: float = RANGE_TOLERANCE_MM
    lattice: Lattice = field(default_factory=Lattice)
    # (low, high) corners (mm, world frame) of the voxels kept; points outside are counted and
    # reported. None: the data's own extent, every point a voxel.
    bounds_mm: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None


@dataclass(frozen=True)
class VoxelSettings:
    min_hits: int = 1

    def __post_init__(self) -> None:
        if self.min_hits < 1:
            raise ValueError(f"must be at least 1, got {self.min_hits}")


@dataclass(frozen=True)
class CadSettings:
    scene: str | None = None
    threshold_voxels: float = DEFAULT_THRESHOLD_VOXELS
    # How far (mm) the CAD may sit from where the cell really is, after its registration to the
    # world frame: added to the threshold, so that a CAD that far off still takes its own
    # voxels. 0 for a CAD registered to within the voxel noise (the simulator's).
    registration_error_mm: float = 0.0

    def __post_init__(self) -> None:
        if self.threshold_voxels <= 0:
            raise ValueError(f"threshold_voxels must be positive, got {self.threshold_voxels}")
        if not (np.isfinite(self.registration_error_mm) and self.registration_error_mm >= 0):
            raise ValueError(
                f"registration_error_mm must be a non-negative number of mm, got "
                f"{self.registration_error_mm}"
            )

    def threshold_mm(self, voxel_mm: float) -> float:
        """The distance (mm) from the CAD beyond which a voxel of ``voxel_mm`` is an obstacle's."""
        return self.threshold_voxels * voxel_mm + self.registration_error_mm


@dataclass(frozen=True)
class DensitySettings:
    neighbours: int = DEFAULT_NEIGHBOURS
    floor: float = DEFAULT_FLOOR

    def __post_init__(self) -> None:
        if self.neighbours < 3:
            raise ValueError(f"neighbours must be at least 3 for a plane, got {self.neighbours}")
        if self.floor < 0:
            raise ValueError(f"floor must be non-negative, got {self.floor}")


@dataclass(frozen=True)
class ModelSettings:
    nodes: tuple[int, ...] = (250,)
    seed: int = 0
    # A GNG edge through voxels the camera rays crossed, at a point farther than this from
    # every measured voxel, spans empty space and is cut (modeling.graph_objects). Rays graze
    # surfaces through the voxels next to them. On the Fig. 10 session, 8 seeds at each of
    # 50…250 nodes: two objects in 40 of 40 models at 1.5, 37 at 1.25 (an obstacle split) and
    # at 1.75 (the two joined), 34 at 2.0; the PCL mug and carton whole in 40 of 40 at each.
    clearance_voxels: float = 1.5
    # The cross-check: voxels closer than this are one cluster of points, compared with the
    # GNG's objects in the report (adjusted Rand index).
    gap_voxels: float = 2.5
    # A cluster whose voxels cover less than this (mm², voxels × voxel area) is noise: five
    # 10 mm voxels, a patch of about 2 × 2 cm, is the smallest thing reported as an obstacle.
    min_obstacle_area_mm2: float = 500.0

    def __post_init__(self) -> None:
        if not self.nodes or min(self.nodes) < 2:
            raise ValueError(f"nodes must be node counts of at least 2, got {list(self.nodes)}")
        if self.gap_voxels <= 0:
            raise ValueError(f"gap_voxels must be positive, got {self.gap_voxels}")
        if self.clearance_voxels <= 0:
            raise ValueError(f"clearance_voxels must be positive, got {self.clearance_voxels}")
        if self.min_obstacle_area_mm2 < 0:
            raise ValueError(
                f"min_obstacle_area_mm2 must be non-negative, got {self.min_obstacle_area_mm2}"
            )


@dataclass(frozen=True)
class PictureSettings:
    renderer: str = "auto"

    def __post_init__(self) -> None:
        if self.renderer not in RENDERERS:
            raise ValueError(f"renderer must be one of {list(RENDERERS)}, got {self.renderer!r}")


def gng_defaults() -> dict[str, Any]:
    """The GrowingNeuralGas parameters the configuration holds, with their defaults."""
    parameters = inspect.signature(GrowingNeuralGas).parameters.values()
    return {p.name: p.default for p in parameters if p.name not in _GNG_SET_PER_RUN}


@dataclass(frozen=True)
class ReplayConfig:
    triangulation: TriangulationSettings = field(default_factory=TriangulationSettings)
    voxels: VoxelSettings = field(default_factory=VoxelSettings)
    cad: CadSettings = field(default_factory=CadSettings)
    density: DensitySettings = field(default_factory=DensitySettings)
    gng: dict[str, Any] = field(default_factory=gng_defaults)
    model: ModelSettings = field(default_factory=ModelSettings)
    pictures: PictureSettings = field(default_factory=PictureSettings)

    def as_dict(self) -> dict[str, Any]:
        """Plain YAML-ready values (lists for tuples), section by section."""
        return plain(dataclasses.asdict(self))


def default_config_text() -> str:
    """The YAML of every parameter at its default, as ``--print-config`` writes it."""
    header = (
        "# stripescan replay configuration: every stage's parameters at their defaults.\n"
        "# Keep the keys you change; a missing key keeps its default. Units: mm, px, DN, deg.\n"
    )
    return header + dump_yaml(ReplayConfig().as_dict())


def load_replay_config(path: str | Path) -> ReplayConfig:
    """Read a replay configuration file over the defaults (see the module docstring)."""
    reader = FieldReader.load(path, _field_names(ReplayConfig))
    sections: dict[str, Any] = {}
    for item in dataclasses.fields(ReplayConfig):
        if not reader.has(item.name):
            continue
        if item.name == "gng":
            sections["gng"] = _read_gng(reader)
        else:
            sections[item.name] = _read_dataclass(
                reader, item.name, _hints(ReplayConfig)[item.name]
            )
    return ReplayConfig(**sections)


def _read_dataclass(parent: FieldReader, key: str, cls: type) -> Any:
    """An instance of the dataclass ``cls`` from ``parent[key]``, defaults for absent keys."""
    reader = parent.child(key, _field_names(cls))
    hints = _hints(cls)
    values = {
        item.name: _read_value(reader, item.name, hints[item.name])
        for item in dataclasses.fields(cls)
        if reader.has(item.name)
    }
    return parent.build(key, cls, **values)


def _read_value(reader: FieldReader, key: str, hint: Any) -> Any:
    """One field's value, checked against its type hint."""
    optional = _is_optional(hint)
    if optional is not None:
        return None if reader.data[key] is None else _read_value(reader, key, optional)
    if dataclasses.is_dataclass(hint):
        return _read_dataclass(reader, key, hint)
    simple = {bool: reader.boolean, int: reader.integer, float: reader.number, str: reader.text}
    if hint in simple:
        return simple[hint](key)
    args = typing.get_args(hint)
    if args == (int, Ellipsis):
        return tuple(reader.integers(key))
    if args and all(a is float for a in args):
        return tuple(float(v) for v in reader.numbers(key, (len(args),)))
    if args and all(typing.get_origin(a) is tuple for a in args):
        rows = reader.numbers(key, (len(args), len(typing.get_args(args[0]))))
        return tuple(tuple(float(v) for v in row) for row in rows)
    raise TypeError(f"no reader for the type {hint!r} of {key}")  # a programming error


def _read_gng(parent: FieldReader) -> dict[str, Any]:
    """The gng section: each parameter of the type of its default (int, float or str)."""
    reader = parent.child("gng", tuple(gng_defaults()))
    values = gng_defaults()
    for key, default in gng_defaults().items():
        if not reader.has(key):
            continue
        if default is None or isinstance(default, int):
            values[key] = None if reader.data[key] is None else reader.integer(key)
        elif isinstance(default, float):
            values[key] = reader.number(key)
        else:
            values[key] = reader.text(key)
    try:
        # The estimator checks its parameters when it fits: a fit of no signals runs the checks.
        GrowingNeuralGas(max_nodes=2, **{**values, "n_signals": 0}).fit(_TWO_POINTS)
    except ValueError as error:
        parent.fail("gng", f"values GrowingNeuralGas accepts ({error})", values)
    return values


def _is_optional(hint: Any) -> Any:
    """X for ``X | None``, else None."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        rest = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(rest) == 1 and len(typing.get_args(hint)) == 2:
            return rest[0]
    return None


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(item.name for item in dataclasses.fields(cls))


__all__ = [
    "CadSettings",
    "DensitySettings",
    "ModelSettings",
    "PictureSettings",
    "ReplayConfig",
    "VoxelSettings",
    "default_config_text",
    "gng_defaults",
    "load_replay_config",
]
