"""``python -m gcs_scripts.analyze LOG.mcap [--out DIR]``: what a flight did, in numbers and plots.

From a flight log (the autopilot's MCAP, a truncated one too) or, with ``--connect URL
--duration S``, from live telemetry: step-response metrics (the NMPC chapter's rise time, overshoot,
settling time, steady-state error, ITAE — quadsitl.step_metrics), cross-track error against
the planned path, the mission timeline, and PNG plots (flight_plots.py). ``--out DIR`` gets
the plots and ``analysis.json``; the summary is printed either way.

``write_report(log_path, out_dir)`` is the same for ``quadsitl fly --report DIR``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys

from quadsitl.flightlog.reader import LogReadError

from . import tool
from .flight_data import FlightData, from_log
from .flight_metrics import find_steps, json_safe, summary
from .flight_plots import write_plots

PROG = "python -m gcs_scripts.analyze"
REPORT_NAME = "analysis.json"


def analyze(fd: FlightData, out_dir: str | None) -> dict:
    s = summary(fd)
    if out_dir is not None:
        plots = write_plots(fd, find_steps(fd), out_dir)
        s["plots"] = [os.path.basename(p) for p in plots]
        with open(os.path.join(out_dir, REPORT_NAME), "w") as f:
            json.dump(json_safe(s), f, indent=2)
    return json_safe(s)


def write_report(log_path: str, out_dir: str) -> dict:
    """Plots and analysis.json of ``log_path`` into ``out_dir``; the summary (JSON-safe).
    Raises reader.LogReadError for a file that is not a readable MCAP log."""
    return analyze(from_log(log_path), out_dir)


def _fmt(v, unit: str = "", digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{v:.{digits}f}{unit}"


def format_summary(s: dict) -> str:
    lines = [f"{s['name']}: {s['source']}, {_fmt(s['duration_s'], ' s', 1)}"
             + (" (truncated: read up to the last complete chunk)" if s["truncated"] else "")]
    if s["steps"]:
        lines.append(f"steps ({s['response_source']}):")
        for st in s["steps"]:
            lines.append(
                f"  t={st['t0_s']:.2f} s {st['axis']:5s} {st['from_m']:+.2f}→{st['to_m']:+.2f} m:"
                f" rise {_fmt(st['rise_time_s'], ' s')}, overshoot "
                f"{_fmt(st['overshoot_pct'], ' %', 1)}, settling "
                f"{_fmt(st['settling_time_s'], ' s')}, sse "
                f"{_fmt(st['steady_state_error_m'], ' m', 3)}, ITAE {_fmt(st['itae'])}")
    else:
        lines.append("steps: none found (no setpoint change of ≥ 0.5 m between holds of ≥ 0.5 s)")
    tr = s["tracking"]
    if tr:
        lines.append(f"tracking ({tr['source']}, {tr['samples']} samples in MISSION): "
                     f"cross-track RMS {_fmt(tr['rms_cross_track_m'], ' m')}, max "
                     f"{_fmt(tr['max_cross_track_m'], ' m')}; horizontal RMS "
                     f"{_fmt(tr['rms_horizontal_m'], ' m')}, max "
                     f"{_fmt(tr['max_horizontal_m'], ' m')}")
    else:
        lines.append("tracking: no planned path, or not flown in MISSION mode")
    ee = s["estimator_error"]
    if ee:
        lines.append("estimator − truth: position RMS N/E/D "
                     + "/".join(_fmt(v, "", 3) for v in ee["pos_rms_ned_m"]) + " m, attitude "
                     "RMS r/p/y " + "/".join(_fmt(v, "", 2) for v in ee["att_rms_rpy_deg"])
                     + " deg")
    lines.append("timeline:")
    for e in s["timeline"]:
        lines.append(f"  {e['t_s']:9.3f} s  {e['kind']:20s} {e['text']}")
    if s.get("plots"):
        lines.append("plots: " + ", ".join(s["plots"]))
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("log", nargs="?", metavar="LOG.mcap", help="a flight log from --log-dir")
    p.add_argument("--out", metavar="DIR", help="write the PNG plots and analysis.json here")
    p.add_argument("--connect", metavar="URL",
                   help="analyse live telemetry instead of a log, e.g. udpout:127.0.0.1:18570")
    tool.add_signing_argument(p)
    p.add_argument("--duration", type=float, default=30.0, metavar="S",
                   help="with --connect: how long to listen (wall seconds, default 30)")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ",
                   help="with --connect: the telemetry rate asked for (default 50 Hz)")
    p.add_argument("--heartbeat-timeout", type=float, default=10.0, metavar="S",
                   help="with --connect: how long to wait for the vehicle (default 10 s)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if (args.log is None) == (args.connect is None):
        parser.error("give a LOG.mcap or --connect URL (one of them)")
    if args.duration <= 0 or args.rate <= 0:
        parser.error("--duration and --rate must be > 0")

    def body() -> int:
        if args.connect is not None:
            from .flight_telemetry import capture
            from .link import connect
            with connect(args.connect, timeout_s=args.heartbeat_timeout) as link:
                fd = capture(link, args.duration, args.rate)
        else:
            fd = from_log(args.log)
        s = analyze(fd, args.out)
        print(json.dumps(s, indent=2) if args.json else format_summary(s))
        return 0

    return tool.run(PROG, body, input_errors=(LogReadError, OSError))


if __name__ == "__main__":
    sys.exit(main())
