"""stripescan: configuration files: rig files, replay configurations and scenes."""
