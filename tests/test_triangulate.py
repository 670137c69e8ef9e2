"""The triangulation stage on the bundled Fig. 10 session, scored against the simulator's truth."""

from __future__ import annotations

import numpy as np
import pytest

from stripescan.calibration.planes import Plane
from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.cli import main
from stripescan.drivers.session import SessionReader
from stripescan.simulator.truth_files import match_to_truth, read_true_stripes, read_true_voxels
from stripescan.triangulation.geometry import mm_per_px
from stripescan.triangulation.ply import read_ply_fields
from stripescan.triangulation.voxels import compare_voxels
from stripescan.workflows.session_triangulation import triangulate_session
from tests.conftest import SESSIONS
from tests.helpers.rewritten import rewrite_session

FIG10 = SESSIONS / "fig10"


@pytest.fixture(scope="module")
def fig10():
    return triangulate_session(FIG10)


@pytest.fixture(scope="module")
def truth():
    return read_true_stripes(FIG10 / "truth")


def _errors(result, truth):
    """Per matched point: 3D error (mm), centre error (px), error gain (mm/px), camera, laser."""
    points = result.points
    matched, index = match_to_truth(points.seq, points.laser, points.line, truth)
    rig = load_rig_calibration(FIG10 / "calibration" / "rig.yaml")
    pixels = np.column_stack([points.centre_px, points.line])[matched]
    camera, laser = points.camera[matched], points.laser[matched]
    gain = np.empty(len(pixels))
    for k, _ in enumerate(rig.cameras):
        for plane in rig.lasers:
            here = (camera == k) & (laser == plane.id)
            seen = Plane.of(plane, rig.T_sensor_cam[k])
            gain[here] = mm_per_px(pixels[here], rig.cameras[k], seen, "vertical")
    error_mm = np.linalg.norm(points.points_mm[matched] - truth.points_mm[index], axis=1)
    error_px = points.centre_px[matched] - truth.col[index]
    return error_mm, error_px, gain, camera, laser


def test_points_are_where_the_truth_is_up_to_the_centre_error(fig10, truth):
    """The calibration is exact here, so a point's 3D error is its centre's error times the
    geometry's gain (mm/px, about 7 at 700 mm): any slip in the camera → sensor → flange →
    world chain would show as millimetres on centres that are right to a tenth of a pixel.
    Measured: median 3D error 0.06-0.10 mm per camera and laser."""
    error_mm, error_px, gain, camera, laser = _errors(fig10, truth)
    assert len(error_mm) > 50_000
    good = (np.abs(error_px) <= 0.3) & np.isfinite(gain)
    assert (
        np.sqrt(np.mean(error_mm[good] ** 2))
        <= 1.05 * np.sqrt(np.mean((gain * error_px)[good] ** 2)) + 0.01
    )
    assert np.median(error_mm) < 0.2
    for k in (0, 1):
        for plane in (0, 1, 2):
            here = (camera == k) & (laser == plane)
            assert np.median(error_mm[here]) < 0.3, (k, plane)


def test_voxels_match_the_true_voxels(fig10):
    """Measured IoU 0.906 (precision 0.957, recall 0.944) against the 6,126 true voxels, and
    0.905-0.907 on the scene rendered with two other noise seeds: the misses are voxels
    holding one or two true points, on faint or grazing stripes."""
    score = compare_voxels(fig10.grid.voxels().ijk, read_true_voxels(FIG10 / "truth"))
    assert score.precision > 0.95 and score.recall > 0.935 and score.iou >= 0.9


def test_the_cameras_mostly_confirm_each_other(fig10):
    contradicted = fig10.rejected["contradicted by the other camera"]
    assert fig10.confirmed > 10 * fig10.seen_once
    assert contradicted < 0.03 * (fig10.confirmed + fig10.seen_once)


def test_triangulate_command_writes_the_two_ply_files(tmp_path, capsys):
    out = tmp_path / "tri"
    assert main(["triangulate", str(FIG10), "--out", str(out), "--quiet"]) == 0
    summary = capsys.readouterr().out
    assert "184 frames" in summary and "rejected, no peak" in summary
    points, fields = read_ply_fields(out / "points.ply")
    assert set(fields) == {"camera", "laser", "sweep"} and len(points) > 50_000
    assert set(np.unique(fields["laser"])) == {0, 1, 2}
    centroids, voxel_fields = read_ply_fields(out / "voxels.ply")
    assert voxel_fields["hits"].sum() <= len(points) and len(centroids) > 5_000
    before = (out / "points.ply").read_bytes()
    assert main(["triangulate", str(FIG10), "--out", str(out), "--quiet"]) == 2
    assert "give --force" in capsys.readouterr().err
    assert (out / "points.ply").read_bytes() == before


