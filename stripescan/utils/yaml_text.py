"""YAML text of the suite's files (calibrations, reports, configurations) from plain values."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import yaml

from stripescan.utils.atomic_files import write_text_atomic


def plain(value: Any) -> Any:
    """``value`` with tuples, numpy arrays and numpy scalars turned into lists and Python
    numbers, dict keys into strings: what ``yaml.safe_dump`` can write."""
    if isinstance(value, dict):
        return {str(key): plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [plain(item) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def dump_yaml(data: Any) -> str:
    """YAML text of ``data`` (see :func:`plain`): keys in their given order, mappings in block
    style, each list of plain values on one line in flow style (which OpenCV's YAML reader needs
    of a camera_info file's matrices), and every float exactly (its repr)."""
    return yaml.safe_dump(plain(data), sort_keys=False, default_flow_style=None, width=float("inf"))


def write_yaml(path: str | os.PathLike[str], data: Any) -> None:
    """Write :func:`dump_yaml` of ``data`` to ``path``, whole or not at all."""
    write_text_atomic(path, dump_yaml(data))
