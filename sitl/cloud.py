"""The true particle cloud: the sum of the Eq. (23) Gaussians, fixed in the wind frame, which
drifts with the wind (Section 2.2). The SITL needs the density only; the companion has its own
model of the field, gradients and all.

Scenario maxima are given in NED axes at t = 0 with the wind frame's origin at the NED origin;
the origin then moves as p_{n,w}^n(t) = v_{n,w}^n t. A maximum's wind-frame position is
p_m^w = R_n^w p_m^n(0), and a vehicle's is p^w = R_n^w (p^n - v t); the rotation preserves
distances, so Eq. (23) is evaluated as 1/2 A exp(-|p^n - v t - p_m^n(0)|^2 / sigma^2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cloudtrack.scenario import Scenario


@dataclass(frozen=True)
class ParticleCloud:
    maxima_ned0_m: np.ndarray
    """p_m,i in NED axes at t = 0, (M, 3)."""
    amplitude: np.ndarray
    """A of Eq. (23), (M,); the peak density is A / 2."""
    sigma_m: np.ndarray
    """sigma of Eq. (23), (M,)."""
    wind_ned_mps: np.ndarray
    """v_{n,w}^n, (3,)."""

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> "ParticleCloud":
        m = scenario.field.maxima
        return cls(
            maxima_ned0_m=np.array([x.position_ned_m for x in m], dtype=float).reshape(-1, 3),
            amplitude=np.array([x.amplitude for x in m], dtype=float),
            sigma_m=np.array([x.sigma_m for x in m], dtype=float),
            wind_ned_mps=np.asarray(scenario.wind.velocity_ned_mps, dtype=float),
        )

    def maxima_ned_m(self, t_s: float) -> np.ndarray:
        """Where the maxima are at time t_s, NED, (M, 3)."""
        return self.maxima_ned0_m + self.wind_ned_mps * t_s

    def density(self, pos_ned_m: np.ndarray, t_s: float) -> np.ndarray:
        """Eq. (23) summed over the maxima at positions (N, 3) -> (N,)."""
        d = np.asarray(pos_ned_m, dtype=float)[:, None, :] - self.maxima_ned_m(t_s)[None, :, :]
        r2 = np.einsum("nmk,nmk->nm", d, d)
        return (0.5 * self.amplitude * np.exp(-r2 / self.sigma_m**2)).sum(axis=1)
