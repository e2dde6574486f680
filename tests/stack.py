"""A running vehicle for end-to-end tests: the real autopilot and simulator processes, a
pymavlink ground station on the GCS link and a ground-truth reader on the simulator's control
link. Everything goes over loopback UDP."""
from __future__ import annotations

import math
import socket
import struct
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as MAV

from quadsitl.launcher import (VehicleSpec, autopilot_command, simulator_command,
                                vehicle_commands)
from quadsitl.ports import instance_ports
from tests.conftest import free_instance


SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)   # Linux's number; Python may lack it
RECEIVE_BUFFER_BYTES = 8 << 20


def deep_receive_buffer(sock: socket.socket) -> None:
    """A receive buffer for seconds of a max-speed vehicle's traffic: a test process that a
    loaded host deschedules for a moment must find the truth and telemetry waiting, not lost
    (the default ≈ 200 KB holds a few hundred datagrams, a tenth of a second at 40× real
    time). Root may exceed net.core.rmem_max; others get what it allows."""
    for option in (SO_RCVBUFFORCE, socket.SO_RCVBUF):
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, RECEIVE_BUFFER_BYTES)
            return
        except OSError:
            continue


def autopilot_args(instance: int, *args: str, quiet: bool = True, **spec) -> list[str]:
    """Instance ``instance``'s autopilot command line (quadsitl.launcher), ``args`` last;
    ``spec``: more VehicleSpec fields."""
    return autopilot_command(VehicleSpec(instance, quiet=quiet, ap_args=args, **spec))


def simulator_args(instance: int, *args: str, speed: str | None = "max", quiet: bool = True,
                   **spec) -> list[str]:
    """Instance ``instance``'s simulator command line (quadsitl.launcher), ``args`` last."""
    return simulator_command(VehicleSpec(instance, speed=speed, quiet=quiet, sim_args=args,
                                         **spec))


MID_AIR_M = 0.5     # above the start's height a disarm is in the air


