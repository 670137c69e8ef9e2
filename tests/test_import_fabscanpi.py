"""``stripescan import fabscanpi``: a FabScanPi turntable scan as a session, on a small scan made
here and on the real scan of ../shared/data/fabscanpi_scan, whose two lasers must agree."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.cli import main
from stripescan.config.replay_config import TriangulationSettings
from stripescan.drivers.session import SessionReader
from stripescan.triangulation.lasers_together import laser_order
from stripescan.triangulation.occupancy import Occupancy
from stripescan.triangulation.voxels import Lattice, VoxelGrid
from stripescan.workflows.live_model import take_in
from stripescan.workflows.session_triangulation import triangulate_session
from tests.helpers.fabscan import (
    FABSCAN_SCAN,
    cross_laser_agreement,
    lasers_lit_together,
    needs_fabscan_scan,
    reference_scan_points,
)

# A scanner 300 mm from the turntable's axis, looking at it level, 20 mm above its top.
K = [[60.0, 0.0, 29.5], [0.0, 60.0, 39.5], [0.0, 0.0, 1.0]]  # for the turned 60 x 80 frames
ROTATION = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]  # the table's z is up


def small_config(**camera) -> dict:
    """A config.json of the scanner's shape: its frames turned (transposed, then mirrored)."""
    return {
        "laser": {"color": "R (RGB)"},
        "calibration": {
            "camera_matrix": K,
            "distortion_vector": [0.1, -0.2, 0.0, 0.0, 0.0],
            "laser_planes": [
                {"normal": [0.8, 0.0, 0.6], "distance": 180.0},
                {"normal": [-0.8, 0.0, 0.6], "distance": 180.0},
            ],
            "platform_rotation": ROTATION,
            "platform_translation": [0.0, 20.0, 300.0],
        },
        "camera": {"rotate": "True", "hflip": "True", "vflip": "False", "undistort": "False"}
        | camera,
        "turntable": {"radius": 70, "height": 155},
    }


def small_scan(folder: Path, config: dict | None = None, frames: int = 3) -> tuple[Path, Path]:
    """A scan folder of JPEG frames stored as the scanner stores them (60 × 80, before it
    turns them), ``frames`` per laser, and its config.json."""
    scan = folder / "scan"
    for laser in (0, 1):
        (scan / f"laser{laser}").mkdir(parents=True)
        for k in range(1, 2 * frames, 2):
            stored = np.zeros((60, 80, 3), np.uint8)
            stored[20 + laser, :, 2] = 200  # a red line, vertical once the frame is turned
            cv2.imwrite(str(scan / f"laser{laser}" / f"20210213-230603_{k:03d}.jpg"), stored)
    path = folder / "config.json"
    path.write_text(json.dumps(config or small_config()))
    return scan, path


def test_a_scan_becomes_a_session(tmp_path):
    scan, config = small_scan(tmp_path)
    out = tmp_path / "session"
    assert main(["import", "fabscanpi", str(scan), "--config", str(config), "--out", str(out),
                 "--quiet"]) == 0  # fmt: skip
    reader = SessionReader(out)
    assert reader.complete and reader.source == {
        "importer": "fabscanpi",
        "from": str(scan),
        "lossy": True,
    }
    (camera,) = reader.cameras
    assert (camera.width, camera.height, camera.pixel_format) == (60, 80, "BGR3")
    assert reader.lasers == (0, 1) and len(reader.frames) == 6 and len(reader.sweeps()) == 3
    frame = reader.frames[-1]
    image = reader.read_image(frame)
    # turned: laser 1's stored row 21 is transposed into column 21, then mirrored into 59 - 21
    assert image.shape == (80, 60, 3) and np.all(image[:, :, 2].argmax(axis=1) == 38)
    # frame 5 was taken at 5 × 1.8° of the turntable
    angle = Rotation.from_quat(frame.pose[3:]).as_euler("xyz", degrees=True)
    np.testing.assert_allclose(angle, [0.0, 0.0, 9.0], atol=1e-9)
    assert frame.pose[:3] == (0.0, 0.0, 0.0)

    rig = load_rig_calibration(out / "calibration" / "rig.yaml")
    assert not rig.cameras[0].dist.any()  # the scanner ran without undistortion
    assert [laser.intensity.name for laser in rig.lasers] == ["red", "red"]
    # the hand–eye transform carries the camera onto the turntable: its centre, R^T (0 - t)
    np.testing.assert_allclose(rig.T_flange_sensor[:3, 3], -np.array(ROTATION).T @ [0, 20, 300])
    # both planes hold the turntable's axis, seen at u = 29.5 and, 50 mm up, v = 33.5; the
    # cylinder's foot, 5 mm below the top, at v = 44.5, and the region ends 20 px below that
    for laser in rig.lasers:
        mask = laser.regions["cam0"].mask(80, 60)
        assert mask[33:35, 29:31].all() and mask[64].any() and not mask[70:].any()


