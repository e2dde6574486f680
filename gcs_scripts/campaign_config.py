"""Campaign files (TOML): strict loading and expansion into one plain spec per SITL run.

    campaign = load_campaign("campaigns/example.toml")   # CampaignError naming the key if bad
    specs = expand(campaign)                              # [{"id": "r0000", ...}, ...]

Pure apart from reading the campaign, mission and airframe files: nothing here starts a
process. A spec is a dict of plain values (JSON- and pickle-able) carrying everything a
worker needs, the mission and airframe *texts* included, so a worker on another machine of a
Dask cluster needs the project installed but none of the campaign's files.

The file (every key optional unless said; unknown keys anywhere are errors):

    [campaign]
    name = "wind_and_mass"          # default: the file's stem
    design = "grid"                 # required: "grid" (every combination) or "monte_carlo"
    seed = 1                        # sensor-noise seeds and Monte Carlo draws (default 0)
    runs = 40                       # monte_carlo only, required there: how many runs
    repeats = 1                     # grid only: each combination this many times, new seeds
    speed = "max"                   # simulated/wall time factor, or "max" (default)
    timeout_s = 300.0               # wall seconds per run, start-up included
    first_instance = 140            # vehicle instances used: first_instance ... + instances-1
    instances = 20                  #   (≤ 20: PX4's port numbering cross-talks 20 apart)
    pin_cpus = true                 # each run's vehicle on a CPU of its own (while CPUs last)

    [vehicle]                       # the same in every run
    airframe = "quad_x_450"         # bundled name or a TOML path (relative to this file)
    params = { MPC_XY_CRUISE = 3 }  # autopilot parameters
    sim_params = { SIM_BAT_START = 90 }   # simulator SIM_* parameters

    [factors]                       # grid: a list of levels each; monte_carlo: a list (drawn
                                    # uniformly) or {uniform = [lo, hi]} / {normal = [mean, sd],
                                    # clip = [lo, hi]} for the numeric ones
    mission = ["hop_4m.plan"]       # required: mission files (relative to this file)
    controller = ["pid", "composite", "nmpc"]             # QS_CTRL
    wind_speed_mps = [0, 3]         # steady wind ...
    wind_from_deg = [0, 90]         # ... blowing from this bearing (0 = from north)
    turbulence_mps = [0, 1]         # SIM_WIND_TURB
    noise_scale = [1, 3]            # × every sensor white noise (SIM_*_NOISE, SIM_GPS_VNOISE)
    mass_error_pct = [-10, 0, 10]   # the simulated mass differs from the autopilot's model
    inertia_error_pct = [0, 20]     # the simulated inertia (all three axes) likewise
    motor_fault = ["none", {motor = 1, efficiency = 0.7, at_s = 5}]   # SIM_MOTn_EFF, from
                                    # at_s simulated seconds after arming (0: from the start)
    [factors.params]                # any autopilot parameter as a factor
    MPC_XY_CRUISE = [2, 4]
    [factors.sim_params]            # any SIM_* parameter as a factor
    SIM_GPS_NOISE = [0.2, 1.0]

    [[runs]]                        # extra single runs after the design's: one value per
    controller = "nmpc"             # factor (unset ones nominal), and for tests of the
    inject = "autopilot_refuses"    # campaign itself: "autopilot_refuses" (an out-of-range
                                    # QS_CTRL: the real autopilot exits at start),
                                    # "simulator_dies" (killed 3 s after arming),
                                    # "worker_raises" (the run's code raises) or
                                    # "worker_dies" (its Dask worker process exits)
"""
from __future__ import annotations

import itertools
import math
import os
import tomllib
from dataclasses import dataclass, field

import numpy as np

from gcs_scripts.mission_file import MissionFileError, read_mission_file
from quadsitl.airframe import AirframeError, load_airframe, parse_airframe
from quadsitl.paramspec import ParamError
from quadsitl.ports import MAX_INSTANCE

DESIGNS = ("grid", "monte_carlo")
CONTROLLERS = {"pid": 0, "composite": 1, "nmpc": 2}
INJECTIONS = ("autopilot_refuses", "simulator_dies", "worker_raises", "worker_dies")
MAX_INSTANCES = 20           # instance i's API link sends to 14540+i = 14580+(i-40) and its
                             # control port 14600+i is (i+20)'s API port: 20 apart at most
