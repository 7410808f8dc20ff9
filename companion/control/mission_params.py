"""The mission state machine's parameters (companion.control.mission), checked on creation.

Most come from the scenario's [mission] and [guidance] tables (cloudtrack.scenario); the rest
have defaults here.
"""

from __future__ import annotations

from dataclasses import dataclass

from cloudtrack.scenario import HOLDER_POLICIES, GuidanceConfig, MissionConfig

LOST_TIME_S = 10.0
"""Default: TRACK -> SEARCH after the gradient has been insignificant this long."""
LONE_WEAVE_DEG = 25.0
WEAVE_WAVELENGTH_M = 160.0
"""Default weave of a lone searcher (search.py): about +-11 m across its track, at most
0.27 rad/s of turn rate at 16 m/s."""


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

    def __post_init__(self) -> None:
        if self.holder_policy not in HOLDER_POLICIES:
            raise MissionParamsError(
                "holder_policy", f"must be one of {', '.join(HOLDER_POLICIES)}; got {self.holder_policy!r}"
            )
        for name in ("converge_time_s", "converge_tol_m", "cancel_scale", "search_leg_m",
                     "significance", "holding_radius_m", "lost_time_s", "weave_wavelength_m"):
            if not getattr(self, name) > 0:
                raise MissionParamsError(name, f"must be > 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.lone_weave_deg < 90.0:
            raise MissionParamsError("lone_weave_deg", f"must be in [0, 90), got {self.lone_weave_deg!r}")
        if self.leave_margin_m is not None and not self.leave_margin_m > 0:
            raise MissionParamsError("leave_margin_m", f"must be > 0 or None, got {self.leave_margin_m!r}")
        object.__setattr__(self, "search_heading_deg", tuple(float(h) for h in self.search_heading_deg))

    @classmethod
    def from_config(cls, mission_cfg: MissionConfig,
                    guidance_cfg: GuidanceConfig) -> "MissionParams":
        """The scenario's [mission] and [guidance]; the rest keep their defaults."""
        return cls(
            holder_policy=mission_cfg.holder_policy,
            converge_time_s=mission_cfg.converge_time_s,
            converge_tol_m=mission_cfg.converge_tol_m,
            cancel_scale=mission_cfg.cancel_scale,
            search_heading_deg=tuple(mission_cfg.search_heading_deg),
            search_leg_m=mission_cfg.search_leg_m,
            significance=guidance_cfg.significance,
            holding_radius_m=guidance_cfg.holding_radius_m,
        )
