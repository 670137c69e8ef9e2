"""Lines of our laser-board dialect, ``stripescan``, encoded and parsed; no I/O.

The dialect is specified in docs/protocol.md: ASCII lines ``<body>*HH\\n`` where HH is the XOR
of the body's bytes in upper-case hex, and every body starts with a command id that the reply
echoes.

The parsers never raise, whatever bytes they are given: they return a reply or an
:class:`~stripescan.drivers.boards.board_lines.Unparsable`. A reply is returned only when the
line is exactly the canonical encoding of it (checksum right, grammar exact: single spaces, no
leading zeros, values in range), so whenever ``parse_reply(line)`` succeeds, ``encode_reply`` of
the result gives ``line`` back (up to the terminator). The encoders raise ``ValueError`` for
values the grammar cannot carry, so everything they produce parses.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import IntEnum
from functools import reduce

from stripescan.drivers.boards.board_lines import (
    MAX_ERROR_CODE,
    MAX_LINE_BYTES,
    REASON,
    Unparsable,
    is_printable,
    strip_terminator,
)
from stripescan.drivers.boards.laser_board import MAX_LASERS, MAX_ON_MS_RANGE, WATCHDOG_MS_RANGE
from stripescan.utils.validation import check_int_range

PROTOCOL_VERSION = 1
MIN_COMMAND_ID = 1
MAX_COMMAND_ID = 65535
UNATTRIBUTED_ID = 0  # the board's id for a reply to a line whose own id it could not read
MAX_MASK = (1 << MAX_LASERS) - 1
FAULTS = ("watchdog", "max-on")
_NO_FAULT = "none"
_MAX_NAME_CHARS = 32
_MAX_VERSION = 999


class ErrorCode(IntEnum):
    """Numeric codes of ``ERR`` replies (docs/protocol.md, "Errors")."""

    UNKNOWN_COMMAND = 1
    BAD_ARGUMENT = 2
    NOT_ARMED = 3
    LASER_OUT_OF_RANGE = 4
    CHECKSUM = 5
    MAX_ON_FAULT = 6
    WATCHDOG_FAULT = 7
    LINE_TOO_LONG = 8
    SYNTAX = 9


REASONS: dict[int, str] = {
    ErrorCode.UNKNOWN_COMMAND: "unknown-command",
    ErrorCode.BAD_ARGUMENT: "bad-argument",
    ErrorCode.NOT_ARMED: "not-armed",
    ErrorCode.LASER_OUT_OF_RANGE: "laser-out-of-range",
    ErrorCode.CHECKSUM: "checksum",
    ErrorCode.MAX_ON_FAULT: "max-on-fault",
    ErrorCode.WATCHDOG_FAULT: "watchdog-fault",
    ErrorCode.LINE_TOO_LONG: "line-too-long",
    ErrorCode.SYNTAX: "syntax",
}

NO_ARG_VERBS = ("HELLO", "ARM", "DISARM", "OFF", "STATUS", "PING")
ARG_RANGES: dict[str, tuple[int, int]] = {
    "LASER": (0, 255),
    "MASK": (0, MAX_MASK),
    "WDG": WATCHDOG_MS_RANGE,
    "MAXON": MAX_ON_MS_RANGE,
}
STATE_VERBS = ("ARM", "DISARM", "LASER", "MASK", "OFF", "PING")  # acknowledged with armed + mask
VALUE_VERBS = ("WDG", "MAXON")  # acknowledged with the value now in force

_INT = re.compile(r"0|[1-9][0-9]{0,5}")
_VERB = re.compile(r"[A-Z]+")
_NAME = re.compile(rf"[A-Za-z0-9._-]{{1,{_MAX_NAME_CHARS}}}")


@dataclass(frozen=True)
class Command:
    """One host command: ``id`` 1..65535, a verb, and its one integer argument if it takes one."""

    id: int
    verb: str
    arg: int | None = None


@dataclass(frozen=True)
class CommandError:
    """Why the board refuses a command line; ``verb`` is set when the verb itself was known."""

    id: int
    code: ErrorCode
    verb: str | None = None


@dataclass(frozen=True)
class HelloReply:
    id: int
    name: str
    version: int
    lasers: int


@dataclass(frozen=True)
class StateReply:
    """Acknowledgement of a state verb: the board's state after executing it."""

    id: int
    verb: str
    armed: bool
    mask: int


@dataclass(frozen=True)
class ValueReply:
    """Acknowledgement of ``WDG`` / ``MAXON``: the period now in force, ms."""

    id: int
    verb: str
    value: int


@dataclass(frozen=True)
class StatusReply:
    id: int
    armed: bool
    mask: int
    watchdog_ms: int
    max_on_ms: int
    fault: str | None  # one of FAULTS, or None


