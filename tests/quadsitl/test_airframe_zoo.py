"""The airframe zoo: every bundled file parses into a physically sensible quad-X; the thrust-curve
key (PX4's THR_MDL_FAC model) is optional, bounded and inverted by ``hover_command``."""
from __future__ import annotations

import math
import re
import tomllib
from importlib import resources

import pytest

from quadsitl.airframe import (GRAVITY_MPS2, AirframeError, available_airframes,
                               command_for_thrust_fraction, hover_command, load_airframe,
                               parse_airframe, thrust_fraction)

ZOO = ("quad_x_250", "quad_x_450", "quad_x_500", "quad_x_heavy", "quad_x_linear")


def doc_of(name: str) -> dict:
    return tomllib.loads(resources.files("quadsitl.airframes").joinpath(f"{name}.toml")
                         .read_text())


def test_every_zoo_frame_is_bundled_and_parses():
    assert set(ZOO) <= set(available_airframes())
    for name in available_airframes():
        af = load_airframe(name)
        assert af.name == name


@pytest.mark.parametrize("name", ZOO)
def test_zoo_frame_is_physically_sensible(name):
    af = load_airframe(name)
    r = af.rotor
    layout = [(p.x_m > 0, p.y_m > 0, p.spin) for p in af.rotors]
    assert layout == [(True, True, "ccw"), (False, False, "ccw"),
                      (True, False, "cw"), (False, True, "cw")]         # PX4 quad-X
    assert len({(abs(p.x_m), abs(p.y_m)) for p in af.rotors}) == 1     # symmetric X
    assert 0.010 <= r.drag_coeff_nmprs2 / r.thrust_coeff_nprs2 <= 0.020
    assert 0.02 <= r.time_constant_s <= 0.06
    assert 0.0 < r.inertia_kgm2 < 1e-3
    assert 0.0 <= r.thrust_model_factor <= 1.0
    b = af.body
    assert b.inertia_zz_kgm2 > max(b.inertia_xx_kgm2, b.inertia_yy_kgm2)
    # The feet carry the weight, compressing a few millimetres, and are damped (ζ 0.5–1).
    c = af.contact
    deflection_m = b.mass_kg * GRAVITY_MPS2 / (4 * c.stiffness_npm)
    assert 0.001 <= deflection_m <= 0.006
    zeta = c.damping_nspm / (2 * math.sqrt(c.stiffness_npm * b.mass_kg / 4))
    assert 0.5 <= zeta <= 1.0
    assert c.foot_z_m > deflection_m
    assert 2 <= af.battery.cells <= 6
    assert 1.0 < af.thrust_to_weight


@pytest.mark.parametrize("name, lo_kg, hi_kg, tw_lo, tw_hi", [
    ("quad_x_250", 0.6, 0.8, 3.5, 8.0),
    ("quad_x_500", 1.9, 2.1, 1.9, 2.1),
    ("quad_x_heavy", 3.8, 4.2, 1.5, 1.7),
    ("quad_x_linear", 0.7, 0.9, 1.8, 2.6),
])
def test_zoo_frame_mass_and_thrust_to_weight(name, lo_kg, hi_kg, tw_lo, tw_hi):
    af = load_airframe(name)
    assert lo_kg <= af.body.mass_kg <= hi_kg
    assert tw_lo <= af.thrust_to_weight <= tw_hi


def test_the_linear_frame_has_thrust_linear_in_command_and_the_others_quadratic():
    assert load_airframe("quad_x_linear").rotor.thrust_model_factor == 0.0
    for name in ("quad_x_250", "quad_x_450", "quad_x_500", "quad_x_heavy"):
        assert load_airframe(name).rotor.thrust_model_factor == 1.0


# Hand-worked: fraction t = m·g / (4·b·ω_max²); quadratic c = sqrt(t), linear c = t.
@pytest.mark.parametrize("name, command", [
    # 1.5·9.80665 / (4·9.08e-6·900²) = 14.709975 / 29.4192 = 0.500013 → sqrt = 0.707116
    ("quad_x_450", 0.707116),
    # 0.7·9.80665 / (4·1.0e-6·2750²) = 6.864655 / 30.25 = 0.226931 → sqrt = 0.476373
    ("quad_x_250", 0.476373),
    # 2.0·9.80665 / (4·1.0e-5·990²) = 19.6133 / 39.204 = 0.500288 → sqrt = 0.707311
    ("quad_x_500", 0.707311),
    # 4.0·9.80665 / (4·5.8e-5·520²) = 39.2266 / 62.7328 = 0.625297 → sqrt = 0.790757
    ("quad_x_heavy", 0.790757),
    # 0.8·9.80665 / (4·3.0e-6·1205²) = 7.84532 / 17.4243 = 0.450250 → linear: 0.450250
    ("quad_x_linear", 0.450250),
])
def test_hover_command_hand_worked(name, command):
    assert hover_command(load_airframe(name)) == pytest.approx(command, abs=2e-6)


@pytest.mark.parametrize("name", ZOO)
def test_the_file_header_states_the_true_hover_command(name):
    text = resources.files("quadsitl.airframes").joinpath(f"{name}.toml").read_text()
    if name == "quad_x_450":
        return   # the default file predates the zoo; its hover command is 0.7071 (above)
    m = re.search(r"True hover command[^:]*:[^:]*:\s*([0-9.]+)", text)
    assert m, "no 'True hover command ...: value' line in the header"
    assert float(m.group(1)) == pytest.approx(hover_command(load_airframe(name)), abs=5e-5)


