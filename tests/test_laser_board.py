"""The board dialects against the firmware emulator (and tiny scripted boards), over real ptys."""

from __future__ import annotations

import os
import select
import subprocess
import sys
import threading
import time
import tty
from collections.abc import Callable
from pathlib import Path

import pytest

from stripescan.drivers.boards import stripescan_protocol as sp
from stripescan.drivers.boards.board_dialects import BOARD_DIALECTS
from stripescan.drivers.boards.laser_board import (
    BoardDisconnected,
    BoardError,
    BoardHandshakeError,
    BoardRefused,
    BoardStatus,
    BoardTimeout,
    LaserBoard,
)
from stripescan.drivers.boards.serial_board import SerialLaserBoard
from stripescan.drivers.emulator.board_emulator import BoardEmulator
from tests.conftest import EMULATOR_WATCHDOG_MS, ROOT

MARGIN_S = 0.06  # scheduling slack on top of a period the board must keep
TIMEOUT_S = 0.1
WATCHDOG_MS = EMULATOR_WATCHDOG_MS  # the emulator fixture's
# For tests that count commands or inject faults: heartbeats (every 2.5 s) stay out of the way.
QUIET_WATCHDOG_MS = 10_000
DIALECTS = tuple(BOARD_DIALECTS)


def make_board(port: str, dialect: str = "stripescan", **options: object) -> SerialLaserBoard:
    return BOARD_DIALECTS.make(dialect, port, **options)


@pytest.fixture(params=DIALECTS)
def dialect(request: pytest.FixtureRequest) -> str:
    return request.param


def board_on(emu: BoardEmulator, dialect: str, **kwargs: object) -> SerialLaserBoard:
    options: dict[str, object] = {"timeout_s": TIMEOUT_S, "watchdog_ms": WATCHDOG_MS}
    options.update(kwargs)
    return make_board(emu.device, dialect=dialect, **options)


def masks(emu: BoardEmulator) -> list[tuple[int, str]]:
    return [(event.mask, event.reason) for event in emu.events()]


class ScriptedBoard:
    """A few lines of test firmware on a real pty: ``answer`` maps each received line to bytes."""

    def __init__(self, answer: Callable[[bytes], bytes]) -> None:
        self._answer = answer
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.device = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        pending = b""
        while not self._stop.is_set():
            if select.select([self._master], [], [], 0.02)[0]:
                pending += os.read(self._master, 4096)
                *lines, pending = pending.split(b"\n")
                for line in lines:
                    os.write(self._master, self._answer(line))

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        os.close(self._master)
        os.close(self._slave)


# --- handshake and configuration ---


def test_open_handshakes_configures_and_switches_off(emulator: BoardEmulator, dialect: str) -> None:
    board = board_on(emulator, dialect, max_on_ms=1500)
    assert isinstance(board, LaserBoard)
    with board:
        if dialect == "stripescan":
            assert board.firmware == "stripescan-emulator (protocol 1, 3 lasers)"
            assert [line.split("*")[0].split(" ", 1)[1] for line in emulator.commands()] == [
                "HELLO",
                "DISARM",
                f"WDG {WATCHDOG_MS}",
                "MAXON 1500",
            ]
            assert board.status() == BoardStatus(False, 0, WATCHDOG_MS, 1500, None)
        else:
            assert board.firmware == "Horus 0.2"
            assert emulator.commands() == ["\x18", "M70T1", "M70T2", "M70T3"]
            assert board.status() == BoardStatus(False, 0, None, None, None)
        assert (emulator.mask, emulator.armed) == (0, False)


def test_switching_and_the_event_log(emulator: BoardEmulator, dialect: str) -> None:
    with board_on(emulator, dialect) as board:
        board.arm()
        assert board.set_laser(1) == 2
        assert emulator.mask == 2
        assert board.set_mask(5) == 5
        assert board.set_laser(0) == 1
        status = board.status()
        assert (status.armed, status.mask) == (True, 1)
        board.all_off()
        assert emulator.mask == 0
        assert board.set_laser(2) == 4
        assert board.set_laser(-1) == 0
        assert board.status().mask == 0
    changes = [mask for mask, reason in masks(emulator) if reason == "command"]
    if dialect == "stripescan":
        assert changes == [2, 5, 1, 0, 4, 0]
    else:
        # One command per laser, off before on: never more lasers on than were asked for.
        assert changes == [2, 0, 1, 5, 1, 0, 4, 0]


