"""Another recording's frames written as an ordinary session, with the calibration they need:
what every importer ends with.

An importer says which source is which frame (its camera, sweep, laser or -1 for a laser-off
frame, pose and time), how to decode one, and the rig calibration; this writes them, in sweep
order, each camera's ambient frame first, into a new session under a temporary name that
becomes the output folder only when the session is whole (``workflows.output_folder``). A
camera whose images are colour is a BGR3 camera, one whose images are grey a GREY camera.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stripescan.calibration.rig_calibration import RigCalibration, rig_calibration_writer
from stripescan.drivers.session import CameraSpec, SessionWriter
from stripescan.drivers.session.session_format import AMBIENT_LASER
from stripescan.workflows.output_folder import staged_new_folder

NOMINAL_EXPOSURE_US = 10_000.0  # what a session records when the source gives no exposure


@dataclass(frozen=True)
class SourceFrame:
    """One image to import: ``path``, what the importer's decode reads (a file, or a message
    of a recording), its ``sweep``, ``laser`` (-1 for all lasers off), the flange pose
    T_world_flange as x y z (mm) qx qy qz qw, its time (ns) and its ``camera`` (None: the
    rig's one camera)."""

    path: Any
    sweep: int
    laser: int
    pose: tuple[float, ...]
    t_ns: int
    camera: str | None = None


@dataclass(frozen=True)
class ImportSummary:
    """What was written: the session folder, its frames and sweeps, and the cameras' specs."""

    path: Path
    frames: int
    sweeps: int
    cameras: tuple[CameraSpec, ...]


def write_imported_session(
    out: str | os.PathLike[str],
    rig: RigCalibration,
    frames: Sequence[SourceFrame],
    *,
    decode: Callable[[Any], np.ndarray],
    source: Mapping[str, object],
    metadata: Mapping[str, object] | None = None,
    exposure_us: float = NOMINAL_EXPOSURE_US,
    progress: Callable[[int, int], None] | None = None,
) -> ImportSummary:
    """Write ``frames`` (each decoded by ``decode`` from its ``path`` into uint8 H×W or
    H×W×3 B, G, R) and ``rig`` (whose camera models must be the images' size) into the new
    session ``out``.

    ``source`` is session.yaml's ``source`` (importer, from, lossy). ``out`` must not exist or
    be an empty folder; nothing is left there unless the whole session is written.
    """
    if not frames:
        raise ValueError(f"no frames to import into {out}")
    names = [camera.name for camera in rig.cameras]
    if any(frame.camera is None for frame in frames) and len(names) != 1:
        raise ValueError(f"frames without a camera need a rig of one camera, not {names}")
    camera_of = {None: names[0]} if len(names) == 1 else {}
    camera_of |= {name: name for name in names}
    unknown = sorted({f.camera for f in frames if f.camera not in camera_of}, key=str)
    if unknown:
        raise ValueError(f"frames of cameras {unknown}, which the calibration lacks ({names})")
    ordered = sorted(
        frames,
        key=lambda f: (
            f.sweep,
            names.index(camera_of[f.camera]),
            f.laser != AMBIENT_LASER,
            f.laser,
        ),
    )
    firsts = {}
    for frame in ordered:
        firsts.setdefault(camera_of[frame.camera], frame)
    images = {name: decode(frame.path) for name, frame in firsts.items()}
    specs = [_spec(rig, name, firsts[name], images[name], exposure_us) for name in firsts]
    lasers = sorted({laser.id for laser in rig.lasers})
    with (
        staged_new_folder(out) as folder,
        SessionWriter(
            folder, rig_name=rig.name, cameras=specs, lasers=lasers, source=source,
            metadata=metadata, calibration=rig_calibration_writer(rig),
        ) as writer,
    ):  # fmt: skip
        for done, frame in enumerate(ordered, start=1):
            camera = camera_of[frame.camera]
            first = firsts[camera]
            image = images[camera] if frame is first else decode(frame.path)
            if image.shape != images[camera].shape:
                raise ValueError(
                    f"{frame.path}: expected an image like {first.path} "
                    f"({images[camera].shape}), found {image.shape}"
                )
            writer.write_frame(
                image,
                sweep=frame.sweep,
                camera=camera,
                laser=frame.laser,
                t_ns=frame.t_ns,
                exposure_us=exposure_us,
                pose=frame.pose,
            )
            if progress is not None:
                progress(done, len(ordered))
    sweeps = len({frame.sweep for frame in ordered})
    return ImportSummary(Path(out), len(ordered), sweeps, tuple(specs))


def _spec(
    rig: RigCalibration, name: str, first: SourceFrame, image: np.ndarray, exposure_us: float
) -> CameraSpec:
    """The session's camera ``name``, from its first image, checked against its model."""
    model = rig.cameras[[camera.name for camera in rig.cameras].index(name)]
    spec = CameraSpec(
        name, image.shape[1], image.shape[0], "BGR3" if image.ndim == 3 else "GREY", exposure_us
    )
    if (model.width, model.height) != (spec.width, spec.height):
        raise ValueError(
            f"{first.path}: expected an image of the camera's {model.width}x"
            f"{model.height} px, found {spec.width}x{spec.height}"
        )
    return spec
