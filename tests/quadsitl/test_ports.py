"""Instance ports leased to one process: launchers in parallel processes never share them."""
from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from quadsitl.ports import claim_instance, held_instances, instance_ports, release_instance
from tests.conftest import REPO

# Away from the tests' vehicles (20..59), the experiments' (100…), campaigns' (140…) and the
# bench's (200…).
BLOCK = range(240, 244)
CLAIM = ("import sys; from quadsitl.ports import claim_instance; "
         "print(claim_instance(range(240, 244)), flush=True); sys.stdin.read()")


@pytest.fixture
def lease_free():
    yield
    for i in held_instances():
        release_instance(i)


def other_process_claim() -> subprocess.Popen:
    """A process that claims the first free instance of BLOCK, says which, and holds it until
    its standard input closes."""
    return subprocess.Popen([sys.executable, "-c", CLAIM], cwd=REPO, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)


def test_a_leased_instance_is_not_given_to_another_process_until_released(lease_free):
    mine = claim_instance(BLOCK)
    assert mine == BLOCK[0]
    other = other_process_claim()
    try:
        assert int(other.stdout.readline()) == BLOCK[1]
    finally:
        other.communicate("")
    release_instance(mine)
    other = other_process_claim()
    try:
        assert int(other.stdout.readline()) == BLOCK[0]
    finally:
        other.communicate("")


def test_a_killed_holder_leaves_no_lease_behind(lease_free):
    other = other_process_claim()
    assert int(other.stdout.readline()) == BLOCK[0]
    other.kill()
    other.communicate()
    assert claim_instance(BLOCK) == BLOCK[0]


def test_this_process_does_not_get_its_own_instance_twice(lease_free):
    assert [claim_instance(BLOCK) for _ in BLOCK] == list(BLOCK)
    assert claim_instance(BLOCK) is None
    release_instance(BLOCK[2])
    assert claim_instance(BLOCK) == BLOCK[2]


def test_an_instance_whose_port_is_bound_is_skipped_and_left_unleased(lease_free):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", instance_ports(BLOCK[0])[3]))   # somebody's GCS link
        assert claim_instance(BLOCK) == BLOCK[1]
    assert held_instances() == [BLOCK[1]]
    assert claim_instance(BLOCK) == BLOCK[0]


def test_instances_sharing_a_port_exclude_each_other(lease_free):
    """Instance i's API port 14580+i is instance (i−20)'s simulator control port 14600+(i−20):
    the lease is on ports, so the two are never held at once."""
    assert instance_ports(BLOCK[0] + 20)[1] == instance_ports(BLOCK[0])[2]
    assert claim_instance([BLOCK[0]]) == BLOCK[0]
    other = subprocess.run([sys.executable, "-c",
                            f"from quadsitl.ports import claim_instance; "
                            f"print(claim_instance([{BLOCK[0] + 20}]))"],
                           cwd=REPO, capture_output=True, text=True, timeout=60)
    assert other.stdout.strip() == "None"
