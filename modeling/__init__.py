"""stripescan.modeling: obstacles from voxels — CAD subtraction, the plane-fit density, the Growing
Neural Gas, objects and patches, modelling errors and meshes — over arrays."""
