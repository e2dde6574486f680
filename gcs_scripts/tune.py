"""Automatic gain tuning over real SITL flights (issue #8, the NMPC chapter's procedure):

    python -m gcs_scripts.tune --method zn|ga|de --loops rollrate,pitchrate,z,roll \\
        [--out FILE.params] [--state STATE.json] [--report FILE.md] [--budget N] [--seed S]
        [--quick] [--cost itae|lsq] [--zn-rule pid|pi|pd|p] [--popsize M] [--workers W]

For each loop:

1. **Ziegler–Nichols**: I = D = 0 on the loop, P raised flight by flight (bracketing ×2, then
   geometric bisection; ``tuning.zn.UltimateGainSearch``) until a kick from the simulator
   (SIM_DIST_* for a few tens of ms) leaves a sustained oscillation (``tuning.oscillation``):
   the ultimate gain Ku and period Tu, then the NMPC chapter's table for the ZN gains. The outer
   loops (z, roll) are stable up to their parameters' maximum, so their Ku and Tu come from
   one relay-feedback flight instead (the vehicle's QS_RLY_* relay in place of P; Åström and
   Hägglund's method, autopilot/control/relay.py), and ZN gains beyond the bounds are clamped
   and say so. A loop without Ku says so; the search box is then built around the vehicle's
   default gains instead.
2. ``--method de`` / ``ga``: scipy's differential evolution (``ga``: its rand1bin strategy with
   a larger population, the closest maintained GA-like setting; no hand-written GA) minimises
   the ITAE (or least squares) of the response to a step disturbance over the box ZN × [0.3, 2]
   (``--box``), each evaluation one SITL flight; the ZN gains are a member of the first
   population, so the tuned gains are never worse than ZN's on the tuning flight.
3. ZN and tuned gains (and the vehicle's defaults, except with --quick) are flown again on a
   held-out flight — another simulator seed (noise, turbulence) and another wind — and the
   report says by how much the tuned gains beat ZN there.

Every flight is recorded in the state file (default ``tune_state.json``) as soon as it ends; a
rerun with the same state file and options flies only what is missing. ``--out`` is a
QGroundControl .params file of the tuned (or, with zn, the ZN) gains that
``python -m gcs_scripts.params --connect URL load FILE`` applies; the report (Markdown, plus a
JSON summary next to it) is printed and written to ``--report`` (default: ``--out`` with .md).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from concurrent.futures import ThreadPoolExecutor

from scipy.optimize import differential_evolution
from tqdm import tqdm

from gcs_scripts.campaign_run import CpuPin
from gcs_scripts.param_client import REAL32, ParamValue
from gcs_scripts.param_file import ParamFileError, write_params_file
from gcs_scripts.tool import EXIT_BAD_INPUT, EXIT_FAILED
from gcs_scripts.tuning import report as report_mod
from gcs_scripts.tuning.cost import COSTS, improvement_pct
from gcs_scripts.tuning.loops import Loop, parse_loops, search_box
from gcs_scripts.tuning.oscillation import Oscillation
from gcs_scripts.tuning.sitl_flights import (FlightError, probe_flight, rate_step_flight,
                                             relay_flight,
                                             step_flight)
from gcs_scripts.tuning.state import StateError, TuneState, evaluation_key
from gcs_scripts.tuning.zn import RULES, PidGains, UltimateGainSearch, zn_gains
from quadsitl.cores import pin_pairs

PROG = "python -m gcs_scripts.tune"
PENALTY = 1e3            # cost of a flight that did not complete (ITAE of a good one: ~0.1)
HELDOUT_SEED_OFFSET = 1000
SETUP_ATTEMPTS = 3       # a vehicle that does not start is retried on a fresh one


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Tune PID gains on SITL flights: "
                                "Ziegler–Nichols, then differential evolution on ITAE.")
    p.add_argument("--method", required=True, choices=("zn", "ga", "de"))
    p.add_argument("--loops", required=True, metavar="LOOPS",
                   help="comma-separated: rollrate, pitchrate, z (vertical velocity), "
                        "roll (attitude)")
    p.add_argument("--out", default="tuned.params", metavar="FILE.params")
    p.add_argument("--state", default="tune_state.json", metavar="STATE.json")
    p.add_argument("--report", default=None, metavar="FILE.md",
                   help="default: --out with .md (a .json summary is written next to it)")
    p.add_argument("--budget", type=int, default=None, metavar="N",
                   help="search flights per loop (default 40, --quick 5)")
    p.add_argument("--seed", type=int, default=1, metavar="S",
                   help="simulator seed of the tuning flights and optimiser seed (default 1); "
                        f"the held-out flight uses S+{HELDOUT_SEED_OFFSET}")
    p.add_argument("--quick", action="store_true",
                   help="a reduced run: coarse Ku search (from 10× the usual start, ≤ 3 "
                        "probes), 5 search flights, no default-gain flights")
    p.add_argument("--cost", choices=COSTS, default="itae")
    p.add_argument("--zn-rule", choices=RULES, default=None,
                   help="Ziegler–Nichols rule (default: pid; a P-only loop uses p)")
    p.add_argument("--popsize", type=int, default=None, metavar="M",
                   help="population = M × number of gains (default: de 3, ga 5, capped by the "
                        "budget)")
    p.add_argument("--box", default="0.3,2", metavar="LO,HI",
                   help="search box: ZN gains × [LO, HI] (default 0.3,2)")
    p.add_argument("--workers", type=int, default=1, metavar="W",
                   help="flights in parallel during the search (default 1; this is a 2-core "
                        "machine and each flight is two busy processes)")
    return p


def conditions(seed: int) -> tuple[dict, dict]:
    tune = {"seed": seed, "wind_n": 1.0, "wind_e": 0.0, "turb": 0.2}
    held = {"seed": seed + HELDOUT_SEED_OFFSET, "wind_n": -0.5, "wind_e": 1.2, "turb": 0.3}
    return tune, held


class TuneAbort(Exception):
    pass


class Runner:
    """Flights through the state file: each is flown at most once."""

    def __init__(self, state: TuneState, cost: str):
        self.state, self.cost = state, cost
        self.reused = 0

    def probe(self, loop: Loop, gain: float, cond: dict) -> dict:
        key = evaluation_key("probe", loop.name, loop.probe_params(gain), cond)
        return self._cached(key, lambda: probe_flight(loop, gain, cond),
                            {"kind_of": "probe", "loop": loop.name, "gain": gain})

    def relay(self, loop: Loop, cond: dict) -> dict:
        r = loop.relay
        key = evaluation_key("relay", loop.name, {r.amp_param: r.amplitude,
                                                  r.hyst_param: r.hysteresis}, cond)
        return self._cached(key, lambda: relay_flight(loop, cond),
                            {"kind_of": "relay", "loop": loop.name, "gain": math.nan})

    def step(self, loop: Loop, params: dict, cond: dict, label: str = "") -> dict:
        key = evaluation_key("step", loop.name, params, cond)
        fly = rate_step_flight if loop.excitation.kind == "rate_doublet" else step_flight
        return self._cached(key, lambda: fly(loop, params, cond, "itae"),
                            {"kind_of": "step", "loop": loop.name, "params": params,
                             "conditions": cond, "label": label})

    def _cached(self, key: str, fly, meta: dict) -> dict:
        rec = self.state.get(key)
        if rec is not None:
            self.reused += 1
            return rec

        for attempt in range(SETUP_ATTEMPTS):
            try:
                rec = {**meta, **fly()}
                break
            except FlightError as exc:
                if not exc.setup:
                    rec = {**meta, "failed": str(exc)[-800:]}
                    break
                # the vehicle never flew the gains (it did not start — e.g. another program
                # took the free instance's ports first — or did not take off): nothing to
                # keep; try again on a fresh vehicle, then give up
                if attempt == SETUP_ATTEMPTS - 1:
                    raise TuneAbort(f"a vehicle did not start or take off "
                                    f"{SETUP_ATTEMPTS} times: {exc}") from None
        try:
            return self.state.add(key, rec)
        except StateError:       # the same point flown by a parallel worker meanwhile
            return self.state.get(key)

    def step_cost(self, rec: dict) -> float:
        v = rec.get(self.cost)
        return float(v) if v is not None and math.isfinite(v) else PENALTY


def _osc(rec: dict) -> Oscillation:
    if "failed" in rec:     # a probe that did not complete: treat as unstable (it ran away)
        return Oscillation("growing", math.nan, math.nan, math.nan, math.inf, 0)
    return Oscillation(rec["kind"], rec["period_s"], rec["growth_rate_per_s"],
                       rec["ratio_per_period"], rec["amplitude"], rec["half_cycles"])


def _relay_ultimate(run: Runner, loop: Loop, cond: dict, rule: str) -> dict:
    """Ku and Tu from one relay flight (loops whose parameters cannot reach Ku)."""
    with tqdm(total=1, desc=f"{loop.name} relay", unit="flight", leave=True,
              file=sys.stderr) as bar:
        rec = run.relay(loop, cond)
        bar.update(1)
    ku, tu = rec.get("ku", math.nan), rec.get("period_s", math.nan)
    found = "failed" not in rec and rec.get("kind") in ("sustained", "growing", "decaying") \
        and math.isfinite(ku) and math.isfinite(tu) and ku > 0 and tu > 0
    reason = "" if found else rec.get("failed", f"no limit cycle ({rec.get('kind')})")
    top = loop.max_effective().kp
    notes = [f"Ku by relay feedback (QS_RLY_*: ±{loop.relay.amplitude:g} in place of the P "
             f"term): limit cycle of amplitude {rec.get('amplitude', math.nan):.4g}, "
             f"Ku = 4d/(πa); the parameters reach at most P = {top:g}"]
    return {"found": found, "ku": ku, "tu": tu, "bracket": [math.nan, math.nan],
            "reason": reason, "rule": rule, "probes": [rec], "notes": notes,
            "method": "relay"}


def ziegler_nichols(run: Runner, loop: Loop, cond: dict, rule: str, quick: bool) -> dict:
    if loop.relay is not None:
        out = _relay_ultimate(run, loop, cond, rule)
        return _zn_finish(loop, out, rule)
    top = loop.max_effective().kp
    if quick:
        search = UltimateGainSearch(min(loop.probe_start * 10, top), top, factor=2.0,
                                    rel_tol=0.5, max_probes=3)
    else:
        search = UltimateGainSearch(min(loop.probe_start, top), top, factor=2.0,
                                    rel_tol=0.1, max_probes=10)
    probes = []
    with tqdm(total=search.max_probes, desc=f"{loop.name} Ku search", unit="flight",
              leave=True, file=sys.stderr) as bar:
        while (g := search.next_gain()) is not None:
            rec = run.probe(loop, g, cond)
            search.record(g, _osc(rec))
            probes.append(rec)
            bar.set_postfix_str(f"K={g:.4g} {rec.get('kind', 'failed')}")
            bar.update(1)
    u = search.result()
    out = {"found": u.found, "ku": u.ku, "tu": u.tu, "bracket": list(u.bracket),
           "reason": u.reason, "rule": rule, "probes": probes, "notes": [],
           "method": "P raised to the ultimate gain"}
    return _zn_finish(loop, out, rule)


def _zn_finish(loop: Loop, out: dict, rule: str) -> dict:
    """The NMPC chapter's table on Ku and Tu, as the parameters can fly it."""
    if loop.i is None and loop.d is None and rule != "p":
        out["notes"].append(f"{loop.name} has P only: rule P used instead of {rule.upper()}")
        out["rule"] = rule = "p"
    if loop.i and loop.probe_params(1.0)[loop.i] > 0:
        out["notes"].append(f"{loop.i} cannot be 0 on this vehicle: the probes flew its minimum "
                            f"{loop.probe_params(1.0)[loop.i]:g}")
    if out["found"]:
        g = zn_gains(out["ku"], out["tu"], rule)
        params, notes = loop.to_params(g)
        out.update(gains=list(g.as_tuple()), params=params,
                   flown=list(loop.effective(params).as_tuple()))
        out["notes"] += notes
    return out


