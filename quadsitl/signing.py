"""MAVLink 2 message signing on the vehicle side: key store, verification, replay rules, policy.

Per the MAVLink signing spec: the signature is the first 6 bytes of SHA-256(key ‖ frame up to
and including the 7-byte link-id + timestamp block); the timestamp counts 10 µs since
2015-01-01. A signed frame is accepted when its signature checks out and its timestamp is
newer than the last one accepted on its stream (link id, system, component); the first frame
of a new stream may be at most one minute behind our own timestamp. The signature is checked
before the timestamp is believed: pymavlink's ``check_signature`` records the timestamp of a
stream first, so one forged frame with a far-future timestamp would lock that stream out.

Policy as PX4's ``MAV_SIGN_CFG`` (≤ v1.17): with no key everything is accepted; with a key,
0 accepts unsigned and wrongly signed frames (they are still counted), 1 and 2 accept only
good signatures (PX4's 1 exempts USB links; we have none). RADIO_STATUS, ADSB_VEHICLE and
COLLISION pass unsigned always (PX4's list; the spec names RADIO_STATUS).

The key lives like PX4's: ``mavlink/mavlink-signing-key.bin`` under the storage directory,
the 32-byte key then the 64-bit little-endian timestamp, written atomically (temporary file,
fsync, rename, fsync of the directory) so a crash leaves the old key or the new, never half.
"""
from __future__ import annotations

import hashlib
import os
import struct
from dataclasses import dataclass

from quadsitl.atomic_file import remove_leftovers, write_atomic
from quadsitl.paramspec import param

IFLAG_SIGNED = 0x01
SIGNATURE_LEN = 13                  # link id (1) + timestamp (6) + signature (6)
KEY_LEN = 32
NEW_STREAM_WINDOW = 6_000_000       # one minute in the timestamp's 10 µs units
UNSIGNED_ALLOWED = frozenset({109, 246, 247})   # RADIO_STATUS, ADSB_VEHICLE, COLLISION
KEY_FILE = os.path.join("mavlink", "mavlink-signing-key.bin")

# What ``Signing.check`` found; None = nothing to count.
UNSIGNED, BAD_SIGNATURE, REPLAY = "unsigned", "bad_signature", "replay"


@dataclass(frozen=True)
class SigningParams:
    mode: int = param("MAV_SIGN_CFG", 0, 0, 2, "",
                      "with a signing key set: 0 unsigned messages accepted (counted), "
                      "1 and 2 only correctly signed ones (PX4's 1 exempts USB; no USB here)",
                      is_int=True)


class SigningKeyError(ValueError):
    """A key given on a command line or found in the key file is not usable."""


def key_from_text(text: str) -> bytes:
    """A 32-byte key from 64 hex digits, else SHA-256 of the text as a passphrase (the
    convention of MAVProxy's ``signing setup`` and Mission Planner)."""
    text = text.strip()
    if not text:
        raise SigningKeyError("empty signing key")
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode()).digest()


class KeyStore:
    """The key file in a storage directory."""

    def __init__(self, storage_dir: str):
        self.path = os.path.join(storage_dir, KEY_FILE)

    def load(self) -> tuple[bytes | None, int]:
        """(key or None when none is stored or it is all zeros, timestamp)."""
        remove_leftovers(self.path)
        try:
            with open(self.path, "rb") as f:
                data = f.read(KEY_LEN + 9)
        except FileNotFoundError:
            return None, 0
        if len(data) != KEY_LEN + 8:
            raise SigningKeyError(f"{self.path}: expected {KEY_LEN + 8} bytes, got {len(data)}")
        key, (timestamp,) = data[:KEY_LEN], struct.unpack("<Q", data[KEY_LEN:])
        return (None if key == bytes(KEY_LEN) and timestamp == 0 else key), timestamp

    def save(self, key: bytes | None, timestamp: int) -> None:
        write_atomic(self.path, (key or bytes(KEY_LEN)) + struct.pack("<Q", timestamp),
                     dir_mode=0o700)          # the file 0600: mkstemp's mode


