"""The firmware of a board with the Horus/Ciclop firmware (grbl based), for the emulator: the
banner at power-up and after Ctrl-X, ``M71Tn`` / ``M70Tn``, ``ok`` / ``error``; plus, unlike a
stock board, a watchdog (lasers off when no line at all arrives for the period while any is on)
and a maximum on-time, as modified firmware would have."""

from __future__ import annotations

from stripescan.drivers.boards import horus_protocol as hp
from stripescan.drivers.boards.board_lines import MAX_LINE_BYTES
from stripescan.drivers.emulator.board_firmware import BoardFirmware

VERSION = "0.2"
_RESET = 0x18  # Ctrl-X


class HorusFirmware(BoardFirmware):
    """The Horus firmware; see :class:`BoardFirmware` for the arguments."""

    def __init__(self, **arguments: object) -> None:
        super().__init__(**arguments)
        self._rx = bytearray()
        self._overflow = False
        self._after_cr = False

    def power_up(self, now: float) -> None:
        super().power_up(now)
        self.write(b"\r\n" + self._banner())  # grbl greets at power-up too

    def watched(self) -> bool:
        return self.mask != 0

    def receive(self, data: bytes, now: float) -> None:
        for byte in data:
            if byte == _RESET:
                self.commands.append("\x18")
                self.last_heard = now
                self.set_mask(0, "reset", now)
                self._rx.clear()
                self._overflow = self._after_cr = False
                self.write(b"\r\n" + self._banner())
                # grbl empties its receive buffer as it resets: what came with the Ctrl-X (the
                # "\r\n" of the reset sequence) is lost.
                return
            if byte in (0x0A, 0x0D):
                if byte == 0x0A and self._after_cr:
                    self._after_cr = False  # "\r\n" ends one line, not two
                    continue
                self._after_cr = byte == 0x0D
                line, overflow = bytes(self._rx), self._overflow
                self._rx.clear()
                self._overflow = False
                self._line(line, overflow, now)
                continue
            self._after_cr = False
            if len(self._rx) >= MAX_LINE_BYTES:  # grbl's LINE_BUFFER_SIZE
                self._overflow = True
            else:
                self._rx.append(byte)

    def _banner(self) -> bytes:
        return hp.encode_horus_reply(hp.HorusBanner(hp.HORUS_FIRMWARE, VERSION))

    def _line(self, line: bytes, overflow: bool, now: float) -> None:
        self.last_heard = now  # a stock board has no watchdog; ours counts any line at all
        self.commands.append(line.decode("ascii", "replace"))
        command = hp.parse_horus_command(line)
        if overflow:
            reply: hp.HorusReply = hp.HorusError(text="Line overflow")
        elif not line.strip():
            reply = hp.HorusOk()  # grbl acknowledges an empty line, for syncing
        elif command is None:
            reply = hp.HorusError(text="Unsupported statement")
        elif command.laser >= self.lasers:
            reply = hp.HorusError(text="Invalid laser")
        else:
            bit = 1 << command.laser
            self.set_mask(self.mask | bit if command.on else self.mask & ~bit, "command", now)
            reply = hp.HorusOk()
        self.reply(hp.encode_horus_reply(reply))
