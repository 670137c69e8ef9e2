"""``stripescan import``: another scanner's recording, or a folder of frames, as a session."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(commands: argparse._SubParsersAction) -> None:
    parser = commands.add_parser(
        "import",
        help="turn another scanner's recording or a folder of frames into a session",
        description="Write another recording's frames, poses and calibration into a new "
        "session that triangulate and replay read like any other.",
    )
    formats = parser.add_subparsers(dest="format", required=True, metavar="FORMAT")
    fabscan = formats.add_parser(
        "fabscanpi",
        help="a FabScanPi turntable scan",
        description="SCAN_DIR holds laser0/, laser1/ … folders of the scan's JPEG frames, each "
        "name ending in its frame number; CONFIG.json is the scanner's configuration (camera, "
        "laser planes, turntable). Each frame's pose is the turntable's angle, each laser's "
        "image region where its plane meets the turntable's cylinder.",
    )
    fabscan.add_argument("scan", type=Path, metavar="SCAN_DIR", help="the scan's folder")
    fabscan.add_argument(
        "--config", type=Path, required=True, metavar="CONFIG.json", help="the configuration"
    )
    fabscan.add_argument(
        "--degrees-per-frame",
        type=float,
        default=1.8,
        help="turntable angle between frame numbers (default 1.8: 200 frames a turn)",
    )
    _add_output(fabscan)
    fabscan.set_defaults(run=run_fabscanpi)

    images = formats.add_parser(
        "images",
        help="a folder of per-laser frames with their poses and calibration",
        description="FOLDER holds laser0/, laser1/ … (and optionally ambient/, all lasers "
        "off) folders of PNG or JPEG frames, a frame's files sharing one name across them; "
        "POSES.csv gives each frame's camera pose in the world (frame,x,y,z,qx,qy,qz,qw: mm "
        "and a unit quaternion); CAMERA.yaml is a ROS camera_info file; PLANES.yaml lists the "
        "lasers as rig.yaml does (id, normal, offset_mm in the camera frame, and optionally "
        "intensity and regions).",
    )
    images.add_argument("folder", type=Path, metavar="FOLDER", help="the frames' folder")
    images.add_argument("--poses", type=Path, required=True, metavar="POSES.csv")
    images.add_argument("--camera-info", type=Path, required=True, metavar="CAMERA.yaml")
    images.add_argument("--planes", type=Path, required=True, metavar="PLANES.yaml")
    images.add_argument(
        "--orientation",
        choices=("vertical", "horizontal"),
        default="vertical",
        help="how the stripes run in the images (default vertical: one centre per row)",
    )
    _add_output(images)
    images.set_defaults(run=run_images)

    recording = formats.add_parser(
        "mcap",
        help="an MCAP recording of ROS 2 images, /tf and the laser state",
        description="RECORDING.mcap holds each camera's sensor_msgs/Image topic (mono8, bgr8 "
        "or rgb8), /tf with the world -> flange transforms (the poses, interpolated to each "
        "image's stamp) and a std_msgs/Int32 topic saying which laser was lit (-1: none), as "
        "stripescan export writes them; RIG.yaml is the rig's calibration, its camera names "
        "the session's.",
    )
    recording.add_argument("recording", type=Path, metavar="RECORDING.mcap")
    recording.add_argument("--calibration", type=Path, required=True, metavar="RIG.yaml")
    recording.add_argument(
        "--topic",
        action="append",
        default=[],
        metavar="CAMERA=TOPIC",
        help="a camera's image topic (default /CAMERA/image_raw); repeat for each camera",
    )
    recording.add_argument(
        "--laser-topic", default="/stripescan/laser", help="the laser state's topic"
    )
    recording.add_argument("--world-frame", default="world", help="the poses' parent frame")
    recording.add_argument("--flange-frame", default="flange", help="the poses' child frame")
    _add_output(recording)
    recording.set_defaults(run=run_mcap)


def _add_output(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="SESSION",
        help="the session folder to create (must not exist or be empty)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar on stderr")


def _report(summary) -> int:
    cameras = ", ".join(
        f"{camera.id} {camera.width}x{camera.height} {camera.pixel_format}"
        for camera in summary.cameras
    )
    print(f"{summary.path}: {summary.frames} frames in {summary.sweeps} sweeps, camera {cameras}")
    return 0


def run_fabscanpi(args: argparse.Namespace) -> int:
    from stripescan.cli.progress import ProgressBar
    from stripescan.interop.fabscanpi import import_fabscanpi

    summary = import_fabscanpi(
        args.scan,
        args.config,
        args.out,
        degrees_per_frame=args.degrees_per_frame,
        progress=ProgressBar("frames", quiet=args.quiet),
    )
    return _report(summary)


def run_images(args: argparse.Namespace) -> int:
    from stripescan.cli.progress import ProgressBar
    from stripescan.interop.image_folder import import_image_folder

    summary = import_image_folder(
        args.folder,
        args.out,
        poses=args.poses,
        camera_info=args.camera_info,
        planes=args.planes,
        orientation=args.orientation,
        progress=ProgressBar("frames", quiet=args.quiet),
    )
    return _report(summary)


def run_mcap(args: argparse.Namespace) -> int:
    from stripescan.cli.export_command import ROS_EXTRA_HINT
    from stripescan.cli.progress import ProgressBar

    try:
        from stripescan.interop.mcap_import import import_mcap
    except ModuleNotFoundError as error:
        raise ValueError(f"MCAP import needs {error.name} ({ROS_EXTRA_HINT})") from None

    topics = {}
    for item in args.topic:
        camera, _, topic = item.partition("=")
        if not camera or not topic.startswith("/"):
            raise ValueError(f"--topic: expected CAMERA=/topic, got {item!r}")
        topics[camera] = topic
    summary = import_mcap(
        args.recording,
        args.out,
        calibration=args.calibration,
        topics=topics or None,
        laser_topic=args.laser_topic,
        world_frame=args.world_frame,
        flange_frame=args.flange_frame,
        progress=ProgressBar("frames", quiet=args.quiet),
    )
    return _report(summary)
