"""The refusals of every link, summed, for telemetry and the flight log.

SYS_STATUS carries the total in ``errors_comm`` and the share of incoming frames refused in
the last report interval in ``drop_rate_comm`` (c%, MAVLink's meaning: dropped packets on all
links). Each category also goes out as NAMED_VALUE_INT (``RX_*``) when it changed, and all of
them every REPEAT_S anyway, so a ground station that joins late sees them; the flight log gets
a ``link_rejections`` event with the counts whenever they change.
"""
from __future__ import annotations

from quadsitl.mavlink_udp import LinkCounters

NAMES = {"bad_crc": "RX_BADCRC", "truncated": "RX_TRUNC", "oversized": "RX_OVERSZ",
         "unknown_id": "RX_UNKID", "bad_values": "RX_BADVAL", "wrong_target": "RX_WRONGT",
         "unsigned": "RX_UNSIGN", "bad_signature": "RX_BADSIG", "replay": "RX_REPLAY"}
REPEAT_S = 10.0
UINT16_MAX = 65535


class RxReport:
    def __init__(self):
        self.totals = dict.fromkeys(LinkCounters.REJECTIONS, 0)
        self.errors_comm = 0        # SYS_STATUS fields, as of the last update
        self.drop_rate_comm = 0
        self._frames = 0            # accepted + refused at the last update
        self._refused = 0
        self._sent_s = -REPEAT_S

    def update(self, links, now_s: float) -> tuple[list[tuple[str, int]], dict | None]:
        """Sum the links' counters; (NAMED_VALUE_INT pairs to send, log event fields or None)."""
        totals = dict.fromkeys(LinkCounters.REJECTIONS, 0)
        accepted = 0
        for link in links:
            c = link.counters
            accepted += c.messages_in
            for name in totals:
                totals[name] += getattr(c, name)
        refused = sum(totals.values())
        # Messages the node refused were decoded first, so messages_in has them already.
        frames = accepted + refused - totals["bad_values"] - totals["wrong_target"]
        d_frames, d_refused = frames - self._frames, refused - self._refused
        self.drop_rate_comm = min(10000, round(10000 * d_refused / d_frames)) if d_frames else 0
        self._frames, self._refused = frames, refused
        self.errors_comm = min(UINT16_MAX, refused)
        changed = {k: v for k, v in totals.items() if v != self.totals[k]}
        self.totals = totals
        if refused == 0:
            return [], None
        if now_s - self._sent_s >= REPEAT_S:
            self._sent_s = now_s
            send = totals
        else:
            send = changed
        return [(NAMES[k], v) for k, v in send.items()], (dict(totals) if changed else None)