NOISE_PARAMS = ("SIM_GYR_NOISE", "SIM_ACC_NOISE", "SIM_MAG_NOISE", "SIM_BARO_NOISE",
                "SIM_GPS_NOISE", "SIM_GPS_VNOISE")
TRUTH_RATE_HZ = 50.0         # ground truth for the cross-track error

CAMPAIGN_KEYS = {"name", "design", "seed", "runs", "repeats", "speed", "timeout_s",
                 "first_instance", "instances", "pin_cpus"}
VEHICLE_KEYS = {"airframe", "params", "sim_params"}
# name: (kind, lo, hi) with kind "num" (numeric, bounds inclusive), "str" or "fault"
SCALAR_FACTORS = {
    "wind_speed_mps": ("num", 0.0, 50.0),
    "wind_from_deg": ("num", -360.0, 360.0),
    "turbulence_mps": ("num", 0.0, 20.0),
    "noise_scale": ("num", 0.0, 100.0),
    "mass_error_pct": ("num", -50.0, 100.0),
    "inertia_error_pct": ("num", -50.0, 200.0),
}
FACTOR_KEYS = {"mission", "controller", "motor_fault", "params", "sim_params",
               *SCALAR_FACTORS}
NOMINAL = {"controller": "pid", "wind_speed_mps": 0.0, "wind_from_deg": 0.0,
           "turbulence_mps": 0.0, "noise_scale": 1.0, "mass_error_pct": 0.0,
           "inertia_error_pct": 0.0, "motor_fault": "none"}
FAULT_KEYS = {"motor", "efficiency", "at_s"}
DIST_KEYS = {"uniform", "normal", "clip"}
RUN_KEYS = (FACTOR_KEYS - {"params", "sim_params"}) | {"params", "sim_params", "inject"}


class CampaignError(ValueError):
    """The campaign file is unreadable, or a key in it is unknown or has a bad value."""


@dataclass
class Campaign:
    path: str
    name: str
    design: str
    seed: int = 0
    runs: int | None = None
    repeats: int = 1
    speed: str = "max"
    timeout_s: float = 300.0
    first_instance: int = 140
    instances: int = MAX_INSTANCES
    pin_cpus: bool = True
    airframe: str = "quad_x_450"          # as given, resolved to a path if it is one
    params: dict = field(default_factory=dict)
    sim_params: dict = field(default_factory=dict)
    factors: dict = field(default_factory=dict)     # name → list of levels | distribution
    extra_runs: list = field(default_factory=list)  # [[runs]] tables, checked
    missions: dict = field(default_factory=dict)    # mission path as given → (abs path, text)


# ---- small checks ---------------------------------------------------------------------------
def _keys(table, allowed: set, where: str) -> dict:
    if not isinstance(table, dict):
        raise CampaignError(f"{where}: expected a table, got {table!r}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise CampaignError(f"{where}: unknown key(s) {', '.join(unknown)} "
                            f"(allowed: {', '.join(sorted(allowed))})")
    return table


