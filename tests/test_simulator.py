"""The simulator: determinism, truth that agrees with the images and the calibration it writes,
shadows, and scene-file errors."""

from __future__ import annotations

import csv
import gzip

import numpy as np
import pytest
import yaml

from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.cli import main
from stripescan.config.scene import load_scene
from stripescan.drivers.session import SessionReader
from stripescan.simulator.record import STRIPES_FILE, VOXELS_FILE, simulate
from stripescan.simulator.simulated_rig import read_sim_rig
from stripescan.simulator.truth_files import read_true_stripes
from stripescan.utils.transforms import invert
from stripescan.utils.validation import FieldError
from tests.helpers.simulated import floor_and, read_truth, short_scene


@pytest.fixture(scope="module")
def reader(short_session) -> SessionReader:
    return SessionReader(short_session)


def test_session_is_complete_and_laid_out_per_sweep(reader):
    assert reader.complete and reader.warnings == ()
    sweeps = reader.sweeps()
    assert len(sweeps) == 3
    for frames in sweeps.values():
        # ambient first, then each laser, each grabbed by both cameras
        assert [(f.laser, f.camera) for f in frames] == [
            (laser, cam) for laser in (-1, 0, 1, 2) for cam in ("cam0", "cam1")
        ]
        assert len({f.pose for f in frames}) == 1


def test_same_seed_same_session_other_seed_other_noise(reader, tmp_path):
    simulate(load_scene(short_scene(tmp_path)), tmp_path / "again")
    again = SessionReader(tmp_path / "again")
    for a, b in zip(reader.frames, again.frames, strict=True):
        assert np.array_equal(reader.read_image(a), again.read_image(b))
    assert (reader.truth_dir / STRIPES_FILE).read_bytes() != b""
    assert gzip.decompress((reader.truth_dir / STRIPES_FILE).read_bytes()) == gzip.decompress(
        (again.truth_dir / STRIPES_FILE).read_bytes()
    )

    other = tmp_path / "other"
    other.mkdir()
    simulate(load_scene(short_scene(other, sweeps=1, seed=6)), other / "session")
    first = SessionReader(other / "session").frames[0]
    difference = reader.read_image(reader.frames[0]).astype(int) - SessionReader(
        other / "session"
    ).read_image(first)
    assert 0.3 < np.std(difference) < 3.0  # only the noise differs, by about its own size


def test_true_points_lie_on_laser_planes_and_project_to_true_centres(reader):
    rig = load_rig_calibration(reader.calibration_dir / "rig.yaml")
    truth = read_truth(reader)
    by_seq = {f.seq: f for f in reader.frames}
    checked = 0
    for seq, t in truth.items():
        frame = by_seq[seq]
        k = rig.camera(frame.camera)
        T_sensor_world = invert(frame.T_world_flange @ rig.T_flange_sensor)
        points_sensor = t["points"] @ T_sensor_world[:3, :3].T + T_sensor_world[:3, 3]
        plane = next(p for p in rig.lasers if p.id == frame.laser)
        assert np.max(np.abs(plane.signed_distance(points_sensor))) < 2e-3
        T_cam_sensor = invert(rig.T_sensor_cam[k])
        points_cam = points_sensor @ T_cam_sensor[:3, :3].T + T_cam_sensor[:3, 3]
        pixels = rig.cameras[k].project(points_cam)
        assert np.max(np.abs(pixels[:, 0] - t["cols"])) < 2e-3
        assert np.max(np.abs(pixels[:, 1] - t["rows"])) < 2e-3
        checked += len(t["rows"])
    assert checked > 3000


