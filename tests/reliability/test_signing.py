"""MAVLink 2 signing: the rules on a real socket (quadsitl.mavlink_udp + quadsitl.signing),
then the vehicle end to end — SETUP_SIGNING, MAV_SIGN_CFG, the stored key across a restart,
and the ground-station tools' --signing-key."""
from __future__ import annotations

import os
import socket
import struct
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.dialects.v20 import common as MAV

from quadsitl.mavlink_udp import MavlinkUdp
from quadsitl.ports import instance_ports
from quadsitl.signing import KEY_FILE, KeyStore, Signing, key_from_text
from tests.conftest import REPO, free_instance
from tests.reliability.test_hostile_input import rx_values
from tests.stack import Vehicle, autopilot_args, simulator_args

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
T0 = 300_000_000_000    # a 2024 timestamp (10 µs units since 2015)


def signer(key: bytes, timestamp: int, link_id: int = 3, sysid: int = 255) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=190)
    mav.signing.secret_key, mav.signing.sign_outgoing = key, True
    mav.signing.timestamp, mav.signing.link_id = timestamp, link_id
    return mav


def ping(mav, seq: int = 0) -> bytes:
    return mavlink2.MAVLink_ping_message(1, seq, 0, 0).pack(mav)


def unsigned(msg) -> bytes:
    return msg.pack(mavlink2.MAVLink(None, srcSystem=255, srcComponent=190))


class Rig:
    """A receiving endpoint with signing on a loopback port and a raw sender."""

    def __init__(self, signing: Signing):
        self.link = MavlinkUdp("udpin", "127.0.0.1", 0, 1, 1)
        self.link.signing = signing
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, data: bytes) -> list[str]:
        n = self.link.counters.datagrams_in + 1
        self.tx.sendto(data, self.link.sock.getsockname())
        out, deadline = [], time.monotonic() + 5
        while self.link.counters.datagrams_in < n and time.monotonic() < deadline:
            out += self.link.receive()
        return [m.get_type() for m in out]

    def close(self):
        self.link.close()
        self.tx.close()


@pytest.fixture
def rig(tmp_path):
    signing = Signing(KeyStore(str(tmp_path)), mode=1)
    signing.set_key(KEY, T0)
    r = Rig(signing)
    yield r
    r.close()


def test_required_accepts_only_good_fresh_signatures(rig):
    c = rig.link.counters
    good = signer(KEY, T0 + 10)
    first = ping(good)
    assert rig.send(first) == ["PING"]
    assert rig.send(first) == [] and c.replay == 1                        # the same frame again
    assert rig.send(ping(signer(OTHER_KEY, T0 + 20))) == [] and c.bad_signature == 1
    assert rig.send(unsigned(mavlink2.MAVLink_ping_message(1, 0, 0, 0))) == [] and c.unsigned == 1
    # RADIO_STATUS passes unsigned (the spec's exception), uncounted.
    assert rig.send(unsigned(mavlink2.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7))) \
        == ["RADIO_STATUS"]
    # A new stream more than a minute behind our timestamp is a replay of an old session.
    assert rig.send(ping(signer(KEY, T0 - 7_000_000, link_id=9))) == [] and c.replay == 2
    assert rig.send(ping(signer(KEY, T0 - 5_000_000, link_id=10))) == ["PING"]
    assert rig.send(ping(good)) == ["PING"]                                # its next frame
    assert c.rejected() == 4


def test_a_forged_future_timestamp_does_not_lock_a_stream_out(rig):
    """pymavlink's check_signature believes the timestamp before the signature; a forgery
    with the stream's ids and a far-future timestamp would then refuse the real sender."""
    forged = signer(OTHER_KEY, T0 + 10**12, link_id=3)
    assert rig.send(ping(forged)) == [] and rig.link.counters.bad_signature == 1
    assert rig.send(ping(signer(KEY, T0 + 100, link_id=3))) == ["PING"]


def test_unsigned_fast_path_frames_are_refused_when_required(rig):
    from quadsitl.mavlink_fast import HIL_SENSOR
    frame = HIL_SENSOR.frame(0, 255, 190, 1000, *([0.0] * 13), 0x1FFF, 0)
    assert rig.send(frame) == [] and rig.link.counters.unsigned == 1


