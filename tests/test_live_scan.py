"""A live scan: the robot emulator on a real TCP socket moves the flange along the rig file's
path, simulated cameras render what it sees from where it really is, the board emulator on a
real pty switches the lasers, and the session records the robot's streamed poses, the frames'
CLOCK_REALTIME stamps and the measured offset between the robot's clock and the frame clock."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree

from stripescan.cli import main
from stripescan.config.replay_config import ReplayConfig
from stripescan.config.rig_config import load_rig_config
from stripescan.drivers.emulator.board_emulator import BoardEmulator
from stripescan.drivers.emulator.robot_emulator import RobotEmulator
from stripescan.drivers.robots.robot import pose_distance
from stripescan.drivers.session import SessionReader
from stripescan.simulator.truth_files import read_true_stripes
from stripescan.triangulation.ply import read_ply_fields
from stripescan.workflows.obstacle_models import load_cad
from stripescan.workflows.replay import replay
from stripescan.workflows.scanning import ModelSettings, scan
from stripescan.workflows.session_triangulation import triangulate_session
from tests.conftest import ROOT, SESSIONS
from tests.test_rerun_log import rows_by_entity
from tests.test_scan import command_masks

FIXTURE = SESSIONS / "fig10"
SCENE = ROOT / "fixtures" / "scenes" / "fig10.yaml"
FULL_PATH = tuple(range(23))  # the fixture's sweeps: the whole Fig. 10 raster
OLD_AXIS, NEW_AXIS = np.array([320.0, 420.0]), np.array([250.0, 700.0])  # the cylinder's, mm
CUBE_XY = np.array([680.0, 480.0])
# One node count keeps the model's update per sweep short.
MODEL_CONFIG = replace(ReplayConfig(), model=replace(ReplayConfig().model, nodes=(100,)))
LIVE_RIG = ROOT / "fixtures" / "rigs" / "fig10-live.yaml"
SWEEPS = (0, 11, 22)  # of the Fig. 10 path: its ends and middle, 110 mm apart
ROBOT_CLOCK_OFFSET_NS = 7_654_321_012_345  # the robot's clock runs this far ahead (ns)


def fixture_pose(sweep: int) -> tuple[float, ...]:
    return SessionReader(FIXTURE).sweeps()[sweep][0].pose


def live_rig(
    tmp_path: Path, robot: str, sweeps=SWEEPS, scene: Path = SCENE, mode: str = "sequential"
) -> Path:
    """The live rig file with absolute paths, the robot at ``robot``, the path through the
    fixture's poses of ``sweeps``, the cameras rendering ``scene`` and the sweep's ``mode``."""
    data = yaml.safe_load(LIVE_RIG.read_text())
    data["sweep"]["mode"] = mode
    data["calibration"] = str(FIXTURE / "calibration" / "rig.yaml")
    for camera in data["cameras"]:
        camera["scene"] = str(scene)
        camera["robot"] = robot
    data["robot"]["address"] = robot
    data["robot"]["path"] = [
        {"position_mm": list(p[:3]), "quaternion_xyzw": list(p[3:])}
        for p in map(fixture_pose, sweeps)
    ]
    path = tmp_path / "live.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.fixture(scope="module")
def live_session(tmp_path_factory) -> tuple[Path, RobotEmulator, float]:
    """A live scan of three sweeps of the Fig. 10 path, the robot starting 200 mm off it, its
    model grown at 50 nodes and logged to Rerun."""
    tmp = tmp_path_factory.mktemp("live")
    start = (200.0, 100.0, 1100.0, *fixture_pose(0)[3:])
    with RobotEmulator(start, clock_offset_ns=ROBOT_CLOCK_OFFSET_NS) as robot:
        rig = live_rig(tmp, robot.address)
        out = tmp / "session"
        with BoardEmulator() as board:
            started = time.monotonic()
            status = main(["scan", "--rig", str(rig), "--board", board.device, "--out", str(out),
                           "--quiet", "--model", "--cad", str(SCENE), "--nodes", "50",
                           "--rerun"])  # fmt: skip
            seconds = time.monotonic() - started
            assert status == 0
            assert board.mask == 0
    return out, robot, seconds


@pytest.fixture(scope="module")
def together_session(tmp_path_factory) -> tuple[Path, list[int]]:
    """The live scan's sweeps again with every laser on at once, and the masks the board was
    set to."""
    tmp = tmp_path_factory.mktemp("together")
    with RobotEmulator(fixture_pose(0)) as robot:
        rig = live_rig(tmp, robot.address, mode="together")
        out = tmp / "session"
        with BoardEmulator() as board:
            status = main(["scan", "--rig", str(rig), "--board", board.device, "--out", str(out),
                           "--quiet"])  # fmt: skip
            assert status == 0
            assert board.mask == 0
            masks = command_masks(board)
    return out, masks


def test_the_robot_is_driven_along_the_path_and_the_session_records_where_it_was(live_session):
    out, robot, _ = live_session
    path = [fixture_pose(sweep) for sweep in SWEEPS]
    assert robot.moves() == [pytest.approx(p) for p in path]
    reader = SessionReader(out)
    assert reader.complete and len(reader.sweeps()) == len(SWEEPS)
    for sweep, frames in reader.sweeps().items():
        for frame in frames:
            off_mm, off_deg = pose_distance(frame.pose, path[sweep])
            assert off_mm < 0.5 and off_deg < 0.05  # the robot's settle tolerance


def test_the_clock_offset_to_the_robot_is_measured_and_recorded(live_session):
    out, _, _ = live_session
    reader = SessionReader(out)
    poses = reader.clocks["poses"]
    assert poses["method"] == "measured" and poses["samples"] == 16
    # The midpoint estimate is off by at most half the best round trip (plus the robot's
    # time to answer, inside that round trip).
    assert abs(poses["offset_ns"] - ROBOT_CLOCK_OFFSET_NS) <= poses["round_trip_ns"] // 2
    assert 0 < poses["round_trip_ns"] < 50_000_000
    # Measured again at the end: the emulator's clock keeps the host's rate, so the two agree
    # to within their round trips, and the drift is small.
    end = reader.clocks["poses_at_end"]
    assert (
        abs(end["offset_ns"] - poses["offset_ns"]) <= end["round_trip_ns"] + poses["round_trip_ns"]
    )
    assert abs(reader.clocks["poses_drift_ns_per_s"]) < 100_000


def test_frames_carry_clock_realtime_beside_the_monotonic_stamp(live_session):
    out, _, _ = live_session
    reader = SessionReader(out)
    assert reader.info["format_version"] == 3
    offset = reader.clocks["realtime_minus_monotonic_ns"]
    # The host's two clocks, as far apart during the scan as at its start (NTP slews them by
    # far less than a millisecond over seconds).
    gaps = np.array([frame.t_realtime_ns - frame.t_ns for frame in reader.frames])
    assert np.all(np.abs(gaps - offset) < 1_000_000)
    wall = np.array([frame.t_realtime_ns for frame in reader.frames]) / 1e9
    assert abs(wall.mean() - time.time()) < 600  # taken minutes ago, not in 1970


def test_the_live_images_triangulate_onto_the_scene_where_the_recorded_poses_say(live_session):
    out, _, _ = live_session
    points = triangulate_session(out).points
    truth = read_true_stripes(FIXTURE / "truth")
    fixture = SessionReader(FIXTURE)
    sweep_of = {frame.seq: frame.sweep for frame in fixture.frames}
    true_sweep = np.array([sweep_of[seq] for seq in truth.seq])
    # Each live sweep against the true stripes of the fixture's sweep at the same pose: a pose
    # recorded wrong by a step of the path (10 mm) would put the points off these lines.
    for live, sweep in enumerate(SWEEPS):
        measured = points.points_mm[points.sweep == live]
        assert len(measured) > 2000
        distance, _ = cKDTree(truth.points_mm[true_sweep == sweep]).query(measured)
        assert np.median(distance) < 0.5 and np.percentile(distance, 95) < 2.0


def test_with_the_lasers_together_a_sweep_is_two_frames_whose_lines_find_their_lasers(
    live_session, together_session
):
    """Every laser on at once: per camera an ambient frame and one lit by all three (the board
    set to all three, then off); each line is given the laser whose true stripe it lies on, and
    a sweep yields nearly the points of a sweep with the lasers one by one."""
    out, masks = together_session
    reader = SessionReader(out)
    assert reader.info["format_version"] == 4 and reader.complete
    for frames in reader.sweeps().values():
        assert sorted((f.camera, f.laser) for f in frames) == [
            ("cam0", -2), ("cam0", -1), ("cam1", -2), ("cam1", -1)]  # fmt: skip
    assert masks == [0] * (masks[:1] == [0]) + [0b111, 0] * len(SWEEPS)
    together = triangulate_session(out)
    sequential = triangulate_session(live_session[0]).points
    assert together.labelled["agreement"] > together.labelled["ambiguous"] * 20
    truth = read_true_stripes(FIXTURE / "truth")
    sweep_of = {frame.seq: frame.sweep for frame in SessionReader(FIXTURE).frames}
    true_sweep = np.array([sweep_of[seq] for seq in truth.seq])
    points = together.points
    for live, sweep in enumerate(SWEEPS):
        for laser in (0, 1, 2):
            mine = (points.sweep == live) & (points.laser == laser)
            alone = (sequential.sweep == live) & (sequential.laser == laser)
            assert np.count_nonzero(mine) > 0.98 * np.count_nonzero(alone)
            on = (true_sweep == sweep) & (truth.laser == laser)
            own, _ = cKDTree(truth.points_mm[on]).query(points.points_mm[mine])
            other, _ = cKDTree(truth.points_mm[~on & (true_sweep == sweep)]).query(
                points.points_mm[mine]
            )
            # Measured: 0.04-0.11 mm, as one by one; the few points off their true stripe
            # (0-26 per laser and sweep) are off it one by one too, and none lies on another's.
            assert np.median(own) < 0.5
            assert np.count_nonzero((own > 2.0) & (other < 1.0)) <= 0.005 * len(own)


def test_a_session_with_the_lasers_together_replays_into_its_report_and_pictures(
    together_session, tmp_path
):
    out = tmp_path / "replay"
    result = replay(together_session[0], out, MODEL_CONFIG, cad_scene=SCENE)
    assert not result.problems
    given = result.report["stages"]["triangulation"]["lines_given_a_laser_by"]
    assert given["agreement"] > 0 and sum(given.values()) > 7000
    assert (out / "stripe.png").stat().st_size > 10_000
    assert result.report["models"][0]["n_clusters"] >= 2


def test_the_scan_grows_its_model_into_the_session(live_session, capsys):
    out, _, _ = live_session
    report = yaml.safe_load((out / "model" / "model.yaml").read_text())
    assert report["sweep"] == len(SWEEPS) - 1 == report["sweeps_planned"] - 1
    assert report["voxels"] > 500 and report["models"][0]["requested_nodes"] == 50
    assert (out / "model" / "model-50.ply").is_file()
    assert SessionReader(out).complete  # the model's folder is no part of the recording


def test_the_scan_logs_every_sweep_and_its_model_to_rerun(live_session):
    out, _, _ = live_session
    rows, columns = rows_by_entity(out / "scan.rrd")
    assert rows["/world/flange/sensor/cam1/image"] == 4 * len(SWEEPS)  # ambient and 3 lasers
    assert rows["/world/flange"] == len(SessionReader(out).frames)
    assert rows["/world/points"] == rows["/world/model/50/graph"] == len(SWEEPS)
    assert "Mesh3D:vertex_positions" in columns["/world/model/50/mesh"]


def test_model_options_without_model_are_refused(tmp_path, capsys):
    rig = live_rig(tmp_path, "127.0.0.1:9")
    status = main(["scan", "--rig", str(rig), "--out", str(tmp_path / "s"), "--nodes", "50"])
    assert status == 2 and not (tmp_path / "s").exists()
    assert "give --model too" in capsys.readouterr().err


def test_a_robot_that_cannot_be_reached_leaves_no_session_and_the_lasers_off(tmp_path, capsys):
    with RobotEmulator(fixture_pose(0)) as cameras_robot:
        rig = live_rig(tmp_path, cameras_robot.address)
        data = yaml.safe_load(rig.read_text())
        data["robot"]["address"] = "127.0.0.1:9"  # discard: nothing listens there
        rig.write_text(yaml.safe_dump(data))
        out = tmp_path / "never"
        with BoardEmulator() as board:
            status = main(["scan", "--rig", str(rig), "--board", board.device, "--out",
                           str(out), "--quiet"])  # fmt: skip
            assert board.mask == 0
    assert status == 1 and not out.exists()
    assert "robot 127.0.0.1:9: cannot connect" in capsys.readouterr().err


def test_an_object_moved_between_two_passes_leaves_the_model_and_is_found_where_it_now_is(
    tmp_path,
):
    """The robot sweeps the Fig. 10 path out and back; while it turns, the cylinder is carried
    from (320, 420) to (250, 700). After the return the model has no obstacle voxel where the
    cylinder stood, and an object where it stands now, beside the cube that never moved."""
    scene = tmp_path / "cell.yaml"
    scene.write_text(SCENE.read_text())
    moved = SCENE.read_text().replace(
        "position_mm: [320, 420, 257]", "position_mm: [250, 700, 257]"
    )
    assert moved != SCENE.read_text()
    seen_before: dict[str, np.ndarray] = {}
    out = tmp_path / "session"

    def carry_the_cylinder(index: int, _target) -> None:
        if index == len(FULL_PATH):  # the return pass begins: the first pass's model is in
            seen_before["obstacles"] = read_obstacles(out)
            scene.write_text(moved)

    with RobotEmulator(fixture_pose(0), on_move=carry_the_cylinder) as robot:
        rig = live_rig(tmp_path, robot.address, FULL_PATH + FULL_PATH[::-1], scene=scene)
        config = load_rig_config(rig)
        model = ModelSettings(MODEL_CONFIG, load_cad(SCENE))
        with BoardEmulator() as board:
            summary = scan(config, out, board_port=board.device, model=model)
            assert board.mask == 0
    report = yaml.safe_load((out / "model" / "model.yaml").read_text())
    assert report["sweep"] == 2 * len(FULL_PATH) - 1
    before, after = seen_before["obstacles"], read_obstacles(out)
    old_place = _near(before, OLD_AXIS), _near(after, OLD_AXIS)
    new_place = _near(before, NEW_AXIS), _near(after, NEW_AXIS)
    # The cylinder's top and front: ~250 voxels; seen through once, all but a few go free.
    assert old_place[0] > 200 and old_place[1] < old_place[0] / 10, old_place
    assert new_place[0] == 0 and new_place[1] > 200, new_place
    # The objects: the cube and the cylinder where it now stands, each of over 1000 voxels.
    # Where it stood, rays passed within 4 mm of most of its points once and freed them; a
    # few fragments of its points and of stray points beside it were not passed near, and
    # stay, as small objects (some of them where it stood): each under 5 % of the cylinder's
    # voxels, all of them under 15 %. (Their sizes differ from run to run: the robot settles
    # within 0.5 mm of each pose, not on it.)
    (run,) = summary.model.modelling.runs
    large = [o for o in run.model.obstacles if o.n_points > 1000]
    assert len(large) == 2, [(o.n_points, o.centroid_mm) for o in run.model.obstacles]
    for where in (NEW_AXIS, CUBE_XY):
        assert sum(_holds(o, where) for o in large) == 1, where
    assert not any(_holds(o, OLD_AXIS) for o in large)
    (cylinder,) = [o for o in large if _holds(o, NEW_AXIS)]
    rest = [o.n_points for o in run.model.obstacles if o.n_points <= 1000]
    assert max(rest, default=0) < 0.05 * cylinder.n_points, rest
    assert sum(rest) < 0.15 * cylinder.n_points, rest


def _holds(obstacle, xy: np.ndarray) -> bool:
    """Whether the obstacle's bounding box spans the point ``xy`` (mm) in x and y."""
    return bool(np.all((obstacle.bbox_min_mm[:2] <= xy) & (xy <= obstacle.bbox_max_mm[:2])))


