"""A ground station downloads a flight log over MAVLink/UDP with pymavlink and gets the same
bytes — from a vehicle-side peer built from the autopilot's log protocol, with LOG_DATA lost on
the way so the re-requests for the gaps are exercised."""
from __future__ import annotations

import os
import select
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from autopilot.flightlog import Recorder, mavlink_replies
from autopilot.flightlog.log_protocol import LogDataReply, LogProtocol, Pacer
from autopilot.flightlog.log_store import LogStore
from gcs_scripts import log_download
from gcs_scripts.link import connect
from quadsitl.flightlog.reader import read_log
from quadsitl.mavlink_udp import MavlinkUdp
from tests.autopilot.flightlog.recording import FakeClock, Flight

pytestmark = pytest.mark.integration


class LogPeer(threading.Thread):
    """The vehicle end: heartbeats, and the log protocol answering on its link."""

    def __init__(self, log_dir: str, drop_every: int = 0):
        super().__init__(daemon=True)
        self.link = MavlinkUdp("udpin", "127.0.0.1", 0, 1, 1)
        self.port = self.link.sock.getsockname()[1]
        self.proto = LogProtocol(LogStore(log_dir))
        self.pacer = Pacer(rate_per_s=20_000, burst=100)
        self.drop_every = drop_every
        self.dropped: set[int] = set()
        self.stop = False

    def run(self) -> None:
        next_hb = 0.0
        while not self.stop:
            select.select([self.link.sock], [], [], 0.002)
            for m in self.link.receive():
                mavlink_replies.dispatch(self.proto, m, sysid=1)
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.5
                self.link.send(mavlink2.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3))
            replies = self.proto.poll(self.pacer.allowance(now))
            self.pacer.spend(len(replies))
            for i, r in enumerate(replies):
                if self._lose(r):
                    continue
                self.link.queue(mavlink_replies.to_mavlink(r))
                if i % 40 == 39:
                    self.link.flush()
            self.link.flush()
        self.link.close()

    def _lose(self, r) -> bool:
        # Each chosen chunk is lost once: the GCS must ask for it again.
        if not self.drop_every or not isinstance(r, LogDataReply) or r.count == 0:
            return False
        chunk = r.ofs // 90
        if chunk % self.drop_every == 3 and chunk not in self.dropped:
            self.dropped.add(chunk)
            return True
        return False


@pytest.fixture
def recorded_logs(tmp_path):
    log_dir = tmp_path / "logs"
    utc = iter([1_797_135_000.0, 1_797_135_100.0])
    rec = Recorder(str(log_dir), 1, wall_clock=FakeClock(), utc_clock=lambda: next(utc),
                   start_thread=False)
    flight = Flight()
    flight.fly(rec, 0, 40)
    flight.fly(rec, 40, 1, armed=False)
    flight.fly(rec, 41, 300)
    rec.close()
    return log_dir


@pytest.fixture
def peer(request, recorded_logs):
    p = LogPeer(str(recorded_logs), drop_every=getattr(request, "param", 0))
    p.start()
    yield p
    p.stop = True
    p.join(5)


@pytest.mark.parametrize("peer", [7], indirect=True)
def test_a_log_downloads_with_pymavlink_byte_for_byte_despite_lost_chunks(peer, recorded_logs):
    with connect(f"udpout:127.0.0.1:{peer.port}", timeout_s=5) as link:
        logs = log_download.list_logs(link)
        assert [e.id for e in logs] == [0, 1]
        latest = log_download._pick(logs, "latest")
        data = log_download.download_log(link, latest, timeout_s=5)
    assert peer.dropped, "the test lost chunks on purpose"
    on_disk = sorted(os.listdir(recorded_logs))[1]
    assert data == (recorded_logs / on_disk).read_bytes()


def test_the_download_tool_writes_a_log_the_reader_opens(peer, recorded_logs, tmp_path):
    out = tmp_path / "got.mcap"
    rc = log_download.main(["--connect", f"udpout:127.0.0.1:{peer.port}",
                            "--heartbeat-timeout", "5", "get", "0", "--out", str(out)])
    assert rc == 0
    log = read_log(str(out))
    assert not log.truncated and len(log.by_topic("/estimator/state")) == 41


def test_asking_for_a_log_the_vehicle_does_not_have_fails_clearly(peer, capsys):
    rc = log_download.main(["--connect", f"udpout:127.0.0.1:{peer.port}",
                            "--heartbeat-timeout", "5", "get", "9"])
    assert rc == 1
    assert "no log 9 (the vehicle has ids 0, 1)" in capsys.readouterr().err
