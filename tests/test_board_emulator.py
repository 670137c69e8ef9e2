"""The firmware emulator, driven by raw lines over its real pseudo-terminal."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial

from stripescan.drivers.boards import horus_protocol as hp
from stripescan.drivers.boards import stripescan_protocol as sp
from stripescan.drivers.emulator.board_emulator import BoardEmulator, LaserEvent, read_event_log
from tests.conftest import ROOT

MARGIN_S = 0.06  # scheduling slack allowed on top of a period the board must keep


def open_line(emu: BoardEmulator) -> serial.Serial:
    return serial.serial_for_url(emu.device, baudrate=115200, timeout=0.5)


def ask(line: serial.Serial, body: str) -> str:
    """Send ``body`` framed as a command; the reply's body ("" if none came)."""
    line.write(sp.frame(body))
    reply = line.readline()
    assert reply.endswith(b"\n"), reply
    parsed = sp.parse_reply(reply)
    assert not isinstance(parsed, sp.Unparsable), reply
    return reply[:-4].decode()


def laser_events(emu: BoardEmulator) -> list[tuple[int, str]]:
    return [(event.mask, event.reason) for event in emu.events()]


# --- lifecycle ---


def test_powers_up_off_and_disarmed_on_a_real_pty() -> None:
    emu = BoardEmulator()
    with pytest.raises(RuntimeError):
        emu.device  # noqa: B018 (the property raises before start)
    device = emu.start()
    try:
        assert device == emu.device and re.fullmatch(r"/dev/pts/\d+", device)
        fd = os.open(device, os.O_RDWR | os.O_NOCTTY)
        assert os.isatty(fd)
        os.close(fd)
        assert (emu.mask, emu.armed, emu.fault) == (0, False, None)
        assert laser_events(emu) == [(0, "start")]
        with pytest.raises(RuntimeError):
            emu.start()
    finally:
        emu.stop()
    assert laser_events(emu) == [(0, "start"), (0, "stop")]
    assert not os.path.exists(device)
    emu.stop()  # idempotent
    assert len(emu.events()) == 2


def test_doc_example_session_replays_byte_for_byte() -> None:
    """docs/protocol.md's example, sent line by line: the replies must match exactly."""
    text = (ROOT / "docs" / "protocol.md").read_text(encoding="utf-8")
    session = text[text.index("### Example session") :]
    steps = re.findall(r"^(H: |B: |\.\. )(.*)$", session, flags=re.MULTILINE)
    assert len(steps) > 30 and [kind for kind, _ in steps].count(".. ") == 1
    with BoardEmulator(watchdog_ms=2000) as emu, open_line(emu) as line:
        for kind, content in steps:
            if kind == "H: ":
                line.write(content.encode() + b"\n")
            elif kind == "B: ":
                assert line.readline() == content.encode() + b"\n"
            else:
                time.sleep(0.5 + MARGIN_S)  # the example sets WDG 500 first


def test_blank_lines_are_ignored_and_crlf_accepted(emulator: BoardEmulator) -> None:
    with open_line(emulator) as line:
        line.write(b"\n\r\n" + sp.frame("1 HELLO")[:-1] + b"\r\n")
        assert line.readline() == sp.frame("1 OK HELLO stripescan-emulator 1 3")
        line.timeout = 0.1
        assert line.readline() == b""  # nothing for the blank lines
    assert emulator.commands() == ["1 HELLO*53"]


def test_too_long_a_line_is_refused_and_the_next_one_served(emulator: BoardEmulator) -> None:
    with open_line(emulator) as line:
        line.write(b"9" * 300 + b"\n")
        assert line.readline() == sp.frame("0 ERR 8 line-too-long")
        assert ask(line, "2 PING") == "2 OK PING 0 0"


