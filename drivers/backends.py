"""Backends chosen by name, as python-can's ``BACKENDS`` table chooses a bus's interface.

A :class:`Backends` table maps each name to the ``module:Class`` that implements it, and imports
the module only when that name is asked for: the playback camera never loads OpenCV's capture
code, the V4L2 camera never reads sessions. The table is the one list of a kind of backend:
configuration files are checked against it and the command line offers its names.

What a configuration file may set for a backend are the keyword arguments of its constructor,
read off the constructor itself (and off its base class's, where it passes ``**options`` on):
their names, whether they have a default, and the kinds of value their annotations admit
(:data:`FILE_KINDS`). Arguments of other kinds (a factory that a
test hands in) are for code, not files; arguments the caller always sets itself, such as a
camera's id, are named in ``given``.
"""

from __future__ import annotations

import importlib
import inspect
import os
import types
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

FILE_KINDS: tuple[type, ...] = (bool, int, float, str, Path, type(None))
"""The kinds of value a YAML file can give an option; ``Path`` stands for any path-like."""


@dataclass(frozen=True)
class Option:
    """A constructor argument a configuration file may set: its ``name``, the ``kinds`` of
    value it takes (of :data:`FILE_KINDS`), whether it must be given (no default) and its
    ``default`` (None when required)."""

    name: str
    kinds: frozenset[type]
    required: bool
    default: Any = None


class Backends(Mapping[str, str]):
    """The backends of one kind: ``table`` maps a name to ``"module:Class"``, each a subclass of
    ``base``. ``kind`` names the kind in messages ("camera backend"); ``given`` lists the
    constructor arguments the caller sets, which are no file's options."""

    def __init__(
        self, kind: str, base: type, table: Mapping[str, str], *, given: tuple[str, ...] = ()
    ) -> None:
        self.kind = kind
        self.base = base
        self.given = given
        self._table = dict(table)

    def __getitem__(self, name: str) -> str:
        return self._table[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._table)

    def __len__(self) -> int:
        return len(self._table)

    def load(self, name: str) -> type:
        """The class of backend ``name``, its module imported now; ValueError listing the names
        for an unknown one."""
        try:
            target = self._table[name]
        except (KeyError, TypeError):
            raise ValueError(
                f"unknown {self.kind} {name!r}; choose one of: {', '.join(self._table)}"
            ) from None
        module_name, class_name = target.split(":")
        cls = getattr(importlib.import_module(module_name), class_name)
        if not (isinstance(cls, type) and issubclass(cls, self.base)):
            raise TypeError(f"{self.kind} {name!r} names {target}, which is not a {self.base}")
        return cls

    def make(self, backend: str, /, *args: Any, **options: Any) -> Any:
        """A new ``backend`` built (not opened) from ``args`` and its own ``options``."""
        return self.load(backend)(*args, **options)

    def options(self, name: str) -> dict[str, Option]:
        """The options of backend ``name`` a configuration file may set, by name, in the order
        of the constructor. A constructor that takes ``**options`` passes them on to its base
        class, whose options then count too."""
        options: dict[str, Option] = {}
        for cls in self.load(name).__mro__:
            if "__init__" not in vars(cls):
                continue
            hints = typing.get_type_hints(cls.__init__)
            parameters = list(inspect.signature(cls.__init__).parameters.values())[1:]
            for parameter in parameters:
                if (
                    parameter.name in self.given
                    or parameter.name in options
                    or parameter.kind in (parameter.VAR_POSITIONAL, parameter.VAR_KEYWORD)
                ):
                    continue
                kinds = _file_kinds(hints.get(parameter.name, Any))
                required = parameter.default is parameter.empty
                if kinds is None:
                    if required:
                        raise TypeError(f"{cls.__name__}: {parameter.name} cannot come from a file")
                    continue
                default = None if required else parameter.default
                options[parameter.name] = Option(parameter.name, kinds, required, default)
            if not any(p.kind is p.VAR_KEYWORD for p in parameters):
                break
        return options


def _file_kinds(hint: Any) -> frozenset[type] | None:
    """The kinds of :data:`FILE_KINDS` an annotation admits, or None when some part of it is
    none of them (a callable, a sequence)."""
    parts = (
        typing.get_args(hint)
        if typing.get_origin(hint) in (typing.Union, types.UnionType)
        else (hint,)
    )
    kinds = set()
    for part in parts:
        origin = typing.get_origin(part) or part
        if origin is os.PathLike or (isinstance(origin, type) and issubclass(origin, os.PathLike)):
            kinds.add(Path)
        elif origin in FILE_KINDS:
            kinds.add(origin)
        else:
            return None
    return frozenset(kinds)
