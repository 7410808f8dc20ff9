"""The mission state machine's parameters (companion.control.mission), checked on creation.

Most come from the scenario's [mission] and [guidance] tables (cloudtrack.scenario); the rest
have defaults here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from cloudtrack.scenario import HOLDER_POLICIES, GuidanceConfig, MissionConfig

if TYPE_CHECKING:
    from companion.control.estimation import FitSettings

LOST_TIME_S = 10.0
"""Default: TRACK -> SEARCH after the gradient has been insignificant this long."""


def lone_weave(min_extent_m: float, lone_window_s: float, speed_mps: float,
               L1_m: float) -> tuple[float, float]:
    """(weave amplitude deg, wavelength m) of a lone searcher (search.py), derived.

    chi = leg + w cos(2 pi s / lambda) swings the UAV A = w lambda / 2 pi to either side, and
    over a whole period its samples spread A / sqrt 2 across the leg. The lone observer sees a
    direction once its window's samples spread twice the fit's floor e there
    (estimation.FitSettings), so A = 2 sqrt 2 e and one period per lone window, lambda = V T_L;
    the weave's peak turn rate (2 pi)^2 V A / lambda^2 must stay within half of Eq. (12)'s
    2 V / L1, so lambda >= 2 pi sqrt(A L1). The paper's world (e = 4 m, T_L = 8.4 s, L1 =
    80 m): 21.5 deg over 189 m."""
    amp_m = 2.0 * math.sqrt(2.0) * min_extent_m
    wavelength_m = max(speed_mps * lone_window_s, 2.0 * math.pi * math.sqrt(amp_m * L1_m))
    return math.degrees(2.0 * math.pi * amp_m / wavelength_m), wavelength_m


def release_tolerance_rad(speed_mps: float, L1_m: float, dt_s: float) -> float:
    """The split's heading tolerance (mission.py): Eq. (12)-(13) turn the leader at most
    2 V / L1, so its heading moves at most 2 V dt / L1 a control step, and a window of +- that
    cannot be stepped over. The paper's world at 25 Hz: 0.92 deg."""
    return 2.0 * speed_mps * dt_s / L1_m


LONE_WEAVE_DEG, WEAVE_WAVELENGTH_M = lone_weave(4.0, 8.4, 16.0, 80.0)
"""Defaults for a MissionParams made by hand: `lone_weave` for the paper's world."""
RELEASE_HEADING_TOL_RAD = release_tolerance_rad(16.0, 80.0, 0.04)
"""Default for a MissionParams made by hand: `release_tolerance_rad` for the paper's world."""


class MissionParamsError(ValueError):
    """A mission parameter out of range; `name` is the parameter."""

    def __init__(self, name: str, why: str):
        super().__init__(f"{name}: {why}")
        self.name = name


@dataclass(frozen=True)
class MissionParams:
    holder_policy: str
    """"last" or "first" UAV in formation order stays at a found maximum."""
    converge_time_s: float
    """A group has converged when its maximum estimates have agreed this long."""
    converge_tol_m: float
    """Tolerance on the maximum estimates' spread and on each follower's |p - p_d|."""
    cancel_scale: float
    """The searchers subtract this multiple of a found patch (Section 3.1)."""
    search_heading_deg: tuple[float, ...]
    """Forced-leg heading after the k-th release, wind frame, degrees."""
    search_leg_m: float
    """First leg L of the expanding-square search (search.py)."""
    significance: float
    """z: the gradient is used when |grad| exceeds z standard errors."""
    holding_radius_m: float
    """r_d."""
    lost_time_s: float = LOST_TIME_S
    """TRACK -> SEARCH after the gradient has been insignificant this long."""
    leave_margin_m: float | None = None
    """Forced-leg length past the found centre; None: r_d + sigma of the found patch."""
    lone_weave_deg: float = LONE_WEAVE_DEG
    """Heading weave of a group of one while it searches (0: straight legs)."""
    weave_wavelength_m: float = WEAVE_WAVELENGTH_M
    """Distance along a search leg of one weave period."""
    release_heading_tol_rad: float = RELEASE_HEADING_TOL_RAD
    """A converged group splits when its leader heads the release heading this closely."""

    def __post_init__(self) -> None:
        if self.holder_policy not in HOLDER_POLICIES:
            raise MissionParamsError(
                "holder_policy", f"must be one of {', '.join(HOLDER_POLICIES)}; got {self.holder_policy!r}"
            )
        for name in ("converge_time_s", "converge_tol_m", "cancel_scale", "search_leg_m",
                     "significance", "holding_radius_m", "lost_time_s", "weave_wavelength_m",
                     "release_heading_tol_rad"):
            if not getattr(self, name) > 0:
                raise MissionParamsError(name, f"must be > 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.lone_weave_deg < 90.0:
            raise MissionParamsError("lone_weave_deg", f"must be in [0, 90), got {self.lone_weave_deg!r}")
        if self.leave_margin_m is not None and not self.leave_margin_m > 0:
            raise MissionParamsError("leave_margin_m", f"must be > 0 or None, got {self.leave_margin_m!r}")
        object.__setattr__(self, "search_heading_deg", tuple(float(h) for h in self.search_heading_deg))

    @classmethod
    def from_config(cls, mission_cfg: MissionConfig, guidance_cfg: GuidanceConfig, *,
                    dt_s: float | None = None, fit: FitSettings | None = None) -> "MissionParams":
        """The scenario's [mission] and [guidance]; dt_s (the control period) derives the
        release tolerance, fit (estimation.FitSettings) the weave; without them, the paper
        world's; the rest keep their defaults."""
        V, L1 = float(guidance_cfg.speed_mps), float(guidance_cfg.L1_m)
        weave_deg, wavelength_m = (LONE_WEAVE_DEG, WEAVE_WAVELENGTH_M) if fit is None else \
            lone_weave(fit.min_extent_m, fit.lone.window_s, V, L1)
        return cls(
            holder_policy=mission_cfg.holder_policy,
            converge_time_s=mission_cfg.converge_time_s,
            converge_tol_m=mission_cfg.converge_tol_m,
            cancel_scale=mission_cfg.cancel_scale,
            search_heading_deg=tuple(mission_cfg.search_heading_deg),
            search_leg_m=mission_cfg.search_leg_m,
            significance=guidance_cfg.significance,
            holding_radius_m=guidance_cfg.holding_radius_m,
            lone_weave_deg=weave_deg,
            weave_wavelength_m=wavelength_m,
            release_heading_tol_rad=(RELEASE_HEADING_TOL_RAD if dt_s is None
                                     else release_tolerance_rad(V, L1, dt_s)),
        )
