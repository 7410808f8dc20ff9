"""Control allocation, Eq. (32)-(34): a NED acceleration to [Vdot, q, r] of the velocity frame.

The follower's acceleration is a^n = R_v^n B u^v with u^v = [Vdot, q, r] (Eq. 32-33), so
u^v = B^-1 R_n^v a^n (Eq. 34). The roll rate p does not enter Eq. (31) and is commanded 0.
The limits of Section 4 are then applied: |[p, q, r]| <= omega_max by scaling (q, r) together
(the turn keeps its axis), and Vdot clipped so that V + Vdot dt stays in [v_min, v_max].
"""

from __future__ import annotations

from dataclasses import dataclass
import numpy as np

from cloudtrack.scenario import VehicleConfig


def B(V: np.ndarray) -> np.ndarray:
    """B of Eq. (33), (N,) -> (N, 3, 3)."""
    V = np.asarray(V, dtype=float)
    M = np.zeros(V.shape + (3, 3))
    M[..., 0, 0], M[..., 1, 2], M[..., 2, 1] = 1.0, V, -V
    return M


def B_inv(V: np.ndarray) -> np.ndarray:
    """B^-1 of Eq. (33) (full rank for V > 0), (N,) -> (N, 3, 3)."""
    V = np.asarray(V, dtype=float)
    if np.any(V <= 0):
        raise ValueError(f"B is singular unless V > 0 (Eq. 33), got V = {V}")
    M = np.zeros(V.shape + (3, 3))
    M[..., 0, 0], M[..., 1, 2], M[..., 2, 1] = 1.0, -1.0 / V, 1.0 / V
    return M


@dataclass(frozen=True)
class BodyRateCommand:
    vdot_mps2: np.ndarray
    """Commanded dV/dt, (N,), m/s^2 (for the speed loop, not a throttle)."""
    rates_rps: np.ndarray
    """[p, q, r] of the velocity frame, (N, 3), rad/s; p = 0."""


def body_rate_commands(R_vn: np.ndarray, speed: np.ndarray, a_ned: np.ndarray,
                       limits: VehicleConfig, dt_s: float) -> BodyRateCommand:
    """u^v = B^-1 R_n^v a (Eq. 34) for all followers, with the limits of Section 4 applied.

    R_vn (N, 3, 3) velocity frame -> NED, speed (N,) m/s, a_ned (N, 3) m/s^2; dt_s is the step
    over which the command is held (for the speed clip); `limits`: the vehicle's v_min, v_max and
    omega_max.
    """
    R_vn = np.asarray(R_vn, dtype=float)
    speed = np.asarray(speed, dtype=float)
    a_v = np.einsum("...ji,...j->...i", R_vn, np.asarray(a_ned, dtype=float))  # R_n^v a
    if (speed <= 0).any():
        raise ValueError(f"B is singular unless V > 0 (Eq. 33), got V = {speed}")
    # u^v = B^-1 a^v with B^-1 = [[1, 0, 0], [0, 0, -1/V], [0, 1/V, 0]] (Eq. 33-34), written out
    rates = np.zeros_like(a_v)
    rates[..., 1] = -a_v[..., 2] / speed
    rates[..., 2] = a_v[..., 1] / speed
    norm = np.sqrt((rates * rates).sum(-1, keepdims=True))  # |[p, q, r]| with p = 0
    rates *= np.minimum(1.0, limits.omega_max_rps / np.maximum(norm, 1e-300))
    vdot = np.minimum(np.maximum(a_v[..., 0], (limits.v_min_mps - speed) / dt_s),
                      (limits.v_max_mps - speed) / dt_s)
    return BodyRateCommand(vdot_mps2=vdot, rates_rps=rates)


def commanded_acceleration(R_vn: np.ndarray, speed: np.ndarray, command: BodyRateCommand) -> np.ndarray:
    """The NED acceleration the limited command asks of the vehicle, R_v^n B u^v (Eq. 32),
    (N, 3) m/s^2: what a follower should tell its neighbours it is doing (the raw Eq. (40)
    output can be far beyond what the airframe delivers)."""
    u = np.stack([command.vdot_mps2, command.rates_rps[..., 1], command.rates_rps[..., 2]], -1)
    return np.einsum("...ij,...jk,...k->...i", np.asarray(R_vn, dtype=float), B(speed), u)
