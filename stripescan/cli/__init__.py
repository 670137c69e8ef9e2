"""The ``stripescan`` command: one subcommand per workflow, each a thin layer over the library."""

from __future__ import annotations

import argparse
import hashlib
import shutil
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import stripescan
from stripescan import __version__
from stripescan.drivers.emulator.board_emulator import FIRMWARES
from stripescan.triangulation.stripes import METHODS, StripeSettings
from stripescan.workflows.calibration_routine import STEPS


def _simulate(args: argparse.Namespace) -> int:
    from stripescan.cli.progress import ProgressBar
    from stripescan.config.scene import load_scene
    from stripescan.simulator.record import simulate

    scene = load_scene(args.scene)
    if args.out.exists() and any(args.out.iterdir()):
        if not args.force:
            print(
                f"stripescan simulate: {args.out} exists and is not empty "
                "(give --force to replace it)",
                file=sys.stderr,
            )
            return 2
        shutil.rmtree(args.out)

    progress = ProgressBar("sweeps", quiet=args.quiet)
    summary = simulate(scene, args.out, seed=args.seed, progress=progress)
    per_frame_ms = 1000 * summary.render_seconds / max(summary.frames, 1)
    print(
        f"{args.out}: {summary.sweeps} sweeps, {summary.frames} frames "
        f"({per_frame_ms:.1f} ms rendering per frame), {summary.stripe_points} true stripe "
        f"points in {summary.voxels} voxels, {summary.obstacle_voxels} of them on obstacles"
    )
    return 0


def _info(args: argparse.Namespace) -> int:
    from stripescan.drivers.session import SessionReader

    session = SessionReader(args.session)
    sweeps = session.sweeps()
    print(
        f"{session.path}: rig {session.rig_name!r}, status {session.status}, "
        f"{len(session)} frames in {len(sweeps)} sweeps"
    )
    for spec in session.cameras:
        count = sum(f.camera == spec.id for f in session.frames)
        print(
            f"  {spec.id}: {spec.width}x{spec.height} {spec.pixel_format}, "
            f"exposure {spec.exposure_us:g} us, {count} frames"
        )
    print(f"  lasers: {', '.join(str(k) for k in session.lasers)}")
    for warning in session.warnings:
        print(f"  warning: {warning}")
    return 0 if session.complete else 1


