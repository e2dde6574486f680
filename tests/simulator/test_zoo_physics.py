"""Every bundled airframe in the simulator: it rests stably on its feet, hovers at the command
``hover_command`` states, lifts off at full command, and ``python -m simulator --airframe NAME``
loads it by name."""
from __future__ import annotations

import numpy as np
import pytest

from quadsitl.airframe import GRAVITY_MPS2, available_airframes, hover_command, load_airframe
from simulator.dynamics import IU_CMD, IU_EFF, IX_RATE, IX_ROTOR, IX_VEL, Stepper, resting_state
from tests.conftest import free_instance
from tests.stack import simulator_args

ZOO = available_airframes()


@pytest.fixture(scope="module", params=ZOO)
def frame(request):
    af = load_airframe(request.param)
    return af, Stepper(af, 0.004, 4)


def test_the_zoo_is_there():
    assert {"quad_x_250", "quad_x_450", "quad_x_500", "quad_x_heavy", "quad_x_linear"} <= set(ZOO)


def test_frame_rests_on_its_feet_at_the_static_deflection(frame):
    af, s = frame
    s.x[:] = resting_state(af)
    s.u[:] = 0.0
    s.u[IU_EFF] = 1.0
    z0 = s.x[2]
    for _ in range(1250):   # 5 s, motors off
        s.step()
    assert s.x[2] == pytest.approx(z0, abs=1e-6)
    np.testing.assert_allclose(s.x[IX_VEL], 0.0, atol=1e-6)
    np.testing.assert_allclose(s.specific_force_frd, [0.0, 0.0, -GRAVITY_MPS2], atol=1e-5)
    deflection_m = af.body.mass_kg * GRAVITY_MPS2 / (4 * af.contact.stiffness_npm)
    assert s.penetration_m == pytest.approx(deflection_m, abs=1e-6)
    assert 0.001 < s.penetration_m < 0.006     # a few millimetres


def test_frame_dropped_from_half_a_metre_settles_without_sinking(frame):
    af, s = frame
    s.x[:] = resting_state(af)
    s.x[2] -= 0.5
    s.u[:] = 0.0
    s.u[IU_EFF] = 1.0
    deepest = 0.0
    for _ in range(1000):
        s.step()
        deepest = max(deepest, s.penetration_m)
        assert np.all(np.isfinite(s.x))
    assert deepest < 0.05
    assert s.x[2] == pytest.approx(resting_state(af)[2], abs=1e-3)
    np.testing.assert_allclose(s.x[IX_VEL], 0.0, atol=1e-3)
    np.testing.assert_allclose(s.x[IX_RATE], 0.0, atol=1e-3)


def test_frame_hovers_at_its_hover_command(frame):
    """Aloft, at rest, rotors spun up at hover_command: 2 s later still at rest (no drift
    beyond a millimetre), the IMU reading −g."""
    af, s = frame
    c = hover_command(af)
    f = af.rotor.thrust_model_factor
    s.x[:] = 0.0
    s.x[2], s.x[6] = -20.0, 1.0
    s.x[IX_ROTOR] = af.rotor.max_speed_radps * np.sqrt(f * c * c + (1 - f) * c)
    s.u[:] = 0.0
    s.u[IU_CMD], s.u[IU_EFF] = c, 1.0
    for _ in range(500):
        s.step()
    assert s.x[2] == pytest.approx(-20.0, abs=1e-3)
    np.testing.assert_allclose(s.x[IX_VEL], 0.0, atol=1e-3)
    np.testing.assert_allclose(s.specific_force_frd, [0.0, 0.0, -GRAVITY_MPS2], atol=1e-6)
    # 2 % more command climbs, 2 % less sinks: the hover command is a sharp equilibrium
    for k, sign in ((1.02, -1.0), (0.98, 1.0)):
        s.x[2], s.x[IX_VEL] = -20.0, 0.0
        s.u[IU_CMD] = c * k
        for _ in range(250):
            s.step()
        assert sign * s.x[5] > 0.01


def test_frame_lifts_off_at_full_command(frame):
    af, s = frame
    s.x[:] = resting_state(af)
    s.u[:] = 0.0
    s.u[IU_EFF], s.u[IU_CMD] = 1.0, 1.0
    for _ in range(250):   # 1 s
        s.step()
    # climb ≈ ½·(T/W − 1)·g·t² less drag and spin-up
    expected = 0.5 * (af.thrust_to_weight - 1.0) * GRAVITY_MPS2
    assert -s.x[2] > 0.4 * expected
    assert np.all(np.abs(s.x[IX_RATE]) < 1e-6)   # symmetric: no rotation


@pytest.mark.integration
@pytest.mark.parametrize("name", ZOO)
def test_simulator_cli_loads_the_frame_by_name(spawn, name):
    proc = spawn(*simulator_args(free_instance(), "--duration", "0", speed=None, quiet=False,
                                 airframe=name))
    proc.popen.wait(timeout=120)
    rc, out = proc.stop()
    assert rc == 0, out
    assert f"simulator: airframe {name}," in out


@pytest.mark.integration
def test_simulator_cli_loads_a_frame_file_by_path(spawn, tmp_path):
    from importlib import resources
    path = tmp_path / "my_linear.toml"
    path.write_text(resources.files("quadsitl.airframes").joinpath("quad_x_linear.toml")
                    .read_text())
    proc = spawn(*simulator_args(free_instance(), "--duration", "0", speed=None, quiet=False,
                                 airframe=str(path)))
    proc.popen.wait(timeout=120)
    rc, out = proc.stop()
    assert rc == 0, out
    assert "simulator: airframe quad_x_linear," in out
