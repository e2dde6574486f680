"""PX4-structured cascaded PID and control allocation: pure laws, time passed in, SI units.

position_control → attitude_control → rate_control → mixer, composed by cascade.CascadedPid.

The source papers' controllers (issue #5) are exported lazily, so importing this package does not
import casadi: incremental_pid.IncrementalPid, dmc.Dmc, composite.CompositeCascade (the
predictive-PID paper's composite), nmpc.NmpcCascade (the NMPC chapter's NMPC with its PID watchdog).
"""
from .attitude_control import AttitudeControl, AttitudeControlParams, AttitudeControlStatus
from .cascade import (CascadedPid, CascadeGains, CascadeParams, CascadeStatus,
                      TrajectorySetpoint, VehicleState)
from .mixer import Mixer, MixerParams, MixerStatus, effectiveness_matrix
from .position_control import (PositionControl, PositionControlParams, PositionControlStatus,
                               bodyz_to_attitude, constrain_xy, hover_thrust_normalized,
                               thrust_to_attitude)
from .rate_control import RateControl, RateControlParams, RateControlStatus

# QS_CTRL's values, in order (registry.py builds them; the launcher names them).
CONTROLLER_NAMES = ("pid", "composite", "nmpc")
# One interface for them all: ``reset()``, ``update(state, setpoint, dt_s, landed, armed)``
# and ``status()``; the status every update returns has at least these fields (NaN where a
# controller has no such value: the NMPC's torque, the PID's solve time).
CONTROLLER_FIELDS = ("motor_cmd", "armed", "landed", "thrust_sp_n", "torque_sp_frd_nm",
                     "solved", "solve_time_s")

__all__ = [
    "CONTROLLER_NAMES", "CONTROLLER_FIELDS",
    "AttitudeControl", "AttitudeControlParams", "AttitudeControlStatus",
    "CascadedPid", "CascadeGains", "CascadeParams", "CascadeStatus", "TrajectorySetpoint",
    "VehicleState", "Mixer", "MixerParams", "MixerStatus", "effectiveness_matrix",
    "PositionControl", "PositionControlParams", "PositionControlStatus", "bodyz_to_attitude",
    "constrain_xy", "hover_thrust_normalized", "thrust_to_attitude", "RateControl",
    "RateControlParams", "RateControlStatus",
    # issue #5, lazily imported
    "ChannelModel", "LinearChannelPlant", "IncrementalPid", "IncrementalPidParams",
    "IncrementalPidStatus", "Dmc", "DmcParams", "DmcStatus", "CompositeParams",
    "CompositePidMpc", "CompositeStatus", "SwitchRule", "CompositeAttitudeAltitude",
    "CompositeCascade", "CompositeCascadeStatus", "NmpcParams", "NmpcSolver", "NmpcResult",
    "NmpcCascade", "NmpcCascadeStatus",
]

_LAZY = {
    "ChannelModel": "channel_models", "LinearChannelPlant": "channel_models",
    "IncrementalPid": "incremental_pid", "IncrementalPidParams": "incremental_pid",
    "IncrementalPidStatus": "incremental_pid",
    "Dmc": "dmc", "DmcParams": "dmc", "DmcStatus": "dmc",
    "CompositeParams": "composite", "CompositePidMpc": "composite",
    "CompositeStatus": "composite", "SwitchRule": "composite",
    "CompositeAttitudeAltitude": "composite", "CompositeCascade": "composite",
    "CompositeCascadeStatus": "composite",
    "NmpcParams": "nmpc", "NmpcSolver": "nmpc", "NmpcResult": "nmpc", "NmpcCascade": "nmpc",
    "NmpcCascadeStatus": "nmpc",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
