"""Offline replay end to end: the bundled Fig. 10 session, determinism, and bad input."""

from __future__ import annotations

import shutil
import subprocess
import sys
from dataclasses import replace

import cv2
import numpy as np
import open3d as o3d
import pytest
import yaml

from stripescan.cli import main
from stripescan.config.replay_config import ModelSettings, PictureSettings, ReplayConfig
from stripescan.drivers.session import SessionReader
from stripescan.report.pictures import PAPER_ERROR_MM, PAPER_NODES
from stripescan.triangulation.free_space import FREE_SPACE_PLY, read_free_space_ply
from stripescan.triangulation.ply import read_ply_fields
from stripescan.workflows.obstacle_models import load_cad, model_voxels
from stripescan.workflows.replay import replay
from tests.conftest import ROOT, SESSIONS
from tests.helpers.reports import without_times

FIG10 = SESSIONS / "fig10"
NO_PICTURES = ReplayConfig(pictures=PictureSettings("none"))


@pytest.fixture(scope="module")
def fig10_replay(tmp_path_factory):
    out = tmp_path_factory.mktemp("replay") / "fig10"
    config = ReplayConfig(
        model=ModelSettings(nodes=(50, 250)), pictures=PictureSettings("matplotlib")
    )
    return replay(FIG10, out, config)


def _copy(session, tmp_path):
    copy = tmp_path / "session"
    shutil.copytree(session, copy)
    return copy


