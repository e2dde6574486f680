"""TEST PEER for the command-protocol client: answers each COMMAND_LONG it receives with the
next entry of a script, so retries, confirmation counting and IN_PROGRESS can be exercised.

A script entry is a list of (delay_s, MAV_RESULT, progress) COMMAND_ACKs to send after that
COMMAND_LONG arrived; an empty list means the command (or its ACK) was lost. Once the script
runs out every command is accepted at once.
"""
from __future__ import annotations

import time

from pymavlink.dialects.v20 import common as mavlink2

from tests.gcs_scripts.peer_link import LoopbackTestPeer

LOST: list = []


def ack(result: int, delay_s: float = 0.0, progress: int = 0) -> tuple[float, int, int]:
    return (delay_s, result, progress)


class CommandProtocolTestPeer(LoopbackTestPeer):
    def __init__(self, script: list[list[tuple[float, int, int]]] | None = None, **kwargs):
        self.script = list(script or [])
        self.commands: list[tuple[int, int]] = []      # (command, confirmation) as received
        self._pending: list[tuple[float, int, int, int]] = []  # (due, command, result, progress)
        super().__init__(**kwargs)

    def handle(self, m) -> None:
        if m.get_type() != "COMMAND_LONG":
            return
        self.commands.append((m.command, m.confirmation))
        entry = self.script.pop(0) if self.script else [ack(mavlink2.MAV_RESULT_ACCEPTED)]
        now = time.monotonic()
        for delay_s, result, progress in entry:
            self._pending.append((now + delay_s, m.command, result, progress))

    def tick(self, now_s: float) -> None:
        due = [p for p in self._pending if p[0] <= now_s]
        for p in sorted(due):
            self._pending.remove(p)
            _, command, result, progress = p
            self.send(mavlink2.MAVLink_command_ack_message(command, result, progress, 0, 255, 190))
