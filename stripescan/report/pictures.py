"""The pictures of a replay report, as 1024 × 768 PNG files: the measured and CAD voxels
(the paper's Fig. 11), the obstacle voxels by cluster (Fig. 12), the GNG model's patches, edges
and nodes (Fig. 13), a stripe image with its extracted centres, and the modelling error against
the number of nodes beside the paper's Table 1.

Each 3D picture is a :class:`~stripescan.report.view_scene.ViewScene` (made by the ``*_scene``
functions) drawn by :func:`~stripescan.report.renderers.draw_scene` (Open3D, or matplotlib
where Open3D cannot render; the ``renderer`` argument chooses, see
:mod:`stripescan.report.renderers`); the 2D ones are drawn by matplotlib. Every ``*_figure``
function returns the renderer that made its picture. The same
input gives the same picture: the view is fixed and colours come from a fixed cycle by cluster
index.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from stripescan.report.renderers import (
    DPI,
    RendererChoice,
    RendererName,
    draw_scene,
    new_figure,
    save_figure,
)
from stripescan.report.view_scene import ViewScene
from stripescan.triangulation.voxels import Lattice

PAPER_ERROR_MM = (6.8, 4.6, 3.9, 3.8, 3.7)
"""The paper's Table 1: the modelling error (mm) at :data:`PAPER_NODES` nodes."""
PAPER_NODES = (50, 100, 150, 200, 250)

# Where the axes of a 2D plot go (fractions of the picture), leaving room for tick labels.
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
_LEGEND_CLUSTERS = 12  # clusters named in a legend; the rest are counted in one more line
_PATCH_TINT = 0.4  # patches are their cluster's colour this far towards white, so nodes show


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
    """Draw :func:`voxels_scene` into PNG ``path``; return the renderer that drew it."""
    scene = voxels_scene(measured_ijk_or_centres_mm, cad_centres_mm, voxel_mm)
    return draw_scene(path, scene, renderer)


