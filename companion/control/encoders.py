"""Rate encoders: the laws' velocity-frame command as the airframe's body rates, vectorised over
N vehicles, for the daemon (companion.vehicle.flavour, one vehicle) and the offline simulation.

The laws end in the velocity frame's rates [0, q_v, r_v] (Eq. 34). An encoder says which
velocity frame Eq. (34) is to use for a vehicle's measured state, and which body rates fly its
rates:

- `PaperRates` ("paper"): the rates as they are, in the frame of the vehicle's attitude. Right
  for the paper's airframe, whose body frame is its velocity frame and turns with r alone.
- `CoordinatedRates` ("coordinated"): the wings-level velocity frame of the measured velocity,
  its turn and climb flown as a coordinated turn from the measured attitude
  (companion.control.coordinated). What a plane that banks to turn needs.

`ENCODER_OF_AIRFRAME` is the one place that says which encoder flies which of the scenario's
`[vehicle] airframe`s (the daemon's default `--encoder`, the offline simulation's choice).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from companion.control.coordinated import (CoordinatedParams, coordinated_rates,
                                           level_velocity_frame, path_rates)

ENCODERS = ("paper", "coordinated")
ENCODER_OF_AIRFRAME = {"paper": "paper", "banked": "coordinated"}
"""[vehicle] airframe -> the encoder that flies it."""
FEEDFORWARD_GAP_S = 0.5
"""The bank's rate of change is fed forward only between calls closer than this."""
DIRECTIONLESS_MPS = 0.5
"""Below this airspeed the velocity has no usable direction (on the ground in calm air, before
the launch): the velocity frame is then levelled about the nose."""


class RateEncoder(Protocol):
    def velocity_frame(self, vel_ned_mps: np.ndarray, R_bn: np.ndarray,
                       speed_mps: np.ndarray) -> np.ndarray:
        """R_v^n (N, 3, 3) for Eq. (34), from velocities through the air mass v - w (N, 3),
        attitudes R_b^n (N, 3, 3) and airspeeds |v - w| (N,) (tick.OwnState: Eq. (34) is the
        motion in the wind frame)."""

    def body_rates(self, t_s: float, vel_ned_mps: np.ndarray, R_bn: np.ndarray,
                   speed_mps: np.ndarray, rates_v_rps: np.ndarray) -> np.ndarray:
        """The body rates [p, q, r] (N, 3), rad/s, that fly the velocity frame's rates
        [p_v, q_v, r_v] (N, 3) at time t_s; velocities and speeds through the air, as in
        `velocity_frame`."""


class PaperRates:
    """The paper's kinematic encoder: body frame = velocity frame, rates passed as they are."""

    def velocity_frame(self, vel_ned_mps: np.ndarray, R_bn: np.ndarray,
                       speed_mps: np.ndarray) -> np.ndarray:
        return R_bn

    def body_rates(self, t_s: float, vel_ned_mps: np.ndarray, R_bn: np.ndarray,
                   speed_mps: np.ndarray, rates_v_rps: np.ndarray) -> np.ndarray:
        return np.asarray(rates_v_rps, dtype=float)


class CoordinatedRates:
    """A coordinated turn for planes that bank to turn; keeps the banks last commanded (for
    their rate of change) and the time they were commanded at."""

    def __init__(self, params: CoordinatedParams):
        self.params = params
        self._phi_d: np.ndarray | None = None
        self._t_s = -np.inf

    def velocity_frame(self, vel_ned_mps: np.ndarray, R_bn: np.ndarray,
                       speed_mps: np.ndarray) -> np.ndarray:
        moving = (np.asarray(speed_mps, dtype=float) > DIRECTIONLESS_MPS)[..., None]
        return level_velocity_frame(np.where(moving, vel_ned_mps, R_bn[..., :, 0]))

    def body_rates(self, t_s: float, vel_ned_mps: np.ndarray, R_bn: np.ndarray,
                   speed_mps: np.ndarray, rates_v_rps: np.ndarray) -> np.ndarray:
        R_v = self.velocity_frame(vel_ned_mps, R_bn, speed_mps)
        chi_dot, gamma_dot = path_rates(np.asarray(rates_v_rps, dtype=float),
                                        np.arcsin(np.clip(-R_v[..., 2, 0], -1.0, 1.0)))
        dt = t_s - self._t_s
        previous = self._phi_d if 0.0 < dt < FEEDFORWARD_GAP_S else None
        rates, self._phi_d = coordinated_rates(chi_dot, gamma_dot, np.asarray(speed_mps, dtype=float),
                                               R_bn, previous, dt, self.params)
        self._t_s = t_s
        return rates


def encoder_for(name: str, omega_max_rps: float) -> RateEncoder:
    """The rate encoder called `name` (one of ENCODERS), within the rate limit |[p, q, r]| <=
    omega_max (Section 4)."""
    if name == "paper":
        return PaperRates()
    if name == "coordinated":
        return CoordinatedRates(CoordinatedParams(omega_max_rps=omega_max_rps))
    raise ValueError(f"unknown encoder {name!r}; one of {', '.join(ENCODERS)}")
