"""The autopilot on its default airframe and default gains flies frames it was never told about,
as PX4 flies a frame it was never tuned on: every airframe of the simulator's zoo takes off to
5 m, holds 30 s, flies a square mission and lands, over real UDP. It learns each frame's hover
thrust in flight (the hover thrust estimator, HTE_HOVER in telemetry): within 5 % of the
frame's true hover command after 10 s of hover. It never disarms in the air. Every other frame
flies with a simulator that stamps its sensors from the Unix epoch, so both time origins are
flown by frames light and heavy (one flight a frame: the suite's time is a budget)."""
from __future__ import annotations

import math

import pytest

from quadsitl.modes import FlightMode
from quadsitl import mission_item as mi
from quadsitl.airframe import available_airframes, hover_command, load_airframe
from quadsitl.geodesy import LocalTangentPlane
from tests.autopilot.test_mission_flight import set_mode, upload
from tests.stack import MAV

pytestmark = [pytest.mark.integration, pytest.mark.slow]
ALT_M = 5.0
LEG_M = 10.0
HOLD_S = 30.0
EPOCH_US = 1_798_000_000_000_000
ZOO = [name for name in available_airframes() if name != "quad_x_450"]   # 450: the default
# (frame, time origin): alternating, so each origin flies at least one light and one heavy frame.
ZOO_FLIGHTS = [pytest.param(frame, EPOCH_US if k % 2 else 0,
                            id=f"{frame}-{'epoch' if k % 2 else 'origin0'}")
               for k, frame in enumerate(sorted(ZOO))]


def square_items(home: LocalTangentPlane) -> list[mi.MissionItem]:
    gra, nan = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, math.nan
    places = ((mi.NAV_TAKEOFF, 0.0, 0.0), (mi.NAV_WAYPOINT, LEG_M, 0.0),
              (mi.NAV_WAYPOINT, LEG_M, LEG_M), (mi.NAV_WAYPOINT, 0.0, LEG_M),
              (mi.NAV_WAYPOINT, 0.0, 0.0), (mi.NAV_LAND, 0.0, 0.0))
    out = []
    for seq, (cmd, n, e) in enumerate(places):
        lat, lon, _ = home.geodetic_from_ned(n, e, 0.0)
        out.append(mi.MissionItem(seq, gra, cmd, param4=nan, x=round(lat * 1e7),
                                  y=round(lon * 1e7), z=0.0 if cmd == mi.NAV_LAND else ALT_M))
    return out


@pytest.mark.parametrize("frame, origin_us", ZOO_FLIGHTS)
def test_default_autopilot_flies_every_zoo_frame_and_learns_its_hover_thrust(
        vehicle_factory, frame, origin_us):
    sim_args = ("--airframe", frame)
    if origin_us:
        sim_args += ("--time-origin-us", str(origin_us))
    v = vehicle_factory(sim_args=sim_args)
    hte: dict[str, float] = {}
    pump = v.pump

    def pump_and_listen():
        start = len(v.log)
        pump()
        for m in v.log[start:]:
            if m.get_type() == "NAMED_VALUE_FLOAT" and m.name.startswith("HTE_"):
                hte[m.name] = m.value
    v.pump = pump_and_listen

    v.wait_prearm_ok()
    home = v.wait_message("HOME_POSITION", timeout_s=30)
    home_ltp = LocalTangentPlane(home.latitude * 1e-7, home.longitude * 1e-7,
                                 home.altitude * 1e-3)
    items = square_items(home_ltp)
    assert upload(v, items) == MAV.MAV_MISSION_ACCEPTED

    # Take off, hover 10 s: what it learned by then is the command its mixer gives for the
    # learned hover thrust (thrust quadratic in command, THR_MDL_FAC = 1), against the
    # frame's true hover command.
    v.take_off(ALT_M, settle_s=10.0)
    truth = hover_command(load_airframe(frame))
    learned = math.sqrt(hte["HTE_HOVER"])
    assert hte["HTE_VALID"] == 1.0
    assert abs(learned / truth - 1.0) < 0.05, (frame, learned, truth)
    # The 30 s hold, judged around where it holds.
    held = v.fly_for(HOLD_S)
    assert v.armed and not v.disarms
    n0 = sum(s[1] for s in held) / len(held)
    e0 = sum(s[2] for s in held) / len(held)
    d0 = sum(s[3] for s in held) / len(held)
    worst = max(math.dist((n, e, d), (n0, e0, d0)) for _, n, e, d in held)
    assert worst < 0.5, (frame, worst)
    assert abs(-d0 - ALT_M) < 0.5, (frame, d0)
    print(f"{frame}: hover command learned {learned:.3f}, true {truth:.3f}; hold worst "
          f"{worst:.2f} m")

    # The square, then the landing: touchdown ≤ 1 m/s and the disarm on the ground only.
    mark = len(v.log)
    assert set_mode(v, FlightMode.MISSION) == MAV.MAV_RESULT_ACCEPTED
    v.wait_message("MISSION_ITEM_REACHED", lambda m: m.seq == 4, since=mark, timeout_s=300)
    v.wait(lambda: not v.armed, 300, "the landing's disarm")
    v.fly_for(1.0)
    assert len(v.disarms) == 1 and v.disarms[0][1] < 0.3, (v.disarms, v.disarm_clocks,
                                                           v.foreign)
    assert v.sim_values.get("TD_MAX", math.inf) <= 1.0, v.sim_values


@pytest.mark.parametrize("ctrl", [1, 2], ids=["composite", "nmpc"])
def test_a_model_based_controller_stands_down_on_a_frame_it_was_not_built_for(
        vehicle_factory, ctrl):
    # The composite's channel models and the NMPC's rigid body are the configured 1.5 kg
    # frame's; the heavy lifter (4 kg, hover command 0.79) is not it. Once the hover thrust
    # learned says so, the PID flies, and the vehicle says why.
    v = vehicle_factory(sim_args=("--airframe", "quad_x_heavy"),
                        ap_args=("--param", f"QS_CTRL={ctrl}"))
    v.take_off(ALT_M, settle_s=8.0)
    name = {1: "COMPOSITE", 2: "NMPC"}[ctrl]
    assert any(t.startswith(f"{name} off, PID flies: hover 0.6") for t in v.texts), v.texts
    fly = v.wait_message("NAMED_VALUE_FLOAT", lambda m: m.name == "QS_FLY")
    assert fly.value == 0.0                                   # the PID makes the commands
    held = v.fly_for(10.0)
    assert all(abs(-d - ALT_M) < 0.5 for _, _, _, d in held)
    assert v.armed and not v.disarms
