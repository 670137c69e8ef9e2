"""Real sensor clouds (PCL's, ../shared/data): the milk carton alone, and the mug once the
table plane is removed, each come out as one obstacle at the paper's node density (the paper
models ~3,200 voxels with 50-250 nodes; these are ~2,500 and ~1,000 voxels)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from stripescan.config.replay_config import ModelSettings, ReplayConfig
from stripescan.workflows.obstacle_models import model_voxels
from tests.helpers.pcl_clouds import (
    PCL,
    VOXEL_MM,
    milk_seen,
    milk_voxels,
    model_seen,
    mug_seen,
    mug_voxels,
)

pytestmark = pytest.mark.skipif(not PCL.is_dir(), reason=f"needs the PCL clouds in {PCL}")


@pytest.mark.parametrize(
    ("cloud", "nodes"), [(milk_voxels, (50, 100, 250)), (mug_voxels, (50, 100))]
)
def test_a_real_object_is_one_obstacle(cloud, nodes):
    voxels = cloud()
    config = replace(ReplayConfig(), model=replace(ModelSettings(), nodes=nodes))
    for run in model_voxels(voxels, None, config, voxel_mm=VOXEL_MM).runs:
        assert len(run.model.obstacles) == 1, run.n_nodes
        assert run.model.obstacles[0].n_points > 0.95 * len(voxels)
        # Measured (5 mm voxels): the paper's measure, to the patch's triangles, 1.0-3.4 mm;
        # point to mesh 1.0-5.9 mm; 69-98 % of the voxels within one voxel of the mesh, the
        # least for the mug at 50 nodes.
        assert run.model.error.paper_mean_mm < 4.0
        assert run.model.error.strict_mean_mm < 8.0
        assert run.model.error.coverage > 0.65


@pytest.mark.parametrize("seen", [milk_seen, mug_seen])
@pytest.mark.parametrize("nodes", [50, 100, 150, 200, 250])
def test_a_real_object_stays_one_object_from_the_graph_alone(seen, nodes):
    """The objects are the GNG's components, its edges tested against the space the camera
    (at the origin) saw empty. Measured on 8 seeds: one object at every node count for both;
    without the seam joins the mug's handle comes apart at 200 and 250 nodes (seeds 0 and 3)."""
    cloud = seen()
    for seed in range(4):
        model = model_seen(cloud, nodes, seed)
        assert len(model.obstacles) == 1, seed
        assert model.obstacles[0].n_points > 0.95 * len(cloud.voxels), seed


def test_the_mug_is_a_cylinder_of_pcls_radius():
    """PCL's cylinder segmentation of this mug finds a radius of 39.6 mm; measured here 40.3
    mm at 100 nodes, a cylinder residual of 9.4 mm (the handle) against 10.2 for a box."""
    config = replace(ReplayConfig(), model=replace(ModelSettings(), nodes=(100,)))
    (run,) = model_voxels(mug_voxels(), None, config, voxel_mm=VOXEL_MM).runs
    (mug,) = run.model.obstacles
    assert mug.primitive.kind == "cylinder"
    assert mug.primitive.radius_mm == pytest.approx(39.6, abs=3.0)
