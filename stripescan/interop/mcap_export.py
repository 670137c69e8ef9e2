"""A session, and the model made of it, as one MCAP file of standard ROS 2 messages.

Written with the ``mcap`` library; each message is serialized as CDR by ``rosbags`` from the
ROS 2 Humble definitions, which go into the file as ``ros2msg`` schemas, so that Foxglove,
``ros2 bag`` (its mcap storage) and any MCAP reader open it without a ROS install. Lengths in
metres and frames as ROS has them (REP 103, REP 105); stamps are each frame's CLOCK_REALTIME
time where the session holds one, else its capture time.

Topics:

- ``/tf_static`` (``tf2_msgs/msg/TFMessage``), once: ``flange → sensor`` (the hand–eye) and
  ``sensor → camK`` for each camera, from the session's calibration;
- ``/tf``: ``world → flange`` at every frame time, the frame's recorded pose;
- ``/camK/image_raw`` (``sensor_msgs/msg/Image``, ``mono8``, or ``bgr8`` for a colour camera)
  and ``/camK/camera_info`` (``sensor_msgs/msg/CameraInfo``: K, the distortion, R and P);
- ``/stripescan/laser`` (``std_msgs/msg/Int32``) at every frame time: the laser that was lit
  (-1: none), without which the frames cannot be brought back as a session;
- with a model folder (a replay's output, or SESSION/model of a scan that grew one):
  ``/stripescan/points`` (``sensor_msgs/msg/PointCloud2``, x y z float32 in the world frame:
  its ``points.ply``, else its ``voxels.ply``) and ``/stripescan/model``
  (``visualization_msgs/msg/MarkerArray``: each ``model-N.ply`` mesh as a triangle list, its
  vertices coloured by obstacle), stamped at the session's last frame.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

from stripescan.calibration.camera_info import read_rectification
from stripescan.calibration.rectification import Rectification
from stripescan.drivers.session import SessionReader
from stripescan.drivers.session.session_format import FrameRecord
from stripescan.triangulation.ply import read_ply_fields
from stripescan.utils.transforms import matrix_to_pose
from stripescan.workflows.session_triangulation import session_calibration

MM_PER_M = 1000.0
FLOAT32 = 7  # sensor_msgs/msg/PointField.FLOAT32
WORLD, FLANGE, SENSOR = "world", "flange", "sensor"
LASER_TOPIC = "/stripescan/laser"
POINTS_TOPIC = "/stripescan/points"
MODEL_TOPIC = "/stripescan/model"
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
_T = TYPESTORE.types


def image_topic(camera: str) -> str:
    return f"/{camera}/image_raw"


def camera_info_topic(camera: str) -> str:
    return f"/{camera}/camera_info"


@dataclass(frozen=True)
class ExportSummary:
    """What :func:`export_mcap` wrote: messages per topic, and the file's size in bytes."""

    path: Path
    messages: dict[str, int]
    bytes: int


def export_mcap(
    session: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    model_dir: str | os.PathLike[str] | None = None,
) -> ExportSummary:
    """Write ``session`` (with the points and meshes of ``model_dir``, when given) to the MCAP
    file ``out``, which must not exist; it appears whole or not at all."""
    reader = SessionReader(session)
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out}: exists; an export never overwrites a file")
    rig = session_calibration(reader)
    partial = out.with_name(f".{out.name}.partial")
    counts: dict[str, int] = {}
    try:
        with open(partial, "wb") as stream:
            writer = _TopicWriter(stream, counts)
            first_ns = min(_stamp(frame) for frame in reader.frames) if reader.frames else 0
            writer.write(
                "/tf_static", "tf2_msgs/msg/TFMessage", _static_tf(rig, first_ns), first_ns
            )
            infos = {camera.name: _camera_info(reader, rig, camera) for camera in rig.cameras}
            laser_stamps: set[int] = set()
            pose_stamps: set[int] = set()
            for frame in reader.frames:
                stamp = _stamp(frame)
                if stamp not in pose_stamps:
                    pose_stamps.add(stamp)
                    tf = _T["tf2_msgs/msg/TFMessage"](
                        transforms=[_transform(WORLD, FLANGE, frame.T_world_flange, stamp)]
                    )
                    writer.write("/tf", "tf2_msgs/msg/TFMessage", tf, stamp)
                if stamp not in laser_stamps:
                    laser_stamps.add(stamp)
                    laser = _T["std_msgs/msg/Int32"](data=int(frame.laser))
                    writer.write(LASER_TOPIC, "std_msgs/msg/Int32", laser, stamp)
                image = reader.read_image(frame)
                writer.write(image_topic(frame.camera), "sensor_msgs/msg/Image",
                             _image(image, frame.camera, stamp), stamp)  # fmt: skip
                info = infos[frame.camera]
                info.header.stamp = _time(stamp)
                writer.write(camera_info_topic(frame.camera), "sensor_msgs/msg/CameraInfo", info,
                             stamp)  # fmt: skip
            if model_dir is not None:
                last_ns = max(pose_stamps, default=first_ns)
                for topic, typename, message in _model_messages(Path(model_dir), last_ns):
                    writer.write(topic, typename, message, last_ns)
            writer.finish()
        os.replace(partial, out)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return ExportSummary(out, counts, out.stat().st_size)


