"""MCAP export: a session as standard ROS 2 messages, read back by an independent reader
(mcap_ros2, which decodes from the schemas in the file, not from our serializer)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

from stripescan.cli import main
from stripescan.drivers.session import SessionReader
from stripescan.interop.mcap_export import export_mcap
from stripescan.modeling.mesh_export import write_model_mesh
from stripescan.triangulation.ply import write_points_ply
from stripescan.workflows.session_triangulation import session_calibration
from tests.conftest import SESSIONS

FIXTURE = SESSIONS / "fig10"


def _messages(path: Path) -> dict[str, list]:
    """(log time, schema name, decoded message) per topic."""
    topics = defaultdict(list)
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            topics[channel.topic].append((message.log_time, schema.name, decoded))
    return topics


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> tuple[Path, dict[str, list]]:
    folder = tmp_path_factory.mktemp("mcap")
    model = folder / "replay"
    model.mkdir()
    write_points_ply(
        model / "points.ply",
        np.array([[100.0, 200.0, 300.0], [400, 500, 600]]),
        {"hits": np.ones(2)},
    )
    nodes = np.array([[0.0, 0.0, 0.0], [1000.0, 0.0, 0.0], [0.0, 1000.0, 0.0]])
    write_model_mesh(model / "model-50.ply", nodes, np.array([[0, 1, 2]]), np.zeros(3, np.int64),
                     np.array([[0, 1], [1, 2], [0, 2]]))  # fmt: skip
    out = folder / "fig10.mcap"
    assert main(["export", str(FIXTURE), "--mcap", str(out), "--model", str(model)]) == 0
    return out, _messages(out)


def test_every_frame_comes_back_as_an_image_with_its_camera_info_and_laser(exported):
    _, topics = exported
    session = SessionReader(FIXTURE)
    images = {(t, m.header.frame_id): m for t, _, m in topics["/cam0/image_raw"]}
    images |= {(t, m.header.frame_id): m for t, _, m in topics["/cam1/image_raw"]}
    assert len(images) == len(session.frames)
    lasers = {t: m.data for t, _, m in topics["/stripescan/laser"]}
    for frame in session.frames[::17]:
        image = images[(frame.t_ns, frame.camera)]
        assert image.encoding == "mono8" and (image.height, image.width) == (480, 640)
        pixels = np.frombuffer(bytes(image.data), np.uint8).reshape(480, 640)
        assert np.array_equal(pixels, session.read_image(frame))
        assert lasers[frame.t_ns] == frame.laser
    rig = session_calibration(session)
    (_, schema, info), *_ = topics["/cam0/camera_info"]
    assert schema == "sensor_msgs/msg/CameraInfo"
    assert np.allclose(np.reshape(info.k, (3, 3)), rig.cameras[0].K)
    assert info.distortion_model == rig.cameras[0].distortion_model


def test_the_transforms_chain_world_flange_sensor_and_cameras_in_metres(exported):
    _, topics = exported
    session = SessionReader(FIXTURE)
    rig = session_calibration(session)
    ((_, _, static),) = topics["/tf_static"]
    edges = {(t.header.frame_id, t.child_frame_id): t.transform for t in static.transforms}
    assert set(edges) == {("flange", "sensor"), ("sensor", "cam0"), ("sensor", "cam1")}
    hand_eye = edges[("flange", "sensor")]
    assert 1000 * hand_eye.translation.x == pytest.approx(rig.T_flange_sensor[0, 3])
    poses = {t: m.transforms[0] for t, _, m in topics["/tf"]}
    frame = session.frames[40]
    world_flange = poses[frame.t_ns]
    assert (world_flange.header.frame_id, world_flange.child_frame_id) == ("world", "flange")
    position = world_flange.transform.translation
    assert 1000 * np.array([position.x, position.y, position.z]) == pytest.approx(frame.pose[:3])
    q = world_flange.transform.rotation
    assert Rotation.from_quat([q.x, q.y, q.z, q.w]).approx_equal(Rotation.from_quat(frame.pose[3:]))


def test_a_replays_points_and_model_come_as_a_cloud_and_markers(exported):
    _, topics = exported
    ((_, _, cloud),) = topics["/stripescan/points"]
    assert cloud.header.frame_id == "world" and cloud.width == 2
    xyz = np.frombuffer(bytes(cloud.data), "<f4").reshape(-1, 3)
    assert np.allclose(xyz, [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    ((_, schema, markers),) = topics["/stripescan/model"]
    assert schema == "visualization_msgs/msg/MarkerArray"
    (marker,) = markers.markers
    assert marker.type == 11 and marker.ns == "model-50"  # TRIANGLE_LIST
    assert [(p.x, p.y, p.z) for p in marker.points] == [(0, 0, 0), (1, 0, 0), (0, 1, 0)]


def test_an_export_never_overwrites_and_leaves_nothing_when_it_fails(tmp_path, capsys):
    out = tmp_path / "there.mcap"
    out.write_bytes(b"keep")
    assert main(["export", str(FIXTURE), "--mcap", str(out)]) == 2
    assert out.read_bytes() == b"keep" and "never overwrites" in capsys.readouterr().err
    with pytest.raises(Exception, match="session.yaml"):
        export_mcap(tmp_path / "no-session", tmp_path / "new.mcap")
    assert not list(tmp_path.glob("*new*"))


def test_an_exported_session_imports_back_frame_for_frame(exported, tmp_path):
    recording, _ = exported
    out = tmp_path / "again"
    calibration = FIXTURE / "calibration" / "rig.yaml"
    status = main(["import", "mcap", str(recording), "--calibration", str(calibration),
                   "--out", str(out), "--quiet"])  # fmt: skip
    assert status == 0
    original, imported = SessionReader(FIXTURE), SessionReader(out)
    assert imported.source == {"importer": "mcap", "from": str(recording), "lossy": False}
    assert len(imported.frames) == len(original.frames)
    key = lambda f: (f.sweep, f.camera, f.laser)  # noqa: E731
    by_key = {key(f): f for f in original.frames}
    for frame in imported.frames:
        before = by_key[key(frame)]
        assert frame.t_ns == before.t_ns
        assert np.allclose(frame.pose[:3], before.pose[:3], atol=1e-6)  # through metres
        assert Rotation.from_quat(frame.pose[3:]).approx_equal(Rotation.from_quat(before.pose[3:]))
        assert np.array_equal(imported.read_image(frame), original.read_image(before))


def test_a_recording_without_the_laser_state_is_refused_by_name(exported, tmp_path, capsys):
    recording, _ = exported
    status = main(["import", "mcap", str(recording), "--calibration",
                   str(FIXTURE / "calibration" / "rig.yaml"), "--laser-topic", "/nope",
                   "--out", str(tmp_path / "s"), "--quiet"])  # fmt: skip
    assert status == 2 and not (tmp_path / "s").exists()
    assert "/nope: expected the laser lit for each image" in capsys.readouterr().err
