"""Tests of calibration.rig_calibration: the rig's calibration and rig.yaml."""

import copy
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.rig_calibration import (
    LaserPlane,
    RigCalibration,
    load_rig_calibration,
    save_rig_calibration,
)
from stripescan.utils.transforms import pose_to_matrix
from stripescan.utils.validation import FieldError
from tests.helpers.yaml_edits import delete_field, set_field

# --- the rig in memory -----------------------------------------------------------------------


def make_rig(**changes) -> RigCalibration:
    arguments = {
        "name": "sim-rig",
        "cameras": (
            CameraModel.from_fov("cam0", 640, 480, 60.0, dist=[0.1, -0.02, 1e-3, 0.0, 0.0]),
            CameraModel.from_fov("cam1", 640, 480, 62.0, distortion_model="rational_polynomial"),
        ),
        "T_sensor_cam": (
            pose_to_matrix([-60.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]),
            pose_to_matrix([60.0, 1.5, -2.0], Rotation.from_euler("y", -0.2).as_quat()),
        ),
        "lasers": (
            LaserPlane(0, [1.0, 0.0, 0.0], 0.0),
            LaserPlane(1, [0.8, 0.0, 0.6], 12.5),
            LaserPlane(2, [0.8, 0.0, -0.6], -12.5),
        ),
        "T_flange_sensor": pose_to_matrix([0.0, 0.0, 150.0], [0.0, 0.0, 1.0, 0.0]),
    }
    arguments.update(changes)
    return RigCalibration(**arguments)


def test_signed_distance():
    plane = LaserPlane(0, [0.0, 0.0, 1.0], 10.0)
    assert plane.signed_distance([1.0, 2.0, 15.0]) == 5.0
    np.testing.assert_array_equal(
        plane.signed_distance([[0.0, 0.0, 0.0], [3.0, 4.0, 10.0]]), [-10.0, 0.0]
    )


def test_camera_lookup_and_flange_transform():
    rig = make_rig()
    assert rig.camera("cam1") == 1
    with pytest.raises(KeyError, match="cam0, cam1"):
        rig.camera("cam7")
    point_cam = np.array([1.0, 2.0, 300.0, 1.0])
    expected = rig.T_flange_sensor @ (rig.T_sensor_cam[1] @ point_cam)
    np.testing.assert_allclose(rig.T_flange_cam(1) @ point_cam, expected, atol=1e-12)


def test_rig_stores_read_only_copies():
    T = np.eye(4)
    rig = make_rig(T_flange_sensor=T, lasers=[LaserPlane(0, [0.0, 1.0, 0.0], 1.0)])
    T[0, 3] = 5.0
    assert rig.T_flange_sensor[0, 3] == 0.0
    assert isinstance(rig.lasers, tuple)
    with pytest.raises(ValueError):
        rig.T_sensor_cam[0][0, 3] = 1.0
    with pytest.raises(ValueError):
        rig.lasers[0].normal[0] = 1.0


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"T_sensor_cam": (np.eye(4),)}, "T_sensor_cam"),
        ({"T_flange_sensor": np.diag([1.0, 1.0, -1.0, 1.0])}, "T_flange_sensor"),
        ({"lasers": (LaserPlane(1, [1, 0, 0], 0), LaserPlane(1, [0, 1, 0], 0))}, "lasers"),
        ({"stripe_orientation": "diagonal"}, "stripe_orientation"),
        ({"cameras": ()}, "cameras"),
        ({"name": ""}, "name"),
    ],
)
def test_invalid_rigs_name_the_field(changes, field):
    with pytest.raises(ValueError, match=rf"^{field}"):
        make_rig(**changes)


@pytest.mark.parametrize("name", ["../up", "left/cam", ".hidden", "a b"])
def test_camera_names_must_be_file_names(name):
    camera = CameraModel.from_fov(name, 64, 48, 60.0)
    with pytest.raises(ValueError, match="file names"):
        make_rig(cameras=(camera,), T_sensor_cam=(np.eye(4),))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"id": 0, "normal": [0.93, 0.0, 0.0], "offset_mm": 0.0}, "normal"),
        ({"id": 0, "normal": [0.0, 1.0], "offset_mm": 0.0}, "normal"),
        ({"id": -1, "normal": [0.0, 1.0, 0.0], "offset_mm": 0.0}, "id"),
        ({"id": 0, "normal": [0.0, 1.0, 0.0], "offset_mm": np.inf}, "offset_mm"),
    ],
)
def test_invalid_laser_planes_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field}"):
        LaserPlane(**kwargs)


