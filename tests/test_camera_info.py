"""Tests of calibration.camera_info: ROS camera_info files, read by PyYAML and by OpenCV."""

import string
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from stripescan.calibration.camera_info import read_camera_info, write_camera_info
from stripescan.calibration.camera_model import DISTORTION_MODELS, CameraModel
from stripescan.utils.validation import FieldError
from tests.helpers.yaml_edits import delete_field, set_field

# Numbers whose YAML spelling is easy to get wrong: exponents ("1e-05" is a string to PyYAML),
# values repr prints in 17 digits, a negative zero.
TRICKY_DIST = [1e-05, -0.12345678901234568, 1e-17, -0.0, 1e20, 0.1, 2.5e-300, -7.0]


def tricky_camera(model: str) -> CameraModel:
    K = [[1234.5678901234567, 0.0, 639.3], [0.0, 1e3, 511.75], [0.0, 0.0, 1.0]]
    return CameraModel("cam0", 1280, 1024, K, TRICKY_DIST[: DISTORTION_MODELS[model]], model)


finite = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def any_cameras(draw) -> CameraModel:
    model = draw(st.sampled_from(sorted(DISTORTION_MODELS)))
    positive = st.floats(1e-3, 1e6)
    K = [[draw(positive), 0.0, draw(finite)], [0.0, draw(positive), draw(finite)], [0, 0, 1]]
    dist = draw(st.lists(finite, min_size=DISTORTION_MODELS[model], max_size=8))
    name = draw(st.text(string.ascii_letters + string.digits + " _-.:#'\"", min_size=1))
    width, height = draw(st.integers(1, 10_000)), draw(st.integers(1, 10_000))
    return CameraModel(name, width, height, K, dist[: DISTORTION_MODELS[model]], model)


def assert_same_camera(a: CameraModel, b: CameraModel) -> None:
    assert (a.name, a.width, a.height, a.distortion_model) == (
        b.name,
        b.width,
        b.height,
        b.distortion_model,
    )
    np.testing.assert_array_equal(a.K, b.K)  # exact: every float is written by repr
    np.testing.assert_array_equal(a.dist, b.dist)
    # Distinguishes -0.0 from 0.0, which array_equal does not.
    assert np.signbit(a.dist).tolist() == np.signbit(b.dist).tolist()


@settings(max_examples=50)  # each example writes and fsyncs a file
@given(any_cameras())
def test_write_read_round_trip_is_exact(camera):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "cam.yaml"
        write_camera_info(camera, path)
        assert_same_camera(read_camera_info(path), camera)


@pytest.mark.parametrize("model", sorted(DISTORTION_MODELS))
def test_round_trip_of_tricky_numbers(tmp_path, model):
    camera = tricky_camera(model)
    write_camera_info(camera, tmp_path / "cam0.yaml")
    assert_same_camera(read_camera_info(tmp_path / "cam0.yaml"), camera)


