"""The images a calibration reads: folders of photographs and a session's ambient frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from stripescan.workflows.calibration_images import (
    images_from_folder,
    images_from_session,
    pairs_from_session,
)
from tests.conftest import SESSIONS

SESSION = SESSIONS / "calibration"


def test_images_from_folder_sorted_images_only(tmp_path) -> None:
    image = np.zeros((4, 6), np.uint8)
    for name in ("b.png", "a.jpg", "c.PNG"):
        cv2.imwrite(str(tmp_path / name), image)
    (tmp_path / "notes.txt").write_text("not an image")
    images = images_from_folder(tmp_path)
    assert [name for name, _ in images] == ["a.jpg", "b.png", "c.PNG"]
    assert all(im.shape == (4, 6) and im.dtype == np.uint8 for _, im in images)


def test_images_from_session_unknown_camera() -> None:
    with pytest.raises(ValueError, match="cam7"):
        images_from_session(SESSION, "cam7")


def test_pairs_from_session_pairs_the_same_sweep() -> None:
    pairs = pairs_from_session(SESSION)
    assert len(pairs) == 8
    assert pairs["cam0/000000.png"] == "cam1/000001.png"
