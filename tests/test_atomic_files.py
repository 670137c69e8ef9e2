"""Files written whole or not at all: the final name holds the old file or the new one."""

import os

import numpy as np
import open3d as o3d
import pytest

from stripescan.utils import atomic_files
from stripescan.utils.atomic_files import atomic_file, atomic_path, write_text_atomic


def test_atomic_write_leaves_only_the_final_file(tmp_path):
    path = tmp_path / "cam0.yaml"
    write_text_atomic(path, "old\n")
    write_text_atomic(path, "new\n")
    assert path.read_text() == "new\n"
    assert os.listdir(tmp_path) == ["cam0.yaml"]
    assert path.stat().st_mode & 0o777 == 0o644


def test_failed_write_keeps_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "cam0.yaml"
    path.write_text("old\n")

    def fail(*_):
        raise OSError("disk full")

    monkeypatch.setattr(atomic_files.os, "replace", fail)
    with pytest.raises(OSError, match="disk full"):
        write_text_atomic(path, "new\n")
    assert path.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["cam0.yaml"]


def test_an_error_while_writing_keeps_the_old_file(tmp_path):
    path = tmp_path / "picture.png"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="encoder"), atomic_file(path) as handle:
        handle.write(b"half a pic")
        raise RuntimeError("the encoder failed")
    assert path.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["picture.png"]


def test_a_planted_temporary_name_is_never_followed(tmp_path, monkeypatch):
    outside = tmp_path / "outside.txt"
    outside.write_text("keep me")
    folder = tmp_path / "session"
    folder.mkdir()
    # The first name drawn is taken by a link out of the folder; the writer must draw again.
    names = iter(["planted", "fresh"])
    monkeypatch.setattr(atomic_files.secrets, "token_hex", lambda _: next(names))
    (folder / ".frame.png.planted.tmp").symlink_to(outside)
    write_text_atomic(folder / "frame.png", "image")
    assert outside.read_text() == "keep me"
    assert (folder / "frame.png").read_text() == "image"
    assert sorted(os.listdir(folder)) == [".frame.png.planted.tmp", "frame.png"]


def test_a_writer_that_takes_a_file_name_gets_one_with_its_suffix(tmp_path):
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.eye(3)))
    with atomic_path(tmp_path / "cloud.ply", suffix=".ply") as temporary:
        assert temporary.name.endswith(".tmp.ply") and temporary.name.startswith(".cloud.ply.")
        assert o3d.io.write_point_cloud(str(temporary), cloud)
        assert not (tmp_path / "cloud.ply").exists()
    assert os.listdir(tmp_path) == ["cloud.ply"]
    assert len(o3d.io.read_point_cloud(str(tmp_path / "cloud.ply")).points) == 3
