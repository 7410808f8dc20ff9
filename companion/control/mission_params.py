"""The mission state machine's parameters (companion.control.mission), checked on creation.

Most come from the scenario's [mission] and [guidance] tables (cloudtrack.scenario); the rest
have defaults here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

from cloudtrack.scenario import HOLDER_POLICIES, GuidanceConfig, MissionConfig

if TYPE_CHECKING:
    from companion.control.fit_settings import FitSettings

PAPER_SIGMA_M = 120.0
"""The paper's patch width: the search's sigma for a MissionParams read without the field."""
LOST_TIME_S = 10.0
"""Default: TRACK -> SEARCH after the gradient has been insignificant this long."""


def lone_weave(min_extent_m: float, lone_window_s: float, speed_mps: float,
               L1_m: float, T_chi_s: float) -> tuple[float, float]:
    """(commanded weave amplitude deg, wavelength m) of a lone searcher (search.py), derived.

    chi = leg + w cos(2 pi s / lambda) swings the UAV A = w lambda / 2 pi to either side, and
    over a whole period its samples spread A / sqrt 2 across the leg. The lone observer sees a
    direction once its window's samples spread twice the fit's floor e there
    (fit_settings.FitSettings), so A = 2 sqrt 2 e and one period per lone window, lambda = V T_L;
    the weave's peak turn rate (2 pi)^2 V A / lambda^2 must stay within half of Eq. (12)'s
    2 V / L1, so lambda >= 2 pi sqrt(A L1).

    The leader does not fly the commanded heading but its response: Eq. (12) linearised turns
    it at k (chi_d - chi), k = 2 V / L1, through the rate filter (16) of time constant T_chi,
    so chi / chi_d = k / (k - omega^2 T_chi + j omega) at the weave's omega = 2 pi V / lambda
    (`heading_loop_gain`). The weave commanded is A's heading swing divided by that gain: the
    paper's world (e = 4 m, T_L = 8.4 s, L1 = 80 m, T_chi = 0.5 s) flies 21.5 deg over 189 m
    for gain 0.68, commanded 31.8 deg; commanded 21.5 deg it swung 14.5 deg, 7.6 m, and its
    samples spread less than e at half the weave's phases (README, the search)."""
    amp_m = 2.0 * math.sqrt(2.0) * min_extent_m
    wavelength_m = max(speed_mps * lone_window_s, 2.0 * math.pi * math.sqrt(amp_m * L1_m))
    gain = heading_loop_gain(2.0 * math.pi * speed_mps / wavelength_m, speed_mps, L1_m, T_chi_s)
    return math.degrees(2.0 * math.pi * amp_m / wavelength_m / gain), wavelength_m


def heading_loop_gain(omega_rps: float, speed_mps: float, L1_m: float, T_chi_s: float) -> float:
    """|chi / chi_d| of the leader's heading loop at angular frequency omega: Eq. (12) for small
    errors, chi_dot_r = k (chi_d - chi) with k = 2 V / L1, through Eq. (16), T_chi chi_ddot =
    chi_dot_r - chi_dot; so chi / chi_d = k / (T_chi s^2 + s + k) at s = j omega."""
    k = 2.0 * speed_mps / L1_m
    return k / abs(complex(k - omega_rps**2 * T_chi_s, omega_rps))


def search_spacing_m(sigma_m: float, cross_width_m: float) -> float:
    """Track spacing S of the expanding-square search (search.py: legs L, L, 2L, 2L, ... put
    neighbouring tracks L apart), derived: S = 2 sigma + W.

    A patch P = A/2 exp(-d^2 / sigma^2) (Eq. 23) is steepest at d = sigma / sqrt 2, |grad P| =
    (sqrt 2 / sigma) (A/2) e^(-1/2); at d = sigma it is still (2 / sigma) (A/2) e^(-1), 86 % of
    that. The group's slots sample a swath W wide across the track (W: the cross-track extent
    of its slots, 0 for one UAV), so tracks 2 sigma + W apart leave no point farther than sigma
    from a swath: every patch of width sigma or more is passed where its gradient is at least
    86 % of its steepest, and one the search does not see there stands out of the noise
    nowhere. A wider spacing could pass a patch in its flat tail; a narrower one only repeats
    ground. The paper's triangle (sigma 120 m, W 40 m): 280 m; its lone searcher 240 m."""
    if not (sigma_m > 0 and cross_width_m >= 0):
        raise ValueError(f"sigma must be > 0 and the width >= 0, got {sigma_m!r}, {cross_width_m!r}")
    return 2.0 * sigma_m + cross_width_m


def release_tolerance_rad(speed_mps: float, L1_m: float, dt_s: float) -> float:
    """The split's heading tolerance (mission.py): Eq. (12)-(13) turn the leader at most
    2 V / L1, so its heading moves at most 2 V dt / L1 a control step, and a window of +- that
    cannot be stepped over. The paper's world at 25 Hz: 0.92 deg."""
    return 2.0 * speed_mps * dt_s / L1_m


