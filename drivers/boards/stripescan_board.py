"""Our laser-board dialect on a serial line: ``StripescanBoard``.

Every command carries an id that its reply echoes and a checksum (docs/protocol.md), so a
reply that is garbled, or late and answering an earlier command, is recognised and the command
sent again with a fresh id. The board keeps the watchdog and the maximum on-time itself: both
are configured at ``open()``, and heartbeats are ``PING``.
"""

from __future__ import annotations

import random
import time

from stripescan.drivers.boards import stripescan_protocol as sp
from stripescan.drivers.boards.board_lines import Unparsable
from stripescan.drivers.boards.laser_board import (
    BoardError,
    BoardHandshakeError,
    BoardRefused,
    BoardStatus,
    BoardTimeout,
)
from stripescan.drivers.boards.serial_board import SerialLaserBoard


class StripescanBoard(SerialLaserBoard):
    """A laser board speaking our dialect, on a serial line; see ``SerialLaserBoard`` for the
    arguments. ``watchdog_ms`` and ``max_on_ms`` are sent to the board at ``open()``."""

    def _handshake(self) -> None:
        # A random first id makes a previous session's late replies unlikely to pass as ours.
        self._next_id = random.randint(sp.MIN_COMMAND_ID, sp.MAX_COMMAND_ID)
        self._flush_input("HELLO")
        self._write(b"\n", "HELLO")  # ends any partial line a previous host left in the board
        try:
            hello = self._exchange("HELLO")
        except BoardTimeout as error:
            if not error.received:
                raise
            raise BoardHandshakeError(
                f"{self.port}: HELLO: the board does not speak the stripescan protocol; "
                f"received {list(error.received)!r}"
            ) from error
        if hello.version != sp.PROTOCOL_VERSION:
            raise BoardHandshakeError(
                f"{self.port}: HELLO: board {hello.name!r} speaks protocol version "
                f"{hello.version}, this driver {sp.PROTOCOL_VERSION}"
            )
        if max(self.lasers) >= hello.lasers:
            raise BoardHandshakeError(
                f"{self.port}: HELLO: board {hello.name!r} has {hello.lasers} lasers, "
                f"fewer than lasers {self.lasers} need"
            )
        self.firmware = f"{hello.name} (protocol {hello.version}, {hello.lasers} lasers)"
        self._apply(self._exchange("DISARM"), "DISARM", 0)  # off first, configure after
        for verb, value in (("WDG", self._watchdog_ms), ("MAXON", self._max_on_ms)):
            if self._exchange(verb, value).value != value:
                raise BoardError(f"{self.port}: {verb} {value}: the board kept another value")

    def _shutdown(self) -> None:
        self._exchange("OFF")
        self._exchange("DISARM")

    def _arm(self) -> None:
        reply = self._exchange("ARM")
        self._armed, self._mask = reply.armed, reply.mask
        if not reply.armed:
            raise BoardError(f"{self.port}: ARM: acknowledged, but the board is not armed")

    def _disarm(self) -> None:
        self._apply(self._exchange("DISARM"), "DISARM", 0)

    def _set_laser(self, laser: int) -> int:
        return self._apply(self._exchange("LASER", laser), f"LASER {laser}", 1 << laser)

    def _set_mask(self, mask: int) -> int:
        return self._apply(self._exchange("MASK", mask), f"MASK {mask}", mask)

    def _all_off(self) -> None:
        self._apply(self._exchange("OFF"), "OFF", 0)

    def _status(self) -> BoardStatus:
        reply = self._exchange("STATUS")
        self._armed, self._mask = reply.armed, reply.mask
        return BoardStatus(reply.armed, reply.mask, reply.watchdog_ms, reply.max_on_ms, reply.fault)

    def _heartbeat(self) -> None:
        reply = self._exchange("PING")
        self._armed, self._mask = reply.armed, reply.mask

    # --- commands and their replies ---

    def _apply(self, reply: sp.StateReply, what: str, expected_mask: int) -> int:
        self._armed, self._mask = reply.armed, reply.mask
        if expected_mask and not reply.armed:
            raise BoardError(
                f"{self.port}: {what}: acknowledged, but the board is not armed "
                f"(it disarms itself on a watchdog or max-on fault)"
            )
        if reply.mask != expected_mask:
            raise BoardError(
                f"{self.port}: {what}: acknowledged, but the board reports mask {reply.mask}, "
                f"not {expected_mask}"
            )
        return reply.mask

    def _take_id(self) -> int:
        command_id = self._next_id
        self._next_id = command_id % sp.MAX_COMMAND_ID + 1
        return command_id

    def _exchange(self, verb: str, arg: int | None = None) -> sp.Reply:
        """Send ``verb`` until a valid reply answers it; BoardRefused / BoardTimeout else."""
        what = verb if arg is None else f"{verb} {arg}"
        ids: set[int] = set()
        received: list[bytes] = []
        for _ in range(1 + self._retries):
            # A fresh id per attempt; a reply to any attempt answers the (idempotent) command.
            ids.add(command_id := self._take_id())
            self._write(sp.encode_command(sp.Command(command_id, verb, arg)), what)
            reply = self._await_reply(verb, ids, what, received)
            if reply is not None:
                return reply
        raise self._no_reply(what, "no valid reply", received)

    def _await_reply(
        self, verb: str, ids: set[int], what: str, received: list[bytes]
    ) -> sp.Reply | None:
        """The reply to one attempt, or None to send again."""
        deadline = time.monotonic() + self._timeout_s
        while (line := self._next_line(deadline, what, received)) is not None:
            reply = sp.parse_reply(line)
            if isinstance(reply, Unparsable):
                received.append(line)
                return None
            if isinstance(reply, sp.ErrorReply) and (
                reply.id == sp.UNATTRIBUTED_ID
                or (reply.id in ids and reply.code == sp.ErrorCode.CHECKSUM)
            ):
                received.append(line)  # the board got a garbled line, likely ours
                return None
            if reply.id not in ids or not _answers(reply, verb):
                received.append(line)  # stale: the reply to an earlier command
                continue
            if isinstance(reply, sp.ErrorReply):
                raise BoardRefused(
                    f"{self.port}: {what}: refused, error {reply.code} {reply.reason}",
                    code=reply.code,
                    reason=reply.reason,
                )
            return reply
        return None


def _answers(reply: sp.Reply, verb: str) -> bool:
    """Whether ``reply`` is the kind of reply ``verb`` gets (any command may get an error)."""
    if isinstance(reply, sp.ErrorReply):
        return True
    if verb == "HELLO":
        return isinstance(reply, sp.HelloReply)
    if verb == "STATUS":
        return isinstance(reply, sp.StatusReply)
    if verb in sp.VALUE_VERBS:
        return isinstance(reply, sp.ValueReply) and reply.verb == verb
    return isinstance(reply, sp.StateReply) and reply.verb == verb
