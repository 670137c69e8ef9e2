"""A camera of the simulated rig that renders the scene live, at the pose a robot reports now.

The ``simulated`` camera backend: behind the same interface as the V4L2 camera, it renders a
camera of the scene's simulated sensor head, with the laser the rig last switched on, at the
flange pose the robot at ``robot`` (host:port, the JSON-lines protocol, e.g. the robot
emulator) reports at the moment of the grab. So a scan with a simulated robot and simulated
cameras sees what a real rig would: frames taken while the robot moves show it moving, and
the poses the scan records must come from the robot's stream at the frames' times to agree
with the images. Frame times are CLOCK_MONOTONIC ns, as a V4L2 camera's. The scene file is
read again whenever it changes, so that a test can move an object in the cell while the robot
is away.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np

from stripescan.config.scene import load_scene
from stripescan.drivers.cameras.camera import (
    Camera,
    CameraConfigError,
    CameraError,
    CameraSettings,
    Frame,
    realtime_of,
)
from stripescan.drivers.robots.pose_stream import PoseStream
from stripescan.drivers.robots.robot_lines import RobotError, read_pose
from stripescan.drivers.session.session_format import ALL_LASERS, AMBIENT_LASER
from stripescan.simulator.imaging import read_imaging
from stripescan.simulator.render import Hits, Renderer
from stripescan.simulator.simulated_rig import read_sim_rig
from stripescan.utils.transforms import pose_to_matrix


class SimulatedCamera(Camera):
    """Camera ``camera_id`` rendering ``source_camera`` (default the same name) of the scene
    file ``scene`` at the pose of the robot at ``robot``; ``seed`` (default the scene's)
    seeds each frame's noise with the frame's number."""

    def __init__(
        self,
        camera_id: str,
        scene: str | os.PathLike[str],
        robot: str,
        *,
        source_camera: str | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__(camera_id)
        self.scene_path = Path(scene)
        self.robot = PoseStream(robot, clock_samples=1)
        self.source_camera = camera_id if source_camera is None else source_camera
        self.seed = seed
        self._renderer: Renderer | None = None
        self._laser = AMBIENT_LASER
        self._seq = 0
        self._grabbed: tuple[int, int, tuple[float, ...]] | None = None
        self._cast: tuple[tuple[float, ...], Hits] | None = None  # the last pose and its hits

    def open(self) -> None:
        """Build the scene's renderer and connect to the robot; CameraError naming either."""
        if self._renderer is not None:
            return
        self._load_scene()
        try:
            self.robot.open()
        except RobotError as error:
            raise CameraError(f"simulated camera {self.id!r}: {error}") from error
        self._seq, self._grabbed = 0, None

    def _load_scene(self) -> None:
        """Read the scene file and build its renderer; the file's state is kept, to see when
        it changes."""
        self._scene_state = self._file_state()
        scene = load_scene(self.scene_path)
        rig = read_sim_rig(scene.source, scene.rig)
        names = [camera.name for camera in rig.cameras]
        if self.source_camera not in names:
            raise CameraError(
                f"{self.scene_path}: no camera {self.source_camera!r} in the simulated rig "
                f"(it has {', '.join(names)})"
            )
        self._index = names.index(self.source_camera)
        self._model = rig.cameras[self._index]
        self._imaging = read_imaging(scene.source, scene.imaging)
        self._seed_base = scene.seed if self.seed is None else self.seed
        self._renderer = Renderer(scene, rig, self._imaging)
        self._cast = None

    def _file_state(self) -> tuple[int, int]:
        status = self.scene_path.stat()
        return status.st_mtime_ns, status.st_size

    def close(self) -> None:
        self.robot.close()
        self._renderer = None
        self._cast = None

    def configure(
        self, *, width: int, height: int, pixel_format: str, exposure_us: float
    ) -> CameraSettings:
        """Accept only the simulated camera's size, format and exposure."""
        self._require_open()
        own = CameraSettings(
            self._model.width,
            self._model.height,
            "GREY" if self._imaging.laser_rgb is None else "BGR3",
            self._imaging.exposure_us,
        )
        for field, asked in (("width", width), ("height", height), ("pixel_format", pixel_format)):
            if asked != getattr(own, field):
                raise self._config_error(field, asked, getattr(own, field))
        if not math.isclose(exposure_us, own.exposure_us, rel_tol=1e-9):
            raise self._config_error("exposure_us", exposure_us, own.exposure_us)
        return own

    def lighting_changed(self, laser: int, t_ns: int) -> None:
        """Light the next frames with ``laser`` (-1: none, -2: every laser of the rig)."""
        self._laser = laser

    def grab(self) -> None:
        """Note the time and ask the robot where the flange is now."""
        self._require_open()
        if self._file_state() != self._scene_state:
            self._load_scene()
        t_ns = time.monotonic_ns()
        try:
            _, pose = read_pose(self.robot.request("pose"), f"robot {self.robot.address} pose")
        except (RobotError, ValueError) as error:
            raise CameraError(f"simulated camera {self.id!r}: {error}") from error
        self._grabbed = (t_ns, self._laser, pose)

    def retrieve(self) -> Frame:
        """Render the grabbed frame (the rays cast again only when the flange moved)."""
        renderer = self._require_open()
        if self._grabbed is None:
            raise CameraError(f"simulated camera {self.id!r}: retrieve() without a grab()")
        t_ns, laser, pose = self._grabbed
        self._grabbed = None
        T_world_flange = pose_to_matrix(pose[:3], pose[3:])
        if self._cast is None or self._cast[0] != pose:
            self._cast = (pose, renderer.cast_camera(T_world_flange, self._index))
        hits = self._cast[1]
        light = None
        if laser != AMBIENT_LASER:
            lasers = {s.projector.id: s for s in renderer.lasers_in_world(T_world_flange)}
            if laser != ALL_LASERS and laser not in lasers:
                raise CameraError(f"simulated camera {self.id!r}: no laser {laser} in the rig")
            lit = list(lasers.values()) if laser == ALL_LASERS else [lasers[laser]]
            light = renderer.radiance(hits, self._index, lit)
        ambient = renderer.radiance(hits, self._index, None)
        rng = np.random.default_rng([self._seed_base, self._index, self._seq])
        image = self._imaging.expose(ambient, light, rng)
        frame = Frame(image, self.id, self._seq, t_ns, self._imaging.exposure_us, realtime_of(t_ns))
        self._seq += 1
        return frame

    def _require_open(self) -> Renderer:
        if self._renderer is None:
            raise CameraError(f"simulated camera {self.id!r} ({self.scene_path}): not open")
        return self._renderer

    def _config_error(self, field: str, asked: object, own: object) -> CameraConfigError:
        return CameraConfigError(
            f"{self.scene_path}: simulated camera {self.source_camera!r}: {field}: asked for "
            f"{asked!r}, but it renders {own!r}"
        )
