"""Checks of single values, and :class:`FieldError`, the one error for a value that breaks a rule.

The predicates take numpy scalars as well as Python numbers and never take a bool for a number:
``True`` read from a file or passed by mistake is not 1. :class:`FieldError` names the field a
value was given for — an argument of a constructor, or a field of a file, with the file's path —
so that a loader can carry an object's own refusal to the place in the file it came from.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np


def is_int(value: object) -> bool:
    """True for an integer that is not a bool (numpy integers included)."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def is_real(value: object) -> bool:
    """True for an int or float (numpy scalars included) that is not a bool."""
    return is_int(value) or isinstance(value, float | np.floating)


def is_finite_real(value: object) -> bool:
    """True for a real number (see :func:`is_real`) that is finite."""
    return is_real(value) and math.isfinite(value)


def is_positive_finite(value: object) -> bool:
    """True for a real number that is finite and > 0."""
    return is_finite_real(value) and value > 0


def check_int_range(what: str, value: object, low: int, high: int, unit: str = "") -> int:
    """``value`` when it is an integer in ``low``..``high``; FieldError for the field ``what``
    else.

    ``unit`` (such as "ms") is said after the range.
    """
    if not is_int(value) or not low <= value <= high:
        unit = f" {unit}" if unit else ""
        raise FieldError(what, f"an integer in {low}..{high}{unit}", value)
    return int(value)


def child(field: str, key: str | int) -> str:
    """The path of a key (``str``) or list index (``int``) inside ``field``."""
    if isinstance(key, int):
        return f"{field}[{key}]"
    return f"{field}.{key}" if field else key


class FieldError(ValueError):
    """A value breaks a rule of the field it was given for.

    ``field`` is the field's path (``lasers[1].normal``; empty for a whole file), ``expected``
    what it must hold and ``got`` what it held: a ``str`` is shown as it is, another value by
    ``repr``, and None shows nothing. ``path`` is the file the value was read from, None for a
    value given in code. The message reads ``field: expected …, got …`` without a file and
    ``FILE: field 'field': expected …, got …`` with one.
    """

    def __init__(
        self,
        field: str,
        expected: str,
        got: Any = None,
        *,
        path: str | os.PathLike[str] | None = None,
    ) -> None:
        self.field = field
        self.expected = expected
        self.got = got
        self.path = path
        super().__init__(self._message())

    def _message(self) -> str:
        if self.path is None:
            where = self.field
        else:
            where = os.fspath(self.path)
            if self.field:
                where += f": field '{self.field}'"
        message = f"{where}: expected {self.expected}"
        if self.got is not None:
            message += f", got {self.got if isinstance(self.got, str) else repr(self.got)}"
        return message

    def located(self, path: str | os.PathLike[str], prefix: str = "") -> FieldError:
        """The same refusal placed in file ``path``, its field inside ``prefix``."""
        field = f"{prefix}.{self.field}" if prefix and self.field else prefix or self.field
        return FieldError(field, self.expected, self.got, path=path)
