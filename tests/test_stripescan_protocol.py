"""Encoding and parsing of our dialect's lines: fixed examples, round trips, and fuzzing."""

from __future__ import annotations

import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stripescan.drivers.boards import stripescan_protocol as sp
from tests.conftest import ROOT

DOC = ROOT / "docs" / "protocol.md"

# --- strategies ---

ids = st.integers(sp.MIN_COMMAND_ID, sp.MAX_COMMAND_ID)
masks = st.integers(0, sp.MAX_MASK)


@st.composite
def commands(draw: st.DrawFn) -> sp.Command:
    verb = draw(st.sampled_from(sp.NO_ARG_VERBS + tuple(sp.ARG_RANGES)))
    arg = draw(st.integers(*sp.ARG_RANGES[verb])) if verb in sp.ARG_RANGES else None
    return sp.Command(draw(ids), verb, arg)


names = st.text(
    st.sampled_from("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._-"),
    min_size=1,
    max_size=32,
)
reasons = st.text(
    st.characters(min_codepoint=0x20, max_codepoint=0x7E, exclude_characters="*"),
    min_size=1,
    max_size=48,
).filter(lambda text: text == text.strip())
replies = st.one_of(
    st.builds(sp.HelloReply, ids, names, st.integers(1, 999), st.integers(1, sp.MAX_LASERS)),
    st.builds(sp.StateReply, ids, st.sampled_from(sp.STATE_VERBS), st.booleans(), masks),
    st.sampled_from(sp.VALUE_VERBS).flatmap(
        lambda verb: st.builds(sp.ValueReply, ids, st.just(verb), st.integers(*sp.ARG_RANGES[verb]))
    ),
    st.builds(
        sp.StatusReply,
        ids,
        st.booleans(),
        masks,
        st.integers(*sp.WATCHDOG_MS_RANGE),
        st.integers(*sp.MAX_ON_MS_RANGE),
        st.sampled_from((None, *sp.FAULTS)),
    ),
    st.builds(sp.ErrorReply, st.integers(0, sp.MAX_COMMAND_ID), st.integers(1, 999), reasons),
)


def mutate_once(data: st.DataObject, line: bytes) -> bytes:
    """``line`` with one byte changed, one byte inserted, or cut short (terminator included)."""
    kind = data.draw(st.sampled_from(("flip", "insert", "truncate") if line else ("insert",)))
    if kind == "truncate":
        return line[: data.draw(st.integers(0, len(line) - 1))]
    if kind == "insert":
        at = data.draw(st.integers(0, len(line)))
        return line[:at] + bytes([data.draw(st.integers(0, 255))]) + line[at:]
    at = data.draw(st.integers(0, len(line) - 1))
    return line[:at] + bytes([line[at] ^ data.draw(st.integers(1, 255))]) + line[at + 1 :]


def canonical(line: bytes) -> bytes:
    """``line`` as the encoder would write it, if it is a valid line at all."""
    return line.removesuffix(b"\n").removesuffix(b"\r") + b"\n"


# --- checksum and framing ---


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        # The two sentences NMEA 0183 introductions use as checksum examples.
        (b"GPGLL,4916.45,N,12311.12,W,225444,A,", 0x1D),
        (b"GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", 0x47),
        (b"7 LASER 1", 0x4F),  # the worked example of docs/protocol.md
        (b"", 0),
    ],
)
def test_checksum_is_the_nmea_xor(body: bytes, expected: int) -> None:
    assert sp.checksum(body) == expected


def test_encoded_lines_have_the_documented_form() -> None:
    assert sp.encode_command(sp.Command(7, "LASER", 1)) == b"7 LASER 1*4F\n"
    assert sp.encode_command(sp.Command(1, "HELLO")) == b"1 HELLO*53\n"
    assert sp.encode_reply(sp.StateReply(7, "LASER", True, 2)) == b"7 OK LASER 1 2*79\n"
    assert sp.encode_reply(sp.StatusReply(13, False, 0, 500, 2000, "watchdog")) == (
        b"13 OK STATUS 0 0 500 2000 watchdog*00\n"
    )


