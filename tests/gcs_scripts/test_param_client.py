"""gcs_scripts.param_client against a test peer that answers a PARAM_SET the way a busy link
can: an older PARAM_VALUE of the same name first, then the echo of the set."""
from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs_scripts import param_client
from gcs_scripts.link import connect
from gcs_scripts.param_client import REAL32, ParamError
from tests.gcs_scripts.peer_link import LoopbackTestPeer


class ParamPeer(LoopbackTestPeer):
    """Holds one REAL32 parameter; ``stale_first``: each answer to a set is preceded by a
    PARAM_VALUE with the value before it; ``refuse``: the set is not applied."""

    def __init__(self, stale_first: bool, refuse: bool = False):
        self.value, self.stale_first, self.refuse = 2.5, stale_first, refuse
        super().__init__()

    def _value(self, v: float):
        return mavlink2.MAVLink_param_value_message(b"MIS_TAKEOFF_ALT", v, REAL32, 1, 0)

    ECHO_AFTER_S = 0.1      # the echo trails the stale value, as a datagram queued behind it

    _echo_at = None

    def handle(self, msg) -> None:
        if msg.get_type() != "PARAM_SET":
            return
        old = self.value
        if not self.refuse:
            self.value = msg.param_value
        if self.stale_first:
            self.send(self._value(old))
            self._echo_at = time.monotonic() + self.ECHO_AFTER_S
        else:
            self.send(self._value(self.value))

    def tick(self, now_s: float) -> None:
        if self._echo_at is not None and now_s >= self._echo_at:
            self._echo_at = None
            self.send(self._value(self.value))


@pytest.mark.parametrize("stale_first", [False, True], ids=["clean", "stale echo first"])
def test_a_set_is_confirmed_by_its_echo_even_behind_an_older_value(stale_first):
    with ParamPeer(stale_first) as peer:
        link = connect(peer.url, timeout_s=5.0)
        try:
            got = param_client.set_value(link, "MIS_TAKEOFF_ALT", 7.0, REAL32)
        finally:
            link.close()
        assert got.value == pytest.approx(7.0) and peer.value == pytest.approx(7.0)
        assert len(peer.of_type("PARAM_SET")) == 1           # confirmed, not resent


def test_a_refused_set_still_fails_naming_the_value_kept():
    with ParamPeer(stale_first=True, refuse=True) as peer:
        link = connect(peer.url, timeout_s=5.0)
        try:
            with pytest.raises(ParamError, match="kept 2.5"):
                param_client.set_value(link, "MIS_TAKEOFF_ALT", 7.0, REAL32)
        finally:
            link.close()
