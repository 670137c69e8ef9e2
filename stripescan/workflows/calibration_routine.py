"""The calibration routine on a recorded calibration session: intrinsics, stereo, laser planes
and hand–eye, each judged by a quality gate before anything is written.

A calibration session holds, per sweep, each camera's ambient frame (the board in ambient light,
the pattern frame) and one frame per laser with its stripe across the board, all at the
flange pose of that sweep. The steps run in order, each on the results of the ones before;
the rig in force is only replaced, as a whole, when every gate passes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from stripescan.calibration.handeye import HandEyeView, calibrate_handeye
from stripescan.calibration.intrinsics import IntrinsicsResult, calibrate_intrinsics
from stripescan.calibration.laser_imaging import ImageRegion, propose_region
from stripescan.calibration.laser_planes import PlaneView, calibrate_laser_plane
from stripescan.calibration.planes import Plane, points_on_plane
from stripescan.calibration.rig_calibration import (
    FILE_NAME_EXPECTED,
    LaserPlane,
    RigCalibration,
    is_file_name,
)
from stripescan.calibration.stereo import calibrate_stereo
from stripescan.calibration.targets import Board, Detection, ViewSet, board_pose, detect_views
from stripescan.config.rig_config import load_rig_config
from stripescan.drivers.session import FrameRecord, SessionReader
from stripescan.drivers.session.session_format import AMBIENT_LASER
from stripescan.triangulation.rig_stripes import RigStripes
from stripescan.triangulation.stripes import StripeSettings
from stripescan.utils.validation import FieldError
from stripescan.workflows.calibration_gates import Gate, GateLimits
from stripescan.workflows.calibration_images import (
    CORNER_DETECTOR,
    images_from_folder,
    pairs_from_session,
    session_views,
)
from stripescan.workflows.calibration_steps import STEP_NAMES
from stripescan.workflows.scanning import BoardShutdown, ScanSummary, scan

REGION_MARGIN_PX = 20.0  # a proposed region reaches this far past where its laser can be seen


@dataclass(frozen=True)
class CalibrationRun:
    """What :func:`calibrate_all` found: the new rig, every gate, and the views not used."""

    rig: RigCalibration
    gates: tuple[Gate, ...]
    not_found: dict[str, tuple[str, ...]]
    notes: tuple[str, ...] = ()

    @property
    def passed(self) -> bool:
        return all(gate.passed for gate in self.gates)

    def table(self) -> str:
        return "\n".join(gate.row() for gate in self.gates)


@dataclass(frozen=True, eq=False)
class CalibrationData:
    """A calibration session opened for the steps: board detections per camera and the
    frames of every sweep (``sweeps[s][camera][laser]``)."""

    session: SessionReader
    board: Board
    views: dict[str, ViewSet]
    sweeps: dict[int, dict]
    fix_aspect_ratio: bool = False  # intrinsics with fx = fy
    stripes: StripeSettings = field(default_factory=StripeSettings)  # the laser frames' stripes
    # Propose each laser's image regions for depths this factor beyond those its stripe was
    # seen at on the board (None: keep the rig in force's regions).
    region_depth_factor: float | None = None
    # The intrinsics' lens model (None: each camera keeps the rig in force's model).
    distortion_model: str | None = None
    notes: list[str] = field(default_factory=list)  # what the steps chose or left out
    # per-view residuals the steps found, for the report: what -> view name -> RMS px
    per_view_px: dict[str, dict[str, float]] = field(default_factory=dict)

    @classmethod
    def open(
        cls,
        session: SessionReader,
        board: Board,
        *,
        fix_aspect_ratio: bool = False,
        stripes: StripeSettings | None = None,
        region_depth_factor: float | None = None,
        distortion_model: str | None = None,
    ) -> CalibrationData:
        views, sweeps = session_views(session, board)
        return cls(
            session,
            board,
            views,
            sweeps,
            fix_aspect_ratio,
            stripes or StripeSettings(),
            region_depth_factor,
            distortion_model,
        )

    def __post_init__(self) -> None:
        if self.region_depth_factor is not None and not self.region_depth_factor >= 1.0:
            raise ValueError(
                f"the region depth factor must be at least 1, not {self.region_depth_factor}"
            )

    def board_views(self, rig: RigCalibration) -> list[tuple[FrameRecord, int, Detection]]:
        """Per view the board was found in: its ambient frame, the camera's index in ``rig``
        and the board's detection."""
        views = []
        for k, camera in enumerate(rig.cameras):
            found = {d.name: d for d in self.views[camera.name].detections}
            for by_camera in self.sweeps.values():
                frame = by_camera.get(camera.name, {}).get(AMBIENT_LASER)
                if frame is not None and frame.file in found:
                    views.append((frame, k, found[frame.file]))
        return views

    def board_poses(self, rig: RigCalibration) -> list[tuple[FrameRecord, int, np.ndarray]]:
        """:meth:`board_views` with T_cam_board (4x4, mm) through the camera's model in place
        of the detection."""
        return [
            (frame, k, board_pose(detection, rig.cameras[k]))
            for frame, k, detection in self.board_views(rig)
        ]

    def plane_views(self, rig: RigCalibration) -> dict[int, list[PlaneView]]:
        """Per laser, every camera's frames of it in sweeps whose ambient frame shows the
        board, with the stripe's centres against that ambient frame (``stripes``); each board
        pose is solved and each ambient frame decoded once for all lasers."""
        views: dict[int, list[PlaneView]] = {laser.id: [] for laser in rig.lasers}
        stripes = RigStripes(rig, self.stripes)
        for ambient, k, T_cam_board in self.board_poses(rig):
            background = self.session.read_image(ambient)
            for laser, found in views.items():
                frame = self.sweeps[ambient.sweep][ambient.camera].get(laser)
                if frame is not None:
                    image = self.session.read_image(frame)
                    stripe = stripes.extract(image, background, ambient.camera, laser)
                    found.append(
                        PlaneView(
                            name=frame.file,
                            camera_index=k,
                            camera=rig.cameras[k],
                            T_sensor_cam=rig.T_sensor_cam[k],
                            T_cam_board=T_cam_board,
                            pixels=stripe.pixels(),
                        )
                    )
        return views


