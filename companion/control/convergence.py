"""Has a tracking group converged? A bounded window of its recent maximum estimates.

The group counts as converged on a maximum when its estimates p_m (Section 3.1) have stayed
within a tolerance of their mean for a while (the mission adds: with the formation in place all
that time). A measured gradient makes single estimates scatter by metres (sensor noise), so the
window compares the means of consecutive *bins* of estimates, WINDOW_BINS bins per
converge_time_s: noise averages out within a bin, a maximum estimate that drifts shows as bins
that disagree. The window keeps at most WINDOW_BINS + 1 bins, whatever the rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WINDOW_BINS = 8
"""Bins per converge_time_s (5 s bins for the paper's 40 s)."""


@dataclass(frozen=True)
class ConvergenceWindow:
    since_s: float
    """Start of the stretch over which the bin means have stayed within tolerance."""
    t_s: np.ndarray
    """(K,) start times of the closed bins."""
    p_m_w_m: np.ndarray
    """(K, 3) mean maximum estimate p_m of each closed bin, wind frame."""
    amplitude: np.ndarray
    """(K,) mean patch amplitude estimate (Eq. 23) of each closed bin."""
    sigma_m: np.ndarray
    """(K,) mean patch sigma estimate (Eq. 23) of each closed bin."""
    open_t_s: float | None = None
    """Start of the open bin (the end of the last closed one); None: since_s."""
    open_sum: np.ndarray | None = None
    """(5,) sums over the open bin of [p_m (3), amplitude, sigma]; None: an empty bin."""
    open_n: int = 0
    """Estimates in the open bin."""

    def __post_init__(self) -> None:
        if self.open_t_s is None:
            object.__setattr__(self, "open_t_s", float(self.since_s))
        if self.open_sum is None:
            object.__setattr__(self, "open_sum", np.zeros(5))

    def stable_for_s(self) -> float:
        """How long the closed bins have agreed (estimates in the open bin not yet judged)."""
        return self.open_t_s - self.since_s

    def center_w_m(self) -> np.ndarray:
        """Mean of the closed bins' maximum estimates."""
        return self.p_m_w_m.mean(axis=0)


def spread_m(p: np.ndarray) -> float:
    """Largest distance of an estimate (K, 3) from the estimates' mean."""
    return float(np.max(np.linalg.norm(p - p.mean(axis=0), axis=1)))


def add_estimate(window: ConvergenceWindow | None, t_s: float, p_m_w_m: np.ndarray,
                 amplitude: float, sigma_m: float, tol_m: float,
                 converge_time_s: float) -> ConvergenceWindow:
    """The window with the estimate at t_s. A bin closes once it spans converge_time_s /
    WINDOW_BINS; then the oldest bins are dropped (the stretch restarts at the oldest one kept)
    until all bin means lie within tol_m of their mean."""
    x = np.concatenate([np.asarray(p_m_w_m, dtype=float).reshape(3), [amplitude, sigma_m]])
    t_s = float(t_s)
    if window is None:
        return ConvergenceWindow(t_s, np.zeros(0), np.zeros((0, 3)), np.zeros(0), np.zeros(0),
                                 t_s, x, 1)
    total, n = window.open_sum + x, window.open_n + 1
    if t_s - window.open_t_s < converge_time_s / WINDOW_BINS:
        return ConvergenceWindow(window.since_s, window.t_s, window.p_m_w_m, window.amplitude,
                                 window.sigma_m, window.open_t_s, total, n)
    mean = total / n
    t = np.append(window.t_s, window.open_t_s)
    p = np.vstack([window.p_m_w_m, mean[:3]])
    first = 0
    while first < t.size - 1 and spread_m(p[first:]) > tol_m:
        first += 1
    since = window.since_s if first == 0 else float(t[first])
    return ConvergenceWindow(since, t[first:], p[first:],
                             np.append(window.amplitude, mean[3])[first:],
                             np.append(window.sigma_m, mean[4])[first:],
                             t_s, np.zeros(5), 0)
