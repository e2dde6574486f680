"""Command line of ``python -m simulator``."""
from __future__ import annotations

import argparse
import sys

from quadsitl.airframe import AirframeError, available_airframes
from quadsitl.cliargs import parse_param, parse_triple, stop_on_signals
from quadsitl.lifetime import exit_with_launcher
from quadsitl.paramspec import ParamError
from simulator.node import DEFAULT_HOME, SimConfig, SimulatorNode
from simulator.params import SimParamStore


def parse_speed(text: str) -> float | None:
    if text == "max":
        return None
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(
            f"speed must be a positive number or 'max', not {text!r}") from exc
    if not v > 0:
        raise argparse.ArgumentTypeError("speed must be positive")
    return v


def build_parser() -> argparse.ArgumentParser:
    store = SimParamStore()
    plist = "\n".join(f"  {n:<16} {store.spec(n).meaning} [{store.spec(n).unit or '-'}], "
                      f"default {store.spec(n).default}" for n in store.names)
    p = argparse.ArgumentParser(
        prog="python -m simulator",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="quadsitl simulator: 6-DOF quad-X airframe, sensors and PX4's HIL MAVLink "
                    "interface (HIL_SENSOR/HIL_GPS/HIL_STATE_QUATERNION/BATTERY_STATUS out, "
                    "HIL_ACTUATOR_CONTROLS in), lockstep with the autopilot.",
        epilog="Control link: UDP 127.0.0.1:14600+I (or --control-port) speaks the MAVLink "
               "parameter protocol for the SIM_* parameters below (faults, wind, disturbances) "
               "and sends NAMED_VALUE_FLOAT status once per simulated second to its last "
               "sender: TIME_S, GND (1 on the ground), TD_CNT, TD_SPD, TD_VZ, TD_MAX (touchdown "
               "count and speeds, m/s), ALT_M, BAT_PCT, BAD_DGRAM, PAUSED (1 while "
               "SIM_PAUSE_T holds it, also sent on pausing); and ground truth as "
               "LOCAL_POSITION_NED "
               "(centre of mass relative to its resting start position) at SIM_TRUTH_RATE."
               "\n\nParameters:\n" + plist)
    p.add_argument("--instance", type=int, default=0,
                   help="vehicle instance I: system id 1+I, autopilot port 4560+I (default 0)")
    p.add_argument("--speed", type=parse_speed, default=1.0,
                   help="simulated time per wall time, or 'max' for unpaced (default 1)")
    p.add_argument("--airframe", default="quad_x_450",
                   help=f"bundled airframe name or path to a TOML file "
                        f"(bundled: {', '.join(available_airframes())})")
    p.add_argument("--home", type=parse_triple, default=DEFAULT_HOME, metavar="LAT,LON,ALT",
                   help="home position, degrees and metres AMSL (default PX4's Zurich home)")
    p.add_argument("--wind", type=parse_triple, default=None, metavar="N,E,D",
                   help="steady wind towards N, E, D in m/s (sets SIM_WIND_N/E/D)")
    p.add_argument("--seed", type=int, default=0,
                   help="random seed of all sensor noise (default 0)")
    p.add_argument("--link", default=None, metavar="udpout:HOST:PORT|udpin:HOST:PORT",
                   help="HIL link: udpout sends first to an autopilot that binds (PX4 style, "
                        "default udpout:127.0.0.1:4560+I); udpin binds and waits")
    p.add_argument("--control-port", type=int, default=None,
                   help="UDP port of the control link on 127.0.0.1 (default 14600+I)")
    p.add_argument("--param", type=parse_param, action="append", default=[], metavar="NAME=VALUE",
                   help="set a SIM_* parameter at start (repeatable)")
    p.add_argument("--duration", type=float, default=None,
                   help="stop after this many simulated seconds (default: run until stopped)")
    p.add_argument("--hil-state-rate", type=float, default=50.0,
                   help="HIL_STATE_QUATERNION rate in Hz of simulated time, 0 = off "
                        "(default 50; SET_MESSAGE_INTERVAL changes it)")
    p.add_argument("--interpreted-physics", action="store_true",
                   help="evaluate the dynamics in casadi's SX interpreter instead of compiled C "
                        "(slower; for comparison, or where no C compiler exists: automatic)")
    p.add_argument("--physics-rate", type=float, default=1000.0,
                   help="internal RK4 integration rate in Hz (default 1000)")
    p.add_argument("--truth-log", default=None, metavar="FILE",
                   help="write every tick's full state and motor commands here, bit-exact "
                        "(simulator/truth_record.py): same seed, same bytes at any --speed")
    p.add_argument("--autopilot-timeout", type=float, default=5.0, metavar="S",
                   help="wall seconds without HIL_ACTUATOR_CONTROLS before the simulator says "
                        "the autopilot is silent on stderr, and every 30 s after (default 5)")
    p.add_argument("--on-autopilot-loss", choices=("wait", "exit"), default="wait",
                   help="an autopilot that answered and then fell silent: keep waiting for it "
                        "or a new one, physics frozen as in Gazebo's lockstep (default), or "
                        "exit with status 3 (one that never answered is always waited for)")
    p.add_argument("--time-origin-us", type=int, default=0, metavar="N",
                   help="add N µs to every HIL time_usec sent (HIL_SENSOR, HIL_GPS, "
                        "HIL_STATE_QUATERNION): a source stamping from the Unix epoch, say "
                        "1798000000000000; the control link keeps simulated time (default 0)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def config_from_args(args: argparse.Namespace) -> SimConfig:
    params = dict(args.param)
    if args.wind is not None:
        params.update(SIM_WIND_N=args.wind[0], SIM_WIND_E=args.wind[1], SIM_WIND_D=args.wind[2])
    return SimConfig(instance=args.instance, airframe=args.airframe, home=args.home,
                     seed=args.seed, speed=args.speed, link=args.link,
                     control_port=args.control_port, duration_s=args.duration,
                     hil_state_rate_hz=args.hil_state_rate, physics_rate_hz=args.physics_rate,
                     compiled_physics=not args.interpreted_physics,
                     params=params, truth_log=args.truth_log,
                     autopilot_timeout_s=args.autopilot_timeout,
                     exit_on_autopilot_loss=args.on_autopilot_loss == "exit",
                     quiet=args.quiet, time_origin_us=args.time_origin_us)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    exit_with_launcher()
    try:
        node = SimulatorNode(config_from_args(args))
    except (AirframeError, ParamError, ValueError, OSError) as exc:
        print(f"simulator: {exc}", file=sys.stderr)
        return 2

    stop_on_signals(node)
    if not args.quiet:
        peer = node.hil.peer or "(waiting for the autopilot to send first)"
        print(f"simulator: airframe {node.af.name}, HIL link {args.link or 'udpout'} -> {peer}, "
              f"control link 127.0.0.1:{node.control.link.sock.getsockname()[1]}", flush=True)
    stats = node.run()
    if not args.quiet:
        c, p = node.hil.counters, node.step_perf.stats_us()
        print(f"simulator: stopped at t={node.t_us * 1e-6:.3f} s after {stats.ticks} ticks; "
              f"bad datagrams {c.bad_datagrams}, ignored messages {c.ignored_messages}, "
              f"touchdowns {stats.touchdowns} (last {stats.last_touchdown_speed_mps:.2f} m/s); "
              f"step compute p50 {p['p50']:.0f} us, p99 {p['p99']:.0f} us", flush=True)
    return node.exit_status
