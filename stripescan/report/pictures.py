"""The pictures of a replay report, as 1024 × 768 PNG files: the measured and CAD voxels
(the paper's Fig. 11), the obstacle voxels by cluster (Fig. 12), the GNG model's patches, edges
and nodes (Fig. 13), a stripe image with its extracted centres, and the modelling error against
the number of nodes beside the paper's Table 1.

The three 3D pictures are drawn by Open3D in a subprocess (:mod:`stripescan.report.render_worker`):
its legacy visualizer in a hidden window, which without a display renders through EGL (on
Mesa's llvmpipe on a machine with no GPU). A process of its own, because a graphics driver that
is missing or broken can abort, crash or hang the process it runs in; when the worker fails,
dies or outlasts :data:`WORKER_TIMEOUT_S` the picture is drawn by matplotlib's mplot3d here
instead. Both draw one scene — flat faces shaded here, once, so the two look alike, line
segments and dots, all in the world frame (mm) — from one fixed orthographic view. Every
function returns the renderer that made its picture, ``"open3d"`` or ``"matplotlib"``, so that
a report can say so.

Which renderer: the ``renderer`` argument, ``"auto"`` (the default), ``"open3d"`` or
``"matplotlib"``; ``"auto"`` defers to the environment variable :data:`RENDERER_ENV` (the same
three words) and, when that is unset or ``auto`` too, tries Open3D and falls back. Once Open3D
has failed — an error, a crash or a timeout — ``"auto"`` stops trying it for the rest of the
process (see :func:`open3d_unavailable_reason`), so a report of many pictures pays for the
failure once, at most :data:`WORKER_TIMEOUT_S`;
``"open3d"`` always tries and raises :class:`RenderError` on failure.

matplotlib draws through its Agg canvas directly, never pyplot, so importing this module
changes no backend. A picture is written under a temporary name in its folder and renamed into
place, so a crash never leaves half a picture under the final name. The same input gives the
same picture: the view is fixed and colours come from a fixed cycle by cluster index.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

import stripescan
from stripescan.report import render_worker as worker
from stripescan.triangulation.voxels import Lattice
from stripescan.utils.atomic_files import atomic_file

RendererName = Literal["open3d", "matplotlib"]
RendererChoice = Literal["auto", "open3d", "matplotlib"]

RENDERER_ENV = "STRIPESCAN_RENDERER"
"""Environment variable that ``renderer="auto"`` defers to: auto, open3d or matplotlib."""
WORKER_TIMEOUT_S = 10.0
"""How long (s) the Open3D worker may take over a picture before it is killed and the picture
drawn by matplotlib. A picture takes 1.5 s (most of it starting Python and Open3D), 4 s at
worst with both cores of a 2-core machine busy, so this leaves room for a cold disk cache;
one attempt only, since a worker this slow means a machine too busy for a second one to do
better, and ``"auto"`` then tries Open3D no more, so a report loses at most this much."""

PAPER_ERROR_MM = (6.8, 4.6, 3.9, 3.8, 3.7)
"""The paper's Table 1: the modelling error (mm) at :data:`PAPER_NODES` nodes."""
PAPER_NODES = (50, 100, 150, 200, 250)

_log = logging.getLogger(__name__)

_CHOICES = ("auto", "open3d", "matplotlib")
_WIDTH_PX, _HEIGHT_PX, _DPI = 1024, 768, 100
# Where the 3D view goes in the picture (px from the lower-left corner: left, bottom, width,
# height): the title above it, the legend to its right, the caption below.
_VIEW_BOX_PX = (16, 40, 784, 660)
# And where the axes of a 2D plot go (fractions of the picture), leaving room for tick labels.
_PLOT_BOX = (0.08, 0.09, 0.70, 0.81)

# matplotlib's tab10 without its grey, which marks nodes that belong to no cluster.
_CYCLE = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#bcbd22",
    "#17becf",
)
_UNCLUSTERED = "#7f7f7f"
_MEASURED = "#1f77b4"
_CAD = "#c7c7c7"
_OBSTACLE = "#d62728"
_EDGE = "#404040"
_CENTRE = "#d62728"
_REJECTED = "#17becf"
_LEGEND_CLUSTERS = 12  # clusters named in a legend; the rest are counted in one more line

