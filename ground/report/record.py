"""What a run leaves to report on: the UAVs' paths, the true and the found maxima, the wind.

A `RunRecord` is made by the offline simulation directly and by `record_from_tlog` from a
MAVLink run. Positions are kept as flown (NED); `pos_w_m()` gives them in the wind frame of
Section 2.2, p^w = R_n^w (p^n - v_{n,w}^n t), whose origin is the NED origin at t = 0
(DESIGN.md, "Frames and units").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


class RunRecordError(ValueError):
    """Arrays of a run record that do not fit together."""


@dataclass(frozen=True)
class HolderRecord:
    uav: int
    """System id of the UAV that stays at the maximum."""
    center_w_m: np.ndarray
    """The maximum as the swarm estimated it, wind frame, shape (3,)."""
    t_found_s: float
    """Sim time of the hand-off."""


@dataclass(frozen=True)
class RunRecord:
    t_s: np.ndarray
    """(T,) sim time of each sample, increasing."""
    pos_ned_m: np.ndarray
    """(T, N, 3) UAV positions, NED; NaN where unknown."""
    uav_ids: np.ndarray
    """(N,) system ids, in the order of pos_ned_m's second axis."""
    R_wn: np.ndarray
    """(3, 3) R_w^n: rotates wind-frame vectors into NED."""
    wind_vel_ned_mps: np.ndarray
    """(3,) v_{n,w}^n, the wind frame's constant drift."""
    maxima_true_w_m: np.ndarray
    """(M, 3) the true maxima, wind frame."""
    holders: tuple[HolderRecord, ...]
    """Hand-offs in the order they happened."""
    r_d_m: float
    """Holding radius."""
    r_o_m: float
    """Radius of the repulsive potential (Eq. 37)."""
    converged_t_s: float | None
    """When the formation first formed (companion.control.orchestration.formed, the daemons'
    `ct:formed`); None if it never did."""
    wall_time_s: float | None
    """Wall-clock duration of the run; None if unknown."""
    d_s_m: float = 0.0
    """The safety layer's minimum separation d_s (scenario `[safety] min_separation`); 0: off."""
    unsafe_events: int = 0
    """Times a UAV's safety filter found no command keeping d_s (each onset once): counted by the
    offline simulation, or the daemons' `ct:unsafe` lines in a MAVLink run's tlog."""

    def __post_init__(self) -> None:
        arrays = {
            "t_s": np.asarray(self.t_s, dtype=float).reshape(-1),
            "pos_ned_m": np.asarray(self.pos_ned_m, dtype=float),
            "uav_ids": np.asarray(self.uav_ids, dtype=int).reshape(-1),
            "R_wn": np.asarray(self.R_wn, dtype=float),
            "wind_vel_ned_mps": np.asarray(self.wind_vel_ned_mps, dtype=float).reshape(3),
            "maxima_true_w_m": np.asarray(self.maxima_true_w_m, dtype=float).reshape(-1, 3),
        }
        T, N = arrays["t_s"].shape[0], arrays["uav_ids"].shape[0]
        if arrays["pos_ned_m"].shape != (T, N, 3):
            raise RunRecordError(
                f"pos_ned_m has shape {arrays['pos_ned_m'].shape}, expected (T, N, 3) = ({T}, {N}, 3)"
            )
        if arrays["R_wn"].shape != (3, 3):
            raise RunRecordError(f"R_wn has shape {arrays['R_wn'].shape}, expected (3, 3)")
        if T > 1 and np.any(np.diff(arrays["t_s"]) <= 0):
            raise RunRecordError("t_s must increase strictly")
        for name, a in arrays.items():
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "holders", tuple(self.holders))

    @classmethod
    def for_scenario(cls, scenario: Any, t_s: np.ndarray, pos_ned_m: np.ndarray,
                     uav_ids: np.ndarray, holders: tuple[HolderRecord, ...] | list[HolderRecord],
                     converged_t_s: float | None, wall_time_s: float | None,
                     unsafe_events: int = 0) -> "RunRecord":
        """Wind, true maxima, r_d and r_o from a cloudtrack.scenario.Scenario; the scenario's
        maxima are NED at t = 0, so in the wind frame p^w = R_n^w p^n."""
        R_wn = scenario.wind.R_wn
        maxima_ned = np.array([m.position_ned_m for m in scenario.field.maxima], dtype=float)
        return cls(
            t_s=t_s,
            pos_ned_m=pos_ned_m,
            uav_ids=uav_ids,
            R_wn=R_wn,
            wind_vel_ned_mps=scenario.wind.velocity_ned_mps,
            maxima_true_w_m=maxima_ned.reshape(-1, 3) @ np.asarray(R_wn),
            holders=tuple(holders),
            r_d_m=scenario.guidance.holding_radius_m,
            r_o_m=scenario.avoidance.r_o,
            converged_t_s=converged_t_s,
            wall_time_s=wall_time_s,
            d_s_m=scenario.safety.min_separation_m,
            unsafe_events=unsafe_events,
        )

    @property
    def n_uav(self) -> int:
        return int(self.uav_ids.shape[0])

    @property
    def sim_time_s(self) -> float:
        """Sim time spanned by the record."""
        return float(self.t_s[-1] - self.t_s[0]) if self.t_s.size else 0.0

    def pos_w_m(self) -> np.ndarray:
        """(T, N, 3) positions in the wind frame: R_n^w (p^n - v_{n,w}^n t)  (Eq. 2 inverted)."""
        drift = self.t_s[:, None, None] * self.wind_vel_ned_mps
        return (self.pos_ned_m - drift) @ self.R_wn  # row vectors: x R_w^n = (R_n^w x^T)^T

    def uav_index(self, uav: int) -> int:
        """Column of `uav` (a system id) in pos_ned_m."""
        hits = np.flatnonzero(self.uav_ids == uav)
        if hits.size == 0:
            raise RunRecordError(f"UAV {uav} is not in this record (UAVs {self.uav_ids.tolist()})")
        return int(hits[0])
