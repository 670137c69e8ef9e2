"""The firmware of a board speaking our dialect, for the emulator: everything docs/protocol.md
specifies — checksums, command ids, error codes, arming, the watchdog and the maximum on-time
with their latched faults."""

from __future__ import annotations

from stripescan.drivers.boards import stripescan_protocol as sp
from stripescan.drivers.boards.board_lines import MAX_LINE_BYTES
from stripescan.drivers.emulator.board_firmware import BoardFirmware


class StripescanFirmware(BoardFirmware):
    """Our dialect's firmware; see :class:`BoardFirmware` for the arguments."""

    def __init__(self, **arguments: object) -> None:
        super().__init__(**arguments)
        # Fails now, with a ValueError, for a name HELLO could not carry.
        sp.encode_reply(sp.HelloReply(1, self.name, sp.PROTOCOL_VERSION, self.lasers))
        self._rx = bytearray()
        self._overflow = False

    def watched(self) -> bool:
        return self.armed

    def trip(self, fault: str, now: float) -> None:
        super().trip(fault, now)
        self.armed = False
        self.fault = fault

    def receive(self, data: bytes, now: float) -> None:
        for byte in data:
            if byte == 0x0A:
                line, overflow = bytes(self._rx), self._overflow
                self._rx.clear()
                self._overflow = False
                self._line(line, overflow, now)
            elif len(self._rx) > MAX_LINE_BYTES:  # one byte of slack for a "\r"
                self._overflow = True
            else:
                self._rx.append(byte)

    def _line(self, line: bytes, overflow: bool, now: float) -> None:
        line = line.removesuffix(b"\r")
        if not line and not overflow:
            return  # blank lines are ignored: a host sends one to end a partial line
        self.commands.append(line.decode("ascii", "replace"))
        if overflow:
            code = sp.ErrorCode.LINE_TOO_LONG
            reply: sp.Reply = sp.ErrorReply(sp.UNATTRIBUTED_ID, code, sp.REASONS[code])
        else:
            reply = self._execute(sp.parse_command(line), now)
        self.reply(sp.encode_reply(reply))

    def _execute(self, parsed: sp.Command | sp.CommandError, now: float) -> sp.Reply:
        if isinstance(parsed, sp.CommandError):
            if parsed.verb is not None:  # a known verb with a bad argument still feeds the dog
                self.last_heard = now
            return sp.ErrorReply(parsed.id, parsed.code, sp.REASONS[parsed.code])
        self.last_heard = now
        cid, verb, arg = parsed.id, parsed.verb, parsed.arg
        if verb == "HELLO":
            return sp.HelloReply(cid, self.name, sp.PROTOCOL_VERSION, self.lasers)
        if verb == "STATUS":
            return sp.StatusReply(
                cid, self.armed, self.mask, self.watchdog_ms, self.max_on_ms, self.fault
            )
        if verb == "WDG":
            self.watchdog_ms = arg
            return sp.ValueReply(cid, verb, arg)
        if verb == "MAXON":
            self.max_on_ms = arg
            return sp.ValueReply(cid, verb, arg)
        if verb in ("LASER", "MASK"):
            refusal = self._refuse_switch(verb, arg)
            if refusal is not None:
                return sp.ErrorReply(cid, refusal, sp.REASONS[refusal])
            self.set_mask(1 << arg if verb == "LASER" else arg, "command", now)
        elif verb == "ARM":
            self.armed = True
            self.fault = None
        elif verb == "DISARM":
            self.set_mask(0, "command", now)
            self.armed = False
        elif verb == "OFF":
            self.set_mask(0, "command", now)
        return sp.StateReply(cid, verb, self.armed, self.mask)

    def _refuse_switch(self, verb: str, arg: int) -> sp.ErrorCode | None:
        mask = 1 << arg if verb == "LASER" else arg
        if mask >> self.lasers:
            return sp.ErrorCode.LASER_OUT_OF_RANGE
        if mask and not self.armed:
            if self.fault == "watchdog":
                return sp.ErrorCode.WATCHDOG_FAULT
            if self.fault == "max-on":
                return sp.ErrorCode.MAX_ON_FAULT
            return sp.ErrorCode.NOT_ARMED
        return None