def test_rendered_stripes_agree_with_true_centres(reader):
    """Background-subtracted centre of mass of each isolated stripe row against the truth."""
    truth = read_truth(reader)
    ambient = {
        (f.sweep, f.camera): reader.read_image(f).astype(float)
        for f in reader.frames
        if f.laser == -1
    }
    errors = []
    for frame in reader.frames:
        if frame.laser < 0 or frame.seq not in truth:
            continue
        t = truth[frame.seq]
        signal = reader.read_image(frame) - ambient[(frame.sweep, frame.camera)]
        counts = np.bincount(t["rows"], minlength=signal.shape[0])
        for v, u in zip(t["rows"], t["cols"], strict=True):
            lo, hi = int(round(u)) - 5, int(round(u)) + 6
            if counts[v] != 1 or lo < 0 or hi > signal.shape[1]:
                continue
            window = np.clip(signal[v, lo:hi], 0, None)
            if window.max() < 40 or window.max() >= 250:  # too faint, or saturated
                continue
            # a clean stripe row: the truth on the neighbouring rows agrees with this one
            near = np.abs(t["rows"] - v) <= 2
            if np.ptp(t["cols"][near]) > 4:
                continue
            errors.append(np.sum(window * np.arange(lo, hi)) / np.sum(window) - u)
    errors = np.array(errors)
    assert len(errors) > 1000
    assert abs(np.mean(errors)) < 0.05
    assert np.sqrt(np.mean(errors**2)) < 0.15


def test_truth_voxels_are_the_voxels_of_the_true_points(reader):
    truth = read_truth(reader)
    points = np.vstack([t["points"] for t in truth.values()])
    expected = {tuple(v) for v in np.floor(points / 10.0).astype(int)}
    with open(reader.truth_dir / VOXELS_FILE, newline="") as f:
        rows = list(csv.DictReader(f))
    assert {(int(r["i"]), int(r["j"]), int(r["k"])) for r in rows} == expected
    assert {r["role"] for r in rows} == {"cad", "obstacle"}
    assert sum(int(r["hits"]) for r in rows) == len(points)


def test_cast_shadows_are_absent_from_truth(tmp_path):
    """A slim post under the middle laser: the floor behind it, seen by the cameras, gets no
    stripe, while the floor beyond the shadow does."""
    session = floor_and(
        tmp_path,
        {
            "name": "post",
            "kind": "box",
            "size_mm": [20, 40, 500],
            "role": "obstacle",
            "pose": {"position_mm": [420, 420, 260]},
        },
    )
    truth = read_truth(session)
    # Laser 1 leaves (420, 420, 1000) in the plane x = 420; the post (y 400..440, top z 510)
    # shadows the floor (z 15) for |y - 420| < 20 * 985 / 490 = 40.2 mm; the cameras, 120 mm
    # to either side in x, see that band past the post.
    for frame in session.frames:
        if frame.laser == 1:
            points = truth[frame.seq]["points"]
            floor = points[points[:, 2] < 15.5]
            offset = np.abs(floor[:, 1] - 420)
            assert not np.any((offset > 21) & (offset < 39.5))
            assert np.sum(offset > 45) > 100
            assert np.allclose(floor[:, 0], 420, atol=0.5)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda s: s.update(colour="red"), "colour"),
        (lambda s: s["shapes"][0].update(kind="cone"), "shapes[0].kind"),
        (lambda s: s["shapes"][1].pop("size_mm"), "shapes[1].size_mm"),
        (lambda s: s["shapes"][1].update(size_mm=[1, 2]), "shapes[1].size_mm"),
        (
            lambda s: s["shapes"][2]["pose"].update(quaternion_xyzw=[0, 0, 0, 2]),
            "shapes[2].pose.quaternion_xyzw",
        ),
        (lambda s: s.update(format_version=7), "format_version"),
        (lambda s: s["shapes"][3].update(role="maybe"), "shapes[3].role"),
    ],
)
def test_scene_errors_name_the_file_and_field(tmp_path, edit, field):
    path = short_scene(tmp_path)
    scene = yaml.safe_load(path.read_text())
    edit(scene)
    path.write_text(yaml.safe_dump(scene))
    with pytest.raises(FieldError) as err:
        load_scene(path)
    assert err.value.field == field
    assert str(path) in str(err.value) and field in str(err.value)