def intrinsics_gates(result: IntrinsicsResult, limits: GateLimits) -> list[Gate]:
    """The gates of one camera's intrinsics: reprojection RMS (its limit scaled to the
    camera's image) and image coverage."""
    camera = result.camera
    rms_limit = limits.px("intrinsics_rms_px", camera.width, camera.height)
    return [
        Gate(f"{camera.name} reprojection RMS", result.rms_px, rms_limit, "px"),
        Gate(f"{camera.name} image coverage", result.coverage, limits.coverage, "", False),
    ]


def folder_intrinsics(
    folder: str | Path,
    board: Board,
    name: str,
    *,
    distortion_model: str = "plumb_bob",
    fix_aspect_ratio: bool = False,
    limits: GateLimits = GateLimits(),  # noqa: B008 - frozen, so a safe default
) -> tuple[IntrinsicsResult, list[Gate], ViewSet]:
    """One camera's intrinsics in ``distortion_model`` from a folder of board images, their
    gates, and the board's detections. ``name`` names its camera_info file: a plain file name
    (FieldError else)."""
    if not is_file_name(name):
        raise FieldError("--camera", FILE_NAME_EXPECTED, repr(name))
    views = detect_views(board, images_from_folder(folder), chessboard_method=CORNER_DETECTOR)
    result = calibrate_intrinsics(
        views, name, distortion_model=distortion_model, fix_aspect_ratio=fix_aspect_ratio
    )
    return result, intrinsics_gates(result, limits), views


def intrinsics_step(
    data: CalibrationData, rig: RigCalibration, limits: GateLimits
) -> tuple[RigCalibration, list]:
    """Every camera's intrinsics from its board views, in the lens model ``data`` asks for or
    else the rig in force's. Views dropped as outliers (a corner mislocated) are dropped from
    ``data`` for the later steps too."""
    cameras, gates = [], []
    for model in rig.cameras:
        result = calibrate_intrinsics(
            data.views[model.name],
            model.name,
            distortion_model=data.distortion_model or model.distortion_model,
            fix_aspect_ratio=data.fix_aspect_ratio,
        )
        cameras.append(result.camera)
        if result.dropped:
            data.notes.append(f"{model.name}: outlier views dropped: {', '.join(result.dropped)}")
        kept = tuple(d for d in data.views[model.name].detections if d.name not in result.dropped)
        data.views[model.name] = replace(data.views[model.name], detections=kept)
        data.per_view_px[f"{model.name} intrinsics"] = result.per_view_px
        gates += intrinsics_gates(result, limits)
    return replace(rig, cameras=tuple(cameras)), gates