@dataclass(frozen=True)
class ErrorReply:
    id: int
    code: int
    reason: str


Reply = HelloReply | StateReply | ValueReply | StatusReply | ErrorReply


def checksum(body: bytes) -> int:
    """XOR of all bytes of ``body`` (the part of a line before ``*``), 0..255."""
    return reduce(lambda acc, byte: acc ^ byte, body, 0)


def frame(body: str) -> bytes:
    """The full line for ``body``: ``body*HH\\n``."""
    raw = body.encode("ascii")
    return raw + b"*%02X\n" % checksum(raw)


def _unframe(line: bytes) -> tuple[str | None, str]:
    """(body, "") for a well-framed line with a correct checksum, else (None, why)."""
    raw = strip_terminator(bytes(line))
    if len(raw) > MAX_LINE_BYTES:
        return None, "line too long"
    if not is_printable(raw):
        return None, "non-printable byte"
    if raw.count(b"*") != 1:
        return None, "not exactly one '*'"
    body, _, given = raw.partition(b"*")
    if not re.fullmatch(rb"[0-9A-F]{2}", given):
        return None, "checksum is not two upper-case hex digits"
    if int(given, 16) != checksum(body):
        return None, "checksum mismatch"
    return body.decode("ascii"), ""


def _int(token: str, lo: int, hi: int) -> int | None:
    if not _INT.fullmatch(token):
        return None
    value = int(token)
    return value if lo <= value <= hi else None


# --- commands (host -> board) ---


def encode_command(command: Command) -> bytes:
    """The line for ``command``; ValueError for an id, verb or argument the grammar forbids."""
    check_int_range("command id", command.id, MIN_COMMAND_ID, MAX_COMMAND_ID)
    if command.verb in NO_ARG_VERBS:
        if command.arg is not None:
            raise ValueError(f"{command.verb} takes no argument, got {command.arg!r}")
        return frame(f"{command.id} {command.verb}")
    if command.verb in ARG_RANGES:
        lo, hi = ARG_RANGES[command.verb]
        arg = check_int_range(f"{command.verb} argument", command.arg, lo, hi)
        return frame(f"{command.id} {command.verb} {arg}")
    raise ValueError(f"unknown verb {command.verb!r}")


def parse_command(line: bytes) -> Command | CommandError:
    """The board's reading of one received line (terminator optional); never raises.

    Checks run in the order of the error table: length, framing and checksum (these give id 0,
    the line's own id being untrustworthy), then id, verb and argument syntax.
    """
    if len(strip_terminator(bytes(line))) > MAX_LINE_BYTES:
        return CommandError(UNATTRIBUTED_ID, ErrorCode.LINE_TOO_LONG)
    body, _ = _unframe(line)
    if body is None:
        return CommandError(UNATTRIBUTED_ID, ErrorCode.CHECKSUM)
    tokens = body.split(" ")
    cid = _int(tokens[0], MIN_COMMAND_ID, MAX_COMMAND_ID)
    if cid is None:
        return CommandError(UNATTRIBUTED_ID, ErrorCode.SYNTAX)
    if len(tokens) < 2 or not _VERB.fullmatch(tokens[1]):
        return CommandError(cid, ErrorCode.SYNTAX)
    verb, args = tokens[1], tokens[2:]
    if verb in NO_ARG_VERBS:
        if args:
            return CommandError(cid, ErrorCode.BAD_ARGUMENT, verb)
        return Command(cid, verb)
    if verb in ARG_RANGES:
        arg = _int(args[0], *ARG_RANGES[verb]) if len(args) == 1 else None
        if arg is None:
            return CommandError(cid, ErrorCode.BAD_ARGUMENT, verb)
        return Command(cid, verb, arg)
    return CommandError(cid, ErrorCode.UNKNOWN_COMMAND)


# --- replies (board -> host) ---


def _reply_id(reply_id: int) -> int:
    return check_int_range("reply id", reply_id, MIN_COMMAND_ID, MAX_COMMAND_ID)


