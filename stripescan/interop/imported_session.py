"""Another recording's frames written as an ordinary session, with the calibration they need:
what every importer ends with.

An importer says which image file is which frame (its sweep, laser or -1 for a laser-off frame,
pose and time), how to decode one, and the rig calibration; this writes them, in sweep order
and the ambient frame first, into a new session under a temporary name that becomes the
output folder only when the session is whole (``workflows.output_folder``). One camera; a
colour image makes it a BGR3 camera, a grey one GREY.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stripescan.calibration.rig_calibration import RigCalibration, rig_calibration_writer
from stripescan.drivers.session import CameraSpec, SessionWriter
from stripescan.drivers.session.session_format import AMBIENT_LASER
from stripescan.workflows.output_folder import staged_new_folder

NOMINAL_EXPOSURE_US = 10_000.0  # what a session records when the source gives no exposure


@dataclass(frozen=True)
class SourceFrame:
    """One image file to import: its ``sweep``, ``laser`` (-1 for all lasers off), the
    flange pose T_world_flange as x y z (mm) qx qy qz qw, and its time (ns)."""

    path: Path
    sweep: int
    laser: int
    pose: tuple[float, ...]
    t_ns: int


@dataclass(frozen=True)
class ImportSummary:
    """What was written: the session folder, its frames and sweeps, and the camera's spec."""

    path: Path
    frames: int
    sweeps: int
    camera: CameraSpec


def write_imported_session(
    out: str | os.PathLike[str],
    rig: RigCalibration,
    frames: Sequence[SourceFrame],
    *,
    decode: Callable[[Path], np.ndarray],
    source: Mapping[str, object],
    metadata: Mapping[str, object] | None = None,
    exposure_us: float = NOMINAL_EXPOSURE_US,
    progress: Callable[[int, int], None] | None = None,
) -> ImportSummary:
    """Write ``frames`` (each decoded by ``decode`` into uint8 H×W or H×W×3 B, G, R) and
    ``rig`` (one camera, whose model must be the images' size) into the new session ``out``.

    ``source`` is session.yaml's ``source`` (importer, from, lossy). ``out`` must not exist or
    be an empty folder; nothing is left there unless the whole session is written.
    """
    if len(rig.cameras) != 1:
        raise ValueError(f"an imported session has one camera, not {len(rig.cameras)}")
    if not frames:
        raise ValueError(f"no frames to import into {out}")
    camera = rig.cameras[0]
    ordered = sorted(frames, key=lambda f: (f.sweep, f.laser != AMBIENT_LASER, f.laser))
    first = decode(ordered[0].path)
    spec = CameraSpec(
        camera.name, first.shape[1], first.shape[0], "BGR3" if first.ndim == 3 else "GREY",
        exposure_us,
    )  # fmt: skip
    if (camera.width, camera.height) != (spec.width, spec.height):
        raise ValueError(
            f"{ordered[0].path}: expected an image of the camera's {camera.width}x"
            f"{camera.height} px, found {spec.width}x{spec.height}"
        )
    lasers = sorted({laser.id for laser in rig.lasers})
    with (
        staged_new_folder(out) as folder,
        SessionWriter(
            folder, rig_name=rig.name, cameras=[spec], lasers=lasers, source=source,
            metadata=metadata, calibration=rig_calibration_writer(rig),
        ) as writer,
    ):  # fmt: skip
        for done, frame in enumerate(ordered, start=1):
            image = first if done == 1 else decode(frame.path)
            if image.shape != first.shape:
                raise ValueError(
                    f"{frame.path}: expected an image like {ordered[0].path.name} "
                    f"({first.shape}), found {image.shape}"
                )
            writer.write_frame(
                image,
                sweep=frame.sweep,
                camera=spec.id,
                laser=frame.laser,
                t_ns=frame.t_ns,
                exposure_us=exposure_us,
                pose=frame.pose,
            )
            if progress is not None:
                progress(done, len(ordered))
    return ImportSummary(Path(out), len(ordered), len({frame.sweep for frame in ordered}), spec)
