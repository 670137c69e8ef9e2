"""ROS camera_info YAML files (the format of camera_calibration_parsers), one per camera.

The file holds the raw camera (K, distortion) and its rectification (R, P; see
``calibration.rectification``): a camera written without one gets R the identity and P =
[K | 0]. Every figure is in pixels except P's fourth column, which is px m in the file, as
ROS has it (lengths in metres, REP 103), and px mm in memory.

The written form is read by ``yaml.safe_load`` and by OpenCV's ``cv2.FileStorage`` alike:

- no ``%YAML`` directive: OpenCV's own ``%YAML:1.0`` is a syntax error to PyYAML, and OpenCV
  (4 and later) reads a file without one;
- lists in flow style (``data: [...]``): OpenCV rejects the block lists that PyYAML writes by
  default, whose ``-`` items sit at the indent of their key ("Incorrect indentation"), and
  also a document whose top level is a flow mapping;
- each matrix also has ``dt: d``, so that ``fs.getNode("camera_matrix").mat()`` gives the
  matrix; without it OpenCV fails in ``mat()`` for lack of a type (ROS readers ignore the key).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from stripescan.utils.yaml_fields import FieldReader
from stripescan.utils.yaml_text import write_yaml

from .camera_model import DISTORTION_MODELS, CameraModel
from .rectification import Rectification

MM_PER_M = 1000.0

# Where each CameraModel argument is in the file, for its refusals.
_FIELDS = {
    "name": "camera_name",
    "width": "image_width",
    "height": "image_height",
    "K": "camera_matrix.data",
    "dist": "distortion_coefficients.data",
    "distortion_model": "distortion_model",
}
_RECTIFICATION_FIELDS = {"R": "rectification_matrix.data", "P": "projection_matrix.data"}


def _matrix_node(matrix: np.ndarray) -> dict[str, Any]:
    """A ROS matrix node; Python floats so that PyYAML writes each one exactly (repr)."""
    rows, cols = matrix.shape
    return {"rows": rows, "cols": cols, "dt": "d", "data": [float(v) for v in matrix.ravel()]}


def write_camera_info(
    camera: CameraModel,
    path: str | os.PathLike[str],
    rectification: Rectification | None = None,
) -> None:
    """Write ``camera`` and its ``rectification`` (none: the camera on its own) to ``path`` as
    a ROS camera_info YAML file, whole or not at all."""
    rectification = rectification or Rectification.none(camera)
    P = rectification.P.copy()
    P[:, 3] /= MM_PER_M
    document = {
        "image_width": camera.width,
        "image_height": camera.height,
        "camera_name": camera.name,
        "camera_matrix": _matrix_node(camera.K),
        "distortion_model": camera.distortion_model,
        "distortion_coefficients": _matrix_node(camera.dist.reshape(1, -1)),
        "rectification_matrix": _matrix_node(rectification.R),
        "projection_matrix": _matrix_node(P),
    }
    write_yaml(path, document)


def _read_matrix(top: FieldReader, key: str, rows: int, cols: int, why: str = "") -> np.ndarray:
    """The (rows, cols) matrix of the ROS matrix node at ``key``; ``why`` explains the size."""
    node = top.child(key, ("rows", "cols", "data", "dt"))
    for side, size in (("rows", rows), ("cols", cols)):
        if node.integer(side) != size:
            node.fail(side, f"{size}{why}", repr(node.data[side]))
    if node.has("dt") and node.data["dt"] != "d":
        node.fail("dt", "'d' (float64, as OpenCV writes it)", repr(node.data["dt"]))
    return node.numbers("data", (rows * cols,)).reshape(rows, cols)


def read_camera_info(path: str | os.PathLike[str]) -> CameraModel:
    """Read a ROS camera_info YAML file into a CameraModel.

    Every field that ROS writes is required and checked; a problem raises FieldError naming
    the file and the field. Keys that ROS does not write are ignored, as ROS readers do.
    """
    return _read(path)[0]


def read_rectification(path: str | os.PathLike[str]) -> Rectification:
    """The rectification (R, P) of a ROS camera_info YAML file, checked as
    :func:`read_camera_info` checks the camera."""
    return _read(path)[1]


def _read(path: str | os.PathLike[str]) -> tuple[CameraModel, Rectification]:
    top = FieldReader.load(path)
    width = top.integer("image_width")
    height = top.integer("image_height")
    name = top.text("camera_name")
    model = top.choice("distortion_model", tuple(DISTORTION_MODELS))
    K = _read_matrix(top, "camera_matrix", 3, 3)
    dist = _read_matrix(
        top, "distortion_coefficients", 1, DISTORTION_MODELS[model], why=f" for {model}"
    )
    R = _read_matrix(top, "rectification_matrix", 3, 3)
    P = _read_matrix(top, "projection_matrix", 3, 4)
    P[:, 3] *= MM_PER_M
    camera = top.build(None, CameraModel, _FIELDS, name=name, width=width, height=height, K=K,
                       dist=dist.ravel(), distortion_model=model)  # fmt: skip
    return camera, top.build(None, Rectification, _RECTIFICATION_FIELDS, R=R, P=P)
