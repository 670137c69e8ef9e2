"""What a 3D picture of a report shows, once, for both renderers: flat-shaded quads and
triangles, line segments and dots in the world frame (mm), from one fixed orthographic view,
and the plain arrays the Open3D worker draws it from."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from stripescan.report import render_worker as worker

# The view: matplotlib's default azimuth and elevation, seen orthographically — near enough
# isometric, and the same from both renderers.
AZIM_DEG, ELEV_DEG = -60.0, 30.0
VIEW_DIR = np.array(
    [
        np.cos(np.radians(ELEV_DEG)) * np.cos(np.radians(AZIM_DEG)),
        np.cos(np.radians(ELEV_DEG)) * np.sin(np.radians(AZIM_DEG)),
        np.sin(np.radians(ELEV_DEG)),
    ]
)
"""Unit vector from the scene towards the eye (world)."""
UP = np.array([0.0, 0.0, 1.0])
LINE_WIDTH_PX = 1.5
POINT_SIZE_PX = 6.0
# A light from above, in front and a little right of the eye, so the three faces of a voxel
# the eye sees (top, front, right) come out in three distinct brightnesses.
_LIGHT_DIR = np.array([0.3, -0.5, 1.0]) / np.linalg.norm([0.3, -0.5, 1.0])
_AMBIENT, _DIFFUSE = 0.35, 0.65
_CHECKER = 0.93  # every other voxel this much darker, so single voxels show in a solid block
_MARGIN = 1.05  # the view covers the scene's projected extent and this much more


@dataclass(eq=False)
class ViewScene:
    """What a 3D picture shows: flat-shaded quads and triangles, segments and dots (mm,
    world, colours 0…1 RGB), with its title, legend ((colour, label) pairs) and a note."""

    title: str
    legend: list[tuple[str, str]] = field(default_factory=list)
    note: str = ""
    quads_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 3)))
    quad_rgb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    triangles_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    triangle_rgb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    segments_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    segment_rgb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    points_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    point_rgb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def add_voxels(self, centres_mm: np.ndarray, rgb: np.ndarray, voxel_mm: float) -> None:
        """Add cubes of ``voxel_mm`` round ``centres_mm`` (N, 3) of colours ``rgb`` (N, 3):
        only the faces the eye can see, those turned towards it with no voxel in front, and of
        coincident voxels the first; every other voxel a shade darker."""
        if len(centres_mm) == 0:
            return
        ijk = np.rint((centres_mm - centres_mm.min(axis=0)) / voxel_mm).astype(np.int64)
        ijk, first = np.unique(ijk, axis=0, return_index=True)
        centres, rgb = centres_mm[first], np.asarray(rgb)[first]
        # Keys of the occupied voxels and their neighbours, one int64 each; ijk is sorted, so
        # its keys are too and neighbours are found by binary search.
        side = ijk.max(axis=0) + 3

        def key(cells: np.ndarray) -> np.ndarray:
            shifted = cells + 1
            return (shifted[:, 0] * side[1] + shifted[:, 1]) * side[2] + shifted[:, 2]

        occupied = key(ijk)
        for axis in range(3):
            sign = float(np.sign(VIEW_DIR[axis]))
            if sign == 0.0:
                continue
            step = np.zeros(3, dtype=np.int64)
            step[axis] = int(sign)
            neighbour = key(ijk + step)
            found = np.minimum(np.searchsorted(occupied, neighbour), len(occupied) - 1)
            open_face = occupied[found] != neighbour
            corners = np.zeros((4, 3))
            corners[:, axis] = sign
            corners[:, (axis + 1) % 3] = (-1.0, 1.0, 1.0, -1.0)
            corners[:, (axis + 2) % 3] = (-1.0, -1.0, 1.0, 1.0)
            quads = centres[open_face, None, :] + 0.5 * voxel_mm * corners
            normals = np.broadcast_to(step.astype(np.float64), (len(quads), 3))
            self.quads_mm = np.concatenate([self.quads_mm, quads])
            shade = np.where(ijk[open_face].sum(axis=1) % 2 == 1, _CHECKER, 1.0)[:, None]
            lit = shaded(rgb[open_face], normals) * shade
            self.quad_rgb = np.concatenate([self.quad_rgb, lit])

    def add_triangles(self, triangles_mm: np.ndarray, rgb: np.ndarray) -> None:
        """Add triangles (T, 3, 3) of colours (T, 3), shaded by their orientation."""
        normals = np.cross(
            triangles_mm[:, 1] - triangles_mm[:, 0], triangles_mm[:, 2] - triangles_mm[:, 0]
        )
        self.triangles_mm = np.concatenate([self.triangles_mm, triangles_mm])
        self.triangle_rgb = np.concatenate([self.triangle_rgb, shaded(rgb, normals)])

    def vertices_mm(self) -> np.ndarray:
        """Every point of the geometry, (V, 3) mm."""
        return np.concatenate(
            [
                self.quads_mm.reshape(-1, 3),
                self.triangles_mm.reshape(-1, 3),
                self.segments_mm.reshape(-1, 3),
                self.points_mm.reshape(-1, 3),
            ]
        )

    def bounds_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """The lowest and highest corner of the geometry (mm), at least 1 mm apart per axis
        so that a flat or single-point scene still has a box to view."""
        vertices = self.vertices_mm()
        low, high = vertices.min(axis=0), vertices.max(axis=0)
        pad = np.maximum(0.0, 1.0 - (high - low)) / 2
        return low - pad, high + pad

    def write(self, path: str | Path) -> None:
        """Write the scene as an ``np.savez`` file of plain arrays (no pickles)."""
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        legend = np.array(self.legend, dtype=str).reshape(-1, 2)
        text = {"title": np.array(self.title), "note": np.array(self.note), "legend": legend}
        np.savez(path, **text, **arrays)

    @classmethod
    def read(cls, path: str | Path) -> ViewScene:
        """The scene :meth:`write` wrote to ``path``."""
        with np.load(path, allow_pickle=False) as data:
            legend = [(str(colour), str(label)) for colour, label in data["legend"]]
            arrays = {name: data[name] for name in _ARRAYS}
            return cls(str(data["title"]), legend, str(data["note"]), **arrays)

    def worker_arrays(self, size_px: tuple[int, int]) -> dict[str, np.ndarray]:
        """The arrays :func:`stripescan.report.render_worker.render` draws the scene from, to
        fill ``size_px`` (w, h)."""
        low, high = self.bounds_mm()
        centre = (low + high) / 2
        forward = -VIEW_DIR
        right = np.cross(forward, UP)
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        # An axis-aligned box is symmetric about its centre, and so is its projection.
        corners = np.array(np.meshgrid(*zip(low, high, strict=True))).reshape(3, -1).T - centre
        half_w = np.abs(corners @ right).max() * _MARGIN
        half_h = np.abs(corners @ up).max() * _MARGIN
        aspect = size_px[0] / size_px[1]
        half_w, half_h = max(half_w, half_h * aspect), max(half_h, half_w / aspect)
        return {
            worker.QUADS_MM: self.quads_mm,
            worker.QUAD_RGB: self.quad_rgb,
            worker.TRIANGLES_MM: self.triangles_mm,
            worker.TRIANGLE_RGB: self.triangle_rgb,
            worker.SEGMENTS_MM: self.segments_mm,
            worker.SEGMENT_RGB: self.segment_rgb,
            worker.POINTS_MM: self.points_mm,
            worker.POINT_RGB: self.point_rgb,
            worker.CENTRE_MM: centre,
            worker.VIEW_DIR: VIEW_DIR,
            worker.UP: up,
            worker.HALF_SIZE_MM: np.array([half_w, half_h]),
            worker.DEPTH_MM: np.array(np.linalg.norm(high - low) / 2 * _MARGIN),
            worker.SIZE_PX: np.array(size_px),
            worker.LINE_WIDTH_PX: np.array(LINE_WIDTH_PX),
            worker.POINT_SIZE_PX: np.array(POINT_SIZE_PX),
        }


_ARRAYS = tuple(f.name for f in fields(ViewScene) if f.name not in ("title", "legend", "note"))


def shaded(rgb: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Colours (N, 3) lit by the fixed light as faces of ``normals`` (N, 3, any length).

    Either side of a face catches the light, since a GNG patch has no outside; a degenerate
    face (zero normal) gets the ambient light alone.
    """
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    unit = np.divide(normals, length, out=np.zeros(normals.shape), where=length > 0)
    lambert = np.abs(unit @ _LIGHT_DIR)
    return np.asarray(rgb, dtype=np.float64) * (_AMBIENT + _DIFFUSE * lambert)[:, None]
