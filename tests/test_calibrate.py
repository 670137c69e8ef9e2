"""The calibration routine end to end on the bundled calibration session, against its truth."""

from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from stripescan.calibration.camera_info import read_camera_info, read_rectification
from stripescan.calibration.rig_calibration import load_rig_calibration, save_rig_calibration
from stripescan.calibration.targets import load_board
from stripescan.cli import main
from stripescan.config.scene import load_scene
from stripescan.drivers.emulator.board_emulator import BoardEmulator
from stripescan.drivers.session import SessionReader
from stripescan.simulator.record import simulate
from stripescan.workflows.calibration_gates import GateLimits, load_gate_limits
from stripescan.workflows.calibration_output import file_run, run_outcome
from stripescan.workflows.calibration_routine import (
    CalibrationData,
    calibrate,
)
from stripescan.workflows.session_triangulation import triangulate_session
from tests.conftest import ROOT, SESSIONS, SHARED_DATA
from tests.helpers.fabscan import FABSCAN

SESSION = SESSIONS / "calibration"
BOARD = ROOT / "fixtures" / "boards" / "calibration-chessboard.yaml"
TRUTH = SESSION / "calibration" / "rig.yaml"


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    out = tmp_path_factory.mktemp("rig")
    status = main(["calibrate", "all", "--session", str(SESSION), "--board", str(BOARD),
                   "--out", str(out), "--quiet"])  # fmt: skip
    assert status == 0
    return load_rig_calibration(out / "rig.yaml"), out


def test_intrinsics_are_within_the_bounds(calibrated):
    """Measured: focal length -0.034 % (cam0) and -0.014 % (cam1), principal point within
    0.21 px."""
    rig, out = calibrated
    for true, found in zip(load_rig_calibration(TRUTH).cameras, rig.cameras, strict=True):
        assert np.allclose(np.diag(found.K)[:2] / np.diag(true.K)[:2], 1.0, atol=0.002)
        assert np.allclose(found.K[:2, 2], true.K[:2, 2], atol=1.0)
        assert read_camera_info(out / f"{found.name}.yaml").K == pytest.approx(found.K)


def test_laser_planes_are_within_the_bounds(calibrated):
    """Measured: normals within 0.025°, offsets within 0.09 mm."""
    rig, _ = calibrated
    for true, found in zip(load_rig_calibration(TRUTH).lasers, rig.lasers, strict=True):
        assert found.id == true.id
        sign = np.sign(true.normal @ found.normal)
        angle = np.degrees(np.arccos(min(1.0, abs(true.normal @ found.normal))))
        assert angle < 0.05
        assert abs(sign * found.offset_mm - true.offset_mm) < 0.1


def test_stereo_and_hand_eye_are_within_the_bounds(calibrated):
    """Measured: cam1's pose 0.043° and 0.05 mm off; hand–eye 0.018° and 0.16 mm; the camera
    files carry the pair's rectification with the baseline found."""
    rig, out = calibrated
    baseline = np.linalg.norm((np.linalg.inv(rig.T_sensor_cam[0]) @ rig.T_sensor_cam[1])[:3, 3])
    assert read_rectification(out / "cam1.yaml").baseline_mm == pytest.approx(baseline)
    assert read_rectification(out / "cam0.yaml").baseline_mm == 0.0
    truth = load_rig_calibration(TRUTH)
    for true_T, found_T, degrees, mm in (
        (truth.T_sensor_cam[1], rig.T_sensor_cam[1], 0.1, 0.5),
        (truth.T_flange_sensor, rig.T_flange_sensor, 0.1, 0.5),
    ):
        error = np.linalg.inv(true_T) @ found_T
        assert np.degrees(Rotation.from_matrix(error[:3, :3]).magnitude()) < degrees
        assert np.linalg.norm(true_T[:3, 3] - found_T[:3, 3]) < mm


def test_a_failed_gate_writes_nothing(tmp_path, capsys):
    data = CalibrationData.open(SessionReader(SESSION), load_board(BOARD))
    run = calibrate(
        data, load_rig_calibration(TRUTH), ("intrinsics",), GateLimits(intrinsics_rms_px=0.01)
    )
    assert not run.passed
    assert "FAIL" in run.table() and "cam0 reprojection RMS" in run.table()

    def write(folder):
        raise AssertionError("a failed run is not written")

    filed = file_run(tmp_path / "rig", run_outcome(run, data, ("intrinsics",)), write, [])
    assert filed.written == () and filed.history is None
    assert [p.name for p in (tmp_path / "rig").iterdir()] == ["reports"]


