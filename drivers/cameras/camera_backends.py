"""The camera backends, by the name a rig file gives them: the one list of them.

Each is a :class:`~stripescan.drivers.cameras.camera.Camera` subclass in a module of its own,
imported only when its name is asked for, so the playback backend never loads OpenCV's capture
code and the V4L2 backend never reads sessions. A new backend is one such module and one line
here; the README's "Extending" section shows one.
"""

from __future__ import annotations

from stripescan.drivers.backends import Backends
from stripescan.drivers.cameras.camera import Camera

CAMERA_BACKENDS = Backends(
    "camera backend",
    Camera,
    {
        "playback": "stripescan.drivers.cameras.playback_camera:PlaybackCamera",
        "v4l2": "stripescan.drivers.cameras.v4l2_camera:V4L2Camera",
        # The simulated rig's live camera (scene and robot emulator); it lives with the
        # simulator, which the drivers never import: only its name is here.
        "simulated": "stripescan.simulator.simulated_camera:SimulatedCamera",
    },
    given=("camera_id",),
)
"""Backend name -> camera class; ``camera_id`` is the rig file's camera id, the other
constructor arguments are the backend's options."""