class Vehicle:
    """A ground station and a truth reader attached to vehicle instance ``instance``."""

    def __init__(self, instance: int):
        self.instance, self.sysid = instance, 1 + instance
        ports = instance_ports(instance)
        self.gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{ports.gcs}",
                                              source_system=255, source_component=190,
                                              dialect="development")
        self.ctl = mavutil.mavlink_connection(f"udpout:127.0.0.1:{ports.control}",
                                              source_system=254, source_component=190,
                                              dialect="common")
        for conn in (self.gcs, self.ctl):
            deep_receive_buffer(conn.port)
        self.last: dict[str, object] = {}
        self.log: list = []   # every message from the vehicle, in arrival order
        self.command_mark = 0  # len(log) when the last command was sent
        self.texts: list[str] = []
        self.truth: list[tuple[float, float, float, float]] = []  # (t_s, n, e, d)
        self.sim_values: dict[str, float] = {}   # the simulator's NAMED_VALUE_FLOAT (TD_SPD, …)
        self.sim_params: dict[str, float] = {}   # its PARAM_VALUEs
        self.disarms: list[tuple[str, float]] = []   # (STATUSTEXT, truth altitude m) each
        # (truth samples so far, the latest one's time s, the vehicle's ATTITUDE time s) at
        # each disarm: a truth record that stopped would show here
        self.disarm_clocks: list[tuple] = []
        self.foreign = 0   # messages from another system id, dropped (a station filters them)
        self.mid_air_disarm_expected = False   # a test that cuts the motors in flight says so
        self.heartbeats = True    # False: the ground station falls silent (link-loss tests)
        self.heartbeat_period_s = 1.0   # wall time between our heartbeats (GCS link)
        self._hello_at = 0.0
        self._gcs_hb_at = 0.0
        self.wait(lambda: "HEARTBEAT" in self.last, 60.0, "the vehicle's first heartbeat")

    @classmethod
    def start(cls, spawn, sim_args=(), ap_args=(), speed: str = "max", quiet: bool = True,
              cores: set[int] | None = None) -> "Vehicle":
        """Start an autopilot and a simulator on a free instance and attach to them;
        ``cores``: both pinned there from their start."""
        spec = VehicleSpec(free_instance(), speed=speed, quiet=quiet, ap_args=ap_args,
                           sim_args=sim_args, cores=cores)
        for cmd in vehicle_commands(spec):
            spawn(*cmd)
        return cls(spec.instance)

    def close(self) -> None:
        self.gcs.close()
        self.ctl.close()
        self.assert_no_mid_air_disarm()

    def assert_no_mid_air_disarm(self, max_alt_m: float = MID_AIR_M) -> None:
        """Every disarm this station heard came on the ground (the truth within ``max_alt_m``
        of the start's height), unless the test cut the motors in flight on purpose."""
        if self.mid_air_disarm_expected:
            return
        high = [(text, round(alt, 2)) for text, alt in self.disarms if alt > max_alt_m]
        assert not high, (f"disarmed in the air: {high}; clocks (truth samples, truth t, "
                          f"vehicle t) {self.disarm_clocks}; {self.foreign} foreign messages")

    # ---- receiving ------------------------------------------------------------------------
    def pump(self) -> None:
        """Read everything waiting on both links; say hello once a wall second so both answer
        (ten times a second until the vehicle first has: one starting up misses the first)."""
        heard = "HEARTBEAT" in self.last
        period = min(1.0, self.heartbeat_period_s) if heard else 0.1
        if time.monotonic() - self._hello_at > period:
            self._hello_at = time.monotonic()
            if self.heartbeats and (not heard or time.monotonic() - self._gcs_hb_at
                                    >= self.heartbeat_period_s):
                self._gcs_hb_at = time.monotonic()
                self.gcs.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self.ctl.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        got = False
        for m in iter(lambda: self.gcs.recv_match(blocking=False), None):
            got = True
            t = m.get_type()
            if m.get_srcSystem() != self.sysid and t != "BAD_DATA":
                self.foreign += 1
                continue
            self.last[t] = m
            self.log.append(m)
            if t == "STATUSTEXT":
                self.texts.append(m.text)
                if m.text.startswith("Disarmed"):
                    self.disarms.append((m.text, self.truth_alt_m()))
                    att = self.last.get("ATTITUDE")
                    self.disarm_clocks.append((
                        len(self.truth), self.truth[-1][0] if self.truth else None,
                        att.time_boot_ms * 1e-3 if att is not None else None))
        for m in iter(lambda: self.ctl.recv_match(blocking=False), None):
            got = True
            t = m.get_type()
            if m.get_srcSystem() != self.sysid and t != "BAD_DATA":
                self.foreign += 1
                continue
            if t == "LOCAL_POSITION_NED":
                self.truth.append((m.time_boot_ms * 1e-3, m.x, m.y, m.z))
            elif t == "NAMED_VALUE_FLOAT":
                self.sim_values[m.name] = m.value
            elif t == "PARAM_VALUE":
                self.sim_params[m.param_id] = m.param_value
        if not got:
            time.sleep(0.002)

    def wait(self, predicate, timeout_s: float = 60.0, what: str = "condition"):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.pump()
            value = predicate()
            if value:
                return value
        raise AssertionError(f"timed out waiting for {what}; last texts: {self.texts[-5:]}")

    def wait_message(self, type_: str, condition=lambda m: True, timeout_s: float = 30.0,
                     since: int | None = None):
        """The first ``type_`` message meeting ``condition`` that arrives after index ``since``
        of the log (default: after this call)."""
        start = len(self.log) if since is None else since

        def found():
            for m in self.log[start:]:
                if m.get_type() == type_ and condition(m):
                    return m
            return None

        return self.wait(found, timeout_s, type_)

    # ---- state ----------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return bool(hb and hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def custom_mode(self) -> int | None:
        hb = self.last.get("HEARTBEAT")
        return hb.custom_mode if hb else None

    def sim_time_s(self) -> float:
        return self.truth[-1][0] if self.truth else 0.0

    def truth_alt_m(self) -> float:
        return -self.truth[-1][3] if self.truth else 0.0

    # ---- commands -------------------------------------------------------------------------
    def set_param(self, name: str, value: float) -> float:
        mark = len(self.log)
        self.gcs.mav.param_set_send(self.sysid, 1, name.encode(), value,
                                    MAV.MAV_PARAM_TYPE_REAL32)
        return self.wait_message("PARAM_VALUE", lambda m: m.param_id == name,
                                 since=mark).param_value

    def set_int_param(self, name: str, value: int) -> int:
        """An INT32 parameter, bytewise encoded as PX4 (and this autopilot) expect."""
        mark = len(self.log)
        raw = struct.unpack("<f", struct.pack("<i", value))[0]
        self.gcs.mav.param_set_send(self.sysid, 1, name.encode(), raw, MAV.MAV_PARAM_TYPE_INT32)
        reply = self.wait_message("PARAM_VALUE", lambda m: m.param_id == name, since=mark)
        return struct.unpack("<i", struct.pack("<f", reply.param_value))[0]

    def set_sim_param(self, name: str, value: float) -> float:
        """A simulator SIM_* parameter (faults, battery drain) over its control link."""
        self.sim_params.pop(name, None)
        self.ctl.mav.param_set_send(self.sysid, 51, name.encode(), value,
                                    MAV.MAV_PARAM_TYPE_REAL32)
        self.wait(lambda: name in self.sim_params, 10.0, f"simulator {name}")
        return self.sim_params[name]

    def command(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        self.command_mark = len(self.log)
        self.gcs.mav.command_long_send(self.sysid, 1, command, 0, *p)
        return self.wait_message("COMMAND_ACK", lambda m: m.command == command,
                                 since=self.command_mark).result

    def wait_prearm_ok(self, timeout_s: float = 60.0) -> None:
        bit = MAV.MAV_SYS_STATUS_PREARM_CHECK
        self.wait(lambda: (s := self.last.get("SYS_STATUS")) is not None
                  and s.onboard_control_sensors_health & bit, timeout_s, "pre-arm checks")

    def take_off(self, alt_m: float = 5.0, settle_s: float = 3.0) -> None:
        """Arm, NAV_TAKEOFF to ``alt_m`` above home (MIS_TAKEOFF_ALT), and hover ``settle_s``."""
        self.set_param("MIS_TAKEOFF_ALT", alt_m)
        self.wait_prearm_ok()
        assert self.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == MAV.MAV_RESULT_ACCEPTED
        assert self.command(MAV.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 7) \
            == MAV.MAV_RESULT_ACCEPTED
        self.wait(lambda: self.truth_alt_m() > alt_m - 0.3, 60, "climb")
        self.fly_for(settle_s)

    def fly_for(self, seconds: float) -> list[tuple[float, float, float, float]]:
        """Ground truth over the next ``seconds`` of simulated time."""
        self.wait(lambda: self.truth, 30.0, "ground truth")
        start = self.sim_time_s()
        first = len(self.truth)
        self.wait(lambda: self.sim_time_s() >= start + seconds, 60.0 + 10 * seconds,
                  f"{seconds} s of flight")
        return self.truth[first:]


def distance(a, b) -> float:
    return math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)))
