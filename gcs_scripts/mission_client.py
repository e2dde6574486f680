"""The MAVLink mission protocol from the ground-station side: upload, download, clear, for the
mission, geofence and rally-point lists (MAV_MISSION_TYPE 0, 1, 2).

Timeouts and retries follow the protocol's recommendation (1.5 s, 5 retries): an unanswered
MISSION_COUNT, MISSION_REQUEST_LIST, MISSION_REQUEST_INT or MISSION_CLEAR_ALL is resent. During
an upload the vehicle drives the transfer and re-requests on its own timer; if its request
was lost and nothing comes, we resend the last item, which a vehicle treats as out of sequence
and answers by re-requesting the item it expects (or, after the last item, by repeating its
MISSION_ACK). Duplicate requests are simply answered again. Items always go out as
MISSION_ITEM_INT, also when the vehicle asks with the legacy MISSION_REQUEST, as the spec says.
"""
from __future__ import annotations

from gcs_scripts.link import Link, result_name
from gcs_scripts.mission_plan import MISSION_TYPE_NAMES, MISSION_TYPES, MissionPlan
from quadsitl.mission_item import MISSION_TYPE_MISSION, MissionItem

MAV_MISSION_ACCEPTED = 0
MAV_MISSION_OPERATION_CANCELLED = 15
TIMEOUT_S = 1.5
RETRIES = 5


class MissionTransferError(Exception):
    """A transfer failed; ``result`` is the vehicle's MAV_MISSION_RESULT if it sent one."""

    def __init__(self, message: str, result: int | None = None):
        super().__init__(message)
        self.result = result
        self.result_name = None if result is None else result_name("MAV_MISSION_RESULT", result)


def _label(mission_type: int) -> str:
    return MISSION_TYPE_NAMES.get(mission_type, f"mission_type {mission_type}")


def _for_us(link: Link, mission_type: int):
    """Mission messages addressed to us, from the vehicle's component, of this list type."""
    def check(m) -> bool:
        return (m.get_srcComponent() == link.target_component
                and m.target_system in (0, link.source_system)
                and getattr(m, "mission_type", MISSION_TYPE_MISSION) == mission_type)
    return check


def _rejected(what: str, ack) -> MissionTransferError:
    name = result_name("MAV_MISSION_RESULT", ack.type)
    return MissionTransferError(f"{what}: vehicle answered {name}", ack.type)


def upload(link: Link, items, mission_type: int = MISSION_TYPE_MISSION,
           timeout_s: float = TIMEOUT_S, retries: int = RETRIES) -> None:
    """Replace the vehicle's list of ``mission_type`` with ``items`` (renumbered from 0)."""
    items = [item.with_seq(i) for i, item in enumerate(items)]
    what = f"{_label(mission_type)} upload"
    for item in items:
        if item.mission_type != mission_type:
            raise ValueError(f"{what}: item {item.seq} has mission_type {item.mission_type}")
    mav, sysid, compid = link.mav, link.target_system, link.target_component

    def send_count():
        mav.mission_count_send(sysid, compid, len(items), mission_type)

    def send_item(seq: int):
        fields = items[seq].to_message_fields()
        mav.mission_item_int_send(sysid, compid, **fields)

    link.drain()
    send_count()
    last_sent: int | None = None        # None: the count; else the seq of the last item sent
    requested: set[int] = set()
    misses = 0
    while True:
        m = link.recv({"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"}, timeout_s,
                      _for_us(link, mission_type))
        if m is None:
            misses += 1
            if misses > retries:
                waiting = "request for item 0" if last_sent is None else (
                    "MISSION_ACK" if last_sent == len(items) - 1 else
                    f"request after item {last_sent}")
                raise MissionTransferError(f"{what}: no {waiting} after {retries + 1} tries "
                                           f"{timeout_s:g} s apart")
            send_count() if last_sent is None else send_item(last_sent)
            continue
        if m.get_type() == "MISSION_ACK":
            if m.type != MAV_MISSION_ACCEPTED:
                raise _rejected(what, m)
            if len(requested) == len(items):
                return
            if not requested:
                continue   # a repeated ACK of an earlier transfer: this one has not started
            raise MissionTransferError(f"{what}: vehicle accepted after requesting only "
                                       f"{len(requested)} of {len(items)} items")
        if not 0 <= m.seq < len(items):
            continue       # a stray request (e.g. from an older, longer transfer): not ours
        misses = 0
        requested.add(m.seq)
        last_sent = m.seq
        send_item(m.seq)