class Signing:
    """One vehicle's signing state, shared by its links (one timestamp, one stream table)."""

    def __init__(self, store: KeyStore | None = None, mode: int = 0):
        self.store = store
        self.mode = mode
        self.key: bytes | None = None
        self.timestamp = 0
        if store is not None:
            self.key, self.timestamp = store.load()
        self._streams: dict[tuple[int, int, int], int] = {}
        self._mavs: list = []    # pymavlink MAVLink objects whose output we sign

    @property
    def active(self) -> bool:
        return self.key is not None

    @property
    def required(self) -> bool:
        return self.key is not None and self.mode != 0

    def attach(self, mav, link_id: int) -> None:
        """Sign what ``mav`` (a pymavlink MAVLink) packs, as PX4 signs its output once keyed."""
        mav.signing.link_id = link_id
        self._mavs.append(mav)
        self._configure(mav)

    def _configure(self, mav) -> None:
        # Only packing reads this key: the links decode with MAVLink objects of their own,
        # keyless, and leave verification to ``check``.
        s = mav.signing
        s.secret_key = self.key
        s.sign_outgoing = self.key is not None
        s.timestamp = max(s.timestamp, self.timestamp)

    def check(self, frame, msg_id: int, src_system: int, src_component: int
              ) -> tuple[bool, str | None]:
        """(accept, what to count) for one CRC-checked MAVLink 2 frame."""
        key = self.key
        if key is None:
            return True, None
        signed = len(frame) > SIGNATURE_LEN and frame[0] == 0xFD and frame[2] & IFLAG_SIGNED
        if not signed:
            if msg_id in UNSIGNED_ALLOWED:
                return True, None
            return self.mode == 0, UNSIGNED
        if hashlib.sha256(key + bytes(frame[:-6])).digest()[:6] != bytes(frame[-6:]):
            return self.mode == 0, BAD_SIGNATURE
        timestamp = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[-13], src_system, src_component)
        last = self._streams.get(stream)
        if (timestamp <= last) if last is not None else \
                (timestamp + NEW_STREAM_WINDOW < self.timestamp):
            return self.mode == 0, REPLAY
        self._streams[stream] = timestamp
        if timestamp > self.timestamp:
            self.timestamp = timestamp
            for mav in self._mavs:   # our next frames must not be older than theirs
                if mav.signing.timestamp < timestamp:
                    mav.signing.timestamp = timestamp
        return True, None

    def verified(self, frame, src_system: int, src_component: int) -> bool:
        """Whether ``frame`` was accepted with a good signature (SETUP_SIGNING needs one)."""
        return (self.key is not None and len(frame) > SIGNATURE_LEN
                and bool(frame[2] & IFLAG_SIGNED)
                and self._streams.get((frame[-13], src_system, src_component))
                == int.from_bytes(frame[-12:-6], "little"))

    def set_key(self, key: bytes, timestamp: int) -> None:
        """SETUP_SIGNING: a new key and initial timestamp; an all-zero key and timestamp 0
        switch signing off (spec). Stored before it takes effect: OSError leaves all as it was."""
        if len(key) != KEY_LEN:
            raise SigningKeyError(f"a signing key has {KEY_LEN} bytes, got {len(key)}")
        new_key = None if key == bytes(KEY_LEN) and timestamp == 0 else bytes(key)
        if self.store is not None:
            self.store.save(new_key, timestamp)
        self.key, self.timestamp = new_key, timestamp
        self._streams.clear()
        for mav in self._mavs:
            mav.signing.timestamp = timestamp
            self._configure(mav)

    def save(self) -> None:
        """Keep the timestamp across restarts (spec: it must never go backwards)."""
        if self.store is not None and self.key is not None:
            stamps = [self.timestamp] + [m.signing.timestamp for m in self._mavs]
            self.store.save(self.key, max(stamps))