def stereo_step(
    data: CalibrationData, rig: RigCalibration, limits: GateLimits
) -> tuple[RigCalibration, list]:
    """cam1's pose relative to cam0, intrinsics fixed; the sensor frame keeps cam0 where it is."""
    camera0, camera1 = rig.cameras[:2]
    stereo = calibrate_stereo(
        data.views[camera0.name],
        data.views[camera1.name],
        camera0,
        camera1,
        pair_names=pairs_from_session(data.session, camera0.name, camera1.name),
    )
    size = (camera0.width, camera0.height)
    gates = [
        Gate("stereo reprojection RMS", stereo.rms_px, limits.px("stereo_rms_px", *size), "px"),
        Gate("stereo epipolar error", stereo.epipolar_px, limits.px("epipolar_px", *size), "px"),
    ]
    if np.isfinite(stereo.rectified_row_px):
        gates.append(
            Gate(
                "stereo rectified row error",
                stereo.rectified_row_px,
                limits.px("epipolar_px", *size),
                "px",
            )
        )
        data.notes.append(
            f"stereo: {camera0.name} and {camera1.name}'s camera_info files carry the pair's "
            f"rectification (R, P; baseline {stereo.baseline_mm:.2f} mm)"
        )
    else:
        data.notes.append(
            f"stereo: {camera0.name} and {camera1.name} have no common rectified images (one in "
            "front of the other, or facing apart): their camera_info files carry none"
        )
    T_sensor_cam = (rig.T_sensor_cam[0], rig.T_sensor_cam[0] @ stereo.T_cam0_cam1)
    return replace(rig, T_sensor_cam=T_sensor_cam), gates


def lasers_step(
    data: CalibrationData, rig: RigCalibration, limits: GateLimits
) -> tuple[RigCalibration, list]:
    """Every laser's plane from its stripe on the board, both cameras' points together."""
    views = data.plane_views(rig)
    planes = [
        calibrate_laser_plane(laser.id, views[laser.id], board=data.board) for laser in rig.lasers
    ]
    gates = []
    for plane in planes:
        name = f"laser {plane.plane.id}"
        gates += [
            Gate(f"{name} plane residual", plane.residual_mm, limits.laser_residual_mm, "mm"),
            Gate(
                f"{name} board angle spread",
                plane.board_angle_spread_deg,
                limits.board_spread_deg,
                "deg",
                False,
            ),  # fmt: skip
            Gate(
                f"{name} cameras disagree (angle)",
                plane.camera_disagreement_deg or 0.0,
                limits.laser_cameras_deg,
                "deg",
            ),  # fmt: skip
            Gate(
                f"{name} cameras disagree (offset)",
                plane.camera_disagreement_mm or 0.0,
                limits.laser_cameras_mm,
                "mm",
            ),  # fmt: skip
        ]
    in_force = {laser.id: laser for laser in rig.lasers}
    lasers = []
    for result in planes:
        # The new plane keeps how its stripe shows in the images: its intensity, and its
        # regions unless new ones are proposed.
        old = in_force[result.plane.id]
        regions = dict(old.regions)
        if data.region_depth_factor is not None:
            regions = _proposed_regions(rig, result.plane, views[result.plane.id], data)
        lasers.append(replace(result.plane, intensity=old.intensity, regions=regions))
    return replace(rig, lasers=tuple(lasers)), gates


def _proposed_regions(
    rig: RigCalibration, plane: LaserPlane, views: list[PlaneView], data: CalibrationData
) -> dict[str, ImageRegion]:
    """Per camera, where ``plane`` can be seen at depths from the nearest of its stripe's
    points on the board over ``data.region_depth_factor`` to the farthest times it: the region
    :func:`propose_region` gives, widened by ``REGION_MARGIN_PX``; a note says which."""
    regions = {}
    for k, camera in enumerate(rig.cameras):
        depths = np.concatenate(
            [
                points_on_plane(view.pixels, camera, Plane.z0_of(view.T_cam_board), 0.0)[:, 2]
                for view in views
                if view.camera_index == k
            ]
            or [np.zeros(0)]
        )
        depths = depths[np.isfinite(depths)]
        if depths.size == 0:
            continue
        near = float(depths.min()) / data.region_depth_factor
        far = float(depths.max()) * data.region_depth_factor
        region = propose_region(
            camera,
            Plane.of(plane, rig.T_sensor_cam[k]),
            lambda points, near=near, far=far: (points[:, 2] >= near) & (points[:, 2] <= far),
            margin_px=REGION_MARGIN_PX,
        )
        if region is not None:
            regions[camera.name] = region
            data.notes.append(
                f"laser {plane.id} region in {camera.name}: proposed for depths "
                f"{near:.0f} to {far:.0f} mm"
            )
    return regions


