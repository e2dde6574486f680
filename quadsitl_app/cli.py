"""``quadsitl``: start simulator + autopilot pairs for ground stations (``quadsitl run``) or
fly a mission file headless (``quadsitl fly``, in :mod:`quadsitl_app.fly`)."""
from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import time

from autopilot.control import CONTROLLER_NAMES
from quadsitl.airframe import available_airframes
from quadsitl.cliargs import parse_triple
from quadsitl.cores import fleet_cores
from quadsitl.launcher import python_args, stop_vehicle
from quadsitl.lifetime import exit_with_launcher
from quadsitl.ports import api_peer_port, instance_ports
from quadsitl_app.launch import foxglove_port, start_vehicle


def _triple(text: str) -> str:
    parse_triple(text)  # validate here; the child processes parse it again
    return text


def _speed(text: str) -> str:
    if text != "max":
        try:
            if not float(text) > 0:
                raise ValueError
        except ValueError as exc:
            raise argparse.ArgumentTypeError("speed must be a positive number or 'max'") from exc
    return text


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        port = 0
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"expected a TCP port 1..65535, got {text!r}")
    return port


FOXGLOVE_PORT = 8765   # Foxglove's default WebSocket port


def _add_vehicle_options(p: argparse.ArgumentParser, speed_default: str) -> None:
    """The options ``run`` and ``fly`` share: how each vehicle is started."""
    p.add_argument("--speed", type=_speed, default=speed_default,
                   help=f"simulated time per wall time, or 'max' (default {speed_default})")
    p.add_argument("--instance", type=int, default=0, help="first vehicle instance (default 0)")
    p.add_argument("--controller", choices=list(CONTROLLER_NAMES), default="pid",
                   help="flight controller, the parameter QS_CTRL (default pid: PX4-structured "
                        "cascaded PID; composite: predictive-PID composite; nmpc: nonlinear MPC)")
    p.add_argument("--airframe", default="quad_x_450",
                   help=f"airframe (bundled: {', '.join(available_airframes())})")
    p.add_argument("--home", type=_triple, default=None, metavar="LAT,LON,ALT",
                   help="home position (default PX4's Zurich home)")
    p.add_argument("--wind", type=_triple, default=None, metavar="N,E,D",
                   help="steady wind in m/s towards north, east, down")
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="autopilot parameter at start (repeatable)")
    p.add_argument("--log-dir", default=None, metavar="DIR",
                   help="record a flight log (MCAP, one per flight) in DIR (DIR/instance-I "
                        "with several vehicles); downloadable over MAVLink (default: none)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="quadsitl", description="quadsitl: MAVLink SITL quadrotor")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="start simulator + autopilot and wait for ground stations")
    _add_vehicle_options(run, "1")
    run.add_argument("--count", type=int, default=1,
                     help="number of vehicles (default 1); with more processes than cores, "
                          "each vehicle's two processes share one core")
    run.add_argument("--storage-dir", default=".quadsitl", metavar="DIR",
                     help="parameters and missions persist in DIR/instance-I (default .quadsitl)")
    run.add_argument("--foxglove", type=_port, nargs="?", const=FOXGLOVE_PORT, default=None,
                     metavar="PORT",
                     help=f"live view in Foxglove: each autopilot serves its flight-log topics "
                          f"and a 3D scene on ws://127.0.0.1:PORT+K for the K-th vehicle "
                          f"(PORT default {FOXGLOVE_PORT}); with or without --log-dir")
    fly = sub.add_parser(
        "fly", help="headless scripted mission: start the stack, fly a mission file, stop",
        description="Check MISSION_FILE, start simulator + autopilot, upload the mission, arm, "
                    "fly it to completion and landing, stop both. Exit status: 0 the mission "
                    "completed; 1 it did not (reason printed); 2 bad command line or mission "
                    "file (nothing started); 3 timeout; 130 interrupted.")
    fly.add_argument("mission_file", metavar="MISSION_FILE",
                     help="QGroundControl .plan or QGC WPL 110 .waypoints file")
    _add_vehicle_options(fly, "max")
    fly.add_argument("--report", metavar="DIR", default=None,
                     help="write DIR/summary.json, the flight log's analysis (DIR/analysis.json "
                          "and PNG plots) and the two processes' logs to DIR")
    fly.add_argument("--timeout", type=float, default=600.0, metavar="S",
                     help="give up after S wall seconds in all (default 600)")
    fly.add_argument("--rtl-at-end", action="store_true",
                     help="if the vehicle is still in the air when the mission ends, send it "
                          "home (RTL) and wait for it to land and disarm")
    fly.add_argument("--storage-dir", default=None, metavar="DIR",
                     help="parameters and missions persist in DIR/instance-I (default: a fresh "
                          "temporary directory, so earlier sessions cannot change the flight)")
    return p


def run(args) -> int:
    exit_with_launcher()
    procs: list[subprocess.Popen] = []
    cores = fleet_cores(args.count)
    for k in range(args.count):
        i = args.instance + k
        procs += start_vehicle(args, i, core=cores[k])
        ports = instance_ports(i)
        print(f"vehicle {i}: system id {1 + i}\n"
              f"  QGroundControl: UDP 14550 (autoconnects; the vehicle sends from "
              f"127.0.0.1:{ports.gcs})\n"
              f"  MAVSDK:         udpin://0.0.0.0:{api_peer_port(i)}\n"
              f"  MAVProxy:       mavproxy.py --master=udpin:0.0.0.0:14550\n"
              f"  faults/wind:    MAVLink params on the simulator's control link "
              f"127.0.0.1:{ports.control}",
              flush=True)
        port = foxglove_port(args, i)
        if port:
            print(f"  Foxglove:       ws://127.0.0.1:{port} (live view: Open connection → "
                  f"Foxglove WebSocket)", flush=True)
    print("Ctrl-C stops everything.", flush=True)
    stopping = False

    def stop(signum, frame):
        nonlocal stopping
        stopping = True

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    code = 0
    try:
        while not stopping:
            for p in procs:
                if p.poll() is not None:
                    what = " ".join(python_args(p.args)[:3])
                    print(f"quadsitl: {what} exited with {p.returncode}",
                          file=sys.stderr, flush=True)
                    code = p.returncode or 1
                    stopping = True
            time.sleep(0.1)
    finally:
        stop_vehicle(procs)
    return code


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "run":
        if args.count < 1:
            print("quadsitl: --count must be at least 1", file=sys.stderr)
            return 2
        if args.foxglove and args.foxglove + args.count - 1 > 65535:
            print("quadsitl: --foxglove PORT + --count runs past port 65535", file=sys.stderr)
            return 2
        return run(args)
    if args.command == "fly":
        from quadsitl_app.fly import fly   # here: it pulls in the ground-station side
        return fly(args)
    return 2


if __name__ == "__main__":
    sys.exit(main())
