"""Offline replay of a recorded session, end to end: stripes → points → voxels → CAD
subtraction → density → GNG models → meshes, pictures and a report.

Everything lands in one output folder, written whole under a temporary name and renamed into
place (:mod:`stripescan.workflows.output_folder`):

- ``points.ply`` (camera, laser, sweep per point), ``voxels.ply`` (hits, i, j, k per voxel,
  at its centroid) and ``obstacles.ply`` (the obstacle voxels, with their cluster at the
  largest node count modelled);
- per node count N, ``model-N.ply`` (nodes, patches, cluster per vertex) and
  ``model-N-obstacle-KKK.ply`` per obstacle;
- the pictures (PNG): ``voxels.png`` (Fig. 11), ``obstacles.png`` (Fig. 12), ``model-N.png``
  (Fig. 13), ``stripe.png`` and ``errors.png``;
- ``report.yaml`` and ``report.md``.

The same session, configuration and seed give the same files; only the times (every
``seconds`` key of report.yaml, the times in report.md) differ between runs.

What does not stop the replay but makes its result incomplete is a *problem*, listed in the
report and the summary (the command exits 3): frames that could not be read, a scan with no
points, a node count with fewer obstacle voxels than nodes. A scan whose voxels the CAD
explains entirely is a result, not a problem: the report says there are no obstacles.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stripescan import __version__
from stripescan.calibration.rig_calibration import RigCalibration, load_rig_calibration
from stripescan.config.replay_config import ReplayConfig
from stripescan.drivers.session import SessionReader
from stripescan.drivers.session.session_format import AMBIENT_LASER
from stripescan.modeling.cad import CadModel
from stripescan.report import pictures
from stripescan.triangulation.ply import write_points_ply, write_voxels_ply
from stripescan.triangulation.stripes import extract_stripe
from stripescan.triangulation.voxels import Voxels
from stripescan.utils.yaml_text import plain, write_yaml
from stripescan.workflows.obstacle_models import (
    Modelling,
    error_table,
    load_cad,
    model_voxels,
    modelling_report,
    write_models,
)
from stripescan.workflows.output_folder import (
    REPORT_YAML,
    check_output,
    session_fingerprint,
    staged_output,
)
from stripescan.workflows.session_triangulation import Triangulation, triangulate_session

REPORT_FORMAT_VERSION = 1
REPORT_MD = "report.md"

Progress = Callable[[str], Callable[[int, int], None] | None]
"""Given a stage's label, the (done, total) callback of its progress bar, or None."""


@dataclass(frozen=True)
class ReplayResult:
    """Where the results went, the report as written, and the problems it lists."""

    out: Path
    report: dict[str, Any]
    problems: tuple[str, ...]


def replay(
    session: str | Path,
    out: str | Path,
    config: ReplayConfig = ReplayConfig(),  # noqa: B008 - frozen, so a safe default
    *,
    cad_scene: str | Path | None = None,
    progress: Progress = lambda label: None,
    log: Callable[[str], None] = lambda line: None,
    triangulation: Triangulation | None = None,
) -> ReplayResult:
    """Replay ``session`` into the folder ``out`` (see the module docstring).

    The CAD is ``cad_scene``, else the configuration's ``cad.scene``, else the session's own
    truth/scene.yaml when it has one (a simulated session); with none, every voxel counts as
    an obstacle voxel. ``log`` gets one line of summary per stage. ``triangulation``, when
    given, is this session's triangulation with ``config.triangulation`` and its recorded
    calibration, already done (a batch merges it from chunks triangulated side by side).
    Raises before any work when the session, its calibration or the CAD cannot be read, or
    when ``out`` holds something other than this session's results.
    """
    session, out = Path(session), Path(out)
    reader = SessionReader(session)
    rig = load_rig_calibration(reader.calibration_dir / "rig.yaml")
    fingerprint = session_fingerprint(session)
    check_output(out, fingerprint)
    scene = _cad_scene(reader, cad_scene, config)
    cad = None if scene is None else load_cad(scene)
    problems: list[str] = [f"session: {warning}" for warning in reader.warnings]

    if triangulation is None:
        triangulation = triangulate_session(
            reader, config.triangulation, rig=rig, progress=progress("sweeps")
        )
    voxels = triangulation.grid.voxels(min_hits=config.voxels.min_hits)
    log(_triangulation_line(triangulation, voxels))
    problems += [
        f"frame {gap.seq} ({gap.file}) skipped: {gap.reason}" for gap in triangulation.gaps
    ]
    if len(triangulation.points) == 0:
        problems.append("empty scan: no stripe point was found in any frame")

    voxel_mm = config.triangulation.lattice.voxel_mm
    modelling = model_voxels(
        voxels.centroid_mm, cad, config, voxel_mm=voxel_mm, progress=progress("models")
    )
    log(_modelling_line(modelling, scene))
    problems += modelling.problems

    with staged_output(out, fingerprint) as folder:
        started = time.perf_counter()
        files = _write_clouds(folder, triangulation, voxels, modelling)
        files["models"] = write_models(folder, modelling)
        written = time.perf_counter() - started
        started = time.perf_counter()
        shown = _draw_pictures(
            folder, reader, rig, config, voxels, modelling, cad, progress("pictures")
        )
        drawn = time.perf_counter() - started
        report = _report(
            reader, fingerprint, config, scene, triangulation, voxels, modelling, problems
        )
        report["files"] = files
        report["pictures"] = shown
        report["stages"]["output"] = {"seconds": written}
        report["stages"]["pictures"] = {"seconds": drawn}
        write_yaml(folder / REPORT_YAML, report)
        (folder / REPORT_MD).write_text(_markdown(report, modelling), encoding="utf-8")
    log(f"wrote {out} ({len(shown)} pictures, {REPORT_YAML}, {REPORT_MD})")
    return ReplayResult(out, plain(report), tuple(problems))