def test_doc_example_lines_are_valid_and_canonical() -> None:
    text = DOC.read_text(encoding="utf-8")
    hosts = re.findall(r"^H: (.+)$", text, flags=re.MULTILINE)
    boards = re.findall(r"^B: (.+)$", text, flags=re.MULTILINE)
    assert len(hosts) == len(boards) >= 15
    bad_checksum = 0
    for line in hosts:
        command = sp.parse_command(line.encode())
        if isinstance(command, sp.CommandError):
            # The doc shows some refused lines on purpose; those are canonical but refused.
            bad_checksum += command.code == sp.ErrorCode.CHECKSUM
            continue
        assert sp.encode_command(command) == line.encode() + b"\n"
    assert bad_checksum == 1
    for line in boards:
        reply = sp.parse_reply(line.encode())
        assert not isinstance(reply, sp.Unparsable), (line, reply)
        assert sp.encode_reply(reply) == line.encode() + b"\n"


# --- round trips ---


@settings(max_examples=300, deadline=None)
@given(commands())
def test_every_command_round_trips(command: sp.Command) -> None:
    assert sp.parse_command(sp.encode_command(command)) == command


@settings(max_examples=300, deadline=None)
@given(replies)
def test_every_reply_round_trips(reply: sp.Reply) -> None:
    line = sp.encode_reply(reply)
    assert line.endswith(b"\n") and len(line) - 1 <= sp.MAX_LINE_BYTES
    assert sp.parse_reply(line) == reply
    assert sp.parse_reply(line[:-1] + b"\r\n") == reply  # "\r\n" is accepted too


# --- fuzzing the reply parser ---


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=120))
def test_random_bytes_never_raise_and_never_invent(line: bytes) -> None:
    reply = sp.parse_reply(line)
    if not isinstance(reply, sp.Unparsable):
        # Whatever parses is literally the canonical encoding of what was reported.
        assert sp.encode_reply(reply) == canonical(line)


@settings(max_examples=500, deadline=None)
@given(st.data())
def test_one_corrupted_byte_is_always_caught(data: st.DataObject) -> None:
    reply = data.draw(replies)
    mutated = mutate_once(data, sp.encode_reply(reply))
    parsed = sp.parse_reply(mutated)
    # Either refused, or only the terminator was lost (or "\r" inserted before it).
    assert isinstance(parsed, sp.Unparsable) or parsed == reply


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_many_corrupted_bytes_give_nothing_or_what_is_literally_there(
    data: st.DataObject,
) -> None:
    # XOR cannot catch every multi-byte error (two equal bytes inserted cancel out); what the
    # parser guarantees then is that it reports only what the line itself validly says.
    line = sp.encode_reply(data.draw(replies))
    for _ in range(data.draw(st.integers(2, 6))):
        line = mutate_once(data, line)
    parsed = sp.parse_reply(line)
    if not isinstance(parsed, sp.Unparsable):
        assert sp.encode_reply(parsed) == canonical(line)


@pytest.mark.parametrize(
    ("body", "why"),
    [
        ("07 OK LASER 1 2", "leading zero in the id"),
        ("7 OK LASER 1 02", "leading zero in the mask"),
        ("7 OK LASER  1 2", "double space"),
        ("7 OK LASER 1 2 ", "trailing space"),
        ("0 OK LASER 1 2", "OK with the unattributed id"),
        ("7 OK LASER 2 2", "armed is neither 0 nor 1"),
        ("7 OK LASER 1 256", "mask beyond 8 lasers"),
        ("7 OK LASER 1", "field missing"),
        ("7 OK LASER 1 2 3", "field too many"),
        ("7 OK WDG 19", "watchdog period out of range"),
        ("7 OK HELLO board 1 9", "more lasers than the protocol allows"),
        ("7 OK STATUS 1 0 500 2000 on-fire", "unknown fault"),
        ("7 OK FIRE 1 2", "unknown verb"),
        ("7 ok LASER 1 2", "lower-case OK"),
        ("7 ERR 3", "ERR without a reason"),
        ("7 ERR 03 not-armed", "leading zero in the code"),
        ("-1 OK PING 1 0", "negative id"),
    ],
)
def test_bodies_the_grammar_refuses(body: str, why: str) -> None:
    # Framed with a correct checksum, so that the grammar alone must refuse them.
    assert isinstance(sp.parse_reply(sp.frame(body)), sp.Unparsable), why