def _scan(args: argparse.Namespace) -> int:
    from stripescan.cli.progress import ProgressBar
    from stripescan.config.rig_config import load_rig_config
    from stripescan.drivers.boards.laser_board import BoardError
    from stripescan.drivers.cameras.camera import CameraError
    from stripescan.workflows.scanning import Terminated, scan

    config = load_rig_config(args.rig)

    def terminate(signum: int, frame: object) -> None:
        raise Terminated

    # A closed terminal (SIGHUP) must switch the lasers off as SIGTERM does, not kill outright.
    stops = [s for s in (signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None]
    previous = {s: signal.signal(s, terminate) for s in stops}
    try:
        summary = scan(
            config,
            args.out,
            sweeps=args.sweeps,
            resume=args.resume,
            board_port=args.board,
            progress=ProgressBar("sweeps", quiet=args.quiet),
        )
    except KeyboardInterrupt:
        return _scan_stopped("interrupted", args.out, 130)
    except Terminated:
        return _scan_stopped("terminated", args.out, 143)
    except (BoardError, CameraError) as exc:
        return _scan_stopped(str(exc), args.out, 1)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
    verb = "resumed" if summary.resumed else "recorded"
    print(
        f"{summary.path}: {verb} {summary.frames_written} frames in {summary.seconds:.1f} s; "
        f"{summary.frames_total} frames in {summary.sweeps} sweeps"
    )
    return 0


def _scan_stopped(reason: str, out: Path, status: int) -> int:
    """Say why a scan stopped and what of the session is kept; return the exit status."""
    from stripescan.drivers.session import SessionFormatError, SessionReader

    try:
        kept = f"{out} keeps {len(SessionReader(out))} frames (complete it with --resume)"
    except (SessionFormatError, OSError):
        kept = "no session was recorded"
    print(f"stripescan scan: {reason}; the lasers are off; {kept}", file=sys.stderr)
    return status


def _triangulate(args: argparse.Namespace) -> int:
    from stripescan.cli.progress import ProgressBar
    from stripescan.triangulation.ply import write_points_ply, write_voxels_ply
    from stripescan.triangulation.stripes import StripeSettings
    from stripescan.triangulation.voxels import Lattice
    from stripescan.workflows.session_triangulation import (
        TriangulationSettings,
        triangulate_session,
    )

    targets = [args.out / "points.ply", args.out / "voxels.ply"]
    existing = [str(path) for path in targets if path.exists()]
    if existing and not args.force:
        print(
            f"stripescan triangulate: {', '.join(existing)} exist (give --force to replace)",
            file=sys.stderr,
        )
        return 2
    settings = TriangulationSettings(
        stripes=StripeSettings(method=args.method),
        cross_check=not args.no_cross_check,
        lattice=Lattice(voxel_mm=args.voxel_mm),
    )
    result = triangulate_session(
        args.session, settings, progress=ProgressBar("sweeps", quiet=args.quiet)
    )
    voxels = result.grid.voxels(min_hits=args.min_hits)
    args.out.mkdir(parents=True, exist_ok=True)
    points = result.points
    write_points_ply(
        targets[0],
        points.points_mm,
        {"camera": points.camera, "laser": points.laser, "sweep": points.sweep},
    )
    write_voxels_ply(targets[1], voxels)
    print(
        f"{args.session}: {result.frames} frames -> {len(points)} points, "
        f"{len(voxels)} voxels of {settings.lattice.voxel_mm:g} mm with >= {args.min_hits} "
        f"hits, in {result.seconds:.1f} s"
    )
    for cause, count in sorted(result.rejected.items()):
        print(f"  rejected, {cause}: {count}")
    for gap in result.gaps:
        print(f"  skipped frame {gap.seq} ({gap.file}): {gap.reason}")
    print(f"  wrote {targets[0]} and {targets[1]}")
    return 0


def _replay_config(args: argparse.Namespace):
    """The replay configuration of --config, with --nodes over its node counts."""
    from dataclasses import replace

    from stripescan.config.replay_config import ReplayConfig, load_replay_config

    config = ReplayConfig() if args.config is None else load_replay_config(args.config)
    if args.nodes is not None:
        config = replace(config, model=replace(config.model, nodes=args.nodes))
    return config


def _node_counts(text: str) -> tuple[int, ...]:
    try:
        counts = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected node counts like 50,100,250, got {text!r}"
        ) from None
    if min(counts) < 2:
        raise argparse.ArgumentTypeError(f"node counts must be at least 2, got {text!r}")
    return counts


