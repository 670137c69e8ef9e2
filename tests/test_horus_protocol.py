"""Encoding and parsing of the Horus dialect's lines: fixed examples, round trips, fuzzing."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stripescan.drivers.boards import horus_protocol as hp
from stripescan.drivers.boards.board_lines import Unparsable

# Error texts: printable ASCII but '*', no space at either end (REASON in board_lines).
reasons = st.text(
    st.characters(min_codepoint=0x20, max_codepoint=0x7E, exclude_characters="*"),
    min_size=1,
    max_size=48,
).filter(lambda text: text == text.strip())


def test_horus_commands_number_lasers_from_one() -> None:
    assert hp.encode_horus_command(hp.HorusLaserCommand(0, True)) == b"M71T1\r\n"
    assert hp.encode_horus_command(hp.HorusLaserCommand(1, False)) == b"M70T2\r\n"
    assert hp.parse_horus_command(b"M71T1\r\n") == hp.HorusLaserCommand(0, True)
    assert hp.parse_horus_command(b"m70 t3\n") == hp.HorusLaserCommand(2, False)  # grbl style
    assert hp.parse_horus_command(b"M71T0\r\n") is None
    assert hp.parse_horus_command(b"M72T1\r\n") is None
    assert hp.parse_horus_command(b"G1X10\r\n") is None


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        (b"ok\r\n", hp.HorusOk()),
        (b"ok\n", hp.HorusOk()),
        (b"error\r\n", hp.HorusError()),
        (b"error: Unsupported statement\r\n", hp.HorusError(text="Unsupported statement")),
        (b"error:20\r\n", hp.HorusError(code=20)),
        (b"Horus 0.2 ['$' for help]\r\n", hp.HorusBanner("Horus", "0.2")),
        (b"Horus 0.1 ['$' for help]\r\n", hp.HorusBanner("Horus", "0.1")),
        (b"Grbl 0.9j ['$' for help]\r\n", hp.HorusBanner("Grbl", "0.9j")),
    ],
)
def test_horus_replies(line: bytes, expected: object) -> None:
    assert hp.parse_horus_reply(line) == expected


@pytest.mark.parametrize("line", [b"", b"\r\n", b"o\r\n", b"okay\r\n", b"OK\r\n", b"ok\x00\r\n"])
def test_horus_non_replies(line: bytes) -> None:
    assert isinstance(hp.parse_horus_reply(line), Unparsable)


horus_replies = st.one_of(
    st.just(hp.HorusOk()),
    st.builds(hp.HorusError, st.none(), reasons.filter(lambda t: not t.isdigit())),
    st.builds(hp.HorusError, st.integers(1, 999)),
    st.just(hp.HorusError()),
    st.builds(hp.HorusBanner, st.just("Horus"), st.sampled_from(hp.HORUS_VERSIONS)),
)


@settings(max_examples=200, deadline=None)
@given(horus_replies)
def test_horus_replies_round_trip(reply: hp.HorusReply) -> None:
    assert hp.parse_horus_reply(hp.encode_horus_reply(reply)) == reply


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 998), st.booleans())
def test_horus_commands_round_trip(laser: int, on: bool) -> None:
    command = hp.HorusLaserCommand(laser, on)
    assert hp.parse_horus_command(hp.encode_horus_command(command)) == command


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=60))
def test_horus_parsers_never_raise(line: bytes) -> None:
    reply = hp.parse_horus_reply(line)
    assert isinstance(reply, hp.HorusOk | hp.HorusError | hp.HorusBanner | Unparsable)
    command = hp.parse_horus_command(line)
    assert command is None or isinstance(command, hp.HorusLaserCommand)
