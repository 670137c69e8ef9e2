"""A board dialect written as a user would add one, to show that it takes one module and one
table line: ``ON n`` / ``OFF n`` lines answered ``OK``, with a firmware for the emulator."""

from __future__ import annotations

import time

from stripescan.drivers.boards.laser_board import BoardStatus, BoardTimeout
from stripescan.drivers.boards.serial_board import SerialLaserBoard
from stripescan.drivers.emulator.board_firmware import BoardFirmware


class ToyBoard(SerialLaserBoard):
    """``ON n`` and ``OFF n``, each answered ``OK``; no arming, no status, no ids."""

    def __init__(self, port: str, *, greeting: str = "TOY", **options: object) -> None:
        super().__init__(port, **options)
        self.greeting = greeting

    def _handshake(self) -> None:
        self.firmware = self.greeting
        self._all_off()

    def _shutdown(self) -> None:
        self._all_off()

    def _arm(self) -> None:
        pass

    def _disarm(self) -> None:
        self._all_off()

    def _set_laser(self, laser: int) -> int:
        return self._set_mask(1 << laser)

    def _set_mask(self, mask: int) -> int:
        for laser in self.lasers:
            self._send(f"{'ON' if mask >> laser & 1 else 'OFF'} {laser}")
        self._mask = mask
        return mask

    def _all_off(self) -> None:
        self._set_mask(0)

    def _status(self) -> BoardStatus:
        return BoardStatus(self._armed, self._mask, None, None, None)

    def _heartbeat(self) -> None:
        self._set_mask(self._mask)

    def _send(self, line: str) -> None:
        for _ in range(1 + self._retries):
            self._flush_input(line)
            self._write(f"{line}\n".encode(), line)
            if self._read_line(time.monotonic() + self._timeout_s, line) == b"OK\n":
                return
        raise BoardTimeout(f"{self.port}: {line}: no OK")


class ToyFirmware(BoardFirmware):
    """The toy dialect's firmware: lasers off when no line comes for the watchdog period."""

    def __init__(self, **arguments: object) -> None:
        super().__init__(**arguments)
        self._rx = bytearray()

    def watched(self) -> bool:
        return self.mask != 0

    def receive(self, data: bytes, now: float) -> None:
        self._rx += data
        while b"\n" in self._rx:
            line, _, rest = bytes(self._rx).partition(b"\n")
            self._rx = bytearray(rest)
            self.last_heard = now
            self.commands.append(line.decode())
            verb, laser = line.decode().split()
            bit = 1 << int(laser)
            self.set_mask(self.mask | bit if verb == "ON" else self.mask & ~bit, "command", now)
            self.reply(b"OK\n")
