"""stripescan.drivers: the hardware edge — cameras, laser boards and their emulator, pose sources,
the sweep, and the recorded session. It imports nothing of ours but stripescan.utils."""