# The view: matplotlib's default azimuth and elevation, seen orthographically — near enough
# isometric, and the same from both renderers.
_AZIM_DEG, _ELEV_DEG = -60.0, 30.0
_VIEW_DIR = np.array(
    [
        np.cos(np.radians(_ELEV_DEG)) * np.cos(np.radians(_AZIM_DEG)),
        np.cos(np.radians(_ELEV_DEG)) * np.sin(np.radians(_AZIM_DEG)),
        np.sin(np.radians(_ELEV_DEG)),
    ]
)
_UP = np.array([0.0, 0.0, 1.0])
# A light from above, in front and a little right of the eye, so the three faces of a voxel
# the eye sees (top, front, right) come out in three distinct brightnesses.
_LIGHT_DIR = np.array([0.3, -0.5, 1.0]) / np.linalg.norm([0.3, -0.5, 1.0])
_AMBIENT, _DIFFUSE = 0.35, 0.65
_CHECKER = 0.93  # every other voxel this much darker, so single voxels show in a solid block
_PATCH_TINT = 0.4  # patches are their cluster's colour this far towards white, so nodes show
_LINE_WIDTH_PX = 1.5
_POINT_SIZE_PX = 6.0
_MARGIN = 1.05  # the view covers the scene's projected extent and this much more

_open3d_failure: str | None = None


class RenderError(RuntimeError):
    """Open3D could not make a picture: its worker failed, died or timed out."""


def open3d_unavailable_reason() -> str | None:
    """Why Open3D failed in this process, or None when it has not (yet) failed."""
    return _open3d_failure


def cluster_colour(index: int) -> str:
    """The colour (``#rrggbb``) of cluster ``index`` in every picture; grey for -1 (none)."""
    return _UNCLUSTERED if index < 0 else _CYCLE[index % len(_CYCLE)]


def voxels_figure(
    path: str | Path,
    measured_ijk_or_centres_mm: np.ndarray,
    cad_centres_mm: np.ndarray | tuple[np.ndarray, np.ndarray],
    voxel_mm: float = 10.0,
    *,
    renderer: RendererChoice = "auto",
) -> RendererName:
    """Draw the measured voxels over the CAD's (the paper's Fig. 11) as small cubes into PNG
    ``path``; return the renderer that drew it.

    ``measured_ijk_or_centres_mm`` is (N, 3): integer voxel indices on the lattice of
    ``voxel_mm`` cubes cornered at the world origin (see :class:`triangulation.voxels.Lattice`),
    or float voxel centres (mm, world; the lattice's centres, not the points' centroids).
    ``cad_centres_mm`` is the CAD's voxel centres (M, 3) (mm, world), or its mesh as
    (vertices_mm (V, 3), triangles (T, 3) int). Where a measured voxel and a CAD voxel
    coincide the measured one is drawn.
    """
    lattice = Lattice(voxel_mm)
    measured_in = np.asarray(measured_ijk_or_centres_mm)
    if np.issubdtype(measured_in.dtype, np.integer):
        measured = lattice.centres(measured_in.reshape(-1, 3))
    else:
        measured = _points(measured_in, "measured_ijk_or_centres_mm")
    scene = _Scene(f"Measured voxels over the CAD ({lattice.voxel_mm:g} mm voxels)")
    if isinstance(cad_centres_mm, tuple):
        vertices = _points(cad_centres_mm[0], "CAD mesh vertices")
        faces = _indices(cad_centres_mm[1], 3, len(vertices), "CAD mesh triangles")
        scene.add_triangles(vertices[faces], np.broadcast_to(to_rgb(_CAD), (len(faces), 3)))
        cad_label = f"CAD mesh: {_counted(len(faces), 'triangle')}"
        centres, rgb = measured, np.broadcast_to(to_rgb(_MEASURED), measured.shape)
    else:
        cad = _points(cad_centres_mm, "cad_centres_mm")
        cad_label = f"CAD: {_counted(len(cad), 'voxel')}"
        # Measured first, so that where both hold a voxel the measured one is kept.
        centres = np.concatenate([measured, cad])
        rgb = np.concatenate(
            [
                np.broadcast_to(to_rgb(_MEASURED), measured.shape),
                np.broadcast_to(to_rgb(_CAD), cad.shape),
            ]
        )
    scene.add_voxels(centres, rgb, lattice.voxel_mm)
    scene.legend = [(_MEASURED, f"measured: {_counted(len(measured), 'voxel')}"), (_CAD, cad_label)]
    if len(measured) == 0:
        scene.note = "no measured voxels"
    return _draw(path, scene, renderer)