def test_refusals_change_nothing(emulator: BoardEmulator) -> None:
    with open_line(emulator) as line:
        assert ask(line, "1 LASER 0") == "1 ERR 3 not-armed"
        assert ask(line, "2 MASK 1") == "2 ERR 3 not-armed"
        assert ask(line, "3 MASK 0") == "3 OK MASK 0 0"  # off is always allowed
        assert ask(line, "4 ARM") == "4 OK ARM 1 0"
        assert ask(line, "5 LASER 3") == "5 ERR 4 laser-out-of-range"
        assert ask(line, "6 MASK 8") == "6 ERR 4 laser-out-of-range"
        assert ask(line, "7 WDG 70000") == "7 ERR 2 bad-argument"
        assert ask(line, "8 MASK 6") == "8 OK MASK 1 6"
        assert ask(line, "9 LASER 0") == "9 OK LASER 1 1"
        assert ask(line, "10 LASER 0") == "10 OK LASER 1 1"  # idempotent: no new event
        assert ask(line, "11 DISARM") == "11 OK DISARM 0 0"
    assert laser_events(emulator) == [
        (0, "start"),
        (6, "command"),
        (1, "command"),
        (0, "command"),
    ]


# --- watchdog and maximum on-time ---


def test_watchdog_switches_off_and_latches_a_fault(emulator: BoardEmulator) -> None:
    with open_line(emulator) as line:
        assert ask(line, "1 ARM") == "1 OK ARM 1 0"
        sent = time.monotonic()
        assert ask(line, "2 LASER 2") == "2 OK LASER 1 4"
        answered = time.monotonic()
        time.sleep(0.2 + 2 * MARGIN_S)
        off = emulator.events()[-1]
        assert (off.mask, off.reason) == (0, "watchdog")
        assert sent + 0.2 <= off.t_s <= answered + 0.2 + MARGIN_S
        assert (emulator.armed, emulator.fault) == (False, "watchdog")
        assert ask(line, "3 STATUS") == "3 OK STATUS 0 0 200 2000 watchdog"
        assert ask(line, "4 LASER 2") == "4 ERR 7 watchdog-fault"
        assert ask(line, "5 ARM") == "5 OK ARM 1 0"
        assert ask(line, "6 STATUS") == "6 OK STATUS 1 0 200 2000 none"


def test_garbage_does_not_feed_the_watchdog(emulator: BoardEmulator) -> None:
    with open_line(emulator) as line:
        ask(line, "1 ARM")
        ask(line, "2 LASER 0")
        for _ in range(8):  # 0.4 s of noise, twice the watchdog period
            line.write(b"2 LASER 0*00\n" + sp.frame("3 FIRE"))
            time.sleep(0.05)
    assert laser_events(emulator)[-1] == (0, "watchdog")


def test_watchdog_trips_while_armed_even_with_everything_off(emulator: BoardEmulator) -> None:
    with open_line(emulator) as line:
        ask(line, "1 ARM")
        time.sleep(0.2 + 2 * MARGIN_S)
        assert ask(line, "2 STATUS") == "2 OK STATUS 0 0 200 2000 watchdog"
    assert laser_events(emulator) == [(0, "start")]  # no change of mask, so no event


def test_max_on_time_is_not_extended_by_repeating_the_command() -> None:
    with BoardEmulator(watchdog_ms=1000, max_on_ms=300) as emu, open_line(emu) as line:
        ask(line, "1 ARM")
        sent = time.monotonic()
        ask(line, "2 LASER 1")
        for n in range(3, 10):  # keeps the watchdog fed and re-asserts the same laser
            time.sleep(0.05)
            ask(line, f"{n} LASER 1")
        time.sleep(0.1 + MARGIN_S)
        off = emu.events()[-1]
        assert (off.mask, off.reason) == (0, "max-on")
        assert sent + 0.3 <= off.t_s <= sent + 0.3 + MARGIN_S
        assert ask(line, "20 STATUS") == "20 OK STATUS 0 0 1000 300 max-on"
        assert ask(line, "21 MASK 1") == "21 ERR 6 max-on-fault"


def test_switching_off_restarts_the_on_time() -> None:
    with BoardEmulator(watchdog_ms=1000, max_on_ms=300) as emu, open_line(emu) as line:
        ask(line, "1 ARM")
        ask(line, "2 LASER 0")
        time.sleep(0.2)
        ask(line, "3 OFF")
        ask(line, "4 LASER 0")
        time.sleep(0.2)  # 0.4 s since the first switch-on, 0.2 s since the second
        assert emu.mask == 1
    assert [reason for _, reason in laser_events(emu)] == ["start"] + ["command"] * 3 + ["stop"]


# --- hosts that come, go and die ---


