"""The impairment proxy the link tests rely on: it forwards both ways, and drops, duplicates,
reorders, delays, jitters and blacks out at the rates and times it is given (and counts exactly
what it did), the same way for the same seed."""
from __future__ import annotations

import socket
import struct
import time

import pytest

from tests.lossy_proxy import LossyProxy

N = 2000          # datagrams per rate measurement
BATCH = 50        # sent before draining, so no socket buffer ever overflows on loopback


def udp_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.0)
    return s


def drain(sock: socket.socket, out: list, until, timeout_s: float = 10.0) -> None:
    """Receive into ``out`` (payload, sender) pairs until ``until()`` (checked when nothing is
    waiting) or the timeout: a generous one, the waits end on ``until`` (order of events)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            out.append(sock.recvfrom(65535))
            continue
        except BlockingIOError:
            pass
        if until():
            return
        time.sleep(0.001)


def binomial_bounds(n: int, p: float, sigmas: float = 4.0) -> tuple[float, float]:
    sd = (n * p * (1 - p)) ** 0.5
    return n * p - sigmas * sd, n * p + sigmas * sd


@pytest.fixture
def target():
    s = udp_socket()
    yield s
    s.close()


@pytest.fixture
def client():
    s = udp_socket()
    yield s
    s.close()


def send_up(proxy: LossyProxy, client, target, n: int) -> list[bytes]:
    """``n`` numbered datagrams client → proxy → target; what the target received, in order."""
    got: list = []
    for start in range(0, n, BATCH):
        for seq in range(start, min(start + BATCH, n)):
            client.sendto(struct.pack("<I", seq) + b"x" * 20, proxy.address)
        sent = min(start + BATCH, n)
        # Done when the proxy has decided on every datagram and the target holds what it sent
        # (drain is done with the condition when it returns: ``sent`` is this batch's, B023).
        drain(target, got, lambda: proxy.stats.up.received == sent  # noqa: B023
              and proxy.held == 0 and len(got) == proxy.stats.up.forwarded)
    return [d for d, _ in got]


def test_forwards_client_datagrams_to_the_target_and_answers_back_to_the_client(client,
                                                                                target):
    with LossyProxy(target.getsockname()) as proxy:
        client.sendto(b"hello", proxy.address)
        got: list = []
        drain(target, got, lambda: got)
        assert [d for d, _ in got] == [b"hello"]
        upstream = got[0][1]
        assert upstream != client.getsockname()  # the target sees the proxy, not the client
        target.sendto(b"hi back", upstream)
        back: list = []
        drain(client, back, lambda: back)
        assert back == [(b"hi back", proxy.address)]  # from the proxy's listening port
        assert proxy.clients == [client.getsockname()]


def test_each_client_gets_its_own_upstream_socket_and_only_its_own_answers(target):
    a, b = udp_socket(), udp_socket()
    try:
        with LossyProxy(target.getsockname()) as proxy:
            a.sendto(b"from a", proxy.address)
            b.sendto(b"from b", proxy.address)
            got: list = []
            drain(target, got, lambda: len(got) == 2)
            by_payload = dict(got)
            assert set(by_payload) == {b"from a", b"from b"}
            assert by_payload[b"from a"] != by_payload[b"from b"]
            target.sendto(b"to a", by_payload[b"from a"])
            target.sendto(b"to b", by_payload[b"from b"])
            got_a: list = []
            got_b: list = []
            # Until the proxy has taken both answers and the clients hold all it sent on: a
            # misrouted answer would be in the wrong list then, not still on its way.
            deadline = time.monotonic() + 10.0
            while not (proxy.stats.down.received == 2 and proxy.held == 0
                       and len(got_a) + len(got_b) == proxy.stats.down.forwarded):
                assert time.monotonic() < deadline, (proxy.stats.down, got_a, got_b)
                drain(a, got_a, lambda: True)
                drain(b, got_b, lambda: True)
                time.sleep(0.001)
            assert proxy.stats.down.forwarded == 2
            assert [d for d, _ in got_a] == [b"to a"]
            assert [d for d, _ in got_b] == [b"to b"]
    finally:
        a.close()
        b.close()


def test_drops_upstream_datagrams_at_the_given_rate_and_counts_each_drop(client, target):
    with LossyProxy(target.getsockname(), drop=0.3, seed=1) as proxy:
        got = send_up(proxy, client, target, N)
        st = proxy.stats.up
    assert st.received == N
    assert st.dropped + len(got) == N  # every datagram either arrived or was counted dropped
    lo, hi = binomial_bounds(N, 0.3)
    assert lo <= st.dropped <= hi, st.dropped
    seqs = [struct.unpack("<I", d[:4])[0] for d in got]
    assert seqs == sorted(set(seqs))  # nothing duplicated or reordered when not asked


def test_drops_downstream_datagrams_at_the_given_rate(client, target):
    with LossyProxy(target.getsockname(), drop_up=0.0, drop_down=0.3, seed=2) as proxy:
        client.sendto(b"open", proxy.address)
        first: list = []
        drain(target, first, lambda: first)
        upstream = first[0][1]
        back: list = []
        for start in range(0, N, BATCH):
            for seq in range(start, min(start + BATCH, N)):
                target.sendto(struct.pack("<I", seq), upstream)
            sent = min(start + BATCH, N)
            # drain is done with the condition when it returns: ``sent`` is this batch's (B023).
            drain(client, back, lambda: proxy.stats.down.received == sent  # noqa: B023
                  and len(back) == proxy.stats.down.forwarded)
        st = proxy.stats.down
    assert proxy.stats.up.dropped == 0
    assert st.received == N and st.dropped + len(back) == N
    lo, hi = binomial_bounds(N, 0.3)
    assert lo <= st.dropped <= hi, st.dropped


def test_same_seed_drops_the_same_datagrams(client, target):
    patterns = []
    for _ in range(2):
        with LossyProxy(target.getsockname(), drop=0.3, seed=42) as proxy:
            got = send_up(proxy, client, target, 300)
        patterns.append([struct.unpack("<I", d[:4])[0] for d in got])
    assert patterns[0] == patterns[1]
    with LossyProxy(target.getsockname(), drop=0.3, seed=43) as proxy:
        other = [struct.unpack("<I", d[:4])[0] for d in send_up(proxy, client, target, 300)]
    assert other != patterns[0]


def test_duplicates_at_the_given_rate_with_identical_payloads(client, target):
    with LossyProxy(target.getsockname(), duplicate=0.2, seed=3) as proxy:
        got = send_up(proxy, client, target, N)
        st = proxy.stats.up
    assert st.dropped == 0
    assert len(got) == N + st.duplicated
    lo, hi = binomial_bounds(N, 0.2)
    assert lo <= st.duplicated <= hi, st.duplicated
    counts: dict[bytes, int] = {}
    for d in got:
        counts[d] = counts.get(d, 0) + 1
    assert len(counts) == N  # every datagram arrived, none altered
    assert sum(c - 1 for c in counts.values()) == st.duplicated
    assert max(counts.values()) == 2


def test_reorders_a_fraction_by_swapping_neighbours_and_loses_nothing(client, target):
    with LossyProxy(target.getsockname(), reorder=0.1, seed=4) as proxy:
        got = send_up(proxy, client, target, N)
        st = proxy.stats.up
    seqs = [struct.unpack("<I", d[:4])[0] for d in got]
    assert sorted(seqs) == list(range(N))  # all there, once each
    inversions = sum(1 for a, b in zip(seqs, seqs[1:]) if b < a)
    # Each held datagram goes right after its successor: one swap of neighbours each, except
    # a batch's last datagram, which the hold timer releases in place (nothing follows it).
    assert 0 < inversions <= st.reordered <= inversions + N // BATCH
    assert all(a - b == 1 for a, b in zip(seqs, seqs[1:]) if b < a)
    lo, hi = binomial_bounds(N, 0.1 * 0.9)  # held only when nothing is held already
    assert 0.5 * lo <= st.reordered <= 1.5 * hi


def test_a_held_datagram_is_released_after_the_hold_time_when_nothing_follows(client, target):
    with LossyProxy(target.getsockname(), reorder=1.0, reorder_hold_s=0.2) as proxy:
        t0 = time.monotonic()
        client.sendto(b"lonely", proxy.address)
        got: list = []
        drain(target, got, lambda: got)
        waited = time.monotonic() - t0
    assert [d for d, _ in got] == [b"lonely"]   # released: nothing else would have sent it
    # Not before its hold time (a floor: the hold starts after t0); and by its timer, not
    # much later (the bound is wide for a loaded machine, the proxy ticks every 10 ms).
    assert 0.2 <= waited < 0.2 + 2.5


def test_rejects_bad_rates_delays_outages_and_non_loopback_targets():
    for bad in (dict(drop=1.5), dict(duplicate=-0.1), dict(delay_s=-1.0), dict(jitter_s=90.0),
                dict(outages=((1.0, 0.0),)), dict(outages=((-1.0, 2.0),))):
        with pytest.raises(ValueError):
            LossyProxy(("127.0.0.1", 9), **bad)
    with pytest.raises(ValueError):
        LossyProxy(("10.0.0.1", 9))


def seqs_of(got: list[bytes]) -> list[int]:
    return [struct.unpack("<I", d[:4])[0] for d in got]


def test_delay_holds_every_datagram_at_least_that_long_and_keeps_order(client, target):
    with LossyProxy(target.getsockname(), delay_s=0.08) as proxy:
        t0 = time.monotonic()
        client.sendto(b"late", proxy.address)
        got: list = []
        drain(target, got, lambda: got)
        waited = time.monotonic() - t0
        assert [d for d, _ in got] == [b"late"]
        assert waited >= 0.08          # a latency floor: it cannot arrive sooner
    with LossyProxy(target.getsockname(), delay_s=0.02) as proxy:
        ordered = send_up(proxy, client, target, 200)
        assert proxy.stats.up.delayed == 200
    assert seqs_of(ordered) == list(range(200))   # a fixed delay reorders nothing


def test_jitter_spreads_arrivals_and_reorders_close_datagrams_but_loses_none(client, target):
    with LossyProxy(target.getsockname(), delay_s=0.01, jitter_s=0.03, seed=5) as proxy:
        got = send_up(proxy, client, target, 500)
        st = proxy.stats.up
    seqs = seqs_of(got)
    assert sorted(seqs) == list(range(500)) and st.lost == 0
    assert seqs != list(range(500))   # datagrams 0.03 s apart in latency overtook each other


class Clock:
    """A clock the test moves: outage windows on it open and close exactly when it says."""

    def __init__(self, t: float = 1000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_outage_window_loses_everything_inside_it_both_ways_and_nothing_outside(client,
                                                                                target):
    clock = Clock()
    with LossyProxy(target.getsockname(), clock=clock) as proxy:
        client.sendto(b"before", proxy.address)
        got: list = []
        drain(target, got, lambda: got)
        upstream = got[0][1]
        frm, until = proxy.outage(0.3)
        assert (frm, until) == (1000.0, pytest.approx(1000.3)) and proxy.in_outage()
        for i in range(20):
            client.sendto(b"up %d" % i, proxy.address)
            target.sendto(b"down %d" % i, upstream)
        back: list = []
        drain(client, back, lambda: proxy.stats.down.received == 20)
        drain(target, got, lambda: proxy.stats.up.received == 21)
        assert back == [] and [d for d, _ in got] == [b"before"]
        assert proxy.stats.up.blacked_out == 20 and proxy.stats.down.blacked_out == 20
        clock.t = until - 1e-3     # its last moment: still out
        client.sendto(b"late", proxy.address)
        target.sendto(b"late", upstream)
        drain(client, back, lambda: proxy.stats.down.received == 21)
        drain(target, got, lambda: proxy.stats.up.received == 22)
        assert proxy.stats.up.blacked_out == 21 and proxy.stats.down.blacked_out == 21
        clock.t = until            # over: a window is [from, until)
        assert not proxy.in_outage()
        client.sendto(b"after", proxy.address)
        drain(target, got, lambda: len(got) == 2)
        target.sendto(b"after", upstream)
        drain(client, back, lambda: back)
    assert [d for d, _ in got] == [b"before", b"after"] and [d for d, _ in back] == [b"after"]
    assert proxy.stats.up.lost == proxy.stats.down.lost == 21


def test_outages_given_at_start_count_from_start_on_the_wall_clock(client, target):
    """By default windows are wall (monotonic) time from start(): checked at given moments,
    with windows long enough that no stall of this machine moves a moment across an edge."""
    proxy = LossyProxy(target.getsockname(), outages=((20.0, 30.0),))
    t0 = time.monotonic()
    assert not proxy.in_outage(t0 + 25.0)    # not started: no window yet
    with proxy:
        t1 = time.monotonic()               # it started in [t0, t1]
        assert not proxy.in_outage(t0 + 19.99)
        assert proxy.in_outage(t1 + 20.0) and proxy.in_outage(t0 + 49.99)
        assert not proxy.in_outage(t1 + 50.0)
        frm, until = proxy.outage(5.0, start_in_s=1.0)   # and from now, on the same clock
        assert t1 + 1.0 <= frm <= time.monotonic() + 1.0 and until == pytest.approx(frm + 5.0)


def test_same_seed_makes_the_same_decisions_with_every_impairment_on(client, target):
    """Which datagrams are dropped, doubled and held back depends on the seed alone (the order
    of arrival under jitter may differ with scheduling; the multiset may not)."""
    runs = []
    for seed in (11, 11, 12):
        # A held datagram goes after its successor, or alone after the hold time: a hold
        # longer than any stall of the sender mid-batch keeps that a matter of the seed.
        with LossyProxy(target.getsockname(), drop=0.2, duplicate=0.1, reorder=0.1,
                        reorder_hold_s=0.3, jitter_s=0.002, seed=seed) as proxy:
            got = send_up(proxy, client, target, 400)
            st = proxy.stats.up
        runs.append((sorted(seqs_of(got)), st.dropped, st.duplicated, st.reordered))
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]
    assert runs[0][1] > 0 and runs[0][2] > 0 and runs[0][3] > 0
