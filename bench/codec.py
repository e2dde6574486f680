"""MAVLink encode/decode cost per message: the hot-path codec (quadsitl.mavlink_fast) against
pymavlink's, for the four HIL messages of the lockstep link, on the same field values and
the same bytes (the codec's frames are byte-identical to pymavlink's; the test suite proves it).

encode: one frame from field values (pymavlink: ``msg.pack(mav)`` of a built message, as the
links send it; fast: ``codec.frame``). decode: one datagram holding that frame to a message
object (pymavlink: ``parse_buffer``; fast: ``split_frames`` + ``codec.decode``, the path
quadsitl.mavlink_udp takes). Best of five repeats, µs per message.

Usage: python bench/codec.py [--n N]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from quadsitl import mavlink_fast as fast  # noqa: E402
from quadsitl.mavlink_fast import HEADER_LEN, split_frames  # noqa: E402

# Field values in the pymavlink constructor's order, as the simulator/autopilot send them.
SAMPLES = {
    "HIL_SENSOR": (fast.HIL_SENSOR, mavlink2.MAVLink_hil_sensor_message,
                   (123_456_789, 0.01, -0.02, -9.81, 0.001, -0.002, 0.003, 0.21, 0.01, 0.42,
                    955.3, 0.0, 488.2, 21.5, 0x1FFF, 0)),
    "HIL_ACTUATOR_CONTROLS": (fast.HIL_ACTUATOR_CONTROLS,
                              mavlink2.MAVLink_hil_actuator_controls_message,
                              (123_456_789, [0.61, 0.62, 0.6, 0.63] + [0.0] * 12, 129, 1)),
    "HIL_GPS": (fast.HIL_GPS, mavlink2.MAVLink_hil_gps_message,
                (123_456_789, 3, 473_977_420, 85_455_940, 488_000, 80, 120, 5, 3, -2, 0, 30,
                 12, 0, 0)),
    "HIL_STATE_QUATERNION": (fast.HIL_STATE_QUATERNION,
                             mavlink2.MAVLink_hil_state_quaternion_message,
                             (123_456_789, [1.0, 0.0, 0.0, 0.0], 0.01, 0.02, 0.03, 473_977_420,
                              85_455_940, 498_000, 50, -20, 1, 120, 0, 0, 0, 0)),
}


def _best_us(fn, n: int) -> float:
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def codec_costs(n: int = 20_000) -> list[dict]:
    """Per message: encode and decode µs, pymavlink's and the fast codec's."""
    out = []
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    for name, (codec, cls, values) in SAMPLES.items():
        msg = cls(*values)
        frame = codec.frame(0, 1, 1, *values)
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True

        def fast_decode(frame=frame, codec=codec):
            for start, end, _ in split_frames(frame):
                codec.decode(frame[start + HEADER_LEN:end - 2], frame[start + 4],
                             frame[start + 5], frame[start + 6])

        # Each lambda is timed here, before the loop moves on: the loop variables it reads
        # (B023) are still this message's.
        out.append({
            "message": name,
            "encode_pymavlink_us": _best_us(lambda: msg.pack(mav), n),  # noqa: B023
            "encode_fast_us": _best_us(lambda: codec.frame(0, 1, 1, *values), n),  # noqa: B023
            "decode_pymavlink_us": _best_us(lambda: parser.parse_buffer(frame), n),  # noqa: B023
            "decode_fast_us": _best_us(fast_decode, n),
        })
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20_000, help="messages per timing")
    args = ap.parse_args()
    print(f"{'message':<24}{'encode µs pymavlink / fast':>28}{'×':>6}"
          f"{'decode µs pymavlink / fast':>30}{'×':>6}")
    for r in codec_costs(args.n):
        print(f"{r['message']:<24}{r['encode_pymavlink_us']:>18.2f} / {r['encode_fast_us']:<7.2f}"
              f"{r['encode_pymavlink_us'] / r['encode_fast_us']:>6.1f}"
              f"{r['decode_pymavlink_us']:>20.2f} / {r['decode_fast_us']:<7.2f}"
              f"{r['decode_pymavlink_us'] / r['decode_fast_us']:>6.1f}")


if __name__ == "__main__":
    main()