@pytest.mark.parametrize(
    ("line", "why"),
    [
        (b"7 OK ARM 1 0*6c\n", "lower-case checksum"),
        (b"7 OK ARM 1 0*6D\n", "wrong checksum"),
        (b"7 OK ARM 1 0*6C \n", "trailing space after the checksum"),
        (b"7 OK ARM 1 0*6C\n\n", "two terminators"),
        (b"7 OK ARM 1 0\n", "no checksum"),
        (b"7 OK ARM 1 0**6C\n", "two stars"),
        (b"7 OK ARM 1 0*6\n", "one hex digit"),
        (b"7 OK ARM\t1 0*6C\n", "a control character"),
    ],
)
def test_framings_refused(line: bytes, why: str) -> None:
    assert sp.encode_reply(sp.StateReply(7, "ARM", True, 0)) == b"7 OK ARM 1 0*6C\n"
    assert isinstance(sp.parse_reply(line), sp.Unparsable), why


# --- the board's reading of commands ---


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        (b"5 LASER 1*4D\n", sp.Command(5, "LASER", 1)),
        (b"5 LASER 1*4D\r\n", sp.Command(5, "LASER", 1)),
        (b"5 LASER 1*4E\n", sp.CommandError(0, sp.ErrorCode.CHECKSUM)),
        (sp.frame("5 LASER"), sp.CommandError(5, sp.ErrorCode.BAD_ARGUMENT, "LASER")),
        (sp.frame("5 LASER 256"), sp.CommandError(5, sp.ErrorCode.BAD_ARGUMENT, "LASER")),
        (sp.frame("5 WDG 19"), sp.CommandError(5, sp.ErrorCode.BAD_ARGUMENT, "WDG")),
        (sp.frame("5 PING 1"), sp.CommandError(5, sp.ErrorCode.BAD_ARGUMENT, "PING")),
        (sp.frame("5 FIRE"), sp.CommandError(5, sp.ErrorCode.UNKNOWN_COMMAND)),
        (sp.frame("5  PING"), sp.CommandError(5, sp.ErrorCode.SYNTAX)),
        (sp.frame("0 PING"), sp.CommandError(0, sp.ErrorCode.SYNTAX)),
        (sp.frame("65536 PING"), sp.CommandError(0, sp.ErrorCode.SYNTAX)),
        (sp.frame("5 " + "X" * 80), sp.CommandError(0, sp.ErrorCode.LINE_TOO_LONG)),
    ],
)
def test_command_parsing(line: bytes, expected: object) -> None:
    assert sp.parse_command(line) == expected


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=120))
def test_command_parser_never_raises(line: bytes) -> None:
    parsed = sp.parse_command(line)
    if isinstance(parsed, sp.Command):
        assert sp.encode_command(parsed) == canonical(line)


@pytest.mark.parametrize(
    "bad",
    [
        sp.Command(0, "PING"),
        sp.Command(65536, "PING"),
        sp.Command(1, "PING", 3),
        sp.Command(1, "LASER"),
        sp.Command(1, "LASER", True),
        sp.Command(1, "MASK", 256),
        sp.Command(1, "WDG", 10),
        sp.Command(1, "FIRE"),
    ],
)
def test_unencodable_commands_raise_value_error(bad: sp.Command) -> None:
    with pytest.raises(ValueError):
        sp.encode_command(bad)


@pytest.mark.parametrize(
    "bad",
    [
        sp.HelloReply(1, "has space", 1, 3),
        sp.HelloReply(1, "board", 1, 9),
        sp.StateReply(0, "ARM", True, 0),
        sp.StateReply(1, "STATUS", True, 0),
        sp.StatusReply(1, True, 0, 500, 2000, "fire"),
        sp.ErrorReply(1, 3, "has*star"),
        sp.ErrorReply(1, 0, "zero"),
    ],
)
def test_unencodable_replies_raise_value_error(bad: sp.Reply) -> None:
    with pytest.raises(ValueError):
        sp.encode_reply(bad)
