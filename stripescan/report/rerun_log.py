"""A Rerun recording of a scan or a replay: what the sensor saw and what was made of it, sweep by
sweep, in the world frame with the robot's poses (rerun-sdk, the ``rerun`` extra).

Entities (lengths in mm, as everywhere in the suite):

- ``world/flange``: the flange's pose at each frame time (``Transform3D``);
  ``world/flange/sensor`` the hand–eye and ``…/sensor/camK`` each camera's mount (static), with
  its ``Pinhole`` (K and the image size), so the viewer draws each camera's frustum;
- ``…/camK/image``: each frame, JPEG-compressed for viewing (the session keeps the lossless
  PNG), and ``…/camK/image/stripes`` its stripe centres (``Points2D``, px);
- ``world/points``: the sweep's world points, coloured by laser;
- ``world/voxels``: the voxels so far, ``world/obstacles`` the obstacle voxels by object, and
  ``world/model/N`` each node count's mesh and graph.

Timelines: ``sweep`` (the sweep number) and ``capture_time`` (each frame's CLOCK_REALTIME
stamp where the session has one, else its capture time). The recording goes to a file, to a
viewer (``connect``: a Rerun gRPC URL such as ``rerun+http://127.0.0.1:9876/proxy``), or to
both.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from stripescan.modeling.mesh_export import cluster_colours
from stripescan.utils.transforms import matrix_to_pose

if TYPE_CHECKING:
    from stripescan.calibration.rig_calibration import RigCalibration
    from stripescan.drivers.session import SessionReader
    from stripescan.workflows.obstacle_models import Modelling
    from stripescan.workflows.session_triangulation import StripePoints

INSTALL_HINT = "pip install 'stripescan[rerun]'"
RERUN_FILE = "scan.rrd"  # in a session a scan recorded
REPLAY_RERUN_FILE = "replay.rrd"  # in a replay's output folder


@dataclass(frozen=True)
class RerunTarget:
    """Where a Rerun recording goes: into the session or output folder (``file``), to the
    viewer at ``connect`` (a Rerun gRPC URL), or both."""

    file: bool = True
    connect: str | None = None


LASER_COLOURS = np.array([[230, 40, 40], [40, 200, 40], [40, 90, 230], [230, 200, 40]], np.uint8)
_JPEG_QUALITY = 85


class RerunLog:
    """The recording of one session (see the module docstring): to ``path`` (an .rrd file,
    written as it goes), to the viewer at ``connect``, or both. Use as a context manager."""

    def __init__(
        self,
        rig: RigCalibration,
        *,
        path: str | Path | None = None,
        connect: str | None = None,
        name: str = "stripescan",
    ) -> None:
        try:
            import rerun as rr
        except ModuleNotFoundError as error:
            raise ValueError(f"a Rerun recording needs rerun-sdk ({INSTALL_HINT})") from error
        if path is None and connect is None:
            raise ValueError("a Rerun recording needs a file or a viewer to go to")
        self.rr = rr
        self.rig = rig
        self.rec = rr.RecordingStream(name)
        sinks = []
        if path is not None:
            sinks.append(rr.FileSink(str(path)))
        if connect is not None:
            sinks.append(rr.GrpcSink(connect))
        self.rec.set_sinks(*sinks)
        self._log_rig()

    def __enter__(self) -> RerunLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Flush everything logged to the file and the viewer."""
        self.rec.flush()
        self.rec.disconnect()

    def _camera_path(self, camera: str) -> str:
        return f"world/flange/sensor/{camera}"

    def _log_rig(self) -> None:
        rr = self.rr
        self.rec.log("world/flange/sensor", _transform(rr, self.rig.T_flange_sensor), static=True)
        for camera, T in zip(self.rig.cameras, self.rig.T_sensor_cam, strict=True):
            path = self._camera_path(camera.name)
            self.rec.log(path, _transform(rr, T), static=True)
            self.rec.log(
                path,
                rr.Pinhole(image_from_camera=camera.K, resolution=[camera.width, camera.height]),
                static=True,
            )

    def sweep(self, reader: SessionReader, sweep: int, points: StripePoints | None = None) -> None:
        """Sweep ``sweep``'s frames from the session ``reader`` (images and poses), with their
        stripe centres and world points when ``points`` (the sweep's, or more) are given."""
        rr = self.rr
        frames = reader.sweeps().get(sweep, ())
        index = {camera.name: k for k, camera in enumerate(self.rig.cameras)}
        for frame in frames:
            stamp = frame.t_ns if frame.t_realtime_ns is None else frame.t_realtime_ns
            self.rec.set_time("sweep", sequence=sweep)
            self.rec.set_time("capture_time", timestamp=stamp * 1e-9)
            self.rec.log("world/flange", _transform(rr, frame.T_world_flange))
            image = reader.read_image(frame)
            entity = f"{self._camera_path(frame.camera)}/image"
            colour = image.ndim == 3
            logged = rr.Image(image[:, :, ::-1] if colour else image)
            self.rec.log(entity, logged.compress(jpeg_quality=_JPEG_QUALITY))
            if points is not None:
                mine = (points.seq == frame.seq) & (points.camera == index.get(frame.camera, -1))
                if np.any(mine):
                    self.rec.log(f"{entity}/stripes", rr.Points2D(self._pixels(points, mine)))
        if points is not None:
            chosen = points.sweep == sweep
            self.rec.set_time("sweep", sequence=sweep)
            colours = LASER_COLOURS[points.laser[chosen] % len(LASER_COLOURS)]
            self.rec.log("world/points", rr.Points3D(points.points_mm[chosen], colors=colours))

    def _pixels(self, points: StripePoints, chosen: np.ndarray) -> np.ndarray:
        """The stripe centres (u, v) px of the chosen points: line and centre along it."""
        line, centre = points.line[chosen], points.centre_px[chosen]
        if self.rig.stripe_orientation == "vertical":
            return np.column_stack([centre, line])
        return np.column_stack([line, centre])

    def model(self, sweep: int, modelling: Modelling, voxel_mm: float) -> None:
        """The voxels, the obstacle voxels by object and each model after sweep ``sweep``."""
        rr = self.rr
        self.rec.set_time("sweep", sequence=sweep)
        half = np.full(3, voxel_mm / 2)
        voxels = modelling.points_mm
        self.rec.log("world/voxels", rr.Points3D(voxels, radii=voxel_mm / 4, colors=[150] * 3))
        obstacle = voxels[modelling.obstacle]
        colours = cluster_colours(modelling.obstacle_clusters())
        self.rec.log(
            "world/obstacles",
            rr.Boxes3D(
                centers=obstacle, half_sizes=np.tile(half, (len(obstacle), 1)), colors=colours
            ),
        )
        for run in modelling.runs:
            if run.model is None:
                continue
            model, entity = run.model, f"world/model/{run.n_nodes}"
            node_colours = cluster_colours(model.cluster)
            if len(model.triangles):
                self.rec.log(f"{entity}/mesh", rr.Mesh3D(
                    vertex_positions=model.nodes_mm, triangle_indices=model.triangles,
                    vertex_colors=node_colours,
                ))  # fmt: skip
            strips = model.nodes_mm[np.asarray(model.edges)]
            self.rec.log(f"{entity}/graph", rr.LineStrips3D(strips, colors=[40, 40, 40]))


def _transform(rr: Any, T: np.ndarray) -> Any:
    """A 4x4 rigid transform (mm) as the child's pose in its parent."""
    position, quaternion = matrix_to_pose(T)
    return rr.Transform3D(translation=position, quaternion=rr.Quaternion(xyzw=quaternion))
