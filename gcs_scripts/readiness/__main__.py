"""python -m gcs_scripts.readiness --connect URL [--profile FILE] [--junit OUT.xml] [--json OUT]
[--flight] [--reboot];  python -m gcs_scripts.readiness --compare A.json B.json [--out FILE.md]

Works against any MAVLink vehicle and commands no motion unless --flight is given (--reboot
restarts the flight controller to prove parameters persist). Exit status 0 when no check
fails, 1 when one does, 2 for bad input (profile, files)."""
from __future__ import annotations

import argparse
import json
import sys
import time

from gcs_scripts.link import connect
from gcs_scripts.readiness import checks, flight
from gcs_scripts.readiness.profile import ProfileError, load_profile
from gcs_scripts.readiness.result import compare, summary, to_json, to_junit, to_table
from gcs_scripts.tool import EXIT_BAD_INPUT, EXIT_FAILED, add_signing_argument, run

PROG = "python -m gcs_scripts.readiness"
LISTENING = (checks.check_heartbeat, checks.check_mavlink2_signing, checks.check_telemetry_rates,
             checks.check_sys_status, checks.check_estimator, checks.check_home)
ASKING = (checks.check_capabilities, checks.check_param_round_trip,
          checks.check_mission_round_trip, checks.check_command_acks, checks.check_timesync,
          checks.check_failsafes)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Check, item by item, that a vehicle and "
                                "its scripts are ready for a hardware swap.")
    p.add_argument("--compare", nargs=2, metavar=("A.json", "B.json"),
                   help="no vehicle: print two --json reports side by side (Markdown)")
    p.add_argument("--labels", nargs=2, default=("SITL", "hardware"), metavar=("A", "B"))
    p.add_argument("--out", metavar="FILE", help="with --compare: write the table here too")
    p.add_argument("--connect", metavar="URL",
                   help="vehicle link, e.g. udpout:127.0.0.1:18570 (quadsitl/PX4 SITL)")
    add_signing_argument(p)
    p.add_argument("--heartbeat-timeout", type=float, default=10.0, metavar="S")
    p.add_argument("--profile", metavar="FILE", help="readiness profile (TOML)")
    p.add_argument("--junit", metavar="OUT.xml", help="write JUnit XML")
    p.add_argument("--json", metavar="OUT.json", help="write the results as JSON")
    p.add_argument("--flight", action="store_true",
                   help="also fly: arm, take off, hold, land, then the profile's missions")
    p.add_argument("--reboot", action="store_true",
                   help="also reboot the vehicle to check that a parameter persists")
    return p


def _read_json(path: str) -> dict:
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def _compare(args) -> int:
    try:
        a, b = (_read_json(path) for path in args.compare)
    except (OSError, ValueError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    table = compare(a, b, *args.labels)
    print(table, end="")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(table)
    return 0


def check_vehicle(url: str, profile, flight_too: bool = False, reboot: bool = False,
                  heartbeat_timeout_s: float = 10.0):
    """All checks against the vehicle at ``url``: (results, meta)."""
    results = []
    with connect(url, heartbeat_timeout_s) as link:
        s = checks.Session(link, profile, url)
        s.listen(profile.listen_s)
        hb = s.latest("HEARTBEAT")
        s.autopilot = hb.autopilot if hb is not None else 0
        results += [c(s) for c in LISTENING]
        results += [c(s) for c in ASKING]
        results += flight.check_scripts(s)
        if flight_too:
            results.append(flight.check_takeoff_hold_land(s))
            results += flight.check_missions(s)
        if reboot:   # last: the vehicle realigns after it
            results.append(checks.check_param_persistence(s))
        meta = {"url": url, "system": link.target_system, "autopilot": s.autopilot,
                "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "flight": flight_too,
                "reboot": reboot}
    return results, meta


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.compare:
        return _compare(args)
    if not args.connect:
        parser.error("--connect URL is required (or --compare A.json B.json)")

    def body() -> int:
        profile = load_profile(args.profile)
        results, meta = check_vehicle(args.connect, profile, args.flight, args.reboot,
                                      args.heartbeat_timeout)
        print(to_table(results), flush=True)
        if args.json:
            with open(args.json, "w", encoding="utf-8") as f:
                f.write(to_json(results, meta))
        if args.junit:
            with open(args.junit, "w", encoding="utf-8") as f:
                f.write(to_junit(results))
        return 0 if summary(results)["ready"] else EXIT_FAILED

    return run(PROG, body, input_errors=(ProfileError,))


if __name__ == "__main__":
    sys.exit(main())
