"""Live text status of a vehicle:

    python -m gcs_scripts.watch --connect udpout:127.0.0.1:18570 [--once]

Mode (PX4's name), armed, landed state, position and altitude, battery, GPS, mission progress
and the last STATUSTEXT: one line redrawn in place on a terminal, plain lines otherwise (one
per change, at most one a second). ``--once`` collects a few seconds of telemetry, prints one
line and exits. A live watch keeps going through a silent link (it says so) until Ctrl-C.
Exit status: 0 (Ctrl-C ends a live watch with 0 too), 1 no vehicle heartbeat or a link error,
2 bad command line.
"""
from __future__ import annotations

import argparse
import sys
import time

from gcs_scripts.link import LinkError, connect
from gcs_scripts.progress import StatusOutput, Telemetry, mode_label
from gcs_scripts.tool import EXIT_FAILED, add_link_arguments

PROG = "python -m gcs_scripts.watch"
# What a complete status needs; most come at 1 Hz, so --once waits up to ONCE_WAIT_S for them.
ONCE_TYPES = {"HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT",
              "GPS_RAW_INT", "MISSION_CURRENT"}
ONCE_WAIT_S = 3.0
LINK_LOST_S = 3.0   # wall seconds without telemetry before the line says so


def status_line(t: Telemetry) -> str:
    parts = [mode_label(t.mode) if t.mode else "mode unknown", t.armed_text(), t.landed_text(),
             t.position_text(), t.battery_text(), t.gps_text(), t.mission_text()]
    if t.last_text:
        parts.append(f"last message: {t.last_text}")
    return " | ".join(parts)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description="Show a vehicle's status live: mode, armed, landed state, "
                               "position, battery, GPS, mission progress, last STATUSTEXT.")
    add_link_arguments(p)
    p.add_argument("--once", action="store_true",
                   help=f"print one status line (after up to {ONCE_WAIT_S:g} s of telemetry) "
                        "and exit")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = StatusOutput()
    t = Telemetry()
    try:
        with connect(args.connect, args.heartbeat_timeout) as link:
            started = last_heard = time.monotonic()
            while True:
                m = link.recv(Telemetry.TYPES, 0.1)
                now = time.monotonic()
                if m is not None:
                    t.update(m)
                    last_heard = now
                    if m.get_type() == "STATUSTEXT" and not args.once:
                        out.event(f"vehicle: {m.text}")
                if args.once:
                    if ONCE_TYPES <= t.seen or now - started >= ONCE_WAIT_S:
                        print(status_line(t), flush=True)
                        return 0
                    continue
                line = status_line(t)
                if now - last_heard > LINK_LOST_S:
                    line = f"NO TELEMETRY for {now - last_heard:.0f} s | last: {line}"
                out.status(line)
    except LinkError as exc:
        out.close()
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        out.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
