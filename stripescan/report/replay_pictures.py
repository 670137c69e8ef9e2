"""The pictures of a replay's report, drawn from its results: ``voxels.png`` (the paper's
Fig. 11), ``obstacles.png`` (Fig. 12), ``model-N.png`` (Fig. 13), ``stripe.png`` and
``errors.png`` beside the paper's Table 1."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from stripescan.drivers.session.session_format import ALL_LASERS, AMBIENT_LASER
from stripescan.report import pictures
from stripescan.triangulation.lasers_together import told_apart
from stripescan.triangulation.rig_stripes import RigStripes
from stripescan.triangulation.stripes import REJECT_NAMES

if TYPE_CHECKING:
    from stripescan.calibration.rig_calibration import RigCalibration
    from stripescan.config.replay_config import ReplayConfig
    from stripescan.drivers.session import FrameRecord, SessionReader
    from stripescan.modeling.cad import CadModel
    from stripescan.triangulation.voxels import Voxels
    from stripescan.workflows.obstacle_models import Modelling


def draw_replay_pictures(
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
            modelling.obstacle_clusters(),
            voxel_mm=voxel_mm,
            renderer=renderer,
        ),
    }
    for run in made:
        model = run.model
        jobs[f"model-{run.n_nodes}.png"] = lambda path, m=model: pictures.model_figure(
            path, m.nodes_mm, m.edges, m.triangles, m.cluster, renderer=renderer
        )
    example = example_stripe(reader, rig, config)
    if example is not None:
        jobs["stripe.png"] = lambda path: pictures.stripe_figure(path, **example)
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


def example_stripe(reader: SessionReader, rig: RigCalibration, config: ReplayConfig) -> dict | None:
    """The arguments of :func:`pictures.stripe_figure` for the first camera's first laser frame
    of the middle sweep, as the triangulation read it (the laser's intensity, its region; in
    a frame with every laser on, each laser's lines as they were told apart): the frame, its
    centres and its rejected lines at their brightest pixel with their reasons; None when no
    such frame can be read."""
    sweeps = list(reader.sweeps().values())
    if not sweeps:
        return None
    frames = sweeps[len(sweeps) // 2]
    camera = reader.cameras[0].id
    laser = [f for f in frames if f.camera == camera and f.laser != AMBIENT_LASER]
    if not laser:
        return None
    frame = laser[0]
    settings = config.triangulation
    stripes = RigStripes(rig, settings.stripes)
    try:
        views = [
            (f.camera, reader.read_image(f), _ambient_of(reader, frames, f.camera))
            for f in frames
            if f.laser == frame.laser and (f.camera == camera or f.laser == ALL_LASERS)
        ]
    except ValueError:
        return None
    image, background = views[0][1], views[0][2]
    if frame.laser == ALL_LASERS:
        per_view, _ = told_apart(
            stripes.only(reader.lasers),
            views,
            min_incidence_deg=settings.min_incidence_deg,
            angle_tolerance_deg=settings.angle_tolerance_deg,
            range_tolerance_mm=settings.range_tolerance_mm,
        )
        shown = per_view[[c for c, *_ in views].index(camera)]
        lit, read_as = "all lasers", reader.lasers[0]  # lit together, they share an intensity
    else:
        shown = [stripes.extract(image, background, camera, frame.laser)]
        lit, read_as = f"laser {frame.laser}", frame.laser
    rejected = [stripe.rejected_pixels() for stripe in shown]
    return {
        "image_uint8": stripes.intensity(image, read_as),
        "centres_px": np.vstack([stripe.pixels() for stripe in shown]),
        "rejected_px": np.vstack([pixels for pixels, _ in rejected]),
        "rejected_reasons": [REJECT_NAMES[r] for _, reasons in rejected for r in reasons],
        "frame": f"{camera}, {lit}, sweep {frame.sweep}",
    }


def _ambient_of(
    reader: SessionReader, frames: tuple[FrameRecord, ...], camera: str
) -> np.ndarray | None:
    """``camera``'s ambient frame among ``frames``, read; None when it has none."""
    ambient = [f for f in frames if f.camera == camera and f.laser == AMBIENT_LASER]
    return reader.read_image(ambient[0]) if ambient else None