def test_set_laser_never_has_two_lasers_on(emulator: BoardEmulator, dialect: str) -> None:
    with board_on(emulator, dialect) as board:
        board.arm()
        for laser in (0, 1, 2, 1, 0, 2, 0):
            assert board.set_laser(laser) == 1 << laser
    assert all(mask.bit_count() <= 1 for mask, _ in masks(emulator))


# --- retries ---


@pytest.mark.parametrize("inject", ["drop_replies", "garble_replies", "truncate_replies"])
def test_retries_survive_bad_replies(emulator: BoardEmulator, dialect: str, inject: str) -> None:
    with board_on(emulator, dialect, retries=3, watchdog_ms=QUIET_WATCHDOG_MS) as board:
        board.arm()
        sent_before = len(emulator.commands())
        getattr(emulator, inject)(3)
        assert board.set_laser(1) == 2
        assert emulator.mask == 2
        resent = len(emulator.commands()) - sent_before - (1 if dialect == "stripescan" else 3)
        if inject != "garble_replies" or dialect == "stripescan":
            # (a garbled Horus "ok" can still read "ok": nothing there to catch it)
            assert resent == 3
        assert board.status().mask == 2


def test_mixed_faults_within_the_retries(emulator: BoardEmulator, dialect: str) -> None:
    with board_on(emulator, dialect, retries=3, watchdog_ms=QUIET_WATCHDOG_MS) as board:
        board.arm()
        emulator.drop_replies(1)
        emulator.garble_replies(1)
        emulator.truncate_replies(1)
        assert board.set_mask(3) == 3
        assert emulator.mask == 3


def test_beyond_the_retries_a_clear_timeout(emulator: BoardEmulator, dialect: str) -> None:
    with board_on(emulator, dialect, retries=2, watchdog_ms=QUIET_WATCHDOG_MS) as board:
        board.arm()
        emulator.drop_replies(3)
        started = time.monotonic()
        with pytest.raises(BoardTimeout) as caught:
            board.set_laser(1)
        elapsed = time.monotonic() - started
        assert 3 * TIMEOUT_S <= elapsed <= 3 * 2 * TIMEOUT_S + MARGIN_S
        message = str(caught.value)
        assert emulator.device in message and "3 attempts" in message
        assert ("LASER 1" if dialect == "stripescan" else "M70T1") in message
        assert board.set_laser(1) == 2  # the line itself is fine


def test_stale_and_wrong_replies_are_skipped() -> None:
    """A board that precedes every reply by a stale one claiming all lasers on."""
    state = {"armed": False, "mask": 0}

    def answer(line: bytes) -> bytes:
        command = sp.parse_command(line)
        if not isinstance(command, sp.Command):
            return b""
        verb, arg = command.verb, command.arg
        if verb == "HELLO":
            reply: sp.Reply = sp.HelloReply(command.id, "scripted", 1, 3)
        elif verb in sp.VALUE_VERBS:
            reply = sp.ValueReply(command.id, verb, arg)
        else:
            if verb in ("ARM", "DISARM"):
                state["armed"] = verb == "ARM"
            if verb in ("OFF", "DISARM", "MASK"):
                state["mask"] = arg or 0
            reply = sp.StateReply(command.id, verb, state["armed"], state["mask"])
        stale = sp.StateReply((command.id - 2) % 65535 + 1, "MASK", True, 7)  # the id before
        wrong_kind = sp.StatusReply(command.id, True, 7, 500, 2000, None)
        return sp.encode_reply(stale) + sp.encode_reply(wrong_kind) + sp.encode_reply(reply)

    scripted = ScriptedBoard(answer)
    try:
        with make_board(scripted.device, timeout_s=TIMEOUT_S, retries=0) as board:
            board.arm()
            assert board.set_mask(5) == 5
    finally:
        scripted.close()


