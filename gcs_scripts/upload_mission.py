"""Upload a mission file to a vehicle (and optionally read it back):

    python -m gcs_scripts.upload_mission --connect udpout:127.0.0.1:18570 \\
        mission_files/quadrotor_model_square.plan --download /tmp/on_vehicle.plan

Exit status 0 on success, 1 if the vehicle refused (the MAV_MISSION_RESULT is printed) or did
not answer, 2 for a bad file or command line.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from gcs_scripts import mission_client
from gcs_scripts.link import connect
from gcs_scripts.mission_file import MissionFileError, read_mission_file, write_mission_file
from gcs_scripts.mission_plan import MISSION_TYPE_NAMES, MISSION_TYPES
from gcs_scripts.tool import add_link_arguments, run

PROG = "python -m gcs_scripts.upload_mission"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Upload a QGroundControl .plan or QGC WPL 110 .waypoints file with the "
                    "MAVLink mission protocol: the mission always, the geofence and rally "
                    "points when the file has any.")
    add_link_arguments(p)
    p.add_argument("file", nargs="?", metavar="FILE", help="mission file to upload")
    p.add_argument("--download", metavar="OUT",
                   help="afterwards, download what the vehicle holds into OUT (.plan or "
                        ".waypoints; planned home taken from FILE)")
    p.add_argument("--clear", action="store_true",
                   help="first clear the vehicle's mission, fence and rally points "
                        "(MISSION_CLEAR_ALL); with no FILE, only clear")
    p.add_argument("--timeout", type=float, default=mission_client.TIMEOUT_S, metavar="S",
                   help=f"resend after this long without an answer (default "
                        f"{mission_client.TIMEOUT_S} s)")
    p.add_argument("--retries", type=int, default=mission_client.RETRIES, metavar="N",
                   help=f"resends before giving up (default {mission_client.RETRIES})")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.file is None and not args.clear:
        parser.error("give a FILE to upload, or --clear")
    if args.download and args.file is None:
        parser.error("--download needs a FILE")

    def body() -> int:
        plan = read_mission_file(args.file) if args.file else None   # bad file: before linking
        timing = {"timeout_s": args.timeout, "retries": args.retries}
        with connect(args.connect, args.heartbeat_timeout) as link:
            if args.clear:
                for mission_type in MISSION_TYPES:
                    mission_client.clear(link, mission_type, **timing)
                print(f"cleared mission, fence and rally on system {link.target_system}")
            if plan is None:
                return 0
            sent = mission_client.upload_plan(link, plan, **timing)
            print(f"uploaded {args.file} to system {link.target_system}: " + ", ".join(
                f"{len(plan.items(t))} {MISSION_TYPE_NAMES[t]} items" for t in sent))
            if args.download:
                back = replace(mission_client.download_plan(link, sent, **timing),
                               home=plan.home, cruise_speed_mps=plan.cruise_speed_mps,
                               hover_speed_mps=plan.hover_speed_mps)
                write_mission_file(back, args.download)
                print(f"downloaded to {args.download}: " + ", ".join(
                    f"{len(back.items(t))} {MISSION_TYPE_NAMES[t]} items" for t in sent))
        return 0

    return run(PROG, body, input_errors=(MissionFileError,),
               failures=(mission_client.MissionTransferError,))


if __name__ == "__main__":
    sys.exit(main())
