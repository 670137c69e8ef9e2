"""A recorded session written again by the session writer, frame by frame, e.g. with its
images stored another way."""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from functools import partial
from pathlib import Path

import numpy as np

from stripescan.drivers.session import SessionReader, SessionWriter


def rewrite_session(
    source: SessionReader,
    out: Path,
    *,
    images: str,
    pixels: Sequence[np.ndarray] | None = None,
) -> SessionReader:
    """``source``'s frames and calibration written into a new session at ``out`` storing
    ``images``; ``pixels`` are its frames' images when already read (in frame order)."""
    if pixels is None:
        pixels = [source.read_image(frame) for frame in source.frames]
    with SessionWriter(
        out,
        rig_name=source.rig_name,
        cameras=source.cameras,
        lasers=source.lasers,
        images=images,
        calibration=partial(shutil.copytree, source.calibration_dir, dirs_exist_ok=True),
    ) as writer:
        for frame, image in zip(source.frames, pixels, strict=True):
            writer.write_frame(
                image,
                sweep=frame.sweep,
                camera=frame.camera,
                laser=frame.laser,
                t_ns=frame.t_ns,
                exposure_us=frame.exposure_us,
                pose=frame.pose,
            )
    return SessionReader(out)
