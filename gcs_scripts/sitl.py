"""One isolated SITL vehicle for scripted flights: experiments, tuning and campaigns.

``SitlVehicle`` starts an autopilot and a simulator on a free instance (its own ports and
system id, the contract's numbering), connects a ground-station ``Link`` on its GCS port and
the simulator's control link (ground truth, SIM_* parameters, touchdown figures), and stops
both processes on exit. Everything is real processes over loopback UDP, the same as
``quadsitl run``; nothing here is specific to this SITL except the control link, so a
script written against ``link`` flies real hardware too.

    with SitlVehicle(params={"MPC_XY_CRUISE": 3}, sim_params={"SIM_WIND_N": 2}) as v:
        v.take_off(5.0)
        v.fly_for(10.0)
        print(v.truth[-1])
"""
from __future__ import annotations

import math
import os
import subprocess
import tempfile
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts.link import Link, LinkError, command_long, connect
from gcs_scripts.sim_control import SimControl
from quadsitl import launcher
from quadsitl.launcher import VehicleSpec, process_name, release_instance, stop_vehicle
from quadsitl.ports import instance_ports

FIRST_INSTANCE = 40          # above what an operator runs by hand (0…)
INSTANCES = 40
NAN = float("nan")


class SitlError(Exception):
    """The vehicle did not start, or a flight step did not happen in time."""


def free_instance(first: int = FIRST_INSTANCE, count: int = INSTANCES,
                  taken: frozenset = frozenset()) -> int:
    """The first instance from ``first`` whose four ports can be bound now, leased to this
    process (quadsitl.ports) until ``release_instance`` or the stop of a SitlVehicle on it."""
    i = launcher.free_instance(range(first, first + count), taken=taken)
    if i is not None:
        return i
    raise SitlError(f"no free vehicle instance in {first}..{first + count - 1}")


@dataclass
class SitlConfig:
    speed: str = "max"
    airframe: str = "quad_x_450"
    controller: int = 0                         # QS_CTRL: 0 pid, 1 composite, 2 nmpc
    params: dict = field(default_factory=dict)       # autopilot PARAM name → value
    sim_params: dict = field(default_factory=dict)   # simulator SIM_* name → value
    seed: int = 0
    wind_ned_mps: tuple | None = None
    log_dir: str | None = None                  # flight logs (MCAP) of the autopilot
    instance: int | None = None                 # None: a free one