def test_optional_mode_accepts_but_counts(tmp_path):
    signing = Signing(KeyStore(str(tmp_path)), mode=0)
    signing.set_key(KEY, T0)
    r = Rig(signing)
    try:
        assert r.send(unsigned(mavlink2.MAVLink_ping_message(1, 0, 0, 0))) == ["PING"]
        assert r.send(ping(signer(OTHER_KEY, T0 + 1))) == ["PING"]
        assert r.link.counters.unsigned == 1 and r.link.counters.bad_signature == 1
    finally:
        r.close()


def test_key_file_is_px4s_layout_and_survives_reload(tmp_path):
    s = Signing(KeyStore(str(tmp_path)))
    s.set_key(KEY, T0)
    s.timestamp = T0 + 5
    s.save()
    path = os.path.join(tmp_path, KEY_FILE)
    with open(path, "rb") as f:
        raw = f.read()
    assert raw == KEY + struct.pack("<Q", T0 + 5)
    assert os.stat(path).st_mode & 0o077 == 0          # the secret is the owner's alone
    again = Signing(KeyStore(str(tmp_path)))
    assert again.key == KEY and again.timestamp == T0 + 5
    again.set_key(bytes(32), 0)                        # the spec's "disable"
    assert not Signing(KeyStore(str(tmp_path))).active


def test_key_text_forms():
    assert key_from_text(KEY.hex()) == KEY
    assert len(key_from_text("a passphrase")) == 32


# ---- the vehicle ----------------------------------------------------------------------------
def sign_gcs(v: Vehicle, key: bytes) -> None:
    v.gcs.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=lambda mav, mid: True,
                        link_id=1)


class SignedVehicle(Vehicle):
    """A ground station that signs from its very first heartbeat (a vehicle requiring
    signatures answers nothing else)."""
    key: bytes | None = None

    def pump(self) -> None:
        if self.key is not None and self.gcs.mav.signing.secret_key is None:
            sign_gcs(self, self.key)
        super().pump()


def start(spawn, storage: str, key: bytes | None = None, mode: int = 1):
    i = free_instance()
    ap = spawn(*autopilot_args(i, "--storage-dir", storage, "--param", f"MAV_SIGN_CFG={mode}"))
    spawn(*simulator_args(i))
    SignedVehicle.key = key
    return ap, SignedVehicle(i)


def raw_send(v: Vehicle, data: bytes) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(data, ("127.0.0.1", instance_ports(v.instance).gcs))


def param_set(mav, v: Vehicle, value: float) -> bytes:
    return mavlink2.MAVLink_param_set_message(v.sysid, 1, b"MPC_XY_CRUISE", value,
                                              MAV.MAV_PARAM_TYPE_REAL32).pack(mav)


def cruise(v: Vehicle) -> float:
    v.pump()   # replies to other senders (the tool's, broadcast to every peer) come before
    mark = len(v.log)
    v.gcs.mav.param_request_read_send(v.sysid, 1, b"MPC_XY_CRUISE", -1)
    return v.wait_message("PARAM_VALUE", lambda m: m.param_id == "MPC_XY_CRUISE",
                          since=mark).param_value


def now_ts() -> int:
    return int((time.time() - 1420070400) * 1e5)