def obstacles_figure(
    path: str | Path,
    obstacle_centres_mm: np.ndarray,
    cluster: np.ndarray | None = None,
    *,
    voxel_mm: float = 10.0,
    renderer: RendererChoice = "auto",
) -> RendererName:
    """Draw the obstacle voxels (the paper's Fig. 12) as cubes of ``voxel_mm`` (mm) into PNG
    ``path``, coloured by ``cluster`` (N,) int (-1 for none) if given; return the renderer.

    ``obstacle_centres_mm`` (N, 3) are the centres of voxels of one lattice (mm, world). No
    obstacles make a picture that says so.
    """
    centres = _points(obstacle_centres_mm, "obstacle_centres_mm")
    if cluster is None:
        rgb = np.broadcast_to(to_rgb(_OBSTACLE), centres.shape)
        legend = [(_OBSTACLE, f"obstacles: {_counted(len(centres), 'voxel')}")]
        title = f"Obstacle voxels: {len(centres)}"
    else:
        labels = _labels(cluster, len(centres), "cluster")
        rgb = _cluster_rgb(labels)
        legend = _cluster_legend(labels, "voxel")
        title = f"Obstacle voxels: {len(centres)} in {len(np.unique(labels[labels >= 0]))} clusters"
    scene = _Scene(title, legend=legend)
    scene.add_voxels(centres, rgb, Lattice(voxel_mm).voxel_mm)
    if len(centres) == 0:
        scene.note = "no obstacle voxels"
    return _draw(path, scene, renderer)


def model_figure(
    path: str | Path,
    nodes_mm: np.ndarray,
    edges: np.ndarray,
    triangles: np.ndarray,
    cluster: np.ndarray,
    *,
    renderer: RendererChoice = "auto",
) -> RendererName:
    """Draw a GNG model (the paper's Fig. 13) into PNG ``path``: its patches shaded in their
    cluster's colour, its edges as lines and its nodes as dots; return the renderer.

    ``nodes_mm`` (K, 3) node positions (mm, world), ``edges`` (E, 2) and ``triangles`` (T, 3)
    node indices, ``cluster`` (K,) int the cluster of each node, -1 for none (as
    :class:`modeling.patches.GraphModel` gives them). A patch takes its first node's cluster.
    """
    nodes = _points(nodes_mm, "nodes_mm")
    pairs = _indices(edges, 2, len(nodes), "edges")
    faces = _indices(triangles, 3, len(nodes), "triangles")
    labels = _labels(cluster, len(nodes), "cluster")
    n_clusters = len(np.unique(labels[labels >= 0]))
    scene = _Scene(
        f"GNG model: {len(nodes)} nodes, {len(pairs)} edges, {len(faces)} patches, "
        f"{n_clusters} clusters",
        legend=[*_cluster_legend(labels, "node"), (_EDGE, _counted(len(pairs), "edge"))],
    )
    tinted = _cluster_rgb(labels[faces[:, 0]]) * (1.0 - _PATCH_TINT) + _PATCH_TINT
    scene.add_triangles(nodes[faces], tinted)
    scene.segments_mm = nodes[pairs]
    scene.segment_rgb = np.broadcast_to(to_rgb(_EDGE), (len(pairs), 3))
    scene.points_mm = nodes
    scene.point_rgb = _cluster_rgb(labels)
    if len(nodes) == 0:
        scene.note = "empty model: no nodes"
    elif len(faces) == 0:
        scene.note = "no patches: no three nodes are joined pairwise"
    return _draw(path, scene, renderer)


