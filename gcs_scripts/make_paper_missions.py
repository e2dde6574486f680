"""Generate the source papers' missions:
``python -m gcs_scripts.make_paper_missions --out mission_files``.

Each path of :mod:`gcs_scripts.paper_paths` becomes ``NAME.plan`` and ``NAME.waypoints`` around
PX4's default SITL home: NAV_TAKEOFF at home to the path altitude, the waypoints (frame
GLOBAL_RELATIVE_ALT_INT), NAV_LAND at the last one. The output is deterministic, so the
committed files can be checked against a fresh run.
"""
from __future__ import annotations

import argparse
import math
import os
import sys

from gcs_scripts.mission_file import write_mission_file
from gcs_scripts.mission_plan import (NAV_LAND, NAV_LOITER_TIME, NAV_TAKEOFF, NAV_WAYPOINT,
                                      WAYPOINT_FRAME, HomePosition, MissionFileError, MissionPlan,
                                      coordinate_e7)
from gcs_scripts.paper_paths import PAPER_PATHS, PaperPath
from quadsitl.geodesy import LocalTangentPlane
from quadsitl.mission_item import MissionItem

PX4_DEFAULT_HOME = HomePosition(47.397742, 8.545594, 488.0)
YAW_UNCHANGED = math.nan     # MAVLink: NaN yaw = keep the vehicle's heading / system default


def _position(ltp: LocalTangentPlane, north_m: float, east_m: float, alt_m: float
              ) -> tuple[int, int]:
    lat_deg, lon_deg, _ = ltp.geodetic_from_ned(north_m, east_m, -alt_m)
    return coordinate_e7(lat_deg, 90.0, "latitude"), coordinate_e7(lon_deg, 180.0, "longitude")


def mission_from_path(path: PaperPath, home: HomePosition = PX4_DEFAULT_HOME) -> MissionPlan:
    ltp = LocalTangentPlane(home.lat_deg, home.lon_deg, home.alt_amsl_m)
    alt = path.altitude_m
    hx, hy = _position(ltp, 0.0, 0.0, 0.0)
    items = [MissionItem(0, WAYPOINT_FRAME, NAV_TAKEOFF, param4=YAW_UNCHANGED, x=hx, y=hy,
                         z=alt)]
    for north_m, east_m in path.waypoints:
        x, y = _position(ltp, north_m, east_m, alt)
        if path.hold_s > 0:
            items.append(MissionItem(len(items), WAYPOINT_FRAME, NAV_LOITER_TIME,
                                     param1=path.hold_s, param4=YAW_UNCHANGED, x=x, y=y, z=alt))
        else:
            items.append(MissionItem(len(items), WAYPOINT_FRAME, NAV_WAYPOINT,
                                     param4=YAW_UNCHANGED, x=x, y=y, z=alt))
    last = items[-1]
    items.append(MissionItem(len(items), WAYPOINT_FRAME, NAV_LAND, param4=YAW_UNCHANGED,
                             x=last.x, y=last.y, z=0.0))
    return MissionPlan(items, home=home)


def write_paper_missions(out_dir: str) -> list[str]:
    os.makedirs(out_dir, exist_ok=True)
    written = []
    for path in PAPER_PATHS:
        plan = mission_from_path(path)
        for suffix in (".plan", ".waypoints"):
            target = os.path.join(out_dir, path.name + suffix)
            write_mission_file(plan, target)
            written.append(target)
    return written


def main(argv: list[str] | None = None,
         prog: str = "python -m gcs_scripts.make_paper_missions") -> int:
    p = argparse.ArgumentParser(
        prog=prog,
        description="Write the source papers' paths (square, cross, lemniscate, circles, "
                    "figure-eight, 1 m hover) as QGroundControl .plan and QGC WPL 110 "
                    ".waypoints files around PX4's default home (47.397742, 8.545594, 488 m).")
    p.add_argument("--out", default="mission_files", metavar="DIR",
                   help="output directory (default mission_files)")
    args = p.parse_args(argv)
    try:
        for target in write_paper_missions(args.out):
            print(target)
    except (MissionFileError, OSError) as exc:
        print(f"{prog.rsplit('.', 1)[-1]}: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
