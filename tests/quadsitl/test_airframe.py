"""Airframe files: the bundled default is plausible; malformed files fail with a clear error."""
from __future__ import annotations

import tomllib
from importlib import resources

import pytest

from quadsitl.airframe import AirframeError, available_airframes, load_airframe, parse_airframe


def default_doc() -> dict:
    return tomllib.loads(resources.files("quadsitl.airframes").joinpath("quad_x_450.toml")
                         .read_text())


def test_default_airframe_is_a_plausible_450mm_quad():
    af = load_airframe()
    assert af.name == "quad_x_450" and "quad_x_450" in available_airframes()
    assert 1.2 <= af.body.mass_kg <= 1.8
    arm = (af.rotors[0].x_m ** 2 + af.rotors[0].y_m ** 2) ** 0.5
    assert 0.44 <= 2 * arm <= 0.51  # 450–500 mm class: the motor-to-motor diagonal
    assert af.thrust_to_weight == pytest.approx(2.0, abs=0.1)
    assert 0.01 < af.rotor.drag_coeff_nmprs2 / af.rotor.thrust_coeff_nprs2 < 0.03


def test_default_airframe_has_px4_quad_x_motor_order():
    af = load_airframe()
    layout = [(r.x_m > 0, r.y_m > 0, r.spin) for r in af.rotors]
    assert layout == [(True, True, "ccw"), (False, False, "ccw"),
                      (True, False, "cw"), (False, True, "cw")]


def test_unknown_key_is_an_error_naming_it():
    doc = default_doc()
    doc["body"]["mass_lb"] = 3.3
    with pytest.raises(AirframeError, match="body: unknown key.*mass_lb"):
        parse_airframe(doc)


def test_unknown_top_level_key_is_an_error():
    doc = default_doc()
    doc["wings"] = {}
    with pytest.raises(AirframeError, match="unknown key.*wings"):
        parse_airframe(doc)


def test_missing_key_is_an_error_naming_it():
    doc = default_doc()
    del doc["rotor"]["time_constant_s"]
    with pytest.raises(AirframeError, match="missing key.*time_constant_s"):
        parse_airframe(doc)


@pytest.mark.parametrize("value", [-1.5, 0.0, "heavy", float("nan"), True])
def test_bad_mass_is_rejected(value):
    doc = default_doc()
    doc["body"]["mass_kg"] = value
    with pytest.raises(AirframeError, match="mass_kg"):
        parse_airframe(doc)


def test_rotor_spins_must_balance():
    doc = default_doc()
    doc["rotors"][2]["spin"] = "ccw"
    with pytest.raises(AirframeError, match="two ccw and two cw"):
        parse_airframe(doc)


def test_unknown_airframe_name_lists_the_bundled_ones():
    with pytest.raises(AirframeError, match="quad_x_450"):
        load_airframe("no_such_frame")


def test_malformed_toml_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(AirframeError, match="bad.toml"):
        load_airframe(str(bad))


def test_airframe_file_by_path_loads(tmp_path):
    path = tmp_path / "copy.toml"
    path.write_text(resources.files("quadsitl.airframes").joinpath("quad_x_450.toml").read_text())
    assert load_airframe(str(path)).body.mass_kg == load_airframe().body.mass_kg
