"""PCL's real point clouds (../shared/data/pcl_clouds, BSD) as a scan would give them: the milk
carton alone, and the mug on its table with the table plane taken away, as voxel centroids."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from stripescan.calibration.laser_planes import fit_plane
from stripescan.config.replay_config import ModelSettings
from stripescan.modeling.density import plane_fit_density
from stripescan.modeling.graph_objects import SpaceEvidence
from stripescan.modeling.obstacles import ObstacleModel, model_obstacles
from stripescan.triangulation.free_space import FreeSpace
from stripescan.triangulation.voxels import Lattice, VoxelGrid
from tests.conftest import SHARED_DATA

PCL = SHARED_DATA / "pcl_clouds"
VOXEL_MM = 5.0  # a carton and a mug are small: 10 mm voxels leave the mug ~250 voxels


@dataclass(frozen=True, eq=False)
class SeenCloud:
    """An object's voxel centroids ``voxels`` (N, 3), those of everything the camera measured
    ``measured`` (M, 3), mm in the camera's frame, and the ``free_space`` its rays crossed
    from the camera at the origin to each measured point."""

    voxels: np.ndarray
    measured: np.ndarray
    free_space: FreeSpace


def milk_voxels() -> np.ndarray:
    """The milk carton's voxel centroids (M, 3), mm, in the Kinect's frame."""
    return _voxels(_read_pcd(PCL / "milk.pcd"))


def mug_voxels() -> np.ndarray:
    """The mug's voxel centroids (M, 3), mm: PCL's cylinder tutorial keeps z in [0, 1.5] m,
    then the table plane (RANSAC, 10 mm) is taken away and what stands up to 300 mm above the
    table on the camera's side is kept."""
    scene, mug = _mug_scene()
    return _voxels(scene[mug])


def milk_seen() -> SeenCloud:
    """The milk carton as the Kinect saw it (the cloud holds the carton alone)."""
    points = _read_pcd(PCL / "milk.pcd")
    return SeenCloud(_voxels(points), _voxels(points), _free_space(points))


def mug_seen() -> SeenCloud:
    """The mug among the table scene as the camera saw it."""
    scene, mug = _mug_scene()
    return SeenCloud(_voxels(scene[mug]), _voxels(scene), _free_space(scene))


def model_seen(cloud: SeenCloud, n_nodes: int, seed: int) -> ObstacleModel:
    """The model of ``cloud`` at ``n_nodes`` with the replay's defaults for its voxels, its
    edges tested against the space the camera saw empty."""
    settings = ModelSettings()
    return model_obstacles(
        cloud.voxels,
        n_nodes,
        density=plane_fit_density(cloud.voxels),
        random_state=seed,
        evidence=SpaceEvidence.of(
            cloud.free_space, cloud.measured, settings.clearance_voxels * VOXEL_MM
        ),
        min_points=math.ceil(settings.min_obstacle_area_mm2 / VOXEL_MM**2),
        covered_mm=VOXEL_MM,
    )


def _mug_scene() -> tuple[np.ndarray, np.ndarray]:
    """The scene's points within 1.5 m (mm) and which of them are the mug's."""
    scene = _read_pcd(PCL / "table_scene_mug_stereo_textured.pcd")
    scene = scene[(scene[:, 2] >= 0) & (scene[:, 2] <= 1500)]
    normal, offset, table = fit_plane(scene, threshold_mm=10.0, iterations=300, seed=0)
    height = -np.sign(offset) * (scene @ normal - offset)  # the camera, at 0, sees the top
    return scene, ~table & (height > 0) & (height < 300)


def _free_space(points: np.ndarray) -> FreeSpace:
    return FreeSpace.carve(np.zeros_like(points), points, Lattice(VOXEL_MM))


def _voxels(points: np.ndarray) -> np.ndarray:
    grid = VoxelGrid(Lattice(VOXEL_MM), bounds_mm=None)
    grid.add(points)
    return grid.voxels().centroid_mm


def _read_pcd(path) -> np.ndarray:
    """The finite points of a PCD file, metres → mm."""
    points = np.asarray(o3d.io.read_point_cloud(str(path)).points) * 1000.0
    return points[np.all(np.isfinite(points), axis=1)]