@pytest.mark.parametrize("model", sorted(DISTORTION_MODELS))
def test_opencv_filestorage_reads_the_written_file(tmp_path, model):
    camera = tricky_camera(model)
    path = tmp_path / "cam0.yaml"
    write_camera_info(camera, path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        assert fs.isOpened()
        assert fs.getNode("camera_name").string() == "cam0"
        assert fs.getNode("distortion_model").string() == model
        assert (fs.getNode("image_width").real(), fs.getNode("image_height").real()) == (1280, 1024)
        # As an OpenCV matrix ...
        np.testing.assert_array_equal(fs.getNode("camera_matrix").mat(), camera.K)
        np.testing.assert_array_equal(
            fs.getNode("distortion_coefficients").mat(), camera.dist.reshape(1, -1)
        )
        # ... and as ROS rows/cols/data.
        data = fs.getNode("camera_matrix").getNode("data")
        assert [data.at(i).real() for i in range(data.size())] == camera.K.ravel().tolist()
        P = fs.getNode("projection_matrix").mat()
        np.testing.assert_array_equal(P, np.hstack([camera.K, np.zeros((3, 1))]))
        np.testing.assert_array_equal(fs.getNode("rectification_matrix").mat(), np.eye(3))
    finally:
        fs.release()


def test_pyyaml_reads_the_written_file_as_ros_fields(tmp_path):
    camera = tricky_camera("plumb_bob")
    write_camera_info(camera, tmp_path / "cam0.yaml")
    document = yaml.safe_load((tmp_path / "cam0.yaml").read_text())
    assert document["camera_matrix"]["rows"] == 3 and document["camera_matrix"]["cols"] == 3
    assert document["camera_matrix"]["data"] == camera.K.ravel().tolist()
    assert document["distortion_coefficients"]["data"] == TRICKY_DIST[:5]
    assert document["projection_matrix"]["cols"] == 4


# As camera_calibration's cameracalibrator writes it (no dt keys, a rectified projection),
# with one coefficient in YAML 1.2 exponent form, as yaml-cpp writes it.
ROS_FILE = """\
image_width: 1280
image_height: 1024
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [1052.284149, 0.000000, 643.609717, 0.000000, 1049.913536, 511.148742, 0.000000, 0.000000, 1.000000]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.309219, 0.104683, 1e-05, -0.000212, 0.000000]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.000000, 0.000000, 0.000000, 0.000000, 1.000000, 0.000000, 0.000000, 0.000000, 1.000000]
projection_matrix:
  rows: 3
  cols: 4
  data: [949.497, 0.000000, 645.28, 0.000000, 0.000000, 989.27, 512.72, 0.000000, 0.000000, 0.000000, 1.000000, 0.000000]
"""  # noqa: E501


def test_reads_a_ros_file_written_by_hand(tmp_path):
    path = tmp_path / "narrow_stereo.yaml"
    path.write_text(ROS_FILE)
    camera = read_camera_info(path)
    assert (camera.name, camera.width, camera.height) == ("narrow_stereo", 1280, 1024)
    assert camera.distortion_model == "plumb_bob"
    np.testing.assert_array_equal(
        camera.K, [[1052.284149, 0, 643.609717], [0, 1049.913536, 511.148742], [0, 0, 1]]
    )
    np.testing.assert_array_equal(camera.dist, [-0.309219, 0.104683, 1e-05, -0.000212, 0.0])


def test_keys_that_ros_does_not_write_are_ignored(tmp_path):
    path = tmp_path / "cam.yaml"
    path.write_text(ROS_FILE + "binning_x: 1\n")
    assert read_camera_info(path).name == "narrow_stereo"


K_DATA = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
NOT_A_ROTATION = [2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
BAD_LAST_ROW = [500.0, 0.0, 320.0, 0.0, 0.0, 500.0, 240.0, 0.0, 1.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize(
    ("field", "value", "field_in_message", "words"),
    [
        ("camera_matrix", None, "camera_matrix", "missing"),
        ("projection_matrix", None, "projection_matrix", "missing"),
        ("camera_matrix.data", K_DATA[:8], "camera_matrix.data", "expected 9 numbers, got 8"),
        ("camera_matrix.data", 5, "camera_matrix.data", "not a list"),
        ("camera_matrix.data", [*K_DATA[:3], "x", *K_DATA[4:]], "camera_matrix.data[3]", "number"),
        ("camera_matrix.data", [*K_DATA[:8], 2.0], "camera_matrix.data", "last row"),
        ("camera_matrix.data", [-5.0, *K_DATA[1:]], "camera_matrix.data", "fx, fy > 0"),
        ("camera_matrix.data", [*K_DATA[:3], True, *K_DATA[4:]], "camera_matrix.data[3]", "number"),
        ("camera_matrix.data", [*K_DATA[:8], float("nan")], "camera_matrix.data[8]", "finite"),
        ("camera_matrix.rows", 2, "camera_matrix.rows", "expected 3, got 2"),
        ("camera_matrix.dt", "f", "camera_matrix.dt", "'d'"),
        ("camera_matrix.type", "opencv-matrix", "camera_matrix.type", "unknown key"),
        ("camera_matrix", [1, 2, 3], "camera_matrix", "a mapping"),
        ("distortion_coefficients.cols", 4, "distortion_coefficients.cols", "5 for plumb_bob"),
        ("distortion_coefficients.data", [0.0] * 4, "distortion_coefficients.data", "5 numbers"),
        ("distortion_model", "fisheye", "distortion_model", "rational_polynomial, equidistant"),
        ("distortion_model", "equidistant", "distortion_coefficients.cols", "4 for equidistant"),
        ("distortion_model", "rational_polynomial", "distortion_coefficients.cols", "8"),
        ("projection_matrix.cols", 3, "projection_matrix.cols", "expected 4, got 3"),
        ("rectification_matrix.data", [1.0] * 8, "rectification_matrix.data", "9 numbers"),
        (
            "rectification_matrix.data",
            NOT_A_ROTATION,
            "rectification_matrix.data",
            "a rotation",
        ),
        (
            "projection_matrix.data",
            BAD_LAST_ROW,
            "projection_matrix.data",
            "[0, 0, 1, 0]",
        ),
        ("image_width", -3, "image_width", "integer >= 1"),
        ("image_height", 480.0, "image_height", "an integer"),
        ("camera_name", "", "camera_name", "non-empty string"),
    ],
)
def test_bad_fields_name_the_file_and_the_field(tmp_path, field, value, field_in_message, words):
    path = tmp_path / "cam0.yaml"
    write_camera_info(CameraModel("cam0", 640, 480, np.reshape(K_DATA, (3, 3)), [0.0] * 5), path)
    document = yaml.safe_load(path.read_text())
    (delete_field(field) if value is None else set_field(field, value))(document)
    path.write_text(yaml.safe_dump(document, default_flow_style=None))
    with pytest.raises(FieldError) as caught:
        read_camera_info(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: field '{field_in_message}': expected")
    assert words in message
    assert (caught.value.path, caught.value.field) == (path, field_in_message)


@pytest.mark.parametrize(
    ("text", "words"),
    [("- just\n- a list\n", "a mapping"), ("camera_matrix: [1, 2\n", "valid YAML")],
)
def test_bad_documents_name_the_file(tmp_path, text, words):
    path = tmp_path / "cam0.yaml"
    path.write_text(text)
    with pytest.raises(FieldError, match=words) as caught:
        read_camera_info(path)
    assert str(caught.value).startswith(f"{path}: expected")