def test_a_bad_board_file_is_a_clear_error(tmp_path, capsys):
    board = tmp_path / "board.yaml"
    board.write_text("kind: chessboard\ninner_corners: [12]\nsquare_mm: 28\n")
    status = main(["calibrate", "intrinsics", "--session", str(SESSION), "--board", str(board),
                   "--out", str(tmp_path / "rig")])  # fmt: skip
    assert status == 2
    assert str(board) in capsys.readouterr().err
    assert not (tmp_path / "rig").exists()


@pytest.mark.skipif(
    not (SHARED_DATA / "opencv_stereo").is_dir(), reason="needs ../shared/data/opencv_stereo"
)
def test_intrinsics_from_an_image_folder_write_a_camera_info(tmp_path, capsys):
    images = tmp_path / "left"
    images.mkdir()
    for path in sorted((SHARED_DATA / "opencv_stereo").glob("left*.jpg")):
        shutil.copy(path, images)
    status = main(["calibrate", "intrinsics", "--images", str(images), "--camera", "left",
                   "--board", str(ROOT / "fixtures" / "boards" / "opencv-chessboard.yaml"),
                   "--out", str(tmp_path / "rig"), "--fix-aspect-ratio"])  # fmt: skip
    assert status == 0
    out = capsys.readouterr().out
    assert "outlier views dropped: left02.jpg" in out  # OpenCV's own worst view, 1.18 px
    camera = read_camera_info(tmp_path / "rig" / "left.yaml")
    assert camera.K[0, 0] == pytest.approx(camera.K[1, 1])
    assert camera.K[0, 0] == pytest.approx(535.9, abs=10.0)


def test_capture_through_the_drivers_then_calibrate(tmp_path, capsys):
    """``--capture`` records the session through the rig's devices first: here cameras that
    play the bundled calibration session back, and the emulated laser board."""
    rig = yaml.safe_load((ROOT / "fixtures" / "rigs" / "fig10-playback.yaml").read_text())
    rig["calibration"] = str(TRUTH)
    for camera in rig["cameras"]:
        camera["session"] = str(SESSION)
    rig["poses"]["session"] = str(SESSION)
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(rig))
    out = tmp_path / "rig"
    with BoardEmulator() as emulator:
        status = main(["calibrate", "all", "--capture", str(tmp_path / "rig.yaml"),
                       "--laser-port", emulator.device, "--board", str(BOARD),
                       "--out", str(out), "--quiet"])  # fmt: skip
        assert emulator.mask == 0
    assert status == 0
    assert "captured 64 frames in 8 sweeps" in capsys.readouterr().out
    assert SessionReader(out / "capture").complete
    assert load_rig_calibration(out / "rig.yaml").cameras[0].K[0, 0] == pytest.approx(
        load_rig_calibration(TRUTH).cameras[0].K[0, 0], rel=0.002
    )


def test_the_lasers_step_proposes_regions_that_keep_every_scan_point(
    short_session, tmp_path, capsys
):
    """Proposed from the calibration session's stripes (depths 1.5 times nearer and farther),
    each laser's region covers about a third of each image, and a scan of the Fig. 10 scene
    triangulates to the same points inside them as without them."""
    out = tmp_path / "rig"
    status = main(["calibrate", "lasers", "--session", str(SESSION), "--board", str(BOARD),
                   "--rig", str(TRUTH), "--out", str(out), "--propose-regions", "1.5",
                   "--quiet"])  # fmt: skip
    assert status == 0
    assert "laser 0 region in cam0: proposed for depths" in capsys.readouterr().out
    proposed = load_rig_calibration(out / "rig.yaml")
    for laser in proposed.lasers:
        assert set(laser.regions) == {"cam0", "cam1"}
        for region in laser.regions.values():
            assert 0.2 < region.mask(480, 640).mean() < 0.5
    session = tmp_path / "scan"
    shutil.copytree(short_session, session)
    rig_file = session / "calibration" / "rig.yaml"
    scanned = load_rig_calibration(rig_file)
    with_regions = replace(
        scanned,
        lasers=tuple(
            replace(laser, regions=new.regions)
            for laser, new in zip(scanned.lasers, proposed.lasers, strict=True)
        ),
    )
    before = triangulate_session(session)
    save_rig_calibration(with_regions, rig_file)
    after = triangulate_session(session)
    assert len(before.points) > 5000
    np.testing.assert_array_equal(after.points.points_mm, before.points.points_mm)
    assert main(["calibrate", "lasers", "--session", str(SESSION), "--board", str(BOARD),
                 "--rig", str(TRUTH), "--out", str(tmp_path / "x"), "--propose-regions",
                 "0.5"]) == 2  # fmt: skip
    assert "at least 1" in capsys.readouterr().err
    # calibrated again without proposing, the lasers keep the regions of the rig in force
    again = tmp_path / "again"
    assert main(["calibrate", "lasers", "--session", str(SESSION), "--board", str(BOARD),
                 "--rig", str(out / "rig.yaml"), "--out", str(again), "--quiet"]) == 0  # fmt: skip
    kept = load_rig_calibration(again / "rig.yaml").lasers[1].regions["cam1"]
    np.testing.assert_array_equal(kept.vertices_px, proposed.lasers[1].regions["cam1"].vertices_px)


