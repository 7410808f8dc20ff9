"""The follower model of Section 4, Eq. (27)-(33), as the SITL flies it: pure, no I/O.

The vehicle flies in the air mass, which moves with the wind w (Section 2.2: R_w^n and
v_{n,w}^n constant). Eq. (27)-(33) hold in the wind frame: there the velocity is the airspeed
vector R_v^n [V, 0, 0] and V is the airspeed; over the ground the vehicle moves at

    pdot^n = R_v^n [V, 0, 0] + w,

and since w is constant its acceleration is the same in both frames (Eq. 31-32 unchanged).
State: NED position, the velocity frame's attitude R_v^n (its x axis along the airspeed
vector, Eq. 30), the airspeed V and the wind w at the vehicle. Command: body rates [p, q, r] of
the velocity frame (Eq. 29) and a normalised throttle. Throttle is not Vdot: the airspeed obeys
a longitudinal model (thrust and drag act through the air; gamma is the flight-path angle
relative to the air mass)

    Vdot = thrust_accel * throttle - drag_coeff * V^2 - g sin(gamma)

which supplies Eq. (31)'s Vdot. Everything is vectorised over N vehicles.
Quaternions are MAVLink's order (w, x, y, z) and rotate body (velocity-frame) vectors into NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cloudtrack.geometry import GRAVITY_MPS2, euler_rpy_from_R
from cloudtrack.jit import matmul3, njit
from cloudtrack.mavio.units import quat_from_R
from cloudtrack.scenario import VehicleConfig

STALL_FLOOR_FRACTION = 0.5
"""V is kept >= this fraction of v_min so that the model stays defined (V > 0); a real plane can
fly slower than v_min with the throttle closed, so v_min itself is not enforced here."""


# --------------------------------------------------------------------------- SO(3)


def expm_so3(theta: np.ndarray) -> np.ndarray:
    """exp(S(theta)) by Rodrigues' formula, (..., 3) -> (..., 3, 3); stable at theta -> 0
    (row by row, compiled: `_expm_one`)."""
    theta = np.asarray(theta, dtype=float)
    flat = [x for t in theta.reshape(-1, 3).tolist() for x in _expm_one(*t)]
    return np.array(flat, dtype=float).reshape(theta.shape + (3,))


_TWO_PI = 2.0 * math.pi
_EPS = float(np.finfo(float).eps)


@njit("UniTuple(f8, 9)(f8, f8, f8)")
def _expm_one(t0: float, t1: float, t2: float) -> tuple[float, ...]:  # pragma: no cover (compiled)
    """exp(S(theta)) of one theta, its 9 entries row by row in plain floats.

    With a = |theta|, S^2 = theta theta^T - a^2 I gives
    exp(S) = (1 - h a^2) I + (sin a / a) S + h theta theta^T,  h = (1 - cos a) / a^2.
    sin a / a and h are sin(y) / y at y = a and y = a / 2 (h = (sin(a/2) / (a/2))^2 / 2: no
    cancellation near 0). The order of every operation is the one numpy's vectorised form of
    this formula took (its contraction summed a2 as (t0^2 + t2^2) + t1^2), so the two agree bit
    for bit."""
    a2 = (t0 * t0 + t2 * t2) + t1 * t1
    a = math.sqrt(a2)
    y0, y1 = math.pi * (a / math.pi), math.pi * (a / _TWO_PI)
    y0, y1 = y0 if y0 != 0.0 else _EPS, y1 if y1 != 0.0 else _EPS  # NaN stays NaN
    s, sinc1 = math.sin(y0) / y0, math.sin(y1) / y1
    h = 0.5 * (sinc1 * sinc1)  # sin(a) / a, (1 - cos a) / a^2
    c = 1.0 - h * a2
    h0, h1, h2 = h * t0, h * t1, h * t2
    s0, s1, s2 = s * t0, s * t1, s * t2
    return (h0 * t0 + c, h0 * t1 - s2, h0 * t2 + s1,
            h1 * t0 + s2, h1 * t1 + c, h1 * t2 - s0,
            h2 * t0 - s1, h2 * t1 + s0, h2 * t2 + c)




def reorthonormalise(R: np.ndarray) -> np.ndarray:
    """One Newton step towards the nearest rotation, R (3 I - R^T R) / 2; removes the rounding
    drift of repeated products so R stays in SO(3) indefinitely. R (N, 3, 3)."""
    R = np.ascontiguousarray(R, dtype=np.float64)
    out = np.empty_like(R)
    for i in range(len(R)):
        _reorthonormalise_one(R[i], out[i])
    return out


@njit("void(f8[:, :], f8[:, :])")
def _reorthonormalise_one(R, out):  # pragma: no cover (compiled)
    """`reorthonormalise` of one 3 x 3, as numpy computed 0.5 * R @ (3 I - R^T R) (matmul3)."""
    RtR, X, H = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    matmul3(R.T, R, RtR)
    for r in range(3):
        for c in range(3):
            X[r, c] = (3.0 if r == c else 0.0) - RtR[r, c]
            H[r, c] = 0.5 * R[r, c]
    matmul3(H, X, out)


def integrate_attitude(R: np.ndarray, omega_body_rps: np.ndarray, dt_s: float) -> np.ndarray:
    """R(t + dt) for Rdot = R S(omega) (Eq. 29) with omega constant over dt: the exact
    exponential map R exp(S(omega dt)), then re-orthonormalised. R (N, 3, 3), omega (N, 3)."""
    return reorthonormalise(R @ expm_so3(np.asarray(omega_body_rps, dtype=float) * dt_s))


# --------------------------------------------------------------------------- the model


@dataclass(frozen=True)
class VehicleState:
    pos_ned_m: np.ndarray
    """p_{n,f}^n, (N, 3), m."""
    R_vn: np.ndarray
    """R_v^n, (N, 3, 3): velocity frame -> NED; column 0 is the velocity direction."""
    speed_mps: np.ndarray
    """V, the airspeed, (N,), m/s, > 0."""
    wind_ned_mps: np.ndarray
    """w, the air mass's velocity at each vehicle, NED, (N, 3), m/s."""

    @property
    def air_vel_ned_mps(self) -> np.ndarray:
        """The airspeed vector R_v^n [V, 0, 0] (Eq. 30 in the wind frame), NED axes, (N, 3)."""
        return self.R_vn[..., :, 0] * self.speed_mps[..., None]

    @property
    def vel_ned_mps(self) -> np.ndarray:
        """The ground velocity, airspeed vector plus wind, (N, 3)."""
        return self.air_vel_ned_mps + self.wind_ned_mps

    def rows(self, idx: np.ndarray) -> "VehicleState":
        """The vehicles `idx` (an index array) alone."""
        return VehicleState(self.pos_ned_m[idx], self.R_vn[idx], self.speed_mps[idx],
                            self.wind_ned_mps[idx])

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
                  gamma_rad: np.ndarray | float = 0.0,
                  wind_ned_mps: np.ndarray | None = None) -> VehicleState:
    """Vehicles wings level at the given heading, flight-path angle and airspeed, relative to
    the air mass: R_v^n = Rz(heading) Ry(gamma); `wind_ned_mps` (3,) or (N, 3), default calm."""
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
    wind = np.zeros((n, 3)) if wind_ned_mps is None else np.broadcast_to(
        np.asarray(wind_ned_mps, dtype=float), (n, 3)).copy()
    return VehicleState(pos_ned_m=pos.copy(), R_vn=R, speed_mps=speed, wind_ned_mps=wind)