def test_a_host_may_open_late_close_and_reopen(emulator: BoardEmulator) -> None:
    time.sleep(0.05)
    with open_line(emulator) as line:
        assert ask(line, "1 ARM") == "1 OK ARM 1 0"
    with open_line(emulator) as line:
        assert ask(line, "2 STATUS").startswith("2 OK STATUS 1 ")


def test_survives_a_host_killed_mid_command(emulator: BoardEmulator) -> None:
    script = (
        "import os, signal, sys, serial\n"
        "line = serial.serial_for_url(sys.argv[1], baudrate=115200)\n"
        "line.write(b'5 LAS')\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    host = subprocess.run([sys.executable, "-c", script, emulator.device], timeout=20)
    assert host.returncode == -9
    with open_line(emulator) as line:
        line.write(b"\n")  # what a host sends first: ends the dead host's partial line
        assert line.readline() == sp.frame("0 ERR 5 checksum")
        assert ask(line, "1 HELLO") == "1 OK HELLO stripescan-emulator 1 3"
    assert emulator.commands() == ["5 LAS", "1 HELLO*53"]


def test_hang_up_drops_the_line(emulator: BoardEmulator) -> None:
    with open_line(emulator) as line:
        ask(line, "1 ARM")
        ask(line, "2 LASER 1")
        emulator.hang_up()
        with pytest.raises(serial.SerialException):
            line.read(1)
        with pytest.raises(serial.SerialException):
            line.write(b"x")
    assert laser_events(emulator) == [(0, "start"), (2, "command"), (0, "hangup")]
    assert (emulator.mask, emulator.armed) == (0, False)
    emulator.stop()
    assert laser_events(emulator)[-1] == (0, "hangup")


# --- fault injection ---


def test_injected_faults_hit_only_the_replies(emulator: BoardEmulator) -> None:
    with open_line(emulator) as line:
        line.timeout = 0.15
        emulator.drop_replies(1)
        line.write(sp.frame("1 ARM"))
        assert line.readline() == b""
        assert emulator.armed  # executed all the same
        emulator.truncate_replies(2)
        for n in (2, 3):
            line.write(sp.frame(f"{n} PING"))
            cut = line.readline()
            assert not cut.endswith(b"\n") and sp.frame(f"{n} OK PING 1 0").startswith(cut)
        emulator.garble_replies(6)
        for n in range(4, 10):
            line.write(sp.frame(f"{n} LASER 1"))
            time.sleep(0.02)
            garbled = line.read(line.in_waiting)
            assert garbled.endswith(b"\n")
            assert garbled != sp.frame(f"{n} OK LASER 1 2")
            assert all(isinstance(sp.parse_reply(part), sp.Unparsable) for part in garbled.split())
        assert ask(line, "10 LASER 1") == "10 OK LASER 1 2"
    assert emulator.mask == 2


def test_injection_counts_must_be_non_negative(emulator: BoardEmulator) -> None:
    for inject in (emulator.drop_replies, emulator.garble_replies, emulator.truncate_replies):
        with pytest.raises(ValueError):
            inject(-1)


# --- the event log file ---


def test_event_log_file_matches_the_events(tmp_path: Path) -> None:
    log = tmp_path / "lasers.csv"
    with BoardEmulator(watchdog_ms=200, log_path=log) as emu, open_line(emu) as line:
        ask(line, "1 ARM")
        ask(line, "2 LASER 0")
        assert read_event_log(log) == [
            LaserEvent(round(event.t_s, 6), event.mask, event.reason) for event in emu.events()
        ]  # already on disk while the board runs
        time.sleep(0.2 + 2 * MARGIN_S)
    assert log.read_text().splitlines()[0] == "t_s,mask,reason"
    assert [(event.mask, event.reason) for event in read_event_log(log)] == [
        (0, "start"),
        (1, "command"),
        (0, "watchdog"),
        (0, "stop"),
    ]


def test_event_log_reader_skips_a_torn_row_and_refuses_other_files(tmp_path: Path) -> None:
    torn = tmp_path / "torn.csv"
    torn.write_text("t_s,mask,reason\n1.000000,0,start\n2.000000,1,comm")
    assert read_event_log(torn) == [LaserEvent(1.0, 0, "start")]
    other = tmp_path / "other.csv"
    other.write_text("seq,sweep\n1,2\n")
    with pytest.raises(ValueError):
        read_event_log(other)


def test_a_second_run_appends_to_the_event_log(tmp_path: Path) -> None:
    """As emulate-board --log says: a log already there is appended to (its torn last row
    dropped), and a file that is no event log is refused and left as it was."""
    log = tmp_path / "lasers.csv"
    log.write_text("t_s,mask,reason\n1.000000,0,start\n2.000000,1,comm")
    with BoardEmulator(log_path=log):
        pass
    events = read_event_log(log)
    assert events[0] == LaserEvent(1.0, 0, "start") and len(events) == 3
    assert [event.reason for event in events[1:]] == ["start", "stop"]
    other = tmp_path / "other.csv"
    other.write_text("seq,sweep\n1,2\n")
    with pytest.raises(ValueError, match="not an event log"):
        BoardEmulator(log_path=other).start()
    assert other.read_text() == "seq,sweep\n1,2\n"


# --- horus dialect ---


@pytest.mark.parametrize("dialect", ["horus"])
def test_horus_banner_after_ctrl_x(emulator: BoardEmulator) -> None:
    with open_line(emulator) as line:
        line.write(hp.HORUS_RESET)
        assert line.readline() == b"\r\n"
        assert line.readline() == b"Horus 0.2 ['$' for help]\r\n"
        line.timeout = 0.1
        assert line.readline() == b""  # the reset swallowed the "\r\n" that came with it
    assert emulator.commands() == ["\x18"]


@pytest.mark.parametrize("dialect", ["horus"])
def test_horus_lasers_and_errors(emulator: BoardEmulator) -> None:
    with open_line(emulator) as line:
        exchanges = [
            (b"M71T1\r\n", b"ok\r\n", 1),
            (b"M71T3\r\n", b"ok\r\n", 5),
            (b"M71T3\r\n", b"ok\r\n", 5),
            (b"M70T1\r\n", b"ok\r\n", 4),
            (b"M71T4\r\n", b"error: Invalid laser\r\n", 4),
            (b"G1X10\r\n", b"error: Unsupported statement\r\n", 4),
            (b"\r\n", b"ok\r\n", 4),
            (b"\x18", b"\r\n", 0),
        ]
        for sent, expected, mask in exchanges:
            line.write(sent)
            assert line.readline() == expected
            assert emulator.mask == mask
    assert laser_events(emulator) == [
        (0, "start"),
        (1, "command"),
        (5, "command"),
        (4, "command"),
        (0, "reset"),
    ]


@pytest.mark.parametrize("dialect", ["horus"])
def test_horus_watchdog_is_fed_by_any_line(emulator: BoardEmulator) -> None:
    with open_line(emulator) as line:
        line.write(b"M71T2\r\n")
        line.readline()
        for _ in range(8):  # 0.4 s, twice the watchdog period
            time.sleep(0.05)
            line.write(b"$\r\n")  # even a line the board does not understand
            line.readline()
        assert emulator.mask == 2
        fed = time.monotonic()
        time.sleep(0.2 + 2 * MARGIN_S)
    off = emulator.events()[-1]
    assert (off.mask, off.reason) == (0, "watchdog")
    assert fed + 0.2 - 0.05 <= off.t_s <= fed + 0.2 + MARGIN_S


def test_horus_max_on_time() -> None:
    with BoardEmulator(dialect="horus", watchdog_ms=1000, max_on_ms=200) as emu:
        with open_line(emu) as line:
            line.write(b"M71T1\r\n")
            line.readline()
            time.sleep(0.2 + 2 * MARGIN_S)
            assert laser_events(emu)[-1] == (0, "max-on")
            line.write(b"M71T1\r\n")  # no latched fault in this dialect: on again
            assert line.readline() == b"ok\r\n"
            assert emu.mask == 1


# --- arguments ---


@pytest.mark.parametrize(
    "kwargs",
    [
        {"dialect": "grbl"},
        {"lasers": 0},
        {"lasers": 9},
        {"lasers": True},
        {"watchdog_ms": 5},
        {"max_on_ms": 10_000_000},
        {"name": "has space"},
        {"name": ""},
    ],
)
def test_bad_arguments_raise_value_error(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        BoardEmulator(**kwargs)
