"""Desired follower trajectories of a rigid formation, Eq. (8)-(10).

Each follower keeps a constant offset p_{l,f}^l in the virtual leader's frame. The leader lives
in the wind frame (companion.control.leader); the wind frame drifts at a constant velocity and
does not rotate, so omega_{n,l}^l = omega_{w,l}^l (Section 2.2) and R_l^n = R_w^n R_l^w.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.control.frames import WindFrame, skew
from companion.control.leader import LeaderState


@dataclass(frozen=True)
class FormationTarget:
    pos_ned_m: np.ndarray
    """p_{d,i}^n, (N, 3), m (Eq. 8)."""
    vel_ned_mps: np.ndarray
    """v_{d,i}^n, (N, 3), m/s (Eq. 9)."""
    acc_ned_mps2: np.ndarray
    """a_{d,i}^n, (N, 3), m/s^2 (Eq. 10)."""


def desired_states(leader: LeaderState, offsets_l_m: np.ndarray, wind: WindFrame) -> FormationTarget:
    """The desired NED position, velocity and acceleration of each follower at leader.t_s.

    offsets_l_m: p_{l,f}^l of each follower, (N, 3), leader frame (x forward, y right, z down).
    """
    offsets = np.asarray(offsets_l_m, dtype=float).reshape(-1, 3)
    R_ln = wind.R_wn @ leader.R_lw()  # R_l^n = R_w^n R_l^w
    S_w, S_wdot = skew(np.array([leader.omega_l(), leader.omega_dot_l()]))
    rel_pos = offsets @ R_ln.T  # R_l^n p_{l,f}^l
    rel_vel = offsets @ (R_ln @ S_w).T  # R_l^n S(omega) p_{l,f}^l
    rel_acc = offsets @ (R_ln @ (S_w @ S_w + S_wdot)).T  # R_l^n (S^2(omega) + S(omega_dot)) p
    pos = wind.pos_to_ned(leader.pos_w_m, leader.t_s) + rel_pos  # Eq. (8)
    vel = wind.vel_to_ned(leader.vel_w()) + rel_vel  # Eq. (9)
    acc = wind.vec_to_ned(leader.acc_w()) + rel_acc  # Eq. (10)
    return FormationTarget(pos_ned_m=pos, vel_ned_mps=vel, acc_ned_mps2=acc)
