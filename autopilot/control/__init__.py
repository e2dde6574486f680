"""PX4-structured cascaded PID and control allocation: pure laws, time passed in, SI units.

position_control → attitude_control → rate_control → mixer, composed by cascade.CascadedPid.
"""
from .attitude_control import AttitudeControl, AttitudeControlParams, AttitudeControlStatus
from .cascade import (CascadedPid, CascadeGains, CascadeParams, CascadeStatus,
                      TrajectorySetpoint, VehicleState)
from .mixer import Mixer, MixerParams, MixerStatus, effectiveness_matrix
from .position_control import (PositionControl, PositionControlParams, PositionControlStatus,
                               bodyz_to_attitude, constrain_xy, hover_thrust_normalized,
                               thrust_to_attitude)
from .rate_control import RateControl, RateControlParams, RateControlStatus

__all__ = [
    "AttitudeControl", "AttitudeControlParams", "AttitudeControlStatus",
    "CascadedPid", "CascadeGains", "CascadeParams", "CascadeStatus", "TrajectorySetpoint",
    "VehicleState", "Mixer", "MixerParams", "MixerStatus", "effectiveness_matrix",
    "PositionControl", "PositionControlParams", "PositionControlStatus", "bodyz_to_attitude",
    "constrain_xy", "hover_thrust_normalized", "thrust_to_attitude", "RateControl",
    "RateControlParams", "RateControlStatus",
]
