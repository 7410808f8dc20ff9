"""The virtual leader's state in the wind frame and its kinematics (Eq. 18-22).

The leader is the kinematic model of Section 3: constant speed V, heading chi and flight-path
angle gamma, with the rates and accelerations the first-order filters (16)-(17) produce. The
formation (Eq. 8-10) reads everything it needs from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np


@dataclass(frozen=True)
class LeaderState:
    t_s: float
    """Sim time of this state."""
    pos_w_m: np.ndarray
    """p_{w,l}^w, shape (3,): position in the wind frame."""
    chi: float
    """Heading in the wind frame, rad (x^w towards y^w is positive)."""
    gamma: float
    """Flight-path angle, rad, positive climbing (v_z = -V sin gamma)."""
    chi_dot: float
    gamma_dot: float
    chi_ddot: float = 0.0
    """From Eq. (16) at this state; needed by Eq. (19) and so by Eq. (10)."""
    gamma_ddot: float = 0.0
    """From Eq. (17) at this state."""
    speed_mps: float = 16.0
    """V, constant along the leader's path (Eq. 21 assumes it)."""

    def vel_w(self) -> np.ndarray:
        """v_{w,l}^w, Eq. (20)."""
        V, c, s, cg, sg = self.speed_mps, math.cos(self.chi), math.sin(self.chi), math.cos(self.gamma), math.sin(self.gamma)
        return np.array([V * c * cg, V * s * cg, -V * sg])

    def acc_w(self) -> np.ndarray:
        """a_{w,l}^w, Eq. (21) (V constant)."""
        V, c, s, cg, sg = self.speed_mps, math.cos(self.chi), math.sin(self.chi), math.cos(self.gamma), math.sin(self.gamma)
        cd, gd = self.chi_dot, self.gamma_dot
        return np.array(
            [
                -V * s * cg * cd - V * c * sg * gd,
                V * c * cg * cd - V * s * sg * gd,
                -V * cg * gd,
            ]
        )

    def R_lw(self) -> np.ndarray:
        """R_l^w = Rz(chi) Ry(gamma), Eq. (22)."""
        c, s, cg, sg = math.cos(self.chi), math.sin(self.chi), math.cos(self.gamma), math.sin(self.gamma)
        return np.array([[c * cg, -s, c * sg], [s * cg, c, s * sg], [-sg, 0.0, cg]])  # written out

    def omega_l(self) -> np.ndarray:
        """omega_{w,l}^l, Eq. (18)."""
        sg, cg = math.sin(self.gamma), math.cos(self.gamma)
        return np.array([-self.chi_dot * sg, self.gamma_dot, self.chi_dot * cg])

    def omega_dot_l(self) -> np.ndarray:
        """d/dt omega_{w,l}^l: Eq. (19) with the middle row the print lost (DESIGN.md)."""
        sg, cg = math.sin(self.gamma), math.cos(self.gamma)
        cd, cdd, gd, gdd = self.chi_dot, self.chi_ddot, self.gamma_dot, self.gamma_ddot
        return np.array([-cdd * sg - cd * gd * cg, gdd, cdd * cg - cd * gd * sg])