def test_an_imported_session_says_where_it_came_from(tmp_path, capsys):
    scan, config = small_scan(tmp_path)
    out = tmp_path / "session"
    assert main(["import", "fabscanpi", str(scan), "--config", str(config), "--out", str(out),
                 "--quiet"]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["info", str(out)]) == 0
    assert f"imported by fabscanpi from {scan}, lossy (JPEG) frames" in capsys.readouterr().out
    main(["replay", str(out), "--out", str(tmp_path / "replay"), "--quiet"])
    report = (tmp_path / "replay" / "report.md").read_text()
    assert f"Imported by fabscanpi from {scan}, through a lossy encoding (JPEG)." in report


def test_an_undistorting_scanner_keeps_its_distortion(tmp_path):
    scan, config = small_scan(tmp_path, small_config(undistort=True))
    out = tmp_path / "session"
    assert main(["import", "fabscanpi", str(scan), "--config", str(config), "--out", str(out),
                 "--quiet"]) == 0  # fmt: skip
    rig = load_rig_calibration(out / "calibration" / "rig.yaml")
    np.testing.assert_array_equal(rig.cameras[0].dist, [0.1, -0.2, 0.0, 0.0, 0.0])


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda c: c["calibration"].pop("platform_rotation"), "calibration.platform_rotation"),
        (lambda c: c["calibration"].update(camera_matrix=[[1, 0], [0, 1]]), "camera_matrix"),
        (lambda c: c["camera"].update(rotate="yes"), "camera.rotate"),
        (lambda c: c["turntable"].update(radius="wide"), "turntable.radius"),
    ],
)
def test_a_bad_config_names_the_file_and_field_and_writes_nothing(tmp_path, edit, field, capsys):
    config = small_config()
    edit(config)
    scan, path = small_scan(tmp_path, config)
    out = tmp_path / "session"
    status = main(["import", "fabscanpi", str(scan), "--config", str(path), "--out", str(out)])
    message = capsys.readouterr().err
    assert status == 2 and "config.json" in message and field in message, message
    assert not out.exists()


def test_a_broken_frame_leaves_nothing_behind(tmp_path, capsys):
    scan, config = small_scan(tmp_path)
    (scan / "laser1" / "20210213-230603_003.jpg").write_bytes(b"not a jpeg")
    out = tmp_path / "session"
    status = main(["import", "fabscanpi", str(scan), "--config", str(config), "--out", str(out),
                   "--quiet"])  # fmt: skip
    assert status == 2 and "_003.jpg: expected a JPEG image" in capsys.readouterr().err
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == ["scan", "config.json"]


def test_an_existing_session_is_not_overwritten(tmp_path, capsys):
    scan, config = small_scan(tmp_path)
    out = tmp_path / "session"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    status = main(["import", "fabscanpi", str(scan), "--config", str(config), "--out", str(out)])
    assert status == 2 and "not an empty folder" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]


def test_a_scan_without_laser_folders_is_refused(tmp_path, capsys):
    _, config = small_scan(tmp_path)
    (tmp_path / "empty").mkdir()
    status = main(["import", "fabscanpi", str(tmp_path / "empty"), "--config", str(config),
                   "--out", str(tmp_path / "session")])  # fmt: skip
    assert status == 2 and "laser0/, laser1/" in capsys.readouterr().err


# --- the real scan ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def real_session(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("fabscan") / "session"
    status = main(["import", "fabscanpi", str(FABSCAN_SCAN), "--config",
                   str(FABSCAN_SCAN / "config.json"), "--out", str(out), "--quiet"])  # fmt: skip
    assert status == 0
    return out


