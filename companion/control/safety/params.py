"""The safety filter's constants and its inputs and outputs (companion.control.safety)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cloudtrack.scenario import VehicleConfig
from companion.control.allocation import speed_floor_tau_s
from companion.control.speed_loop import SpeedLoopParams


@dataclass(frozen=True)
class SafetyParams:
    min_separation_m: float
    """d_s: no pair closer than this, m."""
    horizon_s: float
    """T: how far ahead the paths are predicted, s."""
    step_s: float
    """Sampling step of the predicted paths, s."""
    margin_m: float
    """Added to d_s for a command to be accepted as it is, m."""
    v_min_mps: float
    v_max_mps: float
    omega_max_rps: float
    thrust_accel_mps2: float
    """Along-track acceleration at full throttle, before drag, m/s^2."""
    drag_coeff_per_m: float
    """Drag deceleration = drag_coeff V^2, 1/m."""
    period_s: float = 0.0
    """The control period dt, s."""
    speed_tau_s: float = 0.0
    """The time constant of the allocation's speed floor, s: it asks dV/dt >= (v_min - V) / tau
    (allocation.speed_floor_mps2, tau = allocation.speed_floor_tau_s, at least dt); 0: no floor
    in `one.limited`."""
    sin_path_max: float = 1.0
    """sin gamma_max: the steepest flight path the allocation flies, climbing or diving (the
    autopilot's pitch limit, [vehicle] flight_path_max; allocation.py); 1: none."""

    @classmethod
    def derive(cls, min_separation_m: float, limits: VehicleConfig, speed_loop: SpeedLoopParams,
               dt_s: float) -> "SafetyParams":
        """The constants from the physics (module docstring): `limits` the airframe's speed and
        rate limits, `speed_loop` its thrust and drag, dt_s the control period."""
        w, v_max = float(limits.omega_max_rps), float(limits.v_max_mps)
        horizon = 0.5 * math.pi / w
        margin = 2.0 * v_max * dt_s
        step_max = math.sqrt(2.0 * margin / (v_max * w))  # each sagitta <= margin / 4
        n = max(1, math.ceil(horizon / step_max))
        return cls(float(min_separation_m), horizon, horizon / n, margin,
                   float(limits.v_min_mps), v_max, w, float(speed_loop.thrust_accel_mps2),
                   float(speed_loop.drag_coeff_per_m), float(dt_s),
                   speed_floor_tau_s(limits, float(dt_s)),
                   math.sin(math.radians(limits.flight_path_max_deg)))

    @property
    def floor_tau_s(self) -> float:
        """The speed floor's tau where the predicted speed follows it (one.limited's dV/dt and
        the paths, prediction.motion): where it is longer than a control period; 0 where it is
        one period, the speed at v_min within a period, which the paths' clamp at v_min is."""
        return self.speed_tau_s if self.speed_tau_s > self.period_s else 0.0

    @property
    def n_steps(self) -> int:
        return int(round(self.horizon_s / self.step_s))

    @property
    def reach_gate_m(self) -> float:
        """Beyond this distance (plus a neighbour's reach) no pair can be at risk."""
        return self.min_separation_m + self.margin_m + 2.0 * self.v_max_mps * self.horizon_s


@dataclass(frozen=True)
class Rings:
    """Holders' circles, to be kept clear of (deconfliction by rule); (N, K, ...) per follower."""

    centre_ned_m: np.ndarray
    """(N, K, 3) the circle's centre now, m."""
    vel_ned_mps: np.ndarray
    """(N, K, 3) how the centre moves (the wind: the circle is held in the wind frame), m/s."""
    radius_m: np.ndarray
    """(N, K) r_d, m."""
    valid: np.ndarray
    """(N, K) bool: False for the holder itself and for unused entries."""


@dataclass(frozen=True)
class SafetyResult:
    acc_ned_mps2: np.ndarray
    """(N, 3) the command for Eq. (34): the nominal array itself where no follower is filtered."""
    active: np.ndarray
    """(N,) bool: the command was changed."""
    unsafe: np.ndarray
    """(N,) bool: no command within the limits keeps d_s; the least-bad one was taken."""
    closest_m: np.ndarray
    """(N,) smallest predicted separation under the returned command (minus reach), m; inf
    where nothing was predicted (no neighbour in reach)."""
    closest_neighbour: np.ndarray
    """(N,) index of the neighbour that `closest_m` is to (-1: none)."""

