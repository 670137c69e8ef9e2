"""Edits of loaded YAML documents, for tests of what a bad file is told, and the bundled
playback rig file with an edit made."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from tests.conftest import ROOT

Edit = Callable[[dict], None]


def _container(document: dict, field: str) -> tuple[Any, str | int]:
    """The container and key of a field path like ``cameras[1].T_sensor_cam.position_mm``, the
    suite's own form of field paths."""
    keys: list[str | int] = []
    for part in field.split("."):
        name, *indices = part.replace("]", "").split("[")
        keys += [name, *map(int, indices)]
    for key in keys[:-1]:
        document = document[key]
    return document, keys[-1]


def set_field(field: str, value: Any) -> Edit:
    """The edit that sets ``field`` (a path, see :func:`_container`) to ``value``."""

    def change(document: dict) -> None:
        container, key = _container(document, field)
        container[key] = value

    return change


def delete_field(field: str) -> Edit:
    """The edit that deletes ``field``."""

    def change(document: dict) -> None:
        container, key = _container(document, field)
        del container[key]

    return change


def playback_rig_file(folder: Path, edit: Edit) -> Path:
    """A copy of the bundled playback rig file in ``folder`` with ``edit`` made, its paths made
    absolute so that it loads from there."""
    data = yaml.safe_load((ROOT / "fixtures" / "rigs" / "fig10-playback.yaml").read_text())
    session = str(ROOT / "fixtures" / "sessions" / "fig10")
    data["calibration"] = f"{session}/calibration/rig.yaml"
    for camera in data["cameras"]:
        camera["session"] = session
    data["poses"]["session"] = session
    edit(data)
    path = folder / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    return path
