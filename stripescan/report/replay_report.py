"""The report of a replay: report.yaml's content (every stage's counts and time, per node count
the errors and each obstacle's size, centroid and posture) and report.md's text."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from stripescan import __version__

if TYPE_CHECKING:
    from stripescan.config.replay_config import ReplayConfig
    from stripescan.drivers.session import SessionReader
    from stripescan.triangulation.voxels import Voxels
    from stripescan.workflows.obstacle_models import Modelling
    from stripescan.workflows.session_triangulation import Triangulation

REPORT_FORMAT_VERSION = 1


def modelling_report(modelling: Modelling) -> dict[str, Any]:
    """The modelling stages' counts, times and results as plain values."""
    obstacle_count = int(np.count_nonzero(modelling.obstacle))
    models = []
    for run in modelling.runs:
        entry: dict[str, Any] = {"requested_nodes": run.n_nodes, "seconds": run.seconds}
        if run.model is None:
            entry["note"] = run.note
        else:
            entry.update(run.model.as_dict())
            entry["n_clusters"] = len(run.model.obstacles)
        models.append(entry)
    return {
        "cad": {
            "threshold_mm": modelling.threshold_mm,
            "kept": obstacle_count,
            "removed": len(modelling.obstacle) - obstacle_count,
            "seconds": modelling.seconds["cad"],
        },
        "density": {"points": obstacle_count, "seconds": modelling.seconds["density"]},
        "models": models,
        "notes": list(modelling.notes),
    }


def error_table(modelling: Modelling) -> str:
    """The modelling errors (mm, mean ± std) by node count and the share of the points within
    one voxel of the mesh, as a Markdown table."""
    lines = [
        "| nodes | clusters | triangles | paper's measure | point to mesh | quantisation "
        "| covered |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for run in modelling.runs:
        if run.model is None:
            lines.append(f"| {run.n_nodes} | – | – | {run.note} | | | |")
            continue
        e = run.model.error
        lines.append(
            f"| {len(run.model.nodes_mm)} | {len(run.model.obstacles)} "
            f"| {len(run.model.triangles)} "
            f"| {e.paper_mean_mm:.2f} ± {e.paper_std_mm:.2f} "
            f"| {e.strict_mean_mm:.2f} ± {e.strict_std_mm:.2f} "
            f"| {e.quantisation_mean_mm:.2f} ± {e.quantisation_std_mm:.2f} "
            f"| {100 * e.coverage:.1f} % |"
        )
    return "\n".join(lines) + "\n"


def replay_report(
    reader: SessionReader,
    fingerprint: str,
    config: ReplayConfig,
    scene: Path | None,
    triangulation: Triangulation,
    voxels: Voxels,
    modelling: Modelling,
    problems: list[str],
) -> dict[str, Any]:
    stages = modelling_report(modelling)
    stages["cad"]["scene"] = None if scene is None else str(scene)
    stages["gng"] = {"seconds": modelling.seconds["gng"]}
    models = stages.pop("models")
    notes = stages.pop("notes")
    return {
        "format_version": REPORT_FORMAT_VERSION,
        "software": f"stripescan {__version__}",
        "session": {
            "path": str(reader.path),
            "fingerprint": fingerprint,
            "rig": reader.rig_name,
            "status": reader.status,
            "complete": reader.complete,
            "frames": len(reader),
            "sweeps": len(reader.sweeps()),
            "source": reader.source,
        },
        "config": config.as_dict(),
        "stages": {
            "triangulation": {
                "frames": triangulation.frames,
                "points": len(triangulation.points),
                "confirmed": triangulation.confirmed,
                "seen_by_one_camera": triangulation.seen_once,
                "clipped_lines": triangulation.clipped,
                "rejected": dict(sorted(triangulation.rejected.items())),
                # Frames with every laser on: how many lines each cue gave a laser or left.
                "lines_given_a_laser_by": dict(sorted(triangulation.labelled.items())),
                "skipped_frames": [
                    {"seq": gap.seq, "file": gap.file, "reason": gap.reason}
                    for gap in triangulation.gaps
                ],
                "seconds": triangulation.seconds,
            },
            "voxels": {
                "voxel_mm": config.triangulation.lattice.voxel_mm,
                "min_hits": config.voxels.min_hits,
                "occupied": len(voxels),
            },
            **stages,
        },
        "models": models,
        "notes": notes,
        "problems": problems,
    }


def _source_line(source: dict | None) -> str:
    """Where an imported session's frames came from, as a sentence to follow the first."""
    if source is None:
        return ""
    lossy = ", through a lossy encoding (JPEG)" if source["lossy"] else ""
    return f" Imported by {source['importer']} from {source['from']}{lossy}."


def report_markdown(report: dict[str, Any], modelling: Modelling) -> str:
    session, stages = report["session"], report["stages"]
    tri, cad = stages["triangulation"], stages["cad"]
    lines = [
        f"# Replay of {session['path']}",
        "",
        f"Rig {session['rig']}, {session['frames']} frames in {session['sweeps']} sweeps "
        f"(status {session['status']}); {report['software']}.{_source_line(session['source'])}",
        "",
        "| stage | result | time |",
        "| --- | --- | ---: |",
        f"| triangulation | {tri['frames']} frames → {tri['points']} points "
        f"({tri['clipped_lines']} lines from clipped cores, {len(tri['skipped_frames'])} frames "
        f"skipped) | {tri['seconds']:.2f} s |",
        f"| voxels | {stages['voxels']['occupied']} voxels of "
        f"{stages['voxels']['voxel_mm']:g} mm (≥ {stages['voxels']['min_hits']} hits) | |",
        f"| CAD subtraction | {cad['kept']} obstacle voxels kept, {cad['removed']} removed "
        f"(threshold {cad['threshold_mm']:g} mm) | {cad['seconds']:.2f} s |",
        f"| density | {stages['density']['points']} points | "
        f"{stages['density']['seconds']:.2f} s |",
        f"| GNG models | {len(report['models'])} node counts | {stages['gng']['seconds']:.2f} s |",
        "",
        "## Modelling error (mm, mean ± standard deviation)",
        "",
        error_table(modelling),
    ]
    made = [m for m in report["models"] if "obstacles" in m]
    if made:
        largest = made[-1]
        lines += [
            f"## Obstacles at {largest['n_nodes']} nodes",
            "",
            "| cluster | points | centroid (mm) | extent along its axes (mm) |",
            "| ---: | ---: | --- | --- |",
        ]
        for obstacle in largest["obstacles"]:
            centroid = ", ".join(f"{v:.0f}" for v in obstacle["centroid_mm"])
            extent = " × ".join(f"{v:.0f}" for v in obstacle["extent_mm"])
            lines.append(
                f"| {obstacle['cluster']} | {obstacle['n_points']} | {centroid} | {extent} |"
            )
        lines.append("")
    if not made:
        lines += ["**No obstacles**: the CAD explains the measured voxels (see the notes).", ""]
    lines += ["## Pictures", ""]
    lines += [f"![{name}]({name}) ({renderer})" for name, renderer in report["pictures"].items()]
    lines.append("")
    for title, key in (("Notes", "notes"), ("Problems", "problems")):
        if report[key]:
            lines += [f"## {title}", "", *[f"- {item}" for item in report[key]], ""]
    return "\n".join(lines)