@pytest.mark.integration
@pytest.mark.slow
def test_vehicle_signing_end_to_end(spawn, tmp_path):
    storage = str(tmp_path / "storage")
    ap, v = start(spawn, storage)
    try:
        assert cruise(v) == pytest.approx(5.0)          # no key yet: unsigned is fine
        ts = now_ts()
        v.gcs.mav.setup_signing_send(v.sysid, 1, KEY, ts)   # trusted on first use
        sign_gcs(v, KEY)
        v.wait(lambda: "Signing key set" in v.texts, 30, "the key taken")
        with open(os.path.join(storage, KEY_FILE), "rb") as f:
            stored = f.read()
        assert stored[:32] == KEY and struct.unpack("<Q", stored[32:])[0] >= ts
        # What the vehicle sends is signed now.
        v.wait_message("HEARTBEAT", lambda m: m._header.incompat_flags & 1)

        # Unsigned, wrongly signed and replayed sets change nothing; each is counted.
        plain = mavlink2.MAVLink(None, srcSystem=250, srcComponent=190)
        raw_send(v, param_set(plain, v, 7.0))
        raw_send(v, param_set(signer(OTHER_KEY, now_ts(), link_id=5, sysid=250), v, 8.0))
        good = signer(KEY, now_ts(), link_id=6, sysid=250)
        first = param_set(good, v, 9.0)
        raw_send(v, first)
        v.wait(lambda: cruise(v) == pytest.approx(9.0), 30, "the signed set")
        raw_send(v, param_set(good, v, 10.0))
        v.wait(lambda: cruise(v) == pytest.approx(10.0), 30, "the next signed set")
        raw_send(v, first)                                # replayed: must not undo it
        raw_send(v, unsigned(mavlink2.MAVLink_radio_status_message(1, 2, 3, 4, 5, 6, 7)))
        raw_send(v, mavlink2.MAVLink_setup_signing_message(v.sysid, 1, list(OTHER_KEY), 1)
                 .pack(plain))                            # re-keying needs the old key
        want = {"RX_UNSIGN": 2, "RX_BADSIG": 1, "RX_REPLAY": 1}
        v.wait(lambda: all(rx_values(v).get(k) == n for k, n in want.items()), 30,
               f"signing counts {want}")
        assert cruise(v) == pytest.approx(10.0)
        assert "Signing key set" == [t for t in v.texts if t.startswith("Signing")][-1]

        # The ground-station tools sign with --signing-key, and are ignored without it.
        # A patient tool where it must get through; the refused one is meant to time out.
        tool = [sys.executable, "-m", "gcs_scripts.params", "--connect",
                f"udpout:127.0.0.1:{instance_ports(v.instance).gcs}", "--heartbeat-timeout"]
        ok = subprocess.run([*tool, "20", "--signing-key", KEY.hex(), "set", "MPC_XY_CRUISE",
                             "6"],
                            cwd=REPO, capture_output=True, text=True, timeout=60)
        assert ok.returncode == 0, ok.stderr
        assert cruise(v) == pytest.approx(6.0)
        refused = subprocess.run([*tool, "3", "set", "MPC_XY_CRUISE", "4"], cwd=REPO,
                                 capture_output=True, text=True, timeout=60)
        assert refused.returncode != 0
        assert cruise(v) == pytest.approx(6.0)
        # The tools with an optional --connect take the key too.
        live = subprocess.run([sys.executable, "-m", "gcs_scripts.analyze", "--connect",
                               f"udpout:127.0.0.1:{instance_ports(v.instance).gcs}",
                               "--signing-key", KEY.hex(), "--duration", "1", "--out",
                               str(tmp_path / "live")],
                              cwd=REPO, capture_output=True, text=True, timeout=60)
        assert live.returncode == 0, live.stderr
        bad = subprocess.run([sys.executable, "-m", "gcs_scripts.readiness", "--connect",
                              "udpout:127.0.0.1:9", "--signing-key", " "], cwd=REPO,
                             capture_output=True, text=True, timeout=60)
        assert bad.returncode == 2 and "empty signing key" in bad.stderr
    finally:
        v.close()
    assert ap.stop()[0] == 0

    # Restarted on the same storage: the key is back, and so is the rule.
    ap, v = start(spawn, storage, KEY)
    try:
        assert cruise(v) == pytest.approx(6.0)          # persisted, and answered signed
        raw_send(v, param_set(mavlink2.MAVLink(None, srcSystem=250, srcComponent=190), v, 3.0))
        v.wait(lambda: rx_values(v).get("RX_UNSIGN") == 1, 30, "the unsigned set counted")
        assert cruise(v) == pytest.approx(6.0)
        # A signed blank key switches signing off (spec); unsigned is welcome again.
        v.gcs.mav.setup_signing_send(v.sysid, 1, [0] * 32, 0)
        v.wait(lambda: "Signing disabled" in v.texts, 30, "signing disabled")
        v.key = None
        v.gcs.disable_signing()
        v.set_param("MPC_XY_CRUISE", 4.5)
        assert cruise(v) == pytest.approx(4.5)
    finally:
        v.close()
