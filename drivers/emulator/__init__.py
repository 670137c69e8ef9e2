"""stripescan: the laser board's firmware emulator on a pseudo-terminal, a firmware per dialect."""
