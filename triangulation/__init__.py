"""stripescan.triangulation: sub-pixel stripe centres, rays to laser planes, the two cameras'
cross-check, the voxel grid and PLY point files."""
