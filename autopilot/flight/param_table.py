"""The autopilot's one parameter table: each group's dataclass (its fields carry default,
bounds, unit, meaning and PX4 name) under the group's name.

``build_param_store(cascade)`` is the store a vehicle flies from; ``default_param_store``
builds it for an airframe without building a vehicle (campaign files are checked against
it)."""
from __future__ import annotations

from autopilot.flight.calibration import GyroCalParams
from autopilot.control.attitude_control import AttitudeControlParams
from autopilot.control.cascade import CascadedPid, CascadeParams
from autopilot.control.composite import CompositeParams
from autopilot.control.dmc import DmcParams
from autopilot.control.hover_thrust_estimator import HoverThrustEstimatorParams
from autopilot.control.mixer import MixerParams
from autopilot.control.nmpc import NmpcParams
from autopilot.control.oscillation_guard import OscillationGuardParams
from autopilot.control.position_control import PositionControlParams
from autopilot.control.rate_control import RateControlParams
from autopilot.control.registry import ControllerSelectParams
from autopilot.estimator import EkfParams
from autopilot.flight.failsafe import FailsafeParams
from autopilot.flight.manual_control import ManualControlParams
from autopilot.flight.offboard import OffboardParams
from autopilot.flight.vehicle_params import (CommanderParams, LandDetectorParams, NavigationParams,
                                      TelemetryParams)
from quadsitl.airframe import load_airframe
from quadsitl.paramspec import ParamStore
from quadsitl.signing import SigningParams

PARAM_GROUPS: dict[str, type] = {
    "nav": NavigationParams, "commander": CommanderParams, "land": LandDetectorParams,
    "ekf": EkfParams, "pos": PositionControlParams, "att": AttitudeControlParams,
    "rate": RateControlParams, "mixer": MixerParams, "cascade": CascadeParams,
    "cal": GyroCalParams, "ctrl": ControllerSelectParams, "composite": CompositeParams,
    "dmc": DmcParams, "nmpc": NmpcParams, "offboard": OffboardParams,
    "manual": ManualControlParams, "failsafe": FailsafeParams, "signing": SigningParams,
    "tlm": TelemetryParams, "hte": HoverThrustEstimatorParams, "osc": OscillationGuardParams,
}


def build_param_store(cascade: CascadedPid) -> ParamStore:
    """Every group at its default; the cascade's groups start from the cascade's own values,
    which it derives from the airframe (the hover thrust, say)."""
    store = ParamStore(PARAM_GROUPS)
    c = cascade
    store.pos = c.position.params
    store.att, store.rate = c.attitude.params, c.rate.params
    store.mixer, store.cascade = c.mixer.params, c.params
    return store


def default_param_store(airframe: str) -> ParamStore:
    """The store a vehicle of ``airframe`` (a bundled name or a TOML path) starts from."""
    return build_param_store(CascadedPid(load_airframe(airframe)))