# --- gates, reports, history --------------------------------------------------------------------


def test_print_gates_writes_every_default_with_its_reason(tmp_path, capsys):
    assert main(["calibrate", "--print-gates"]) == 0
    text = capsys.readouterr().out
    (tmp_path / "gates.yaml").write_text(text)
    assert load_gate_limits(tmp_path / "gates.yaml") == GateLimits()
    assert "# corner reprojection RMS of one camera" in text and "handeye_mm: 6" in text


def test_pixel_gates_scale_with_the_image():
    limits = GateLimits()
    assert limits.px("intrinsics_rms_px", 640, 480) == pytest.approx(0.5)
    assert limits.px("intrinsics_rms_px", 1640, 1232) == pytest.approx(1.282, abs=1e-3)


def test_a_failed_gate_writes_a_report_and_nothing_else_unless_accepted(tmp_path, capsys):
    gates = tmp_path / "gates.yaml"
    gates.write_text("format_version: 1\nintrinsics_rms_px: 0.01\n")
    out = tmp_path / "rig"
    args = ["calibrate", "intrinsics", "--session", str(SESSION), "--board", str(BOARD),
            "--rig", str(TRUTH), "--out", str(out), "--gates", str(gates), "--quiet"]  # fmt: skip
    assert main(args) == 1
    printed = capsys.readouterr()
    assert "cam0: 640 x 480 px, fx 5" in printed.out  # what was found, though it failed
    assert "FAIL" in printed.out and "nothing was written" in printed.err
    (report,) = (out / "reports").iterdir()
    assert sorted(p.name for p in out.iterdir()) == ["reports"]
    content = yaml.safe_load((report / "report.yaml").read_text())
    assert content["passed"] is False and content["written"] == []
    assert {g["quantity"]: g["passed"] for g in content["gates"]}["cam0 reprojection RMS"] is False
    assert sorted(p.name for p in report.iterdir()) == [
        "coverage-cam0.png", "coverage-cam1.png", "report.md", "report.yaml", "residuals.png",
    ]  # fmt: skip
    assert "A gate failed: nothing was written" in (report / "report.md").read_text()
    assert main([*args, "--accept"]) == 0
    assert (out / "rig.yaml").is_file() and (out / "cam0.yaml").is_file()
    reports = sorted((out / "reports").iterdir())
    accepted = yaml.safe_load((reports[-1] / "report.yaml").read_text())
    assert accepted["accepted"] is True and len(accepted["written"]) == 3


def test_a_new_rig_keeps_the_one_it_replaces_in_history(tmp_path, capsys):
    out = tmp_path / "rig"
    args = ["calibrate", "lasers", "--session", str(SESSION), "--board", str(BOARD),
            "--out", str(out), "--quiet"]  # fmt: skip
    assert main([*args, "--rig", str(TRUTH)]) == 0
    first = {name: (out / name).read_bytes() for name in ("rig.yaml", "cam0.yaml", "cam1.yaml")}
    capsys.readouterr()
    assert main(args) == 0  # from RIG_DIR/rig.yaml, now in force
    assert "the files replaced are in" in capsys.readouterr().out
    (history,) = (out / "history").iterdir()
    assert {name: (history / name).read_bytes() for name in first} == first


