"""The model that grows during a scan: voxels, CAD subtraction, GNG and objects after every sweep.

After each sweep its frames are read back from the session and triangulated as a replay does
(the same settings and the session's calibration). Each frame is one scan of the occupancy map
(:mod:`triangulation.occupancy`): its points are hits, the voxels its camera rays crossed are
misses (rays through where its measured points were). The points go into the voxel grid, and
the voxels the map no longer calls occupied are forgotten by the grid, so that an object taken
away disappears from the model and one put down appears.
The occupied voxels then pass through the replay's modelling stages
(:func:`~stripescan.workflows.obstacle_models.model_voxels`), with one GNG per node count that
is continued with ``partial_fit`` and never fitted anew: each sweep gives it an equal share of
the growth one fit runs (λ signals per node inserted, ``sweeps`` shares in all), and the last
planned sweep the settling that a fit does after growing, on all the data, so that after the
planned sweeps it has had as many signals as the replay's fit. Its nodes where nothing is any
more are forgotten first (:meth:`GrowingNeuralGas.forget`), and its edges are tested against
the map's free voxels. Positions in mm, world frame.

``SESSION/model/`` holds the current model, replaced whole after every sweep:
``model.yaml`` (the sweep it is of, the counts, and per node count the objects and the
modelling error, as a replay reports them), ``voxels.ply`` (the occupied voxels' centroids),
``obstacles.ply`` (the obstacle voxels with their cluster) and ``model-N.ply`` (the mesh of
the N-node model).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stripescan.config.replay_config import ReplayConfig
from stripescan.drivers.session import SessionReader
from stripescan.drivers.session.session_format import MODEL_DIR
from stripescan.modeling.cad import CadModel
from stripescan.modeling.gng import GrowingNeuralGas
from stripescan.modeling.mesh_export import write_model_mesh
from stripescan.report.replay_report import modelling_report
from stripescan.triangulation.occupancy import Occupancy
from stripescan.triangulation.ply import write_points_ply
from stripescan.triangulation.voxels import VoxelGrid
from stripescan.utils.staged_folders import put_in_place, remove_stale, staging_folder
from stripescan.utils.yaml_text import write_yaml
from stripescan.workflows.obstacle_models import Modelling, model_voxels
from stripescan.workflows.session_triangulation import (
    StripePoints,
    session_calibration,
    triangulate_session,
)

MODEL_YAML = "model.yaml"


@dataclass(frozen=True, eq=False)
class SweepModel:
    """The model after one sweep: ``voxels`` occupied, ``freed`` forgotten by this sweep's
    evidence (seen empty since their points came), the modelling (per node count), the
    seconds the update took, and the sweep's own world points."""

    sweep: int
    voxels: int
    freed: int
    modelling: Modelling
    seconds: float
    points: StripePoints

    def objects(self) -> dict[int, int]:
        """The number of objects per requested node count (0 where none was modelled)."""
        return {
            run.n_nodes: 0 if run.model is None else len(run.model.obstacles)
            for run in self.modelling.runs
        }


