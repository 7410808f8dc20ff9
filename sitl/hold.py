"""The autopilot's own hold: a level loiter at constant altitude and trim airspeed.

A fixed-wing cannot hover, so the vehicle's state before OFFBOARD and after a failsafe is a
constant-rate turn (clockwise seen from above, as PX4 loiters with a positive radius) of radius
NAV_LOITER_RAD through the air mass around no particular centre (in a wind it drifts with it),
at the altitude it had when the hold began, with the wings of the velocity frame levelled and
the airspeed held at FW_AIRSPD_TRIM.

The desired NED acceleration is the centripetal V^2 / R to the right of the horizontal airspeed
vector plus a damped altitude loop; it is mapped to [q, r] through Eq. (34), u = B^-1 R_n^v a,
and the roll of the velocity frame is driven to zero with p. Throttle is the longitudinal model's feed-
forward (drag and gravity along the path) plus a proportional speed loop. Vectorised over N.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cloudtrack.geometry import GRAVITY_MPS2
from sitl.vehicle_model import VehicleCommand, VehicleState

ALT_GAIN_PER_S = 0.3
"""Commanded climb rate per metre of altitude error, (m/s)/m."""
MAX_CLIMB_MPS = 3.0
CLIMB_GAIN_PER_S = 1.0
"""Vertical acceleration per m/s of climb-rate error, (m/s^2)/(m/s)."""
ROLL_GAIN_PER_S = 1.0
"""Roll rate per radian of velocity-frame roll, (rad/s)/rad."""
SPEED_GAIN_PER_S = 0.5
"""Acceleration along the path per m/s of speed error, (m/s^2)/(m/s)."""


@dataclass(frozen=True)
class HoldTarget:
    down_m: np.ndarray
    """Altitude to hold as NED down, (N,)."""
    speed_mps: np.ndarray
    """Airspeed to hold, (N,)."""
    radius_m: np.ndarray
    """Loiter radius, (N,)."""


def loiter_command(state: VehicleState, target: HoldTarget, thrust_accel_mps2: np.ndarray,
                   drag_coeff_per_m: np.ndarray) -> VehicleCommand:
    """Rates and throttle of a level clockwise loiter for every vehicle."""
    V = state.speed_mps
    R = state.R_vn
    vel = state.vel_ned_mps
    air = state.air_vel_ned_mps  # the turn is flown through the air mass
    v_h = np.hypot(air[:, 0], air[:, 1])
    right = np.stack([-air[:, 1], air[:, 0]], -1) / np.maximum(v_h, 1e-6)[:, None]
    climb_cmd = np.clip(-ALT_GAIN_PER_S * (state.pos_ned_m[:, 2] - target.down_m),
                        -MAX_CLIMB_MPS, MAX_CLIMB_MPS)  # NED down velocity wanted
    a_ned = np.concatenate(
        [right * (V**2 / target.radius_m)[:, None],
         (CLIMB_GAIN_PER_S * (climb_cmd - vel[:, 2]))[:, None]], axis=1)
    a_v = np.einsum("nji,nj->ni", R, a_ned)  # R_n^v a
    q = -a_v[:, 2] / V  # Eq. (34): B^-1 = [[1, 0, 0], [0, 0, -1/V], [0, 1/V, 0]]
    r = a_v[:, 1] / V
    p = -ROLL_GAIN_PER_S * np.arctan2(R[:, 2, 1], R[:, 2, 2])
    vdot = SPEED_GAIN_PER_S * (target.speed_mps - V)
    throttle = (vdot + drag_coeff_per_m * V**2 + GRAVITY_MPS2 * state.sin_gamma) / thrust_accel_mps2
    return VehicleCommand(rates_rps=np.stack([p, q, r], -1), throttle=np.clip(throttle, 0.0, 1.0))
