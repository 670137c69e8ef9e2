"""Errors in calibration files, and the checks that raise them while a YAML file is read.

Every problem found in a file is reported as a :class:`CalibrationFileError` naming the file,
the field path inside it (``cameras[1].T_sensor_cam.quaternion_xyzw``) and what was expected,
so that a person can fix the file without reading our code.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import yaml

# PyYAML follows YAML 1.1, where a float in exponent form needs a decimal point and a signed
# exponent ("1.0e-05"), so "1e-05" loads as a string; YAML 1.2 writers (yaml-cpp in ROS, for
# one) write it like that. A number field accepts such a string, as a YAML 1.2 reader would;
# other strings, "12" among them, stay errors.
_YAML12_EXPONENT_FLOAT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)[eE][-+]?[0-9]+")


class CalibrationFileError(ValueError):
    """A calibration file is missing a field, or a field has the wrong shape or value.

    Attributes: ``path`` (the file, as given), ``field`` (path of the field inside the file;
    empty when the problem is the whole file), ``expected`` (what the field should hold) and
    ``got`` (a description used verbatim when a ``str``, else a value shown by ``repr``; ``None``
    leaves it out of the message).
    """

    def __init__(self, path: str | os.PathLike[str], field: str, expected: str, got: Any = None):
        self.path = path
        self.field = field
        self.expected = expected
        self.got = got
        where = f"{os.fspath(path)}: field '{field}'" if field else os.fspath(path)
        message = f"{where}: expected {expected}"
        if got is not None:
            message += f", got {got if isinstance(got, str) else repr(got)}"
        super().__init__(message)


def load_yaml(path: str | os.PathLike[str]) -> Any:
    """Parse a YAML file with ``yaml.safe_load``; a syntax error becomes a CalibrationFileError.

    A missing or unreadable file raises the usual OSError.
    """
    text = Path(path).read_text(encoding="utf-8")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CalibrationFileError(path, "", "a valid YAML document", got=str(exc)) from exc


def child(field: str, key: str | int) -> str:
    """The path of a key (``str``) or list index (``int``) inside ``field``."""
    if isinstance(key, int):
        return f"{field}[{key}]"
    return f"{field}.{key}" if field else key


class FieldChecker:
    """Checks the values of a YAML document read from ``path``.

    Each method returns the value in the type the suite uses, or raises a CalibrationFileError
    naming ``path`` and the field.
    """

    def __init__(self, path: str | os.PathLike[str]):
        self.path = path

    def fail(self, field: str, expected: str, got: Any = None) -> NoReturn:
        """Raise a CalibrationFileError for ``field`` of this file."""
        raise CalibrationFileError(self.path, field, expected, got)

    def mapping(
        self,
        field: str,
        value: Any,
        required: Iterable[str],
        optional: Iterable[str] = (),
        allow_unknown: bool = False,
    ) -> dict[str, Any]:
        """A mapping holding every ``required`` key and, unless ``allow_unknown``, no key
        outside required + optional."""
        required = tuple(required)
        allowed = required + tuple(optional)
        if not isinstance(value, Mapping):
            self.fail(field, f"a mapping with the keys {', '.join(allowed)}", got=repr(value))
        for key in value:
            if key not in allowed and not allow_unknown:
                self.fail(
                    child(field, str(key)),
                    f"a known key (one of: {', '.join(allowed)})",
                    got=f"unknown key {key!r}",
                )
        for key in required:
            if key not in value:
                self.fail(child(field, key), "a value", got="nothing (the key is missing)")
        return dict(value)

    def sequence(self, field: str, value: Any) -> list[Any]:
        """A YAML list."""
        if not isinstance(value, list):
            self.fail(field, "a list", got=repr(value))
        return value

    def string(self, field: str, value: Any) -> str:
        """A non-empty string."""
        if not isinstance(value, str) or not value:
            self.fail(field, "a non-empty string", got=repr(value))
        return value

    def integer(self, field: str, value: Any, minimum: int | None = None) -> int:
        """An integer (not a bool, not a float), at least ``minimum`` when given."""
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(field, "an integer", got=repr(value))
        if minimum is not None and value < minimum:
            self.fail(field, f"an integer >= {minimum}", got=repr(value))
        return value

    def number(self, field: str, value: Any) -> float:
        """A finite number: an integer, a float, or a YAML 1.2 exponent float such as 1e-05."""
        if isinstance(value, str) and _YAML12_EXPONENT_FLOAT.fullmatch(value):
            value = float(value)
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(field, "a number", got=repr(value))
        if not math.isfinite(value):
            self.fail(field, "a finite number", got=repr(value))
        return float(value)

    def numbers(self, field: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
        """Nested lists of finite numbers of the given shape, as a float64 array.

        ``shape`` is ``(n,)`` for a flat list of n numbers, ``(rows, cols)`` for a list of rows.
        """
        if not shape:
            return np.float64(self.number(field, value))
        if len(shape) == 1:
            expected = f"{shape[0]} numbers"
        else:
            expected = f"{shape[0]} rows of {shape[1]} numbers"
        if not isinstance(value, list):
            self.fail(field, f"a list of {expected}", got=f"{value!r} (not a list)")
        if len(value) != shape[0]:
            self.fail(field, expected, got=len(value))
        return np.array(
            [self.numbers(child(field, i), item, shape[1:]) for i, item in enumerate(value)],
            dtype=np.float64,
        )