def test_a_camera_name_is_a_plain_name(tmp_path, capsys):
    status = main(["calibrate", "intrinsics", "--images", str(tmp_path), "--camera", "../cam0",
                   "--board", str(BOARD), "--out", str(tmp_path / "rig")])  # fmt: skip
    assert status == 2 and "--camera" in capsys.readouterr().err
    assert not (tmp_path / "rig").exists()


@pytest.mark.skipif(not FABSCAN.is_dir(), reason="real FabScanPi frames not found")
def test_a_real_1640_by_1232_camera_passes_the_default_gates(tmp_path, capsys):
    """The FabScanPi's 17 chessboard views: 0.77 px RMS, a good figure at that resolution,
    against a limit of 1.28 px there (0.5 px at 640 x 480); the focal lengths within 0.2 % of
    the scanner's own calibration (fx 1319.60, fy 1322.35 for its turned frames, so fy and fx
    of the frames as stored)."""
    board = tmp_path / "board.yaml"
    board.write_text("kind: chessboard\ninner_corners: [10, 8]\nsquare_mm: 7\n")
    status = main(["calibrate", "intrinsics", "--images", str(FABSCAN / "images"), "--camera",
                   "fabscan", "--board", str(board), "--out", str(tmp_path / "rig")])  # fmt: skip
    assert status == 0, capsys.readouterr()
    camera = read_camera_info(tmp_path / "rig" / "fabscan.yaml")
    assert camera.K[1, 1] == pytest.approx(1319.60, rel=0.002)
    assert camera.K[0, 0] == pytest.approx(1322.35, rel=0.002)


@pytest.fixture(scope="module")
def fisheye_session(tmp_path_factory):
    """The bundled calibration scene shot through two equidistant (fisheye) lenses."""
    folder = tmp_path_factory.mktemp("fisheye")
    scene = yaml.safe_load((SESSION / "truth" / "scene.yaml").read_text())
    scene["rig"] = {
        "cameras": [
            {"name": name, "position_mm": [x, 0, 0], "look_at_mm": [0, 0, 700],
             "distortion_model": "equidistant", "distortion": dist}
            for name, x, dist in (("cam0", -120, [0.04, -0.01, 0.005, -0.001]),
                                  ("cam1", 120, [0.03, -0.008, 0.004, -0.001]))
        ]
    }  # fmt: skip
    (folder / "scene.yaml").write_text(yaml.safe_dump(scene))
    simulate(load_scene(folder / "scene.yaml"), folder / "session")
    return folder / "session"


def test_fisheye_cameras_calibrate_end_to_end(fisheye_session, tmp_path, capsys):
    """A first rig file of plumb_bob cameras, lenses told equidistant on the command line.
    Measured: fx within 0.05 %, principal point within 0.63 px (the fisheye model's higher
    terms are loosely held by a board that covers 40 % of the image), 0.04 px RMS; cam1 0.08°
    and 0.05 mm off; rectified rows 0.03 px apart."""
    out = tmp_path / "rig"
    status = main(["calibrate", "all", "--session", str(fisheye_session), "--board", str(BOARD),
                   "--rig", str(TRUTH), "--distortion-model", "equidistant", "--out", str(out),
                   "--quiet"])  # fmt: skip
    printed = capsys.readouterr().out
    assert status == 0, printed
    assert "stereo rectified row error" in printed
    truth = load_rig_calibration(fisheye_session / "calibration" / "rig.yaml")
    rig = load_rig_calibration(out / "rig.yaml")
    for true, found in zip(truth.cameras, rig.cameras, strict=True):
        assert found.distortion_model == "equidistant"
        assert np.allclose(np.diag(found.K)[:2] / np.diag(true.K)[:2], 1.0, atol=0.002)
        assert np.allclose(found.K[:2, 2], true.K[:2, 2], atol=1.0)
    error = np.linalg.inv(truth.T_sensor_cam[1]) @ rig.T_sensor_cam[1]
    assert np.degrees(Rotation.from_matrix(error[:3, :3]).magnitude()) < 0.15
    assert np.linalg.norm(error[:3, 3]) < 0.5
    assert read_rectification(out / "cam1.yaml").baseline_mm == pytest.approx(240.0, abs=0.5)
