"""``report.html``: one self-contained file with an interactive 3D view of a replay's results.

Drawn with plotly (Open3D's dashboard already brings it), its JavaScript written into the file
itself, so the page opens offline in any browser with nothing beside it. One figure, world
frame, mm, equal axes: the measured voxels (grey; the CAD's, and the obstacles' coloured by
their object at the largest node count), and per modelled node count its mesh (the patches,
coloured by object) and its graph (nodes and edges), each a trace the legend switches on and
off. Below the figure, the modelling errors' table as in report.md.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from stripescan.modeling.mesh_export import cluster_colours
from stripescan.utils.atomic_files import write_text_atomic

if TYPE_CHECKING:
    from stripescan.triangulation.voxels import Voxels
    from stripescan.workflows.obstacle_models import Modelling

REPORT_HTML = "report.html"


def write_interactive_report(
    folder: Path, title: str, voxels: Voxels, modelling: Modelling, errors_table: str
) -> str:
    """Write ``folder/report.html`` and return its name."""
    import plotly.graph_objects as go  # only the report needs it

    points = voxels.centroid_mm
    obstacle = modelling.obstacle
    cluster = modelling.obstacle_clusters()
    traces = [
        _points(go, points[~obstacle], "#9a9a9a", "CAD voxels", size=2, opacity=0.35),
    ]
    for k in np.unique(cluster):
        chosen = points[obstacle][cluster == k]
        name = "obstacle voxels (no object)" if k < 0 else f"object {k} voxels"
        traces.append(_points(go, chosen, _colour(k), name, size=2.5))
    for run in modelling.runs:
        if run.model is None:
            continue
        model, label = run.model, f"{run.n_nodes} nodes"
        if len(model.triangles):
            i, j, k = np.asarray(model.triangles).T
            traces.append(
                go.Mesh3d(
                    x=model.nodes_mm[:, 0], y=model.nodes_mm[:, 1], z=model.nodes_mm[:, 2],
                    i=i, j=j, k=k, name=f"model, {label}", showlegend=True, opacity=0.6,
                    vertexcolor=[_colour(c) for c in model.cluster], flatshading=True,
                    visible=run is modelling.runs[-1] or "legendonly",
                )
            )  # fmt: skip
        ends = model.nodes_mm[np.asarray(model.edges)]
        lines = np.full((len(ends) * 3, 3), np.nan)
        lines[0::3], lines[1::3] = ends[:, 0], ends[:, 1]
        traces.append(
            go.Scatter3d(
                x=lines[:, 0], y=lines[:, 1], z=lines[:, 2], mode="lines", name=f"graph, {label}",
                line={"color": "#222222", "width": 2}, visible="legendonly",
            )
        )  # fmt: skip
    figure = go.Figure(traces)
    figure.update_layout(
        title=title,
        scene={"aspectmode": "data", "xaxis_title": "x (mm)", "yaxis_title": "y (mm)",
               "zaxis_title": "z (mm)"},
        margin={"l": 0, "r": 0, "t": 40, "b": 0},
        height=720,
        legend={"itemsizing": "constant"},
    )  # fmt: skip
    body = figure.to_html(full_html=False, include_plotlyjs=True, div_id="view")
    page = (
        "<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title></head><body>\n{body}\n"
        f"<h2>Modelling errors</h2><pre>{html.escape(errors_table)}</pre>\n</body></html>\n"
    )
    write_text_atomic(folder / REPORT_HTML, page)
    return REPORT_HTML


def _colour(k: int) -> str:
    """An object's colour, as the meshes and pictures give it."""
    r, g, b = (int(v) for v in cluster_colours(np.array([k]))[0])
    return f"rgb({r},{g},{b})"


def _points(go, points: np.ndarray, colour: str, name: str, *, size: float, opacity: float = 1.0):
    return go.Scatter3d(
        x=points[:, 0], y=points[:, 1], z=points[:, 2], mode="markers", name=name,
        marker={"size": size, "color": colour, "opacity": opacity},
    )  # fmt: skip
