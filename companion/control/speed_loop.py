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
for good): where the next state would not be finite, the state is kept. Pure, over N vehicles (each in
plain floats); time is dt_s.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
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

    @cached_property
    def tau_s(self) -> float:
        """The loop's time constant 1 / k_p, s: the underspeed priority's (allocation.py)."""
        return 1.0 / self.kp_per_s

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
    """One step of the loop: the throttle, and what the next state is computed from (per
    vehicle, plain floats: numpy's cost per call on (N,) arrays was most of the loop's time)."""

    throttle: np.ndarray
    """(N,) in [0, 1], to hold for dt_s."""
    state: SpeedLoopState
    params: SpeedLoopParams
    vdot_cmd: tuple[float, ...]
    drag_and_gravity: tuple[float, ...]
    v_ref: tuple[float, ...]
    """The reference speed of this step (after a reset)."""
    err: tuple[float, ...]
    """v_ref - V."""
    throttle_raw: tuple[float, ...]
    """The throttle before the clip to [0, 1]."""
    dt_s: float

    @cached_property
    def next_state(self) -> SpeedLoopState:
        """The bias integrates unless the throttle is saturated in the error's direction
        (anti-windup); v_ref integrates the part of the command the throttle range delivers."""
        p, dt_s = self.params, self.dt_s
        v_ref_kept, bias_kept = self.state.v_ref_mps.tolist(), self.state.bias_mps2.tolist()
        v_ref_next, bias_next = [], []
        for i, (err, raw) in enumerate(zip(self.err, self.throttle_raw)):
            saturated = (raw > 1.0 and err > 0) or (raw < 0.0 and err < 0)
            bias = bias_kept[i] + (0.0 if saturated else p.ki_per_s2 * err * dt_s)
            lo = -self.drag_and_gravity[i]
            hi = lo + p.thrust_accel_mps2  # the throttle range's Vdot, 0 to 1
            vdot = self.vdot_cmd[i]
            vdot = lo if lo > vdot else vdot  # np.maximum / np.minimum: NaN stays NaN
            vdot = hi if hi < vdot else vdot
            v_ref = self.v_ref[i] + vdot * dt_s
            good = math.isfinite(bias) and math.isfinite(v_ref)
            v_ref_next.append(v_ref if good else v_ref_kept[i])
            bias_next.append(bias if good else bias_kept[i])
        return SpeedLoopState(np.array(v_ref_next, dtype=float), np.array(bias_next, dtype=float))


def speed_loop_throttle(state: SpeedLoopState, params: SpeedLoopParams, vdot_cmd: np.ndarray,
                        speed_meas: np.ndarray, gamma: np.ndarray, dt_s: float) -> SpeedLoopStep:
    """`speed_loop_step` with the next state computed when asked (a daemon asks after its
    setpoint is out)."""
    speed = np.asarray(speed_meas, dtype=float)
    n = speed.size
    vdot_l, gamma_l = _per_vehicle(vdot_cmd, n), _per_vehicle(gamma, n)
    v_ref0, bias0 = state.v_ref_mps.reshape(n).tolist(), state.bias_mps2.reshape(n).tolist()
    drag, v_ref, err, raw, throttle = [], [], [], [], []
    for V, vdot, gam, vr, bias in zip(speed.reshape(n).tolist(), vdot_l, gamma_l, v_ref0, bias0):
        d = params.drag_coeff_per_m * (V * V) + GRAVITY_MPS2 * math.sin(gam)
        vr = V if abs(vr - V) > params.reset_mps else vr
        e = vr - V
        th = (vdot + params.kp_per_s * e + bias + d) / params.thrust_accel_mps2
        drag.append(d)
        v_ref.append(vr)
        err.append(e)
        raw.append(th)
        th = 0.0 if 0.0 > th else th  # np.maximum / np.minimum: NaN stays NaN
        throttle.append(1.0 if 1.0 < th else th)
    return SpeedLoopStep(np.array(throttle, dtype=float).reshape(speed.shape), state, params,
                         tuple(vdot_l), tuple(drag), tuple(v_ref), tuple(err), tuple(raw), dt_s)


def _per_vehicle(x: np.ndarray | float, n: int) -> list[float]:
    """x (one value, or one per vehicle) as n plain floats."""
    x = np.asarray(x, dtype=float)
    return x.reshape(n).tolist() if x.size == n else np.broadcast_to(x, (n,)).tolist()


def speed_loop_step(state: SpeedLoopState, params: SpeedLoopParams, vdot_cmd: np.ndarray,
                    speed_meas: np.ndarray, gamma: np.ndarray,
                    dt_s: float) -> tuple[SpeedLoopState, np.ndarray]:
    """One step: returns the next state and the throttle (N,) in [0, 1] to hold for dt_s."""
    step = speed_loop_throttle(state, params, vdot_cmd, speed_meas, gamma, dt_s)
    return step.next_state, step.throttle
