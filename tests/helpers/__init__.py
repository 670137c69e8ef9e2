"""Helpers the tests (and the benchmarks) share, one place for each: simulated sessions and
their truth, synthetic and real stripe images and their scores, calibration views, real point
clouds, point sets, edits of YAML files and reports."""
