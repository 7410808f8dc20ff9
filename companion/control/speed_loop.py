"""Speed loop: the commanded Vdot of Eq. (34) to a normalised throttle.

Throttle is not Vdot. The vehicle's speed obeys the longitudinal model

    Vdot = thrust_accel * throttle - drag_coeff * V^2 - g sin(gamma)

whose parameters the daemon reads from the vehicle. The loop inverts that model (feed-forward)
and corrects with PI feedback on the measured speed against an internal reference speed v_ref
that integrates the commanded Vdot; the integral (a Vdot bias) absorbs a wrong drag or thrust
parameter. The reference is reset to the measurement when the two drift apart by more than
`reset_mps`; it only integrates the part of the command the throttle range can deliver, and the
bias stops integrating while the throttle is saturated (anti-windup). A non-finite command or
measurement never enters the state (`np.maximum(NaN, 0)` is NaN, and an integrator keeps it
for good): where the next state would not be finite, the state is kept. Pure and vectorised
over N vehicles; time is dt_s.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import numpy as np

from cloudtrack.geometry import GRAVITY_MPS2
from cloudtrack.scenario import VehicleConfig


@dataclass(frozen=True)
class SpeedLoopParams:
    thrust_accel_mps2: float
    """Acceleration along the path at full throttle, m/s^2 (vehicle parameter)."""
    drag_coeff_per_m: float
    """Drag deceleration = drag_coeff * V^2, 1/m (vehicle parameter)."""
    kp_per_s: float = 1.0
    """Proportional gain, (m/s^2) per (m/s) of speed error."""
    ki_per_s2: float = 0.25
    """Integral gain, (m/s^2) per (m s) of integrated speed error; kp^2 / 4 is critically
    damped."""
    reset_mps: float = 3.0
    """|v_ref - V| beyond which v_ref is reset to the measured speed."""

    @classmethod
    def from_config(cls, vehicle: VehicleConfig, **gains: float) -> "SpeedLoopParams":
        """The longitudinal model of `vehicle` (the scenario's, or as read from the vehicle);
        `gains` overrides kp_per_s, ki_per_s2, reset_mps."""
        return cls(float(vehicle.thrust_accel_mps2), float(vehicle.drag_coeff_per_m), **gains)


@dataclass(frozen=True)
class SpeedLoopState:
    v_ref_mps: np.ndarray
    """Reference speed, (N,), m/s."""
    bias_mps2: np.ndarray | None = None
    """Integral term, (N,), m/s^2 added to the commanded Vdot; None means zeros."""

    def __post_init__(self) -> None:
        v_ref = np.asarray(self.v_ref_mps, dtype=float)
        object.__setattr__(self, "v_ref_mps", v_ref)
        if self.bias_mps2 is None:
            object.__setattr__(self, "bias_mps2", np.zeros_like(v_ref))

    @classmethod
    def initial(cls, speed_meas_mps: np.ndarray) -> "SpeedLoopState":
        """Start with the reference at the measured speed and no bias."""
        return cls(np.array(speed_meas_mps, dtype=float, copy=True))


def _drag_and_gravity(params: SpeedLoopParams, speed: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    return params.drag_coeff_per_m * np.asarray(speed, dtype=float) ** 2 + GRAVITY_MPS2 * np.sin(gamma)


def throttle_feedforward(params: SpeedLoopParams, vdot: np.ndarray, speed: np.ndarray,
                         gamma: np.ndarray) -> np.ndarray:
    """The throttle that gives this Vdot at this speed and flight-path angle, unclipped:
    (Vdot + c V^2 + g sin gamma) / T."""
    return _throttle(params, vdot, _drag_and_gravity(params, speed, gamma))


def _throttle(params: SpeedLoopParams, vdot: np.ndarray, drag_and_gravity: np.ndarray) -> np.ndarray:
    return (np.asarray(vdot, dtype=float) + drag_and_gravity) / params.thrust_accel_mps2


def vdot_range(params: SpeedLoopParams, speed: np.ndarray, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lowest, highest) achievable Vdot at this speed and flight-path angle: throttle 0 and 1."""
    return _vdot_range(params, _drag_and_gravity(params, speed, gamma))


def _vdot_range(params: SpeedLoopParams, drag_and_gravity: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo = -drag_and_gravity
    return lo, lo + params.thrust_accel_mps2


@dataclass(frozen=True)
class SpeedLoopStep:
    """One step of the loop: the throttle, and what the next state is computed from."""

    throttle: np.ndarray
    """(N,) in [0, 1], to hold for dt_s."""
    state: SpeedLoopState
    params: SpeedLoopParams
    vdot_cmd: np.ndarray
    drag_and_gravity: np.ndarray
    v_ref: np.ndarray
    """The reference speed of this step (after a reset)."""
    err: np.ndarray
    """v_ref - V."""
    throttle_raw: np.ndarray
    """The throttle before the clip to [0, 1]."""
    dt_s: float

    @cached_property
    def next_state(self) -> SpeedLoopState:
        """The bias integrates unless the throttle is saturated in the error's direction
        (anti-windup); v_ref integrates the part of the command the throttle range delivers."""
        err, raw, dt_s = self.err, self.throttle_raw, self.dt_s
        saturated = ((raw > 1.0) & (err > 0)) | ((raw < 0.0) & (err < 0))
        bias_next = self.state.bias_mps2 + np.where(saturated, 0.0, self.params.ki_per_s2 * err * dt_s)
        lo, hi = _vdot_range(self.params, self.drag_and_gravity)
        v_ref_next = self.v_ref + np.minimum(np.maximum(self.vdot_cmd, lo), hi) * dt_s
        good = np.isfinite(bias_next) & np.isfinite(v_ref_next)
        return SpeedLoopState(np.where(good, v_ref_next, self.state.v_ref_mps),
                              np.where(good, bias_next, self.state.bias_mps2))


def speed_loop_throttle(state: SpeedLoopState, params: SpeedLoopParams, vdot_cmd: np.ndarray,
                        speed_meas: np.ndarray, gamma: np.ndarray, dt_s: float) -> SpeedLoopStep:
    """`speed_loop_step` with the next state computed when asked (a daemon asks after its
    setpoint is out)."""
    vdot_cmd = np.asarray(vdot_cmd, dtype=float)
    speed_meas = np.asarray(speed_meas, dtype=float)
    drag = _drag_and_gravity(params, speed_meas, gamma)
    v_ref = np.where(np.abs(state.v_ref_mps - speed_meas) > params.reset_mps, speed_meas, state.v_ref_mps)
    err = v_ref - speed_meas
    throttle_raw = _throttle(params, vdot_cmd + params.kp_per_s * err + state.bias_mps2, drag)
    throttle = np.minimum(np.maximum(throttle_raw, 0.0), 1.0)
    return SpeedLoopStep(throttle, state, params, vdot_cmd, drag, v_ref, err, throttle_raw, dt_s)


def speed_loop_step(state: SpeedLoopState, params: SpeedLoopParams, vdot_cmd: np.ndarray,
                    speed_meas: np.ndarray, gamma: np.ndarray,
                    dt_s: float) -> tuple[SpeedLoopState, np.ndarray]:
    """One step: returns the next state and the throttle (N,) in [0, 1] to hold for dt_s."""
    step = speed_loop_throttle(state, params, vdot_cmd, speed_meas, gamma, dt_s)
    return step.next_state, step.throttle
