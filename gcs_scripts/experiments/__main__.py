"""python -m gcs_scripts.experiments [--only NAME ...] [--out DIR] [--quick] [--jobs N]"""
from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import platform
import sys
import time

from . import composite_pid, nmpc_vs_pid, quadrotor_model
from .report import Section, write_report
from .runner import fly_all

EXPERIMENTS = {m.NAME: m for m in (composite_pid, quadrotor_model, nmpc_vs_pid)}
# The experiments' old names (the papers' numbers), still accepted by --only.
ALIASES = {m.ALIAS: m.NAME for m in EXPERIMENTS.values()}
QUICK_NOTE = "**Quick run**: fewer and shorter flights; numbers are less settled than a full run."


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m gcs_scripts.experiments",
        description="Reproduce the source papers' experiments as SITL flights (lockstep, "
                    "--speed max) and write a Markdown report with PNG figures and tables.")
    p.add_argument("--only", action="append", default=[], metavar="NAME",
                   help=f"run only this experiment (repeatable): {', '.join(EXPERIMENTS)}; "
                        "the old names " + ", ".join(f"{a} ({n})" for a, n in ALIASES.items())
                        + " are accepted too")
    p.add_argument("--out", default="experiments_out", help="output directory "
                   "(report.md, the PNGs, metrics.json; default experiments_out)")
    p.add_argument("--quick", action="store_true",
                   help="fewer and shorter flights (for the test; numbers less settled)")
    p.add_argument("--reanalyse", action="store_true",
                   help="do not fly: redo the tables and figures from the flights recorded by "
                        "the last run into --out (records.pickle)")
    p.add_argument("--jobs", type=int, default=2,
                   help="vehicles flying at once (default 2: a lockstep pair keeps about one "
                        "core busy; the logs are read after the last flight)")
    return p


def _json_safe(v):
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    return v


def _sender_priority() -> None:
    """Run this (light) setpoint sender ahead of the busy simulation processes where allowed.

    At --speed max the simulation does not wait for the script; when a loaded host takes the
    CPU from it, the vehicle flies a stale point of a moving reference (the reports' "max
    setpoint gap"). A raised priority makes that rarer; without the right it is skipped."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, -5)
    except (OSError, AttributeError):
        pass


def _flights_section(records: dict, failed: dict) -> Section:
    """Which flights ran, how long, who flew them, and what the vehicle said about it."""
    sec = Section("flights", "The flights")
    rows = []
    for name, r in records.items():
        ctl = sorted({c for _, c in r.fd.controllers})
        rows.append([f"`{name}`", {0: "PID", 1: "composite", 2: "NMPC"}.get(r.controller, "?"),
                     ", ".join(ctl) or "n/a", f"{r.fd.duration_s:.0f}", f"{r.wall_s:.0f}",
                     f"{1e3 * log_gap_s(r):.0f}", "; ".join(dict.fromkeys(r.notes)) or "—"])
    for name, why in failed.items():
        rows.append([f"`{name}`", "?", "—", "—", "—", "—", "FAILED: " + why.splitlines()[0]])
    sec.table("Every SITL flight of this report",
              ["flight", "QS_CTRL", "controllers that flew (log)", "simulated s", "wall s",
               "largest log gap ms", "vehicle messages about the controller"], rows,
              note="Largest log gap: the longest simulated time between two estimator samples "
                   "in the flight log (one tick, 4 ms, when nothing was lost).")
    return sec


def log_gap_s(record) -> float:
    """The longest simulated time between consecutive estimator samples of a flight's log."""
    t = record.fd.pos_ned_m.t_s
    return float(max(t[1:] - t[:-1])) if len(t) > 1 else math.nan


def _limitations_section() -> Section:
    sec = Section("limitations", "Limitations and how we differ from the papers")
    sec.text("""
- **The papers simulate ideal models with perfect state feedback**; our vehicle flies on an EKF
  fed by noisy, biased sensors and a GPS with a correlated error (0.4 m, 300 s) and 110 ms
  latency. Position tables therefore give the EKF's position (what the controller flies on)
  against the reference, and the ground truth's, which adds the EKF's own error (≈ 0.5–1 m
  horizontally with the default noise; ≈ 0 with noise off).
- **Attitude targets** (OFFBOARD SET_ATTITUDE_TARGET) are flown by the selected controller's
  own attitude stage: the cascade's, or the composite's channels. The NMPC does not fly them
  (its model tracks states; a target with a fixed thrust is not one): under QS_CTRL = 2 the
  cascade's attitude stage flies an attitude target and the NMPC takes over when it ends.
- **The quadrotor modelling paper's initial attitude** is a holding stand in the simulator
  (simulator/rig.py): the vehicle is held still at (0.2, 0.2, 0.2) rad, 1 m above the ground,
  arms there and is let go. The NMPC chapter's 10° disturbances are flown as an attitude
  target followed by a release, so the vehicle also carries the lateral speed the tilt built
  up.
- **The NMPC's reference over its horizon is extrapolated** from the setpoint's position,
  velocity and acceleration (autopilot/control/nmpc.py `_reference`); the chapter's NMPC is
  given the reference trajectory itself. On the circle and figure-eight the extrapolation
  is within centimetres of the path over the 0.72 s horizon.
- **Scale and units**: the NMPC chapter's vehicle is a 24 kg VTOL hovering at 100 m; ours is
  a 1.5 kg quad at 5 m. The predictive-PID paper's disturbance "of magnitude 1" has no unit
  (we use 1° on the measured angle in process and 0.05 N·m of pitch torque everywhere). The
  quadrotor modelling paper gives no path sizes or speeds and no numbers for the paths.
- **Timeouts raised for a loaded host**: `COM_OF_LOSS_T` = 5 s (offboard stream loss; default
  1 s) and `QS_NMPC_BUDGET` = 1000 ms (default 10 ms; in lockstep a slow solve costs wall time
  only), `QS_NMPC_RETRY` = 0.5 s (back to the NMPC after a fallback). A flight that leaves
  OFFBOARD anyway is failed and flown again, never analysed.
- **Wall time** depends on the host: lockstep at `--speed max` runs as fast as the two
  processes can exchange samples, and other programs on a 2-core host slow it several-fold.
""")
    return sec


