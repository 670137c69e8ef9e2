"""The calibration routine's steps by name, in the order it runs them (each step's work is in
:mod:`stripescan.workflows.calibration_routine`; the names alone serve a command line)."""

STEP_NAMES = ("intrinsics", "stereo", "lasers", "handeye")
