"""The model that grows sweep by sweep: on a static scene, after the last planned sweep it is the
replay's model within the spread of the replay's seeds, and it is in the session as it grows."""

from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest
import yaml

from stripescan.config.replay_config import ReplayConfig
from stripescan.triangulation.ply import read_ply_fields
from stripescan.workflows.live_model import MODEL_DIR, MODEL_YAML, LiveModel
from stripescan.workflows.obstacle_models import load_cad, model_voxels
from stripescan.workflows.session_triangulation import triangulate_session
from tests.conftest import SCENES, SESSIONS

NODES = (50, 250)
CONFIG = replace(ReplayConfig(), model=replace(ReplayConfig().model, nodes=NODES))
REPLAY_SEEDS = range(8)


@pytest.fixture(scope="module")
def grown(tmp_path_factory):
    """The live model of a copy of the Fig. 10 session, taken in sweep by sweep, and what it
    wrote after the first sweep."""
    session = tmp_path_factory.mktemp("live") / "fig10"
    shutil.copytree(SESSIONS / "fig10", session)
    sweeps = len(list((session / "cam0").iterdir())) // 4
    live = LiveModel(session, CONFIG, cad=load_cad(SCENES / "fig10.yaml"), sweeps=sweeps)
    first = live.update(0)
    written_first = yaml.safe_load((session / MODEL_DIR / MODEL_YAML).read_text())
    for sweep in range(1, sweeps):
        last = live.update(sweep)
    return session, first, written_first, last


def test_the_model_grows_and_is_written_into_the_session_after_every_sweep(grown):
    session, first, written_first, last = grown
    assert written_first["sweep"] == 0 and written_first["voxels"] == first.voxels
    assert last.voxels > 10 * first.voxels
    written = yaml.safe_load((session / MODEL_DIR / MODEL_YAML).read_text())
    assert written["sweep"] == last.sweep == 22
    assert [m["requested_nodes"] for m in written["models"]] == list(NODES)
    for model in written["models"]:
        mesh, _ = read_ply_fields(session / MODEL_DIR / f"model-{model['requested_nodes']}.ply")
        assert len(mesh) == model["n_nodes"] > 0.95 * model["requested_nodes"]
    obstacles, fields = read_ply_fields(session / MODEL_DIR / "obstacles.ply")
    assert len(obstacles) == written["cad"]["kept"]
    assert set(fields["cluster"]) - {-1} == {0, 1}  # two obstacles; -1: too few points for one


def test_after_the_last_sweep_the_model_is_the_replays_within_its_seeds_spread(grown):
    session, _, _, last = grown
    triangulation = triangulate_session(SESSIONS / "fig10")
    replay_voxels = triangulation.grid.voxels()
    cad = load_cad(SCENES / "fig10.yaml")
    errors = {n: [] for n in NODES}
    for seed in REPLAY_SEEDS:
        config = replace(CONFIG, model=replace(CONFIG.model, seed=seed))
        replayed = model_voxels(
            replay_voxels.centroid_mm,
            cad,
            config,
            voxel_mm=10.0,
            free_space=triangulation.free_space(),
        )
        for run in replayed.runs:
            assert len(run.model.obstacles) == 2
            errors[run.n_nodes].append(run.model.error.paper_mean_mm)
    # The static scene's voxels, but those rays skimming the obstacles' edges passed near.
    assert abs(last.voxels - len(replay_voxels)) < 0.02 * len(replay_voxels)
    for run in last.modelling.runs:
        spread = np.asarray(errors[run.n_nodes])
        assert len(run.model.obstacles) == 2
        low, high = spread.mean() - 3 * spread.std(), spread.mean() + 3 * spread.std()
        assert low <= run.model.error.paper_mean_mm <= high, (run.n_nodes, spread)
