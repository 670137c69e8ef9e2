"""A recorded session to world points and voxels: the triangulation stage of offline replay.

Per sweep and camera, each laser frame has its stripe extracted against the sweep's ambient
frame; the centres become points on that laser's plane (camera frame), then sensor frame,
where the two cameras' points of the same laser are cross-checked; the points that survive go
through the hand–eye transform and the frame's pose into the world frame and the voxel grid.
Every point dropped is counted with its cause.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stripescan.calibration.planes import Plane, points_on_plane
from stripescan.calibration.rig_calibration import (
    RIG_YAML,
    LaserPlane,
    RigCalibration,
    load_rig_calibration,
)
from stripescan.config.replay_config import TriangulationSettings
from stripescan.drivers.session import FrameRecord, SessionReader
from stripescan.drivers.session.session_format import (
    ALL_LASERS,
    AMBIENT_LASER,
    SessionFormatError,
    format_error,
)
from stripescan.triangulation.consistency import CONTRADICTED, cross_check
from stripescan.triangulation.free_space import FREE_SPACE_PLY, FreeSpace, write_free_space_ply
from stripescan.triangulation.lasers_together import told_apart
from stripescan.triangulation.ply import write_points_ply, write_voxels_ply
from stripescan.triangulation.rig_stripes import RigStripes
from stripescan.triangulation.stripes import REJECT_NAMES, Stripe
from stripescan.triangulation.voxels import VoxelGrid, Voxels
from stripescan.utils.transforms import transform_points

POINTS_PLY = "points.ply"
VOXELS_PLY = "voxels.ply"


@dataclass(frozen=True, eq=False)
class StripePoints:
    """World points (N, 3) in mm with, per point, the camera index in the rig, the laser id,
    the sweep, the frame's seq and the scan line (image row for vertical stripes) it came
    from, its centre (px) along that line, and ``origin_mm`` (N, 3) the centre of the camera
    that saw it (world, mm): the ray between the two crossed empty space."""

    points_mm: np.ndarray
    camera: np.ndarray
    laser: np.ndarray
    sweep: np.ndarray
    seq: np.ndarray
    line: np.ndarray
    centre_px: np.ndarray
    origin_mm: np.ndarray

    def __len__(self) -> int:
        return len(self.points_mm)

    @classmethod
    def concatenate(cls, parts: list[StripePoints]) -> StripePoints:
        if not parts:
            integers = [np.empty(0, dtype=np.int64)] * 5
            return cls(np.empty((0, 3)), *integers, np.empty(0), np.empty((0, 3)))
        names = ("points_mm", "camera", "laser", "sweep", "seq", "line", "centre_px", "origin_mm")
        return cls(*(np.concatenate([getattr(p, n) for p in parts]) for n in names))


@dataclass(frozen=True)
class FrameGap:
    """A frame the stage could not use: its seq, image file (relative to the session) and why."""

    seq: int
    file: str
    reason: str


@dataclass(frozen=True, eq=False)
class Triangulation:
    """The stage's result: the kept points, the voxel grid they fill, the counts of lines and
    points dropped, by cause, the lines measured from a clipped core (``clipped``), and the
    frames skipped (``gaps``: unreadable images, and laser frames whose ambient frame is
    unreadable), which the rest of the session goes on without. ``labelled`` counts the lines
    of frames with every laser on by the cue that gave each its laser (agreement, region,
    order, continuity) or that left it (ambiguous, no plane)."""

    points: StripePoints
    grid: VoxelGrid
    frames: int
    rejected: dict[str, int]
    confirmed: int
    seen_once: int
    seconds: float
    gaps: tuple[FrameGap, ...] = ()
    clipped: int = 0
    labelled: dict[str, int] = field(default_factory=dict)

    def free_space(self) -> FreeSpace:
        """The voxels of the grid's lattice that the rays from each point's camera to the
        point crossed, for the points inside the grid's bounds: the free space is held densely
        over their extent, so a stray point far outside would make it vast."""
        points = self.points
        inside = self.grid.inside(points.points_mm)
        return FreeSpace.carve(
            points.origin_mm[inside], points.points_mm[inside], self.grid.lattice
        )


@dataclass
class _Counts:
    """What the stage counts as it goes: points and lines dropped by cause, the cross-check's
    verdicts, and how the lines of frames with every laser on were told apart."""

    rejected: Counter[str] = field(default_factory=Counter)
    verdicts: Counter[int] = field(default_factory=Counter)
    labelled: Counter[str] = field(default_factory=Counter)


# One camera's points of one laser in one frame: (camera index, frame, sensor-frame points
# (N, 3) mm, scan lines (N,), centres along them (N,) px).
_Entry = tuple[int, FrameRecord, np.ndarray, np.ndarray, np.ndarray]


def session_calibration(reader: SessionReader) -> RigCalibration:
    """The calibration recorded in a session (``calibration/rig.yaml``), checked to hold every
    camera and laser that the session's frames use; FieldError (naming the rig file) if not,
    FileNotFoundError when there is none."""
    path = reader.calibration_dir / RIG_YAML
    rig = load_rig_calibration(path)
    cameras = [camera.name for camera in rig.cameras]
    lasers = sorted(laser.id for laser in rig.lasers)
    for spec in reader.cameras:
        if spec.id not in cameras:
            raise format_error(
                path, "cameras", f"a camera {spec.id!r} (the session's)", repr(cameras)
            )
    for laser in reader.lasers:
        if laser not in lasers:
            raise format_error(
                path, "lasers", f"a plane for laser {laser} (the session's)", repr(lasers)
            )
    return rig


def triangulate_session(
    session: SessionReader | str | Path,
    settings: TriangulationSettings = TriangulationSettings(),  # noqa: B008 - frozen
    *,
    rig: RigCalibration | None = None,
    progress: Callable[[int, int], None] | None = None,
    sweeps: Collection[int] | None = None,
) -> Triangulation:
    """Triangulate every sweep of ``session`` with ``rig`` (default: the calibration recorded
    in the session) into world points and voxels.

    ``sweeps`` selects the sweeps (by number) to triangulate, default all: the result then
    holds only their frames, points and counts, and :func:`merge_triangulations` of the
    results for a partition of the sweeps is the triangulation of them all.
    """
    started = time.perf_counter()
    reader = session if isinstance(session, SessionReader) else SessionReader(session)
    rig = session_calibration(reader) if rig is None else rig
    grid = VoxelGrid(settings.lattice, settings.bounds_mm)
    stripes = RigStripes(rig, settings.stripes)
    counts = _Counts()
    clipped = 0
    kept: list[StripePoints] = []
    gaps: list[FrameGap] = []
    chosen = reader.sweeps()
    if sweeps is not None:
        wanted = set(sweeps)
        if not wanted <= chosen.keys():
            missing = sorted(wanted - chosen.keys())
            raise ValueError(f"{reader.path}: the session has no sweeps {missing}")
        chosen = {sweep: group for sweep, group in chosen.items() if sweep in wanted}
    frames = 0
    images_of_sweeps = reader.read_ahead(chosen.values())
    for done, (frames_of_sweep, images) in enumerate(
        zip(chosen.values(), images_of_sweeps, strict=True), start=1
    ):
        parts, clipped_lines = _sweep_points(
            reader, stripes, frames_of_sweep, images, settings, counts, gaps
        )
        clipped += clipped_lines
        frames += len(frames_of_sweep)
        if parts:
            points = StripePoints.concatenate(parts)
            inside = grid.add(points.points_mm)
            counts.rejected["outside the voxel bounds"] += len(points) - inside
            kept.append(points)
        if progress is not None:
            progress(done, len(chosen))
    return Triangulation(
        points=StripePoints.concatenate(kept),
        grid=grid,
        frames=frames,
        rejected=dict(counts.rejected),
        confirmed=counts.verdicts[0],
        seen_once=counts.verdicts[1],
        seconds=time.perf_counter() - started,
        gaps=tuple(gaps),
        clipped=clipped,
        labelled=dict(counts.labelled),
    )


def merge_triangulations(parts: Sequence[Triangulation]) -> Triangulation:
    """One triangulation of the sweeps of ``parts`` (results of :func:`triangulate_session` on
    disjoint sweeps of one session, with the same settings), given in sweep order: points and
    gaps in that order, counts summed, voxel grids merged — the same hit counts as one run
    over those sweeps, and the same centroids to float rounding. ``seconds`` is the sum of
    the parts' (the work, not the wall time, where they ran side by side)."""
    if not parts:
        raise ValueError("no triangulations to merge")
    first = parts[0].grid
    grid = VoxelGrid(first.lattice, first.bounds_mm)
    # Counter.update, unlike +, keeps a cause counted zero times, as a single run reports it.
    rejected: Counter[str] = Counter()
    labelled: Counter[str] = Counter()
    for part in parts:
        grid.merge(part.grid)
        rejected.update(part.rejected)
        labelled.update(part.labelled)
    return Triangulation(
        points=StripePoints.concatenate([part.points for part in parts]),
        grid=grid,
        frames=sum(part.frames for part in parts),
        rejected=dict(rejected),
        confirmed=sum(part.confirmed for part in parts),
        seen_once=sum(part.seen_once for part in parts),
        seconds=sum(part.seconds for part in parts),
        gaps=tuple(gap for part in parts for gap in part.gaps),
        clipped=sum(part.clipped for part in parts),
        labelled=dict(labelled),
    )