def handeye_step(
    data: CalibrationData, rig: RigCalibration, limits: GateLimits
) -> tuple[RigCalibration, list]:
    """T_flange_sensor from every camera's board views and the flange poses they were taken
    at, refined on the corners' reprojection error (``calibration.handeye``)."""
    views = [
        HandEyeView(
            frame.file, frame.T_world_flange, detection, rig.cameras[k], rig.T_sensor_cam[k]
        )
        for frame, k, detection in data.board_views(rig)
    ]
    result = calibrate_handeye(views)
    starts = ", ".join(
        f"{name} {before:.3g} -> {after:.3g} px"
        for name, (before, after) in result.per_method.items()
    )
    data.notes.append(f"hand-eye: refined from {result.start}; reprojection RMS by start: {starts}")
    if result.dropped:
        data.notes.append(f"hand-eye: outlier views dropped: {', '.join(result.dropped)}")
    data.per_view_px["hand-eye"] = result.per_view_px
    pose_mm, pose_deg = result.mean_pose_error_mm, result.mean_pose_error_deg
    widest = max(rig.cameras, key=lambda camera: math.hypot(camera.width, camera.height))
    rms_limit = limits.px("handeye_px", widest.width, widest.height)
    gates = [
        Gate("hand-eye reprojection RMS", result.rms_px, rms_limit, "px"),
        Gate("hand-eye target pose vs PnP, mean", pose_mm, limits.handeye_mm, "mm"),
        Gate("hand-eye target pose vs PnP, rotation", pose_deg, limits.handeye_deg, "deg"),
    ]
    return replace(rig, T_flange_sensor=result.T_mount_sensor), gates


STEPS = dict(
    zip(STEP_NAMES, (intrinsics_step, stereo_step, lasers_step, handeye_step), strict=True)
)


def calibrate(
    data: CalibrationData,
    in_force: RigCalibration,
    steps: tuple[str, ...] = STEP_NAMES,
    limits: GateLimits = GateLimits(),  # noqa: B008 - frozen, so a safe default
    progress: Callable[[str], None] | None = None,
) -> CalibrationRun:
    """Run ``steps`` in order, each on the rig the ones before produced, starting from the rig
    in force (which supplies the name, the camera names and the sensor frame)."""
    rig, gates = in_force, []
    for step in steps:
        if progress is not None:
            progress(step)
        rig, found = STEPS[step](data, rig, limits)
        gates += found
    not_found = {name: view_set.not_found for name, view_set in data.views.items()}
    return CalibrationRun(rig, tuple(gates), not_found, tuple(data.notes))


def rig_in_force_path(
    rig_dir: str | Path, session: SessionReader, given: str | Path | None = None
) -> Path:
    """The calibration a run starts from: ``given``, else ``rig_dir``/rig.yaml when there is
    one, else the calibration ``session`` was recorded with."""
    if given is not None:
        return Path(given)
    written = Path(rig_dir) / "rig.yaml"
    return written if written.exists() else session.calibration_dir / "rig.yaml"


def capture_session(
    rig_file: str | Path,
    rig_dir: str | Path,
    *,
    sweeps: int | None = None,
    board_port: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    shutdown: BoardShutdown | None = None,
) -> ScanSummary:
    """Record a calibration session through the devices of the rig file ``rig_file`` into
    ``rig_dir``/capture: ``sweeps`` board poses (default the rig file's), the board on
    ``board_port`` (default the rig file's); ``shutdown`` as :func:`scan` takes it."""
    return scan(
        load_rig_config(rig_file),
        Path(rig_dir) / "capture",
        sweeps=sweeps,
        board_port=board_port,
        progress=progress,
        shutdown=shutdown,
    )
