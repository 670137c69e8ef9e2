"""stripescan: cameras: the interface and one module per backend."""
