"""gcs_scripts.sitl: an isolated vehicle starts on a free instance, flies, and is gone after."""
from __future__ import annotations

import pytest

from gcs_scripts.sitl import SitlError, SitlVehicle, free_instance
from quadsitl.ports import instance_ports, port_free

pytestmark = [pytest.mark.integration]


def test_vehicle_takes_off_holds_and_its_ports_are_free_again_after():
    with SitlVehicle(params={"MPC_XY_CRUISE": 3.0}, sim_params={"SIM_BAT_START": 80}) as v:
        ports = instance_ports(v.instance)
        v.take_off(4.0)
        hover = v.fly_for(5.0)
        assert all(abs(-d - 4.0) < 0.3 for _, _, _, d in hover)
        assert v.last["HEARTBEAT"].get_srcSystem() == v.sysid == 1 + v.instance
        v.control.wait_values_after(int(v.sim_time_s() * 1000), 10.0)
        assert v.control.values["BAT_PCT"] < 80.5        # the SIM_ parameter was applied
    assert all(port_free(p) for p in ports)


def test_two_vehicles_get_different_instances_and_a_bad_parameter_is_a_clear_error():
    with SitlVehicle() as a:
        assert free_instance() != a.instance
        with pytest.raises(SitlError, match="NO_SUCH_PARAM"):
            # The autopilot exits at once naming it; the timeout is only the cap for a slow,
            # loaded host's start (which then would be "no heartbeat", not the parameter).
            SitlVehicle(params={"NO_SUCH_PARAM": 1}).start(timeout_s=60.0)
