"""Stored parameters and missions survive a SIGKILL at any moment, and come back.

Every parameter change and every accepted mission is written at once, atomically (temporary
file, fsync, rename, fsync of the directory): after a kill the file is the old one or the new
one, never a torn one — and what the vehicle acknowledged is on disk. A new process, or
PREFLIGHT_REBOOT_SHUTDOWN, loads what storage holds. The autopilot runs alone here: the
parameter and mission protocols run on link timers, no simulated time is needed.
"""
from __future__ import annotations

import json
import os
import random
import signal
import stat
import struct
import threading
import time
from pathlib import Path

import pytest

from autopilot.mission import persistence
from autopilot.param_file import ParamFile
from gcs_scripts import mission_client, param_client
from gcs_scripts.mission_client import MissionTransferError
from quadsitl.paramspec import ParamStore
from tests.conftest import free_instance
from tests.reliability_links.pair import connect_autopilot, item_keys, start_autopilot, survey
from tests.stack import MAV

pytestmark = pytest.mark.integration

# Parameters set in the kill rounds, with values inside their bounds, all different.
NAMES = ("MPC_XY_CRUISE", "NAV_ACC_RAD", "MIS_TAKEOFF_ALT")
SETS_PER_ROUND = 24
ROUNDS = 7


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def value_for(name: str, serial: int) -> float:
    base = {"MPC_XY_CRUISE": 1.0, "NAV_ACC_RAD": 0.5, "MIS_TAKEOFF_ALT": 2.0}[name]
    return f32(base + 0.0625 * serial)      # exact in float32, unique per set


def stored_params(storage: Path) -> dict[str, float] | None:
    """The parameter file's values for NAMES (None: no file yet); fails on a torn file."""
    path = storage / "parameters.json"
    if not path.exists():
        return None
    doc = json.loads(path.read_text())      # a torn file would not parse
    assert set(doc) == {"version", "parameters"} and doc["version"] == 1
    return {n: doc["parameters"][n] for n in NAMES}


def stored_mission(storage: Path) -> list | None:
    doc = persistence.read_json(str(storage / "mission.json"))
    if doc is None:
        return None
    items, _ = persistence.decode_list(doc, 0, "mission.json")
    return item_keys(items)


def send_sets_and_upload(link, proc, sets, mission, times: list | None = None) -> tuple[int, bool]:
    """Burst the parameter sets, then upload the mission, until the vehicle is killed:
    (how many sets were acknowledged, in order, whether the mission was accepted). A silence
    while the process lives is a slow machine, not a kill: it is waited out. ``times`` (the
    round without a kill: its upload must go through, so with patient timeouts) gets the
    wall time the last set's answer came and the time the upload ended."""
    t0 = time.monotonic()
    for name, value in sets:
        link.mav.param_set_send(link.target_system, 1, name.encode(), value,
                                MAV.MAV_PARAM_TYPE_REAL32)
    acked = 0
    while acked < len(sets):
        m = link.recv("PARAM_VALUE", 0.2)
        if m is None:
            if proc.popen.poll() is not None:
                return acked, False       # killed: all it sent before is in our socket
            assert time.monotonic() < t0 + 60.0, f"alive, but silent after {acked} sets"
            continue
        if (m.param_id, f32(m.param_value)) == sets[acked]:
            acked += 1
    t_sets = time.monotonic() - t0
    try:
        if times is None:
            mission_client.upload(link, mission, timeout_s=0.3, retries=2)
        else:
            mission_client.upload(link, mission)   # the tool's own (patient) timeouts
    except MissionTransferError:
        return acked, False
    if times is not None:
        times += [t_sets, time.monotonic() - t0]
    return acked, True


