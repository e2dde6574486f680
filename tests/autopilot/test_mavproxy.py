"""MAVProxy, the real program driven by its command line, against the running vehicle:
mode names, a parameter set and fetched, a .waypoints file loaded and flown in MISSION mode."""
from __future__ import annotations

import os
import queue
import shutil
import subprocess
import sys
import threading
import time

import pytest

from quadsitl.modes import FlightMode
from quadsitl.ports import instance_ports
from tests.conftest import REPO, free_instance
from tests.stack import Vehicle, autopilot_args, simulator_args

pytestmark = [pytest.mark.integration, pytest.mark.slow]


class MavproxyConsole:
    """mavproxy.py with its console on pipes: send a line, wait for output matching text."""

    def __init__(self, port: int, home_dir: str):
        exe = shutil.which("mavproxy.py", path=os.path.dirname(sys.executable))
        assert exe, "mavproxy.py is installed with the test extra"
        env = dict(os.environ, HOME=home_dir)
        self.proc = subprocess.Popen([sys.executable, exe, f"--master=udpout:127.0.0.1:{port}",
                                      "--source-system=250"], cwd=home_dir, env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.lines: queue.Queue[str] = queue.Queue()
        self.transcript: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, text: str, timeout_s: float = 30.0, also: str = "") -> str:
        """The next output line containing ``text`` (and ``also``)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                continue
            self.transcript.append(line)
            if text in line and also in line:
                return line
        raise AssertionError(f"MAVProxy never said {text!r}; it said: {self.transcript[-15:]}")

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        self.proc.stdin.close()
        self._reader.join(5)
        self.proc.stdout.close()


def test_mavproxy_names_modes_sets_a_parameter_and_flies_a_waypoints_file(spawn, tmp_path):
    i = free_instance()
    spawn(*autopilot_args(i))
    spawn(*simulator_args(i))
    watcher = Vehicle(i)  # a second ground station on the same port, to judge the flight
    mp = MavproxyConsole(instance_ports(i).gcs, str(tmp_path))
    try:
        mp.expect("online system", 60)
        mp.expect("Received", 60, also="parameters")  # the parameter list has been fetched
        # MAVProxy tries MAVLink FTP for them first; the vehicle's "file not found" sends it to
        # the parameter protocol at once, without waiting out its FTP retries (≈ 10 s).
        assert not any("FTP" in line and "timed out" in line for line in mp.transcript), \
            mp.transcript[-10:]
        mp.send("mode")
        modes = mp.expect("Available modes", 10)
        for name in ("MISSION", "RTL", "LAND", "LOITER", "POSCTL", "OFFBOARD", "TAKEOFF"):
            assert name in modes
        # The watcher was silent while MAVProxy fetched parameters: the vehicle forgets a
        # station after 10 wall seconds without a word, as it should. Say hello again.
        watcher.fly_for(1.0)
        mark = len(watcher.log)
        mp.send("param set MIS_TAKEOFF_ALT 6.5")
        # The vehicle's PARAM_VALUE echo reaches every station on the link.
        assert watcher.wait_message("PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT",
                                    since=mark).param_value == 6.5
        # MAVProxy's own table catches up with the vehicle's echo when its process gets to it
        # (a loaded host: later than the watcher): ask until it shows the new value.
        deadline = time.monotonic() + 60.0
        while True:
            mp.send("param show MIS_TAKEOFF_ALT")
            shown = mp.expect("MIS_TAKEOFF_ALT", 10)
            if "6.5" in shown or time.monotonic() > deadline:
                break
            mp.send("param fetch MIS_TAKEOFF_ALT")
            time.sleep(0.5)
        assert "6.5" in shown, mp.transcript[-10:]
        mission = os.path.join(REPO, "mission_files", "quadrotor_model_square.waypoints")
        mp.send(f"wp load {mission}")
        mp.expect("Sent all", 60)
        # MAVProxy sends the file's row 0, the home row, as item 0: a waypoint at the ground's
        # altitude (AMSL). Flown, it puts the vehicle down wherever the height estimate has
        # drifted to (at max speed the vehicle may have stood on the ground for simulated
        # minutes by now). A PX4 pilot using MAVProxy starts at the take-off, as
        # QGroundControl would (it never uploads the home row).
        mark = len(watcher.log)
        mp.send("wp set 1")
        watcher.wait_message("MISSION_CURRENT", lambda m: m.seq == 1, since=mark)
        watcher.wait_prearm_ok()
        # MAVProxy 1.8.75's "mode MISSION" fails client-side for PX4 ("required argument is not
        # a float": it passes pymavlink's PX4 mode tuple as a number); its generic command
        # sender sends the same DO_SET_MODE PX4's mode mapping describes. The mode goes first
        # and arming starts the mission, as with PX4: armed on the ground in Hold, the vehicle
        # disarms itself after COM_DISARM_PRFLT (10 s), which at max speed is a fraction of
        # the wall second MAVProxy's console may take to send the next command.
        mp.send("long DO_SET_MODE 1 4 4")
        watcher.wait(lambda: watcher.custom_mode == FlightMode.MISSION.custom_mode, 30,
                     "MISSION mode set by MAVProxy")
        mp.send("arm throttle")
        watcher.wait(lambda: watcher.armed, 30, "armed by MAVProxy")
        reached = set()

        def done():
            for m in watcher.log:
                if m.get_type() == "MISSION_ITEM_REACHED":
                    reached.add(m.seq)
            return not watcher.armed and watcher.truth and abs(watcher.truth_alt_m()) < 0.1

        watcher.wait(done, 300, "the square flown, landed and disarmed")
        total = watcher.wait_message("MISSION_CURRENT").total
        assert total >= 6 and len(reached) >= total - 1
        # The square's far corner (10 m north, 10 m east) was visited.
        assert any(abs(n - 10) < 2.5 and abs(e - 10) < 2.5 for _, n, e, _ in watcher.truth)
    finally:
        mp.close()
        watcher.close()
