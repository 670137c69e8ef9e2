"""The report of a calibration run, written to ``RIG_DIR/reports/<time>/`` whether its gates
pass or not: every figure found and its gate, the calibration found, what was written (and what
was kept in history), and two pictures: each view's reprojection RMS, and per camera where its
corners covered the image.

``report.yaml`` holds it as data, ``report.md`` for a person; ``residuals.png`` and
``coverage-<camera>.png`` are the pictures (matplotlib, 1024 × 768).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.patches import Rectangle
from scipy.spatial.transform import Rotation

from stripescan import __version__
from stripescan.calibration.camera_model import CameraModel
from stripescan.calibration.intrinsics import COVERAGE_CELLS
from stripescan.calibration.rig_calibration import RigCalibration
from stripescan.report.renderers import new_figure, save_figure
from stripescan.utils.atomic_files import write_text_atomic
from stripescan.utils.yaml_text import plain, write_yaml
from stripescan.workflows.calibration_gates import Gate

REPORT_FORMAT_VERSION = 1
REPORT_YAML = "report.yaml"
REPORT_MD = "report.md"
RESIDUALS_PNG = "residuals.png"
_PLOT_BOX = (0.08, 0.12, 0.86, 0.76)
_BAR_BOX = (0.08, 0.24, 0.86, 0.64)  # room below for the views' names


@dataclass(frozen=True, eq=False)
class CalibrationOutcome:
    """What a calibration run found, for its report.

    ``steps``: the steps run; ``gates``: each figure and its limit (``Gate``); ``found``: the
    calibration found, one line each; ``notes`` and ``not_found`` (camera -> views without the
    board); ``per_view_px``: per step and camera, each view's reprojection RMS (px);
    ``corners``: per camera, its image size (width, height px) and every corner found (N, 2) px.
    """

    steps: tuple[str, ...]
    gates: tuple[Gate, ...]
    found: tuple[str, ...]
    notes: tuple[str, ...]
    not_found: Mapping[str, Sequence[str]]
    per_view_px: Mapping[str, Mapping[str, float]]
    corners: Mapping[str, tuple[int, int, np.ndarray]]

    @property
    def passed(self) -> bool:
        return all(gate.passed for gate in self.gates)


def camera_lines(camera: CameraModel) -> list[str]:
    """A camera's intrinsics, in words: focal lengths and principal point (px), distortion."""
    (fx, _, cx), (_, fy, cy), _ = camera.K
    dist = ", ".join(f"{d:.5g}" for d in camera.dist)
    return [
        f"{camera.name}: {camera.width} x {camera.height} px, fx {fx:.2f} fy {fy:.2f} px, "
        f"principal point ({cx:.2f}, {cy:.2f}) px, {camera.distortion_model} [{dist}]"
    ]


def rig_lines(rig: RigCalibration) -> list[str]:
    """The calibration of a rig, in words: each camera, the cameras' poses in the sensor
    frame, the laser planes and the hand–eye transform."""
    lines = [line for camera in rig.cameras for line in camera_lines(camera)]
    for camera, T in zip(rig.cameras[1:], rig.T_sensor_cam[1:], strict=True):
        relative = np.linalg.inv(rig.T_sensor_cam[0]) @ T
        lines.append(f"{camera.name} from {rig.cameras[0].name}: {_pose_words(relative)}")
    for laser in rig.lasers:
        normal = ", ".join(f"{n:.5f}" for n in laser.normal)
        lines.append(f"laser {laser.id}: normal ({normal}), offset {laser.offset_mm:.3f} mm")
    lines.append(f"T_flange_sensor: {_pose_words(rig.T_flange_sensor)}")
    return lines


def _pose_words(T: np.ndarray) -> str:
    position = ", ".join(f"{v:.3f}" for v in T[:3, 3])
    angles = ", ".join(f"{v:.4f}" for v in Rotation.from_matrix(T[:3, :3]).as_euler("xyz", True))
    return (
        f"position ({position}) mm, {np.linalg.norm(T[:3, 3]):.3f} mm away, rotation xyz "
        f"({angles}) deg"
    )