def _renamed_flights(results: dict) -> dict:
    """Flights recorded under an experiment's old name (``seed000_pitch_pid``, ``seed001``) by
    an earlier run, keyed by the new name, so that --reanalyse reads an old records.pickle."""
    out = {}
    for name, r in results.items():
        for old, new in ALIASES.items():
            if name == old or name.startswith(old + "_"):
                name = new + name[len(old):]
                break
        out[name] = r
    return out


def _failed_text(failed: dict) -> str:
    if not failed:
        return ""
    lines = "\n".join(f"- `{n}`: {why.splitlines()[0] if why else '?'}"
                      for n, why in failed.items())
    return f"**Flights that failed** (their rows are missing below):\n\n{lines}\n"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    only = [ALIASES.get(n, n) for n in args.only]
    unknown = [n for n in only if n not in EXPERIMENTS]
    if unknown:
        print(f"experiments: unknown experiment {', '.join(map(repr, unknown))}; "
              f"known: {', '.join(EXPERIMENTS)} (old names: {', '.join(ALIASES)})",
              file=sys.stderr)
        return 2
    if args.jobs < 1:
        print("experiments: --jobs must be at least 1", file=sys.stderr)
        return 2
    names = list(dict.fromkeys(only)) or list(EXPERIMENTS)
    os.makedirs(args.out, exist_ok=True)
    if not args.reanalyse:
        _sender_priority()
    t0 = time.monotonic()
    specs = [s for n in names for s in EXPERIMENTS[n].flight_specs(args.quick)]
    print(f"experiments: {', '.join(names)}: {len(specs)} SITL flights"
          f"{' (quick)' if args.quick else ''}", file=sys.stderr, flush=True)
    store = os.path.join(args.out, "records.pickle")
    if args.reanalyse:
        with open(store, "rb") as f:
            results = _renamed_flights(pickle.load(f))
    else:
        results = fly_all(specs, args.jobs)
        with open(store, "wb") as f:     # the flights' data, for --reanalyse
            pickle.dump(results, f)
    records = {n: r for n, r in results.items() if not isinstance(r, str)}
    failed = {n: r for n, r in results.items() if isinstance(r, str)}
    t_fly = time.monotonic() - t0
    sections = [EXPERIMENTS[n].analyse(records, args.out, args.quick) for n in names]
    wall = time.monotonic() - t0
    sim_s = sum(r.fd.duration_s for r in records.values())
    preamble = f"""
# quadsitl: the source papers' experiments

Regenerated by `python -m gcs_scripts.experiments{' --quick' if args.quick else ''}`
(`make experiments`). Every flight is a real SITL vehicle — `python -m simulator` and
`python -m autopilot` over loopback UDP, lockstep, `--speed max`, the EKF on the simulator's
noisy sensors (seed 1) — flown from a ground-station script in OFFBOARD
(`gcs_scripts/flights.py`); numbers are from the vehicle's flight log (ground truth where
it says so). {len(records)} flights, {sim_s:.0f} s simulated, {t_fly:.0f} s wall flying,
{wall:.0f} s in all, on {platform.node()} ({os.cpu_count()} CPUs).
{QUICK_NOTE if args.quick else ''}
{_failed_text(failed)}

Each table puts the paper's number next to ours. The papers simulate ideal models in
MATLAB/Simulink; differences are explained where we know why.
"""
    sections.append(_flights_section(records, failed))
    sections.append(_limitations_section())
    path = write_report(args.out, sections, preamble)
    metrics = {s.name: {k: _json_safe(v) for k, v in s.metrics.items()} for s in sections}
    metrics["_run"] = {"flights": len(records), "failed": failed, "sim_s": sim_s, "wall_s": wall,
                       "flight_wall_s": {n: r.wall_s for n, r in records.items()},
                       "log_gap_s": {n: _json_safe(log_gap_s(r)) for n, r in records.items()}}
    with open(os.path.join(args.out, "metrics.json"), "w") as f:
        json.dump(metrics, f, indent=1)
    print(f"experiments: wrote {path} ({sum(len(s.figures) for s in sections)} figures) "
          f"in {wall:.0f} s", file=sys.stderr)
    if failed:
        print(f"experiments: {len(failed)} flight(s) failed: {', '.join(failed)}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