def stripe_figure(
    path: str | Path,
    image_uint8: np.ndarray,
    centres_px: np.ndarray,
    rejected_px: np.ndarray | None = None,
) -> RendererName:
    """Draw a grayscale stripe image (H, W) uint8 with its extracted stripe centres (N, 2)
    (u, v) px as dots, and optionally rejected candidates (M, 2) (u, v) px as crosses, into PNG
    ``path``; return ``"matplotlib"``, which draws it.

    Pixel coordinates follow OpenCV: pixel (u, v) has its centre at (u, v), u right, v down.
    """
    image = np.asarray(image_uint8)
    if image.dtype != np.uint8 or image.ndim != 2 or image.size == 0:
        raise ValueError(
            f"image_uint8 must be a non-empty (H, W) uint8 array, got {image.dtype} {image.shape}"
        )
    centres = _pixels(centres_px, "centres_px")
    rejected = _pixels(np.zeros((0, 2)) if rejected_px is None else rejected_px, "rejected_px")
    height, width = image.shape
    title = f"Stripe image, {width} × {height} px: {len(centres)} centres"
    if rejected_px is not None:
        title += f", {len(rejected)} rejected"
    fig = _new_figure(title if len(centres) else f"{title} (no stripe found)")
    ax = fig.add_axes(_PLOT_BOX)
    ax.imshow(image, cmap="gray", vmin=0, vmax=255, extent=(-0.5, width - 0.5, height - 0.5, -0.5))
    dot = (2.0 * 72.0 / _DPI) ** 2  # a 2 px dot, in points²
    ax.scatter(*centres.T, s=dot * 2, c=_CENTRE, edgecolors="none", label="centres")
    if rejected_px is not None:
        ax.scatter(*rejected.T, s=dot * 8, c=_REJECTED, marker="x", linewidths=1, label="rejected")
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    fig.legend(loc="center right", frameon=False, markerscale=3)
    _save(fig, path)
    return "matplotlib"


def error_figure(
    path: str | Path,
    node_counts: Sequence[int] | np.ndarray,
    errors_mm: Mapping[str, tuple[Sequence[float], Sequence[float]]],
    paper_mm: Sequence[float] = PAPER_ERROR_MM,
    paper_nodes: Sequence[int] = PAPER_NODES,
) -> RendererName:
    """Plot the modelling error (mm) against the number of GNG nodes into PNG ``path``: each of
    ``errors_mm`` (a name → (means, standard deviations), mm, one per ``node_counts`` entry) as
    dots with ±1 sd error bars, beside the paper's Table 1 (``paper_mm`` at ``paper_nodes``);
    return ``"matplotlib"``, which draws it.
    """
    nodes = np.asarray(node_counts, dtype=np.float64).reshape(-1)
    paper_x = np.asarray(paper_nodes, dtype=np.float64).reshape(-1)
    paper_y = np.asarray(paper_mm, dtype=np.float64).reshape(-1)
    if paper_x.shape != paper_y.shape:
        raise ValueError(f"{len(paper_x)} paper_nodes but {len(paper_y)} paper_mm")
    series = []
    for name, (means, stds) in errors_mm.items():
        m = np.asarray(means, dtype=np.float64).reshape(-1)
        s = np.asarray(stds, dtype=np.float64).reshape(-1)
        if m.shape != nodes.shape or s.shape != nodes.shape:
            raise ValueError(
                f"errors_mm[{name!r}] needs {len(nodes)} means and standard deviations, "
                f"got {len(m)} and {len(s)}"
            )
        series.append((name, m, s))
    title = "Modelling error against the number of nodes"
    fig = _new_figure(title if series else f"{title} (no measured errors)")
    ax = fig.add_axes(_PLOT_BOX)
    if len(paper_x):
        ax.plot(paper_x, paper_y, "s--", color="black", label="paper, Table 1")
    # Side by side, not on top of each other: each series shifted by a fraction of the range.
    every = np.concatenate([nodes, paper_x])
    spread = 0.012 * (np.ptp(every) if every.size and np.ptp(every) > 0 else 1.0)
    for i, (name, m, s) in enumerate(series):
        shift = (i - (len(series) - 1) / 2) * spread
        ax.errorbar(
            nodes + shift, m, yerr=s, fmt="o-", capsize=4, color=cluster_colour(i), label=name
        )
    if every.size:
        ax.set_xticks(np.unique(every))
    ax.set_ylim(bottom=0.0)
    ax.grid(True, color="#e0e0e0")
    ax.set_xlabel("GNG nodes")
    ax.set_ylabel("modelling error (mm)")
    fig.legend(loc="center right", frameon=False)
    _save(fig, path)
    return "matplotlib"


