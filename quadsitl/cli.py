"""``quadsitl``: start simulator + autopilot pairs for ground stations (``quadsitl run``)."""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

from quadsitl.airframe import available_airframes
from quadsitl.cliargs import parse_triple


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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="quadsitl", description="quadsitl: MAVLink SITL quadrotor")
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="start simulator + autopilot and wait for ground stations")
    run.add_argument("--speed", type=_speed, default="1",
                     help="simulated time per wall time, or 'max' (default 1)")
    run.add_argument("--instance", type=int, default=0, help="first vehicle instance (default 0)")
    run.add_argument("--count", type=int, default=1, help="number of vehicles (default 1)")
    run.add_argument("--controller", choices=["pid"], default="pid",
                     help="flight controller (default pid: PX4-structured cascaded PID)")
    run.add_argument("--airframe", default="quad_x_450",
                     help=f"airframe (bundled: {', '.join(available_airframes())})")
    run.add_argument("--home", type=_triple, default=None, metavar="LAT,LON,ALT",
                     help="home position (default PX4's Zurich home)")
    run.add_argument("--wind", type=_triple, default=None, metavar="N,E,D",
                     help="steady wind in m/s towards north, east, down")
    run.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    run.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                     help="autopilot parameter at start (repeatable)")
    run.add_argument("--storage-dir", default=".quadsitl", metavar="DIR",
                     help="parameters and missions persist in DIR/instance-I (default .quadsitl)")
    return p


def vehicle_commands(args, i: int) -> tuple[list[str], list[str]]:
    sim = [sys.executable, "-m", "simulator", "--instance", str(i), "--speed", args.speed,
           "--airframe", args.airframe, "--seed", str(args.seed + i)]
    if args.home:
        sim += ["--home", args.home]
    if args.wind:
        sim += ["--wind", args.wind]
    ap = [sys.executable, "-m", "autopilot", "--instance", str(i), "--airframe", args.airframe,
          "--storage-dir", os.path.join(args.storage_dir, f"instance-{i}")]
    for p in args.param:
        ap += ["--param", p]
    return sim, ap


def run(args) -> int:
    procs: list[subprocess.Popen] = []
    for k in range(args.count):
        i = args.instance + k
        sim_cmd, ap_cmd = vehicle_commands(args, i)
        procs.append(subprocess.Popen(ap_cmd))   # the autopilot binds first, PX4 style
        procs.append(subprocess.Popen(sim_cmd))
        print(f"vehicle {i}: system id {1 + i}\n"
              f"  QGroundControl: UDP 14550 (autoconnects; the vehicle sends from 127.0.0.1:{18570 + i})\n"
              f"  MAVSDK:         udpin://0.0.0.0:{14540 + i}\n"
              f"  MAVProxy:       mavproxy.py --master=udpin:0.0.0.0:14550\n"
              f"  faults/wind:    MAVLink params on the simulator's control link 127.0.0.1:{14600 + i}",
              flush=True)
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
                    print(f"quadsitl: {' '.join(p.args[1:4])} exited with {p.returncode}",
                          file=sys.stderr, flush=True)
                    code = p.returncode or 1
                    stopping = True
            time.sleep(0.1)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    return code


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "run":
        if args.count < 1:
            print("quadsitl: --count must be at least 1", file=sys.stderr)
            return 2
        return run(args)
    return 2
