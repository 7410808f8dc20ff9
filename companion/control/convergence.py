"""Has a tracking group converged? A bounded window of its recent maximum estimates.

The group counts as converged on a maximum when its estimates p_m (Section 3.1) have stayed
within a tolerance of their mean for a while (the mission adds: with the formation in place all
that time). The window keeps one estimate per `converge_time_s / WINDOW_SAMPLES`, so at most
WINDOW_SAMPLES + 1 of them, and checks every new estimate, kept or not, against the kept ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WINDOW_SAMPLES = 40
"""Estimates kept per converge_time_s."""


@dataclass(frozen=True)
class ConvergenceWindow:
    since_s: float
    """Start of the stretch over which the estimates have stayed within tolerance."""
    t_s: np.ndarray
    """(K,) times of the kept estimates."""
    p_m_w_m: np.ndarray
    """(K, 3) maximum estimates p_m, wind frame."""
    amplitude: np.ndarray
    """(K,) patch amplitude estimates (Eq. 23)."""
    sigma_m: np.ndarray
    """(K,) patch sigma estimates (Eq. 23)."""

    def stable_for_s(self, t_s: float) -> float:
        """How long the estimates have stayed within tolerance at time t_s."""
        return t_s - self.since_s


def spread_m(p: np.ndarray) -> float:
    """Largest distance of an estimate (K, 3) from the estimates' mean."""
    return float(np.max(np.linalg.norm(p - p.mean(axis=0), axis=1)))


def add_estimate(window: ConvergenceWindow | None, t_s: float, p_m_w_m: np.ndarray,
                 amplitude: float, sigma_m: float, tol_m: float,
                 converge_time_s: float) -> ConvergenceWindow:
    """The window with the estimate at t_s: the oldest estimates are dropped (and the stretch
    restarts at the oldest one kept) until all lie within tol_m of their mean."""
    now = (np.array([float(t_s)]), np.asarray(p_m_w_m, dtype=float).reshape(1, 3),
           np.array([float(amplitude)]), np.array([float(sigma_m)]))
    if window is None:
        return ConvergenceWindow(float(t_s), *now)
    stored = (window.t_s, window.p_m_w_m, window.amplitude, window.sigma_m)
    merged = [np.concatenate([a, b]) for a, b in zip(stored, now)]
    first = 0
    while first < merged[1].shape[0] - 1 and spread_m(merged[1][first:]) > tol_m:
        first += 1
    if t_s - window.t_s[-1] < converge_time_s / WINDOW_SAMPLES:  # checked, not kept
        merged = [a[:-1] for a in merged]
        if first >= merged[0].shape[0]:
            return ConvergenceWindow(float(t_s), *now)
    kept = [a[first:] for a in merged]
    since = window.since_s if first == 0 else float(kept[0][0])
    return ConvergenceWindow(since, *kept)