class _TopicWriter:
    """An MCAP writer that registers each message type's schema and each topic's channel the
    first time they are written."""

    def __init__(self, stream: Any, counts: dict[str, int]) -> None:
        self.writer = Writer(stream, compression=CompressionType.ZSTD)
        self.writer.start(profile="ros2", library="stripescan")
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.counts = counts

    def write(self, topic: str, typename: str, message: Any, stamp_ns: int) -> None:
        if typename not in self.schemas:
            text, _ = TYPESTORE.generate_msgdef(typename, ros_version=2)
            self.schemas[typename] = self.writer.register_schema(
                name=typename, encoding="ros2msg", data=text.encode("utf-8")
            )
        if topic not in self.channels:
            self.channels[topic] = self.writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self.schemas[typename]
            )
        data = TYPESTORE.serialize_cdr(message, typename)
        self.writer.add_message(
            channel_id=self.channels[topic],
            log_time=stamp_ns,
            data=bytes(data),
            publish_time=stamp_ns,
            sequence=self.counts.get(topic, 0),
        )
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def finish(self) -> None:
        self.writer.finish()


def _stamp(frame: FrameRecord) -> int:
    return frame.t_ns if frame.t_realtime_ns is None else frame.t_realtime_ns


def _time(stamp_ns: int) -> Any:
    return _T["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)


def _header(frame_id: str, stamp_ns: int) -> Any:
    return _T["std_msgs/msg/Header"](stamp=_time(stamp_ns), frame_id=frame_id)


def _transform(parent: str, child: str, T_mm: np.ndarray, stamp_ns: int) -> Any:
    """``geometry_msgs/msg/TransformStamped`` of ``child`` in ``parent`` (4x4, mm → m)."""
    position, quaternion = matrix_to_pose(T_mm)
    x, y, z = (float(v) / MM_PER_M for v in position)
    qx, qy, qz, qw = (float(v) for v in quaternion)
    return _T["geometry_msgs/msg/TransformStamped"](
        header=_header(parent, stamp_ns),
        child_frame_id=child,
        transform=_T["geometry_msgs/msg/Transform"](
            translation=_T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
            rotation=_T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        ),
    )


def _static_tf(rig: Any, stamp_ns: int) -> Any:
    transforms = [_transform(FLANGE, SENSOR, rig.T_flange_sensor, stamp_ns)]
    for camera, T in zip(rig.cameras, rig.T_sensor_cam, strict=True):
        transforms.append(_transform(SENSOR, camera.name, T, stamp_ns))
    return _T["tf2_msgs/msg/TFMessage"](transforms=transforms)


def _camera_info(reader: SessionReader, rig: Any, camera: Any) -> Any:
    """The CameraInfo of ``camera``: its rectification from the session's camera_info file
    where there is one, else none (R the identity, P = [K | 0])."""
    info_file = reader.calibration_dir / f"{camera.name}.yaml"
    rectification = (
        read_rectification(info_file) if info_file.is_file() else Rectification.none(camera)
    )
    P = rectification.P.copy()
    P[:, 3] /= MM_PER_M
    return _T["sensor_msgs/msg/CameraInfo"](
        header=_header(camera.name, 0),
        height=camera.height,
        width=camera.width,
        distortion_model=camera.distortion_model,
        d=np.asarray(camera.dist, dtype=np.float64).ravel(),
        k=np.asarray(camera.K, dtype=np.float64).ravel(),
        r=np.asarray(rectification.R, dtype=np.float64).ravel(),
        p=P.ravel(),
        binning_x=0,
        binning_y=0,
        roi=_T["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )


def _image(image: np.ndarray, camera: str, stamp_ns: int) -> Any:
    colour = image.ndim == 3
    return _T["sensor_msgs/msg/Image"](
        header=_header(camera, stamp_ns),
        height=image.shape[0],
        width=image.shape[1],
        encoding="bgr8" if colour else "mono8",
        is_bigendian=0,
        step=image.shape[1] * (3 if colour else 1),
        data=np.ascontiguousarray(image).reshape(-1),
    )


def _model_messages(folder: Path, stamp_ns: int) -> Iterator[tuple[str, str, Any]]:
    """The point cloud and the model's meshes of a replay's (or a live model's) folder."""
    clouds = [folder / name for name in ("points.ply", "voxels.ply") if (folder / name).is_file()]
    if clouds:
        cloud = clouds[0]
        points, _ = read_ply_fields(cloud)
        yield POINTS_TOPIC, "sensor_msgs/msg/PointCloud2", _point_cloud(points, stamp_ns)
    meshes = [p for p in sorted(folder.glob("model-*.ply")) if p.stem[6:].isdigit()]
    markers = [_mesh_marker(path, k, stamp_ns) for k, path in enumerate(meshes)]
    if markers:
        array = _T["visualization_msgs/msg/MarkerArray"](markers=markers)
        yield MODEL_TOPIC, "visualization_msgs/msg/MarkerArray", array


def _point_cloud(points_mm: np.ndarray, stamp_ns: int) -> Any:
    xyz = (np.asarray(points_mm, dtype=np.float64) / MM_PER_M).astype("<f4")
    fields = [
        _T["sensor_msgs/msg/PointField"](name=name, offset=4 * k, datatype=FLOAT32, count=1)
        for k, name in enumerate("xyz")
    ]
    return _T["sensor_msgs/msg/PointCloud2"](
        header=_header(WORLD, stamp_ns),
        height=1,
        width=len(xyz),
        fields=fields,
        is_bigendian=False,
        point_step=12,
        row_step=12 * len(xyz),
        data=np.frombuffer(xyz.tobytes(), dtype=np.uint8),
        is_dense=True,
    )


def _mesh_marker(path: Path, marker_id: int, stamp_ns: int) -> Any:
    """One ``model-N.ply`` mesh as a TRIANGLE_LIST marker (m), its vertices' colours kept."""
    import open3d as o3d  # only an export with a model needs it

    mesh = o3d.io.read_triangle_mesh(str(path))
    vertices = np.asarray(mesh.vertices) / MM_PER_M
    corners = np.asarray(mesh.triangles).reshape(-1)
    colours = np.asarray(mesh.vertex_colors)
    if len(colours) != len(vertices):
        colours = np.full((len(vertices), 3), 0.7)
    point, colour = _T["geometry_msgs/msg/Point"], _T["std_msgs/msg/ColorRGBA"]
    marker = _T["visualization_msgs/msg/Marker"]
    return marker(
        header=_header(WORLD, stamp_ns),
        ns=path.stem,
        id=marker_id,
        type=marker.TRIANGLE_LIST,
        action=marker.ADD,
        pose=_T["geometry_msgs/msg/Pose"](
            position=point(x=0.0, y=0.0, z=0.0),
            orientation=_T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        scale=_T["geometry_msgs/msg/Vector3"](x=1.0, y=1.0, z=1.0),
        color=colour(r=1.0, g=1.0, b=1.0, a=1.0),
        lifetime=_T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
        frame_locked=False,
        points=[point(x=float(x), y=float(y), z=float(z)) for x, y, z in vertices[corners]],
        colors=[colour(r=float(r), g=float(g), b=float(b), a=1.0) for r, g, b in colours[corners]],
        texture_resource="",
        texture=_T["sensor_msgs/msg/CompressedImage"](
            header=_header("", 0), format="", data=np.zeros(0, np.uint8)
        ),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=_T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False,
    )