def read_obstacles(session: Path) -> np.ndarray:
    """The obstacle voxels (M, 3) mm of the model in ``session``."""
    points, _ = read_ply_fields(session / "model" / "obstacles.ply")
    return points


def _near(points: np.ndarray, axis_xy) -> int:
    """How many of ``points`` (M, 3) stand within the cylinder's radius (75 mm) and a voxel and
    a half of its axis at ``axis_xy``, and above its foot (z 40 mm up, clear of the plates it
    stood on)."""
    close = np.hypot(points[:, 0] - axis_xy[0], points[:, 1] - axis_xy[1]) < 75 + 15
    return int(np.count_nonzero(close & (points[:, 2] > 40)))


def test_a_robot_gone_after_the_last_sweep_leaves_the_start_clock_and_the_session_whole():
    from stripescan.drivers.robots.pose_stream import PoseStream
    from stripescan.workflows.scanning import _remeasured, _with_drift

    with RobotEmulator(fixture_pose(0)) as robot:
        stream = PoseStream(robot.address, timeout_s=1.0)
        stream.open()
        start = stream.clock()
    try:
        assert _remeasured(stream) is None  # the robot hung up: nothing to measure against
    finally:
        stream.close()
    clocks = {"poses": start.record()}
    assert _with_drift(clocks, None, 10**9) == clocks