def download(link: Link, mission_type: int = MISSION_TYPE_MISSION,
             timeout_s: float = TIMEOUT_S, retries: int = RETRIES) -> list[MissionItem]:
    """The vehicle's list of ``mission_type`` (MISSION_REQUEST_LIST, then item by item)."""
    what = f"{_label(mission_type)} download"
    mav, sysid, compid = link.mav, link.target_system, link.target_component
    mine = _for_us(link, mission_type)

    def not_accepted(m) -> bool:
        # During a download only a refusal is an answer; an ACCEPTED ACK is a late repeat from
        # an earlier upload.
        return mine(m) and not (m.get_type() == "MISSION_ACK" and m.type == MAV_MISSION_ACCEPTED)

    def cancel():
        mav.mission_ack_send(sysid, compid, MAV_MISSION_OPERATION_CANCELLED, mission_type)

    link.drain()
    count_msg = None
    for _ in range(retries + 1):
        mav.mission_request_list_send(sysid, compid, mission_type)
        count_msg = link.recv({"MISSION_COUNT", "MISSION_ACK"}, timeout_s, not_accepted)
        if count_msg is not None:
            break
    if count_msg is None:
        raise MissionTransferError(f"{what}: no MISSION_COUNT after {retries + 1} requests "
                                   f"{timeout_s:g} s apart")
    if count_msg.get_type() == "MISSION_ACK":
        raise _rejected(what, count_msg)

    items: list[MissionItem] = []
    for seq in range(count_msg.count):
        for _ in range(retries + 1):
            mav.mission_request_int_send(sysid, compid, seq, mission_type)
            # recv is done with the condition when it returns: ``seq`` is this item's (B023).
            m = link.recv({"MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"}, timeout_s,
                          lambda m: not_accepted(m) and (m.get_type() == "MISSION_ACK"
                                                         or m.seq == seq))  # noqa: B023
            if m is not None:
                break
        else:
            cancel()
            raise MissionTransferError(f"{what}: item {seq} of {count_msg.count} never came "
                                       f"({retries + 1} requests {timeout_s:g} s apart)")
        if m.get_type() == "MISSION_ACK":
            raise _rejected(f"{what} at item {seq}", m)
        items.append(MissionItem.from_message(m))
    mav.mission_ack_send(sysid, compid, MAV_MISSION_ACCEPTED, mission_type)
    return items


def clear(link: Link, mission_type: int = MISSION_TYPE_MISSION,
          timeout_s: float = TIMEOUT_S, retries: int = RETRIES) -> None:
    what = f"{_label(mission_type)} clear"
    link.drain()
    for _ in range(retries + 1):
        link.mav.mission_clear_all_send(link.target_system, link.target_component, mission_type)
        ack = link.recv("MISSION_ACK", timeout_s, _for_us(link, mission_type))
        if ack is not None:
            if ack.type != MAV_MISSION_ACCEPTED:
                raise _rejected(what, ack)
            return
    raise MissionTransferError(f"{what}: no MISSION_ACK after {retries + 1} tries "
                               f"{timeout_s:g} s apart")


def upload_plan(link: Link, plan: MissionPlan, **kwargs) -> list[int]:
    """Upload the mission, and the fence and rally lists when the plan has any (a vehicle
    without fence/rally support still takes a plain mission). Returns the types sent."""
    sent = []
    for mission_type in MISSION_TYPES:
        items = plan.items(mission_type)
        if mission_type == MISSION_TYPE_MISSION or items:
            upload(link, items, mission_type, **kwargs)
            sent.append(mission_type)
    return sent


def download_plan(link: Link, mission_types=MISSION_TYPES, home=None, **kwargs) -> MissionPlan:
    lists = {t: download(link, t, **kwargs) if t in mission_types else [] for t in MISSION_TYPES}
    return MissionPlan(*(lists[t] for t in MISSION_TYPES), home=home)
