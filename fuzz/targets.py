"""What is fuzzed, and what counts as a crash in each: any exception other than the target's
documented error type, or a broken promise (a refused datagram that nobody counted; a failed
parameter load that changed what was stored)."""
from __future__ import annotations

import json
import math
import os
import random
import select
import signal
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.dialects.v20 import development as mavlink_dev

from fuzz import strategies as fs
from quadsitl import launcher
from quadsitl.launcher import VehicleSpec, release_instance
from quadsitl.lockstep import step_pair
from quadsitl.mavlink_udp import MavlinkUdp
from quadsitl.ports import instance_ports
from quadsitl.signing import Signing

REPO = Path(__file__).resolve().parent.parent


@dataclass
class Target:
    name: str
    strategy: Callable[[], st.SearchStrategy]
    check: Callable[[object], None]
    close: Callable[[], None] = lambda: None
    after: Callable[[], list[str]] = lambda: []   # checked after the inputs; notes for the report


# ---- MAVLink datagrams into the link decoder ------------------------------------------------
def _valid_frames() -> list[bytes]:
    from quadsitl.mavlink_fast import HIL_SENSOR
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    signed = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    signed.signing.secret_key, signed.signing.sign_outgoing = bytes(32), True
    msgs = [mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3),
            mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
            mavlink2.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", 4.0, 9),
            mavlink2.MAVLink_mission_item_int_message(1, 1, 0, 3, 16, 0, 1, 0, 0, 0, 0, 1, 2, 3)]
    frames = [m.pack(mav) for m in msgs] + [m.pack(signed) for m in msgs[:2]]
    frames.append(HIL_SENSOR.frame(0, 1, 1, 1000, *([0.0] * 13), 0x1FFF, 0))
    frames.append(msgs[0].pack(mav, force_mavlink1=True))
    return frames


class DatagramTarget:
    """Datagrams into MavlinkUdp.decode_into, without and with signing required."""

    def __init__(self):
        self.plain = MavlinkUdp("udpin", "127.0.0.1", 0, 1, 1, dialect=mavlink_dev)
        self.signed = MavlinkUdp("udpin", "127.0.0.1", 0, 1, 1, dialect=mavlink_dev)
        self.signed.signing = s = Signing(None, mode=1)
        s.key = bytes(32)

    def check(self, data: bytes) -> None:
        for link in (self.plain, self.signed):
            before = link.counters.rejected()
            out: list = []
            link.decode_into(data, out, strict=link.signing is not None)
            for m in out:
                m.get_type(), m.get_srcSystem()
            if not out and link.counters.rejected() == before:
                raise AssertionError(f"datagram neither decoded nor counted: {data!r}")

    def close(self) -> None:
        self.plain.close()
        self.signed.close()


# ---- MAVLink messages into the autopilot's handlers ------------------------------------------
HANDLED = ["COMMAND_LONG", "COMMAND_INT", "PARAM_SET", "PARAM_REQUEST_READ",
           "PARAM_REQUEST_LIST", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
           "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK",
           "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "SET_POSITION_TARGET_LOCAL_NED",
           "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET", "MANUAL_CONTROL",
           "HEARTBEAT", "TIMESYNC", "PING", "SETUP_SIGNING", "LOG_REQUEST_LIST",
           "LOG_REQUEST_DATA", "LOG_ERASE", "LOG_REQUEST_END"]
TICKS_PER_MESSAGE = 4


def _free_instance() -> int:
    """A vehicle instance with free ports, in the range the tests use (tests/conftest.py says
    why 20..59: no cross-talk through the API link's numbering), leased until ``close``."""
    # a Random of its own: the global one is hypothesis's
    i = launcher.free_instance(random.Random().sample(range(20, 60), 40))
    if i is None:
        raise RuntimeError("no free vehicle instance")
    return i


