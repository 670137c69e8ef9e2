"""What the lines of every board dialect have in common: their length, their characters, the
text of a refusal, and what a parser returns for a line that is no reply."""

from __future__ import annotations

import re
from dataclasses import dataclass

MAX_LINE_BYTES = 80
"""The longest line a board reads or writes, its terminator not counted (grbl's line buffer;
our dialect's body and checksum)."""
MAX_ERROR_CODE = 999
_MAX_REASON_CHARS = 48
REASON = re.compile(rf"[!-)+-~](?:[ -)+-~]{{0,{_MAX_REASON_CHARS - 2}}}[!-)+-~])?")
"""A refusal's text: 1 to 48 printable ASCII characters but '*', neither first nor last a space."""


@dataclass(frozen=True)
class Unparsable:
    """A line that is not a valid reply: the raw bytes and why."""

    raw: bytes
    why: str


def strip_terminator(line: bytes) -> bytes:
    """``line`` without its ``\\n`` or ``\\r\\n``."""
    if line.endswith(b"\n"):
        line = line[:-1]
    if line.endswith(b"\r"):
        line = line[:-1]
    return line


def is_printable(raw: bytes) -> bool:
    """Whether every byte is printable ASCII (0x20..0x7E)."""
    return all(0x20 <= byte <= 0x7E for byte in raw)