def _replay(args: argparse.Namespace) -> int:
    from stripescan.cli.progress import ProgressBar
    from stripescan.config.replay_config import default_config_text

    if args.print_config:
        sys.stdout.write(default_config_text())
        return 0
    if not args.sessions or args.out is None:
        print("stripescan replay: give SESSION... and --out DIR", file=sys.stderr)
        return 2
    config = _replay_config(args)
    if len(args.sessions) > 1 or args.scheduler is not None:
        from contextlib import nullcontext

        from stripescan.workflows import batch_replay as batch

        folders = batch.output_folders(args.sessions, args.out)
        dask = batch.have_dask()
        if not dask and args.scheduler is not None:
            print(
                f"stripescan replay: --scheduler needs Dask ({batch.INSTALL_HINT})", file=sys.stderr
            )
            return 2
        if not dask:
            print(
                "stripescan replay: Dask is not installed, so the sessions are replayed one "
                f"after another ({batch.INSTALL_HINT} to spread them over cores or machines)",
                file=sys.stderr,
            )
        with (
            batch.cluster_client(args.scheduler, args.workers) if dask else nullcontext() as client
        ):
            outcomes = batch.replay_batch(
                list(zip(args.sessions, folders, strict=True)),
                config,
                client=client,
                cad_scene=args.cad,
                chunk_sweeps=batch.CHUNK_SWEEPS if args.chunk_sweeps is None else args.chunk_sweeps,
                retries=args.retries,
                progress=ProgressBar("sessions", quiet=args.quiet),
            )
        for outcome in outcomes:
            for problem in outcome.problems:
                print(f"stripescan replay: {outcome.session}: problem: {problem}", file=sys.stderr)
            if outcome.error is not None:
                print(
                    f"stripescan replay: {outcome.session} failed: {outcome.error}", file=sys.stderr
                )
        if not args.quiet:
            print(batch.outcome_table(outcomes))
        if any(outcome.error is not None for outcome in outcomes):
            return 1
        return 3 if any(outcome.problems for outcome in outcomes) else 0
    # One session and no scheduler: nothing of Dask is imported, let alone started.
    return _replay_one(args.sessions[0], args.out, config, args, cad_scene=args.cad)


def _replay_one(
    session: Path,
    out: Path,
    config,
    args: argparse.Namespace,
    *,
    cad_scene: Path | None = None,
) -> int:
    """Replay one session in this process with progress bars and a summary; the exit status."""
    from stripescan.cli.progress import ProgressBar
    from stripescan.workflows.replay import replay

    result = replay(
        session,
        out,
        config,
        cad_scene=cad_scene,
        progress=lambda label: ProgressBar(label, quiet=args.quiet),
        log=(lambda line: None) if args.quiet else print,
    )
    if getattr(args, "verbose", False):
        for cause, count in result.report["stages"]["triangulation"]["rejected"].items():
            print(f"  rejected, {cause}: {count}")
        for note in result.report["notes"]:
            print(f"  note: {note}")
    for problem in result.problems:
        print(f"stripescan {args.command}: problem: {problem}", file=sys.stderr)
    if not args.quiet:
        print(f"report: {result.out / 'report.md'} (and report.yaml)")
    if result.report["pictures"] and not args.quiet:
        print(f"pictures: {', '.join(str(result.out / n) for n in result.report['pictures'])}")
    return 3 if result.problems else 0


def _demo(args: argparse.Namespace) -> int:
    from stripescan.config.replay_config import ModelSettings, ReplayConfig

    session = Path(stripescan.__file__).resolve().parents[1] / "fixtures" / "sessions" / "fig10"
    if not session.is_dir():
        print(
            f"stripescan demo: the bundled session is not at {session}; the demo runs from a "
            "source checkout (pip install -e .)",
            file=sys.stderr,
        )
        return 2
    config = ReplayConfig(model=ModelSettings(nodes=(50, 100, 150, 200, 250)))
    return _replay_one(session, args.out, config, args)


def _model(args: argparse.Namespace) -> int:
    from stripescan.cli.progress import ProgressBar
    from stripescan.triangulation.ply import read_ply_fields
    from stripescan.utils.yaml_text import write_yaml
    from stripescan.workflows.obstacle_models import (
        error_table,
        load_cad,
        model_voxels,
        modelling_report,
        write_models,
    )
    from stripescan.workflows.output_folder import staged_output

    config = _replay_config(args)
    points, _ = read_ply_fields(args.voxels)
    cad = None if args.cad is None else load_cad(args.cad)
    modelling = model_voxels(
        points,
        cad,
        config,
        voxel_mm=args.voxel_mm,
        progress=ProgressBar("models", quiet=args.quiet),
    )
    report = {"voxels": str(args.voxels), "cad": None if args.cad is None else str(args.cad)}
    report.update(modelling_report(modelling))
    fingerprint = hashlib.sha256(args.voxels.read_bytes()).hexdigest()[:16]
    report["session"] = {"fingerprint": fingerprint}
    with staged_output(args.out, fingerprint) as folder:
        report["files"] = write_models(folder, modelling)
        table = error_table(modelling)
        (folder / "errors.md").write_text(table, encoding="utf-8")
        write_yaml(folder / "report.yaml", report)
    if not args.quiet:
        print(table, end="")
        print(f"wrote {args.out}")
    return 3 if modelling.problems else 0