class LiveModel:
    """The growing model of the session at ``session`` (see the module docstring), with the
    replay configuration ``config`` and the known structure ``cad`` (None: every voxel is an
    obstacle voxel); ``sweeps`` is how many sweeps the scan plans, which sets each one's share
    of the GNG's signals."""

    def __init__(
        self,
        session: str | Path,
        config: ReplayConfig,
        *,
        cad: CadModel | None,
        sweeps: int,
    ) -> None:
        if sweeps < 1:
            raise ValueError(f"live model: sweeps: expected a whole number >= 1, got {sweeps}")
        self.session = Path(session)
        self.config = config
        self.cad = cad
        settings = config.triangulation
        self.grid = VoxelGrid(settings.lattice, settings.bounds_mm)
        self.occupancy = Occupancy(settings.lattice)
        self.networks = {
            n: GrowingNeuralGas(n, random_state=config.model.seed, **config.gng)
            for n in config.model.nodes
        }
        self._fit_signals = {n: network.fit_signals() for n, network in self.networks.items()}
        self.updates = 0
        self.sweeps = sweeps
        self.latest: SweepModel | None = None

    def update(self, sweep: int) -> SweepModel:
        """Take in sweep ``sweep`` (written to the session already), remodel, and write the
        model into ``SESSION/model/``."""
        started = time.perf_counter()
        reader = SessionReader(self.session)
        settings = self.config.triangulation
        points = triangulate_session(
            reader, settings, rig=session_calibration(reader), sweeps=[sweep]
        ).points
        freed = take_in(self.occupancy, self.grid, points, self.grid.inside(points.points_mm))
        voxels = self.grid.voxels(min_hits=self.config.voxels.min_hits)
        self.updates += 1
        for network in self.networks.values():
            network.set_params(n_signals=self._signals(network))
        modelling = model_voxels(
            voxels.centroid_mm,
            self.cad,
            self.config,
            voxel_mm=settings.lattice.voxel_mm,
            free_space=self.occupancy,
            networks=self.networks,
        )
        self.latest = SweepModel(
            sweep, len(voxels), freed, modelling, time.perf_counter() - started, points
        )
        self._write(voxels.hits)
        return self.latest

    def _signals(self, network: GrowingNeuralGas) -> int:
        """This update's signals for ``network``: an equal share of the growth a fit runs
        (λ per node inserted), and with the last planned sweep the settling a fit does after
        its growth (the rest of its signals), so that the model after the planned sweeps has
        had a fit's signals, its last ones on all the data."""
        growth = network.insertion_interval * (network.max_nodes - 2)
        share = math.ceil(growth / self.sweeps)
        settle = max(self._fit_signals[network.max_nodes] - growth, 0)
        return share + (settle if self.updates == self.sweeps else 0)

    def _write(self, hits: np.ndarray) -> None:
        """Replace SESSION/model/ with the latest model, whole."""
        latest = self.latest
        assert latest is not None
        out = self.session / MODEL_DIR
        remove_stale(out)
        staging = staging_folder(out)
        modelling = latest.modelling
        if len(modelling.points_mm):
            write_points_ply(staging / "voxels.ply", modelling.points_mm, {"hits": hits})
        obstacle = np.flatnonzero(modelling.obstacle)
        if len(obstacle):
            write_points_ply(
                staging / "obstacles.ply",
                modelling.points_mm[obstacle],
                {"cluster": modelling.obstacle_clusters().astype(np.int32)},
            )
        for run in modelling.runs:
            if run.model is not None:
                model = run.model
                write_model_mesh(
                    staging / f"model-{run.n_nodes}.ply",
                    model.nodes_mm,
                    model.triangles,
                    model.cluster,
                    model.edges,
                )
        report = {
            "sweep": latest.sweep,
            "sweeps_planned": self.sweeps,
            "voxels": latest.voxels,
            "freed_voxels": latest.freed,
            "scans": self.occupancy.scans,
            "seconds": latest.seconds,
        }
        report.update(modelling_report(modelling))
        write_yaml(staging / MODEL_YAML, report)
        put_in_place(staging, out)


def take_in(occupancy: Occupancy, grid: VoxelGrid, points: StripePoints, chosen: np.ndarray) -> int:
    """The ``chosen`` (N,) of ``points`` into the map and the grid, frame by frame (each frame
    one scan, tested against the voxels measured before it); then the grid forgets the voxels
    the map no longer calls occupied. Returns how many it forgot."""
    for seq in np.unique(points.seq[chosen]):
        frame = chosen & (points.seq == seq)
        measured = grid.voxels(min_hits=1) if len(grid) else None
        occupancy.integrate(points.origin_mm[frame], points.points_mm[frame], measured)
        grid.add(points.points_mm[frame])
    held = grid.voxels(min_hits=1)
    return grid.discard(held.ijk[~occupancy.occupied(held.ijk)])
