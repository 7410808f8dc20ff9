"""Coordinated-turn encoder: the velocity-frame command of Eq. (34) as body rates for a plane
that must bank to turn (DESIGN.md, "The wire").

Eq. (34) gives [Vdot, q_v, r_v] of the follower's velocity frame. The paper's model turns its
velocity with r_v alone; a real fixed-wing (PX4 OFFBOARD passes body rates straight to its rate
controller) skids flat on a pure yaw rate. Here the same command is flown as a coordinated turn.

With the wings-level velocity frame R_v^n = Rz(chi) Ry(gamma) (x along v, y horizontal), its
angular velocity chi_dot e_z^n + gamma_dot e_y^v reads, in that frame,
[-chi_dot sin gamma, gamma_dot, chi_dot cos gamma]; so the command asks for

    gamma_dot = q_v,        chi_dot = r_v / cos(gamma).

A plane without sideslip flies along its nose, so its Euler yaw and pitch rates must be the
path's (psi_dot = chi_dot, theta_dot = gamma_dot). A steady level turn needs the lift tilted by
the bank phi with L sin phi = V chi_dot, L cos phi = g:

    phi_d = atan(V chi_dot / g),  limited to |phi_d| <= phi_max,

and the roll is a first-order loop, phi_dot = phi_dot_d + k_phi (phi_d - phi) (phi_dot_d by
finite difference of phi_d between calls). The body rates of those Euler rates are, for
R_b^n = Rz(psi) Ry(theta) Rx(phi) (omega^b = Rx^T [phi_dot, 0, 0]
+ Rx^T Ry^T [0, theta_dot, 0] + Rx^T Ry^T Rz^T [0, 0, psi_dot]),

    [p, q, r] = W(phi, theta) [phi_dot, theta_dot, psi_dot],
    W = [[1, 0, -sin theta], [0, cos phi, sin phi cos theta], [0, -sin phi, cos phi cos theta]],

so that in a steady level turn r = psi_dot cos phi cos theta and q = psi_dot sin phi cos theta
(plus the climb term theta_dot cos phi). |[p, q, r]| <= omega_max by scaling the vector
(Section 4). Throttle stays with the speed loop. Pure, vectorised over N.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cloudtrack.geometry import GRAVITY_MPS2, euler_rpy_from_R


@dataclass(frozen=True)
class CoordinatedParams:
    bank_max_rad: float = np.radians(45.0)
    """Largest bank commanded, rad."""
    roll_gain_per_s: float = 2.0
    """k_phi: roll rate per radian of bank error, (rad/s)/rad."""
    omega_max_rps: float = 0.7
    """Bound on |[p, q, r]|, rad/s (Section 4)."""


def euler_rates_to_body(phi: np.ndarray, theta: np.ndarray,
                        euler_rates: np.ndarray) -> np.ndarray:
    """omega^b = W(phi, theta) [phi_dot, theta_dot, psi_dot] (Z-Y-X Euler angles);
    (N,), (N,), (N, 3) -> (N, 3) rad/s."""
    phi, theta = np.asarray(phi, dtype=float), np.asarray(theta, dtype=float)
    d = np.asarray(euler_rates, dtype=float)
    sp, cp, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
    p = d[..., 0] - st * d[..., 2]
    q = cp * d[..., 1] + sp * ct * d[..., 2]
    r = -sp * d[..., 1] + cp * ct * d[..., 2]
    return np.stack([p, q, r], -1)


def level_velocity_frame(vel_ned_mps: np.ndarray) -> np.ndarray:
    """The wings-level velocity frame Rz(chi) Ry(gamma) of velocities (N, 3) -> (N, 3, 3):
    x along v, y horizontal to the right, z completing (down-ish). What a banked airframe's
    Eq. (34) must use: its body attitude is not its velocity frame."""
    v = np.asarray(vel_ned_mps, dtype=float)
    x = v / np.linalg.norm(v, axis=-1, keepdims=True)
    y = np.stack([-x[..., 1], x[..., 0], np.zeros_like(x[..., 0])], -1)
    y_norm = np.linalg.norm(y, axis=-1, keepdims=True)
    # vertical flight has no heading: any horizontal y (north-east singularity of Rz Ry)
    y = np.where(y_norm > 1e-9, y / np.maximum(y_norm, 1e-300), np.array([0.0, 1.0, 0.0]))
    return np.stack([x, y, np.cross(x, y)], -1)


def path_rates(rates_v_rps: np.ndarray, gamma_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(chi_dot, gamma_dot) that a wings-level velocity frame's [p_v, q_v, r_v] command asks
    for: gamma_dot = q_v, chi_dot = r_v / cos gamma; (N, 3), (N,) -> (N,), (N,) rad/s."""
    w = np.asarray(rates_v_rps, dtype=float)
    return w[..., 2] / np.maximum(np.cos(gamma_rad), 1e-3), w[..., 1]


def desired_bank(chi_dot: np.ndarray, speed_mps: np.ndarray, bank_max_rad: float) -> np.ndarray:
    """phi_d = atan(V chi_dot / g), limited to +-bank_max; (N,) rad."""
    phi = np.arctan(np.asarray(speed_mps, dtype=float) * np.asarray(chi_dot, dtype=float) / GRAVITY_MPS2)
    return np.clip(phi, -bank_max_rad, bank_max_rad)


def coordinated_rates(chi_dot: np.ndarray, gamma_dot: np.ndarray, speed_mps: np.ndarray,
                      R_bn: np.ndarray, phi_d_prev_rad: np.ndarray | None, dt_s: float,
                      params: CoordinatedParams) -> tuple[np.ndarray, np.ndarray]:
    """Body rates (N, 3) that fly the path rates chi_dot, gamma_dot (N,) as a coordinated turn
    from the measured attitude R_b^n (N, 3, 3) at speed V (N,), and the bank phi_d (N,)
    commanded (pass it back as phi_d_prev_rad next call, dt_s later; None: no feed-forward)."""
    phi, theta, _ = np.moveaxis(euler_rpy_from_R(R_bn), -1, 0)
    phi_d = desired_bank(chi_dot, speed_mps, params.bank_max_rad)
    phi_dot_d = 0.0 if phi_d_prev_rad is None else (phi_d - phi_d_prev_rad) / dt_s
    bank_err = np.angle(np.exp(1j * (phi_d - phi)))  # wrapped to (-pi, pi]
    phi_dot = phi_dot_d + params.roll_gain_per_s * bank_err
    euler_rates = np.stack(np.broadcast_arrays(phi_dot, gamma_dot, chi_dot), -1)
    rates = euler_rates_to_body(phi, theta, euler_rates)
    norm = np.linalg.norm(rates, axis=-1, keepdims=True)
    rates = rates * np.minimum(1.0, params.omega_max_rps / np.maximum(norm, 1e-300))
    return rates, phi_d