def tune_search(run: Runner, loop: Loop, centre: PidGains, cond: dict, method: str,
                budget: int, popsize: int | None, seed: int, scale, workers: int) -> dict:
    box = search_box(loop, centre, scale)
    if not box:
        return {"evaluations": 0, "box": [], "optimiser": "none (no gain to search)"}
    keys = [k for k, _, _ in box]
    dim = len(box)
    m = popsize or (5 if method == "ga" else 3)
    m = max(1, min(m, budget // dim))
    population = max(5, m * dim)
    generations = max(0, budget // population - 1)
    x0 = [getattr(centre, k) for k in keys]
    evaluated: list[tuple[float, dict]] = []

    def gains_of(x) -> PidGains:
        d = dict(zip(("kp", "ki", "kd"), centre.as_tuple()))
        d.update(zip(keys, (float(v) for v in x)))
        return PidGains(d["kp"], d["ki"], d["kd"])

    bar = tqdm(total=population * (generations + 1), desc=f"{loop.name} {method}",
               unit="flight", leave=True, file=sys.stderr)

    pin = pin_pairs(workers)    # 2 vehicles on 2 cores unpinned spin against each other

    def objective(x) -> float:
        params = loop.to_params(gains_of(x))[0]
        with CpuPin(pin):       # the vehicle's processes inherit this thread's CPU
            rec = run.step(loop, params, cond, label="search")
        c = run.step_cost(rec)
        evaluated.append((c, params))
        bar.update(1)
        bar.set_postfix_str(f"best {min(e[0] for e in evaluated):.4g}")
        return c

    settings = dict(strategy="rand1bin", mutation=(0.5, 1.0), recombination=0.9) \
        if method == "ga" else dict(strategy="best1bin", mutation=(0.5, 1.0),
                                    recombination=0.7)
    kwargs = dict(bounds=[(lo, hi) for _, lo, hi in box], maxiter=generations,
                  popsize=max(1, population // dim), init="latinhypercube", x0=x0,
                  polish=False, seed=seed, tol=0.0, **settings)
    try:
        if workers > 1:
            with ThreadPoolExecutor(workers) as pool:
                differential_evolution(objective, updating="deferred", workers=pool.map,
                                       **kwargs)
        else:
            differential_evolution(objective, **kwargs)
    finally:
        bar.close()
    best_cost, best_params = min(evaluated, key=lambda e: e[0])
    ga_like = ", GA-like settings" if method == "ga" else ""
    return {"optimiser": f"scipy.optimize.differential_evolution ({settings['strategy']}, "
                         f"mutation {settings['mutation']}, recombination "
                         f"{settings['recombination']}{ga_like})",
            "box": {k: [round(lo, 6), round(hi, 6)] for k, lo, hi in box},
            "population": population, "generations": generations,
            "evaluations": len(evaluated), "best_cost": best_cost, "params": best_params}


def _result(rec: dict) -> dict:
    keys = ("itae", "lsq", "overshoot_pct", "rise_time_s", "settling_time_s", "peak_deviation",
            "recovery_s", "failed")
    return {k: rec[k] for k in keys if k in rec}


def describe(loop: Loop) -> str:
    e, r = loop.excitation, loop.relay
    if r is not None:
        probe = (f"Ku by relay feedback: {r.amp_param} = ±{r.amplitude:g} (hysteresis "
                 f"{r.hyst_param} = {r.hysteresis:g}) in place of {loop.p} in hover, the limit "
                 f"cycle of {r.signal} measured over {r.record_s:g} s after {r.settle_s:g} s")
    else:
        probe = (f"Ku probes: P only, kicked by {e.dist_param} = {e.kick_value:g} for "
                 f"{e.kick_s * 1000:g} ms in hover, {e.probe_signal} watched for "
                 f"{e.probe_window_s:g} s")
    if e.kind == "rate_doublet":
        return (f"{probe}; tuning flights: OFFBOARD body-rate doublet 0 → +{e.step_value:g} → "
                f"−{e.step_value:g} → 0 rad/s, {e.step_s:g} s per step, cost summed over the "
                f"three steps on the rate tracking error over {e.window_s:g} s after each")
    return (f"{probe}; tuning flights: {e.dist_param} = {e.step_value:g} for {e.step_s:g} s in "
            f"hover, cost on {e.signal} against {e.reference} over {e.window_s:g} s")


def tune_loop(run: Runner, loop: Loop, args, tune_c: dict, held_c: dict) -> dict:
    rule = args.zn_rule or loop.zn_rule
    zn = ziegler_nichols(run, loop, tune_c, rule, args.quick)
    defaults = loop.defaults()
    L = {"title": loop.title, "zn": zn, "gain_sets": {"default": defaults}, "results": {},
         "excitation": describe(loop)}
    if zn["found"]:
        L["gain_sets"]["ZN"] = zn["params"]
        centre_params, base = zn["params"], "ZN"
    else:
        centre_params, base = defaults, "default"
        zn["notes"].append("search box and comparison built around the default gains")
    L["baseline_name"] = base
    sets = {base: centre_params}
    if args.method != "zn":
        budget = args.budget or (5 if args.quick else 40)
        s = tune_search(run, loop, loop.effective(centre_params), tune_c, args.method, budget,
                        args.popsize, args.seed, args.scale, args.workers)
        L["search"] = s
        if "params" in s:
            L["gain_sets"]["tuned"] = s["params"]
            sets["tuned"] = s["params"]
    if not args.quick:
        sets.setdefault("default", defaults)
    for key, cond in (("tune", tune_c), ("heldout", held_c)):
        L["results"][key] = {name: _result(run.step(loop, params, cond, label=f"{key} {name}"))
                             for name, params in sets.items()}
    if "tuned" in sets:
        h = L["results"]["heldout"]
        imp = improvement_pct(h[base].get(args.cost, math.nan),
                              h["tuned"].get(args.cost, math.nan))
        L["heldout_improvement_pct"] = imp
        t = L["results"]["tune"]
        L["tune_improvement_pct"] = improvement_pct(t[base].get(args.cost, math.nan),
                                                    t["tuned"].get(args.cost, math.nan))
        L["verdict"] = (f"Tuned vs {base} {args.cost.upper()}: "
                        f"{L['tune_improvement_pct']:+.1f} % on the tuning flight, "
                        f"{imp:+.1f} % on the held-out flight — the tuned gains "
                        f"{'beat' if imp > 0 else 'do not beat'} {base} there.")
    return L


def write_params(path: str, per_loop: dict, which: str) -> int:
    values = {}
    for L in per_loop.values():
        values.update(L["gain_sets"].get(which) or L["gain_sets"].get("ZN") or {})
    pv = [ParamValue(n, float(v), REAL32, 0, 0, 1) for n, v in sorted(values.items())]
    write_params_file(path, 1, pv)
    return len(pv)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        loops = parse_loops(args.loops)
        lo, hi = (float(x) for x in args.box.split(","))
        if not 0 < lo < 1 < hi:
            raise ValueError("--box needs 0 < LO < 1 < HI")
        args.scale = (lo, hi)
        if args.budget is not None and args.budget < 5:
            raise ValueError("--budget must be at least 5 (one population)")
        if args.workers < 1:
            raise ValueError("--workers must be at least 1")
        state = TuneState(args.state)
    except (ValueError, StateError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    report_path = args.report or os.path.splitext(args.out)[0] + ".md"
    tune_c, held_c = conditions(args.seed)
    run = Runner(state, args.cost)
    per_loop = {}
    try:
        for loop in loops:
            per_loop[loop.name] = tune_loop(run, loop, args, tune_c, held_c)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; {len(state)} flights kept in {args.state}",
              file=sys.stderr)
        return 130
    except TuneAbort as exc:
        print(f"{PROG}: error: {exc}\n{PROG}: {len(state)} flights kept in {args.state}; "
              "rerun to continue", file=sys.stderr)
        return EXIT_FAILED
    summary = {"method": args.method, "loops": [loop.name for loop in loops], "cost": args.cost,
               "seed": args.seed, "quick": args.quick, "tune_conditions": tune_c,
               "heldout_conditions": held_c, "flown": state.flown, "reused": run.reused,
               "state": args.state, "per_loop": per_loop}
    which = "ZN" if args.method == "zn" else "tuned"
    try:
        n = write_params(args.out, per_loop, which)
    except ParamFileError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    text = report_mod.render(summary)
    with open(report_path, "w", encoding="utf-8") as f:
        f.write(text + "\n")
    with open(os.path.splitext(report_path)[0] + ".json", "w", encoding="utf-8") as f:
        json.dump(summary, f, indent=1, default=float)
    print(text)
    print(f"\nwrote {n} parameters to {args.out}; report {report_path}; "
          f"{state.flown} flights flown, {run.reused} evaluations answered from {args.state}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