class VehicleTarget:
    """A simulator and an autopilot stepped in this process over their real loopback links
    (quadsitl.lockstep, as tests/cosim.py), hovering at 3 m; each example is one message from
    a ground station, decoded by the GCS link, dispatched as the main loop does, then a few
    control ticks."""

    def __init__(self):
        from autopilot.node import ApConfig, AutopilotNode
        from simulator.node import SimConfig, SimulatorNode
        self._storage = tempfile.TemporaryDirectory(prefix="fuzz-ap-")
        i = _free_instance()
        self.sim = SimulatorNode(SimConfig(instance=i, speed=None, seed=0))
        self.ap = AutopilotNode(ApConfig(instance=i, storage_dir=self._storage.name))
        self.link = self.ap.gcs
        self._take_off()
        table = sorted(self.ap.commands._table)
        sysid = self.ap.sysid
        names = [n.encode() for n in self.ap.store.names]
        command = st.one_of(st.sampled_from(table), fs.ints("uint16_t"))
        hints = {"target_system": fs.targets(sysid), "target": fs.targets(sysid),
                 "target_component": st.sampled_from((0, 1, 1, 190)), "command": command,
                 "param_id": st.one_of(st.sampled_from(names), st.binary(max_size=16))}
        self.strategy = st.sampled_from(HANDLED).flatmap(
            lambda t: fs.message(getattr(mavlink2, f"MAVLink_{t.lower()}_message"), hints))
        self._packer = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)

    def tick(self) -> None:
        step_pair(self.sim, self.ap)

    def _take_off(self) -> None:
        ap = self.ap
        for _ in range(250 * 60):
            self.tick()
            if ap.stack.commander.health.prearm_failure() == "" and ap.stack.ltp is not None:
                break
        ap.store.set("MIS_TAKEOFF_ALT", 3.0)
        assert ap.stack.commander.arm(ap.stack.land_detector.landed).result == 0
        ap.stack.set_home_here()
        assert ap.stack.takeoff(float("nan")).result == 0
        for _ in range(250 * 8):
            self.tick()

    def check(self, msg) -> None:
        try:
            data = msg.pack(self._packer)
        except Exception:  # noqa: BLE001 — pymavlink refuses what cannot be encoded
            return
        out: list = []
        self.link.decode_into(data, out)
        for m in out:
            self.ap.gcs_messages.dispatch(self.link, m)
        if self.ap.reboot_requested:
            self.ap._soft_reboot()
        for _ in range(TICKS_PER_MESSAGE):
            self.tick()
        self.ap.gcs._pending.clear()   # nobody listens: keep the queue from growing
        self.ap.api._pending.clear()
        cmd = self.ap.stack.cmd_in_force
        if not all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in cmd):
            raise AssertionError(f"motor commands {cmd} after {msg}")

    def close(self) -> None:
        for link in (self.sim.hil, self.sim.control.link, self.ap.sim, self.ap.gcs, self.ap.api):
            link.close()
        self.ap.logs.close()
        self._storage.cleanup()
        release_instance(self.sim.cfg.instance)


# ---- a simulator's HIL stream into a real autopilot process ---------------------------------
HIL_COMPONENT_ID = 51          # the simulator's (simulator/node.py)
START_TIMEOUT_S = 120.0        # wall: the autopilot process imports, compiles, binds
ANSWER_TIMEOUT_S = 30.0        # wall, per HIL_SENSOR: generous for a loaded host
HEARTBEAT_TIMEOUT_S = 30.0