# --- refusals ---


def test_not_armed_is_refused_at_once() -> None:
    with BoardEmulator(watchdog_ms=WATCHDOG_MS) as emu, board_on(emu, "stripescan") as board:
        sent_before = len(emu.commands())
        with pytest.raises(BoardRefused) as caught:
            board.set_laser(0)
        assert (caught.value.code, caught.value.reason) == (sp.ErrorCode.NOT_ARMED, "not-armed")
        assert emu.device in str(caught.value) and "LASER 0" in str(caught.value)
        assert len(emu.commands()) == sent_before + 1  # no retry
        assert emu.mask == 0


def test_horus_board_refuses_a_laser_it_does_not_have() -> None:
    with BoardEmulator(dialect="horus", lasers=2) as emu:
        board = board_on(emu, "horus", lasers=(0, 1, 2))
        with pytest.raises(BoardRefused) as caught:
            board.open()  # switching everything off includes M70T3
        assert caught.value.code is None and caught.value.reason == "Invalid laser"
        assert "M70T3" in str(caught.value)
        assert emu.commands().count("M70T3") == 1  # no retry
        with pytest.raises(BoardError):
            board.status()  # a failed open leaves the board closed


def test_max_on_time_switches_off_and_is_reported() -> None:
    with BoardEmulator(watchdog_ms=WATCHDOG_MS) as emu:
        with board_on(emu, "stripescan", max_on_ms=300) as board:
            board.arm()
            on = time.monotonic()
            board.set_laser(2)
            time.sleep(0.3 + 2 * MARGIN_S)  # the heartbeats do not extend the on-time
            off = emu.events()[-1]
            assert (off.mask, off.reason) == (0, "max-on")
            assert on + 0.3 <= off.t_s <= on + 0.3 + MARGIN_S
            assert board.status() == BoardStatus(False, 0, WATCHDOG_MS, 300, "max-on")
            with pytest.raises(BoardRefused) as caught:
                board.set_laser(2)
            assert caught.value.code == sp.ErrorCode.MAX_ON_FAULT
            board.arm()  # clears the fault
            assert board.set_laser(2) == 4


def test_horus_heartbeat_enforces_the_max_on_time() -> None:
    with BoardEmulator(dialect="horus", watchdog_ms=WATCHDOG_MS, max_on_ms=60_000) as emu:
        with board_on(emu, "horus", max_on_ms=300) as board:
            board.arm()
            on = time.monotonic()
            board.set_laser(1)
            time.sleep(0.3 + WATCHDOG_MS / 4000 + 2 * MARGIN_S)
            off = emu.events()[-1]
            assert (off.mask, off.reason) == (0, "command")  # the host switched it off
            assert on + 0.3 <= off.t_s <= on + 0.3 + WATCHDOG_MS / 4000 + MARGIN_S
            assert board.status().mask == 0


# --- the line going away ---


def test_hang_up_then_disconnected_and_a_quiet_close(emulator: BoardEmulator, dialect: str) -> None:
    board = board_on(emulator, dialect)
    board.open()
    board.arm()
    board.set_laser(0)
    emulator.hang_up()
    with pytest.raises(BoardDisconnected) as caught:
        board.set_laser(1)
    assert emulator.device in str(caught.value)
    with pytest.raises(BoardDisconnected):
        board.status()  # and every call after
    started = time.monotonic()
    board.close()
    assert time.monotonic() - started < TIMEOUT_S
    board.close()  # idempotent
    assert masks(emulator)[-1] == (0, "hangup")


def test_a_failed_heartbeat_is_raised_by_the_next_call(
    emulator: BoardEmulator, dialect: str
) -> None:
    with board_on(emulator, dialect) as board:
        board.arm()
        board.set_laser(2)
        emulator.hang_up()
        time.sleep(2 * WATCHDOG_MS / 4000 + MARGIN_S)  # a heartbeat or two fall due
        with pytest.raises(BoardDisconnected) as caught:
            board.all_off()
        assert any("heartbeat" in note for note in caught.value.__notes__)


