"""Comparing replay reports: what two replays of one session must share."""

from __future__ import annotations

from typing import Any


def without_times(value: Any) -> Any:
    """The report with every ``seconds`` key dropped: what two replays must share."""
    if isinstance(value, dict):
        return {k: without_times(v) for k, v in value.items() if k != "seconds"}
    if isinstance(value, list):
        return [without_times(v) for v in value]
    return value
