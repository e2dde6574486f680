"""Hostile datagrams by kind, each with the LinkCounters field that must count it.

Frames are packed by pymavlink (a real MAVLink 2 encoder) and then broken, so the bytes are
what a faulty or malicious sender would put on the wire.
"""
from __future__ import annotations

import random

from pymavlink.dialects.v20 import common as mavlink2

INF, NAN = float("inf"), float("nan")


def packer(sysid: int = 250, compid: int = 190) -> mavlink2.MAVLink:
    return mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def frame(mav: mavlink2.MAVLink, msg) -> bytes:
    data = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return data


def _heartbeat():
    return mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_GCS, 8, 0, 0, 0, 3)


def garbage(mav, rng: random.Random, target: int) -> bytes:
    # No STX anywhere: only a bad-CRC/garbage count can explain it.
    return bytes(rng.choice([b for b in range(256) if b not in (0xFD, 0xFE)])
                 for _ in range(rng.randint(1, 300)))


def bad_crc(mav, rng, target) -> bytes:
    data = bytearray(frame(mav, _heartbeat()))
    data[-1] ^= 0x5A
    return bytes(data)


def truncated(mav, rng, target) -> bytes:
    data = frame(mav, mavlink2.MAVLink_command_long_message(
        target, 1, mavlink2.MAV_CMD_NAV_LAND, 0, 1, 2, 3, 4, 5, 6, 7))
    return data[:rng.randint(1, len(data) - 1)]


def oversized(mav, rng, target) -> bytes:
    """A HEARTBEAT whose length byte claims 40 bytes of payload (it has 9), CRC recomputed:
    only the length check can refuse it."""
    from fastcrc.crc16 import mcrf4xx
    body = bytearray(frame(mav, _heartbeat())[:-2])
    body[1] = 40
    body += bytes(rng.randrange(256) for _ in range(40 - (len(body) - 10)))
    crc = mcrf4xx(bytes([mavlink2.MAVLink_heartbeat_message.crc_extra]), mcrf4xx(bytes(body[1:])))
    return bytes(body) + crc.to_bytes(2, "little")


def unknown_id(mav, rng, target) -> bytes:
    """A well-formed frame (valid layout, CRC of some seed) for an id no dialect defines."""
    data = bytearray(frame(mav, _heartbeat()))
    data[7], data[8], data[9] = 0x39, 0x30, 0x0F   # 995385: unassigned
    return bytes(data)


def wrong_target(mav, rng, target) -> bytes:
    """NAV_LAND for another vehicle: obeying it would end the hover."""
    return frame(mav, mavlink2.MAVLink_command_long_message(
        (target + 100) % 255 or 1, 1, mavlink2.MAV_CMD_NAV_LAND, 0, 0, 0, 0, NAN, NAN, NAN, NAN))


def inf_command(mav, rng, target) -> bytes:
    """DO_REPOSITION to an infinite place, for us: must be DENIED, never flown."""
    return frame(mav, mavlink2.MAVLink_command_long_message(
        target, 1, mavlink2.MAV_CMD_DO_REPOSITION, 0, -1, 0, 0, NAN, INF, -INF, INF))


def nan_param(mav, rng, target) -> bytes:
    return frame(mav, mavlink2.MAVLink_param_set_message(
        target, 1, b"MPC_XY_CRUISE", NAN, mavlink2.MAV_PARAM_TYPE_REAL32))


def bad_sticks(mav, rng, target) -> bytes:
    return frame(mav, mavlink2.MAVLink_manual_control_message(target, -32768, 5000, -4000, 32000,
                                                              0))


def inf_setpoint(mav, rng, target) -> bytes:
    return frame(mav, mavlink2.MAVLink_set_position_target_local_ned_message(
        0, target, 1, mavlink2.MAV_FRAME_LOCAL_NED, 0, INF, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0))


# kind → (builder, the counter that must count it)
KINDS = {
    "garbage": (garbage, "bad_crc"),
    "bad_crc": (bad_crc, "bad_crc"),
    "truncated": (truncated, "truncated"),
    "oversized": (oversized, "oversized"),
    "unknown_id": (unknown_id, "unknown_id"),
    "wrong_target": (wrong_target, "wrong_target"),
    "inf_command": (inf_command, "bad_values"),
    "nan_param": (nan_param, "bad_values"),
    "bad_sticks": (bad_sticks, "bad_values"),
    "inf_setpoint": (inf_setpoint, "bad_values"),
}
FRAMING = ("garbage", "bad_crc", "truncated", "oversized", "unknown_id")


def mixed(n: int, target: int, seed: int = 1) -> list[tuple[str, bytes]]:
    """``n`` datagrams cycling through every kind, in a seeded random order."""
    rng = random.Random(seed)
    mav = packer()
    kinds = list(KINDS)
    out = []
    for i in range(n):
        kind = kinds[i % len(kinds)] if i < len(kinds) else rng.choice(kinds)
        out.append((kind, KINDS[kind][0](mav, rng, target)))
    return out