def _calibrate(args: argparse.Namespace) -> int:
    from stripescan.calibration.rig_calibration import load_rig_calibration
    from stripescan.calibration.targets import load_board
    from stripescan.drivers.session import SessionReader
    from stripescan.workflows.calibration_routine import (
        STEPS,
        CalibrationData,
        calibrate,
        write_rig,
    )

    board = load_board(args.board)
    if args.images is not None:
        return _calibrate_folder(args, board)
    if args.capture is not None:
        args.session = _capture_calibration_session(args)
    if args.session is None:
        print(
            "stripescan calibrate: give --session, --capture RIG.yaml, or --images for intrinsics",
            file=sys.stderr,
        )
        return 2
    session = SessionReader(args.session)
    in_force_path = args.rig or (
        args.out / "rig.yaml"
        if (args.out / "rig.yaml").exists()
        else session.calibration_dir / "rig.yaml"
    )
    in_force = load_rig_calibration(in_force_path)
    steps = tuple(STEPS) if args.step == "all" else (args.step,)

    def progress(step: str) -> None:
        if not args.quiet:
            print(f"calibrating: {step}", file=sys.stderr)

    data = CalibrationData.open(session, board, fix_aspect_ratio=args.fix_aspect_ratio)
    run = calibrate(data, in_force, steps, progress=progress)
    for camera, names in run.not_found.items():
        if names:
            print(f"  {camera}: board not found in {', '.join(names)}")
    for note in run.notes:
        print(f"  {note}")
    print(run.table())
    if not run.passed:
        print(
            f"stripescan calibrate: a gate failed; {in_force_path} stays in force "
            f"and nothing was written to {args.out}",
            file=sys.stderr,
        )
        return 1
    print(f"wrote {write_rig(run, args.out)} (steps: {', '.join(steps)}; from {in_force_path})")
    return 0


def _capture_calibration_session(args: argparse.Namespace) -> Path:
    """Record a calibration session through the rig's devices into RIG_DIR/capture."""
    from stripescan.cli.progress import ProgressBar
    from stripescan.config.rig_config import load_rig_config
    from stripescan.workflows.scanning import scan

    out = args.out / "capture"
    summary = scan(
        load_rig_config(args.capture),
        out,
        sweeps=args.sweeps,
        board_port=args.laser_port,
        progress=ProgressBar("capture", quiet=args.quiet),
    )
    print(f"captured {summary.frames_written} frames in {summary.sweeps} sweeps into {out}")
    return out


def _calibrate_folder(args: argparse.Namespace, board) -> int:
    """``calibrate intrinsics --images DIR --camera NAME``: one camera_info file."""
    from stripescan.calibration.camera_info import write_camera_info
    from stripescan.workflows.calibration_routine import folder_intrinsics

    if args.step != "intrinsics" or not args.camera:
        print("stripescan calibrate: --images takes the intrinsics step and --camera NAME",
              file=sys.stderr)  # fmt: skip
        return 2
    result, gates = folder_intrinsics(
        args.images, board, args.camera, fix_aspect_ratio=args.fix_aspect_ratio
    )
    if result.not_found:
        print(f"  board not found in {', '.join(result.not_found)}")
    if result.dropped:
        print(f"  outlier views dropped: {', '.join(result.dropped)}")
    print("\n".join(gate.row() for gate in gates))
    if not all(gate.passed for gate in gates):
        print(
            f"stripescan calibrate: a gate failed; nothing written to {args.out}", file=sys.stderr
        )
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    write_camera_info(result.camera, args.out / f"{args.camera}.yaml")
    print(f"wrote {args.out / f'{args.camera}.yaml'}")
    return 0