def _cad_scene(
    reader: SessionReader, given: str | Path | None, config: ReplayConfig
) -> Path | None:
    if given is not None:
        return Path(given)
    if config.cad.scene is not None:
        return Path(config.cad.scene)
    own = reader.truth_dir / "scene.yaml"
    return own if own.is_file() else None


def _write_clouds(
    folder: Path, triangulation: Triangulation, voxels: Voxels, modelling: Modelling
) -> dict[str, Any]:
    """points.ply, voxels.ply and obstacles.ply, each when it has a point to hold (Open3D
    writes no empty cloud)."""
    files: dict[str, Any] = {}
    points = triangulation.points
    if len(points):
        fields = {"camera": points.camera, "laser": points.laser, "sweep": points.sweep}
        write_points_ply(folder / "points.ply", points.points_mm, fields)
        files["points"] = "points.ply"
    if len(voxels):
        write_voxels_ply(folder / "voxels.ply", voxels)
        files["voxels"] = "voxels.ply"
    obstacle = np.flatnonzero(modelling.obstacle)
    if len(obstacle):
        cluster = _obstacle_clusters(modelling)
        fields = {"hits": voxels.hits[obstacle], "cluster": cluster.astype(np.int32)}
        write_points_ply(folder / "obstacles.ply", voxels.centroid_mm[obstacle], fields)
        files["obstacles"] = "obstacles.ply"
    return files


def _obstacle_clusters(modelling: Modelling) -> np.ndarray:
    """Each obstacle voxel's cluster in the model of the most nodes, -1 with no model."""
    models = [run.model for run in modelling.runs if run.model is not None]
    if not models:
        return np.full(int(np.count_nonzero(modelling.obstacle)), -1)
    return max(models, key=lambda model: len(model.nodes_mm)).cluster_of_point


