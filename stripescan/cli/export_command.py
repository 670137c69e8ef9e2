"""``stripescan export``: a session, with its model, as an MCAP file of ROS 2 messages."""

from __future__ import annotations

import argparse
from pathlib import Path

ROS_EXTRA_HINT = "pip install 'stripescan[ros]'"


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "export",
        help="write a session as an MCAP file of standard ROS 2 messages",
        description="Write SESSION's images (sensor_msgs/Image), camera calibration "
        "(CameraInfo), poses and rig transforms (/tf, /tf_static) and which laser was lit, "
        "and the points and model of a replay (PointCloud2, MarkerArray), into one MCAP file "
        "that Foxglove and ros2 bag open without a ROS install.",
    )
    parser.add_argument("session", type=Path, metavar="SESSION", help="the session")
    parser.add_argument("--mcap", type=Path, required=True, metavar="OUT.mcap", help="the file")
    parser.add_argument(
        "--model",
        type=Path,
        metavar="DIR",
        help="a replay's output folder whose points and meshes to add (default: SESSION/model "
        "when the scan grew a model)",
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from stripescan.drivers.session.session_format import MODEL_DIR

    try:
        from stripescan.interop.mcap_export import export_mcap
    except ModuleNotFoundError as error:
        raise ValueError(f"MCAP export needs {error.name} ({ROS_EXTRA_HINT})") from None

    model = args.model
    if model is None and (args.session / MODEL_DIR).is_dir():
        model = args.session / MODEL_DIR
    summary = export_mcap(args.session, args.mcap, model_dir=model)
    topics = ", ".join(f"{topic} {count}" for topic, count in sorted(summary.messages.items()))
    print(f"{summary.path}: {sum(summary.messages.values())} messages, {summary.bytes} bytes")
    print(f"  {topics}")
    return 0