def test_the_fig10_replay_writes_every_file_and_finds_two_obstacles(fig10_replay):
    out, report = fig10_replay.out, fig10_replay.report
    assert fig10_replay.problems == ()
    points, fields = read_ply_fields(out / "points.ply")
    assert len(points) == report["stages"]["triangulation"]["points"] > 50_000
    assert set(fields) == {"camera", "laser", "sweep"}
    voxels, _ = read_ply_fields(out / "voxels.ply")
    assert len(voxels) == report["stages"]["voxels"]["occupied"]
    obstacles, obstacle_fields = read_ply_fields(out / "obstacles.ply")
    assert len(obstacles) == report["stages"]["cad"]["kept"] > 2000
    cluster = obstacle_fields["cluster"]
    # an isolated outlier voxel or two are noise (-1), no obstacle
    assert set(np.unique(cluster)) - {-1} == {0, 1} and np.count_nonzero(cluster < 0) < 5
    # Measured (seed 0): point to mesh 8.79 mm at 50 nodes (the paper: 6.8, by its measure, here
    # 8.80) and 2.76 mm at 250 (the paper: 3.7); 73.1 % and 90.2 % of the obstacle voxels within
    # one voxel of the mesh.
    bounds = {50: (10.0, 0.70), 250: (PAPER_ERROR_MM[-1] - 0.5, 0.88)}
    for model in report["models"]:
        n = model["requested_nodes"]
        strict_bound, coverage_bound = bounds[n]
        assert model["n_clusters"] == 2, n
        assert model["error"]["strict_mean_mm"] < strict_bound, n
        assert model["error"]["coverage"] > coverage_bound, n
        assert (out / f"model-{n}-obstacle-000.ply").is_file()
        assert (out / f"model-{n}-obstacle-001.ply").is_file()
        # Clean meshes: edge-manifold, wound one way (no directed edge twice) and outward-ish.
        mesh = o3d.io.read_triangle_mesh(str(out / f"model-{n}.ply"))
        assert mesh.is_edge_manifold(allow_boundary_edges=True) and mesh.is_orientable(), n
        triangles = np.asarray(mesh.triangles)
        directed = np.vstack([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
        assert len(np.unique(directed, axis=0)) == len(directed), n
        assert mesh.has_vertex_normals() and mesh.has_vertex_colors()
        sizes = sorted(o["n_points"] for o in model["obstacles"])
        assert sum(sizes) > len(obstacles) - 5 and sizes[0] > 1000
    assert set(fig10_replay.report["pictures"]) == {
        "voxels.png",
        "obstacles.png",
        "model-50.png",
        "model-250.png",
        "stripe.png",
        "errors.png",
    }
    for name in fig10_replay.report["pictures"]:
        image = cv2.imread(str(out / name))
        assert image.shape == (768, 1024, 3) and len(np.unique(image.reshape(-1, 3), axis=0)) > 50
    text = (out / "report.md").read_text()
    assert "## Modelling error" in text and "## Obstacles at" in text
    assert "![voxels.png](voxels.png)" in text
    assert yaml.safe_load((out / "report.yaml").read_text()) == report


def test_replaying_the_same_session_twice_gives_the_same_report(short_session, tmp_path):
    first = replay(short_session, tmp_path / "a", NO_PICTURES).report
    second = replay(short_session, tmp_path / "b", NO_PICTURES).report
    assert without_times(first) == without_times(second)
    assert (tmp_path / "a" / "model-250.ply").read_bytes() == (
        tmp_path / "b" / "model-250.ply"
    ).read_bytes()
    # and again into the same folder: this session's own results are replaced
    again = replay(short_session, tmp_path / "a", NO_PICTURES).report
    assert without_times(again) == without_times(first)


def test_the_replay_process_leaves_its_pictures_to_the_worker(short_session, tmp_path):
    """`stripescan replay` as a program: every picture drawn, the 3D ones by Open3D, in the
    one render worker, which draws the 2D charts too, so the replay never loads matplotlib."""
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-c", _REPLAY_AND_SAY_WHAT_LOADED, str(short_session), str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    pictures = yaml.safe_load((out / "report.yaml").read_text())["pictures"]
    if set(pictures.values()) == {"matplotlib"}:
        pytest.skip(f"Open3D cannot render on this machine: {done.stderr[-300:]}")
    assert pictures == {
        "voxels.png": "open3d",
        "obstacles.png": "open3d",
        "model-250.png": "open3d",
        "stripe.png": "matplotlib",
        "errors.png": "matplotlib",
    }
    assert done.stdout.split() == ["status", "0", "matplotlib", "False"]
    assert all(cv2.imread(str(out / name)) is not None for name in pictures)


_REPLAY_AND_SAY_WHAT_LOADED = """
import sys
from stripescan.cli import main
status = main(["replay", sys.argv[1], "--out", sys.argv[2], "--quiet"])
print("status", status, "matplotlib", "matplotlib" in sys.modules)
"""


def test_print_config_writes_every_default(capsys):
    assert main(["replay", "--print-config"]) == 0
    printed = yaml.safe_load(capsys.readouterr().out)
    assert printed == ReplayConfig().as_dict()


def _cli(session, out, *extra):
    return main(["replay", str(session), "--out", str(out), "--quiet", *extra])


def test_a_corrupt_and_a_missing_image_are_skipped_and_reported(short_session, tmp_path, capsys):
    session = _copy(short_session, tmp_path)
    frames = SessionReader(session).frames
    corrupt, missing = frames[3], frames[10]
    (session / corrupt.file).write_bytes(b"not a png at all")
    (session / missing.file).unlink()
    status = _cli(session, tmp_path / "out", "--no-pictures")
    assert status == 3
    report = yaml.safe_load((tmp_path / "out" / "report.yaml").read_text())
    assert report["pictures"] == {} and not list((tmp_path / "out").glob("*.png"))
    assert not (tmp_path / "out" / "report.html").exists()
    skipped = {gap["seq"] for gap in report["stages"]["triangulation"]["skipped_frames"]}
    assert {corrupt.seq, missing.seq} <= skipped
    assert report["stages"]["triangulation"]["points"] > 0
    err = capsys.readouterr().err
    assert corrupt.file in err and missing.file in err


def test_a_torn_frames_csv_is_replayed_with_a_problem(short_session, tmp_path):
    session = _copy(short_session, tmp_path)
    csv = session / "frames.csv"
    csv.write_bytes(csv.read_bytes()[:-25])  # the last row cut short, no line end
    assert _cli(session, tmp_path / "out", "--no-pictures") == 3
    report = yaml.safe_load((tmp_path / "out" / "report.yaml").read_text())
    assert any("torn last row" in problem for problem in report["problems"])


def _refused(session, tmp_path, capsys, expected):
    out = tmp_path / "out"
    assert _cli(session, out) == 2
    assert expected in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".out.*"))


