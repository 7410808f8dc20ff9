"""Desired follower trajectories of a rigid formation, Eq. (8)-(10).

Each follower keeps a constant offset p_{l,f}^l in the virtual leader's frame. The leader lives
in the wind frame (companion.control.leader); the wind frame drifts at a constant velocity and
does not rotate, so omega_{n,l}^l = omega_{w,l}^l (Section 2.2) and R_l^n = R_w^n R_l^w.
"""

from __future__ import annotations

import math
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


def desired_state_one(leader: LeaderState, offset_l_m: tuple[float, float, float],
                      wind: WindFrame) -> FormationTarget:
    """`desired_states` for one follower (a daemon's own), in plain floats: the same Eq.
    (8)-(10), without numpy's per-call cost on 3 x 3 arrays (equal to it within 1e-12,
    tests/control/test_formation.py); (1, 3) arrays out."""
    x, y, z = offset_l_m
    c, s = math.cos(leader.chi), math.sin(leader.chi)
    cg, sg = math.cos(leader.gamma), math.sin(leader.gamma)
    cd, gd, cdd, gdd = leader.chi_dot, leader.gamma_dot, leader.chi_ddot, leader.gamma_ddot
    V = leader.speed_mps
    (w00, w01, w02), (w10, w11, w12), (w20, w21, w22) = wind.R_wn.tolist()
    # R_l^n = R_w^n R_l^w, R_l^w = Rz(chi) Ry(gamma) (Eq. 22)
    l00, l01, l02 = c * cg, -s, c * sg
    l10, l11, l12 = s * cg, c, s * sg
    l20, l21, l22 = -sg, 0.0, cg
    R = ((w00 * l00 + w01 * l10 + w02 * l20, w00 * l01 + w01 * l11 + w02 * l21, w00 * l02 + w01 * l12 + w02 * l22),
         (w10 * l00 + w11 * l10 + w12 * l20, w10 * l01 + w11 * l11 + w12 * l21, w10 * l02 + w11 * l12 + w12 * l22),
         (w20 * l00 + w21 * l10 + w22 * l20, w20 * l01 + w21 * l11 + w22 * l21, w20 * l02 + w21 * l12 + w22 * l22))
    wx, wy, wz = -cd * sg, gd, cd * cg  # omega_{w,l}^l, Eq. (18)
    ax, ay, az = -cdd * sg - cd * gd * cg, gdd, cdd * cg - cd * gd * sg  # its rate, Eq. (19)
    # S(omega) p and (S^2(omega) + S(omega_dot)) p in the leader frame, then rotated
    vx, vy, vz = wy * z - wz * y, wz * x - wx * z, wx * y - wy * x
    qx = wy * vz - wz * vy + ay * z - az * y
    qy = wz * vx - wx * vz + az * x - ax * z
    qz = wx * vy - wy * vx + ax * y - ay * x
    o_n, o_e, o_d = wind.vel_ned_mps.tolist()
    t = leader.t_s
    pw0, pw1, pw2 = leader.pos_w_m.tolist()
    # the leader's own p, v, a (Eq. 2-4, 20, 21) plus the offset's share (Eq. 8-10)
    lv = (V * c * cg, V * s * cg, -V * sg)
    la = (-V * s * cg * cd - V * c * sg * gd, V * c * cg * cd - V * s * sg * gd, -V * cg * gd)
    pos, vel, acc = [], [], []
    for (r0, r1, r2), (m0, m1, m2), o in zip(R, wind.R_wn.tolist(), (o_n, o_e, o_d)):
        pos.append(o * t + (m0 * pw0 + m1 * pw1 + m2 * pw2) + (r0 * x + r1 * y + r2 * z))
        vel.append(o + (m0 * lv[0] + m1 * lv[1] + m2 * lv[2]) + (r0 * vx + r1 * vy + r2 * vz))
        acc.append((m0 * la[0] + m1 * la[1] + m2 * la[2]) + (r0 * qx + r1 * qy + r2 * qz))
    return FormationTarget(np.array([pos]), np.array([vel]), np.array([acc]))
