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
- ``report.yaml`` and ``report.md``, and with the pictures ``report.html``: one self-contained
  page with an interactive 3D view of the voxels, the objects and the models;
- when asked for, ``replay.rrd``: the replay as a Rerun recording.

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

from stripescan.calibration.rig_calibration import RigCalibration
from stripescan.config.replay_config import ReplayConfig
from stripescan.drivers.session import SessionReader
from stripescan.report.interactive_report import write_interactive_report
from stripescan.report.renderers import one_worker
from stripescan.report.replay_pictures import ReplayPictures
from stripescan.report.replay_report import error_table, replay_report, report_markdown
from stripescan.report.rerun_log import REPLAY_RERUN_FILE, RerunLog, RerunTarget
from stripescan.triangulation.ply import write_points_ply
from stripescan.triangulation.voxels import Voxels
from stripescan.utils.atomic_files import write_text_atomic
from stripescan.utils.yaml_text import plain, write_yaml
from stripescan.workflows.obstacle_models import Modelling, load_cad, model_voxels, write_models
from stripescan.workflows.output_folder import (
    REPORT_YAML,
    check_output,
    session_fingerprint,
    staged_output,
)
from stripescan.workflows.session_triangulation import (
    Triangulation,
    session_calibration,
    triangulate_session,
    triangulation_problems,
    write_clouds,
)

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
    rerun: RerunTarget | None = None,
) -> ReplayResult:
    """Replay ``session`` into the folder ``out`` (see the module docstring).

    The CAD is ``cad_scene``, else the configuration's ``cad.scene``, else the session's own
    truth/scene.yaml when it has one (a simulated session); with none, every voxel counts as
    an obstacle voxel. ``log`` gets one line of summary per stage. ``triangulation``, when
    given, is this session's triangulation with ``config.triangulation`` and its recorded
    calibration, already done (a batch merges it from chunks triangulated side by side).
    Raises before any work when the session, its calibration or the CAD cannot be read, or
    when ``out`` holds something other than this session's results. With ``rerun``, every
    sweep (frames, poses, stripe centres, points) and then the voxels and models go to a Rerun
    recording: ``replay.rrd`` in the output folder, a viewer, or both.
    """
    session, out = Path(session), Path(out)
    reader = SessionReader(session)
    rig = session_calibration(reader)
    fingerprint = session_fingerprint(session)
    check_output(out, fingerprint)
    scene = _cad_scene(reader, cad_scene, config)
    cad = None if scene is None else load_cad(scene)
    problems: list[str] = [f"session: {warning}" for warning in reader.warnings]

    # The pictures' worker starts now, so that Open3D loads beside the computing, and each
    # 3D picture is drawn by it as soon as what it shows is known.
    with one_worker(config.pictures.renderer), staged_output(out, fingerprint) as folder:
        pictures = ReplayPictures(folder, config, reader, rig)
        if triangulation is None:
            triangulation = triangulate_session(
                reader, config.triangulation, rig=rig, progress=progress("sweeps")
            )
        voxels = triangulation.grid.voxels(min_hits=config.voxels.min_hits)
        pictures.voxels(voxels, cad)
        log(_triangulation_line(triangulation, voxels))
        problems += [
            f"frame {gap.seq} ({gap.file}) skipped: {gap.reason}" for gap in triangulation.gaps
        ]
        problems += triangulation_problems(triangulation, config.triangulation)

        voxel_mm = config.triangulation.lattice.voxel_mm
        started = time.perf_counter()
        free_space = triangulation.free_space()
        carved = time.perf_counter() - started
        modelling = model_voxels(
            voxels.centroid_mm,
            cad,
            config,
            voxel_mm=voxel_mm,
            free_space=free_space,
            progress=progress("models"),
        )
        pictures.models(voxels, modelling)
        log(_modelling_line(modelling, scene))
        problems += modelling.problems

        started = time.perf_counter()
        files = write_clouds(folder, triangulation, voxels, free_space)
        files.update(_write_obstacles(folder, voxels, modelling))
        files["models"] = write_models(folder, modelling)
        written = time.perf_counter() - started
        started = time.perf_counter()
        if pictures.wanted:
            # Written while the worker finishes the 3D pictures.
            title = f"{session.name}: voxels, objects and model"
            files["interactive"] = write_interactive_report(
                folder, title, voxels, modelling, error_table(modelling)
            )
        shown = pictures.finish(progress("pictures"))
        drawn = time.perf_counter() - started
        if rerun is not None:
            files.update(_log_rerun(folder, rerun, reader, rig, triangulation, modelling, voxel_mm))
        report = replay_report(
            reader, fingerprint, config, scene, triangulation, voxels, modelling, problems
        )
        report["files"] = files
        report["pictures"] = shown
        report["stages"]["free_space"] = {"seconds": carved}
        report["stages"]["output"] = {"seconds": written}
        # What the pictures took beyond the drawing done beside the computing.
        report["stages"]["pictures"] = {"seconds": drawn}
        write_yaml(folder / REPORT_YAML, report)
        write_text_atomic(folder / REPORT_MD, report_markdown(report, modelling))
    log(f"wrote {out} ({len(shown)} pictures, {REPORT_YAML}, {REPORT_MD})")
    return ReplayResult(out, plain(report), tuple(problems))


def _log_rerun(
    folder: Path,
    rerun: RerunTarget,
    reader: SessionReader,
    rig: RigCalibration,
    triangulation: Triangulation,
    modelling: Modelling,
    voxel_mm: float,
) -> dict[str, str]:
    """The replay as a Rerun recording (see :mod:`~stripescan.report.rerun_log`); the file's
    name when one was written."""
    path = folder / REPLAY_RERUN_FILE if rerun.file else None
    sweeps = sorted(reader.sweeps())
    with RerunLog(rig, path=path, connect=rerun.connect) as recording:
        for sweep in sweeps:
            recording.sweep(reader, sweep, triangulation.points)
        recording.model(sweeps[-1] if sweeps else 0, modelling, voxel_mm)
    return {} if path is None else {"rerun": REPLAY_RERUN_FILE}


def _cad_scene(
    reader: SessionReader, given: str | Path | None, config: ReplayConfig
) -> Path | None:
    if given is not None:
        return Path(given)
    if config.cad.scene is not None:
        return Path(config.cad.scene)
    own = reader.truth_dir / "scene.yaml"
    return own if own.is_file() else None


def _write_obstacles(folder: Path, voxels: Voxels, modelling: Modelling) -> dict[str, str]:
    """obstacles.ply: the obstacle voxels with their hits and their cluster at the largest node
    count modelled, when there is one (Open3D writes no empty cloud)."""
    obstacle = np.flatnonzero(modelling.obstacle)
    if not len(obstacle):
        return {}
    fields = {
        "hits": voxels.hits[obstacle],
        "cluster": modelling.obstacle_clusters().astype(np.int32),
    }
    write_points_ply(folder / "obstacles.ply", voxels.centroid_mm[obstacle], fields)
    return {"obstacles": "obstacles.ply"}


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