def test_triangulate_takes_the_replay_configuration(short_session, tmp_path, capsys):
    """The same file and keys as replay; the command's own options override it."""
    config = tmp_path / "replay.yaml"
    config.write_text(
        "triangulation: {stripes: {method: com}, lattice: {voxel_mm: 20}}\nvoxels: {min_hits: 3}\n"
    )
    assert main(["triangulate", str(short_session), "--out", str(tmp_path / "a"), "--config",
                 str(config), "--quiet"]) == 0  # fmt: skip
    assert "voxels of 20 mm with >= 3 hits" in capsys.readouterr().out
    assert main(["triangulate", str(short_session), "--out", str(tmp_path / "b"), "--config",
                 str(config), "--min-hits", "1", "--voxel-mm", "10", "--quiet"]) == 0  # fmt: skip
    assert "voxels of 10 mm with >= 1 hits" in capsys.readouterr().out
    config.write_text("triangulation: {stripes: {method: parabola}}\n")
    assert main(["triangulate", str(short_session), "--out", str(tmp_path / "c"), "--config",
                 str(config)]) == 2  # fmt: skip
    assert "replay.yaml" in capsys.readouterr().err and not (tmp_path / "c").exists()


def test_voxel_bounds_come_from_the_data_or_the_configuration(short_session, tmp_path, capsys):
    """By default every point makes a voxel; with bounds, the points outside are counted, and
    a scan wholly outside them is a problem (exit 3), not an empty result."""
    assert main(["triangulate", str(short_session), "--out", str(tmp_path / "all"),
                 "--quiet"]) == 0  # fmt: skip
    assert "rejected, outside the voxel bounds: 0\n" in capsys.readouterr().out
    config = tmp_path / "replay.yaml"
    config.write_text("triangulation: {bounds_mm: [[0, 0, 0], [1000, 1000, 50]]}\n")
    assert main(["triangulate", str(short_session), "--out", str(tmp_path / "low"), "--config",
                 str(config), "--quiet"]) == 0  # fmt: skip
    low = capsys.readouterr().out
    outside = int(low.split("rejected, outside the voxel bounds: ")[1].split()[0])
    assert outside > 1000
    config.write_text("triangulation: {bounds_mm: [[5000, 5000, 5000], [6000, 6000, 6000]]}\n")
    assert main(["triangulate", str(short_session), "--out", str(tmp_path / "far"), "--config",
                 str(config), "--quiet"]) == 3  # fmt: skip
    assert "fell outside the voxel bounds [5000.0, 5000.0, 5000.0]" in capsys.readouterr().out


def test_a_session_storing_netpbm_triangulates_as_its_png_original(fig10, tmp_path):
    netpbm = rewrite_session(SessionReader(FIG10), tmp_path / "netpbm", images="netpbm")
    result = triangulate_session(netpbm)
    assert result.frames == fig10.frames == 184 and not result.gaps
    np.testing.assert_array_equal(result.points.points_mm, fig10.points.points_mm)
    np.testing.assert_array_equal(result.grid.voxels().ijk, fig10.grid.voxels().ijk)


def test_unreadable_frames_are_skipped_and_reported(fig10, tmp_path):
    """A corrupt laser image and a missing ambient image: the rest of the session is
    triangulated as before, and each skipped frame is reported with its file and why."""
    import shutil

    session = tmp_path / "fig10"
    shutil.copytree(FIG10, session)
    frames = SessionReader(session).sweeps()
    corrupt = next(f for f in frames[3] if f.laser == 1)
    (session / corrupt.file).write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    ambient = next(f for f in frames[7] if f.laser == -1 and f.camera == "cam1")
    (session / ambient.file).unlink()

    result = triangulate_session(session)
    skipped = {gap.seq: gap for gap in result.gaps}
    orphans = [f for f in frames[7] if f.camera == "cam1" and f.laser != -1]
    assert set(skipped) == {corrupt.seq, ambient.seq} | {f.seq for f in orphans}
    assert "PNG" in skipped[corrupt.seq].reason and skipped[corrupt.seq].file == corrupt.file
    assert "readable" in skipped[ambient.seq].reason
    assert all("ambient frame of sweep 7" in skipped[f.seq].reason for f in orphans)
    for points in (result.points, fig10.points):
        assert not np.isin(points.sweep, [3, 7]).all()
    same = ~np.isin(fig10.points.sweep, [3, 7])
    kept = ~np.isin(result.points.sweep, [3, 7])
    np.testing.assert_array_equal(result.points.points_mm[kept], fig10.points.points_mm[same])
    assert not np.isin(result.points.seq, list(skipped)).any()
