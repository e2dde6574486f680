"""The vehicle side of the MAVLink mission protocol (mission, geofence and rally lists).

The MAVLink spec (mavlink.io "Mission Protocol") is the law; where it leaves a choice, PX4's
mavlink_mission.cpp is the model. No sockets here: the node passes every mission message to
``handle`` and sends back, on the link it came from, what that returns; it calls ``tick``
often (every loop, at least 10 Hz) and sends each ``(sender, message)`` it returns.

Wiring in the node (the node owns sockets and time):
- at start: ``store = MissionStore(directory=...)``; ``store.load()`` (a MissionStoreError
  means a bad file: report it, fly with empty lists); ``MissionProtocol(store, sysid, 1,
  on_list_changed=..., on_current_changed=...)``.
- every received message ``m`` with ``proto.handles(m.get_type())``: queue each of
  ``proto.handle(m, time.monotonic(), link)`` on ``link``.
- every loop: for ``link, msg in proto.tick(time.monotonic())``: ``link.queue(msg)``.
- stream ``proto.mission_current_message(state, mode)`` (PX4: 1 Hz, and whenever the
  navigator moves ``store.set_current(...)``); send ``proto.item_reached_message(seq)`` when
  an item is reached; set ``proto.deny_upload_reason[type]`` while a change would be unsafe.

Choices, and why:
- Upload: the vehicle pulls items in order with MISSION_REQUEST_INT (also when the GCS answers
  with legacy MISSION_ITEM). An out-of-order item is dropped and the expected one re-requested,
  as the spec says (PX4 silently drops it instead); a duplicate of the item just received is
  ignored, since our request for the next one is already out (answering it would double every
  later exchange). The new list replaces the old one only when complete, valid and persisted;
  any failure keeps the old list and ends with a MISSION_ACK naming the precise result.
- Timeouts: a request unanswered for ``retry_interval_s`` (the spec's 250 ms for items) is
  re-sent; after ``max_retries`` re-sends without progress the upload is cancelled
  (MISSION_ACK OPERATION_CANCELLED). The default 20 re-sends (≈5 s, PX4's protocol timeout)
  is more patient than the spec's recommended 5 so that a lossy radio link still completes.
- One writer at a time: while a partner uploads, another partner's MISSION_COUNT,
  MISSION_WRITE_PARTIAL_LIST or MISSION_CLEAR_ALL gets MAV_MISSION_DENIED (PX4 answers
  MAV_MISSION_ERROR; DENIED says why). Downloads never block and are never blocked: each is
  served from a snapshot of the list taken at MISSION_REQUEST_LIST.
- A lost final MISSION_ACK of a download costs nothing: the snapshot just expires, and any new
  transaction from that partner replaces it. A lost MISSION_ACK of an upload is answered again
  when the GCS re-sends its last item.
- ``deny_upload_reason[mission_type]``: when the node sets a reason (e.g. "mission running"),
  uploads, partial writes and clears of that list are refused with MAV_MISSION_DENIED and the
  reason in a STATUSTEXT. Checked at the start and again before the swap. PX4 allows uploads
  in flight; the default is None (allowed) for every list.
- A MISSION_ACK other than ACCEPTED from the uploading partner cancels its upload (the spec:
  "errors are unrecoverable"; both ends go idle, the old list stays).
- opaque_id (MISSION_ACK, MISSION_COUNT, MISSION_CURRENT's *_id): ``store.opaque_id(type)``,
  a CRC-32 of the list, 0 when empty. It goes on the wire only if the installed pymavlink
  dialect has those fields (2.4.50's does not); see messages.py.
- Timers are link timers: ``now_s`` should be the node's wall-clock monotonic time, because the
  peer's retries run on its wall clock whatever the simulation speed.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable, Hashable

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mission import messages
from autopilot.mission.sessions import Download, Outcome, Partner, Upload
from autopilot.mission.store import MissionStore, MissionStoreError, NoSpaceError
from autopilot.mission.validate import MISSION_TYPES, validate_item, validate_list
from quadsitl.mission_item import MISSION_TYPE_FENCE, MISSION_TYPE_MISSION, MISSION_TYPE_RALLY

R = mavlink2
MAV_COMP_ID_MISSIONPLANNER = mavlink2.MAV_COMP_ID_MISSIONPLANNER
MAX_DOWNLOADS = 16  # snapshots kept at once (each is a reference to an immutable tuple)
MAX_OUTCOMES = 16   # partners whose last upload outcome is remembered
_ID_FIELDS = {MISSION_TYPE_MISSION: "mission_id", MISSION_TYPE_FENCE: "fence_id",
              MISSION_TYPE_RALLY: "rally_points_id"}


class MissionProtocol:
    def __init__(self, store: MissionStore, system_id: int, component_id: int, *,
                 retry_interval_s: float = 0.25, max_retries: int = 20,
                 session_timeout_s: float = 5.0,
                 on_list_changed: Callable[[int], None] | None = None,
                 on_current_changed: Callable[[int], None] | None = None):
        """``on_list_changed(mission_type)`` runs after a list was replaced (upload, partial
        write, clear); ``on_current_changed(seq)`` after MISSION_SET_CURRENT moved the current
        item. ``session_timeout_s``: how long an idle download snapshot is kept."""
        self.store = store
        self.system_id = system_id
        self.component_id = component_id
        self.retry_interval_s = retry_interval_s
        self.max_retries = max_retries
        self.session_timeout_s = session_timeout_s
        self.on_list_changed = on_list_changed or (lambda mission_type: None)
        self.on_current_changed = on_current_changed or (lambda seq: None)
        self.deny_upload_reason: dict[int, str | None] = dict.fromkeys(MISSION_TYPES)
        self.mission_state = mavlink2.MISSION_STATE_UNKNOWN
        self.mission_mode = 0
        self._upload: Upload | None = None
        self._downloads: dict[tuple[Partner, int], Download] = {}
        self._outcomes: dict[Partner, Outcome] = {}
        self._events: list[Callable[[], None]] = []  # callbacks due after the current message
        self._handlers = {
            "MISSION_COUNT": self._on_count,
            "MISSION_ITEM_INT": self._on_item,
            "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list,
            "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request,
            "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear_all,
            "MISSION_WRITE_PARTIAL_LIST": self._on_write_partial,
            "MISSION_SET_CURRENT": self._on_set_current,
        }

    # ---- public ------------------------------------------------------------------------------
    @property
    def upload_in_progress(self) -> bool:
        return self._upload is not None

    def handles(self, msg_type: str) -> bool:
        """Whether ``handle`` wants messages of this type (for the node's dispatch)."""
        return msg_type in self._handlers

    def handle(self, msg, now_s: float, sender: Hashable) -> list:
        """Messages to send back on ``sender``'s link in answer to one received message."""
        handler = self._handlers.get(msg.get_type())
        if handler is None or not self._addressed_to_us(msg):
            return []
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        if source == (self.system_id, self.component_id):
            return []  # our own message looped back
        self._events.clear()
        try:
            replies = handler(msg, now_s, (sender, *source))
        except (AttributeError, TypeError, ValueError, OverflowError):
            # A message whose fields are not what the definition says (hand-built, or from a
            # broken peer): the fields are read before anything changes; say so, carry on.
            self._events.clear()
            return [messages.statustext(f"Mission: malformed {msg.get_type()} ignored")]
        # The node's callbacks run outside the guard above: their errors are theirs to see.
        events, self._events = self._events, []
        for event in events:
            event()
        return replies

    def tick(self, now_s: float) -> list[tuple[Hashable, object]]:
        """Retries, timeouts and expiries: ``(sender, message)`` pairs to send."""
        out: list[tuple[Hashable, object]] = []
        up = self._upload
        if up is not None and now_s - up.last_request_s >= self.retry_interval_s:
            sender = up.partner[0]
            if up.retries >= self.max_retries:
                out += [(sender, m) for m in self._give_up(up, now_s, "timed out")]
            else:
                up.retries += 1
                up.last_request_s = now_s
                out.append((sender, self._request(up)))
        for key, d in list(self._downloads.items()):
            if now_s - d.last_activity_s > self.session_timeout_s:
                del self._downloads[key]
        return out

    def mission_current_message(self, mission_state: int | None = None,
                                mission_mode: int | None = None):
        """MISSION_CURRENT for the node to stream (and send when the current item changes).
        ``mission_state``: MISSION_STATE_*, ``mission_mode``: 0 unknown, 1 in mission mode,
        2 suspended; the last values given are kept for the replies to MISSION_SET_CURRENT.
        With no mission stored, state is NO_MISSION and total UINT16_MAX (the definition)."""
        if mission_state is not None:
            self.mission_state = mission_state
        if mission_mode is not None:
            self.mission_mode = mission_mode
        n = self.store.count(MISSION_TYPE_MISSION)
        state = self.mission_state if n else mavlink2.MISSION_STATE_NO_MISSION
        ids = {name: self.store.opaque_id(t) for t, name in _ID_FIELDS.items()}
        return messages.mission_current(self.store.current_seq, n if n else messages.UINT16_MAX,
                                        state, self.mission_mode, ids)

    def item_reached_message(self, seq: int):
        """MISSION_ITEM_REACHED, to broadcast when the navigator reaches item ``seq``."""
        return messages.item_reached(seq)

    # ---- helpers -----------------------------------------------------------------------------
    def _addressed_to_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.system_id) and tc in (0, self.component_id,
                                                    MAV_COMP_ID_MISSIONPLANNER)

    @staticmethod
    def _ack(partner: Partner, result: int, mission_type: int, opaque_id: int = 0):
        return messages.ack(partner[1], partner[2], result, mission_type, opaque_id)

    @staticmethod
    def _request(up: Upload):
        return messages.request_int(up.partner[1], up.partner[2], up.next_seq, up.mission_type)

    def _remember(self, partner: Partner, mission_type: int, seq: int | None, result: int,
                  now_s: float, opaque_id: int = 0) -> None:
        self._outcomes.pop(partner, None)
        if len(self._outcomes) >= MAX_OUTCOMES:
            del self._outcomes[min(self._outcomes, key=lambda p: self._outcomes[p].ended_s)]
        self._outcomes[partner] = Outcome(mission_type, seq, result, opaque_id, now_s)

    def _give_up(self, up: Upload, now_s: float, why: str) -> list:
        """Cancel the upload (the spec's OPERATION_CANCELLED); a late item gets the same."""
        self._upload = None
        self._remember(up.partner, up.mission_type, None, R.MAV_MISSION_OPERATION_CANCELLED,
                       now_s)
        return [self._ack(up.partner, R.MAV_MISSION_OPERATION_CANCELLED, up.mission_type),
                messages.statustext(f"Mission upload {why} at item {up.next_seq}; "
                                    f"old plan kept")]

    def _reject(self, partner: Partner, mission_type: int, result: int, reason: str,
                now_s: float, seq: int | None) -> list:
        if seq is not None:
            self._remember(partner, mission_type, seq, result, now_s)
        return [self._ack(partner, result, mission_type), messages.statustext(reason)]

    def _forget_partner(self, partner: Partner) -> None:
        """A partner starting a new transaction is done with its earlier ones."""
        self._outcomes.pop(partner, None)
        for key in [k for k in self._downloads if k[0] == partner]:
            del self._downloads[key]

    def _write_refusal(self, partner: Partner, mission_type: int, types) -> list | None:
        """Why ``partner`` may not change these lists now, as messages; None if it may."""
        up = self._upload
        if up is not None and up.partner != partner:
            return [self._ack(partner, R.MAV_MISSION_DENIED, mission_type),
                    messages.statustext("Mission change denied: another upload in progress")]
        for t in types:
            reason = self.deny_upload_reason.get(t)
            if reason:
                if up is not None:  # the same partner's earlier upload ends here too
                    self._upload = None
                return [self._ack(partner, R.MAV_MISSION_DENIED, mission_type),
                        messages.statustext(f"Mission change denied: {reason}")]
        return None

    def _apply(self, partner: Partner, mission_type: int, items, current_seq: int | None,
               now_s: float, last_seq: int | None) -> list:
        """Validate, persist and swap in a complete new list; the MISSION_ACK to send."""
        reason = self.deny_upload_reason.get(mission_type)
        if reason:
            return self._reject(partner, mission_type, R.MAV_MISSION_DENIED,
                                f"Mission change denied: {reason}", now_s, last_seq)
        verdict = validate_list(items, mission_type)
        if not verdict.ok:
            return self._reject(partner, mission_type, verdict.result,
                                f"Mission rejected: {verdict.reason}", now_s, last_seq)
        try:
            self.store.replace(mission_type, items, current_seq)
        except NoSpaceError as exc:
            return self._reject(partner, mission_type, R.MAV_MISSION_NO_SPACE,
                                f"Mission rejected: {exc}", now_s, last_seq)
        except MissionStoreError as exc:
            return self._reject(partner, mission_type, R.MAV_MISSION_ERROR,
                                f"Mission not stored: {exc}", now_s, last_seq)
        opaque_id = self.store.opaque_id(mission_type)
        if last_seq is not None:
            self._remember(partner, mission_type, last_seq, R.MAV_MISSION_ACCEPTED, now_s,
                           opaque_id)
        self._events.append(lambda: self.on_list_changed(mission_type))
        return [self._ack(partner, R.MAV_MISSION_ACCEPTED, mission_type, opaque_id)]

    def _begin_upload(self, partner: Partner, now_s: float, mission_type: int, first_seq: int,
                      last_seq: int, new_count: int, partial: bool) -> list:
        self._forget_partner(partner)
        self._upload = None  # the partner's earlier upload, if any, is abandoned
        if new_count > self.store.capacity.get(mission_type, 0):
            return [self._ack(partner, R.MAV_MISSION_NO_SPACE, mission_type),
                    messages.statustext(f"Mission rejected: {new_count} items, room for "
                                        f"{self.store.capacity.get(mission_type, 0)}")]
        if last_seq < first_seq:  # MISSION_COUNT 0: the spec's "same as clearing"
            return self._apply(partner, mission_type, [], None, now_s, None)
        self._upload = Upload(partner, mission_type, first_seq, last_seq, new_count, now_s,
                              base=self.store.items(mission_type) if partial else (),
                              base_id=self.store.opaque_id(mission_type), partial=partial)
        return [self._request(self._upload)]

    def _finish_upload(self, up: Upload, now_s: float) -> list:
        self._upload = None
        if up.partial and self.store.opaque_id(up.mission_type) != up.base_id:
            return self._reject(up.partner, up.mission_type, R.MAV_MISSION_ERROR,
                                "Mission rejected: list changed during partial write", now_s,
                                up.last_seq)
        current = up.current_seq
        if current is None and up.partial and up.mission_type == MISSION_TYPE_MISSION:
            current = self.store.current_seq
        return self._apply(up.partner, up.mission_type, up.assemble(), current, now_s,
                           up.last_seq)

    # ---- handlers ----------------------------------------------------------------------------
    def _on_count(self, m, now_s: float, partner: Partner) -> list:
        mt, n = int(m.mission_type), int(m.count)  # a malformed field fails here, before changes
        if mt not in MISSION_TYPES:
            return [self._ack(partner, R.MAV_MISSION_INVALID, mt),
                    messages.statustext(f"Mission upload: unknown mission_type {mt}")]
        refusal = self._write_refusal(partner, mt, (mt,))
        if refusal is not None:
            return refusal
        return self._begin_upload(partner, now_s, mt, 0, n - 1, n, partial=False)

    def _on_write_partial(self, m, now_s: float, partner: Partner) -> list:
        mt, start, end = int(m.mission_type), int(m.start_index), int(m.end_index)
        if mt not in MISSION_TYPES:
            return [self._ack(partner, R.MAV_MISSION_INVALID, mt),
                    messages.statustext(f"Partial write: unknown mission_type {mt}")]
        refusal = self._write_refusal(partner, mt, (mt,))
        if refusal is not None:
            return refusal
        n = self.store.count(mt)
        if end == -1:  # the definition: -1 writes to the end of the list
            end = n - 1
        # Start within the list (or just past it, to append), end from start to one past the
        # current end (ArduPilot's rule): anything else cannot be spliced into the list.
        if not (0 <= start <= n and start <= end <= n):
            return [self._ack(partner, R.MAV_MISSION_INVALID_SEQUENCE, mt),
                    messages.statustext(f"Partial write {start}..{m.end_index} does not fit "
                                        f"a list of {n}")]
        return self._begin_upload(partner, now_s, mt, start, end, max(n, end + 1), partial=True)

    def _on_item(self, m, now_s: float, partner: Partner) -> list:
        up = self._upload
        mt = int(getattr(m, "mission_type", MISSION_TYPE_MISSION))
        seq = int(m.seq)
        if up is None or up.partner != partner:
            o = self._outcomes.get(partner)
            if o is not None and o.mission_type == mt and o.seq in (None, seq):
                return [self._ack(partner, o.result, mt, o.opaque_id)]  # our ACK was lost
            return []  # not in a transfer with this partner: nothing sensible to answer
        if mt != up.mission_type:
            self._upload = None
            return self._reject(partner, up.mission_type, R.MAV_MISSION_INVALID,
                                f"Mission rejected: item {seq} of mission_type {mt} in a "
                                f"type {up.mission_type} upload", now_s, seq)
        if seq == up.next_seq - 1 and up.received:
            return []  # duplicate of the item just stored: the next request is already out
        if seq != up.next_seq:
            # Out of order: drop it and ask again for the expected one (the spec). It counts
            # as a re-send, so a peer stuck on wrong items is eventually given up on.
            up.retries += 1
            up.last_request_s = now_s
            if up.retries > self.max_retries:
                return self._give_up(up, now_s, "out of sequence")
            return [self._request(up)]
        item, verdict = messages.item_from_message(m)
        if verdict.ok:
            verdict = validate_item(item, up.mission_type, up.new_count)
        if not verdict.ok:
            self._upload = None
            return self._reject(partner, up.mission_type, verdict.result,
                                f"Mission rejected: {verdict.reason}", now_s, seq)
        if item.current and up.current_seq is None:
            up.current_seq = item.seq
        # Stored without the flag: "current" is the store's index, reported on download.
        up.received.append(dataclasses.replace(item, current=0))
        up.retries = 0
        if up.complete:
            return self._finish_upload(up, now_s)
        up.last_request_s = now_s
        return [self._request(up)]

    def _on_request_list(self, m, now_s: float, partner: Partner) -> list:
        mt = m.mission_type
        if mt not in MISSION_TYPES:
            return [self._ack(partner, R.MAV_MISSION_INVALID, mt),
                    messages.statustext(f"Mission download: unknown mission_type {mt}")]
        if self._upload is not None and self._upload.partner == partner:
            self._upload = None  # the uploader moved on to a download: its upload is over
        self._forget_partner(partner)
        items = self.store.items(mt)
        if items:
            if len(self._downloads) >= MAX_DOWNLOADS:
                oldest = min(self._downloads, key=lambda k: self._downloads[k].last_activity_s)
                del self._downloads[oldest]
            current = self.store.current_seq if mt == MISSION_TYPE_MISSION else None
            self._downloads[(partner, mt)] = Download(items, current, now_s)
        return [messages.count(partner[1], partner[2], len(items), mt,
                               self.store.opaque_id(mt))]

    def _on_request(self, m, now_s: float, partner: Partner) -> list:
        mt = m.mission_type
        if mt not in MISSION_TYPES:
            return [self._ack(partner, R.MAV_MISSION_INVALID, mt)]
        d = self._downloads.get((partner, mt))
        if d is not None:
            d.last_activity_s = now_s
            items, current = d.items, d.current_seq
        else:
            # No snapshot (expired, or the peer skipped MISSION_REQUEST_LIST): serve the stored
            # list, as ArduPilot does, rather than fail a slow but correct peer.
            items = self.store.items(mt)
            current = self.store.current_seq if mt == MISSION_TYPE_MISSION else None
        if not 0 <= m.seq < len(items):
            self._downloads.pop((partner, mt), None)
            return [self._ack(partner, R.MAV_MISSION_INVALID_SEQUENCE, mt),
                    messages.statustext(f"Mission download: no item {m.seq} "
                                        f"(list of {len(items)})")]
        # A legacy MISSION_REQUEST gets MISSION_ITEM_INT too (the spec, "Deprecated Types").
        return [messages.item_message(items[m.seq], partner[1], partner[2], m.seq == current)]

    def _on_ack(self, m, now_s: float, partner: Partner) -> list:
        mt = m.mission_type
        up = self._upload
        if (up is not None and up.partner == partner and up.mission_type == mt
                and m.type != R.MAV_MISSION_ACCEPTED):
            self._upload = None  # the uploader cancelled or failed: old list kept
            return []
        self._downloads.pop((partner, mt), None)  # download finished (or cancelled)
        return []

    def _on_clear_all(self, m, now_s: float, partner: Partner) -> list:
        mt = m.mission_type
        types = MISSION_TYPES if mt == R.MAV_MISSION_TYPE_ALL else (mt,)
        if mt != R.MAV_MISSION_TYPE_ALL and mt not in MISSION_TYPES:
            return [self._ack(partner, R.MAV_MISSION_INVALID, mt),
                    messages.statustext(f"Mission clear: unknown mission_type {mt}")]
        refusal = self._write_refusal(partner, mt, types)
        if refusal is not None:
            return refusal
        self._upload = None  # the same partner's upload, if any: it asked for a clear instead
        self._forget_partner(partner)
        try:
            self.store.replace_many({t: () for t in types})
        except MissionStoreError as exc:
            return [self._ack(partner, R.MAV_MISSION_ERROR, mt),
                    messages.statustext(f"Mission clear failed: {exc}")]
        self._events += [lambda t=t: self.on_list_changed(t) for t in types]
        return [self._ack(partner, R.MAV_MISSION_ACCEPTED, mt)]

    def _on_set_current(self, m, now_s: float, partner: Partner) -> list:
        seq = int(m.seq)
        if self.store.set_current(seq):
            self._events.append(lambda: self.on_current_changed(seq))
            return [self.mission_current_message()]
        # The spec: failure is told by STATUSTEXT (success by MISSION_CURRENT).
        return [messages.statustext(f"Mission: set current {seq} not in list of "
                                    f"{self.store.count(MISSION_TYPE_MISSION)}")]