LONE_WEAVE_DEG, WEAVE_WAVELENGTH_M = lone_weave(4.0, 8.4, 16.0, 80.0, 0.5)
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
    search_leg_m: float | None
    """First leg L of the expanding-square search (search.py); None: derived per group,
    `search_spacing_m` of the scenario's narrowest patch width, `search_sigma_m`, and the
    group's cross-track width (`search_leg_for`)."""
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
    search_sigma_m: float | None = None
    """The narrowest patch width expected (the scenario's), for a derived search before any
    patch is found; None: the leg must be given."""
    slot_cross_m: tuple[float, ...] = ()
    """Cross-track offset (leader frame y, m) of each UAV's slot, UAV k at row k - 1: a group's
    swath width for the derived search spacing."""

    def __post_init__(self) -> None:
        if self.holder_policy not in HOLDER_POLICIES:
            raise MissionParamsError(
                "holder_policy", f"must be one of {', '.join(HOLDER_POLICIES)}; got {self.holder_policy!r}"
            )
        if self.search_leg_m is None and self.search_sigma_m is None:
            raise MissionParamsError("search_leg_m", "must be given when search_sigma_m is not")
        for name in ("search_leg_m", "search_sigma_m"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise MissionParamsError(name, f"must be > 0 or None, got {value!r}")
        for name in ("converge_time_s", "converge_tol_m", "cancel_scale",
                     "significance", "holding_radius_m", "lost_time_s", "weave_wavelength_m",
                     "release_heading_tol_rad"):
            if not getattr(self, name) > 0:
                raise MissionParamsError(name, f"must be > 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.lone_weave_deg < 90.0:
            raise MissionParamsError("lone_weave_deg", f"must be in [0, 90), got {self.lone_weave_deg!r}")
        if self.leave_margin_m is not None and not self.leave_margin_m > 0:
            raise MissionParamsError("leave_margin_m", f"must be > 0 or None, got {self.leave_margin_m!r}")
        object.__setattr__(self, "search_heading_deg", tuple(float(h) for h in self.search_heading_deg))
        object.__setattr__(self, "slot_cross_m", tuple(float(y) for y in self.slot_cross_m))

    def search_leg_for(self, members: tuple[int, ...]) -> float:
        """The search leg of a group of these UAVs: the scenario's, else `search_spacing_m` of
        the narrowest width the search must not miss, the scenario's (search_sigma_m), and the
        members' cross-track width.

        S = 2 sigma + W passes every patch of width sigma *or more* within sigma of a swath
        (`search_spacing_m`), so the spacing must come from the narrowest patch still to be
        found, not from those found: spaced for their mean, a square after releases from
        patches of 218 and 245 m (tracks 500-530 m apart) passed a 101 m patch 293 m off, in
        its flat tail (README, the seed-3 sample). Nor from the narrowest found: the found
        widths are estimates, 10-15 % narrow for a stacked group, and spaced for the narrowest
        of them the stacked layered cloud's lone searcher flew a square too slow to reach the
        third layer's patch in its 700 s (README, the seed-5 sample)."""
        if self.search_leg_m is not None:
            return self.search_leg_m
        y = [self.slot_cross_m[m - 1] for m in members if 0 < m <= len(self.slot_cross_m)]
        width = max(y) - min(y) if y else 0.0
        return search_spacing_m(self.search_sigma_m, width)

    def policy_holder(self, members: tuple[int, ...]) -> int:
        """The UAV of `members` (formation order) that holder_policy leaves at a maximum."""
        return members[-1] if self.holder_policy == "last" else members[0]

    def leave_margin_for(self, sigma_m: float) -> float:
        """How far past a found centre of width `sigma_m` the forced leg ends: leave_margin_m,
        else r_d + sigma (companion.control.mission, release policy)."""
        return self.holding_radius_m + sigma_m if self.leave_margin_m is None else self.leave_margin_m

    @classmethod
    def from_config(cls, mission_cfg: MissionConfig, guidance_cfg: GuidanceConfig, *,
                    dt_s: float | None = None, fit: FitSettings | None = None,
                    sigma_m: float | None = None,
                    offsets_l_m: Sequence[Sequence[float]] = ()) -> "MissionParams":
        """The scenario's [mission] and [guidance]; dt_s (the control period) derives the
        release tolerance, fit (fit_settings.FitSettings) the weave, sigma_m (the narrowest
        patch) and offsets_l_m (the formation's slots) the search spacing when
        `mission.search_leg` is 0; without them, the paper world's; the rest keep their
        defaults."""
        V, L1 = float(guidance_cfg.speed_mps), float(guidance_cfg.L1_m)
        weave_deg, wavelength_m = (LONE_WEAVE_DEG, WEAVE_WAVELENGTH_M) if fit is None else \
            lone_weave(fit.min_extent_m, fit.lone.window_s, V, L1,
                       float(guidance_cfg.T_chi_s))
        return cls(
            holder_policy=mission_cfg.holder_policy,
            converge_time_s=mission_cfg.converge_time_s,
            converge_tol_m=mission_cfg.converge_tol_m,
            cancel_scale=mission_cfg.cancel_scale,
            search_heading_deg=tuple(mission_cfg.search_heading_deg),
            search_leg_m=mission_cfg.search_leg_m or None,
            significance=guidance_cfg.significance,
            holding_radius_m=guidance_cfg.holding_radius_m,
            lone_weave_deg=weave_deg,
            weave_wavelength_m=wavelength_m,
            release_heading_tol_rad=(RELEASE_HEADING_TOL_RAD if dt_s is None
                                     else release_tolerance_rad(V, L1, dt_s)),
            search_sigma_m=PAPER_SIGMA_M if sigma_m is None else float(sigma_m),
            slot_cross_m=tuple(float(o[1]) for o in offsets_l_m),
        )