@dataclass(eq=False)
class _Scene:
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
            sign = float(np.sign(_VIEW_DIR[axis]))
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
            shaded = _shaded(rgb[open_face], normals) * shade
            self.quad_rgb = np.concatenate([self.quad_rgb, shaded])

    def add_triangles(self, triangles_mm: np.ndarray, rgb: np.ndarray) -> None:
        """Add triangles (T, 3, 3) of colours (T, 3), shaded by their orientation."""
        normals = np.cross(
            triangles_mm[:, 1] - triangles_mm[:, 0], triangles_mm[:, 2] - triangles_mm[:, 0]
        )
        self.triangles_mm = np.concatenate([self.triangles_mm, triangles_mm])
        self.triangle_rgb = np.concatenate([self.triangle_rgb, _shaded(rgb, normals)])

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

    def worker_arrays(self, size_px: tuple[int, int]) -> dict[str, np.ndarray]:
        """The scene file for :mod:`stripescan.report.render_worker`, to fill ``size_px`` (w, h)."""
        low, high = self.bounds_mm()
        centre = (low + high) / 2
        forward = -_VIEW_DIR
        right = np.cross(forward, _UP)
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
            worker.VIEW_DIR: _VIEW_DIR,
            worker.UP: up,
            worker.HALF_SIZE_MM: np.array([half_w, half_h]),
            worker.DEPTH_MM: np.array(np.linalg.norm(high - low) / 2 * _MARGIN),
            worker.SIZE_PX: np.array(size_px),
            worker.LINE_WIDTH_PX: np.array(_LINE_WIDTH_PX),
            worker.POINT_SIZE_PX: np.array(_POINT_SIZE_PX),
        }


def _draw(path: str | Path, scene: _Scene, renderer: str) -> RendererName:
    """Draw ``scene`` into PNG ``path`` with the renderer chosen; return the one that drew it."""
    global _open3d_failure
    choice = _choice(renderer)
    image = None
    empty = len(scene.vertices_mm()) == 0
    if not empty and (choice == "open3d" or (choice == "auto" and _open3d_failure is None)):
        try:
            image = _render_open3d(scene)
        except RenderError as err:
            _open3d_failure = str(err)
            if choice == "open3d":
                raise
            # "auto" tries Open3D no more after this, so this is said once per process.
            _log.warning("Open3D cannot render here (%s); drawing with matplotlib", err)
    used: RendererName = "matplotlib" if image is None else "open3d"
    fig = _new_figure(scene.title)
    left, bottom, width, height = _VIEW_BOX_PX
    box = (left / _WIDTH_PX, bottom / _HEIGHT_PX, width / _WIDTH_PX, height / _HEIGHT_PX)
    if empty:
        fig.text(box[0] + box[2] / 2, box[1] + box[3] / 2, scene.note, ha="center", fontsize=20)
    else:
        if image is None:
            _draw_mplot3d(fig, box, scene)
        else:
            fig.figimage(image, xo=left, yo=bottom, origin="upper")
        low, high = scene.bounds_mm()
        extent = ", ".join(
            f"{axis} {lo:.0f}…{hi:.0f}" for axis, lo, hi in zip("xyz", low, high, strict=True)
        )
        fig.text(
            0.5,
            0.015,
            f"world frame, mm: {extent}; orthographic view from azimuth {_AZIM_DEG:g}°, "
            f"elevation {_ELEV_DEG:g}°; drawn by {used}",
            ha="center",
            fontsize=9,
            color="#505050",
        )
        if scene.note:
            fig.text(0.5, 0.905, scene.note, ha="center", fontsize=11, color="#a00000")
    handles = [Patch(facecolor=colour, label=label) for colour, label in scene.legend]
    if handles:
        fig.legend(handles=handles, loc="center right", frameon=False)
    _save(fig, path)
    return used


def _choice(renderer: str) -> str:
    """The renderer to use: ``renderer``, or for ``"auto"`` the environment's choice."""
    if renderer not in _CHOICES:
        raise ValueError(f"renderer must be one of {_CHOICES}, got {renderer!r}")
    if renderer != "auto":
        return renderer
    chosen = os.environ.get(RENDERER_ENV, "").strip().lower() or "auto"
    if chosen not in _CHOICES:
        raise ValueError(f"{RENDERER_ENV} must be one of {_CHOICES}, got {chosen!r}")
    return chosen


