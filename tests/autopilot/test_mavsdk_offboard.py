"""MAVSDK's Offboard plugin (the `mavsdk` package's native binding) flies a 5 m square by position
and a circle by velocity; when MAVSDK goes away the stream stops and PX4's offboard-loss
failsafe follows once COM_OF_LOSS_T has passed on the slower of the two clocks (faster than
real time the link's wall clock decides, slower the simulated one). A pymavlink ground
station watches modes, texts and ground truth."""
from __future__ import annotations

import asyncio
import math
import time

import pytest

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw  # noqa: E402

from quadsitl.modes import FlightMode
from quadsitl.ports import api_peer_port
from tests.stack import Vehicle

pytestmark = [pytest.mark.integration, pytest.mark.slow]
ALT_M = 5.0
SQUARE_M = 5.0
RADIUS_M, SPEED_MPS = 5.0, 2.0
LOSS_S = 1.0
SPEED = 5       # simulated seconds per wall second (see the test)
LATENCY_S = 2.5   # the failsafe's text reaching us on a loaded host, on either clock
STALL_S = 0.5     # simulated time between two of the script's setpoints that is a stall
RECOVERY_S = 4.0  # back on the circle after one: k = 0.8/s takes 3 m off to 0.1 m in 4 s


async def pumping(v: Vehicle):
    while True:
        v.pump()
        await asyncio.sleep(0.005)


async def until(v: Vehicle, predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        await asyncio.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}; texts {v.texts[-5:]}")


def here(v: Vehicle) -> tuple[float, float, float]:
    return v.truth[-1][1:]


async def fly(v: Vehicle) -> dict:
    pump = asyncio.create_task(pumping(v))
    out: dict = {"corners": [], "circle": [], "stalls_s": [], "judged_s": 0.0}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    sdk = Mavsdk(config)
    await sdk.__aenter__()
    try:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{api_peer_port(v.instance)}")
        system = await sdk.first_autopilot(timeout_s=30.0)
        telemetry, action, offboard = (TelemetryAsync(system), ActionAsync(system),
                                       OffboardAsync(system))
        async for h in telemetry.subscribe_health():
            if h.is_local_position_ok and h.is_armable:
                break
        await action.set_takeoff_altitude(ALT_M)
        await action.arm()
        await action.takeoff()
        await until(v, lambda: v.truth and -here(v)[2] > ALT_M - 0.3, 60, "takeoff")
        n0, e0, _ = here(v)
        # PX4 wants a setpoint before OFFBOARD: MAVSDK sends it and keeps streaming it.
        await offboard.set_position_ned(PositionNedYaw(n0, e0, -ALT_M, 0.0))
        await offboard.start()
        await until(v, lambda: v.custom_mode == FlightMode.OFFBOARD.custom_mode, 10, "OFFBOARD")
        for dn, de in ((SQUARE_M, 0.0), (SQUARE_M, SQUARE_M), (0.0, SQUARE_M), (0.0, 0.0)):
            target = (n0 + dn, e0 + de)
            await offboard.set_position_ned(PositionNedYaw(target[0], target[1], -ALT_M, 0.0))
            # until is done with the predicate when it returns: ``target`` is this corner's.
            await until(v, lambda: math.dist(here(v)[:2], target) < 0.3,  # noqa: B023
                        60, f"corner {target}")
            out["corners"].append((target, here(v)))
        # A circle by velocity: tangential speed plus a radial correction, from ground truth,
        # the vehicle's simulated clock deciding the angle (as a script on the vehicle's time).
        # The vehicle keeps flying the last setpoint whenever the script is descheduled: at 5×
        # a loaded host's 0.7 s of wall time is 3.5 s of straight flight, 3 m off the circle.
        # Such a stretch and the recovery after it are the host's, not the vehicle's; the
        # circle goes on until a whole lap has been flown with the script on time.
        centre = (n0 + RADIUS_M, e0)   # we are on the circle, at its southern point
        lap_s = 2 * math.pi * RADIUS_M / SPEED_MPS
        t_start = last_t = v.sim_time_s()
        judged_until = t_start + 0.2 * lap_s           # after the turn-in
        while out["judged_s"] < lap_s and v.sim_time_s() - t_start < 4 * lap_s:
            now = v.sim_time_s()
            gap_s, last_t = now - last_t, now
            if gap_s > STALL_S:
                out["stalls_s"].append(gap_s)
                judged_until = max(judged_until, now + RECOVERY_S)
            elif now >= judged_until:
                out["judged_s"] += gap_s
            n, e, _ = here(v)
            rn, re = n - centre[0], e - centre[1]
            r = math.hypot(rn, re) or 1e-6
            tn, te = -re / r, rn / r                       # counter-clockwise tangent
            k = 0.8 * (RADIUS_M - r)
            await offboard.set_velocity_ned(VelocityNedYaw(SPEED_MPS * tn + k * rn / r,
                                                           SPEED_MPS * te + k * re / r, 0.0, 0.0))
            if now >= judged_until:
                out["circle"].append(r)
            await asyncio.sleep(0.02)
        out["stop_started"] = (time.monotonic(), v.sim_time_s())   # (wall s, simulated s)
    finally:
        await sdk.__aexit__(None, None, None)   # mavsdk_server ends: the stream stops
        out["stop_done"] = (time.monotonic(), v.sim_time_s())
        try:
            await until(v, lambda: "Failsafe activated: No offboard signal" in v.texts,
                        LOSS_S + 30, "the offboard failsafe")
            out["failsafe_at"] = (time.monotonic(), v.sim_time_s())
        finally:
            pump.cancel()
    return out


