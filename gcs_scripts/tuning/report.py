"""The tuning report: Markdown tables of the Ziegler–Nichols search, the gains and the ZN vs
tuned comparison with the NMPC chapter's improvement percentages, from a plain summary dict."""
from __future__ import annotations

import math

from gcs_scripts.tuning.cost import improvement_pct


def _f(v, digits: int = 4) -> str:
    if v is None:
        return "—"
    if isinstance(v, float) and not math.isfinite(v):
        return "NaN"
    if isinstance(v, (int, float)):
        return f"{v:.{digits}g}"
    return str(v)


def _pct(before, after) -> str:
    p = improvement_pct(before if before is not None else math.nan,
                        after if after is not None else math.nan)
    return "NaN" if not math.isfinite(p) else f"{p:+.1f} %"


METRICS = (("itae", "ITAE"), ("lsq", "least squares"), ("overshoot_pct", "overshoot (%)"),
           ("rise_time_s", "rise time (s)"), ("settling_time_s", "settling time (s)"),
           ("peak_deviation", "peak deviation"), ("recovery_s", "recovery time (s)"))


def comparison_rows(base: dict | None, tuned: dict | None) -> list[tuple[str, str, str, str]]:
    """(metric, ZN value, tuned value, improvement) for the cost, peak deviation and recovery."""
    rows = []
    for key, label in (("itae", "ITAE"), ("lsq", "least squares"),
                       ("peak_deviation", "peak deviation"), ("recovery_s", "recovery time (s)")):
        b = (base or {}).get(key)
        t = (tuned or {}).get(key)
        rows.append((label, _f(b), _f(t), _pct(b, t)))
    return rows


def render(summary: dict) -> str:
    out = [f"# Gain tuning: {summary['method']} on {', '.join(summary['loops'])}", ""]
    out.append(f"Cost minimised: **{summary['cost']}** of the step-disturbance response. "
               f"Tuning flights: {summary['tune_conditions']}; held-out flight: "
               f"{summary['heldout_conditions']}. Flights: {summary['flown']} flown in this "
               f"run; {summary['reused']} evaluations answered from the state file (earlier "
               "runs, or the same gains already flown in this one).")
    out.append("")
    for name, L in summary["per_loop"].items():
        out += [f"## {L['title']} (`{name}`)", ""]
        out.append(f"Excitation: {L['excitation']}.")
        out.append("")
        z = L["zn"]
        relay = z.get("method") == "relay"
        out += ["### Ziegler–Nichols", ""]
        if relay:
            out += ["| relay amplitude | limit cycle | period (s) | amplitude | Ku = 4d/(πa) |",
                    "|---|---|---|---|---|"]
            for p in z["probes"]:
                out.append(f"| {_f(p.get('relay_amplitude'))} | {p.get('kind', 'failed')} | "
                           f"{_f(p.get('period_s'))} | {_f(p.get('amplitude'))} | "
                           f"{_f(p.get('ku'))} |")
        else:
            out += ["| probe gain | response | period (s) | amplitude ratio / period |",
                    "|---|---|---|---|"]
            for p in z["probes"]:
                out.append(f"| {_f(p['gain'])} | {p.get('kind', 'failed')} | "
                           f"{_f(p.get('period_s'))} | {_f(p.get('ratio_per_period'))} |")
        out.append("")
        if z["found"]:
            how = "relay feedback" if relay else \
                f"bracket {_f(z['bracket'][0])} … {_f(z['bracket'][1])}"
            out.append(f"Ku = **{_f(z['ku'])}**, Tu = **{_f(z['tu'])} s** "
                       f"({how}); rule "
                       f"{z['rule'].upper()}: Kp = {_f(z['gains'][0])}, Ki = {_f(z['gains'][1])}, "
                       f"Kd = {_f(z['gains'][2])}.")
        else:
            out.append(f"Ku not found: {z['reason']}.")
        for n in z.get("notes", []):
            out.append(f"- {n}")
        out.append("")
        out += ["### Gains (parameters flown)", "", "| parameter | " +
                " | ".join(L["gain_sets"]) + " |", "|---|" + "---|" * len(L["gain_sets"])]
        names = sorted({n for s in L["gain_sets"].values() for n in s})
        for n in names:
            out.append(f"| {n} | " + " | ".join(_f(s.get(n)) for s in L["gain_sets"].values())
                       + " |")
        out.append("")
        if L.get("search"):
            s = L["search"]
            out.append(f"Search: {s['optimiser']}, box {s['box']}, {s['evaluations']} "
                       f"evaluations ({s['population']} individuals × {s['generations'] + 1} "
                       "generations).")
            out.append("")
        base = L.get("baseline_name", "ZN")
        for title, key in (("Tuning flight", "tune"), ("Held-out flight", "heldout")):
            res = L["results"].get(key, {})
            if not res:
                continue
            cols = list(res)
            out += [f"### {title}", "", "| metric | " + " | ".join(cols) +
                    (f" | improvement tuned vs {base} |" if "tuned" in res and base in res
                     else " |"),
                    "|---|" + "---|" * (len(cols) + (1 if "tuned" in res and base in res
                                                      else 0))]
            for key2, label in METRICS:
                if not any(key2 in res[c] for c in cols):
                    continue
                row = f"| {label} | " + " | ".join(_f(res[c].get(key2)) for c in cols)
                if "tuned" in res and base in res:
                    row += f" | {_pct(res[base].get(key2), res['tuned'].get(key2))}"
                out.append(row + " |")
            out.append("")
        if L.get("verdict"):
            out += [L["verdict"], ""]
    return "\n".join(out)