def write_report(
    folder: Path,
    outcome: CalibrationOutcome,
    *,
    in_force: str | None,
    written: Sequence[str],
    history: str | None,
    accepted: bool,
) -> None:
    """The report of ``outcome`` into the new ``folder``: report.yaml, report.md and the
    pictures. ``written`` are the calibration files written (none when the gates failed and
    the run was not accepted), ``history`` where the files they replaced were kept."""
    pictures = []
    if any(outcome.per_view_px.values()):
        residual_figure(folder / RESIDUALS_PNG, outcome.per_view_px)
        pictures.append(RESIDUALS_PNG)
    for camera, (width, height, corners) in outcome.corners.items():
        name = f"coverage-{camera}.png"
        coverage_figure(folder / name, camera, width, height, corners)
        pictures.append(name)
    report = {
        "format_version": REPORT_FORMAT_VERSION,
        "software": f"stripescan {__version__}",
        "steps": list(outcome.steps),
        "in_force": in_force,
        "passed": outcome.passed,
        "accepted": accepted,
        "written": list(written),
        "history": history,
        "gates": [
            {
                "quantity": g.quantity,
                "value": g.value,
                "limit": g.limit,
                "unit": g.unit,
                "at_most": g.at_most,
                "passed": g.passed,
            }
            for g in outcome.gates
        ],
        "found": list(outcome.found),
        "notes": list(outcome.notes),
        "not_found": {camera: list(names) for camera, names in outcome.not_found.items()},
        "per_view_px": {what: dict(views) for what, views in outcome.per_view_px.items()},
        "pictures": pictures,
    }
    write_yaml(folder / REPORT_YAML, plain(report))
    write_text_atomic(folder / REPORT_MD, report_markdown(report))


def report_markdown(report: Mapping[str, Any]) -> str:
    """report.md: the verdict, the gates, the calibration found, the notes and the pictures."""
    if report["passed"]:
        verdict = "Every gate passed."
    elif report["accepted"]:
        verdict = "**A gate failed, and the calibration was accepted anyway (`--accept`).**"
    else:
        verdict = "**A gate failed: nothing was written, the calibration in force stays.**"
    lines = [
        f"# Calibration: {', '.join(report['steps'])}",
        "",
        f"{verdict} From {report['in_force'] or 'no calibration in force'}; {report['software']}.",
        "",
        "| figure | value | limit | |",
        "| --- | ---: | ---: | --- |",
    ]
    for gate in report["gates"]:
        sign = "≤" if gate["at_most"] else "≥"
        lines.append(
            f"| {gate['quantity']} | {gate['value']:.4g} {gate['unit']} | {sign} "
            f"{gate['limit']:.4g} | {'pass' if gate['passed'] else '**FAIL**'} |"
        )
    lines += ["", "## Found", "", *(f"- {line}" for line in report["found"]), ""]
    if report["written"]:
        lines.append(f"Written: {', '.join(report['written'])}.")
        if report["history"]:
            lines.append(f"The files they replaced are kept in {report['history']}.")
        lines.append("")
    if report["notes"]:
        lines += ["## Notes", "", *(f"- {note}" for note in report["notes"]), ""]
    for camera, names in report["not_found"].items():
        if names:
            lines += [f"Board not found in {camera}: {', '.join(names)}.", ""]
    lines += [f"![{name}]({name})" for name in report["pictures"]]
    return "\n".join(lines) + "\n"


def residual_figure(path: Path, per_view_px: Mapping[str, Mapping[str, float]]) -> None:
    """Each view's reprojection RMS (px) as bars, grouped by what it was calibrated for."""
    groups = [(what, views) for what, views in per_view_px.items() if views]
    count = sum(len(views) for _, views in groups)
    fig = new_figure(f"Reprojection RMS per view: {count} views")
    ax = fig.add_axes(_BAR_BOX)
    start = 0
    ticks, labels = [], []
    for k, (what, views) in enumerate(groups):
        x = np.arange(start, start + len(views))
        ax.bar(x, list(views.values()), color=f"C{k}", label=what)
        ticks += list(x)
        labels += list(views)
        start += len(views) + 1
    ax.set_xticks(ticks, labels, rotation=90, fontsize=6 if count > 40 else 8)
    ax.set_ylabel("RMS (px)")
    ax.legend(frameon=False)
    save_figure(fig, path)


def coverage_figure(path: Path, camera: str, width: int, height: int, corners: np.ndarray) -> None:
    """Where one camera's corners (N, 2) px fell in its ``width`` × ``height`` image, over the
    grid of cells the coverage figure counts (a cell holding a corner shaded)."""
    points = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    cell_w, cell_h = width / COVERAGE_CELLS, height / COVERAGE_CELLS
    column = np.clip(((points[:, 0] + 0.5) / cell_w).astype(int), 0, COVERAGE_CELLS - 1)
    row = np.clip(((points[:, 1] + 0.5) / cell_h).astype(int), 0, COVERAGE_CELLS - 1)
    cells = set(zip(column.tolist(), row.tolist(), strict=True))
    share = len(cells) / COVERAGE_CELLS**2
    fig = new_figure(f"{camera}: {len(points)} corners, {100 * share:.0f} % of the image's cells")
    ax = fig.add_axes(_PLOT_BOX)
    for c, r in cells:
        ax.add_patch(
            Rectangle((c * cell_w - 0.5, r * cell_h - 0.5), cell_w, cell_h, color="#dde8f4")
        )
    ax.scatter(points[:, 0], points[:, 1], s=2, c="#1f77b4")
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    save_figure(fig, path)