def _draw_pictures(
    folder: Path,
    reader: SessionReader,
    rig: RigCalibration,
    config: ReplayConfig,
    voxels: Voxels,
    modelling: Modelling,
    cad: CadModel | None,
    progress: Callable[[int, int], None] | None,
) -> dict[str, str]:
    """Every picture of the report; returns file name → the renderer that drew it."""
    renderer = config.pictures.renderer
    if renderer == "none":
        return {}
    voxel_mm = config.triangulation.lattice.voxel_mm
    cad_geometry = np.zeros((0, 3)) if cad is None else (cad.vertices_mm, cad.triangles)
    made = [run for run in modelling.runs if run.model is not None]
    jobs: dict[str, Callable[[Path], str]] = {
        "voxels.png": lambda path: pictures.voxels_figure(
            path, voxels.centres_mm, cad_geometry, voxel_mm, renderer=renderer
        ),
        "obstacles.png": lambda path: pictures.obstacles_figure(
            path,
            voxels.centres_mm[modelling.obstacle],
            _obstacle_clusters(modelling),
            voxel_mm=voxel_mm,
            renderer=renderer,
        ),
    }
    for run in made:
        model = run.model
        jobs[f"model-{run.n_nodes}.png"] = lambda path, m=model: pictures.model_figure(
            path, m.nodes_mm, m.edges, m.triangles, m.cluster, renderer=renderer
        )
    example = _example_stripe(reader, rig, config)
    if example is not None:
        jobs["stripe.png"] = lambda path: pictures.stripe_figure(path, *example)
    if made:
        measures = {
            "paper's measure": "paper",
            "point to mesh": "strict",
            "quantisation": "quantisation",
        }
        errors = {
            label: (
                [getattr(run.model.error, f"{key}_mean_mm") for run in made],
                [getattr(run.model.error, f"{key}_std_mm") for run in made],
            )
            for label, key in measures.items()
        }
        nodes = [run.n_nodes for run in made]  # as asked, like the paper's table
        jobs["errors.png"] = lambda path: pictures.error_figure(path, nodes, errors)
    shown = {}
    for done, (name, draw) in enumerate(jobs.items(), start=1):
        shown[name] = draw(folder / name)
        if progress is not None:
            progress(done, len(jobs))
    return shown


def _example_stripe(
    reader: SessionReader, rig: RigCalibration, config: ReplayConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The laser frame of the first camera in the middle sweep, its centres and the lines
    rejected (at their peak pixel), or None when no such frame can be read."""
    sweeps = list(reader.sweeps().values())
    if not sweeps:
        return None
    frames = sweeps[len(sweeps) // 2]
    camera = reader.cameras[0].id
    laser = [f for f in frames if f.camera == camera and f.laser != AMBIENT_LASER]
    ambient = [f for f in frames if f.camera == camera and f.laser == AMBIENT_LASER]
    if not laser:
        return None
    try:
        image = reader.read_image(laser[0])
        background = reader.read_image(ambient[0]) if ambient else None
    except ValueError:
        return None
    stripe = extract_stripe(
        image,
        background,
        orientation=rig.stripe_orientation,
        settings=config.triangulation.stripes,
    )
    return image, stripe.pixels(), np.zeros((0, 2))


def _report(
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
        },
        "config": config.as_dict(),
        "stages": {
            "triangulation": {
                "frames": triangulation.frames,
                "points": len(triangulation.points),
                "confirmed": triangulation.confirmed,
                "seen_by_one_camera": triangulation.seen_once,
                "rejected": dict(sorted(triangulation.rejected.items())),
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


def _triangulation_line(triangulation: Triangulation, voxels: Voxels) -> str:
    rejected = sum(triangulation.rejected.values())
    return (
        f"triangulation: {triangulation.frames} frames -> {len(triangulation.points)} points "
        f"({rejected} lines or points rejected, {len(triangulation.gaps)} frames skipped) -> "
        f"{len(voxels)} voxels, {triangulation.seconds:.1f} s"
    )


def _modelling_line(modelling: Modelling, scene: Path | None) -> str:
    kept = int(np.count_nonzero(modelling.obstacle))
    cad = f"CAD {scene}" if scene is not None else "no CAD"
    parts = [
        f"{run.n_nodes}: {len(run.model.obstacles)} clusters" for run in modelling.runs if run.model
    ]
    seconds = sum(modelling.seconds.values())
    return (
        f"modelling: {cad} removed {len(modelling.obstacle) - kept} voxels, kept {kept} "
        f"obstacle voxels; models {', '.join(parts) or 'none'}, {seconds:.1f} s"
    )


def _markdown(report: dict[str, Any], modelling: Modelling) -> str:
    session, stages = report["session"], report["stages"]
    tri, cad = stages["triangulation"], stages["cad"]
    lines = [
        f"# Replay of {session['path']}",
        "",
        f"Rig {session['rig']}, {session['frames']} frames in {session['sweeps']} sweeps "
        f"(status {session['status']}); {report['software']}.",
        "",
        "| stage | result | time |",
        "| --- | --- | ---: |",
        f"| triangulation | {tri['frames']} frames → {tri['points']} points "
        f"({len(tri['skipped_frames'])} frames skipped) | {tri['seconds']:.2f} s |",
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