def test_an_unknown_format_version_is_refused(short_session, tmp_path, capsys):
    session = _copy(short_session, tmp_path)
    info = yaml.safe_load((session / "session.yaml").read_text())
    info["format_version"] = 99
    (session / "session.yaml").write_text(yaml.safe_dump(info))
    _refused(session, tmp_path, capsys, "format_version")


def test_a_missing_calibration_is_refused(short_session, tmp_path, capsys):
    session = _copy(short_session, tmp_path)
    (session / "calibration" / "rig.yaml").unlink()
    _refused(session, tmp_path, capsys, "rig.yaml")


def test_a_malformed_calibration_is_refused(short_session, tmp_path, capsys):
    session = _copy(short_session, tmp_path)
    rig = session / "calibration" / "rig.yaml"
    rig.write_text(rig.read_text().replace("lasers:", "lasers_of_the_rig:"))
    _refused(session, tmp_path, capsys, "rig.yaml")


@pytest.mark.parametrize(
    ("column", "value", "expected"), [("qx", "nan", "pose"), ("qw", "3.0", "unit quaternion")]
)
def test_a_nan_or_non_rigid_pose_is_refused(
    short_session, tmp_path, capsys, column, value, expected
):
    session = _copy(short_session, tmp_path)
    csv = session / "frames.csv"
    lines = csv.read_text().splitlines()
    header = lines[0].split(",")
    row = lines[5].split(",")
    row[header.index(column)] = value
    lines[5] = ",".join(row)
    csv.write_text("\n".join(lines) + "\n")
    _refused(session, tmp_path, capsys, expected)


def test_an_empty_scan_is_reported_not_a_crash(short_session, tmp_path):
    """Every laser frame replaced by its ambient frame: no stripe anywhere."""
    session = _copy(short_session, tmp_path)
    reader = SessionReader(session)
    for frames in reader.sweeps().values():
        ambient = {f.camera: f for f in frames if f.laser == -1}
        for frame in frames:
            if frame.laser != -1:
                shutil.copyfile(session / ambient[frame.camera].file, session / frame.file)
    result = replay(session, tmp_path / "out", NO_PICTURES)
    assert any("empty scan" in problem for problem in result.problems)
    assert result.report["stages"]["triangulation"]["points"] == 0
    assert not (tmp_path / "out" / "points.ply").exists()
    assert (tmp_path / "out" / "report.md").is_file()


def test_a_scan_outside_the_bounds_is_a_problem_not_no_obstacles(short_session, tmp_path):
    config = replace(
        NO_PICTURES,
        triangulation=replace(
            NO_PICTURES.triangulation, bounds_mm=((0, 0, 2000), (1000, 1000, 3000))
        ),
    )
    result = replay(short_session, tmp_path / "out", config)
    assert any("fell outside the voxel bounds" in problem for problem in result.problems)
    assert result.report["stages"]["triangulation"]["points"] > 1000
    assert "fell outside the voxel bounds" in (tmp_path / "out" / "report.md").read_text()


def test_a_scan_with_no_obstacles_says_so(short_session, tmp_path):
    """With the obstacles counted as known structure, the CAD explains every voxel."""
    scene = yaml.safe_load((short_session / "truth" / "scene.yaml").read_text())
    for shape in scene["shapes"]:
        shape["role"] = "cad"
    (tmp_path / "all-cad.yaml").write_text(yaml.safe_dump(scene))
    result = replay(
        short_session, tmp_path / "out", NO_PICTURES, cad_scene=tmp_path / "all-cad.yaml"
    )
    assert result.problems == ()
    assert result.report["stages"]["cad"]["kept"] < 5  # a stray voxel or two at most
    assert "No obstacles" in (tmp_path / "out" / "report.md").read_text()
    assert any("no obstacles" in note for note in result.report["notes"])
    assert all("n_nodes" not in model for model in result.report["models"])


def test_fewer_obstacle_voxels_than_nodes_is_a_problem_not_a_crash(short_session, tmp_path):
    config = ReplayConfig(
        model=ModelSettings(nodes=(50, 100_000)), pictures=PictureSettings("none")
    )
    result = replay(short_session, tmp_path / "out", config)
    assert len(result.problems) == 1 and "100000 nodes: not modelled" in result.problems[0]
    assert (tmp_path / "out" / "model-50.ply").is_file()
    assert not (tmp_path / "out" / "model-100000.ply").exists()


