"""The state of the transfers in progress, one small record each.

A *partner* is ``(sender, system id, component id)``: the link a message came on (whatever the
node passes as ``sender``) and the MAVLink address of its source, so two ground stations with
the same ids on two links are still two partners.
"""
from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field

from quadsitl.mission_item import MissionItem

Partner = tuple[Hashable, int, int]


@dataclass
class Upload:
    """The vehicle pulling items ``first_seq..last_seq`` from ``partner`` with MISSION_REQUEST_INT.

    A full upload has ``first_seq`` 0 and an empty ``base``; a partial write
    (MISSION_WRITE_PARTIAL_LIST) splices the received items into ``base``, the list as it was
    when the write began (``base_id`` detects a change underneath)."""
    partner: Partner
    mission_type: int
    first_seq: int
    last_seq: int
    new_count: int                       # length of the list once written
    last_request_s: float                # when the last MISSION_REQUEST_INT went out
    base: tuple[MissionItem, ...] = ()
    base_id: int = 0
    partial: bool = False
    received: list[MissionItem] = field(default_factory=list)
    retries: int = 0                     # re-sends of the current request without progress
    current_seq: int | None = None       # item the uploader flagged current=1

    @property
    def next_seq(self) -> int:
        return self.first_seq + len(self.received)

    @property
    def complete(self) -> bool:
        return self.next_seq > self.last_seq

    def assemble(self) -> list[MissionItem]:
        if not self.partial:
            return list(self.received)
        return [*self.base[:self.first_seq], *self.received, *self.base[self.last_seq + 1:]]


@dataclass
class Download:
    """A snapshot served to one partner: items requested after a new upload still come from
    the plan whose MISSION_COUNT that partner received."""
    items: tuple[MissionItem, ...]
    current_seq: int | None              # mission only: which item to flag current=1
    last_activity_s: float


@dataclass
class Outcome:
    """How a partner's last upload ended, to answer the same way when it re-sends its last item
    because our MISSION_ACK was lost (PX4 does the same). Kept until that partner starts another
    transaction, not for a set time: on a bad link the re-sent item may come many seconds later,
    and a GCS left without an answer would retry until it gives up."""
    mission_type: int
    seq: int | None                      # the item that ended it; None: any item (aborted)
    result: int
    opaque_id: int
    ended_s: float