class HilLinkTarget:
    """``python -m autopilot`` in a process of its own, this one in the simulator's place on
    its HIL link (UDP 4560+i, as the simulator speaks): each example is a few ticks of
    HIL_GPS, HIL_STATE_QUATERNION, BATTERY_STATUS and HIL_SENSOR with extreme but well-formed
    values (fuzz.strategies.hil_ticks: time_usec anywhere in the u64 and backwards, NaN and
    infinite readings, the fix coming and going, GPS jumps). A crash: the process died, or a
    HIL_SENSOR went unanswered (the lockstep answer, HIL_ACTUATOR_CONTROLS echoing its
    time_usec, is the proof the loop survived it); after all of them, it must still answer a
    ground station's HEARTBEAT."""

    def __init__(self):
        self.instance = i = _free_instance()
        # Output to a file: a pipe nobody reads while the run lasts would fill and block it.
        self._out = tempfile.NamedTemporaryFile(prefix="fuzz-hil-ap-", suffix=".txt")
        self._storage = tempfile.TemporaryDirectory(prefix="fuzz-hil-")
        self.proc = launcher.start_process(
            launcher.autopilot_command(VehicleSpec(i, quiet=True,
                                                   ap_args=("--storage-dir", self._storage.name))),
            self._out, cwd=str(REPO))
        ports = instance_ports(i)
        self.hil = MavlinkUdp("udpout", "127.0.0.1", ports.sim, 1 + i, HIL_COMPONENT_ID)
        self.gcs = MavlinkUdp("udpout", "127.0.0.1", ports.gcs, 255, 190, dialect=mavlink_dev)
        self._packer = mavlink2.MAVLink(None, srcSystem=1 + i, srcComponent=HIL_COMPONENT_ID)
        self.strategy = fs.hil_ticks(mavlink2)
        self.time_us = fs.EPOCH_US
        self.datagrams = self.answered = 0
        first = mavlink2.MAVLink_hil_sensor_message(self.time_us, 0.0, 0.0, -9.81, 0.0, 0.0, 0.0,
                                                    0.21, 0.015, 0.43, 954.6, 0.0, 488.0, 20.0,
                                                    0x1FFF, 0)
        deadline = time.monotonic() + START_TIMEOUT_S
        while not self._answer_to(first, min(2.0, deadline - time.monotonic())):
            self._alive()
            if time.monotonic() > deadline:
                raise RuntimeError("the autopilot never answered a HIL_SENSOR")

    def _alive(self) -> None:
        if self.proc.poll() is not None:
            raise AssertionError(f"the autopilot exited with {self.proc.returncode}:\n"
                                 f"{self.output()[-3000:]}")

    def output(self) -> str:
        with open(self._out.name, encoding="utf-8", errors="replace") as f:
            return f.read()

    def _send(self, msgs) -> None:
        self.hil.sock.sendto(b"".join(m.pack(self._packer) for m in msgs), self.hil.peer)
        self.datagrams += 1

    def _answer_to(self, sensor, timeout_s: float) -> bool:
        """Send ``sensor`` (with what else the tick has) and wait for its answer."""
        self._send([sensor])
        return self._await(sensor.time_usec, timeout_s)

    def _await(self, time_us: int, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while True:
            for m in self.hil.receive():
                if m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.time_usec == time_us:
                    self.answered += 1
                    return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            select.select([self.hil.sock], [], [], min(left, 0.5))

    def _resolve(self, step) -> int:
        kind, value = step
        t = value if kind == "at" else self.time_us + value
        self.time_us = max(0, min(fs.U64_MAX, t))
        return self.time_us

    def check(self, ticks) -> None:
        for step, msgs in ticks:
            t = self._resolve(step)
            for m in msgs:
                if hasattr(m, "time_usec"):
                    m.time_usec = t
            self._send(msgs)
            if msgs and msgs[-1].get_type() == "HIL_SENSOR":
                if not self._await(t, ANSWER_TIMEOUT_S):
                    self._alive()
                    raise AssertionError(f"HIL_SENSOR at time_usec {t} unanswered for "
                                         f"{ANSWER_TIMEOUT_S:.0f} s (ticks {ticks})")
        self._alive()

    def after(self) -> list[str]:
        """Still a vehicle: alive, and answering a ground station (its wall-time heartbeat:
        no sensor data is coming now)."""
        self._alive()
        beat = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_GCS,
                                                  mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        deadline = time.monotonic() + HEARTBEAT_TIMEOUT_S
        heard = False
        while not heard and time.monotonic() < deadline:
            self.gcs.send(beat)
            select.select([self.gcs.sock], [], [], 0.5)
            heard = any(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 + self.instance
                        for m in self.gcs.receive())
        self._alive()
        if not heard:
            raise AssertionError("the autopilot does not answer a ground station's heartbeat")
        out = self.output()
        if "Traceback" in out:
            raise AssertionError(f"the autopilot printed a traceback:\n{out[-3000:]}")
        said = {k: out.count(k) for k in ("a new simulator", "jumped", "out of range")}
        return [f"datagrams sent {self.datagrams}, HIL_SENSOR answers {self.answered}; "
                f"autopilot said: restarts {said['a new simulator']}, clock jumps "
                f"{said['jumped']}, out-of-range kinds {said['out of range']}; "
                "heartbeat answered"]

    def close(self) -> None:
        launcher.stop_vehicle([self.proc], 10.0, signal.SIGTERM)
        self.hil.close()
        self.gcs.close()
        self._out.close()
        self._storage.cleanup()
        release_instance(self.instance)


# ---- files -----------------------------------------------------------------------------------
def _mission_target() -> Target:
    from gcs_scripts.mission_file import parse_mission_text
    from gcs_scripts.mission_plan import MissionFileError
    plans = sorted((REPO / "mission_files").glob("*.plan"))[:2]
    wpls = sorted((REPO / "mission_files").glob("*.waypoints"))[:2]
    docs = [json.loads(p.read_text()) for p in plans]

    def strategy():
        return st.one_of(
            st.one_of(*[fs.json_mutations(d) for d in docs]).map(
                lambda d: ("m.plan", json.dumps(d))),
            st.one_of(*[fs.text_mutations(p.read_text()) for p in plans + wpls]).map(
                lambda t: ("m.waypoints" if t.startswith("QGC WPL") else "m.plan", t)))

    def check(case):
        path, text = case
        try:
            parse_mission_text(text, path)
        except MissionFileError:
            pass
    return Target("mission_file", strategy, check)


def _mission_store_target() -> Target:
    from autopilot.mission import persistence
    doc = persistence.encode_list(0, [], 0)
    doc["items"] = [{"seq": 0, "frame": 3, "command": 16, "current": 0, "autocontinue": 1,
                     "param1": 0.0, "param2": 0.0, "param3": 0.0, "param4": None,
                     "x": 473977000, "y": 85456000, "z": 10.0, "mission_type": 0}]
    tmp = tempfile.TemporaryDirectory(prefix="fuzz-ms-")

    def strategy():
        return st.one_of(fs.json_mutations(doc).map(json.dumps), st.text(max_size=100))

    def check(text):
        path = os.path.join(tmp.name, "mission.json")
        with open(path, "w", encoding="utf-8") as f:
            f.write(text)
        try:
            parsed = persistence.read_json(path)
            if parsed is not None:
                persistence.decode_list(parsed, 0, path)
        except persistence.PersistenceError:
            pass
    return Target("mission_store", strategy, check, tmp.cleanup)


def _param_files_target() -> Target:
    from autopilot.param_file import ParamFile
    from gcs_scripts.param_file import ParamFileError, parse_params
    from quadsitl.paramspec import ParamError
    from autopilot.flight.vehicle_params import CommanderParams, NavigationParams
    from quadsitl.paramspec import ParamStore
    tmp = tempfile.TemporaryDirectory(prefix="fuzz-pf-")
    store = ParamStore({"nav": NavigationParams, "commander": CommanderParams})
    pf = ParamFile(tmp.name)
    pf.save(store)
    good_json = json.loads(pf.path.read_text())
    good_tsv = "".join(f"1\t1\t{n}\t{v}\t9\n" for n, v in store.values().items())

    def strategy():
        return st.one_of(fs.json_mutations(good_json).map(lambda d: ("json", json.dumps(d))),
                         fs.text_mutations(good_tsv).map(lambda t: ("tsv", t)))

    def check(case):
        kind, text = case
        if kind == "tsv":
            try:
                parse_params(text, "p.params")
            except ParamFileError:
                pass
            return
        pf.path.write_text(text)
        before = store.values()
        try:
            pf.load_into(store)
        except ParamError as exc:
            if store.values() != before:
                raise AssertionError("a refused parameter file changed stored values") from exc
        for name, value in before.items():
            store.set(name, value)
    return Target("param_files", strategy, check, tmp.cleanup)


def _airframe_target() -> Target:
    from quadsitl.airframe import AirframeError, load_airframe
    text = (REPO / "quadsitl" / "airframes" / "quad_x_450.toml").read_text()
    tmp = tempfile.TemporaryDirectory(prefix="fuzz-af-")

    def check(case):
        path = os.path.join(tmp.name, "a.toml")
        with open(path, "w", encoding="utf-8") as f:
            f.write(case)
        try:
            load_airframe(path)
        except AirframeError:
            pass
    return Target("airframe", lambda: fs.text_mutations(text), check, tmp.cleanup)


def build(names: list[str] | None = None) -> list[Target]:
    out = []
    wanted = set(names) if names else None

    def want(n):
        return wanted is None or n in wanted
    if want("datagram"):
        d = DatagramTarget()
        frames = _valid_frames()
        out.append(Target("datagram", lambda: fs.datagrams(frames), d.check, d.close))
    if want("vehicle"):
        v = VehicleTarget()
        out.append(Target("vehicle", lambda: v.strategy, v.check, v.close))
    if want("hil_link"):
        h = HilLinkTarget()
        out.append(Target("hil_link", lambda: h.strategy, h.check, h.close, h.after))
    for make in (_mission_target, _mission_store_target, _param_files_target, _airframe_target):
        t = make()
        if want(t.name):
            out.append(t)
        else:
            t.close()
    return out


NAMES = ("datagram", "vehicle", "hil_link", "mission_file", "mission_store", "param_files",
         "airframe")