# --- rig.yaml --------------------------------------------------------------------------------

positions = st.lists(st.floats(-2000.0, 2000.0), min_size=3, max_size=3)
# Drawn away from zero so that normalising is well conditioned.
directions = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=4).filter(
    lambda v: np.linalg.norm(v) > 0.1
)


def unit(v) -> np.ndarray:
    return np.asarray(v) / np.linalg.norm(v)


def rigid_transforms():
    return st.builds(
        lambda p, q: pose_to_matrix(p, unit(q)),
        positions,
        directions.filter(lambda v: len(v) == 4),
    )


@st.composite
def rigs(draw) -> RigCalibration:
    n_cameras = draw(st.integers(1, 3))
    cameras = tuple(
        CameraModel.from_fov(f"cam{k}", 640, 480, draw(st.floats(20.0, 120.0)))
        for k in range(n_cameras)
    )
    ids = draw(st.lists(st.integers(0, 15), max_size=4, unique=True))
    lasers = tuple(
        LaserPlane(
            i,
            unit(draw(directions.filter(lambda v: len(v) == 3))),
            draw(st.floats(-500.0, 500.0)),
        )
        for i in ids
    )
    return RigCalibration(
        draw(st.sampled_from(["sim-rig", "welder 2", "yes", "1.0"])),
        cameras,
        tuple(draw(rigid_transforms()) for _ in cameras),
        lasers,
        draw(rigid_transforms()),
        draw(st.sampled_from(["vertical", "horizontal"])),
    )


def assert_same_rig(loaded: RigCalibration, rig: RigCalibration) -> None:
    assert loaded.name == rig.name
    assert loaded.stripe_orientation == rig.stripe_orientation
    assert [c.name for c in loaded.cameras] == [c.name for c in rig.cameras]
    for a, b in zip(loaded.cameras, rig.cameras, strict=True):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.dist, b.dist)
    # Through a quaternion the rotation comes back to rounding, the position exactly.
    for a, b in zip(
        (*loaded.T_sensor_cam, loaded.T_flange_sensor),
        (*rig.T_sensor_cam, rig.T_flange_sensor),
        strict=True,
    ):
        np.testing.assert_allclose(a[:3, :3], b[:3, :3], rtol=0, atol=1e-14)
        np.testing.assert_array_equal(a[:3, 3], b[:3, 3])
    assert [laser.id for laser in loaded.lasers] == [laser.id for laser in rig.lasers]
    for a, b in zip(loaded.lasers, rig.lasers, strict=True):
        np.testing.assert_array_equal(a.normal, b.normal)
        assert a.offset_mm == b.offset_mm


@settings(max_examples=30)  # each example writes and fsyncs up to four files
@given(rigs())
def test_save_load_round_trip(rig):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "rig.yaml"
        save_rig_calibration(rig, path)
        assert sorted(p.name for p in Path(folder).iterdir()) == sorted(
            ["rig.yaml", *(f"{c.name}.yaml" for c in rig.cameras)]
        )
        assert_same_rig(load_rig_calibration(path), rig)


def test_saved_file_layout(tmp_path):
    save_rig_calibration(make_rig(), tmp_path / "calibration" / "rig.yaml")
    document = yaml.safe_load((tmp_path / "calibration" / "rig.yaml").read_text())
    assert document["format_version"] == 1
    assert document["cameras"][1]["camera_info"] == "cam1.yaml"
    assert set(document["cameras"][1]["T_sensor_cam"]) == {"position_mm", "quaternion_xyzw"}
    assert document["cameras"][1]["T_sensor_cam"]["position_mm"] == [60.0, 1.5, -2.0]
    assert document["lasers"][1] == {"id": 1, "normal": [0.8, 0.0, 0.6], "offset_mm": 12.5}


