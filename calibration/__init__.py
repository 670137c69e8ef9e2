"""stripescan.calibration: camera and rig models and their files, and the routines that estimate
them from board detections and stripe centres. It imports nothing of ours but stripescan.utils."""
