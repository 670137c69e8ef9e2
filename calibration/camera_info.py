"""ROS camera_info YAML files (the format of camera_calibration_parsers), one per camera.

A camera_info file holds only pixel quantities, so no unit conversion happens here. The model is
the raw, unrectified camera: on write the rectification is the identity and the projection is
[K | 0]; on read both are checked for shape and otherwise ignored.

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

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .camera import DISTORTION_MODELS, CameraModel
from .errors import CalibrationFileError, FieldChecker, child, load_yaml

_REQUIRED_KEYS = (
    "image_width",
    "image_height",
    "camera_name",
    "camera_matrix",
    "distortion_model",
    "distortion_coefficients",
    "rectification_matrix",
    "projection_matrix",
)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` so that a reader sees the old file or the new one,
    never a part: write a temporary file in the same folder, then rename it over ``path``."""
    path = Path(path)
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp makes the file private (0600); calibration files are meant to be shared.
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as file:
            file.write(text)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


def _matrix_node(matrix: np.ndarray) -> dict[str, Any]:
    """A ROS matrix node; Python floats so that PyYAML writes each one exactly (repr)."""
    rows, cols = matrix.shape
    return {"rows": rows, "cols": cols, "dt": "d", "data": [float(v) for v in matrix.ravel()]}


def write_camera_info(camera: CameraModel, path: str | os.PathLike[str]) -> None:
    """Write ``camera`` to ``path`` as a ROS camera_info YAML file, atomically."""
    document = {
        "image_width": camera.width,
        "image_height": camera.height,
        "camera_name": camera.name,
        "camera_matrix": _matrix_node(camera.K),
        "distortion_model": camera.distortion_model,
        "distortion_coefficients": _matrix_node(camera.dist.reshape(1, -1)),
        "rectification_matrix": _matrix_node(np.eye(3)),
        "projection_matrix": _matrix_node(np.hstack([camera.K, np.zeros((3, 1))])),
    }
    # default_flow_style=None writes lists of numbers in flow style and the rest in block
    # style (see the module docstring); an unbounded width keeps each list on one line.
    text = yaml.safe_dump(document, sort_keys=False, default_flow_style=None, width=float("inf"))
    write_text_atomic(path, text)


def _read_matrix(
    check: FieldChecker, field: str, value: Any, rows: int, cols: int, why: str = ""
) -> np.ndarray:
    """The (rows, cols) matrix of a ROS matrix node at ``field``; ``why`` explains the size."""
    node = check.mapping(field, value, required=("rows", "cols", "data"), optional=("dt",))
    for key, size in (("rows", rows), ("cols", cols)):
        if check.integer(child(field, key), node[key]) != size:
            check.fail(child(field, key), f"{size}{why}", got=repr(node[key]))
    if "dt" in node and node["dt"] != "d":
        check.fail(child(field, "dt"), "'d' (float64, as OpenCV writes it)", got=repr(node["dt"]))
    return check.numbers(child(field, "data"), node["data"], (rows * cols,)).reshape(rows, cols)


def read_camera_info(path: str | os.PathLike[str]) -> CameraModel:
    """Read a ROS camera_info YAML file into a CameraModel.

    Every field that ROS writes is required and checked; a problem raises CalibrationFileError
    naming the file and the field. Keys that ROS does not write are ignored, as ROS readers do.
    """
    check = FieldChecker(path)
    document = check.mapping("", load_yaml(path), required=_REQUIRED_KEYS, allow_unknown=True)
    width = check.integer("image_width", document["image_width"], minimum=1)
    height = check.integer("image_height", document["image_height"], minimum=1)
    name = check.string("camera_name", document["camera_name"])
    model = document["distortion_model"]
    if model not in DISTORTION_MODELS:
        check.fail("distortion_model", f"one of {', '.join(DISTORTION_MODELS)}", got=repr(model))
    K = _read_matrix(check, "camera_matrix", document["camera_matrix"], 3, 3)
    count = DISTORTION_MODELS[model]
    dist = _read_matrix(
        check,
        "distortion_coefficients",
        document["distortion_coefficients"],
        1,
        count,
        why=f" for {model}",
    )
    _read_matrix(check, "rectification_matrix", document["rectification_matrix"], 3, 3)
    _read_matrix(check, "projection_matrix", document["projection_matrix"], 3, 4)
    try:
        return CameraModel(name, width, height, K, dist.ravel(), model)
    except ValueError as exc:
        # Every other field is checked above, so what is left is the content of K.
        raise CalibrationFileError(
            path,
            "camera_matrix.data",
            "a pinhole matrix [fx, 0, cx, 0, fy, cy, 0, 0, 1] with fx, fy > 0",
            got=f"{K.ravel().tolist()} ({exc})",
        ) from exc
