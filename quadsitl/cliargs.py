"""Command-line pieces shared by the simulator, autopilot and launcher."""
from __future__ import annotations

import argparse
import signal


def parse_param(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` of a ``--param`` option."""
    name, _, value = text.partition("=")
    try:
        return name.strip(), float(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}") from exc


def parse_triple(text: str) -> tuple[float, float, float]:
    """Three comma-separated numbers (a home position, a wind vector)."""
    try:
        a, b, c = (float(p) for p in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"expected three comma-separated numbers, got {text!r}") from exc
    return a, b, c


def stop_on_signals(node) -> None:
    """SIGINT and SIGTERM ask ``node`` to stop at the end of its present loop iteration."""
    def stop(signum, frame):
        node.stop_requested = True

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