def _sweep_points(
    reader: SessionReader,
    stripes: RigStripes,
    frames: tuple[FrameRecord, ...],
    images: dict[int, np.ndarray | SessionFormatError],
    settings: TriangulationSettings,
    counts: _Counts,
    gaps: list[FrameGap],
) -> tuple[list[StripePoints], int]:
    """The world points of one sweep, from its frames' ``images`` by seq (or the error that
    refused one), cross-checked between cameras laser by laser, and how many of its lines were
    measured from a clipped core; frames that cannot be used are added to ``gaps``. A frame
    with every laser on has its lines told apart first (``triangulation.lasers_together``)."""
    # Each camera's ambient frame serves all of its laser frames.
    ambient = {f.camera: _image(f, images, gaps) for f in frames if f.laser == AMBIENT_LASER}
    rig = stripes.rig
    clipped = 0
    planes = {plane.id: plane for plane in rig.lasers}
    # Per (frame's laser value, laser id): (camera, frame, sensor points, lines, centres).
    in_sensor: dict[tuple[int, int], list[_Entry]] = {}
    together: list[tuple[FrameRecord, np.ndarray, np.ndarray | None]] = []
    for frame in frames:
        if frame.laser == AMBIENT_LASER:
            continue
        if frame.camera in ambient and ambient[frame.camera] is None:
            reason = f"the ambient frame of sweep {frame.sweep} ({frame.camera}) is unreadable"
            gaps.append(FrameGap(frame.seq, frame.file, reason))
            continue
        image = _image(frame, images, gaps)
        if image is None:
            continue
        background = ambient.get(frame.camera)
        if frame.laser == ALL_LASERS:
            together.append((frame, image, background))
            continue
        stripe = stripes.extract(image, background, frame.camera, frame.laser)
        entry, clipped_lines = _entry(stripes, frame, planes[frame.laser], stripe, settings, counts)
        clipped += clipped_lines
        in_sensor.setdefault((frame.laser, frame.laser), []).append(entry)
    if together:
        lit = stripes.only(reader.lasers)
        per_view, decided = told_apart(
            lit,
            [(frame.camera, image, background) for frame, image, background in together],
            min_incidence_deg=settings.min_incidence_deg,
            angle_tolerance_deg=settings.angle_tolerance_deg,
            range_tolerance_mm=settings.range_tolerance_mm,
        )
        counts.labelled.update(decided)
        counts.rejected["ambiguous between lasers"] += decided["ambiguous"]
        counts.rejected["ray meets no laser plane"] += decided["no plane"]
        for (frame, *_), lasers_stripes in zip(together, per_view, strict=True):
            for laser, stripe in zip(lit.rig.lasers, lasers_stripes, strict=True):
                entry, clipped_lines = _entry(stripes, frame, laser, stripe, settings, counts)
                clipped += clipped_lines
                in_sensor.setdefault((ALL_LASERS, laser.id), []).append(entry)

    parts = []
    for (_, laser), seen in in_sensor.items():
        keep = [np.ones(len(points), dtype=bool) for _, _, points, _, _ in seen]
        if settings.cross_check and len(seen) == 2:
            results = cross_check(
                seen[0][2],
                seen[1][2],
                planes[laser],
                angle_tolerance_deg=settings.angle_tolerance_deg,
                range_tolerance_mm=settings.range_tolerance_mm,
            )
            for index, verdict in enumerate(results):
                keep[index] = verdict != CONTRADICTED
                counts.verdicts.update(Counter(verdict.tolist()))
                counts.rejected["contradicted by the other camera"] += int(
                    np.count_nonzero(~keep[index])
                )
        for (k, frame, points, lines, centres), mask in zip(seen, keep, strict=True):
            T_world_sensor = frame.T_world_flange @ rig.T_flange_sensor
            camera_centre = (T_world_sensor @ rig.T_sensor_cam[k])[:3, 3]
            n = int(np.count_nonzero(mask))
            parts.append(
                StripePoints(
                    points_mm=transform_points(T_world_sensor, points[mask]),
                    camera=np.full(n, k),
                    laser=np.full(n, laser),
                    sweep=np.full(n, frame.sweep),
                    seq=np.full(n, frame.seq),
                    line=lines[mask],
                    centre_px=centres[mask],
                    origin_mm=np.tile(camera_centre, (n, 1)),
                )
            )
    return parts, clipped


