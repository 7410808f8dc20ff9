"""The follower model of Section 4, Eq. (27)-(33), as the SITL flies it: pure, no I/O.

State: NED position, the velocity frame's attitude R_v^n (its x axis along the velocity,
Eq. 30) and the speed V. Command: body rates [p, q, r] of the velocity frame (Eq. 29) and a
normalised throttle. Throttle is not Vdot: the speed obeys a longitudinal model

    Vdot = thrust_accel * throttle - drag_coeff * V^2 - g sin(gamma)

which supplies Eq. (31)'s Vdot. Everything is vectorised over N vehicles.
Quaternions are MAVLink's order (w, x, y, z) and rotate body (velocity-frame) vectors into NED.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cloudtrack.geometry import GRAVITY_MPS2, euler_rpy_from_R
from cloudtrack.mavio.units import quat_from_R
from cloudtrack.scenario import VehicleConfig

STALL_FLOOR_FRACTION = 0.5
"""V is kept >= this fraction of v_min so that the model stays defined (V > 0); a real plane can
fly slower than v_min with the throttle closed, so v_min itself is not enforced here."""


# --------------------------------------------------------------------------- SO(3)


def expm_so3(theta: np.ndarray) -> np.ndarray:
    """exp(S(theta)) by Rodrigues' formula, (..., 3) -> (..., 3, 3); stable at theta -> 0.

    With a = |theta|, S^2 = theta theta^T - a^2 I gives
    exp(S) = (1 - h a^2) I + (sin a / a) S + h theta theta^T,  h = (1 - cos a) / a^2.
    sin a / a and h are numpy's sinc(a / pi) and sinc(a / 2 pi)^2 / 2, computed in one call
    (no cancellation near 0); the identity and S terms are added as one matrix.
    """
    theta = np.asarray(theta, dtype=float)
    a2 = np.einsum("...i,...i->...", theta, theta)
    y = np.pi * (np.sqrt(a2)[..., None] / _PI_2PI)  # np.sinc's argument, for sinc(a / pi), sinc(a / 2 pi)
    y = np.where(y, y, _EPS)
    sinc = np.sin(y) / y
    s, h = sinc[..., 0], 0.5 * sinc[..., 1] ** 2  # sin(a) / a, (1 - cos a) / a^2
    E = (h[..., None] * theta)[..., :, None] * theta[..., None, :]
    # (1 - h a^2) I + S(s theta), as a flat (..., 9): the identity's and S's entries
    E += ((s[..., None] * theta) @ _SKEW_OF + (1.0 - h * a2)[..., None] * _EYE_FLAT).reshape(E.shape)
    return E


_PI_2PI = np.array([np.pi, 2.0 * np.pi])
_EPS = np.finfo(float).eps
_EYE_FLAT = np.eye(3).reshape(9)
_SKEW_OF = np.array([[0, 0, 0, 0, 0, -1, 0, 1, 0], [0, 0, 1, 0, 0, 0, -1, 0, 0],
                     [0, -1, 0, 1, 0, 0, 0, 0, 0]], dtype=float)
"""v @ _SKEW_OF = S(v) flattened row by row (Eq. 1): each entry is one signed component."""


def reorthonormalise(R: np.ndarray) -> np.ndarray:
    """One Newton step towards the nearest rotation, R (3 I - R^T R) / 2; removes the rounding
    drift of repeated products so R stays in SO(3) indefinitely."""
    return 0.5 * R @ (_THREE_EYE - np.swapaxes(R, -1, -2) @ R)


_THREE_EYE = 3.0 * np.eye(3)


def integrate_attitude(R: np.ndarray, omega_body_rps: np.ndarray, dt_s: float) -> np.ndarray:
    """R(t + dt) for Rdot = R S(omega) (Eq. 29) with omega constant over dt: the exact
    exponential map R exp(S(omega dt)), then re-orthonormalised. R (N, 3, 3), omega (N, 3)."""
    return reorthonormalise(R @ expm_so3(np.asarray(omega_body_rps, dtype=float) * dt_s))


# --------------------------------------------------------------------------- the model


def speed_accel_mps2(params: VehicleConfig, speed_mps: np.ndarray, throttle: np.ndarray,
                     sin_gamma: np.ndarray) -> np.ndarray:
    """The longitudinal model: Vdot = T throttle - c V^2 - g sin(gamma)."""
    return (params.thrust_accel_mps2 * throttle - params.drag_coeff_per_m * speed_mps**2
            - GRAVITY_MPS2 * sin_gamma)


@dataclass(frozen=True)
class VehicleState:
    pos_ned_m: np.ndarray
    """p_{n,f}^n, (N, 3), m."""
    R_vn: np.ndarray
    """R_v^n, (N, 3, 3): velocity frame -> NED; column 0 is the velocity direction."""
    speed_mps: np.ndarray
    """V, (N,), m/s, > 0."""

    @property
    def vel_ned_mps(self) -> np.ndarray:
        """R_v^n [V, 0, 0] (Eq. 30), (N, 3)."""
        return self.R_vn[..., :, 0] * self.speed_mps[..., None]

    @property
    def q_wxyz(self) -> np.ndarray:
        """Attitude of the velocity frame as quaternions (N, 4), MAVLink order."""
        return quat_from_R(self.R_vn)

    @property
    def euler_rpy(self) -> np.ndarray:
        """Roll, pitch, yaw of the velocity frame (N, 3), rad."""
        return euler_rpy_from_R(self.R_vn)

    @property
    def sin_gamma(self) -> np.ndarray:
        """sin of the flight-path angle (positive climbing), (N,)."""
        return -self.R_vn[..., 2, 0]


@dataclass(frozen=True)
class VehicleCommand:
    rates_rps: np.ndarray
    """[p, q, r] of the velocity frame, (N, 3), rad/s."""
    throttle: np.ndarray
    """(N,) in [0, 1]."""


def initial_state(pos_ned_m: np.ndarray, heading_rad: np.ndarray, speed_mps: np.ndarray,
                  gamma_rad: np.ndarray | float = 0.0) -> VehicleState:
    """Vehicles wings level at the given heading, flight-path angle and speed:
    R_v^n = Rz(heading) Ry(gamma)."""
    pos = np.atleast_2d(np.asarray(pos_ned_m, dtype=float))
    n = pos.shape[0]
    chi = np.broadcast_to(np.asarray(heading_rad, dtype=float), (n,))
    gam = np.broadcast_to(np.asarray(gamma_rad, dtype=float), (n,))
    speed = np.broadcast_to(np.asarray(speed_mps, dtype=float), (n,)).copy()
    if np.any(speed <= 0):
        raise ValueError(f"initial speeds must be > 0, got {speed}")
    c, s, cg, sg = np.cos(chi), np.sin(chi), np.cos(gam), np.sin(gam)
    o = np.zeros(n)
    R = np.stack(
        [np.stack([c * cg, -s, c * sg], -1), np.stack([s * cg, c, s * sg], -1),
         np.stack([-sg, o, cg], -1)], -2
    )
    return VehicleState(pos_ned_m=pos.copy(), R_vn=R, speed_mps=speed)


def clip_rates(rates_rps: np.ndarray, omega_max_rps: float) -> np.ndarray:
    """Scale each rate vector so that |[p, q, r]| <= omega_max (Section 4), keeping its axis."""
    rates = np.asarray(rates_rps, dtype=float)
    norm = np.sqrt(np.add.reduce(rates * rates, axis=-1, keepdims=True))  # np.linalg.norm's own sum
    return rates * np.minimum(1.0, omega_max_rps / np.maximum(norm, 1e-300))


def step(state: VehicleState, command: VehicleCommand, params: VehicleConfig,
         dt_s: float) -> VehicleState:
    """Advance all vehicles by dt_s with the command held constant.

    Attitude: exact exponential map of the clipped rates (Eq. 29). Speed: the longitudinal model,
    midpoint rule (gamma taken at the half-step attitude). Position: Eq. (30) by the midpoint rule
    with the half-step attitude and speed, second-order accurate.
    """
    rates = clip_rates(command.rates_rps, params.omega_max_rps)
    throttle = np.minimum(np.maximum(np.asarray(command.throttle, dtype=float), 0.0), 1.0)
    V0 = state.speed_mps
    # R exp(S(omega dt / 2)) and R exp(S(omega dt)) as one stack (2, ..., 3, 3)
    R_half, R_full = state.R_vn @ expm_so3(rates * _half_and_full(dt_s, rates.ndim))
    V_half = V0 + 0.5 * dt_s * speed_accel_mps2(params, V0, throttle, state.sin_gamma)
    vdot_half = speed_accel_mps2(params, V_half, throttle, -R_half[..., 2, 0])
    floor = STALL_FLOOR_FRACTION * params.v_min_mps
    V1 = np.maximum(V0 + dt_s * vdot_half, floor)
    pos = state.pos_ned_m + R_half[..., :, 0] * (np.maximum(V_half, floor) * dt_s)[..., None]
    return VehicleState(pos_ned_m=pos, R_vn=reorthonormalise(R_full), speed_mps=V1)


def _half_and_full(dt_s: float, ndim: int) -> np.ndarray:
    """[dt / 2, dt] shaped (2, 1, ..., 1) to scale rates (..., 3) into both steps at once."""
    return np.array([0.5 * dt_s, dt_s]).reshape((2,) + (1,) * ndim)


class VehicleModel(Protocol):
    """One contract for whatever flies the vehicles (STYLE.md point 4)."""

    def step(self, state: VehicleState, command: VehicleCommand, dt_s: float) -> VehicleState: ...


@dataclass(frozen=True)
class PaperVehicle:
    """The model of Section 4 with its parameters bound; satisfies `VehicleModel`."""

    params: VehicleConfig

    def step(self, state: VehicleState, command: VehicleCommand, dt_s: float) -> VehicleState:
        return step(state, command, self.params, dt_s)
