"""The Horus/Ciclop laser-board dialect on a serial line: ``HorusBoard``.

The stock firmware (grbl based) switches a laser with ``M71Tn`` / ``M70Tn`` and answers ``ok``
or ``error``, with no ids, no arming, no status and no watchdog command. So here ``arm()`` and
``disarm()`` only start and stop the heartbeats (``disarm()`` also switches all off), a command
is sent again after dropping whatever was pending (only its own reply can then be read), and
``status()`` reports what the host last had acknowledged: the local armed flag, the mask of
lasers whose ``M71`` got ``ok`` and that no ``M70`` has been sent for since, and None for the
rest. The board has no settings to configure: ``watchdog_ms`` only sets the heartbeat default,
and the heartbeat enforces ``max_on_ms`` itself by switching off (``M70``) a laser on for
longer.
"""

from __future__ import annotations

import time

from stripescan.drivers.boards import horus_protocol as hp
from stripescan.drivers.boards.board_lines import Unparsable
from stripescan.drivers.boards.laser_board import (
    BoardHandshakeError,
    BoardRefused,
    BoardStatus,
    BoardTimeout,
)
from stripescan.drivers.boards.serial_board import SerialLaserBoard


class HorusBoard(SerialLaserBoard):
    """A laser board with the Horus firmware, on a serial line; see ``SerialLaserBoard`` for
    the arguments and the module for what this dialect lacks."""

    def _handshake(self) -> None:
        self._on_since: dict[int, float] = {}  # laser -> when its M71 was ok, monotonic s
        seen: list[bytes] = []
        for _ in range(1 + self._retries):
            self._flush_input("reset")
            self._write(hp.HORUS_RESET, "reset (Ctrl-X)")
            deadline = time.monotonic() + self._timeout_s
            while (line := self._read_line(deadline, "reset")).endswith(b"\n"):
                if not line.strip():
                    continue  # grbl prints a blank line before its banner
                banner = hp.parse_horus_reply(line)
                if isinstance(banner, hp.HorusBanner):
                    if (
                        banner.firmware != hp.HORUS_FIRMWARE
                        or banner.version not in hp.HORUS_VERSIONS
                    ):
                        raise BoardHandshakeError(
                            f"{self.port}: reset: banner {line!r} is not a Horus firmware "
                            f"this driver knows (versions {', '.join(hp.HORUS_VERSIONS)})"
                        )
                    self.firmware = f"{banner.firmware} {banner.version}"
                    self._all_off()
                    return
                seen.append(line)
            if line:
                seen.append(line)
        if seen:
            raise BoardHandshakeError(f"{self.port}: reset: no Horus banner; received {seen!r}")
        raise BoardTimeout(
            f"{self.port}: reset (Ctrl-X): no banner after {1 + self._retries} attempts "
            f"of {self._timeout_s:g} s"
        )

    def _shutdown(self) -> None:
        self._all_off()

    def _arm(self) -> None:
        pass  # the firmware has no arming: arm() only starts the heartbeats

    def _disarm(self) -> None:
        self._all_off()

    def _set_laser(self, laser: int) -> int:
        return self._set_mask(1 << laser)

    def _set_mask(self, mask: int) -> int:
        # Off before on, so that no more lasers than asked for are ever on together.
        for laser in self.lasers:
            if not mask >> laser & 1:
                self._switch(laser, on=False)
        for laser in self.lasers:
            if mask >> laser & 1:
                self._switch(laser, on=True)
        return self._mask

    def _all_off(self) -> None:
        """``M70`` for each configured laser."""
        for laser in self.lasers:
            self._switch(laser, on=False)

    def _status(self) -> BoardStatus:
        return BoardStatus(self._armed, self._mask, None, None, None)

    def _heartbeat(self) -> None:
        """``M71`` again for each laser on, but ``M70`` for one on longer than ``max_on_ms``."""
        now = time.monotonic()
        for laser in self.lasers:
            if self._mask >> laser & 1:
                # A stock board has no maximum on-time: the heartbeat enforces it instead.
                overdue = now - self._on_since[laser] > self._max_on_ms / 1000
                self._switch(laser, on=not overdue)

    def _on_close(self) -> None:
        self._on_since.clear()

    # --- one switch and its reply ---

    def _switch(self, laser: int, *, on: bool) -> None:
        """``M71Tn`` / ``M70Tn`` until ``ok``; a laser joins the mask once its M71 is ok."""
        command = hp.encode_horus_command(hp.HorusLaserCommand(laser, on))
        what = command.decode("ascii").strip()
        received: list[bytes] = []
        bit = 1 << laser
        if not on:
            # Off from the first attempt on, acknowledged or not: heartbeats re-send M71 for
            # the lasers in the mask and must never switch back on one being switched off.
            self._mask &= ~bit
            self._on_since.pop(laser, None)
        for _ in range(1 + self._retries):
            # No ids in this dialect: drop whatever is pending so only this reply can be read.
            self._flush_input(what)
            self._write(command, what)
            reply = self._reply(what, received)
            if isinstance(reply, hp.HorusOk):
                if on and not self._mask & bit:
                    self._on_since[laser] = time.monotonic()
                    self._mask |= bit
                return
            if isinstance(reply, hp.HorusError):
                answer = hp.encode_horus_reply(reply).decode().strip()
                raise BoardRefused(
                    f"{self.port}: {what}: refused: {answer}",
                    code=reply.code,
                    reason=reply.text or "error",
                )
            if isinstance(reply, hp.HorusBanner):
                self._mask = 0  # the board reset itself: all its lasers are off
                self._on_since.clear()
                received.append(hp.encode_horus_reply(reply))
        raise self._no_reply(what, "no ok", received)

    def _reply(self, what: str, received: list[bytes]) -> hp.HorusReply | None:
        """The next non-blank line as a reply; None, noting the bad bytes, to send again."""
        deadline = time.monotonic() + self._timeout_s
        while (line := self._next_line(deadline, what, received)) is not None:
            if not line.strip():
                continue
            reply = hp.parse_horus_reply(line)
            if isinstance(reply, Unparsable):
                received.append(line)
                return None
            return reply
        return None
