"""The real FabScanPi turntable scan (../shared/data/fabscanpi_scan), imported with
``stripescan import fabscanpi`` and triangulated per method with the defaults and the imported
laser regions, beside the data set's plain reference pipeline measured in the same run.

Per method: the data set's check (each laser's points more than 3 mm above the turntable,
inside its cylinder: the median and 90th percentile of their nearest-neighbour distance to the
other laser's cloud, and how many), the lines kept and rejected by reason, and the stripe
extraction's frames per second on the scan's 1232 × 1640 colour frames (the median of three
passes over 20 frames, one core) against the reference's per-frame blur and centre of mass,
vectorised in numpy (``tests.helpers.fabscan.reference_centres``), on the same frames.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from benchmarks.figures import Figure
from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.config.replay_config import TriangulationSettings
from stripescan.drivers.session import SessionReader
from stripescan.interop.fabscanpi import import_fabscanpi
from stripescan.triangulation.rig_stripes import RigStripes
from stripescan.triangulation.stripes import METHODS, StripeSettings
from stripescan.workflows.session_triangulation import triangulate_session
from tests.helpers.fabscan import (
    FABSCAN_SCAN,
    cross_laser_agreement,
    reference_centres,
    reference_scan_points,
)

SPEED_FRAMES = 20
PASSES = 3


def _extractor(stripes: RigStripes) -> Callable[[np.ndarray, int], object]:
    """``extract(image, laser)`` of the imported session's one camera, no ambient frames."""
    return lambda image, laser: stripes.extract(image, None, "cam0", laser)


def _median_fps(extract: Callable[[np.ndarray, int], object], frames: list) -> float:
    """Frames per second of ``extract(image, laser)`` over ``frames``: the median of passes."""
    extract(*frames[0])  # warm-up: compiled kernels, masks drawn once
    times = []
    for _ in range(PASSES):
        started = time.perf_counter()
        for image, laser in frames:
            extract(image, laser)
        times.append(time.perf_counter() - started)
    return len(frames) / statistics.median(times)


def run() -> list[Figure]:
    if not FABSCAN_SCAN.is_dir():
        return []
    reference = cross_laser_agreement(*reference_scan_points())
    figures = []
    with tempfile.TemporaryDirectory() as folder:
        session = Path(folder) / "session"
        import_fabscanpi(FABSCAN_SCAN, FABSCAN_SCAN / "config.json", session)
        reader = SessionReader(session)
        rig = load_rig_calibration(reader.calibration_dir / "rig.yaml")
        step = max(1, len(reader.frames) // SPEED_FRAMES)
        frames = [(reader.read_image(f), f.laser) for f in reader.frames[::step]][:SPEED_FRAMES]
        cv2.setNumThreads(1)
        reference_fps = _median_fps(reference_centres, frames)
        for method in METHODS:
            settings = TriangulationSettings(stripes=StripeSettings(method=method))
            result = triangulate_session(reader, settings)
            points, laser = result.points.points_mm, result.points.laser
            ours = cross_laser_agreement(points[laser == 0], points[laser == 1])
            name = f"fabscan_scan_{method}"
            for key in ("median_0_to_1", "median_1_to_0", "p90_0_to_1", "p90_1_to_0"):
                figures.append(Figure(f"{name}_{key}", ours[key], "mm", reference[key]))
            for key in ("points_0", "points_1"):
                figures.append(Figure(f"{name}_{key}", ours[key], "points", reference[key], True))
            figures.append(Figure(f"{name}_lines_kept", len(result.points), "lines"))
            for cause, count in sorted(result.rejected.items()):
                figures.append(Figure(f"{name}_rejected_{cause.replace(' ', '_')}", count, "lines"))
            fps = _median_fps(_extractor(RigStripes(rig, settings.stripes)), frames)
            figures.append(Figure(f"{name}_stripes_fps", fps, "frames/s", reference_fps, True))
    return figures


if __name__ == "__main__":
    for figure in run():
        print(figure.line())