def _devices(args: argparse.Namespace) -> int:
    from stripescan.drivers.devices import describe_devices

    print(describe_devices())
    return 0


def _emulate_board(args: argparse.Namespace) -> int:
    from stripescan.drivers.emulator.board_emulator import BoardEmulator

    def terminate(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, terminate)
    emulator = BoardEmulator(
        dialect=args.dialect,
        lasers=args.lasers,
        watchdog_ms=args.watchdog_ms,
        max_on_ms=args.max_on_ms,
        log_path=args.log,
    )
    with emulator:
        # The first line is the device for a rig file or --board; scripts read it.
        print(emulator.device, flush=True)
        shown = 0
        try:
            while True:
                events = emulator.events()
                for event in events[shown:]:
                    if not args.quiet:
                        print(f"{event.t_s:.3f} s: mask {event.mask:#05b} ({event.reason})")
                shown = len(events)
                sys.stdout.flush()
                time.sleep(0.05)
        except KeyboardInterrupt:
            pass
    return 0


def _modelling_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--cad", type=Path, metavar="SCENE.yaml", help="the known structure (role: cad shapes)"
    )
    parser.add_argument(
        "--nodes",
        type=_node_counts,
        metavar="N,N,...",
        help="GNG node counts (default: the configuration's, 250)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress or summary")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stripescan",
        description="Laser-stripe 3D sensing: capture, calibrate, triangulate into voxels, "
        "and model obstacles with a Growing Neural Gas.",
    )
    parser.add_argument("--version", action="version", version=f"stripescan {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = commands.add_parser(
        "simulate",
        help="render a scene into a recorded session, with its truth",
        description="Render stripe and ambient images of SCENE.yaml as seen by the simulated "
        "rig along the scene's scan path, into a new session folder with the true "
        "stripe centres, 3D points and voxels in truth/.",
    )
    sim.add_argument("scene", type=Path, metavar="SCENE.yaml", help="the scene file")
    sim.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="SESSION",
        help="the session folder to create (must not exist or be empty)",
    )
    sim.add_argument("--seed", type=int, help="noise seed (default: the scene's seed)")
    sim.add_argument("--force", action="store_true", help="replace SESSION if it exists")
    sim.add_argument("--quiet", action="store_true", help="no progress on stderr")
    sim.set_defaults(run=_simulate)

    info = commands.add_parser(
        "info",
        help="summarise a recorded session",
        description="Print a recorded session's rig, cameras, lasers, frame counts and status; "
        "exit 1 if it was cut off before it completed.",
    )
    info.add_argument("session", type=Path, metavar="SESSION", help="the session folder")
    info.set_defaults(run=_info)

    scan = commands.add_parser(
        "scan",
        help="record sweeps from the rig's cameras and laser board into a session",
        description="Open the cameras and laser board that RIG.yaml names, then record sweeps "
        "(the ambient frame, then each laser in turn, every camera) into a new session folder, "
        "with each frame's robot pose. Ctrl-C or SIGTERM stops cleanly: lasers off, the "
        "session kept as 'aborted', to be completed with --resume.",
    )
    scan.add_argument("--rig", type=Path, required=True, metavar="RIG.yaml", help="the rig file")
    scan.add_argument(
        "--out", type=Path, required=True, metavar="SESSION", help="the session folder"
    )
    scan.add_argument("--sweeps", type=int, help="sweeps to record (default: the rig file's)")
    scan.add_argument(
        "--board", metavar="PORT", help="the laser board's port, instead of the rig file's"
    )
    scan.add_argument(
        "--resume",
        action="store_true",
        help="complete a session that was cut off, from its first missing frame",
    )
    scan.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    scan.set_defaults(run=_scan)

    tri = commands.add_parser(
        "triangulate",
        help="turn a session's stripe images into world points and voxels",
        description="Extract the stripe of every laser frame against its sweep's ambient "
        "frame, triangulate it on the calibrated laser plane, cross-check the two cameras, "
        "carry the points into the world frame and voxelise them; write points.ply (with "
        "camera, laser and sweep per point) and voxels.ply (hits per voxel) into DIR.",
    )
    tri.add_argument("session", type=Path, metavar="SESSION", help="the session folder")
    tri.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    tri.add_argument(
        "--method", choices=METHODS, default=StripeSettings.method,
        help="stripe centre method (default gaussian)",
    )  # fmt: skip
    tri.add_argument("--voxel-mm", type=float, default=10.0, help="voxel size, mm (default 10)")
    tri.add_argument(
        "--min-hits", type=int, default=1, help="points a voxel needs to count (default 1)"
    )
    tri.add_argument(
        "--no-cross-check", action="store_true", help="keep points the cameras disagree on"
    )
    tri.add_argument("--force", action="store_true", help="replace existing PLY files")
    tri.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    tri.set_defaults(run=_triangulate)

    rep = commands.add_parser(
        "replay",
        help="replay a recorded session end to end: points, voxels, obstacles, models, report",
        description="Run the whole chain on recorded sessions: stripe extraction, "
        "triangulation, voxels, CAD subtraction, density, GNG at each node count, clusters, "
        "patches and modelling errors; write the PLY files, pictures, report.yaml and "
        "report.md into DIR (DIR/<name> of each session, with several). Exit 3 when the "
        "replay finished with problems (listed).",
    )
    rep.add_argument(
        "sessions", type=Path, nargs="*", metavar="SESSION", help="the session, or several"
    )
    rep.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="the output folder; with several sessions, each one's results go to "
        "DIR/<the session folder's name>",
    )
    rep.add_argument("--config", type=Path, metavar="CONFIG.yaml", help="stage parameters")
    rep.add_argument(
        "--print-config", action="store_true", help="print every parameter's default and exit"
    )
    _modelling_arguments(rep)
    rep.add_argument(
        "--verbose", action="store_true", help="also print rejections and notes (one session)"
    )
    cluster = rep.add_argument_group(
        "batch replay on Dask distributed (several sessions, or --scheduler)",
        "Each session is a task, a session of more sweeps than --chunk-sweeps is triangulated "
        "in chunks on several workers first; a table of the sessions is printed and the exit "
        "status is 1 when any failed, 3 when any finished with problems. Needs Dask (pip "
        "install 'stripescan[cluster]'); without it several sessions are replayed one after "
        "another.",
    )
    cluster.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler (tcp://host:8786); default a local cluster",
    )

    def count(text: str) -> int:
        """A whole number, 0 or more."""
        if not text.isdigit():
            raise argparse.ArgumentTypeError(f"expected a whole number, 0 or more, got {text!r}")
        return int(text)

    cluster.add_argument(
        "--workers",
        type=count,
        metavar="N",
        help="worker processes of the local cluster (default: one per core)",
    )
    cluster.add_argument(
        "--retries",
        type=count,
        default=0,
        metavar="N",
        help="times Dask runs a task again that raised (default 0)",
    )
    cluster.add_argument(
        "--chunk-sweeps",
        type=count,
        metavar="N",
        help="sweeps per triangulation task of a large session, 0 for none (default 16)",
    )
    rep.set_defaults(run=_replay)

    demo = commands.add_parser(
        "demo",
        help="replay the bundled Fig. 10 session into ./demo-out and say where the report is",
        description="Replay the bundled Fig. 10 session (a cylinder and a cube among known "
        "plates, 23 sweeps) end to end at 50, 100, 150, 200 and 250 nodes into DIR.",
    )
    demo.add_argument("--out", type=Path, default=Path("demo-out"), metavar="DIR")
    demo.add_argument("--quiet", action="store_true", help="no progress or summary")
    demo.set_defaults(run=_demo)

    mod = commands.add_parser(
        "model",
        help="model the obstacles in a voxel PLY file at several node counts",
        description="Take the voxels of VOXELS.ply (as triangulate writes it), subtract the "
        "CAD of SCENE.yaml, and model the obstacle voxels with GNG at each node count: writes "
        "model-N.ply, one mesh per obstacle, errors.md and report.yaml into DIR.",
    )
    mod.add_argument("voxels", type=Path, metavar="VOXELS.ply", help="the voxels")
    mod.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    mod.add_argument("--config", type=Path, metavar="CONFIG.yaml", help="stage parameters")
    mod.add_argument("--voxel-mm", type=float, default=10.0, help="voxel size, mm (default 10)")
    _modelling_arguments(mod)
    mod.set_defaults(run=_model)

    cal = commands.add_parser(
        "calibrate",
        help="calibrate the rig from a recorded calibration session",
        description="Run a calibration step (intrinsics, stereo, lasers, handeye) or all four "
        "in order on a recorded calibration session, starting from the rig in force, and print "
        "each quality figure with its gate. The rig is written to RIG_DIR (rig.yaml and one "
        "camera_info per camera) only when every gate passes; otherwise exit 1.",
    )
    cal.add_argument("step", choices=(*STEPS, "all"))
    cal.add_argument("--session", type=Path, help="the calibration session")
    cal.add_argument("--images", type=Path, metavar="DIR", help="intrinsics from a folder")
    cal.add_argument("--camera", help="the camera's name, with --images")
    cal.add_argument(
        "--capture", type=Path, metavar="RIG.yaml",
        help="first record a calibration session through this rig's devices (RIG_DIR/capture)",
    )  # fmt: skip
    cal.add_argument("--sweeps", type=int, help="with --capture: board poses to record")
    cal.add_argument("--laser-port", metavar="PORT", help="with --capture: the board's port")
    cal.add_argument("--board", type=Path, required=True, metavar="BOARD.yaml", help="target")
    cal.add_argument("--out", type=Path, required=True, metavar="RIG_DIR", help="rig folder")
    cal.add_argument(
        "--rig", type=Path, metavar="RIG.yaml",
        help="the rig in force (default RIG_DIR/rig.yaml, else the session's calibration)",
    )  # fmt: skip
    cal.add_argument("--fix-aspect-ratio", action="store_true", help="intrinsics with fx = fy")
    cal.add_argument("--quiet", action="store_true", help="no progress on stderr")
    cal.set_defaults(run=_calibrate)

    devices = commands.add_parser(
        "devices",
        help="list cameras and serial ports",
        description="List the V4L2 capture devices with their stable names "
        "(/dev/v4l/by-id, by-path) and the serial ports, for a rig file.",
    )
    devices.set_defaults(run=_devices)

    emulate = commands.add_parser(
        "emulate-board",
        help="run the laser board's firmware emulator on a pseudo-terminal",
        description="Start the laser board emulator on a new pseudo-terminal and print its "
        "device path (point a rig file's board.port or `scan --board` at it); then print "
        "every laser change until Ctrl-C or SIGTERM.",
    )
    emulate.add_argument("--dialect", choices=tuple(FIRMWARES), default="stripescan")
    emulate.add_argument("--lasers", type=int, default=3, help="laser outputs (default 3)")
    emulate.add_argument("--watchdog-ms", type=int, default=500, help="watchdog period, ms")
    emulate.add_argument("--max-on-ms", type=int, default=2000, help="maximum on-time, ms")
    emulate.add_argument("--log", type=Path, help="also append laser changes to this CSV file")
    emulate.add_argument("--quiet", action="store_true", help="print only the device path")
    emulate.set_defaults(run=_emulate_board)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 for bad input)."""
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        print(f"stripescan {args.command}: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
