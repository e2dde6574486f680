"""Airframe description: one TOML file per airframe, loaded strictly into frozen dataclasses.

Both processes read the same file: the simulator for the physics, the autopilot for the mixer
geometry and the model-based controllers, as PX4 reads its airframe's CA_ROTOR parameters.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import MISSING, dataclass, field, fields
from importlib import resources
from pathlib import Path

GRAVITY_MPS2 = 9.80665


class AirframeError(ValueError):
    """An airframe file is missing, malformed, or holds an unknown or out-of-range field."""


@dataclass(frozen=True)
class Body:
    mass_kg: float
    inertia_xx_kgm2: float
    inertia_yy_kgm2: float
    inertia_zz_kgm2: float
    drag_x_nspm: float
    drag_y_nspm: float
    drag_z_nspm: float
    angular_drag_nmsprad: float


@dataclass(frozen=True)
class Rotor:
    thrust_coeff_nprs2: float
    drag_coeff_nmprs2: float
    inertia_kgm2: float
    time_constant_s: float
    max_speed_radps: float
    # PX4's THR_MDL_FAC: static thrust / max = f·c² + (1−f)·c for command c. 1: rotor speed
    # linear in the command (thrust quadratic), 0: thrust linear in the command. Optional.
    thrust_model_factor: float = field(default=1.0, metadata={"optional": True})


@dataclass(frozen=True)
class RotorPlacement:
    x_m: float
    y_m: float
    spin: str  # "ccw" or "cw", seen from above

    @property
    def spin_sign(self) -> float:
        """+1 for CCW rotors, whose drag reaction yaws the body positive (clockwise from above)."""
        return 1.0 if self.spin == "ccw" else -1.0


@dataclass(frozen=True)
class Contact:
    foot_x_m: float
    foot_y_m: float
    foot_z_m: float
    stiffness_npm: float
    damping_nspm: float
    friction_coeff: float
    tangential_damping_nspm: float


@dataclass(frozen=True)
class Battery:
    cells: int
    capacity_mah: float
    internal_resistance_ohm: float
    avionics_current_a: float
    propulsion_efficiency: float


@dataclass(frozen=True)
class Airframe:
    name: str
    description: str
    body: Body
    rotor: Rotor
    rotors: tuple[RotorPlacement, ...]
    contact: Contact
    battery: Battery

    @property
    def max_rotor_thrust_n(self) -> float:
        return self.rotor.thrust_coeff_nprs2 * self.rotor.max_speed_radps ** 2

    @property
    def hover_speed_radps(self) -> float:
        """ω_hover from m·g = n·b·ω²."""
        return math.sqrt(self.body.mass_kg * GRAVITY_MPS2
                         / (len(self.rotors) * self.rotor.thrust_coeff_nprs2))

    @property
    def thrust_to_weight(self) -> float:
        return len(self.rotors) * self.max_rotor_thrust_n / (self.body.mass_kg * GRAVITY_MPS2)

    @property
    def inertia_diag_kgm2(self) -> tuple[float, float, float]:
        b = self.body
        return (b.inertia_xx_kgm2, b.inertia_yy_kgm2, b.inertia_zz_kgm2)


def thrust_fraction(cmd: float, factor: float) -> float:
    """Static thrust over its maximum at motor command ``cmd`` in [0, 1] (PX4's thrust model,
    THR_MDL_FAC = ``factor``): f·c² + (1−f)·c."""
    return factor * cmd * cmd + (1.0 - factor) * cmd


def command_for_thrust_fraction(frac: float, factor: float) -> float:
    """The command c in [0, 1] with ``thrust_fraction(c, factor) == frac`` (clipped to [0, 1]).

    The root of f·c² + (1−f)·c − t = 0 written as 2t / ((1−f) + sqrt((1−f)² + 4·f·t)), which
    has no cancellation for small f (the textbook form divides by 2f); f = 1 is sqrt(t), f = 0 t.
    """
    if not frac > 0.0:
        return 0.0
    if frac >= 1.0:
        return 1.0
    if factor == 1.0:
        return math.sqrt(frac)
    a = 1.0 - factor
    return 2.0 * frac / (a + math.sqrt(a * a + 4.0 * factor * frac))


def hover_command(airframe: "Airframe") -> float:
    """Motor command at which the rotors' total static thrust is m·g (level hover, no wind,
    rotors at their steady speed): the root of the thrust model at m·g / (n·T_max).

    AirframeError if the rotors cannot lift the vehicle (thrust-to-weight ≤ 1).
    """
    frac = airframe.body.mass_kg * GRAVITY_MPS2 / (len(airframe.rotors)
                                                    * airframe.max_rotor_thrust_n)
    if not frac < 1.0:
        raise AirframeError(f"{airframe.name}: thrust-to-weight {1.0 / frac:.3f} cannot hover")
    return command_for_thrust_fraction(frac, airframe.rotor.thrust_model_factor)


def _optional(f) -> bool:
    """A field the file may leave out: declared with a default and ``optional`` metadata."""
    return bool(f.metadata.get("optional")) and f.default is not MISSING


def _build(cls, table: object, where: str):
    if not isinstance(table, dict):
        raise AirframeError(f"{where}: expected a table")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(table) - names)
    if unknown:
        raise AirframeError(f"{where}: unknown key(s) {', '.join(unknown)}")
    missing = sorted(names - set(table) - {f.name for f in fields(cls) if _optional(f)})
    if missing:
        raise AirframeError(f"{where}: missing key(s) {', '.join(missing)}")
    values = {}
    for f in fields(cls):
        if f.name not in table:
            continue   # optional: the dataclass default
        v = table[f.name]
        if f.type in ("float", float):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise AirframeError(f"{where}.{f.name}: expected a finite number, got {v!r}")
            v = float(v)
        elif f.type in ("int", int):
            if isinstance(v, bool) or not isinstance(v, int):
                raise AirframeError(f"{where}.{f.name}: expected an integer, got {v!r}")
        elif f.type in ("str", str) and not isinstance(v, str):
            raise AirframeError(f"{where}.{f.name}: expected a string, got {v!r}")
        values[f.name] = v
    return cls(**values)


def _check_positive(obj, where: str, allow_zero: tuple[str, ...] = ()) -> None:
    for f in fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if v < 0 or (v == 0 and f.name not in allow_zero):
                raise AirframeError(f"{where}.{f.name}: must be positive, got {v!r}")


def parse_airframe(doc: dict, where: str = "airframe") -> Airframe:
    top = {"name", "description", "body", "rotor", "rotors", "contact", "battery"}
    unknown = sorted(set(doc) - top)
    if unknown:
        raise AirframeError(f"{where}: unknown key(s) {', '.join(unknown)}")
    missing = sorted(top - set(doc))
    if missing:
        raise AirframeError(f"{where}: missing key(s) {', '.join(missing)}")
    if not isinstance(doc["name"], str) or not isinstance(doc["description"], str):
        raise AirframeError(f"{where}: name and description must be strings")
    body = _build(Body, doc["body"], f"{where}: body")
    rotor = _build(Rotor, doc["rotor"], f"{where}: rotor")
    contact = _build(Contact, doc["contact"], f"{where}: contact")
    battery = _build(Battery, doc["battery"], f"{where}: battery")
    if not 0.0 <= rotor.thrust_model_factor <= 1.0:
        raise AirframeError(f"{where}: rotor.thrust_model_factor must be in [0, 1], "
                            f"got {rotor.thrust_model_factor!r}")
    _check_positive(body, f"{where}: body", allow_zero=("angular_drag_nmsprad", "drag_x_nspm",
                                                        "drag_y_nspm", "drag_z_nspm"))
    _check_positive(rotor, f"{where}: rotor", allow_zero=("inertia_kgm2", "thrust_model_factor"))
    _check_positive(contact, f"{where}: contact")
    _check_positive(battery, f"{where}: battery")
    if battery.propulsion_efficiency > 1.0:
        raise AirframeError(f"{where}: battery.propulsion_efficiency must be ≤ 1")
    rotor_tables = doc["rotors"]
    if not isinstance(rotor_tables, list) or len(rotor_tables) != 4:
        raise AirframeError(f"{where}: rotors must list exactly 4 rotors (quad-X)")
    rotors = tuple(_build(RotorPlacement, t, f"{where}: rotors[{i}]")
                   for i, t in enumerate(rotor_tables))
    for i, r in enumerate(rotors):
        if r.spin not in ("ccw", "cw"):
            raise AirframeError(f"{where}: rotors[{i}].spin must be 'ccw' or 'cw', got {r.spin!r}")
    if sum(r.spin_sign for r in rotors) != 0:
        raise AirframeError(f"{where}: rotors must be two ccw and two cw")
    return Airframe(doc["name"], doc["description"], body, rotor, rotors, contact, battery)


DEFAULT_AIRFRAME = "quad_x_450"


def available_airframes() -> list[str]:
    return sorted(p.name.removesuffix(".toml")
                  for p in resources.files("quadsitl.airframes").iterdir()
                  if p.name.endswith(".toml"))


def load_airframe(name_or_path: str = DEFAULT_AIRFRAME) -> Airframe:
    """Load a bundled airframe by name, or any airframe TOML file by path."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        try:
            text = path.read_text()
        except OSError as exc:
            raise AirframeError(f"{path}: cannot read: {exc}") from exc
        where = str(path)
    else:
        res = resources.files("quadsitl.airframes").joinpath(f"{name_or_path}.toml")
        if not res.is_file():
            raise AirframeError(f"unknown airframe {name_or_path!r}; "
                                f"bundled: {', '.join(available_airframes())}")
        text = res.read_text()
        where = f"{name_or_path}.toml"
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise AirframeError(f"{where}: {exc}") from exc
    return parse_airframe(doc, where)