def voxels_scene(
    measured_ijk_or_centres_mm: np.ndarray,
    cad_centres_mm: np.ndarray | tuple[np.ndarray, np.ndarray],
    voxel_mm: float = 10.0,
) -> ViewScene:
    """The measured voxels over the CAD's (the paper's Fig. 11) as small cubes.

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
    scene = ViewScene(f"Measured voxels over the CAD ({lattice.voxel_mm:g} mm voxels)")
    if isinstance(cad_centres_mm, tuple):
        vertices = _points(cad_centres_mm[0], "CAD mesh vertices")
        faces = _indices(cad_centres_mm[1], 3, len(vertices), "CAD mesh triangles")
        scene.add_triangles(vertices[faces], np.broadcast_to(_rgb(_CAD), (len(faces), 3)))
        cad_label = f"CAD mesh: {_counted(len(faces), 'triangle')}"
        centres, rgb = measured, np.broadcast_to(_rgb(_MEASURED), measured.shape)
    else:
        cad = _points(cad_centres_mm, "cad_centres_mm")
        cad_label = f"CAD: {_counted(len(cad), 'voxel')}"
        # Measured first, so that where both hold a voxel the measured one is kept.
        centres = np.concatenate([measured, cad])
        rgb = np.concatenate(
            [
                np.broadcast_to(_rgb(_MEASURED), measured.shape),
                np.broadcast_to(_rgb(_CAD), cad.shape),
            ]
        )
    scene.add_voxels(centres, rgb, lattice.voxel_mm)
    scene.legend = [(_MEASURED, f"measured: {_counted(len(measured), 'voxel')}"), (_CAD, cad_label)]
    if len(measured) == 0:
        scene.note = "no measured voxels"
    return scene


def obstacles_figure(
    path: str | Path,
    obstacle_centres_mm: np.ndarray,
    cluster: np.ndarray | None = None,
    *,
    voxel_mm: float = 10.0,
    renderer: RendererChoice = "auto",
) -> RendererName:
    """Draw :func:`obstacles_scene` into PNG ``path``; return the renderer that drew it."""
    scene = obstacles_scene(obstacle_centres_mm, cluster, voxel_mm=voxel_mm)
    return draw_scene(path, scene, renderer)


def obstacles_scene(
    obstacle_centres_mm: np.ndarray,
    cluster: np.ndarray | None = None,
    *,
    voxel_mm: float = 10.0,
) -> ViewScene:
    """The obstacle voxels (the paper's Fig. 12) as cubes of ``voxel_mm`` (mm), coloured by
    ``cluster`` (N,) int (-1 for none) if given.

    ``obstacle_centres_mm`` (N, 3) are the centres of voxels of one lattice (mm, world). No
    obstacles make a picture that says so.
    """
    centres = _points(obstacle_centres_mm, "obstacle_centres_mm")
    if cluster is None:
        rgb = np.broadcast_to(_rgb(_OBSTACLE), centres.shape)
        legend = [(_OBSTACLE, f"obstacles: {_counted(len(centres), 'voxel')}")]
        title = f"Obstacle voxels: {len(centres)}"
    else:
        labels = _labels(cluster, len(centres), "cluster")
        rgb = _cluster_rgb(labels)
        legend = _cluster_legend(labels, "voxel")
        title = f"Obstacle voxels: {len(centres)} in {len(np.unique(labels[labels >= 0]))} clusters"
    scene = ViewScene(title, legend=legend)
    scene.add_voxels(centres, rgb, Lattice(voxel_mm).voxel_mm)
    if len(centres) == 0:
        scene.note = "no obstacle voxels"
    return scene


def model_figure(
    path: str | Path,
    nodes_mm: np.ndarray,
    edges: np.ndarray,
    triangles: np.ndarray,
    cluster: np.ndarray,
    *,
    renderer: RendererChoice = "auto",
) -> RendererName:
    """Draw :func:`model_scene` into PNG ``path``; return the renderer that drew it."""
    return draw_scene(path, model_scene(nodes_mm, edges, triangles, cluster), renderer)


def model_scene(
    nodes_mm: np.ndarray, edges: np.ndarray, triangles: np.ndarray, cluster: np.ndarray
) -> ViewScene:
    """A GNG model (the paper's Fig. 13): its patches shaded in their cluster's colour, its
    edges as lines and its nodes as dots.

    ``nodes_mm`` (K, 3) node positions (mm, world), ``edges`` (E, 2) and ``triangles`` (T, 3)
    node indices, ``cluster`` (K,) int the cluster of each node, -1 for none (as
    :class:`modeling.patches.GraphModel` gives them). A patch takes its first node's cluster.
    """
    nodes = _points(nodes_mm, "nodes_mm")
    pairs = _indices(edges, 2, len(nodes), "edges")
    faces = _indices(triangles, 3, len(nodes), "triangles")
    labels = _labels(cluster, len(nodes), "cluster")
    n_clusters = len(np.unique(labels[labels >= 0]))
    scene = ViewScene(
        f"GNG model: {len(nodes)} nodes, {len(pairs)} edges, {len(faces)} patches, "
        f"{n_clusters} clusters",
        legend=[*_cluster_legend(labels, "node"), (_EDGE, _counted(len(pairs), "edge"))],
    )
    tinted = _cluster_rgb(labels[faces[:, 0]]) * (1.0 - _PATCH_TINT) + _PATCH_TINT
    scene.add_triangles(nodes[faces], tinted)
    scene.segments_mm = nodes[pairs]
    scene.segment_rgb = np.broadcast_to(_rgb(_EDGE), (len(pairs), 3))
    scene.points_mm = nodes
    scene.point_rgb = _cluster_rgb(labels)
    if len(nodes) == 0:
        scene.note = "empty model: no nodes"
    elif len(faces) == 0:
        scene.note = "no patches: no three nodes are joined pairwise"
    return scene


def stripe_figure(
    path: str | Path,
    image_uint8: np.ndarray,
    centres_px: np.ndarray,
    rejected_px: np.ndarray | None = None,
    rejected_reasons: Sequence[str] | None = None,
    *,
    frame: str = "Stripe image",
) -> RendererName:
    """Draw a grayscale stripe image (H, W) uint8 with its extracted stripe centres (N, 2)
    (u, v) px as dots, and optionally the lines rejected (M, 2) (u, v) px as crosses, one
    colour per reason of ``rejected_reasons`` (M,) in the legend with its count, into PNG
    ``path``; return ``"matplotlib"``, which draws it. ``frame`` names the frame (camera,
    laser, sweep) at the head of the title.

    The contrast is stretched from the image's median level (its background) to its 99.9th
    percentile, so a faint stripe shows; the title gives the range. Pixel coordinates follow
    OpenCV: pixel (u, v) has its centre at (u, v), u right, v down.
    """
    image = np.asarray(image_uint8)
    if image.dtype != np.uint8 or image.ndim != 2 or image.size == 0:
        raise ValueError(
            f"image_uint8 must be a non-empty (H, W) uint8 array, got {image.dtype} {image.shape}"
        )
    centres = _pixels(centres_px, "centres_px")
    rejected = _pixels(np.zeros((0, 2)) if rejected_px is None else rejected_px, "rejected_px")
    reasons = np.asarray(
        ["rejected"] * len(rejected) if rejected_reasons is None else rejected_reasons, dtype=str
    )
    if reasons.shape != (len(rejected),):
        raise ValueError(f"{len(rejected)} rejected_px but {reasons.size} rejected_reasons")
    height, width = image.shape
    low = float(np.median(image))
    high = max(float(np.percentile(image, 99.9)), low + 8.0)
    title = f"{frame}, {width} × {height} px: {len(centres)} centres"
    if rejected_px is not None:
        title += f", {len(rejected)} rejected"
    title += "" if len(centres) else " (no stripe found)"
    fig = new_figure(f"{title}\nshown from {low:.0f} DN (black) to {high:.0f} DN (white)")
    ax = fig.add_axes(_PLOT_BOX)
    ax.imshow(
        image, cmap="gray", vmin=low, vmax=high, extent=(-0.5, width - 0.5, height - 0.5, -0.5)
    )
    dot = (2.0 * 72.0 / DPI) ** 2  # a 2 px dot, in points²
    ax.scatter(*centres.T, s=dot * 2, c=_CENTRE, edgecolors="none", label="centres")
    kinds, counts = np.unique(reasons, return_counts=True)
    for k, (kind, count) in enumerate(zip(kinds, counts, strict=True)):
        ax.scatter(
            *rejected[reasons == kind].T,
            s=dot * 8,
            c=_CYCLE[(k + 1) % len(_CYCLE)],  # the cycle's first colour is near the centres'
            marker="x",
            linewidths=1,
            label=f"{kind} ({count})",
        )
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    fig.legend(loc="center right", frameon=False, markerscale=3)
    save_figure(fig, path)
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
    fig = new_figure(title if series else f"{title} (no measured errors)")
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
    save_figure(fig, path)
    return "matplotlib"


def _rgb(colour: str) -> tuple[float, float, float]:
    """The 0…1 RGB of a ``#rrggbb`` colour (without matplotlib, which a replay leaves to its
    render worker)."""
    red, green, blue = (int(colour[k : k + 2], 16) / 255.0 for k in (1, 3, 5))
    return red, green, blue


def _cluster_rgb(labels: np.ndarray) -> np.ndarray:
    """The (N, 3) colours of cluster ``labels`` (N,)."""
    table = np.array([_rgb(c) for c in _CYCLE])
    rgb = table[np.maximum(labels, 0) % len(_CYCLE)]
    rgb[labels < 0] = _rgb(_UNCLUSTERED)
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