def _render_open3d(scene: _Scene) -> np.ndarray:
    """The (H, W, 3) uint8 Open3D picture of ``scene`` for the view box, made in a worker
    process; raises :class:`RenderError` when the worker fails, dies or times out."""
    size = (_VIEW_BOX_PX[2], _VIEW_BOX_PX[3])
    with tempfile.TemporaryDirectory(prefix="stripescan-render-") as folder:
        scene_file = Path(folder) / "scene.npz"
        image_file = Path(folder) / "image.npy"
        np.savez(scene_file, **scene.worker_arrays(size))
        done = _run_worker(
            [
                sys.executable,
                "-m",
                "stripescan.report.render_worker",
                str(scene_file),
                str(image_file),
            ],
            folder,
        )
        said = next((line for line in reversed(done.stderr.splitlines()) if line.strip()), "")
        if done.returncode < 0:
            try:
                how = f"killed by {signal.Signals(-done.returncode).name}"
            except ValueError:
                how = f"killed by signal {-done.returncode}"
            raise RenderError(f"render worker {how}: {said}".rstrip(": "))
        if done.returncode > 0:
            raise RenderError(f"render worker exited with status {done.returncode}: {said}")
        try:
            image = np.load(image_file, allow_pickle=False)
        except (OSError, ValueError) as err:
            raise RenderError(f"render worker wrote no readable image: {err}") from err
    if image.dtype != np.uint8 or image.shape != (size[1], size[0], 3):
        raise RenderError(f"render worker wrote a {image.dtype} {image.shape} image")
    return image


def _run_worker(command: list[str], folder: str) -> subprocess.CompletedProcess[str]:
    """Run the worker ``command`` in ``folder`` to its end; raises :class:`RenderError` when it
    takes longer than :data:`WORKER_TIMEOUT_S` (it is killed then)."""
    # The worker imports this very copy of the package, so that both agree on the scene file,
    # and runs in the scratch folder, so that the core file of a crash goes with it.
    env = dict(os.environ)
    package_root = str(Path(stripescan.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [package_root, env.get("PYTHONPATH")]))
    try:
        return subprocess.run(
            command,
            cwd=folder,
            env=env,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            errors="replace",
            timeout=WORKER_TIMEOUT_S,
            check=False,
        )
    except subprocess.TimeoutExpired as err:
        raise RenderError(f"render worker timed out after {WORKER_TIMEOUT_S:g} s") from err


def _draw_mplot3d(fig: Figure, box: tuple[float, float, float, float], scene: _Scene) -> None:
    """Draw ``scene`` with mplot3d into the figure's ``box`` (fractions: left, bottom, w, h)."""
    left, bottom, width, height = box
    # A little narrower than the box, so that the z axis's label clears the legend.
    ax = fig.add_axes((left, bottom, 0.94 * width, height), projection="3d", computed_zorder=False)
    ax.set_proj_type("ortho")
    ax.view_init(elev=_ELEV_DEG, azim=_AZIM_DEG)
    # One collection for all faces, which mplot3d depth-sorts among themselves; lines and dots
    # go on top, as the edges and nodes of a model are meant to be seen.
    polygons = [*scene.quads_mm, *scene.triangles_mm]
    if polygons:
        colours = np.concatenate([scene.quad_rgb, scene.triangle_rgb])
        # Edges in the face colour close the hairline gaps antialiasing leaves between faces.
        faces = Poly3DCollection(polygons, facecolors=colours, edgecolors=colours, linewidths=0.3)
        faces.set_zorder(1)
        ax.add_collection3d(faces)
    points_per_px = 72.0 / _DPI
    if len(scene.segments_mm):
        lines = Line3DCollection(
            scene.segments_mm, colors=scene.segment_rgb, linewidths=_LINE_WIDTH_PX * points_per_px
        )
        lines.set_zorder(2)
        ax.add_collection3d(lines)
    if len(scene.points_mm):
        ax.scatter(
            *scene.points_mm.T,
            c=scene.point_rgb,
            s=(_POINT_SIZE_PX * points_per_px) ** 2,
            depthshade=False,
            edgecolors="none",
            zorder=3,
        )
    low, high = scene.bounds_mm()
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_zlim(low[2], high[2])
    ax.set_box_aspect(tuple(high - low))
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")


def _new_figure(title: str) -> Figure:
    """A blank 1024 × 768 px figure on an Agg canvas, titled."""
    fig = Figure(figsize=(_WIDTH_PX / _DPI, _HEIGHT_PX / _DPI), dpi=_DPI, facecolor="white")
    FigureCanvasAgg(fig)
    fig.suptitle(title, fontsize=14, y=0.975)
    return fig