def test_an_output_folder_of_another_session_is_left_alone(short_session, tmp_path, capsys):
    out = tmp_path / "out"
    replay(short_session, out, NO_PICTURES)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert _cli(FIG10, out) == 2
    assert "another session" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_the_model_command_models_a_voxel_file(fig10_replay, tmp_path, capsys):
    out = tmp_path / "model"
    voxels = fig10_replay.out / "voxels.ply"
    scene = FIG10 / "truth" / "scene.yaml"
    argv = ["model", str(voxels), "--cad", str(scene), "--nodes", "50,250", "--out", str(out)]
    assert main(argv) == 0
    assert "paper's measure" in capsys.readouterr().out
    report = yaml.safe_load((out / "report.yaml").read_text())
    assert [m["requested_nodes"] for m in report["models"]] == [50, 250]
    assert all(m["n_clusters"] == 2 for m in report["models"])
    assert report["cad"]["kept"] == fig10_replay.report["stages"]["cad"]["kept"]
    # The voxel file holds the replay's points exactly (double x, y, z): the same models, the
    # same figures, times aside.
    assert without_times(report["models"]) == without_times(fig10_replay.report["models"])
    for name in ("model-50.ply", "model-250-obstacle-001.ply", "errors.md"):
        assert (out / name).is_file()


def test_the_graph_alone_finds_the_two_obstacles_on_every_seed(fig10_replay):
    """The objects are the GNG's components once the edges through the space the cameras saw
    empty are cut (free-space.ply): two at every node count of the paper's on 8 of 8 seeds,
    and the point clustering agrees (adjusted Rand index 0.999-1.0 measured)."""
    out = fig10_replay.out
    voxels, _ = read_ply_fields(out / "voxels.ply")
    free = read_free_space_ply(out / FREE_SPACE_PLY, 10.0)
    assert fig10_replay.report["files"]["free_space"] == FREE_SPACE_PLY
    cad = load_cad(FIG10 / "truth" / "scene.yaml")
    for seed in range(8):
        config = ReplayConfig(model=ModelSettings(nodes=PAPER_NODES, seed=seed))
        modelling = model_voxels(voxels, cad, config, voxel_mm=10.0, free_space=free)
        for run in modelling.runs:
            assert len(run.model.obstacles) == 2, (seed, run.n_nodes)
            assert run.model.cross_check.adjusted_rand_index > 0.99, (seed, run.n_nodes)


def test_the_obstacles_posture_and_size_come_from_fitted_primitives(fig10_replay):
    """The scene's cube (350 mm, yaw 25°) and cylinder (radius 150 mm, vertical). Measured at
    50 and 250 nodes: yaw 24.89° and 25.04°, horizontal sides 347.8-348.5 mm (the lower part
    is hidden, so the height comes out 278 mm), box residual 1.9 and 1.6 mm; cylinder axis
    within 0.02° of vertical, radius 152.1 mm, residual 0.4 mm."""
    for model in fig10_replay.report["models"]:
        fits = {o["primitive"]["kind"]: o["primitive"] for o in model["obstacles"]}
        assert set(fits) == {"box", "cylinder"}, model["requested_nodes"]
        box, cylinder = fits["box"], fits["cylinder"]
        assert box["yaw_deg"] == pytest.approx(25.0, abs=2.0)
        horizontal = [s for s, axis in zip(box["size_mm"], box["axes"], strict=True)
                      if abs(axis[2]) < 0.5]  # fmt: skip
        assert horizontal == pytest.approx([350.0, 350.0], abs=10.0)
        tilt = np.degrees(np.arccos(min(1.0, abs(cylinder["axes"][2][2]))))
        assert tilt < 2.0
        assert cylinder["radius_mm"] == pytest.approx(150.0, abs=5.0)
    # and a planner's files of each model, listed in the report
    for listed in fig10_replay.report["files"]["models"]:
        planning = listed["planning"]
        names = [planning["moveit_scene"], planning["urdf"], *planning["stl"]]
        assert len(planning["stl"]) == 3 * 2  # primitive, box, hull of each obstacle
        assert all((fig10_replay.out / name).is_file() for name in names)
        assert (fig10_replay.out / planning["moveit_scene"]).read_text().count("\n* ") == 2
