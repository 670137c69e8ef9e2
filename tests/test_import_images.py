"""``stripescan import images``: a folder of per-laser frames with poses, a camera_info file and
the laser planes as a session. A simulated session's camera 0, taken apart into such a folder
and imported again, must triangulate to the same points."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from stripescan.calibration.planes import Plane
from stripescan.calibration.rig_calibration import load_rig_calibration
from stripescan.cli import main
from stripescan.config.replay_config import TriangulationSettings
from stripescan.drivers.session import SessionReader
from stripescan.utils.transforms import matrix_to_pose
from stripescan.workflows.session_triangulation import triangulate_session

ONE_CAMERA = TriangulationSettings(cross_check=False, bounds_mm=None)


def take_apart(session: Path, folder: Path, suffix: str = ".png") -> dict[str, Path]:
    """cam0 of ``session`` as a folder of frames (sweep<N> in laser<L>/ and ambient/), its
    poses (T_world_cam0), camera_info and laser planes in cam0's frame; the files' paths."""
    reader = SessionReader(session)
    rig = load_rig_calibration(reader.calibration_dir / "rig.yaml")
    frames = folder / "frames"
    rows = ["frame,x,y,z,qx,qy,qz,qw"]
    for sweep, group in reader.sweeps().items():
        for frame in group:
            if frame.camera != "cam0":
                continue
            where = frames / ("ambient" if frame.laser < 0 else f"laser{frame.laser}")
            where.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(where / f"sweep{sweep}{suffix}"), reader.read_image(frame))
        T_world_cam = group[0].T_world_flange @ rig.T_flange_cam(0)
        position, quaternion = matrix_to_pose(T_world_cam)
        rows.append(
            ",".join([f"sweep{sweep}", *(repr(float(v)) for v in (*position, *quaternion))])
        )
    (folder / "poses.csv").write_text("\n".join(rows) + "\n")
    planes = [Plane.of(laser, rig.T_sensor_cam[0]) for laser in rig.lasers]
    document = {
        "lasers": [
            {"id": laser.id, "normal": plane.normal.tolist(), "offset_mm": plane.offset_mm}
            for laser, plane in zip(rig.lasers, planes, strict=True)
        ]
    }
    (folder / "planes.yaml").write_text(yaml.safe_dump(document))
    shutil.copy(reader.calibration_dir / "cam0.yaml", folder / "cam0.yaml")
    return {"frames": frames, "poses": folder / "poses.csv", "camera": folder / "cam0.yaml",
            "planes": folder / "planes.yaml"}  # fmt: skip


def import_args(files: dict[str, Path], out: Path) -> list[str]:
    return ["import", "images", str(files["frames"]), "--poses", str(files["poses"]),
            "--camera-info", str(files["camera"]), "--planes", str(files["planes"]),
            "--out", str(out), "--quiet"]  # fmt: skip


def test_an_imported_folder_triangulates_as_its_session(short_session, tmp_path):
    files = take_apart(short_session, tmp_path)
    out = tmp_path / "imported"
    assert main(import_args(files, out)) == 0
    reader = SessionReader(out)
    assert reader.complete and reader.source["importer"] == "images"
    assert reader.source["lossy"] is False and reader.cameras[0].pixel_format == "GREY"
    original = triangulate_session(short_session, ONE_CAMERA).points
    again = triangulate_session(out, ONE_CAMERA).points
    from_cam0 = original.points_mm[original.camera == 0]
    assert len(again) == len(from_cam0) > 1000
    np.testing.assert_allclose(again.points_mm, from_cam0, atol=1e-6)


def test_jpeg_frames_mark_the_source_lossy(short_session, tmp_path):
    files = take_apart(short_session, tmp_path, ".jpg")
    assert main(import_args(files, tmp_path / "imported")) == 0
    assert SessionReader(tmp_path / "imported").source["lossy"] is True


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda f: f["poses"].write_text("name,x\n"), "poses.csv line 1: expected the header"),
        (
            lambda f: f["poses"].write_text("frame,x,y,z,qx,qy,qz,qw\nsweep0,0,0,0,0,0,0,2\n"),
            "poses.csv line 2: pose: expected a unit quaternion",
        ),
        (
            lambda f: f["poses"].write_text("frame,x,y,z,qx,qy,qz,qw\nsweep0,0,0,0,0,0,0,1\n"),
            "POSES.csv has no row for frame 'sweep1'",
        ),
        (
            lambda f: f["planes"].write_text("lasers: [{id: 0, normal: [1, 1, 0], offset_mm: 0}]"),
            "lasers[0].normal",
        ),  # fmt: skip
        (
            lambda f: (
                shutil.rmtree(f["frames"] / "laser2")
                or f["planes"].write_text("lasers: [{id: 0, normal: [1, 0, 0], offset_mm: 0}]")
            ),
            "the planes have no laser 1",
        ),
        (lambda f: (f["frames"] / "laser1" / "sweep2.png").write_bytes(b"?"), "sweep2.png"),
    ],
)
def test_bad_input_names_the_file_and_writes_nothing(
    short_session, tmp_path, capsys, edit, expected
):
    files = take_apart(short_session, tmp_path)
    edit(files)
    out = tmp_path / "imported"
    assert main(import_args(files, out)) == 2
    message = capsys.readouterr().err
    assert expected in message, message
    assert not out.exists()