def clip_rates(rates_rps: np.ndarray, omega_max_rps: float) -> np.ndarray:
    """Scale each rate vector so that |[p, q, r]| <= omega_max (Section 4), keeping its axis."""
    rates = np.asarray(rates_rps, dtype=float)
    rows = [_clip_one(*r, omega_max_rps) for r in rates.reshape(-1, 3).tolist()]
    return np.array(rows, dtype=float).reshape(rates.shape)


@njit("UniTuple(f8, 3)(f8, f8, f8, f8)")
def _clip_one(p: float, q: float, r: float,
              omega_max_rps: float) -> tuple[float, float, float]:  # pragma: no cover (compiled)
    """`clip_rates` of one rate vector, compiled."""
    norm = math.sqrt((p * p + q * q) + r * r)
    scale = omega_max_rps / (1e-300 if 1e-300 > norm else norm)  # np.maximum: NaN stays NaN
    if scale < 1.0 or scale != scale:  # np.minimum(1, scale)
        return p * scale, q * scale, r * scale
    return p, q, r


def step(state: VehicleState, command: VehicleCommand, params: VehicleConfig,
         dt_s: float) -> VehicleState:
    """Advance all vehicles by dt_s with the command held constant.

    Attitude: exact exponential map of the clipped rates (Eq. 29). Speed: the longitudinal model,
    midpoint rule (gamma taken at the half-step attitude). Position: Eq. (30) in the air mass by
    the midpoint rule with the half-step attitude and speed, second-order accurate, plus the
    wind's drift w dt (exact: w is constant).

    Per vehicle, compiled (`_step`): numpy's cost per call on (N, 3) arrays was most of the
    step's time; the arithmetic is the one the plain-float and numpy form of it did, bit for bit
    (the rotations' products as numpy's matmul: cloudtrack.jit.matmul3).
    """
    n = state.speed_mps.shape[0]
    rates = np.ascontiguousarray(np.asarray(command.rates_rps, dtype=np.float64).reshape(n, 3))
    throttle = np.asarray(command.throttle, dtype=np.float64)
    throttle = np.ascontiguousarray(throttle.reshape(n)) if throttle.ndim else np.full(n, float(throttle))
    pos, R, V = np.empty((n, 3)), np.empty((n, 3, 3)), np.empty(n)
    _step(np.ascontiguousarray(state.pos_ned_m, dtype=np.float64),
          np.ascontiguousarray(state.R_vn, dtype=np.float64),
          np.ascontiguousarray(state.speed_mps, dtype=np.float64),
          np.ascontiguousarray(state.wind_ned_mps, dtype=np.float64), rates, throttle,
          float(params.thrust_accel_mps2), float(params.drag_coeff_per_m),
          STALL_FLOOR_FRACTION * params.v_min_mps, float(params.omega_max_rps), float(dt_s),
          pos, R, V)
    return VehicleState(pos_ned_m=pos, R_vn=R, speed_mps=V, wind_ned_mps=state.wind_ned_mps)


