"""Lines of the Horus/Ciclop laser-board dialect, ``horus``, encoded and parsed; no I/O.

The Horus/Ciclop grbl-based firmware: ``M71Tn`` / ``M70Tn`` lines ending in ``\\r\\n`` and
``ok`` / ``error`` replies, with neither id nor checksum; docs/protocol.md says what of it the
suite uses. The parsers never raise, whatever bytes they are given: they return a reply or an
:class:`~stripescan.drivers.boards.board_lines.Unparsable`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from stripescan.drivers.boards.board_lines import (
    MAX_ERROR_CODE,
    REASON,
    Unparsable,
    is_printable,
    strip_terminator,
)
from stripescan.utils.validation import check_int_range

HORUS_RESET = b"\x18\r\n"  # Ctrl-X: grbl's soft reset, answered by the banner
HORUS_FIRMWARE = "Horus"
HORUS_VERSIONS = ("0.1", "0.2")
_HORUS_HELP = "['$' for help]"
_HORUS_BANNER = re.compile(r"([A-Za-z]+) ([0-9]+\.[0-9]+[a-z]?) \['\$' for help\]")
_HORUS_LASER = re.compile(r"M7([01])T([1-9][0-9]{0,2})")
_HORUS_ERROR_CODE = re.compile(r"[1-9][0-9]{0,2}")


@dataclass(frozen=True)
class HorusLaserCommand:
    """``M71Tn`` (on) or ``M70Tn`` (off) for laser index ``laser`` (n = laser + 1)."""

    laser: int
    on: bool


@dataclass(frozen=True)
class HorusOk:
    pass


@dataclass(frozen=True)
class HorusError:
    """``error``, ``error: text`` (grbl 0.9) or ``error:N`` (grbl 1.1, ``code`` N)."""

    code: int | None = None
    text: str = ""


@dataclass(frozen=True)
class HorusBanner:
    """A grbl-style banner ``<firmware> <version> ['$' for help]``."""

    firmware: str
    version: str


HorusReply = HorusOk | HorusError | HorusBanner


def encode_horus_command(command: HorusLaserCommand) -> bytes:
    """``M71Tn\\r\\n`` / ``M70Tn\\r\\n``; ValueError for a laser index outside 0..998."""
    laser = check_int_range("laser", command.laser, 0, 998)
    return b"M7%dT%d\r\n" % (int(command.on), laser + 1)


def parse_horus_command(line: bytes) -> HorusLaserCommand | None:
    """The firmware's reading of a line: grbl ignores spaces and case; None if not M70/M71."""
    raw = strip_terminator(bytes(line))
    if not is_printable(raw):
        return None
    match = _HORUS_LASER.fullmatch(raw.decode("ascii").replace(" ", "").upper())
    if match is None:
        return None
    return HorusLaserCommand(int(match.group(2)) - 1, match.group(1) == "1")


def encode_horus_reply(reply: HorusReply) -> bytes:
    """The firmware's ``\\r\\n``-terminated line for ``reply``; ValueError if not encodable."""
    if isinstance(reply, HorusOk):
        return b"ok\r\n"
    if isinstance(reply, HorusError):
        if reply.code is not None:
            code = check_int_range("error code", reply.code, 1, MAX_ERROR_CODE)
            if reply.text:
                raise ValueError("a horus error carries a code or a text, not both")
            return b"error:%d\r\n" % code
        if not reply.text:
            return b"error\r\n"
        if not REASON.fullmatch(reply.text) or _HORUS_ERROR_CODE.fullmatch(reply.text):
            raise ValueError(f"unencodable error text {reply.text!r}")
        return b"error: " + reply.text.encode("ascii") + b"\r\n"
    if isinstance(reply, HorusBanner):
        text = f"{reply.firmware} {reply.version} {_HORUS_HELP}"
        if not _HORUS_BANNER.fullmatch(text):
            raise ValueError(f"unencodable banner {text!r}")
        return text.encode("ascii") + b"\r\n"
    raise ValueError(f"not a horus reply: {reply!r}")


def parse_horus_reply(line: bytes) -> HorusReply | Unparsable:
    """A Horus firmware reply from the bytes of one line (terminator optional); never raises.

    Nothing here is checksummed: a reply can only be recognised, not verified.
    """
    raw = bytes(line)
    text_bytes = strip_terminator(raw)
    if not is_printable(text_bytes):
        return Unparsable(raw, "non-printable byte")
    text = text_bytes.decode("ascii")
    if text == "ok":
        return HorusOk()
    if text == "error":
        return HorusError()
    if text.startswith("error:"):
        detail = text[len("error:") :]
        if _HORUS_ERROR_CODE.fullmatch(detail):
            return HorusError(code=int(detail))
        detail = detail.removeprefix(" ")
        if REASON.fullmatch(detail):
            return HorusError(text=detail)
        return Unparsable(raw, "malformed error reply")
    banner = _HORUS_BANNER.fullmatch(text)
    if banner is not None:
        return HorusBanner(banner.group(1), banner.group(2))
    return Unparsable(raw, "neither ok, error nor a banner")
