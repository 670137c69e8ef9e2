"""An MCAP recording of ROS 2 messages (images, /tf, the laser state) brought in as a session.

What it reads: each camera's ``sensor_msgs/msg/Image`` topic (``mono8``, ``bgr8`` or
``rgb8``); ``/tf`` (and ``/tf_static``), of which the ``world → flange`` transforms are the
flange's poses, interpolated to each image's stamp (SLERP); and a laser-state topic of
``std_msgs/msg/Int32`` (the laser lit, -1 none), each image taking the state last published at
or before it was logged. The calibration (cameras, laser planes, hand–eye) is a rig.yaml; its
camera names are the session's. A camera's frames with the same laser are its sweeps, in
order. Messages are decoded by ``rosbags`` from the schemas the file holds; what ``stripescan
export`` writes comes back frame for frame.
"""

from __future__ import annotations

import bisect
import os
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from rosbags.typesys import get_types_from_msg

from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.drivers.pose_sources import PoseLog
from stripescan.drivers.session.session_format import format_error
from stripescan.interop.imported_session import ImportSummary, SourceFrame, write_imported_session
from stripescan.interop.mcap_export import LASER_TOPIC, MM_PER_M, TYPESTORE, image_topic

_ENCODINGS = ("mono8", "bgr8", "rgb8")


@dataclass(frozen=True)
class _Image:
    """An image message of ``topic``, logged at ``log_ns`` and stamped ``stamp_ns``."""

    topic: str
    log_ns: int
    stamp_ns: int
    message: Any

    def __str__(self) -> str:
        return f"{self.topic} at {self.stamp_ns} ns"


def import_mcap(
    recording: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    calibration: str | os.PathLike[str],
    topics: Mapping[str, str] | None = None,
    laser_topic: str = LASER_TOPIC,
    world_frame: str = "world",
    flange_frame: str = "flange",
    progress: Callable[[int, int], None] | None = None,
) -> ImportSummary:
    """Write the images of ``recording`` (an MCAP file) into the new session ``out``.

    ``topics`` maps each camera of the rig.yaml ``calibration`` to its image topic (default
    ``/<camera>/image_raw``); ``laser_topic`` carries the laser state; the poses are the
    ``world_frame → flange_frame`` transforms of /tf. Every problem names the file and the
    topic or frame it is about.
    """
    recording = Path(recording)
    rig = load_rig_calibration(calibration)
    topics = dict(topics or {camera.name: image_topic(camera.name) for camera in rig.cameras})
    camera_of = {topic: camera for camera, topic in topics.items()}
    images: list[_Image] = []
    lasers: list[tuple[int, int]] = []  # (log time, laser)
    poses: dict[int, tuple[float, ...]] = {}
    for topic, log_ns, message in _messages(recording, {*topics.values(), laser_topic, "/tf"}):
        if topic == laser_topic:
            lasers.append((log_ns, int(message.data)))
        elif topic == "/tf":
            for transform in message.transforms:
                if (transform.header.frame_id, transform.child_frame_id) == (
                    world_frame,
                    flange_frame,
                ):
                    poses[_ns(transform.header.stamp)] = _pose_mm(transform.transform)
        else:
            images.append(_Image(topic, log_ns, _ns(message.header.stamp), message))
    missing = [topic for topic in topics.values() if not any(i.topic == topic for i in images)]
    if missing:
        raise format_error(recording, "topics", f"images on {sorted(topics.values())}",
                           f"none on {missing}")  # fmt: skip
    if not lasers:
        raise format_error(recording, laser_topic, "the laser lit for each image (Int32)",
                           "no messages: which laser lit each frame is unknown")  # fmt: skip
    if not poses:
        raise format_error(recording, "/tf", f"{world_frame} → {flange_frame} transforms",
                           "none: the frames' poses are unknown")  # fmt: skip
    times = sorted(poses)
    track = PoseLog(times, [poses[t] for t in times], where=f"{recording} /tf")
    lasers.sort()
    laser_times = [t for t, _ in lasers]
    frames, seen = [], {}
    for image in sorted(images, key=lambda i: (i.log_ns, i.topic)):
        at = bisect.bisect_right(laser_times, image.log_ns) - 1
        if at < 0:
            raise format_error(recording, laser_topic, f"a laser state before {image}", "none")
        laser = lasers[at][1]
        camera = camera_of[image.topic]
        sweep = seen.get((camera, laser), 0)
        seen[(camera, laser)] = sweep + 1
        pose = track.pose_at(image.stamp_ns)
        frames.append(SourceFrame(image, sweep, laser, pose, image.stamp_ns, camera))
    source = {"importer": "mcap", "from": str(recording), "lossy": False}
    return write_imported_session(
        out, rig, frames, decode=_decode, source=source, progress=progress
    )


def _messages(path: Path, wanted: set[str]) -> Iterator[tuple[str, int, Any]]:
    """(topic, log time ns, message) of the ``wanted`` topics, decoded from the file's own
    schemas (ros2msg, CDR)."""
    try:
        stream = open(path, "rb")  # noqa: SIM115 - closed when the generator is done
    except OSError as error:
        raise format_error(path, "file", "an MCAP recording", error.strerror) from error
    with stream:
        try:
            for schema, channel, message in make_reader(stream).iter_messages(sorted(wanted)):
                data = TYPESTORE.deserialize_cdr(message.data, _register(schema))
                yield channel.topic, message.log_time, data
        except McapError as error:
            raise format_error(path, "file", "an MCAP recording", str(error)) from error


def _register(schema: Any) -> str:
    """The message type of ``schema``, its definition added to the type store if new."""
    typename = schema.name
    if typename not in TYPESTORE.types:
        TYPESTORE.register(get_types_from_msg(schema.data.decode("utf-8"), typename))
    return typename


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def _pose_mm(transform: Any) -> tuple[float, ...]:
    t, q = transform.translation, transform.rotation
    return (t.x * MM_PER_M, t.y * MM_PER_M, t.z * MM_PER_M, q.x, q.y, q.z, q.w)


def _decode(image: _Image) -> np.ndarray:
    """A ``sensor_msgs/msg/Image`` as uint8 H×W, or H×W×3 B, G, R."""
    message = image.message
    if message.encoding not in _ENCODINGS:
        raise format_error(image, "encoding", f"one of {_ENCODINGS}", repr(message.encoding))
    channels = 1 if message.encoding == "mono8" else 3
    data = np.asarray(message.data, dtype=np.uint8)
    rows = data.reshape(message.height, message.step)[:, : message.width * channels]
    pixels = rows.reshape(message.height, message.width, channels)
    if message.encoding == "rgb8":
        pixels = pixels[:, :, ::-1]
    return np.ascontiguousarray(pixels[:, :, 0] if channels == 1 else pixels)
