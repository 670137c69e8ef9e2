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
from stripescan.report.renderers import Drawing, chart_later, draw_later, let_worker_go
from stripescan.triangulation.lasers_together import told_apart
from stripescan.triangulation.rig_stripes import RigStripes
from stripescan.triangulation.stripes import REJECT_NAMES

if TYPE_CHECKING:
    from stripescan.calibration.rig_calibration import RigCalibration
    from stripescan.config.replay_config import ReplayConfig
    from stripescan.drivers.session import FrameRecord, SessionReader
    from stripescan.modeling.cad import CadModel
    from stripescan.report.view_scene import ViewScene
    from stripescan.triangulation.voxels import Voxels
    from stripescan.workflows.obstacle_models import Modelling


class ReplayPictures:
    """The pictures of a replay's report, into ``folder``, each started as soon as what it
    shows is known (:func:`renderers.draw_later`, :func:`renderers.chart_later`): the stripe
    picture of ``reader``'s session and the voxels after the triangulation, the objects,
    models and errors after the modelling, so that with a render worker they are drawn while
    the replay goes on. With ``config.pictures.renderer`` "none", there are none."""

    def __init__(
        self, folder: Path, config: ReplayConfig, reader: SessionReader, rig: RigCalibration
    ) -> None:
        self.folder, self.config = folder, config
        self.wanted = config.pictures.renderer != "none"
        self._session = reader, rig
        self._drawings: dict[str, Drawing] = {}

    def voxels(self, voxels: Voxels, cad: CadModel | None) -> None:
        """Start ``stripe.png`` (after the triangulation, whose stripe extraction it repeats
        on one frame, so that the triangulation's time holds the extraction's start-up) and
        ``voxels.png``: the measured voxels over the CAD's."""
        if not self.wanted:
            return
        example = example_stripe(*self._session, self.config)
        if example is not None:
            self._drawings["stripe.png"] = chart_later(
                self.folder / "stripe.png", "stripe_figure", **example
            )
        cad_geometry = np.zeros((0, 3)) if cad is None else (cad.vertices_mm, cad.triangles)
        scene = pictures.voxels_scene(voxels.centres_mm, cad_geometry, self._voxel_mm)
        self._start("voxels.png", scene)

    def models(self, voxels: Voxels, modelling: Modelling) -> None:
        """Start ``obstacles.png``, each model's ``model-N.png`` and ``errors.png``."""
        if not self.wanted:
            return
        centres = voxels.centres_mm[modelling.obstacle]
        clusters = modelling.obstacle_clusters()
        scene = pictures.obstacles_scene(centres, clusters, voxel_mm=self._voxel_mm)
        self._start("obstacles.png", scene)
        made = [run for run in modelling.runs if run.model is not None]
        for run in made:
            m = run.model
            scene = pictures.model_scene(m.nodes_mm, m.edges, m.triangles, m.cluster)
            self._start(f"model-{run.n_nodes}.png", scene)
        if made:
            measures = {
                "paper's measure": "paper",
                "point to mesh": "strict",
                "quantisation": "quantisation",
            }
            errors = {
                label: (
                    [float(getattr(run.model.error, f"{key}_mean_mm")) for run in made],
                    [float(getattr(run.model.error, f"{key}_std_mm")) for run in made],
                )
                for label, key in measures.items()
            }
            nodes = [int(run.n_nodes) for run in made]  # as asked, like the paper's table
            self._drawings["errors.png"] = chart_later(
                self.folder / "errors.png", "error_figure", node_counts=nodes, errors_mm=errors
            )
        let_worker_go()  # the last picture: the worker may end once they are drawn

    def finish(self, progress: Callable[[int, int], None] | None) -> dict[str, str]:
        """Wait for every picture; returns each one's file name → the renderer that drew it,
        in the order of the report (the 3D pictures first)."""
        shown = {}
        for done, (name, drawing) in enumerate(self._drawings.items(), start=1):
            shown[name] = drawing.result()
            if progress is not None:
                progress(done, len(self._drawings))
        flat = ("stripe.png", "errors.png")
        return {name: shown[name] for name in sorted(shown, key=lambda name: name in flat)}

    @property
    def _voxel_mm(self) -> float:
        return self.config.triangulation.lattice.voxel_mm

    def _start(self, name: str, scene: ViewScene) -> None:
        renderer = self.config.pictures.renderer
        self._drawings[name] = draw_later(self.folder / name, scene, renderer)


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
    mine = [c for c, *_ in views].index(camera)
    _, image, background = views[mine]
    if frame.laser == ALL_LASERS:
        per_view, _ = told_apart(
            stripes.only(reader.lasers),
            views,
            min_incidence_deg=settings.min_incidence_deg,
            angle_tolerance_deg=settings.angle_tolerance_deg,
            range_tolerance_mm=settings.range_tolerance_mm,
        )
        shown = per_view[mine]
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
