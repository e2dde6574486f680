"""Vehicle instance ports (the contract's PX4 SITL numbering), whether they are free, and
leases on them that keep launchers running in parallel processes off each other's ports."""
from __future__ import annotations

import fcntl
import os
import socket
import tempfile
import threading
from collections.abc import Iterable
from typing import NamedTuple


class InstancePorts(NamedTuple):
    sim: int        # the simulator link (HIL), the autopilot binds it
    api: int        # the API/offboard link the autopilot binds
    control: int    # the simulator's control link (ground truth, SIM_* parameters)
    gcs: int        # the ground-station link the autopilot binds


def instance_ports(instance: int) -> InstancePorts:
    """Simulator link, API link, simulator control link and GCS link of instance ``i``."""
    return InstancePorts(4560 + instance, 14580 + instance, 14600 + instance, 18570 + instance)


def api_peer_port(instance: int) -> int:
    """Where instance ``i``'s API link sends first (MAVSDK's udpin port): 14540+i, which
    is instance (i−40)'s API port (PX4's numbering)."""
    return 14540 + instance


MAX_INSTANCE = 65535 - 18570    # the highest instance whose GCS port exists


def port_free(port: int) -> bool:
    """Whether UDP ``port`` on 127.0.0.1 can be bound now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


# A free port is only free until the vehicle started on it binds it, a second or more later on
# a loaded host; two launchers in parallel processes (test workers, campaign workers) could both
# find it free in that window. So a launcher leases an instance's ports first: one file a port,
# flock'ed, held until released. The kernel drops the locks of a process that dies, so no lease
# outlives its holder. Ports, not instances, are leased: instance i's API port is instance
# (i − 20)'s simulator control port.
LEASE_DIR = os.path.join(tempfile.gettempdir(), "quadsitl-ports")

_held: dict[int, list[int]] = {}   # instance → the lock files' descriptors this process holds
_held_lock = threading.Lock()       # campaign workers claim from threads of one process


def _lock(port: int) -> int | None:
    os.makedirs(LEASE_DIR, exist_ok=True)
    fd = os.open(os.path.join(LEASE_DIR, f"udp-{port}.lock"), os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _unlock(fds: list[int]) -> None:
    for fd in fds:
        os.close(fd)      # closing the only descriptor of the file drops its lock


def claim_instance(candidates: Iterable[int]) -> int | None:
    """The first of ``candidates`` whose four ports are free and not leased, now leased to this
    process until ``release_instance``; None if there is none. A second claim in this process
    does not get an instance it holds already (its locks refuse the process's own new ones)."""
    with _held_lock:
        for i in candidates:
            if i in _held:
                continue
            fds: list[int] = []
            for port in instance_ports(i):
                fd = _lock(port)
                if fd is None:
                    break
                fds.append(fd)
            if len(fds) == 4 and all(port_free(p) for p in instance_ports(i)):
                _held[i] = fds
                return i
            _unlock(fds)
    return None


def release_instance(instance: int) -> None:
    """Give back the lease ``claim_instance`` took (nothing if this process holds none)."""
    with _held_lock:
        _unlock(_held.pop(instance, []))


def held_instances() -> list[int]:
    with _held_lock:
        return sorted(_held)