def test_mavsdk_offboard_square_by_position_circle_by_velocity_and_loss_failsafe(vehicle_factory):
    # The circle's setpoints stream at 50 Hz of wall time, as a script's would: at a bounded
    # speed they come ten times a simulated second whatever the host. At max speed a fast host
    # (40× and more) saw one a simulated second and the circle only in a score of samples.
    v = vehicle_factory(ap_args=("--param", f"COM_OF_LOSS_T={LOSS_S}"), speed=str(SPEED))
    r = asyncio.run(fly(v))
    for target, reached in r["corners"]:
        assert math.dist(target, reached[:2]) < 0.3
        assert abs(-reached[2] - ALT_M) < 0.5
    assert len(r["corners"]) == 4
    radii = r["circle"]
    print(f"circle: {r['judged_s']:.1f} s judged, stalls (simulated s) {r['stalls_s']}")
    assert r["judged_s"] >= 2 * math.pi * RADIUS_M / SPEED_MPS, r["stalls_s"]
    assert len(radii) > 20
    assert max(abs(x - RADIUS_M) for x in radii) < 1.0, (min(radii), max(radii))
    # The stream ran until we stopped (MAVSDK re-sends the last setpoint at 20 Hz) and had
    # stopped once mavsdk_server was gone. The failsafe needs COM_OF_LOSS_T on both clocks:
    # not before it had passed in wall time after the stop began (on simulated time alone
    # it would come after a fifth of it at 5×; 0.3 s for a late last setpoint) …
    wall_s, sim_s = (a - b for a, b in zip(r["failsafe_at"], r["stop_started"]))
    assert wall_s >= LOSS_S - 0.3, (wall_s, sim_s)
    # … and once it had passed on the slower clock after the stream was gone, but for the
    # text's way to us (a timeout scaled by the speed factor would be 5 s of wall time).
    wall_s, sim_s = (a - b for a, b in zip(r["failsafe_at"], r["stop_done"]))
    assert min(wall_s, sim_s) <= LOSS_S + LATENCY_S, (wall_s, sim_s)
    print(f"offboard loss: the failsafe {wall_s:.2f} s wall, {sim_s:.2f} s simulated after "
          f"mavsdk_server was gone")
    v.wait(lambda: v.custom_mode == FlightMode.LOITER.custom_mode, 10, "Hold after the loss")
    assert "Failsafe: switching to Hold" in v.texts