@njit
def _speed_accel(thrust, drag, V, throttle, sin_gamma):  # pragma: no cover (compiled)
    """The longitudinal model of one vehicle: Vdot = T throttle - c V^2 - g sin(gamma)."""
    return thrust * throttle - drag * (V * V) - GRAVITY_MPS2 * sin_gamma


@njit
def _fill3(out, e):  # pragma: no cover (compiled)
    """The 3 x 3 `out` from the 9 entries e, row by row."""
    out[0, 0], out[0, 1], out[0, 2] = e[0], e[1], e[2]
    out[1, 0], out[1, 1], out[1, 2] = e[3], e[4], e[5]
    out[2, 0], out[2, 1], out[2, 2] = e[6], e[7], e[8]


@njit("void(f8[:, ::1], f8[:, :, ::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[::1], f8, f8, f8, f8, f8, "
      "f8[:, ::1], f8[:, :, ::1], f8[::1])")
def _step(P, R, S, W, RATES, THROTTLE, thrust, drag, floor, omega_max, dt_s,
          pos, R1, V1):  # pragma: no cover (compiled)
    half = 0.5 * dt_s
    E, R_half, R_full = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for i in range(len(S)):
        p, q, r = _clip_one(RATES[i, 0], RATES[i, 1], RATES[i, 2], omega_max)
        _fill3(E, _expm_one(p * half, q * half, r * half))
        matmul3(R[i], E, R_half)
        _fill3(E, _expm_one(p * dt_s, q * dt_s, r * dt_s))
        matmul3(R[i], E, R_full)
        th = THROTTLE[i]
        th = 0.0 if 0.0 > th else th  # np.maximum / np.minimum: NaN stays NaN
        th = 1.0 if 1.0 < th else th
        V0 = S[i]
        V_half = V0 + half * _speed_accel(thrust, drag, V0, th, -R[i, 2, 0])
        vdot_half = _speed_accel(thrust, drag, V_half, th, -R_half[2, 0])
        V = V0 + dt_s * vdot_half
        V1[i] = floor if floor > V else V
        ds = (floor if floor > V_half else V_half) * dt_s
        for k in range(3):  # the half-step attitude's x axis
            pos[i, k] = P[i, k] + (R_half[k, 0] * ds + W[i, k] * dt_s)
        _reorthonormalise_one(R_full, R1[i])


class VehicleModel(Protocol):
    """One contract for whatever flies the vehicles (STYLE.md point 4)."""

    def step(self, state: VehicleState, command: VehicleCommand, dt_s: float) -> VehicleState: ...


@dataclass(frozen=True)
class PaperVehicle:
    """The model of Section 4 with its parameters bound; satisfies `VehicleModel`."""

    params: VehicleConfig

    def step(self, state: VehicleState, command: VehicleCommand, dt_s: float) -> VehicleState:
        return step(state, command, self.params, dt_s)