@pytest.mark.parametrize(
    ("fields", "field"),
    [
        ({"distortion": [0.1] * 6}, "distortion"),
        ({"distortion_model": "equidistant"}, "distortion"),
        ({"distortion_model": "fisheye", "distortion": [0.1] * 4}, "distortion_model"),
    ],
)
def test_a_simulated_camera_has_as_many_coefficients_as_its_model(tmp_path, fields, field):
    camera = {"name": "cam0", "position_mm": [0, 0, 0], "look_at_mm": [0, 0, 500]}
    with pytest.raises(FieldError) as err:
        read_sim_rig(tmp_path / "scene.yaml", {"cameras": [{**camera, **fields}]})
    assert err.value.field == f"rig.cameras[0].{field}"
    fisheye = {**camera, "distortion_model": "equidistant", "distortion": [0.1, 0, 0, 0]}
    rig = read_sim_rig(tmp_path / "scene.yaml", {"cameras": [fisheye]})
    assert rig.cameras[0].distortion_model == "equidistant"


def test_simulate_stores_netpbm_when_asked_with_the_same_pixels(tmp_path, short_session):
    scene = short_scene(tmp_path, sweeps=1)
    out = tmp_path / "netpbm"
    assert main(["simulate", str(scene), "--out", str(out), "--images", "netpbm", "--quiet"]) == 0
    netpbm, png = SessionReader(out), SessionReader(short_session)
    assert netpbm.images == "netpbm" and all(f.file.endswith(".pgm") for f in netpbm.frames)
    for mine, theirs in zip(netpbm.frames, png.sweeps()[0], strict=True):
        np.testing.assert_array_equal(netpbm.read_image(mine), png.read_image(theirs))


def test_with_the_lasers_together_a_frame_is_lit_by_all_three_and_its_truth_holds_each(
    short_session, tmp_path
):
    """`simulate --lasers-together`: per camera the same ambient frame as a sweep one laser at
    a time, then one frame whose light above it is the three lasers' frames' light added
    (within the noise of four frames: measured a median of 1 DN), and the truth of each
    laser's stripe in it, the one-by-one sweep's."""
    scene = short_scene(tmp_path, sweeps=1)
    out = tmp_path / "together"
    assert main(["simulate", str(scene), "--out", str(out), "--lasers-together", "--quiet"]) == 0
    together, alone = SessionReader(out), SessionReader(short_session)
    assert together.info["format_version"] == 4
    assert [(f.laser, f.camera) for f in together.frames] == [
        (laser, cam) for laser in (-1, -2) for cam in ("cam0", "cam1")
    ]

    def image(reader: SessionReader, camera: str, laser: int) -> np.ndarray:
        frame = next(f for f in reader.sweeps()[0] if (f.camera, f.laser) == (camera, laser))
        return reader.read_image(frame).astype(np.float64)

    for camera in ("cam0", "cam1"):
        ambient = image(alone, camera, -1)
        assert np.array_equal(image(together, camera, -1), ambient)
        lit = image(together, camera, -2)
        added = sum(image(alone, camera, laser) - ambient for laser in (0, 1, 2))
        stripes = (added > 20) & (lit < 250)
        assert np.count_nonzero(stripes) > 3000
        assert np.median(np.abs(lit - ambient - added)[stripes]) <= 2.0
    truth = read_true_stripes(out / "truth")
    truth_alone = read_true_stripes(short_session / "truth")
    seq_alone = {(f.camera, f.laser): f.seq for f in alone.sweeps()[0]}
    for frame in together.sweeps()[0]:
        for laser in (0, 1, 2) if frame.laser == -2 else ():
            mine = (truth.seq == frame.seq) & (truth.laser == laser)
            same = truth_alone.seq == seq_alone[frame.camera, laser]
            assert np.array_equal(truth.points_mm[mine], truth_alone.points_mm[same])
