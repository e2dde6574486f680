"""The bench's standard mission: ``bench/bench_120s.plan``, about 120 s of simulated flight.

Takeoff to 10 m, two laps of a 50 m × 30 m rectangle (the second by DO_JUMP), a 15 s loiter
over home, land: climbs, cruise legs at MPC_XY_CRUISE, corners, a hover and a descent, so
every controller's cascade and the whole mission executor are in the figures. It lives here
rather than in mission_files/, whose contents are exactly what make_paper_missions writes.
The file is generated: ``python bench/mission.py [--out PATH]`` rewrites it; the bench test
checks the committed file is what this writes.

``quick_plan`` keeps the takeoff and the landing (≈ 15 s simulated): the same
code path, for ``--quick``.
"""
from __future__ import annotations

import math
import os
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from gcs_scripts.make_paper_missions import PX4_DEFAULT_HOME  # noqa: E402
from gcs_scripts.mission_file import read_mission_file, write_mission_file  # noqa: E402
from gcs_scripts.mission_plan import MissionPlan  # noqa: E402
from quadsitl import mission_item as mi  # noqa: E402
from quadsitl.geodesy import LocalTangentPlane  # noqa: E402

PLAN_PATH = os.path.join(REPO, "bench", "bench_120s.plan")
ALT_M = 10.0
CORNERS_NE_M = ((50.0, 0.0), (50.0, 30.0), (0.0, 30.0), (0.0, 0.0))
LOITER_S = 15.0
FRAME = mi.FRAME_GLOBAL_RELATIVE_ALT_INT


def standard_plan() -> MissionPlan:
    home = PX4_DEFAULT_HOME
    ltp = LocalTangentPlane(home.lat_deg, home.lon_deg, home.alt_amsl_m)

    def at(n_m: float, e_m: float) -> tuple[int, int]:
        lat, lon, _ = ltp.geodetic_from_ned(n_m, e_m, -ALT_M)
        return round(lat * 1e7), round(lon * 1e7)

    hx, hy = at(0.0, 0.0)
    items = [mi.MissionItem(0, FRAME, mi.NAV_TAKEOFF, param4=math.nan, x=hx, y=hy, z=ALT_M)]
    for n_m, e_m in CORNERS_NE_M:
        x, y = at(n_m, e_m)
        items.append(mi.MissionItem(len(items), FRAME, mi.NAV_WAYPOINT, param4=math.nan,
                                    x=x, y=y, z=ALT_M))
    # One repeat: DO_JUMP's param1 is the item to jump to, param2 how many times.
    items.append(mi.MissionItem(len(items), mi.FRAME_MISSION, mi.DO_JUMP, param1=1, param2=1))
    items.append(mi.MissionItem(len(items), FRAME, mi.NAV_LOITER_TIME, param1=LOITER_S,
                                param4=math.nan, x=hx, y=hy, z=ALT_M))
    items.append(mi.MissionItem(len(items), FRAME, mi.NAV_LAND, param4=math.nan, x=hx, y=hy,
                                z=0.0))
    return MissionPlan(items, home=home)


def quick_plan(plan: MissionPlan) -> MissionPlan:
    """Takeoff and the landing (renumbered): a smoke run's flight, ≈ 15 s simulated."""
    keep = (plan.mission[0], plan.mission[-1])
    return MissionPlan([item.with_seq(k) for k, item in enumerate(keep)], home=plan.home)


def load(quick: bool = False) -> MissionPlan:
    plan = read_mission_file(PLAN_PATH)
    return quick_plan(plan) if quick else plan


if __name__ == "__main__":
    out = sys.argv[sys.argv.index("--out") + 1] if "--out" in sys.argv else PLAN_PATH
    write_mission_file(standard_plan(), out)
    print(f"wrote {out}")
