"""What a calibration run leaves in RIG_DIR: its report, always, in ``reports/<time>/``; the new
calibration files only when every gate passes (or the run is accepted); and the files those
replace, moved first into ``history/<time>/``, so that nothing in force is ever lost.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stripescan.calibration.intrinsics import IntrinsicsResult
from stripescan.calibration.targets import ViewSet
from stripescan.report.calibration_report import (
    CalibrationOutcome,
    camera_lines,
    rig_lines,
    write_report,
)
from stripescan.utils.validation import FieldError
from stripescan.utils.yaml_fields import FieldReader
from stripescan.workflows.calibration_gates import Gate
from stripescan.workflows.calibration_routine import CalibrationData, CalibrationRun
from stripescan.workflows.output_folder import new_dated_folder

REPORTS_DIR = "reports"
HISTORY_DIR = "history"
RIG_YAML = "rig.yaml"


@dataclass(frozen=True)
class Filed:
    """Where a run's report went, the files written (none when its gates failed and it was
    not accepted), and the history folder holding what they replaced (None: nothing was)."""

    report: Path
    written: tuple[Path, ...]
    history: Path | None


def run_outcome(
    run: CalibrationRun, data: CalibrationData, steps: Sequence[str]
) -> CalibrationOutcome:
    """The report's view of a routine run: its gates, the rig found, and every camera's
    corners over the views kept."""
    corners = {}
    for camera in run.rig.cameras:
        detections = data.views[camera.name].detections
        points = [d.image_points for d in detections] or [np.zeros((0, 2))]
        corners[camera.name] = (camera.width, camera.height, np.concatenate(points))
    return CalibrationOutcome(
        steps=tuple(steps),
        gates=run.gates,
        found=tuple(rig_lines(run.rig)),
        notes=run.notes,
        not_found=run.not_found,
        per_view_px=data.per_view_px,
        corners=corners,
    )


def folder_outcome(
    result: IntrinsicsResult, gates: Sequence[Gate], views: ViewSet
) -> CalibrationOutcome:
    """The report's view of one camera's intrinsics from a folder of images."""
    camera = result.camera
    kept = [d.image_points for d in views.detections if d.name not in result.dropped]
    notes = [f"outlier views dropped: {', '.join(result.dropped)}"] if result.dropped else []
    return CalibrationOutcome(
        steps=("intrinsics",),
        gates=tuple(gates),
        found=tuple(camera_lines(camera)),
        notes=tuple(notes),
        not_found={camera.name: result.not_found},
        per_view_px={f"{camera.name} intrinsics": result.per_view_px},
        corners={camera.name: (camera.width, camera.height, np.concatenate(kept))},
    )


def rig_files(rig_dir: Path, camera_names: Sequence[str]) -> list[str]:
    """The files a rig written into ``rig_dir`` replaces: rig.yaml, the new cameras' files, and
    those the rig.yaml there now names (all relative to ``rig_dir``)."""
    names = [RIG_YAML, *(f"{name}.yaml" for name in camera_names)]
    if (rig_dir / RIG_YAML).is_file():
        try:
            top = FieldReader.load(rig_dir / RIG_YAML)
            names += [item.text("camera_info") for item in top.items("cameras")]
        except FieldError:
            pass  # a broken rig.yaml is kept whole in history all the same
    return list(dict.fromkeys(names))


def file_run(
    rig_dir: str | os.PathLike[str],
    outcome: CalibrationOutcome,
    write: Callable[[Path], Sequence[Path]],
    replaces: Sequence[str],
    *,
    in_force: str | None = None,
    accept: bool = False,
) -> Filed:
    """Leave a run in ``rig_dir``: when its gates pass, or ``accept``, move the files of
    ``replaces`` that are there into a new ``history/<time>/`` and ``write`` the new ones
    (it returns their paths); then the report into a new ``reports/<time>/``, whatever the
    gates said."""
    rig_dir = Path(rig_dir)
    written: tuple[Path, ...] = ()
    history = None
    if outcome.passed or accept:
        history = keep_in_history(rig_dir, replaces)
        rig_dir.mkdir(parents=True, exist_ok=True)
        written = tuple(write(rig_dir))
    report = new_dated_folder(rig_dir / REPORTS_DIR)
    write_report(
        report,
        outcome,
        in_force=in_force,
        written=[str(path) for path in written],
        history=None if history is None else str(history),
        accepted=accept and not outcome.passed,
    )
    return Filed(report, written, history)


def keep_in_history(rig_dir: Path, names: Sequence[str]) -> Path | None:
    """Move the files of ``names`` (relative to ``rig_dir``, inside it) that exist into a new
    ``rig_dir/history/<time>/``, keeping their relative paths; that folder, or None when there
    was none to move."""
    present = []
    for name in names:
        path = rig_dir / name
        if Path(name).is_absolute() or ".." in Path(name).parts:
            continue  # a rig.yaml naming a file outside RIG_DIR: not ours to move
        if path.is_file():
            present.append(Path(name))
    if not present:
        return None
    history = new_dated_folder(rig_dir / HISTORY_DIR)
    for name in present:
        (history / name).parent.mkdir(parents=True, exist_ok=True)
        os.replace(rig_dir / name, history / name)
    return history