class SitlVehicle:
    def __init__(self, config: SitlConfig | None = None, **overrides):
        cfg = config or SitlConfig()
        for k, v in overrides.items():
            setattr(cfg, k, v)
        self.cfg = cfg
        self.instance = cfg.instance if cfg.instance is not None else free_instance()
        self.sysid = 1 + self.instance
        self.procs: list[subprocess.Popen] = []
        self.link: Link | None = None
        self.control: SimControl | None = None
        self.last: dict = {}          # the latest of each message type from the vehicle
        self._storage = tempfile.TemporaryDirectory(prefix="quadsitl-sitl-")
        self._out = tempfile.TemporaryFile(mode="w+")

    # ---- processes ------------------------------------------------------------------------
    def spec(self) -> VehicleSpec:
        """The vehicle's two processes (quadsitl.launcher); subclasses change it here."""
        c = self.cfg
        return VehicleSpec(instance=self.instance, airframe=c.airframe, speed=c.speed,
                           seed=c.seed, wind=c.wind_ned_mps, sim_params=c.sim_params,
                           controller=int(c.controller), params=c.params,
                           storage_dir=self._storage.name, log_dir=c.log_dir, quiet=True)

    def commands(self) -> tuple[list[str], list[str]]:
        """(autopilot, simulator) command lines."""
        return launcher.vehicle_commands(self.spec())

    def start(self, timeout_s: float = 60.0) -> "SitlVehicle":
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        # the autopilot first: it binds, PX4 style
        self.procs += launcher.start_vehicle(None, self._out, self._out, env=env,
                                             commands=self.commands())
        self.control = SimControl(self.instance)
        end = time.monotonic() + timeout_s
        try:
            while self.link is None:
                self._check_alive()
                try:
                    self.link = connect(f"udpout:127.0.0.1:{instance_ports(self.instance).gcs}",
                                        timeout_s=1.0, target_system=self.sysid)
                except LinkError:
                    if time.monotonic() > end:
                        raise SitlError(f"vehicle {self.instance} did not start: "
                                        f"{self.output()}") from None
        except BaseException:
            self.stop()
            raise
        return self

    def output(self, tail_chars: int = 2000) -> str:
        """What the two processes printed (the end of it)."""
        self._out.flush()
        self._out.seek(0)
        return self._out.read()[-tail_chars:]

    def _check_alive(self) -> None:
        for p in self.procs:
            if p.poll() is not None:
                raise SitlError(f"{process_name(p.args)} exited with {p.returncode}: "
                                f"{self.output()}")

    def stop(self) -> None:
        stop_vehicle(self.procs)
        self.procs = []
        if self.link is not None:
            self.link.close()
            self.link = None
        if self.control is not None:
            self.control.close()
            self.control = None
        self._storage.cleanup()
        if not self._out.closed:
            self._out.close()
        release_instance(self.instance)    # its processes are gone: the ports are free again

    def __enter__(self) -> "SitlVehicle":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- state ----------------------------------------------------------------------------
    @property
    def truth(self) -> list[tuple[int, float, float, float]]:
        """Ground truth (time_boot_ms, north, east, down) from the simulator, in order."""
        return self.control.truth

    def sim_time_s(self) -> float:
        return self.truth[-1][0] * 1e-3 if self.truth else 0.0

    def pump(self, timeout_s: float = 0.0):
        """Read both links once; the vehicle's messages of interest are in ``self.last``."""
        self.control.poll()
        m = self.link.recv({"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "SYS_STATUS",
                            "COMMAND_ACK", "STATUSTEXT", "GLOBAL_POSITION_INT",
                            "HOME_POSITION", "EXTENDED_SYS_STATE"}, timeout_s)
        if m is not None:
            self.last[m.get_type()] = m
        return m

    def wait(self, predicate, timeout_s: float, what: str):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self._check_alive()
            self.pump(0.01)
            value = predicate()
            if value:
                return value
        raise SitlError(f"vehicle {self.instance}: timed out waiting for {what}")

    def fly_for(self, seconds: float) -> list:
        """Ground truth over the next ``seconds`` of simulated time."""
        self.wait(lambda: self.truth, 30.0, "ground truth")
        start, first = self.sim_time_s(), len(self.truth)
        self.wait(lambda: self.sim_time_s() >= start + seconds, 60.0 + 10.0 * seconds,
                  f"{seconds} s of flight")
        return self.truth[first:]

    # ---- commands -------------------------------------------------------------------------
    def command(self, command: int, *params: float, timeout_s: float = 2.0) -> int:
        """COMMAND_LONG with the command protocol's retries; the MAV_RESULT."""
        return command_long(self.link, command, params, timeout_s=timeout_s).result

    def set_sim_param(self, name: str, value: float) -> None:
        """A SIM_* parameter (faults, wind, disturbances) on the simulator's control link."""
        self.control.set_param(name, value)

    def arm(self, timeout_s: float = 120.0) -> None:
        """Wait for the pre-arm checks to pass, then arm."""
        bit = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
        self.wait(lambda: (s := self.last.get("SYS_STATUS")) is not None
                  and s.onboard_control_sensors_health & bit, timeout_s, "pre-arm checks")
        if self.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
            raise SitlError("arming refused")

    def take_off(self, alt_m: float = 5.0, settle_s: float = 2.0, timeout_s: float = 120.0):
        """Wait for pre-arm, arm, take off to ``alt_m`` above home, hover ``settle_s``."""
        self.arm(timeout_s)
        if self.command(mavlink2.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN,
                        self.home_alt_m() + alt_m) != 0:
            raise SitlError("takeoff refused")
        self.wait(lambda: self.truth and -self.truth[-1][3] > alt_m - 0.3, timeout_s, "climb")
        self.fly_for(settle_s)

    def home_alt_m(self) -> float:
        hp = self.wait(lambda: self.last.get("HOME_POSITION"), 60.0, "home position")
        return hp.altitude * 1e-3

    def distance_from(self, ned_m) -> float:
        _, n, e, d = self.truth[-1]
        return math.dist((n, e, d), ned_m)
