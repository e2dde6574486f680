"""Layout of the filter state.

Nominal state: attitude quaternion q (body FRD → NED) plus a flat array ``lin`` of everything
that is corrected by plain addition: [vel_ned (3), pos_ned (3), gyro_bias_frd (3),
accel_bias_frd (3), baro_bias (1)].

Error state (16), the space of the covariance: [δθ_ned (3), δv, δp, δb_gyro, δb_accel,
δb_baro]. δθ is a small rotation in the NED frame, q_true = Exp(δθ) ⊗ q; keeping it in the
navigation frame makes the heading error the z component, which is what the magnetometer and
the yaw-rate gyro bias act on. Error-state indices 3… map one-to-one onto ``lin``, so a
correction is ``lin += δx[3:]``.
"""
from __future__ import annotations

N_ERR = 16
N_LIN = 13

ATT = slice(0, 3)
VEL = slice(3, 6)
POS = slice(6, 9)
GBIAS = slice(9, 12)
ABIAS = slice(12, 15)
BBIAS = 15

# Offsets of the same quantities inside ``lin``.
LIN_VEL = slice(0, 3)
LIN_POS = slice(3, 6)
LIN_GBIAS = slice(6, 9)
LIN_ABIAS = slice(9, 12)
LIN_BBIAS = 12

ERROR_STATE = (
    ("att_n_rad", "att_e_rad", "att_d_rad"),
    ("vel_n_mps", "vel_e_mps", "vel_d_mps"),
    ("pos_n_m", "pos_e_m", "pos_d_m"),
    ("gyro_bias_f_radps", "gyro_bias_r_radps", "gyro_bias_d_radps"),
    ("accel_bias_f_mps2", "accel_bias_r_mps2", "accel_bias_d_mps2"),
    ("baro_bias_m",),
)
ERROR_STATE_NAMES = tuple(name for group in ERROR_STATE for name in group)
assert len(ERROR_STATE_NAMES) == N_ERR