def encode_reply(reply: Reply) -> bytes:
    """The line for ``reply``; ValueError for values the grammar forbids."""
    if isinstance(reply, HelloReply):
        if not isinstance(reply.name, str) or not _NAME.fullmatch(reply.name):
            raise ValueError(f"board name must match {_NAME.pattern}, got {reply.name!r}")
        version = check_int_range("protocol version", reply.version, 1, _MAX_VERSION)
        lasers = check_int_range("laser count", reply.lasers, 1, MAX_LASERS)
        return frame(f"{_reply_id(reply.id)} OK HELLO {reply.name} {version} {lasers}")
    if isinstance(reply, StateReply):
        if reply.verb not in STATE_VERBS:
            raise ValueError(f"{reply.verb!r} is not a state verb")
        mask = check_int_range("mask", reply.mask, 0, MAX_MASK)
        return frame(f"{_reply_id(reply.id)} OK {reply.verb} {int(reply.armed)} {mask}")
    if isinstance(reply, ValueReply):
        if reply.verb not in VALUE_VERBS:
            raise ValueError(f"{reply.verb!r} is not a value verb")
        value = check_int_range(f"{reply.verb} value", reply.value, *ARG_RANGES[reply.verb])
        return frame(f"{_reply_id(reply.id)} OK {reply.verb} {value}")
    if isinstance(reply, StatusReply):
        mask = check_int_range("mask", reply.mask, 0, MAX_MASK)
        wdg = check_int_range("watchdog_ms", reply.watchdog_ms, *WATCHDOG_MS_RANGE)
        max_on = check_int_range("max_on_ms", reply.max_on_ms, *MAX_ON_MS_RANGE)
        if reply.fault is not None and reply.fault not in FAULTS:
            raise ValueError(f"fault must be one of {FAULTS} or None, got {reply.fault!r}")
        fault = reply.fault or _NO_FAULT
        armed = int(reply.armed)
        return frame(f"{_reply_id(reply.id)} OK STATUS {armed} {mask} {wdg} {max_on} {fault}")
    if isinstance(reply, ErrorReply):
        reply_id = check_int_range("reply id", reply.id, UNATTRIBUTED_ID, MAX_COMMAND_ID)
        code = check_int_range("error code", reply.code, 1, MAX_ERROR_CODE)
        if not isinstance(reply.reason, str) or not REASON.fullmatch(reply.reason):
            raise ValueError(
                f"reason must be 1..48 printable characters, no '*', got {reply.reason!r}"
            )
        return frame(f"{reply_id} ERR {code} {reply.reason}")
    raise ValueError(f"not a reply: {reply!r}")


def _parse_ok(reply_id: int, tokens: list[str]) -> Reply | None:
    verb, fields = tokens[0], tokens[1:]
    if verb == "HELLO" and len(fields) == 3 and _NAME.fullmatch(fields[0]):
        version = _int(fields[1], 1, _MAX_VERSION)
        lasers = _int(fields[2], 1, MAX_LASERS)
        if version is not None and lasers is not None:
            return HelloReply(reply_id, fields[0], version, lasers)
    elif verb in STATE_VERBS and len(fields) == 2:
        armed = _int(fields[0], 0, 1)
        mask = _int(fields[1], 0, MAX_MASK)
        if armed is not None and mask is not None:
            return StateReply(reply_id, verb, bool(armed), mask)
    elif verb in VALUE_VERBS and len(fields) == 1:
        value = _int(fields[0], *ARG_RANGES[verb])
        if value is not None:
            return ValueReply(reply_id, verb, value)
    elif verb == "STATUS" and len(fields) == 5:
        armed = _int(fields[0], 0, 1)
        mask = _int(fields[1], 0, MAX_MASK)
        wdg = _int(fields[2], *WATCHDOG_MS_RANGE)
        max_on = _int(fields[3], *MAX_ON_MS_RANGE)
        fault = fields[4]
        if None not in (armed, mask, wdg, max_on) and (fault in FAULTS or fault == _NO_FAULT):
            return StatusReply(
                reply_id, bool(armed), mask, wdg, max_on, None if fault == _NO_FAULT else fault
            )
    return None


def parse_reply(line: bytes) -> Reply | Unparsable:
    """A stripescan reply from the bytes of one line (terminator optional); never raises."""
    raw = bytes(line)
    body, why = _unframe(raw)
    if body is None:
        return Unparsable(raw, why)
    head = body.split(" ", 3)
    if len(head) >= 2 and head[1] == "ERR":
        reply_id = _int(head[0], UNATTRIBUTED_ID, MAX_COMMAND_ID)
        code = _int(head[2], 1, MAX_ERROR_CODE) if len(head) == 4 else None
        if reply_id is not None and code is not None and REASON.fullmatch(head[3]):
            return ErrorReply(reply_id, code, head[3])
        return Unparsable(raw, "malformed ERR reply")
    tokens = body.split(" ")
    reply_id = _int(tokens[0], MIN_COMMAND_ID, MAX_COMMAND_ID)
    if reply_id is None or len(tokens) < 3 or tokens[1] != "OK":
        return Unparsable(raw, "not '<id> OK ...' nor '<id> ERR ...'")
    reply = _parse_ok(reply_id, tokens[2:])
    return reply if reply is not None else Unparsable(raw, f"malformed OK {tokens[2]!r} reply")