@needs_fabscan_scan
def test_the_real_scans_lasers_agree_better_than_the_reference(real_session):
    """The requirement: triangulated with the defaults and the imported laser regions, each
    laser's points (z > 3 mm, inside the turntable's cylinder) lie at a median nearest-neighbour
    distance of at most 3.0 mm from the other laser's cloud, with at least as many points as
    the data set's plain reference pipeline keeps. Measured: 96,502 and 95,233 points, median
    2.58 and 2.50 mm, p90 6.90 and 6.47 mm; the reference, in the same run, 78,715 and 79,312
    points, median 3.38 and 3.46 mm, p90 7.35 and 6.94 mm (the data set's README: 3.38, 7.36,
    3.46, 6.96 and about 81,000). What is left is mostly the scans themselves: each laser's
    frames are a separate scan, and turning laser 1's by -33° brings its median to 1.8 mm."""
    result = triangulate_session(real_session, TriangulationSettings())
    assert result.clipped > 0.2 * len(result.points)  # measured 30 %: clipped, not dropped
    points, laser = result.points.points_mm, result.points.laser
    ours = cross_laser_agreement(points[laser == 0], points[laser == 1])
    reference = cross_laser_agreement(*reference_scan_points())
    assert ours["median_0_to_1"] <= 3.0 and ours["median_1_to_0"] <= 3.0, ours
    assert ours["points_0"] >= reference["points_0"], (ours, reference)
    assert ours["points_1"] >= reference["points_1"], (ours, reference)
    assert ours["p90_0_to_1"] < reference["p90_0_to_1"], (ours, reference)
    assert ours["p90_1_to_0"] < reference["p90_1_to_0"], (ours, reference)


@needs_fabscan_scan
def test_the_occupancy_of_the_real_scan_keeps_its_surface(real_session):
    """Real stripes (wide, clipped, speckled) seen from 200 turntable positions: each frame one
    scan of the occupancy map, as a live model takes them. A static bust should stay: at the
    default 10 mm voxels, 15 of its 756 voxels (2.0 %) end not occupied (laser 0 alone 1.2 %,
    laser 1 alone 2.8 %), against 48 of 6044 (0.8 %) on the simulated Fig. 10 session. The two
    lasers' scans are misregistered by about 2.5 mm (see above), so each laser's rays pass
    through the other's points; at 2 mm voxels that takes 24 % of them, which is the map
    seeing the two scans disagree."""
    points = triangulate_session(real_session, TriangulationSettings()).points
    lattice = Lattice()
    occupancy = Occupancy(lattice)
    take_in(occupancy, VoxelGrid(lattice, None), points, np.ones(len(points), dtype=bool))
    measured = VoxelGrid.from_points(points.points_mm, lattice, None).voxels()
    lost = np.count_nonzero(~occupancy.occupied(measured.ijk))
    assert lost <= 0.04 * len(measured), (lost, len(measured))


@needs_fabscan_scan
def test_the_real_scan_with_both_lasers_lit_at_once_tells_their_stripes_apart(
    real_session, tmp_path
):
    """Both lasers' real frames lit together (each pixel the brighter of the two): their
    planes cross at the turntable's axis, so the order along a row changes with depth and
    tells nothing; the image regions and the segments along each stripe do. The same check
    as for the lasers one by one, the same bounds. Measured: 82,743 and 92,036 points, median
    2.45 and 2.46 mm, p90 6.78 and 6.76 mm (one by one 96,502 and 95,233, 2.58 and 2.50,
    6.90 and 6.47; the reference 78,715 and 79,312, 3.38 and 3.46, 7.35 and 6.94). Where both
    stripes cross one row's region, a part of what is lit stays ambiguous and is dropped."""
    together = lasers_lit_together(real_session, tmp_path / "together")
    assert laser_order(load_rig_calibration(together / "calibration" / "rig.yaml"), 0) is None
    result = triangulate_session(together, TriangulationSettings())
    assert "order" not in result.labelled and result.labelled["continuity"] > 0
    points, laser = result.points.points_mm, result.points.laser
    ours = cross_laser_agreement(points[laser == 0], points[laser == 1])
    reference = cross_laser_agreement(*reference_scan_points())
    assert ours["median_0_to_1"] <= 3.0 and ours["median_1_to_0"] <= 3.0, ours
    for key in ("points_0", "points_1"):
        assert ours[key] >= reference[key], (ours, reference)
    for key in ("p90_0_to_1", "p90_1_to_0"):
        assert ours[key] < reference[key], (ours, reference)