def _entry(
    stripes: RigStripes,
    frame: FrameRecord,
    laser: LaserPlane,
    stripe: Stripe,
    settings: TriangulationSettings,
    counts: _Counts,
) -> tuple[_Entry, int]:
    """The sensor-frame points of ``laser``'s ``stripe`` in ``frame``, with its lines
    rejected counted; and how many of its lines were measured from a clipped core."""
    rig = stripes.rig
    k = rig.camera(frame.camera)
    counts.rejected.update(Counter(REJECT_NAMES[r] for r in stripe.reason[~stripe.valid]))
    plane = Plane.of(laser, rig.T_sensor_cam[k])
    points_cam = points_on_plane(stripe.pixels(), rig.cameras[k], plane, settings.min_incidence_deg)
    usable = np.isfinite(points_cam[:, 0])
    counts.rejected["ray grazing the laser plane"] += int(np.count_nonzero(~usable))
    points_sensor = transform_points(rig.T_sensor_cam[k], points_cam[usable])
    centres = stripe.centre[stripe.valid][usable]
    entry = (k, frame, points_sensor, stripe.lines()[usable], centres)
    return entry, int(np.count_nonzero(stripe.clipped & stripe.valid))


def _image(
    frame: FrameRecord,
    images: dict[int, np.ndarray | SessionFormatError],
    gaps: list[FrameGap],
) -> np.ndarray | None:
    """The frame's image, or None with the frame added to ``gaps`` when it could not be read."""
    image = images[frame.seq]
    if isinstance(image, SessionFormatError):
        gaps.append(FrameGap(frame.seq, frame.file, str(image)))
        return None
    return image


