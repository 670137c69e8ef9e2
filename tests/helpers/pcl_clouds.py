"""PCL's real point clouds (../shared/data/pcl_clouds, BSD) as a scan would give them: the milk
carton alone, and the mug on its table with the table plane taken away, as voxel centroids."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from stripescan.calibration.laser_planes import fit_plane
from stripescan.triangulation.voxels import Lattice, VoxelGrid
from tests.conftest import SHARED_DATA

PCL = SHARED_DATA / "pcl_clouds"
VOXEL_MM = 5.0  # a carton and a mug are small: 10 mm voxels leave the mug ~250 voxels


def milk_voxels() -> np.ndarray:
    """The milk carton's voxel centroids (M, 3), mm, in the Kinect's frame."""
    return _voxels(_read_pcd(PCL / "milk.pcd"))


def mug_voxels() -> np.ndarray:
    """The mug's voxel centroids (M, 3), mm: PCL's cylinder tutorial keeps z in [0, 1.5] m,
    then the table plane (RANSAC, 10 mm) is taken away and what stands up to 300 mm above the
    table on the camera's side is kept."""
    scene = _read_pcd(PCL / "table_scene_mug_stereo_textured.pcd")
    scene = scene[(scene[:, 2] >= 0) & (scene[:, 2] <= 1500)]
    normal, offset, table = fit_plane(scene, threshold_mm=10.0, iterations=300, seed=0)
    height = -np.sign(offset) * (scene @ normal - offset)  # the camera, at 0, sees the top
    return _voxels(scene[~table & (height > 0) & (height < 300)])


def _voxels(points: np.ndarray) -> np.ndarray:
    grid = VoxelGrid(Lattice(VOXEL_MM), bounds_mm=None)
    grid.add(points)
    return grid.voxels().centroid_mm


def _read_pcd(path) -> np.ndarray:
    """The finite points of a PCD file, metres → mm."""
    points = np.asarray(o3d.io.read_point_cloud(str(path)).points) * 1000.0
    return points[np.all(np.isfinite(points), axis=1)]
