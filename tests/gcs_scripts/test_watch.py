"""``python -m gcs_scripts.watch`` against the real vehicle, and the pieces it shares with
fly_mission: PX4 mode names and the terminal/plain output rule."""
from __future__ import annotations

import io
import subprocess
import sys

import pytest

from gcs_scripts.progress import StatusOutput, mode_label, px4_mode_name
from gcs_scripts.watch import main
from quadsitl.ports import instance_ports
from tests.conftest import REPO
from tests.gcs_scripts.peer_link import LoopbackTestPeer
from tests.stack import Vehicle


@pytest.mark.integration
@pytest.mark.slow
def test_once_prints_one_line_with_the_mode_name(spawn):
    v = Vehicle.start(spawn)
    v.close()
    r = subprocess.run([sys.executable, "-m", "gcs_scripts.watch", "--connect",
                        f"udpout:127.0.0.1:{instance_ports(v.instance).gcs}", "--once"],
                       cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 1, r.stdout
    line = lines[0]
    # A fresh vehicle holds (PX4's AUTO.LOITER, "Hold" in QGroundControl), disarmed.
    assert line.startswith("AUTO.LOITER (Hold) | disarmed | on ground | "), line
    for part in ("battery ", "GPS ", "alt ", "m AMSL"):
        assert part in line
    assert "\r" not in r.stdout and "\x1b" not in r.stdout


def test_no_vehicle_exits_1_with_a_clear_message(capsys):
    with LoopbackTestPeer(heartbeat_after_s=3600) as silent:
        assert main(["--connect", silent.url, "--heartbeat-timeout", "0.3", "--once"]) == 1
    err = capsys.readouterr().err
    assert "no HEARTBEAT from a vehicle" in err and "Traceback" not in err


def test_bad_url_exits_1_without_a_traceback(capsys):
    assert main(["--connect", "udpout:127.0.0.1:notaport", "--once"]) == 1
    assert "bad connection URL" in capsys.readouterr().err


def main_sub(main_mode: int, sub: int = 0) -> int:
    return (main_mode << 16) | (sub << 24)


@pytest.mark.parametrize("main_mode,sub,name", [
    (1, 0, "MANUAL"), (2, 0, "ALTCTL"), (3, 0, "POSCTL"), (3, 1, "POSCTL.ORBIT"),
    (4, 1, "AUTO.READY"), (4, 2, "AUTO.TAKEOFF"), (4, 3, "AUTO.LOITER"), (4, 4, "AUTO.MISSION"),
    (4, 5, "AUTO.RTL"), (4, 6, "AUTO.LAND"), (5, 0, "ACRO"), (6, 0, "OFFBOARD"),
    (7, 0, "STABILIZED")])
def test_px4_mode_names(main_mode, sub, name):
    assert px4_mode_name(main_sub(main_mode, sub)) == name


def test_unknown_modes_and_qgc_labels():
    assert px4_mode_name(main_sub(42)) == "mode 0x002a0000"
    assert px4_mode_name(main_sub(4, 77)) == "AUTO.sub 77"
    assert mode_label("AUTO.LOITER") == "AUTO.LOITER (Hold)"
    assert mode_label("AUTO.MISSION") == "AUTO.MISSION"


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_plain_output_one_line_per_change_at_most_one_a_second():
    buf, clock = io.StringIO(), Clock()
    out = StatusOutput(buf, tty=False, clock=clock)
    out.status("a")
    out.status("a")            # no change: nothing
    clock.t += 0.3
    out.status("b")            # a change, too soon: held back
    clock.t += 0.3
    out.status("c")            # still too soon: "c" replaces "b"
    assert buf.getvalue() == "a\n"
    clock.t += 0.5
    out.tick()                 # the second is over: the latest status
    assert buf.getvalue() == "a\nc\n"
    clock.t += 0.2
    out.event("armed")         # events always, at once
    out.status("d")
    out.close()                # the last status is never lost
    assert buf.getvalue() == "a\nc\narmed\nd\n"


def test_terminal_output_redraws_one_line_within_the_width(monkeypatch):
    monkeypatch.setenv("COLUMNS", "30")
    buf, clock = io.StringIO(), Clock()
    out = StatusOutput(buf, tty=True, clock=clock)
    out.status("x" * 100)
    clock.t += 0.2
    out.status("short")
    clock.t += 0.2
    out.event("armed")          # replaces the status line, which comes back under it
    out.status("after")
    out.close()
    text = buf.getvalue()
    assert text.count("\n") == 2             # the event's line, and the end of the status line
    assert "\r" + "x" * 29 + "\x1b[K" in text and "x" * 30 not in text
    assert text.endswith("\rshort\x1b[K\r\x1b[Karmed\n\rafter\x1b[K\n"), repr(text)