@pytest.mark.slow
def test_sigkill_at_random_moments_leaves_old_or_new_files_and_a_restart_loads_them(
        spawn, tmp_path):
    rng = random.Random(20240610)
    storage = tmp_path / "storage"
    instance = None
    history: list[dict[str, float]] = []   # every parameter state the vehicle went through
    file_at = -1                            # the index in it of what the file holds
    missions: list[list] = []               # every mission sent, in order
    mid_burst = 0
    times: list[float] = []
    for rnd in range(ROUNDS):
        instance, proc, link = connect_autopilot(spawn, "--storage-dir", str(storage),
                                                 instance=instance)
        try:
            # What the files hold is what the new process has loaded.
            params, mission = stored_params(storage), stored_mission(storage)
            current = params or {n: param_client.read(link, n).value for n in NAMES}
            for name, value in current.items():
                assert param_client.read(link, name).value == value, name
            assert item_keys(mission_client.download(link)) == (mission or [])
            first = len(history)
            sets = [(NAMES[j % len(NAMES)], value_for(NAMES[j % len(NAMES)], first + j))
                    for j in range(SETS_PER_ROUND)]
            for name, value in sets:
                current = {**current, name: value}
                history.append(current)
            plan = survey(20 + rnd, seed=rnd)
            missions.append(item_keys(plan))
            if rnd == 0:   # how long the writes take here: the kills of the others fall in them
                acked, accepted = send_sets_and_upload(link, proc, sets, plan, times)
                assert (acked, accepted) == (SETS_PER_ROUND, True)
                proc.popen.send_signal(signal.SIGKILL)
            else:          # odd rounds while the parameters are written, even ones after
                t_sets, t_all = times
                kill_at = rng.uniform(0.0, t_sets) if rnd % 2 else rng.uniform(t_sets, t_all)
                killer = threading.Timer(kill_at,
                                         lambda p=proc: p.popen.send_signal(signal.SIGKILL))
                killer.start()
                acked, accepted = send_sets_and_upload(link, proc, sets, plan)
                killer.join()
        finally:
            link.close()
        assert proc.popen.wait(10) == -signal.SIGKILL
        # Old or new, never torn; nothing acknowledged lost.
        params = stored_params(storage)
        assert params is not None or acked == 0
        if params is not None:
            at = history.index(params)   # ValueError: a mix never set (a torn file)
            assert at >= max(file_at, first + acked - 1), (at, file_at, first, acked)
            mid_burst += at < first + SETS_PER_ROUND - 1
            file_at = at
        mission = stored_mission(storage)
        assert mission is None or mission in missions
        if accepted:
            assert mission == missions[-1]
    # Kills did fall inside the bursts of writes, not only after them.
    assert mid_burst >= 1, (mid_burst, times)


def test_reboot_command_loads_what_storage_holds(spawn, tmp_path):
    storage = tmp_path / "storage"
    _, _, link = connect_autopilot(spawn, "--storage-dir", str(storage))
    try:
        param_client.set_value(link, "MPC_XY_CRUISE", 7.5)
        mission_client.upload(link, survey(12, seed=1))
        # Storage changes behind the running vehicle's back (another tool, a restored backup).
        doc = json.loads((storage / "parameters.json").read_text())
        doc["parameters"]["MPC_XY_CRUISE"] = 3.25
        persistence.write_json_atomic(str(storage / "parameters.json"), doc)
        persistence.write_json_atomic(str(storage / "mission.json"),
                                      persistence.encode_list(0, survey(15, seed=2), 0))
        assert param_client.read(link, "MPC_XY_CRUISE").value == 7.5    # not yet
        seen = len(link.statustexts)
        link.mav.command_long_send(link.target_system, 1, MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
                                   0, 1, 0, 0, 0, 0, 0, 0)
        ack = link.recv("COMMAND_ACK", 30.0,
                        lambda m: m.command == MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN)
        assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED
        link.recv("STATUSTEXT", 30.0, lambda m: m.text.startswith("Rebooted"))
        assert any(t.startswith("Rebooted") for _, t in link.statustexts[seen:])
        assert param_client.read(link, "MPC_XY_CRUISE").value == 3.25
        assert item_keys(mission_client.download(link)) == item_keys(survey(15, seed=2))
    finally:
        link.close()


def test_a_torn_parameter_file_is_refused_at_start_and_left_as_it_was(spawn, tmp_path):
    storage = tmp_path / "storage"
    storage.mkdir()
    torn = '{"parameters": {"MPC_XY_CRUISE": 7.5, "NAV_AC'
    (storage / "parameters.json").write_text(torn)
    proc = start_autopilot(spawn, free_instance(), "--storage-dir", str(storage))
    assert proc.popen.wait(60) == 2
    _, out = proc.stop()
    assert "parameters.json" in out and "unreadable" in out
    assert (storage / "parameters.json").read_text() == torn   # nothing overwritten


def test_param_file_fsyncs_the_file_before_the_rename_and_the_directory_after(tmp_path,
                                                                             monkeypatch):
    """The real os.fsync, watched: one call on the new file's contents (a regular file)
    before it replaces the old one, then one on the directory that holds the rename."""
    calls: list[tuple[str, bool]] = []
    real_fsync, real_replace = os.fsync, os.replace

    def fsync(fd):
        calls.append(("fsync-dir" if stat.S_ISDIR(os.fstat(fd).st_mode) else "fsync-file",
                      (tmp_path / "parameters.json").exists()))
        real_fsync(fd)

    def replace(src, dst):
        calls.append(("rename", True))
        real_replace(src, dst)

    monkeypatch.setattr(os, "fsync", fsync)
    monkeypatch.setattr(os, "replace", replace)
    from autopilot.flight.vehicle_params import NavigationParams
    store = ParamStore({"nav": NavigationParams})
    ParamFile(str(tmp_path)).save(store)
    assert [c for c, _ in calls] == ["fsync-file", "rename", "fsync-dir"]
    assert calls[0][1] is False             # the file was complete before it had its name
    back = ParamStore({"nav": NavigationParams})
    assert ParamFile(str(tmp_path)).load_into(back) and back.values() == store.values()
