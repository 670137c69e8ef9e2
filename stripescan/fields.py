"""Reading nested YAML mappings field by field, with errors that name the file and the field.

The value checks are calibration's :class:`~calibration.errors.FieldChecker`; this adds a view
bound to one mapping of a document, defaults for absent keys, ranges and poses.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
from scipy.spatial.transform import Rotation

from stripescan.calibration.errors import CalibrationFileError, FieldChecker, child
from stripescan.calibration.transforms import pose_to_matrix

_REQUIRED = object()


class SceneFileError(CalibrationFileError):
    """A scene or configuration file is wrong: names the file, the field and what was expected."""


class _Checker(FieldChecker):
    def fail(self, field: str, expected: str, got: Any = None) -> NoReturn:
        raise SceneFileError(self.path, field, expected, got)


class FieldReader:
    """A view of one mapping in a YAML document at the field path ``prefix``.

    ``allowed`` lists the keys the mapping may hold; any other key is an error, so a typo in a
    file is reported instead of silently ignored. Getters take a ``default`` for absent keys;
    without one the key is required.
    """

    def __init__(self, path: Path, data: Any, prefix: str, allowed: Iterable[str] | None = None):
        self.path, self.prefix = Path(path), prefix
        self._check = _Checker(path)
        self.data = self._check.mapping(
            prefix,
            data,
            required=(),
            optional=tuple(sorted(allowed or ())),
            allow_unknown=allowed is None,
        )

    def _name(self, key: str) -> str:
        return child(self.prefix, key)

    def fail(self, key: str, expected: str, got: Any = None) -> NoReturn:
        self._check.fail(self._name(key), expected, got)

    def has(self, key: str) -> bool:
        return key in self.data

    def _get(self, key: str, default: Any) -> Any:
        if key in self.data:
            return self.data[key]
        if default is _REQUIRED:
            self.fail(key, "a value", "nothing (the field is missing)")
        return default

    def number(
        self,
        key: str,
        default: Any = _REQUIRED,
        *,
        positive: bool = False,
        low: float | None = None,
        high: float | None = None,
    ) -> float:
        value = self._check.number(self._name(key), self._get(key, default))
        if positive and value <= 0:
            self.fail(key, "a positive number", value)
        if (low is not None and value < low) or (high is not None and value > high):
            self.fail(key, f"a number in [{low}, {high}]", value)
        return value

    def format_version(self, supported: int) -> int:
        """The file's ``format_version``, which must be ``supported``."""
        version = self.integer("format_version")
        if version != supported:
            self.fail("format_version", f"{supported} (the version this software reads)", version)
        return version

    def integer(self, key: str, default: Any = _REQUIRED) -> int:
        return self._check.integer(self._name(key), self._get(key, default))

    def boolean(self, key: str, default: Any = _REQUIRED) -> bool:
        value = self._get(key, default)
        if not isinstance(value, bool):
            self.fail(key, "true or false", value)
        return value

    def integers(self, key: str, default: Any = _REQUIRED) -> list[int]:
        """A list of integers."""
        value = self._check.sequence(self._name(key), self._get(key, default))
        return [self._check.integer(child(self._name(key), k), v) for k, v in enumerate(value)]

    def matrix(self, key: str, shape: tuple[int, int], default: Any = _REQUIRED) -> np.ndarray:
        """A list of ``shape[0]`` rows of ``shape[1]`` finite numbers, as a float64 array."""
        return self._check.numbers(self._name(key), self._get(key, default), shape)

    def text(self, key: str, default: Any = _REQUIRED) -> str:
        return self._check.string(self._name(key), self._get(key, default))

    def choice(self, key: str, options: Sequence[str], default: Any = _REQUIRED) -> str:
        value = self._get(key, default)
        if value not in options:
            self.fail(key, f"one of {list(options)}", value)
        return value

    def vector(
        self,
        key: str,
        length: int | None = None,
        default: Any = _REQUIRED,
        *,
        positive: bool = False,
    ) -> np.ndarray:
        value = self._get(key, default)
        value = list(value) if isinstance(value, tuple | np.ndarray) else value
        if length is None:
            length = len(self._check.sequence(self._name(key), value))
        array = self._check.numbers(self._name(key), value, (length,))
        if positive and np.any(array <= 0):
            self.fail(key, f"{length} positive numbers", list(value))
        return array

    def mapping(self, key: str, default: Any = _REQUIRED) -> Mapping[str, Any]:
        return self._check.mapping(self._name(key), self._get(key, default), (), (), True)

    def child(
        self, key: str, allowed: Iterable[str] | None = None, default: Any = _REQUIRED
    ) -> FieldReader:
        return FieldReader(self.path, self._get(key, default), self._name(key), allowed)

    def items(
        self, key: str, allowed: Iterable[str] | None = None, default: Any = _REQUIRED
    ) -> list[FieldReader]:
        value = self._get(key, default)
        value = list(value) if isinstance(value, tuple) else value
        return [
            FieldReader(self.path, item, child(self._name(key), k), allowed)
            for k, item in enumerate(self._check.sequence(self._name(key), value))
        ]

    def pose(self, key: str, default: Any = _REQUIRED) -> np.ndarray:
        """A pose ``{position_mm, rotation_deg | quaternion_xyzw}`` as a 4×4 matrix (mm).

        ``rotation_deg`` is extrinsic x-y-z Euler angles in degrees.
        """
        sub = self.child(key, {"position_mm", "rotation_deg", "quaternion_xyzw"}, default)
        position = sub.vector("position_mm", 3)
        if sub.has("quaternion_xyzw") and sub.has("rotation_deg"):
            sub.fail("quaternion_xyzw", "either rotation_deg or quaternion_xyzw, not both")
        if sub.has("quaternion_xyzw"):
            q = sub.vector("quaternion_xyzw", 4)
            if abs(np.linalg.norm(q) - 1.0) > 1e-6:
                sub.fail("quaternion_xyzw", "a unit quaternion", f"norm {np.linalg.norm(q):.6g}")
            return pose_to_matrix(position, q)
        angles = sub.vector("rotation_deg", 3, default=(0.0, 0.0, 0.0))
        return pose_to_matrix(position, Rotation.from_euler("xyz", angles, degrees=True).as_quat())
