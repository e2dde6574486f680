"""Vehicle instance ports (the contract's PX4 SITL numbering) and whether they are free."""
from __future__ import annotations

import socket


def instance_ports(instance: int) -> tuple[int, int, int, int]:
    """Simulator link, API link, simulator control link and GCS link of instance ``i``."""
    return 4560 + instance, 14580 + instance, 14600 + instance, 18570 + instance


def port_free(port: int) -> bool:
    """Whether UDP ``port`` on 127.0.0.1 can be bound now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True
