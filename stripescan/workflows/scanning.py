"""The on-robot scanning session: open the rig's devices, record sweeps, keep the lasers safe.

Order of things: every camera is opened and configured, the robot connected, the pose source
opened (a log read, a stream's clock offset measured), and the laser board handshakes and arms
before the session folder is created, so a rig that cannot start leaves nothing behind. With
a robot, each sweep is taken once the robot has settled at its pose of the rig file's path.
The session records every frame's CLOCK_REALTIME stamp beside its capture time, and in
session.yaml's ``clocks`` the pose source's clock against the frame clock.
Frames are written as each sweep step's laser goes off. Leaving by any exception, Ctrl-C or
SIGTERM (turned into :class:`Terminated` by the command) switches the lasers off, closes the
session as "aborted" with every frame written so far intact, and closes the devices; if the
host dies outright, the board's watchdog switches the lasers off.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from functools import partial
from pathlib import Path

from stripescan import __version__
from stripescan.calibration.rig_calibration import (
    RIG_YAML,
    rig_calibration_writer,
    save_rig_calibration,
)
from stripescan.config.replay_config import ReplayConfig
from stripescan.config.rig_config import CameraConfig, RigConfig
from stripescan.drivers.cameras.camera import Camera, realtime_of
from stripescan.drivers.pose_sources import ClockOffset, PoseSource
from stripescan.drivers.robots.robot import Robot
from stripescan.drivers.robots.robot_lines import RobotError
from stripescan.drivers.session import CameraSpec, SessionReader, SessionWriter
from stripescan.drivers.session.session_format import (
    ALL_LASERS,
    TOGETHER_FORMAT_VERSION,
    format_error,
)
from stripescan.drivers.sweep import Sweeper
from stripescan.modeling.cad import CadModel
from stripescan.report.rerun_log import RERUN_FILE, RerunLog, RerunTarget
from stripescan.workflows.live_model import LiveModel, SweepModel


class Terminated(BaseException):
    """SIGTERM arrived: like KeyboardInterrupt, it unwinds through every cleanup and is not an
    error that a broad ``except Exception`` may swallow."""


@dataclass
class BoardShutdown:
    """What the laser board said when a scan let it go, filled in however the scan ends:
    ``off_acknowledged`` as :attr:`LaserBoard.off_acknowledged` (None: the board was never
    opened, so no laser was switched on)."""

    off_acknowledged: bool | None = None


@dataclass(frozen=True)
class ModelSettings:
    """What the model grown during a scan is made with: the replay configuration and the known
    structure (None: every voxel is an obstacle voxel)."""

    config: ReplayConfig
    cad: CadModel | None


@dataclass(frozen=True)
class ScanSummary:
    """What one run of :func:`scan` did; ``model`` is the grown model after the last sweep
    (None without one)."""

    path: Path
    sweeps: int
    frames_written: int
    frames_total: int
    resumed: bool
    seconds: float
    model: SweepModel | None = None


def scan(
    config: RigConfig,
    out: str | Path,
    *,
    sweeps: int | None = None,
    resume: bool = False,
    board_port: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    shutdown: BoardShutdown | None = None,
    model: ModelSettings | None = None,
    rerun: RerunTarget | None = None,
) -> ScanSummary:
    """Record ``sweeps`` sweeps (default: the rig file's count, or all of a playback recording)
    into a new session at ``out``, or with ``resume`` complete a session that was cut off.

    ``board_port`` overrides the rig file's board port (a device path or pyserial URL);
    ``shutdown``, when given, learns whether the board acknowledged the lasers off at the end.
    With ``model``, the model grows after every sweep and is written into SESSION/model/
    (:mod:`~stripescan.workflows.live_model`); a resumed scan first takes in the sweeps the
    session already holds. With ``rerun``, each sweep (its frames and poses, and with a model
    its points, voxels and models) goes to a Rerun recording: SESSION/scan.rrd, a viewer, or
    both.
    """
    out = Path(out)
    cameras = [camera.camera() for camera in config.cameras]
    count = _sweep_count(config, cameras, sweeps)
    port = board_port or config.board.port
    if port is None:
        raise ValueError(f"{config.path}: field 'board.port': no port in the rig file; give one")
    already = _resumable(config, out) if resume else {}
    for camera in cameras:
        camera.resume_after(already.get(camera.id, 0))
    start = time.monotonic()
    with ExitStack() as stack:
        for camera in cameras:
            stack.enter_context(camera)
        specs = [
            _configure(camera, wanted)
            for camera, wanted in zip(cameras, config.cameras, strict=True)
        ]
        board = config.board.board(port, config.lasers)
        if shutdown is not None:  # called once the board is closed, however the scan ends
            stack.callback(lambda: setattr(shutdown, "off_acknowledged", board.off_acknowledged))
        stack.enter_context(board)
        robot = None if config.robot is None else stack.enter_context(config.robot.robot())
        poses = stack.enter_context(config.poses.open(robot))
        board.arm()
        if resume:
            writer = stack.enter_context(SessionWriter.resume(out))
            # A session made before creation was atomic may lack it: replay needs it.
            if not (writer.calibration_dir / RIG_YAML).is_file():
                save_rig_calibration(config.calibration, writer.calibration_dir / RIG_YAML)
        else:
            writer = stack.enter_context(_new_session(config, out, specs))
        clocks = _clocks(poses)
        writer.set_clocks(clocks)
        clocks_at = time.monotonic_ns()
        log = None
        if rerun is not None:
            path = out / RERUN_FILE if rerun.file else None
            log = stack.enter_context(
                RerunLog(config.calibration, path=path, connect=rerun.connect)
            )
        sweeper = Sweeper(
            cameras,
            board,
            poses,
            lasers=config.lasers,
            settle_s=config.settle_s,
            interval_s=config.interval_s,
            together=config.together,
        )
        live = None
        if model is not None:
            live = LiveModel(out, model.config, cad=model.cad, sweeps=count)
            # A sweep cut off part way is taken in once the sweeper has completed it.
            frames = Counter(sweep for sweep, _, _ in writer.recorded)
            whole = len(cameras) * len(sweeper.steps)
            for sweep in sorted(s for s, n in frames.items() if n == whole):
                live.update(sweep)
        written = sweeper.record(
            writer,
            count,
            progress,
            before_sweep=None if robot is None else partial(_go_to, robot, config),
            after_sweep=None
            if live is None and log is None
            else partial(_after_sweep, out, live, log),
        )
        board.disarm()
        writer.set_clocks(_with_drift(clocks, _remeasured(poses), time.monotonic_ns() - clocks_at))
    return ScanSummary(
        path=out,
        sweeps=count,
        frames_written=written,
        frames_total=sum(already.values()) + written,
        resumed=resume,
        seconds=time.monotonic() - start,
        model=None if live is None else live.latest,
    )


def _after_sweep(out: Path, live: LiveModel | None, log: RerunLog | None, sweep: int) -> None:
    """Grow the model by sweep ``sweep`` and log the sweep (and the model) to Rerun."""
    latest = None if live is None else live.update(sweep)
    if log is not None:
        log.sweep(SessionReader(out), sweep, None if latest is None else latest.points)
        if latest is not None:
            log.model(sweep, latest.modelling, live.config.triangulation.lattice.voxel_mm)


def _go_to(robot: Robot, config: RigConfig, sweep: int) -> None:
    """Move the robot to the path's pose for ``sweep`` and wait until it has settled there."""
    assert config.robot is not None
    target = config.robot.path[sweep]
    robot.move_to(target)
    robot.wait_settled(target)


def _clocks(poses: PoseSource) -> dict[str, object]:
    """session.yaml's ``clocks``: CLOCK_REALTIME against CLOCK_MONOTONIC on this host now, and
    the pose source's clock against the frame clock where it has one of its own (ns)."""
    clocks: dict[str, object] = {"realtime_minus_monotonic_ns": realtime_of(0)}
    clock = poses.clock()
    if clock is not None:
        clocks["poses"] = clock.record()
    return clocks


def _remeasured(poses: PoseSource) -> ClockOffset | None:
    """The pose source's offset measured again, now every frame is written; None when it
    cannot be (a robot that hung up after the last sweep has no say in the frames taken)."""
    try:
        return poses.remeasure()
    except RobotError:
        return None


def _with_drift(
    clocks: dict[str, object], end: ClockOffset | None, elapsed_ns: int
) -> dict[str, object]:
    """``clocks`` with the pose source's offset measured again at the end (``end``; None for
    a source whose offset is not measured) and the drift between the two, ns per s."""
    start = clocks.get("poses")
    if end is None or not isinstance(start, dict) or elapsed_ns <= 0:
        return clocks
    drift = (end.offset_ns - int(start["offset_ns"])) / (elapsed_ns / 1e9)
    return {**clocks, "poses_at_end": end.record(), "poses_drift_ns_per_s": round(drift, 1)}


def _sweep_count(config: RigConfig, cameras: list[Camera], sweeps: int | None) -> int:
    """``sweeps``, else the rig file's count, else as many as the cameras' recordings hold."""
    if sweeps is not None:
        if sweeps < 1:
            raise ValueError(f"--sweeps: expected a whole number >= 1, got {sweeps}")
        return sweeps
    if config.sweeps is not None:
        return config.sweeps
    recorded = [camera.recorded_sweeps() for camera in cameras]
    if None not in recorded:
        return min(recorded)
    raise ValueError(
        f"{config.path}: field 'sweep.count': expected how many sweeps to record "
        "(or give --sweeps), got nothing"
    )


def _resumable(config: RigConfig, out: Path) -> dict[str, int]:
    """Frames per camera already in the cut-off session at ``out``, once it matches the rig."""
    session = SessionReader(out)
    where = out / "session.yaml"
    if session.rig_name != config.name:
        raise format_error(where, "rig.name", repr(config.name), repr(session.rig_name))
    if tuple(c.id for c in session.cameras) != tuple(c.id for c in config.cameras):
        found = [c.id for c in session.cameras]
        raise format_error(where, "cameras", f"{[c.id for c in config.cameras]}", repr(found))
    if session.lasers != config.lasers:
        raise format_error(where, "lasers", repr(list(config.lasers)), repr(list(session.lasers)))
    version = session.info["format_version"]
    if config.together and version < TOGETHER_FORMAT_VERSION:
        raise format_error(
            where,
            "format_version",
            f">= {TOGETHER_FORMAT_VERSION}, as the rig's sweep mode (together) records",
            f"{version}, a session recorded sequentially",
        )
    if not config.together and any(frame.laser == ALL_LASERS for frame in session.frames):
        raise format_error(
            where,
            "laser",
            "one laser per frame, as the rig's sweep mode (sequential) records",
            f"{ALL_LASERS}, a session recorded with the lasers together",
        )
    if session.images != config.images:
        expected = f"{config.images!r}, as the rig file stores images"
        raise format_error(where, "images", expected, repr(session.images))
    counts = dict.fromkeys((c.id for c in session.cameras), 0)
    for frame in session.frames:
        counts[frame.camera] += 1
    return counts


def _configure(camera: Camera, wanted: CameraConfig) -> CameraSpec:
    settings = camera.configure(
        width=wanted.width,
        height=wanted.height,
        pixel_format=wanted.pixel_format,
        exposure_us=wanted.exposure_us,
    )
    return CameraSpec(
        id=camera.id,
        width=settings.width,
        height=settings.height,
        pixel_format=settings.pixel_format,
        exposure_us=settings.exposure_us,
    )


def _new_session(config: RigConfig, out: Path, specs: list[CameraSpec]) -> SessionWriter:
    return SessionWriter(
        out,
        realtime=True,
        lasers_together=config.together,
        images=config.images,
        rig_name=config.name,
        cameras=specs,
        lasers=config.lasers,
        software_version=__version__,
        metadata={
            "rig_file": str(config.path),
            "board_dialect": config.board.dialect,
            "camera_backends": {c.id: c.backend for c in config.cameras},
        },
        calibration=rig_calibration_writer(config.calibration),
    )
