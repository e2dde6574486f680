"""Command line of ``python -m autopilot``."""
from __future__ import annotations

import argparse
import sys

from autopilot.flightlog.recorder import LOG_QUEUE_ITEMS
from autopilot.node import ApConfig, AutopilotNode
from quadsitl.airframe import AirframeError, available_airframes
from quadsitl.cliargs import parse_param, stop_on_signals
from quadsitl.lifetime import exit_with_launcher
from quadsitl.paramspec import ParamError
from quadsitl.perf import format_budget_table


def parse_hostport(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    try:
        return host, int(port)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}") from exc


def parse_port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"expected a TCP port 0..65535, got {text!r}")
    return port


def _log_queue(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 100:
        raise argparse.ArgumentTypeError(f"expected at least 100 items, got {text!r}")
    return n


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m autopilot",
        description="quadsitl autopilot: a PX4-class multicopter flight stack (EKF, cascaded "
                    "PID, modes) behind PX4's HIL interface and MAVLink ground-station links.")
    p.add_argument("--instance", type=int, default=0,
                   help="vehicle instance I: system id 1+I, simulator port 4560+I, GCS link "
                        "18570+I, API link 14580+I (default 0)")
    p.add_argument("--sim", default=None, metavar="udpin:HOST:PORT|udpout:HOST:PORT",
                   help="simulator link: udpin binds and lets the simulator speak first (PX4's "
                        "default, udpin:127.0.0.1:4560+I); udpout speaks first (jMAVSim -udp)")
    p.add_argument("--airframe", default="quad_x_450",
                   help=f"airframe name or TOML path (bundled: {', '.join(available_airframes())})")
    p.add_argument("--gcs-bind", default="127.0.0.1",
                   help="address the GCS and API links bind (default 127.0.0.1)")
    p.add_argument("--gcs-remote", type=parse_hostport, default=("127.0.0.1", 14550),
                   metavar="HOST:PORT",
                   help="where the GCS link sends first (default 127.0.0.1:14550)")
    p.add_argument("--api-remote", type=parse_hostport, default=None, metavar="HOST:PORT",
                   help="where the API/offboard link sends first (default 127.0.0.1:14540+I)")
    p.add_argument("--param", type=parse_param, action="append", default=[], metavar="NAME=VALUE",
                   help="set a parameter at start (repeatable), e.g. MIS_TAKEOFF_ALT=5")
    p.add_argument("--storage-dir", default=None, metavar="DIR",
                   help="parameters (and missions) persist here across restarts (default: none)")
    p.add_argument("--log-dir", default=None, metavar="DIR",
                   help="record flight logs (MCAP, one per flight) here and serve them over "
                        "MAVLink log download (default: no logging)")
    p.add_argument("--log-split", choices=("flight", "run"), default="flight",
                   help="one log per flight, arming to disarming (PX4's default), or one for "
                        "the whole run")
    p.add_argument("--log-queue", type=_log_queue, default=LOG_QUEUE_ITEMS, metavar="ITEMS",
                   help="the recorder's queue between the control loop and its writer thread "
                        f"(as PX4's logger -b buffer; default {LOG_QUEUE_ITEMS:,} items)")
    p.add_argument("--foxglove-port", type=parse_port, default=0, metavar="PORT",
                   help="live view: serve the flight log's topics and a 3D scene over "
                        "Foxglove's WebSocket protocol on ws://127.0.0.1:PORT (Foxglove's "
                        "default is 8765), with or without --log-dir (default 0: off)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    exit_with_launcher()
    try:
        node = AutopilotNode(ApConfig(instance=args.instance, airframe=args.airframe, sim=args.sim,
                                      gcs_bind=args.gcs_bind, gcs_remote=args.gcs_remote,
                                      api_remote=args.api_remote, params=dict(args.param),
                                      storage_dir=args.storage_dir, log_dir=args.log_dir,
                                      log_split=args.log_split, log_queue=args.log_queue))
    except (AirframeError, ParamError, ValueError, OSError) as exc:
        print(f"autopilot: {exc}", file=sys.stderr)
        return 2
    if args.foxglove_port:
        try:
            port = node.logs.start_live_view(args.foxglove_port)
        except (RuntimeError, ValueError, OSError) as exc:   # the SDK's error: port taken
            print(f"autopilot: live view on port {args.foxglove_port}: {exc}", file=sys.stderr)
            node.logs.close()
            return 2
        if not args.quiet:
            print(f"autopilot: live view on ws://127.0.0.1:{port} (open it in Foxglove)",
                  flush=True)

    stop_on_signals(node)
    if not args.quiet:
        print(f"autopilot: system {node.sysid}, {node.hal.describe()}, "
              f"GCS link {node.gcs.sock.getsockname()}, API link {node.api.sock.getsockname()}",
              flush=True)
    node.run()
    if not args.quiet:
        c, a = node.cycle_perf.stats_us(), node.answer_perf.stats_us()
        print(f"autopilot: stopped after {node.ticks} sensor ticks; "
              f"cycle compute p50 {c['p50']:.0f} us, p99 {c['p99']:.0f} us, "
              f"mean {c['mean']:.0f} us; answer p50 {a['p50']:.0f} us, p99 {a['p99']:.0f} us",
              flush=True)
        if node.ticks:
            title = (f"autopilot: timing budget, QS_CTRL {node.stack.controllers.selected} "
                     f"at exit, {node.ticks} sensor ticks")
            # One write, newline included: a process sharing the output file (the simulator,
            # stopped at the same moment) cannot land inside the table's last line.
            print(format_budget_table(node.timing_rows(), title) + "\n", end="", flush=True)
    return 0