def test_a_pose_may_be_a_matrix(tmp_path):
    rig = make_rig()
    save_rig_calibration(rig, tmp_path / "rig.yaml")
    document = yaml.safe_load((tmp_path / "rig.yaml").read_text())
    T = rig.T_sensor_cam[1].copy()
    T[:3, 3] = [1.0, 2.0, 3.0]
    document["cameras"][1]["T_sensor_cam"] = {"matrix": T.tolist()}
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(document, default_flow_style=None))
    np.testing.assert_array_equal(load_rig_calibration(tmp_path / "rig.yaml").T_sensor_cam[1], T)


def test_save_refuses_a_camera_file_named_like_the_rig_file(tmp_path):
    rig = make_rig(cameras=(CameraModel.from_fov("rig", 64, 48, 60.0),), T_sensor_cam=(np.eye(4),))
    with pytest.raises(ValueError, match="rig file's name"):
        save_rig_calibration(rig, tmp_path / "rig.yaml")
    assert not list(tmp_path.iterdir())


def test_an_error_in_a_camera_file_names_that_file(tmp_path):
    save_rig_calibration(make_rig(), tmp_path / "rig.yaml")
    camera_file = tmp_path / "cam1.yaml"
    camera_file.write_text(camera_file.read_text().replace("rows: 3", "rows: 2", 1))
    with pytest.raises(FieldError) as caught:
        load_rig_calibration(tmp_path / "rig.yaml")
    assert str(caught.value).startswith(f"{camera_file}: field 'camera_matrix.rows'")


IDENTITY_POSE = {"position_mm": [0.0, 0.0, 0.0], "quaternion_xyzw": [0.0, 0.0, 0.0, 1.0]}


def _matrix_pose(T) -> dict:
    return {"matrix": np.asarray(T).tolist()}


def _scaled():
    return _matrix_pose(np.diag([2.0, 2.0, 2.0, 1.0]))


def _bad_last_row():
    T = np.eye(4)
    T[3, 0] = 0.5
    return _matrix_pose(T)


