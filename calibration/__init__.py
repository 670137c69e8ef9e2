"""stripescan: calibration."""