def test_opening_a_missing_port_is_a_disconnection(tmp_path: Path) -> None:
    with pytest.raises(BoardDisconnected) as caught:
        make_board(str(tmp_path / "ttyACM9")).open()
    assert "ttyACM9" in str(caught.value)


# --- heartbeats and the watchdog ---


def test_heartbeats_keep_a_laser_on_past_the_watchdog(
    emulator: BoardEmulator, dialect: str
) -> None:
    with board_on(emulator, dialect) as board:
        board.arm()
        board.set_laser(1)
        time.sleep(2 * WATCHDOG_MS / 1000)
        assert emulator.mask == 2
        assert masks(emulator)[-1] == (2, "command")
        board.disarm()
        sent = len(emulator.commands())
        time.sleep(3 * WATCHDOG_MS / 4000)
        assert len(emulator.commands()) == sent  # heartbeats stopped with disarm()
    assert emulator.mask == 0


HOST = """
import sys, time
from stripescan.drivers.boards.board_dialects import BOARD_DIALECTS
board = BOARD_DIALECTS.make(
    sys.argv[2], sys.argv[1], lasers=(0, 1), timeout_s=0.1, watchdog_ms=int(sys.argv[3])
)
board.open()
board.arm()
board.set_laser(1)
print("on", flush=True)
time.sleep(60)
"""