# (change to the document, the field the message must name, words it must contain)
BAD_FILES = {
    "normal wrong length": (set_field("lasers[1].normal", [0.0, 1.0]), "lasers[1].normal", "3"),
    "position wrong length": (
        set_field("cameras[0].T_sensor_cam.position_mm", [1.0, 2.0, 3.0, 4.0]),
        "cameras[0].T_sensor_cam.position_mm",
        "expected 3 numbers, got 4",
    ),
    "matrix wrong shape": (
        set_field("T_flange_sensor", {"matrix": np.eye(4)[:3].tolist()}),
        "T_flange_sensor.matrix",
        "4 rows of 4 numbers",
    ),
    "matrix row wrong length": (
        set_field("T_flange_sensor", {"matrix": [[1, 0, 0], *np.eye(4)[1:].tolist()]}),
        "T_flange_sensor.matrix[0]",
        "4 numbers",
    ),
    "non-numeric offset": (set_field("lasers[0].offset_mm", "far"), "lasers[0].offset_mm", "'far'"),
    "non-numeric element": (
        set_field("cameras[1].T_sensor_cam.quaternion_xyzw", [0, 0, "x", 1]),
        "cameras[1].T_sensor_cam.quaternion_xyzw[2]",
        "a number",
    ),
    "bool as number": (set_field("lasers[0].offset_mm", True), "lasers[0].offset_mm", "number"),
    "non-unit normal": (
        set_field("lasers[1].normal", [0.93, 0.0, 0.0]),
        "lasers[1].normal",
        "expected a unit vector (norm 1 ± 1e-06), got norm 0.93",
    ),
    "non-unit quaternion": (
        set_field("cameras[1].T_sensor_cam.quaternion_xyzw", [0.0, 0.0, 0.0, 1.00001]),
        "cameras[1].T_sensor_cam.quaternion_xyzw",
        "norm 1.00001",
    ),
    "scaled matrix": (set_field("T_flange_sensor", _scaled()), "T_flange_sensor.matrix", "R^T R"),
    "reflecting matrix": (
        set_field("cameras[0].T_sensor_cam", _matrix_pose(np.diag([1.0, 1.0, -1.0, 1.0]))),
        "cameras[0].T_sensor_cam.matrix",
        "det R = -1",
    ),
    "matrix last row": (
        set_field("T_flange_sensor", _bad_last_row()),
        "T_flange_sensor.matrix",
        "last row [0.5, 0.0, 0.0, 1.0]",
    ),
    "matrix and quaternion": (
        set_field("T_flange_sensor", {**IDENTITY_POSE, **_matrix_pose(np.eye(4))}),
        "T_flange_sensor",
        "not both",
    ),
    "unknown top-level key": (set_field("colour", "red"), "colour", "format_version, name"),
    "unknown pose key": (
        set_field("cameras[0].T_sensor_cam.rotation", [0, 0, 0]),
        "cameras[0].T_sensor_cam.rotation",
        "position_mm, quaternion_xyzw, matrix",
    ),
    "unknown laser key": (set_field("lasers[2].power_mw", 5), "lasers[2].power_mw", "offset_mm"),
    "missing top-level key": (delete_field("T_flange_sensor"), "T_flange_sensor", "missing"),
    "missing camera key": (
        delete_field("cameras[1].camera_info"),
        "cameras[1].camera_info",
        "missing",
    ),
    "missing quaternion": (
        delete_field("T_flange_sensor.quaternion_xyzw"),
        "T_flange_sensor.quaternion_xyzw",
        "missing",
    ),
    "missing laser key": (delete_field("lasers[0].offset_mm"), "lasers[0].offset_mm", "missing"),
    "format version": (set_field("format_version", 3), "format_version", "expected 1 to 2, got 3"),
    "absolute camera_info": (
        set_field("cameras[0].camera_info", "/etc/cam0.yaml"),
        "cameras[0].camera_info",
        "inside it",
    ),
    "camera_info up a level": (
        set_field("cameras[0].camera_info", "../cam0.yaml"),
        "cameras[0].camera_info",
        "inside it",
    ),
    "camera_info down and up": (
        set_field("cameras[1].camera_info", "sub/../../cam1.yaml"),
        "cameras[1].camera_info",
        "inside it",
    ),
    "camera_info missing": (
        set_field("cameras[1].camera_info", "cam9.yaml"),
        "cameras[1].camera_info",
        "an existing camera_info file",
    ),
    "duplicate laser id": (set_field("lasers[2].id", 0), "lasers[2].id", "no other laser"),
    "negative laser id": (set_field("lasers[0].id", -1), "lasers[0].id", ">= 0"),
    "duplicate camera name": (
        lambda d: d["cameras"][1].update(name="cam0", camera_info="cam0.yaml"),
        "cameras[1].name",
        "no other camera",
    ),
    "camera name differs from its file": (
        set_field("cameras[1].name", "cam2"),
        "cameras[1].name",
        "camera_name of cam1.yaml ('cam1')",
    ),
    "stripe orientation": (
        set_field("stripe_orientation", "diagonal"),
        "stripe_orientation",
        "vertical, horizontal",
    ),
    "no cameras": (set_field("cameras", []), "cameras", "one or more"),
    "lasers not a list": (set_field("lasers", {"id": 0}), "lasers", "a list"),
}


@pytest.mark.parametrize("case", BAD_FILES, ids=str)
def test_bad_rig_files_name_the_file_and_the_field(tmp_path, case):
    change, field, words = BAD_FILES[case]
    path = tmp_path / "rig.yaml"
    save_rig_calibration(make_rig(), path)
    original = yaml.safe_load(path.read_text())
    document = copy.deepcopy(original)
    change(document)
    assert document != original
    path.write_text(yaml.safe_dump(document, default_flow_style=None, allow_unicode=True))
    with pytest.raises(FieldError) as caught:
        load_rig_calibration(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: field '{field}': expected"), message
    assert words in message, message
    assert caught.value.field == field


def test_stripe_orientation_defaults_to_vertical(tmp_path):
    path = tmp_path / "rig.yaml"
    save_rig_calibration(make_rig(stripe_orientation="horizontal"), path)
    document = yaml.safe_load(path.read_text())
    del document["stripe_orientation"]
    path.write_text(yaml.safe_dump(document))
    assert load_rig_calibration(path).stripe_orientation == "vertical"


@pytest.mark.parametrize("text", ["- a\n- list\n", "name: [unclosed\n"])
def test_bad_rig_documents_name_the_file(tmp_path, text):
    path = tmp_path / "rig.yaml"
    path.write_text(text)
    with pytest.raises(FieldError) as caught:
        load_rig_calibration(path)
    assert str(caught.value).startswith(f"{path}: expected")
