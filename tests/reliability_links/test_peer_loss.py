"""One side of the HIL link dies (SIGKILL): the other says so within a bound, never hangs
silently, and takes up a new peer.

The simulator, in lockstep, cannot go on without the autopilot's answers: it says so on stderr
after --autopilot-timeout and waits (physics frozen, as Gazebo's lockstep) for it or a new one,
or exits with status 3 if told to. The autopilot notices the sensor stream stopping on a wall
clock timer (its simulated clock stopped with the simulator), says so to the ground station
and on stderr, marks its sensors unhealthy and goes on serving the ground station; a new
simulator (its clock starts again) gets a flight stack started afresh. A paused simulator is
not a dead one.
"""
from __future__ import annotations

import time

import pytest
from pymavlink import mavutil

from quadsitl.ports import instance_ports
from tests.conftest import free_instance
from tests.reliability_links.pair import pump_for, wait_exit
from tests.stack import MAV, Vehicle, autopilot_args, simulator_args

pytestmark = [pytest.mark.integration, pytest.mark.slow]
SAY_WITHIN_S = 15.0     # a generous bound on a loaded machine: the timeouts are 1 s and 2 s
GYRO = MAV.MAV_SYS_STATUS_SENSOR_3D_GYRO


def autopilot(spawn_logged, i: int, name: str = "autopilot"):
    return spawn_logged(name, *autopilot_args(i))


def simulator(spawn_logged, i: int, *args: str, name: str = "simulator"):
    return spawn_logged(name, *simulator_args(i, "--autopilot-timeout", "1", *args))


@pytest.fixture
def vehicles():
    made: list[Vehicle] = []

    def attach(i: int) -> Vehicle:
        made.append(Vehicle(i))
        return made[-1]

    yield attach
    for v in made:
        v.close()


def test_simulator_says_a_killed_autopilot_is_silent_and_carries_on_with_a_new_one(
        spawn_logged, vehicles):
    i = free_instance()
    ap = autopilot(spawn_logged, i)
    sim = simulator(spawn_logged, i)
    v = vehicles(i)
    v.wait(lambda: v.sim_time_s() > 2.0, 60, "simulated time")
    ap.kill()
    sim.wait_output("autopilot silent for", SAY_WITHIN_S, v)
    assert "— waiting" in sim.output() and sim.popen.poll() is None
    frozen_s = v.sim_time_s()
    pump_for(v, 1.5)            # physics stays where it stopped
    assert v.sim_time_s() - frozen_s < 0.2
    autopilot(spawn_logged, i, name="autopilot2")
    sim.wait_output("autopilot answering again", 60, v)
    v.wait(lambda: v.sim_time_s() > frozen_s + 2.0, 60, "simulated time going on")


def test_simulator_told_to_exit_on_a_lost_autopilot_exits_with_status_3(spawn_logged,
                                                                        vehicles):
    i = free_instance()
    ap = autopilot(spawn_logged, i)
    sim = simulator(spawn_logged, i, "--on-autopilot-loss", "exit")
    v = vehicles(i)
    v.wait(lambda: v.sim_time_s() > 1.0, 60, "simulated time")
    ap.kill()
    assert wait_exit(sim, SAY_WITHIN_S, v) == 3
    assert "autopilot silent for" in sim.output() and "— exiting" in sim.output()


def test_autopilot_says_sensors_lost_keeps_serving_and_starts_afresh_on_a_new_simulator(
        spawn_logged, vehicles):
    i = free_instance()
    ap = autopilot(spawn_logged, i)
    sim = simulator(spawn_logged, i)
    v = vehicles(i)
    v.take_off(4.0, settle_s=1.0)
    sim.kill()
    v.wait(lambda: "Sensors lost: no data from the simulator" in v.texts, SAY_WITHIN_S,
           "the sensor loss said")
    ap.wait_output("sensors lost", 30.0)
    # Unhealthy sensors in SYS_STATUS, as with a dead IMU; the ground station still served.
    v.wait_message("SYS_STATUS", lambda m: not m.onboard_control_sensors_health & GYRO,
                   timeout_s=30.0)    # (the wall-clock keep-alive's: simulated time stopped)
    assert v.set_param("MPC_XY_CRUISE", 6.0) == 6.0
    simulator(spawn_logged, i, name="simulator2")
    v.wait(lambda: "New simulator: flight stack restarted" in v.texts, 60, "the restart")
    assert "a new simulator" in ap.output()
    v.wait(lambda: not v.armed, 30, "disarmed: that flight is over")
    mark = len(v.log)
    v.wait_message("SYS_STATUS", since=mark)   # fresh health from the new sensors
    v.take_off(3.0, settle_s=1.0)               # and it flies again on the new simulator
    assert v.truth_alt_m() > 2.5
    assert v.set_param("MPC_XY_CRUISE", 7.0) == 7.0   # parameters were kept throughout


def test_a_paused_simulator_is_not_taken_for_a_lost_one(spawn_logged, vehicles):
    i = free_instance()
    ap = autopilot(spawn_logged, i)
    simulator(spawn_logged, i, "--param", "SIM_PAUSE_T=9")
    v = vehicles(i)
    v.wait(lambda: v.sim_values.get("PAUSED") == 1.0, 60, "the pause")
    mark = len(v.texts)
    pump_for(v, 4.0)            # well past the 2 s sensor-loss timeout
    assert not any(t.startswith("Sensors lost") for t in v.texts[mark:])
    assert "sensors lost" not in ap.output()
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
    assert v.set_sim_param("SIM_PAUSE_T", 0.0) == 0.0
    v.fly_for(1.0)
    assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0) == MAV.MAV_RESULT_ACCEPTED


def test_a_station_that_first_speaks_during_a_pause_still_sees_the_vehicles_health(
        spawn_logged, vehicles):
    """The streams run on simulated time, which stands still in a pause: the vehicle's
    wall-clock keep-alive carries SYS_STATUS beside the HEARTBEAT, so a station connecting
    now can tell whether it may arm (it once got heartbeats only, and waited in vain)."""
    i = free_instance()
    autopilot(spawn_logged, i)
    simulator(spawn_logged, i, "--param", "SIM_PAUSE_T=9")
    ctl = mavutil.mavlink_connection(f"udpout:127.0.0.1:{instance_ports(i).control}",
                                     source_system=254, source_component=190, dialect="common")
    try:
        deadline, paused = time.monotonic() + 60.0, False
        while not paused and time.monotonic() < deadline:   # the GCS link stays silent
            ctl.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = ctl.recv_match(type="NAMED_VALUE_FLOAT", blocking=True, timeout=0.5)
            paused = m is not None and m.name == "PAUSED" and m.value == 1.0
        assert paused, "the simulator never paused"
    finally:
        ctl.close()
    v = vehicles(i)      # the first word on the GCS link: after the pause began
    status = v.wait_message("SYS_STATUS", timeout_s=30.0)
    assert status.onboard_control_sensors_health & GYRO
    v.wait(lambda: "PAUSED" in v.sim_values, 30.0, "the simulator's status")
    assert v.sim_values["PAUSED"] == 1.0 and v.sim_values["TIME_S"] == pytest.approx(9.0)