def test_hover_command_is_where_the_thrust_model_gives_the_weight():
    for name in ZOO:
        af = load_airframe(name)
        c = hover_command(af)
        total = 4 * af.max_rotor_thrust_n * thrust_fraction(c, af.rotor.thrust_model_factor)
        assert total == pytest.approx(af.body.mass_kg * GRAVITY_MPS2, rel=1e-12)


def test_hover_command_for_an_intermediate_factor_hand_worked():
    # f = 0.5, t = 0.5: 0.5·c² + 0.5·c = 0.5 → c² + c − 1 = 0 → c = (√5 − 1)/2 = 0.618034
    af = load_airframe("quad_x_450")
    doc = doc_of("quad_x_450")
    doc["rotor"]["thrust_model_factor"] = 0.5
    half = parse_airframe(doc)
    assert half.max_rotor_thrust_n == af.max_rotor_thrust_n
    t = half.body.mass_kg * GRAVITY_MPS2 / (4 * half.max_rotor_thrust_n)   # 0.500013
    assert hover_command(half) == pytest.approx(command_for_thrust_fraction(t, 0.5), rel=1e-15)
    assert command_for_thrust_fraction(0.5, 0.5) == pytest.approx((math.sqrt(5) - 1) / 2,
                                                                  rel=1e-15)


@pytest.mark.parametrize("f", [0.0, 1e-9, 0.05, 0.3, 0.5, 0.9, 1.0 - 1e-9, 1.0])
def test_command_for_thrust_fraction_inverts_the_model(f):
    for c in (0.0, 1e-6, 0.01, 0.2, 0.5, 0.77, 0.999, 1.0):
        assert command_for_thrust_fraction(thrust_fraction(c, f), f) == pytest.approx(
            c, rel=1e-12, abs=1e-15)
    assert command_for_thrust_fraction(-0.1, f) == 0.0
    assert command_for_thrust_fraction(1.5, f) == 1.0
    assert command_for_thrust_fraction(float("nan"), f) == 0.0


def test_command_for_thrust_fraction_at_the_ends_of_the_factor():
    assert command_for_thrust_fraction(0.25, 1.0) == 0.5          # sqrt, exactly
    assert command_for_thrust_fraction(0.25, 0.0) == 0.25         # linear, exactly
    assert thrust_fraction(0.5, 1.0) == 0.25 and thrust_fraction(0.5, 0.0) == 0.5


def test_hover_command_of_a_frame_that_cannot_lift_is_an_error():
    doc = doc_of("quad_x_450")
    doc["body"]["mass_kg"] = 3.5   # thrust-to-weight 0.86
    with pytest.raises(AirframeError, match="cannot hover"):
        hover_command(parse_airframe(doc))


# -- the thrust_model_factor key ----------------------------------------------------------------

def test_thrust_model_factor_is_optional_with_default_one():
    doc = doc_of("quad_x_450")
    assert "thrust_model_factor" not in doc["rotor"]      # the default file leaves it out
    assert parse_airframe(doc).rotor.thrust_model_factor == 1.0
    doc["rotor"]["thrust_model_factor"] = 1.0
    assert parse_airframe(doc) == parse_airframe(doc_of("quad_x_450"))


@pytest.mark.parametrize("value", [-0.01, 1.01, 2.0, -1.0])
def test_thrust_model_factor_outside_zero_one_is_an_error(value):
    doc = doc_of("quad_x_450")
    doc["rotor"]["thrust_model_factor"] = value
    with pytest.raises(AirframeError, match=r"thrust_model_factor must be in \[0, 1\]"):
        parse_airframe(doc)


@pytest.mark.parametrize("value", ["quadratic", float("nan"), float("inf"), True])
def test_thrust_model_factor_not_a_finite_number_is_an_error(value):
    doc = doc_of("quad_x_450")
    doc["rotor"]["thrust_model_factor"] = value
    with pytest.raises(AirframeError, match="thrust_model_factor"):
        parse_airframe(doc)


@pytest.mark.parametrize("value", [0, 1, 0.0, 0.35])
def test_thrust_model_factor_in_range_is_accepted(value):
    doc = doc_of("quad_x_450")
    doc["rotor"]["thrust_model_factor"] = value
    assert parse_airframe(doc).rotor.thrust_model_factor == float(value)


def test_an_unknown_rotor_key_is_still_an_error():
    doc = doc_of("quad_x_linear")
    doc["rotor"]["thrust_model_exponent"] = 2.0
    with pytest.raises(AirframeError, match="rotor: unknown key.*thrust_model_exponent"):
        parse_airframe(doc)


def test_other_rotor_keys_are_still_required():
    doc = doc_of("quad_x_linear")
    del doc["rotor"]["max_speed_radps"]
    with pytest.raises(AirframeError, match="missing key.*max_speed_radps"):
        parse_airframe(doc)
    doc = doc_of("quad_x_linear")
    del doc["rotor"]["thrust_model_factor"]          # optional: this one may go
    assert parse_airframe(doc).rotor.thrust_model_factor == 1.0