def triangulation_problems(
    triangulation: Triangulation, settings: TriangulationSettings
) -> list[str]:
    """What makes a triangulation unusable, in words for a report: no stripe point at all, or
    none inside the voxel bounds (a scan outside the configured workspace is not an empty
    one)."""
    if len(triangulation.points) == 0:
        return ["empty scan: no stripe point was found in any frame"]
    if triangulation.grid.points == 0:
        low, high = settings.bounds_mm
        return [
            f"every one of the {len(triangulation.points)} points fell outside the voxel "
            f"bounds {list(low)} to {list(high)} mm (triangulation.bounds_mm): the scan is "
            "elsewhere, not empty"
        ]
    return []


def write_clouds(
    folder: Path, triangulation: Triangulation, voxels: Voxels, free_space: FreeSpace
) -> dict[str, str]:
    """``points.ply`` (camera, laser and sweep per point), ``voxels.ply`` (hits, i, j, k per
    voxel, at its centroid) and ``free-space.ply`` (i, j, k and the rays that crossed it, per
    crossed voxel, at its centre) into ``folder``, each when it has a point to hold (Open3D
    writes no empty cloud); returns what was written, "points", "voxels" and "free_space" ->
    file name."""
    files = {}
    points = triangulation.points
    if len(points):
        fields = {"camera": points.camera, "laser": points.laser, "sweep": points.sweep}
        write_points_ply(folder / POINTS_PLY, points.points_mm, fields)
        files["points"] = POINTS_PLY
    if len(voxels):
        write_voxels_ply(folder / VOXELS_PLY, voxels)
        files["voxels"] = VOXELS_PLY
    if write_free_space_ply(folder / FREE_SPACE_PLY, free_space):
        files["free_space"] = FREE_SPACE_PLY
    return files


def triangulate_into(
    session: str | Path,
    out: str | Path,
    settings: TriangulationSettings,
    *,
    min_hits: int = 1,
    force: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[Triangulation, Voxels, dict[str, str]]:
    """Triangulate ``session`` and write its clouds into the folder ``out`` (created when
    missing; see :func:`write_clouds`), the voxels those of ``min_hits`` hits or more. Existing
    clouds there are refused (FileExistsError, before any work) unless ``force``."""
    out = Path(out)
    names = (POINTS_PLY, VOXELS_PLY, FREE_SPACE_PLY)
    existing = [str(out / name) for name in names if (out / name).exists()]
    if existing and not force:
        raise FileExistsError(f"{', '.join(existing)} exist (give --force to replace)")
    triangulation = triangulate_session(session, settings, progress=progress)
    voxels = triangulation.grid.voxels(min_hits=min_hits)
    out.mkdir(parents=True, exist_ok=True)
    files = write_clouds(out, triangulation, voxels, triangulation.free_space())
    return triangulation, voxels, files