def test_watchdog_switches_off_when_the_host_is_killed(
    emulator: BoardEmulator, dialect: str
) -> None:
    host = subprocess.Popen(
        [sys.executable, "-c", HOST, emulator.device, dialect, str(WATCHDOG_MS)],
        stdout=subprocess.PIPE,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        assert host.stdout.readline() == b"on\n"
        time.sleep(2 * WATCHDOG_MS / 1000)
        assert emulator.mask == 2  # the host's heartbeats keep it on
    finally:
        host.kill()
        killed = time.monotonic()
        host.wait()
        host.stdout.close()
    time.sleep(WATCHDOG_MS / 1000 + 2 * MARGIN_S)
    *before, off = emulator.events()
    assert [(event.mask, event.reason) for event in before][-1] == (2, "command")
    assert (off.mask, off.reason) == (0, "watchdog")
    # The last heartbeat was at most a quarter period before the kill.
    watchdog_s = WATCHDOG_MS / 1000
    assert killed + 0.75 * watchdog_s - MARGIN_S <= off.t_s <= killed + watchdog_s + MARGIN_S


# --- shutdown ---


def test_exit_by_exception_leaves_everything_off(emulator: BoardEmulator, dialect: str) -> None:
    board = board_on(emulator, dialect)
    with pytest.raises(KeyError), board:
        board.arm()
        board.set_mask(3)
        assert emulator.mask == 3
        raise KeyError("the scan went wrong")
    assert (emulator.mask, emulator.armed) == (0, False)
    with pytest.raises(BoardError, match="not open"):
        board.status()
    with board:  # and it opens again
        assert board.status().mask == 0


def test_close_is_idempotent_and_unopened_calls_fail(emulator: BoardEmulator, dialect: str) -> None:
    board = board_on(emulator, dialect)
    board.close()
    with pytest.raises(BoardError, match="not open"):
        board.set_laser(0)
    board.open()
    board.open()  # a no-op when open
    board.close()
    board.close()


def test_heartbeat_thread_and_caller_together(emulator: BoardEmulator, dialect: str) -> None:
    with board_on(emulator, dialect, heartbeat_s=0.005) as board:
        board.arm()
        for n in range(60):
            assert board.set_laser(n % 3) == 1 << (n % 3)
            board.heartbeat()
        assert board.status().mask == 4
    assert all(mask.bit_count() <= 1 for mask, _ in masks(emulator))


# --- handshake failures ---


@pytest.mark.parametrize(("board_dialect", "driver_dialect"), [DIALECTS, DIALECTS[::-1]])
def test_the_wrong_dialect_fails_the_handshake(board_dialect: str, driver_dialect: str) -> None:
    with BoardEmulator(dialect=board_dialect) as emu:
        board = board_on(emu, driver_dialect, retries=1)
        with pytest.raises(BoardHandshakeError) as caught:
            board.open()
        assert emu.device in str(caught.value)


def test_too_few_lasers_fails_the_handshake() -> None:
    with BoardEmulator(lasers=2) as emu:
        with pytest.raises(BoardHandshakeError, match="2 lasers"):
            board_on(emu, "stripescan", lasers=(0, 1, 2)).open()
        with board_on(emu, "stripescan", lasers=(0, 1)) as board:
            assert board.lasers == (0, 1)


def test_another_protocol_version_fails_the_handshake() -> None:
    def answer(line: bytes) -> bytes:
        command = sp.parse_command(line)
        if isinstance(command, sp.Command) and command.verb == "HELLO":
            return sp.encode_reply(sp.HelloReply(command.id, "future-board", 2, 3))
        return b""

    scripted = ScriptedBoard(answer)
    try:
        with pytest.raises(BoardHandshakeError, match="version 2"):
            make_board(scripted.device, timeout_s=TIMEOUT_S).open()
    finally:
        scripted.close()


@pytest.mark.parametrize("dialect_name", DIALECTS)
def test_a_silent_board_times_out(dialect_name: str) -> None:
    scripted = ScriptedBoard(lambda line: b"")
    try:
        board = make_board(scripted.device, dialect=dialect_name, timeout_s=TIMEOUT_S, retries=1)
        with pytest.raises(BoardTimeout) as caught:
            board.open()
        assert scripted.device in str(caught.value)
    finally:
        scripted.close()


def test_an_old_horus_banner_is_accepted_and_grbl_is_not() -> None:
    def banner(text: bytes) -> Callable[[bytes], bytes]:
        def answer(line: bytes) -> bytes:
            if line.startswith(b"\x18"):
                return b"\r\n" + text + b"\r\n"
            return b"ok\r\n"

        return answer

    old = ScriptedBoard(banner(b"Horus 0.1 ['$' for help]"))
    grbl = ScriptedBoard(banner(b"Grbl 0.9j ['$' for help]"))
    try:
        with make_board(old.device, dialect="horus", timeout_s=TIMEOUT_S) as board:
            assert board.firmware == "Horus 0.1"
        with pytest.raises(BoardHandshakeError, match="Grbl"):
            make_board(grbl.device, dialect="horus", timeout_s=TIMEOUT_S).open()
    finally:
        old.close()
        grbl.close()


# --- arguments ---


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"dialect": "grbl"}, "stripescan, horus"),
        ({"lasers": ()}, "at least one"),
        ({"lasers": (0, 0)}, "distinct"),
        ({"lasers": (8,)}, "0..7"),
        ({"lasers": (True,)}, "0..7"),
        ({"baudrate": 0}, "baudrate"),
        ({"timeout_s": 0}, "timeout_s"),
        ({"timeout_s": float("nan")}, "timeout_s"),
        ({"retries": -1}, "retries"),
        ({"watchdog_ms": 10}, "watchdog_ms"),
        ({"max_on_ms": 0}, "max_on_ms"),
        ({"heartbeat_s": 0.5}, "heartbeat_s"),
        ({"heartbeat_s": 0.0}, "heartbeat_s"),
    ],
)
def test_bad_constructor_arguments(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_board("/dev/null", **kwargs)


def test_bad_port_argument() -> None:
    with pytest.raises(ValueError, match="port"):
        make_board("")


def test_lasers_outside_the_configuration_are_value_errors() -> None:
    board = make_board("/dev/null", lasers=(0, 2))
    for laser in (1, 3, -2, True):
        with pytest.raises(ValueError, match=r"\(0, 2\)"):
            board.set_laser(laser)
    for mask in (2, 8, -1):
        with pytest.raises(ValueError, match=r"\(0, 2\)"):
            board.set_mask(mask)