def _save(fig: Figure, path: str | Path) -> None:
    """Write ``fig`` as PNG ``path``, whole or not at all."""
    with atomic_file(path) as file:
        fig.savefig(file, format="png", dpi=_DPI)


def _shaded(rgb: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Colours (N, 3) lit by the fixed light as faces of ``normals`` (N, 3, any length).

    Either side of a face catches the light, since a GNG patch has no outside; a degenerate
    face (zero normal) gets the ambient light alone.
    """
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    unit = np.divide(normals, length, out=np.zeros(normals.shape), where=length > 0)
    lambert = np.abs(unit @ _LIGHT_DIR)
    return np.asarray(rgb, dtype=np.float64) * (_AMBIENT + _DIFFUSE * lambert)[:, None]


def _cluster_rgb(labels: np.ndarray) -> np.ndarray:
    """The (N, 3) colours of cluster ``labels`` (N,)."""
    table = np.array([to_rgb(c) for c in _CYCLE])
    rgb = table[np.maximum(labels, 0) % len(_CYCLE)]
    rgb[labels < 0] = to_rgb(_UNCLUSTERED)
    return rgb


def _cluster_legend(labels: np.ndarray, thing: str) -> list[tuple[str, str]]:
    """Legend lines ``cluster i: n things`` for the first clusters, then one for the rest."""
    ids, counts = np.unique(labels, return_counts=True)
    named = [(int(i), int(n)) for i, n in zip(ids, counts, strict=True) if i >= 0]
    legend = [(cluster_colour(i), f"cluster {i}: {_counted(n, thing)}") for i, n in named]
    if len(legend) > _LEGEND_CLUSTERS:
        rest = len(legend) - _LEGEND_CLUSTERS + 1
        legend = [*legend[: _LEGEND_CLUSTERS - 1], ("#ffffff", f"… and {rest} more clusters")]
    unclustered = int(np.count_nonzero(labels < 0))
    if unclustered:
        legend.append((_UNCLUSTERED, f"no cluster: {_counted(unclustered, thing)}"))
    return legend


def _counted(n: int, thing: str) -> str:
    """``n`` and ``thing``, plural unless n is 1: "1 node", "3 nodes"."""
    return f"{n} {thing}" if n == 1 else f"{n} {thing}s"


def _points(values: np.ndarray, name: str) -> np.ndarray:
    """``values`` as finite (N, 3) float64 mm; any empty array is no points."""
    array = np.asarray(values, dtype=np.float64)
    if array.size == 0:
        return np.zeros((0, 3))
    if array.ndim != 2 or array.shape[1] != 3 or not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite (N, 3) mm, got shape {array.shape}")
    return array


def _pixels(values: np.ndarray, name: str) -> np.ndarray:
    """``values`` as finite (N, 2) float64 (u, v) px; any empty array is no pixels."""
    array = np.asarray(values, dtype=np.float64)
    if array.size == 0:
        return np.zeros((0, 2))
    if array.ndim != 2 or array.shape[1] != 2 or not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite (N, 2) (u, v) px, got shape {array.shape}")
    return array


def _indices(values: np.ndarray, width: int, n_nodes: int, name: str) -> np.ndarray:
    """``values`` as (N, ``width``) int64 indices of ``n_nodes`` nodes; empty is none."""
    array = np.asarray(values)
    if array.size == 0:
        return np.zeros((0, width), dtype=np.int64)
    if not np.issubdtype(array.dtype, np.integer) or array.ndim != 2 or array.shape[1] != width:
        raise ValueError(f"{name} must be (N, {width}) integer node indices, got {array.shape}")
    if array.min() < 0 or array.max() >= n_nodes:
        raise ValueError(f"{name} must index the {n_nodes} nodes")
    return array.astype(np.int64)


def _labels(values: np.ndarray, n: int, name: str) -> np.ndarray:
    """``values`` as (n,) int64 cluster labels, -1 for none."""
    array = np.asarray(values)
    if array.size == 0 and n == 0:
        return np.zeros(0, dtype=np.int64)
    if not np.issubdtype(array.dtype, np.integer) or array.shape != (n,) or array.min() < -1:
        raise ValueError(f"{name} must be ({n},) integers ≥ -1, got {array.dtype} {array.shape}")
    return array.astype(np.int64)