def _number(v, where: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CampaignError(f"{where}: expected a finite number, got {v!r}")
    if not lo <= v <= hi:
        raise CampaignError(f"{where}: {v!r} outside [{lo:g}, {hi:g}]")
    return float(v)


def _integer(v, where: str, lo: int, hi: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise CampaignError(f"{where}: expected an integer, got {v!r}")
    if v < lo or (hi is not None and v > hi):
        raise CampaignError(f"{where}: {v} outside [{lo}, {'∞' if hi is None else hi}]")
    return v


def _speed(v, where: str) -> str:
    if v == "max":
        return "max"
    return f"{_number(v, where, 1e-3, 1e6):g}"


def sim_param_specs() -> dict:
    from simulator.params import SimParamStore
    store = SimParamStore()
    return {n: store.spec(n) for n in store.names}


def _check_sim_param(name: str, value, where: str) -> float:
    specs = sim_param_specs()
    if name not in specs:
        raise CampaignError(f"{where}: unknown simulator parameter {name} "
                            "(python -m simulator --help lists them)")
    try:
        return specs[name].check(value)
    except ParamError as exc:
        raise CampaignError(f"{where}: {exc}") from None


def autopilot_param_store(airframe: str):
    """The autopilot's own parameter store (names, bounds, airframe-derived defaults)."""
    from autopilot.flight.param_table import default_param_store
    return default_param_store(airframe)


def _check_ap_params(names_values: list[tuple[str, object, str]], airframe: str) -> None:
    """Each (name, value, where) against the autopilot's parameter store."""
    if not names_values:
        return
    store = autopilot_param_store(airframe)
    for name, value, where in names_values:
        if name == "QS_CTRL":
            raise CampaignError(f"{where}: QS_CTRL is set by the controller factor "
                                "(pid, composite, nmpc)")
        if name not in store:
            raise CampaignError(f"{where}: unknown autopilot parameter {name}")
        try:
            store.spec(name).check(value)
        except ParamError as exc:
            raise CampaignError(f"{where}: {exc}") from None


# ---- factor levels --------------------------------------------------------------------------
def _check_fault(v, where: str) -> str | dict:
    if v == "none":
        return "none"
    if not isinstance(v, dict):
        raise CampaignError(f"{where}: expected \"none\" or a table {{motor = 1..4, "
                            f"efficiency = 0..1, at_s = S}}, got {v!r}")
    _keys(v, FAULT_KEYS, where)
    for k in ("motor", "efficiency"):
        if k not in v:
            raise CampaignError(f"{where}: missing key {k}")
    return {"motor": _integer(v["motor"], f"{where}.motor", 1, 4),
            "efficiency": _number(v["efficiency"], f"{where}.efficiency", 0.0, 1.0),
            "at_s": _number(v.get("at_s", 0.0), f"{where}.at_s", 0.0, 1e6)}


def _check_level(name: str, v, where: str, base_dir: str, campaign: Campaign):
    """One level of factor ``name`` (or a [[runs]] value), checked and normalised."""
    if name == "mission":
        if not isinstance(v, str) or not v:
            raise CampaignError(f"{where}: expected a mission file path, got {v!r}")
        path = v if os.path.isabs(v) else os.path.join(base_dir, v)
        if v not in campaign.missions:
            try:
                plan = read_mission_file(path)
            except MissionFileError as exc:
                raise CampaignError(f"{where}: {exc}") from None
            if not plan.mission:
                raise CampaignError(f"{where}: {path} has no mission items")
            with open(path, encoding="utf-8") as f:
                campaign.missions[v] = (os.path.abspath(path), f.read())
        return v
    if name == "controller":
        if not isinstance(v, str) or v not in CONTROLLERS:
            raise CampaignError(f"{where}: expected one of {', '.join(CONTROLLERS)}, got {v!r}")
        return v
    if name == "motor_fault":
        return _check_fault(v, where)
    _, lo, hi = SCALAR_FACTORS[name]
    return _number(v, where, lo, hi)


def _check_distribution(name: str, d: dict, where: str, lo: float, hi: float) -> dict:
    _keys(d, DIST_KEYS, where)
    kinds = [k for k in ("uniform", "normal") if k in d]
    if len(kinds) != 1:
        raise CampaignError(f"{where}: give exactly one of uniform = [lo, hi] or "
                            "normal = [mean, sd]")
    kind = kinds[0]
    pair = d[kind]
    if not isinstance(pair, list) or len(pair) != 2:
        raise CampaignError(f"{where}.{kind}: expected two numbers, got {pair!r}")
    if kind == "uniform":
        a = _number(pair[0], f"{where}.uniform[0]", lo, hi)
        b = _number(pair[1], f"{where}.uniform[1]", lo, hi)
        if not a <= b:
            raise CampaignError(f"{where}.uniform: lo {a:g} > hi {b:g}")
        if "clip" in d:
            raise CampaignError(f"{where}.clip: only for a normal distribution")
        return {"uniform": [a, b]}
    mean = _number(pair[0], f"{where}.normal[0]", lo, hi)
    sd = _number(pair[1], f"{where}.normal[1]", 0.0)
    clip = d.get("clip", [lo, hi])
    if not isinstance(clip, list) or len(clip) != 2:
        raise CampaignError(f"{where}.clip: expected two numbers, got {clip!r}")
    c0 = _number(clip[0], f"{where}.clip[0]", lo, hi)
    c1 = _number(clip[1], f"{where}.clip[1]", lo, hi)
    if not c0 <= c1:
        raise CampaignError(f"{where}.clip: lo {c0:g} > hi {c1:g}")
    return {"normal": [mean, sd], "clip": [c0, c1]}


def _check_factor(name: str, spec, where: str, design: str, base_dir: str,
                  campaign: Campaign, numeric_bounds: tuple | None):
    """A list of levels, or (monte_carlo, numeric factors) a distribution table."""
    if isinstance(spec, dict):
        if design != "monte_carlo":
            raise CampaignError(f"{where}: a grid takes a list of levels, not a distribution")
        if numeric_bounds is None:
            raise CampaignError(f"{where}: a distribution is only for numeric factors; "
                                "give a list of levels")
        return _check_distribution(name, spec, where, *numeric_bounds)
    if not isinstance(spec, list) or not spec:
        raise CampaignError(f"{where}: expected a non-empty list of levels, got {spec!r}")
    return [_check_level(name, v, f"{where}[{k}]", base_dir, campaign)
            for k, v in enumerate(spec)]


# ---- the file -------------------------------------------------------------------------------
def load_campaign(path: str | os.PathLike) -> Campaign:
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as exc:
        raise CampaignError(f"{path}: cannot read: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(f"{path}: not valid TOML: {exc}") from None
    return parse_campaign(doc, path)


def parse_campaign(doc: dict, path: str) -> Campaign:
    """A checked Campaign from a parsed TOML document; errors say ``path: [table].key: …``."""
    base_dir = os.path.dirname(os.path.abspath(path))
    _keys(doc, {"campaign", "vehicle", "factors", "runs"}, path)
    for required in ("campaign", "factors"):
        if required not in doc:
            raise CampaignError(f"{path}: missing table [{required}]")
    c = _keys(doc["campaign"], CAMPAIGN_KEYS, f"{path}: [campaign]")
    w = f"{path}: [campaign]"
    if "design" not in c:
        raise CampaignError(f"{w}: missing key design (\"grid\" or \"monte_carlo\")")
    if c["design"] not in DESIGNS:
        raise CampaignError(f"{w}.design: expected \"grid\" or \"monte_carlo\", "
                            f"got {c['design']!r}")
    name = c.get("name", os.path.splitext(os.path.basename(path))[0])
    if not isinstance(name, str) or not name or any(ch in name for ch in "/\\\0"):
        raise CampaignError(f"{w}.name: expected a non-empty string without slashes, "
                            f"got {name!r}")
    camp = Campaign(path=os.path.abspath(path), name=name, design=c["design"])
    camp.seed = _integer(c.get("seed", 0), f"{w}.seed", 0, 2**63 - 1)
    if camp.design == "monte_carlo":
        if "runs" not in c:
            raise CampaignError(f"{w}: missing key runs (a Monte Carlo campaign's run count)")
        camp.runs = _integer(c["runs"], f"{w}.runs", 1, 100_000)
        if "repeats" in c:
            raise CampaignError(f"{w}.repeats: only for a grid (a Monte Carlo campaign draws "
                                "new seeds every run)")
    else:
        if "runs" in c:
            raise CampaignError(f"{w}.runs: only for monte_carlo (a grid runs every "
                                "combination; repeats repeats them)")
        camp.repeats = _integer(c.get("repeats", 1), f"{w}.repeats", 1, 10_000)
    camp.speed = _speed(c.get("speed", "max"), f"{w}.speed")
    camp.timeout_s = _number(c.get("timeout_s", 300.0), f"{w}.timeout_s", 1.0, 86_400.0)
    camp.first_instance = _integer(c.get("first_instance", 140), f"{w}.first_instance", 0,
                                   MAX_INSTANCE - MAX_INSTANCES)
    pin = c.get("pin_cpus", True)
    if not isinstance(pin, bool):
        raise CampaignError(f"{w}.pin_cpus: expected true or false, got {pin!r}")
    camp.pin_cpus = pin
    camp.instances = _integer(c.get("instances", MAX_INSTANCES), f"{w}.instances", 1,
                              MAX_INSTANCES)

    ap_checks: list[tuple[str, object, str]] = []
    v = _keys(doc.get("vehicle", {}), VEHICLE_KEYS, f"{path}: [vehicle]")
    w = f"{path}: [vehicle]"
    airframe = v.get("airframe", "quad_x_450")
    if not isinstance(airframe, str) or not airframe:
        raise CampaignError(f"{w}.airframe: expected a name or a path, got {airframe!r}")
    if airframe.endswith(".toml") and not os.path.isabs(airframe):
        airframe = os.path.join(base_dir, airframe)
    try:
        load_airframe(airframe)
    except (AirframeError, OSError) as exc:
        raise CampaignError(f"{w}.airframe: {exc}") from None
    camp.airframe = airframe
    for key, target in (("params", camp.params), ("sim_params", camp.sim_params)):
        table = v.get(key, {})
        if not isinstance(table, dict):
            raise CampaignError(f"{w}.{key}: expected a table NAME = value")
        for pname, value in table.items():
            where = f"{w}.{key}.{pname}"
            if key == "sim_params":
                target[pname] = _check_sim_param(pname, value, where)
            else:
                target[pname] = _number(value, where)
                ap_checks.append((pname, value, where))

    f = _keys(doc["factors"], FACTOR_KEYS, f"{path}: [factors]")
    w = f"{path}: [factors]"
    if "mission" not in f:
        raise CampaignError(f"{w}: missing key mission (a list of mission files)")
    for fname, spec in f.items():
        where = f"{w}.{fname}"
        if fname in ("params", "sim_params"):
            if not isinstance(spec, dict) or not spec:
                raise CampaignError(f"{where}: expected a table NAME = [levels]")
            for pname, pspec in spec.items():
                pw = f"{where}.{pname}"
                if fname == "sim_params":
                    if pname not in sim_param_specs():
                        _check_sim_param(pname, 0.0, pw)       # the unknown-name error
                    s = sim_param_specs()[pname]
                    bounds = (s.min, s.max)
                else:
                    bounds = (-math.inf, math.inf)
                if isinstance(pspec, dict):
                    levels = _check_factor(pname, pspec, pw, camp.design, base_dir, camp,
                                           bounds)
                else:
                    if not isinstance(pspec, list) or not pspec:
                        raise CampaignError(f"{pw}: expected a non-empty list of levels, "
                                            f"got {pspec!r}")
                    levels = []
                    for k, value in enumerate(pspec):
                        lw = f"{pw}[{k}]"
                        if fname == "sim_params":
                            levels.append(_check_sim_param(pname, value, lw))
                        else:
                            levels.append(_number(value, lw))
                            ap_checks.append((pname, value, lw))
                if fname == "params" and isinstance(levels, dict):
                    lo, hi = (levels["uniform"] if "uniform" in levels else levels["clip"])
                    ap_checks += [(pname, lo, f"{pw} (low end)"), (pname, hi, f"{pw} (high end)")]
                camp.factors[f"{fname}.{pname}"] = levels
            continue
        kind = SCALAR_FACTORS.get(fname)
        bounds = (kind[1], kind[2]) if kind else None
        camp.factors[fname] = _check_factor(fname, spec, where, camp.design, base_dir, camp,
                                            bounds)
    if camp.design == "monte_carlo":
        for fname, spec in camp.factors.items():
            if isinstance(spec, dict) and "normal" in spec and fname.startswith("params.") \
                    and not math.isfinite(spec["clip"][0] + spec["clip"][1]):
                raise CampaignError(f"{w}.{fname}.clip: give clip = [lo, hi] for an "
                                    "autopilot parameter's normal distribution")
    _check_noise_scale_fits(camp, w)

    runs = doc.get("runs", [])
    if not isinstance(runs, list):
        raise CampaignError(f"{path}: runs: expected [[runs]] tables")
    for k, r in enumerate(runs):
        where = f"{path}: [[runs]][{k}]"
        _keys(r, RUN_KEYS, where)
        checked = {}
        for key, value in r.items():
            kw = f"{where}.{key}"
            if key == "inject":
                if value not in INJECTIONS:
                    raise CampaignError(f"{kw}: expected one of {', '.join(INJECTIONS)}, "
                                        f"got {value!r}")
                checked[key] = value
            elif key in ("params", "sim_params"):
                if not isinstance(value, dict):
                    raise CampaignError(f"{kw}: expected a table NAME = value")
                for pname, pv in value.items():
                    pw = f"{kw}.{pname}"
                    if key == "sim_params":
                        checked[f"{key}.{pname}"] = _check_sim_param(pname, pv, pw)
                    else:
                        checked[f"{key}.{pname}"] = _number(pv, pw)
                        ap_checks.append((pname, pv, pw))
            else:
                checked[key] = _check_level(key, value, kw, base_dir, camp)
        if "mission" not in checked:
            first = camp.factors["mission"]
            if isinstance(first, list):
                checked["mission"] = first[0]
        camp.extra_runs.append(checked)
    _check_ap_params(ap_checks, camp.airframe)
    return camp


def _check_noise_scale_fits(camp: Campaign, where: str) -> None:
    spec = camp.factors.get("noise_scale")
    if spec is None:
        return
    top = max(spec) if isinstance(spec, list) else (
        spec["uniform"][1] if "uniform" in spec else spec["clip"][1])
    specs = sim_param_specs()
    for n in NOISE_PARAMS:
        if specs[n].default * top > specs[n].max:
            raise CampaignError(f"{where}.noise_scale: {top:g} × {n}'s default "
                                f"{specs[n].default:g} exceeds its maximum {specs[n].max:g}")


# ---- expansion ------------------------------------------------------------------------------
def _draw(spec, rng: np.random.Generator):
    if isinstance(spec, list):
        return spec[int(rng.integers(len(spec)))]
    if "uniform" in spec:
        a, b = spec["uniform"]
        return float(rng.uniform(a, b))
    mean, sd = spec["normal"]
    lo, hi = spec["clip"]
    return float(min(hi, max(lo, rng.normal(mean, sd))))


def design_points(camp: Campaign) -> list[tuple[dict, int]]:
    """(factor values, noise seed) of every run of the design, then the [[runs]]' runs."""
    names = sorted(camp.factors)
    out = []
    if camp.design == "grid":
        combos = list(itertools.product(*(camp.factors[n] for n in names)))
        k = 0
        for _ in range(camp.repeats):
            for combo in combos:
                out.append((dict(zip(names, combo)), run_seed(camp.seed, k)))
                k += 1
    else:
        for k in range(camp.runs):
            rng = np.random.default_rng([camp.seed, k])   # run k is the same for any run count
            values = {n: _draw(camp.factors[n], rng) for n in names}
            out.append((values, run_seed(camp.seed, k)))
    base = len(out)
    for j, r in enumerate(camp.extra_runs):
        out.append((dict(r), run_seed(camp.seed, base + j)))
    return out


def run_seed(seed: int, k: int) -> int:
    """The sensor-noise seed of run ``k``: fixed by the campaign seed, different per run."""
    return int(np.random.default_rng([seed, k, 1]).integers(0, 2**31 - 1))


def factor_label(name: str, value) -> str:
    if isinstance(value, dict):       # a motor fault
        at = f"@{value['at_s']:g}s" if value.get("at_s") else ""
        return f"M{value['motor']}={value['efficiency']:g}{at}"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def airframe_toml(doc: dict) -> str:
    """An airframe document as TOML (its shape: strings, tables of scalars, rotor tables)."""
    def scalar(v):
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        return repr(v)

    lines = [f"{k} = {scalar(v)}" for k, v in doc.items() if not isinstance(v, (dict, list))]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {scalar(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list):
            for t in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {scalar(vv)}" for kk, vv in t.items()]
    return "\n".join(lines) + "\n"


def airframe_doc(name_or_path: str) -> dict:
    from importlib import resources
    if name_or_path.endswith(".toml") or os.path.exists(name_or_path):
        with open(name_or_path, "rb") as f:
            return tomllib.load(f)
    return tomllib.loads(resources.files("quadsitl.airframes")
                         .joinpath(f"{name_or_path}.toml").read_text())


def simulated_airframe(airframe: str, mass_error_pct: float, inertia_error_pct: float
                       ) -> str | None:
    """The simulator's airframe TOML with the mass and inertia errors, or None if both are 0:
    the autopilot keeps the nominal file (its model), the plant differs."""
    if not mass_error_pct and not inertia_error_pct:
        return None
    doc = airframe_doc(airframe)
    body = doc["body"]
    body["mass_kg"] = body["mass_kg"] * (1 + mass_error_pct / 100)
    for axis in ("xx", "yy", "zz"):
        body[f"inertia_{axis}_kgm2"] = body[f"inertia_{axis}_kgm2"] * (1 + inertia_error_pct / 100)
    doc["name"] = f"{doc['name']}_m{mass_error_pct:+g}_j{inertia_error_pct:+g}"
    text = airframe_toml(doc)
    parse_airframe(tomllib.loads(text), doc["name"])     # still a valid airframe
    return text


def expand(camp: Campaign) -> list[dict]:
    """One spec per run: everything a worker needs, as plain values."""
    specs = []
    airframe_text = None
    if os.path.exists(camp.airframe):
        with open(camp.airframe, encoding="utf-8") as f:
            airframe_text = f.read()
    names = sorted(set(camp.factors) | {k for r in camp.extra_runs for k in r if k != "inject"})
    noise_defaults = {n: s.default for n, s in sim_param_specs().items() if n in NOISE_PARAMS}
    for k, (values, seed) in enumerate(design_points(camp)):
        inject = values.pop("inject", None)
        full = {**NOMINAL, **values}
        params = dict(camp.params)
        sim_params = {"SIM_TRUTH_RATE": TRUTH_RATE_HZ, **camp.sim_params}
        scale = full["noise_scale"]
        if scale != 1.0:
            sim_params.update({n: d * scale for n, d in noise_defaults.items()})
        speed, frm = full["wind_speed_mps"], math.radians(full["wind_from_deg"])
        if speed:
            sim_params["SIM_WIND_N"] = -speed * math.cos(frm)     # blowing towards
            sim_params["SIM_WIND_E"] = -speed * math.sin(frm)
        if full["turbulence_mps"]:
            sim_params["SIM_WIND_TURB"] = full["turbulence_mps"]
        for name, value in full.items():
            if name.startswith("params."):
                params[name.removeprefix("params.")] = value
            elif name.startswith("sim_params."):
                sim_params[name.removeprefix("sim_params.")] = value
        fault = full["motor_fault"]
        late_fault = None
        if isinstance(fault, dict):
            if fault["at_s"] > 0:
                late_fault = dict(fault)
            else:
                sim_params[f"SIM_MOT{fault['motor']}_EFF"] = fault["efficiency"]
        mission = full["mission"]
        mission_path, mission_text = camp.missions[mission]
        factors = {n: full.get(n, "default") for n in names}
        specs.append({
            "run": k, "id": f"r{k:04d}", "campaign": camp.name, "seed": seed,
            "factors": factors,
            "labels": {n: factor_label(n, v) for n, v in factors.items()},
            "mission": mission, "mission_name": os.path.basename(mission_path),
            "mission_text": mission_text,
            "controller": full["controller"], "qs_ctrl": CONTROLLERS[full["controller"]],
            "airframe": None if airframe_text else camp.airframe,
            "airframe_text": airframe_text,
            "sim_airframe_text": simulated_airframe(camp.airframe, full["mass_error_pct"],
                                                    full["inertia_error_pct"]),
            "params": params, "sim_params": sim_params, "late_motor_fault": late_fault,
            "speed": camp.speed, "timeout_s": camp.timeout_s,
            "first_instance": camp.first_instance, "instances": camp.instances,
            "pin_cpu": camp.pin_cpus,
            "inject": inject,
        })
    return specs
