"""YAML files read field by field: every problem is a :class:`FieldError` naming the file, the
field's path inside it (``cameras[1].T_sensor_cam.quaternion_xyzw``) and what was expected, so
that a person can fix the file without reading our code.

A loader reads each field as the type its object takes — a number, a list of three numbers, a
string, a pose — and gives the values to the object; the rules beyond the type (a unit normal,
distinct ids, a positive size) are the object's own, and :meth:`FieldReader.build` carries the
object's refusal to the field it came from. Files are parsed with ``yaml.safe_load`` only.

Poses, in every file, are one grammar: ``position_mm`` (3 numbers) with the rotation as
``quaternion_xyzw`` (a unit quaternion, scipy's order) or ``rotation_deg`` (extrinsic x-y-z
Euler angles, degrees); or ``matrix``, a rigid 4x4 transform as a list of rows.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NoReturn, TypeVar

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from stripescan.utils.transforms import (
    RIGID_EXPECTED,
    UNIT_TOLERANCE,
    is_rigid,
    rigidity_residuals,
)
from stripescan.utils.validation import FieldError, child, is_int

T = TypeVar("T")

REQUIRED: Any = object()
"""The default of a getter whose field must be present."""

POSE_KEYS = ("position_mm", "quaternion_xyzw", "matrix", "rotation_deg")

# PyYAML follows YAML 1.1, where a float in exponent form needs a decimal point and a signed
# exponent ("1.0e-05"), so "1e-05" loads as a string; YAML 1.2 writers (yaml-cpp in ROS, for
# one) write it like that. A number field accepts such a string, as a YAML 1.2 reader would;
# other strings, "12" among them, stay errors.
_YAML12_EXPONENT_FLOAT = re.compile(r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)[eE][-+]?[0-9]+")


def load_yaml(path: str | os.PathLike[str]) -> Any:
    """Parse a YAML file with ``yaml.safe_load``; a syntax error is a FieldError naming the file.

    A missing or unreadable file raises the usual OSError.
    """
    try:
        text = Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        found = f"byte {error.object[error.start]:#04x} at offset {error.start}"
        raise FieldError("", "a UTF-8 text file", found, path=path) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise FieldError("", "a valid YAML document", str(error), path=path) from error


class FieldReader:
    """A view of one mapping of a YAML document: the file ``path`` and the mapping's field path
    ``prefix`` name every value read through it.

    ``allowed`` lists, in the order messages give them, the keys the mapping may hold; any
    other key is an error, so that a typo is reported instead of silently ignored. None allows
    any key (a ROS file, whose readers ignore what they do not know). Getters take a
    ``default`` for an absent key; without one the key is required.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        data: Any,
        prefix: str = "",
        allowed: Sequence[str] | None = None,
    ) -> None:
        self.path, self.prefix = path, prefix
        if not isinstance(data, Mapping):
            shown = f"the keys {', '.join(allowed)}" if allowed else "keys and values"
            self._fail(prefix, f"a mapping of {shown}", repr(data))
        if allowed is not None:
            for key in data:
                if key not in allowed:
                    self.fail(
                        str(key),
                        f"a known key (one of: {', '.join(allowed)})",
                        f"unknown key {key!r}",
                    )
        self.data: dict[str, Any] = dict(data)

    @classmethod
    def load(
        cls, path: str | os.PathLike[str], allowed: Sequence[str] | None = None
    ) -> FieldReader:
        """The top mapping of the YAML file ``path`` (an empty file is an empty mapping)."""
        data = load_yaml(path)
        return cls(path, {} if data is None else data, "", allowed)

    # --- naming and failing ---

    def field(self, key: str | int) -> str:
        """The path of ``key`` in the document."""
        return child(self.prefix, key)

    def fail(self, key: str | int, expected: str, got: Any = None) -> NoReturn:
        """Raise a FieldError for ``key`` of this mapping."""
        self._fail(self.field(key), expected, got)

    def _fail(self, field: str, expected: str, got: Any = None) -> NoReturn:
        raise FieldError(field, expected, got, path=self.path)

    def has(self, key: str) -> bool:
        return key in self.data

    def _get(self, key: str, default: Any) -> Any:
        if key in self.data:
            return self.data[key]
        if default is REQUIRED:
            self.fail(key, "a value", "nothing (the key is missing)")
        return default

    # --- values ---

    def number(
        self,
        key: str,
        default: Any = REQUIRED,
        *,
        positive: bool = False,
        low: float | None = None,
        high: float | None = None,
    ) -> float:
        """A finite number: an integer, a float, or a YAML 1.2 exponent float such as 1e-05."""
        value = self._number(self.field(key), self._get(key, default))
        if positive and value <= 0:
            self.fail(key, "a positive number", value)
        if (low is not None and value < low) or (high is not None and value > high):
            self.fail(key, f"a number in [{low}, {high}]", value)
        return value

    def _number(self, field: str, value: Any) -> float:
        if isinstance(value, str) and _YAML12_EXPONENT_FLOAT.fullmatch(value):
            value = float(value)
        if isinstance(value, bool) or not isinstance(value, int | float):
            self._fail(field, "a number", repr(value))
        if not math.isfinite(value):
            self._fail(field, "a finite number", repr(value))
        return float(value)

    def integer(self, key: str, default: Any = REQUIRED, *, minimum: int | None = None) -> int:
        """An integer (not a bool, not a float), at least ``minimum`` when given."""
        return self._integer(self.field(key), self._get(key, default), minimum)

    def _integer(self, field: str, value: Any, minimum: int | None = None) -> int:
        if not is_int(value):
            self._fail(field, "an integer", repr(value))
        if minimum is not None and value < minimum:
            self._fail(field, f"an integer >= {minimum}", repr(value))
        return int(value)

    def integers(self, key: str, default: Any = REQUIRED) -> list[int]:
        """A list of integers."""
        values = self._list(self.field(key), self._get(key, default))
        return [self._integer(child(self.field(key), k), v) for k, v in enumerate(values)]

    def boolean(self, key: str, default: Any = REQUIRED) -> bool:
        value = self._get(key, default)
        if not isinstance(value, bool):
            self.fail(key, "true or false", value)
        return value

    def text(self, key: str, default: Any = REQUIRED) -> str:
        """A non-empty string."""
        value = self._get(key, default)
        if not isinstance(value, str) or not value:
            self.fail(key, "a non-empty string", repr(value))
        return value

    def choice(self, key: str, options: Sequence[Any], default: Any = REQUIRED) -> Any:
        """One of ``options``."""
        value = self._get(key, default)
        if value not in options:
            self.fail(key, f"one of {', '.join(map(str, options))}", repr(value))
        return value

    def numbers(
        self,
        key: str,
        shape: tuple[int, ...] | None = None,
        default: Any = REQUIRED,
        *,
        positive: bool = False,
    ) -> np.ndarray:
        """A list of finite numbers as a float64 array: ``shape`` ``(n,)`` for n numbers,
        ``(rows, cols)`` for a list of rows, None for a list of any length."""
        value = self._get(key, default)
        value = list(value) if isinstance(value, tuple | np.ndarray) else value
        if shape is None:
            shape = (len(self._list(self.field(key), value)),)
        array = self._numbers(self.field(key), value, shape)
        if positive and np.any(array <= 0):
            self.fail(key, f"{shape[0]} positive numbers", repr(value))
        return array

    def _numbers(self, field: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
        if not shape:
            return np.float64(self._number(field, value))
        if len(shape) == 1:
            expected = f"{shape[0]} numbers"
        else:
            expected = f"{shape[0]} rows of {shape[1]} numbers"
        if isinstance(value, tuple | np.ndarray):
            value = list(value)
        if not isinstance(value, list):
            self._fail(field, f"a list of {expected}", f"{value!r} (not a list)")
        if len(value) != shape[0]:
            self._fail(field, expected, len(value))
        return np.array(
            [self._numbers(child(field, i), item, shape[1:]) for i, item in enumerate(value)],
            dtype=np.float64,
        )

    def _list(self, field: str, value: Any) -> list[Any]:
        if isinstance(value, tuple):
            value = list(value)
        if not isinstance(value, list):
            self._fail(field, "a list", repr(value))
        return value

    def mapping(self, key: str, default: Any = REQUIRED) -> dict[str, Any]:
        """A mapping of any keys, as plain values (for a section another reader reads)."""
        return FieldReader(self.path, self._get(key, default), self.field(key)).data

    # --- nested mappings ---

    def child(
        self, key: str, allowed: Sequence[str] | None = None, default: Any = REQUIRED
    ) -> FieldReader:
        """The mapping at ``key``, holding only ``allowed`` keys (None: any)."""
        return FieldReader(self.path, self._get(key, default), self.field(key), allowed)

    def items(
        self, key: str, allowed: Sequence[str] | None = None, default: Any = REQUIRED
    ) -> list[FieldReader]:
        """The mappings of the list at ``key``, each holding only ``allowed`` keys."""
        values = self._list(self.field(key), self._get(key, default))
        return [
            FieldReader(self.path, item, child(self.field(key), k), allowed)
            for k, item in enumerate(values)
        ]

    def format_version(self, supported: int, *, oldest: int | None = None) -> int:
        """The file's ``format_version``, which must be ``supported`` or, given ``oldest``, a
        version from ``oldest`` up to ``supported``."""
        version = self.integer("format_version")
        low = supported if oldest is None else oldest
        if not low <= version <= supported:
            expected = str(supported) if low == supported else f"{low} to {supported}"
            self.fail("format_version", expected, repr(version))
        return version

    # --- poses and objects ---

    def pose(
        self,
        key: str,
        default: Any = REQUIRED,
        *,
        default_rotation_deg: Sequence[float] | None = None,
    ) -> np.ndarray:
        """The pose at ``key`` (see the module docstring) as a 4x4 matrix, mm; ``default`` is
        a pose in the same grammar, for an absent key.

        A pose that gives neither rotation takes ``default_rotation_deg`` where there is one
        (a scene's solid standing upright), and is an error where there is none (a calibrated
        transform, whose rotation must be stated).
        """
        node = self.child(key, POSE_KEYS, default)
        if node.has("matrix"):
            if len(node.data) > 1:
                self.fail(
                    key,
                    "either matrix or position_mm with a rotation, not both",
                    f"the keys {', '.join(node.data)}",
                )
            T = node.numbers("matrix", (4, 4))
            if not is_rigid(T):
                orthonormality, det, last_row = rigidity_residuals(T)
                node.fail(
                    "matrix",
                    RIGID_EXPECTED,
                    f"max |R^T R - I| = {orthonormality:.3g}, det R = {det:.6g}, "
                    f"last row {T[3].tolist()}",
                )
            return T
        position = node.numbers("position_mm", (3,))
        if node.has("quaternion_xyzw") and node.has("rotation_deg"):
            node.fail("quaternion_xyzw", "either rotation_deg or quaternion_xyzw, not both")
        T = np.eye(4)
        T[:3, 3] = position
        if node.has("rotation_deg") or (
            default_rotation_deg is not None and not node.has("quaternion_xyzw")
        ):
            angles = node.numbers("rotation_deg", (3,), default=default_rotation_deg)
            T[:3, :3] = Rotation.from_euler("xyz", angles, degrees=True).as_matrix()
            return T
        quaternion = node.numbers("quaternion_xyzw", (4,))
        norm = float(np.linalg.norm(quaternion))
        if abs(norm - 1.0) > UNIT_TOLERANCE:
            node.fail(
                "quaternion_xyzw",
                f"a unit quaternion (norm 1 ± {UNIT_TOLERANCE:g})",
                f"norm {norm:.9g}",
            )
        T[:3, :3] = Rotation.from_quat(quaternion).as_matrix()
        return T

    def build(
        self,
        key: str | int | None,
        make: Callable[..., T],
        fields: Mapping[str, str] | None = None,
        **values: Any,
    ) -> T:
        """``make(**values)``, its refusal carried to the file: a FieldError of ``make`` names
        its field inside ``key``'s (this mapping's for None), under its name in ``fields`` where
        the file calls it otherwise; another ValueError names ``key`` as holding values ``make``
        does not accept."""
        where = self.prefix if key is None else self.field(key)
        try:
            return make(**values)
        except FieldError as error:
            if error.path is not None:
                raise  # a file of its own named it already
            if fields is not None and error.field in fields:
                error = FieldError(fields[error.field], error.expected, error.got)
            raise error.located(self.path, where) from None
        except ValueError as error:
            shown = {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in values.items()}
            self._fail(where, f"values it accepts ({error})", repr(shown))
