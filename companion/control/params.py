"""What the laws need, read once from a scenario and the vehicle's parameters (`ControlParams`),
with what it works out once and keeps: each membership's fit (`GroupFit`) and each set of
cancelled patches' field. companion.control.tick, companion.control.group_gradient and the
mission orchestration read their constants here. Pure."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import numpy as np

from cloudtrack.scenario import AvoidanceConfig, GuidanceConfig, Scenario, VehicleConfig
from cloudtrack.sensor import SensorNoise
from companion.control import mission
from companion.control.fit_settings import FitLevel, FitSettings, tilted, ties_vertical
from companion.control.field import GaussianField
from companion.control.frames import WindFrame
from companion.control.safety import SafetyParams
from companion.control.speed_loop import SpeedLoopParams
from companion.control.weave import VerticalWeave, weaves


def formation_depth_m(offsets_l_m: np.ndarray, gamma_max_rad: float) -> float:
    """How far below its leader a slot of the formation can be: its offset down, plus its
    distance along the track times sin gamma_max where the leader climbs or dives (a slot
    ahead sits lower on a dive, one behind lower on a climb); 0 for slots all above."""
    x, z = offsets_l_m[:, 0], offsets_l_m[:, 2]
    return max(0.0, float(np.max(z + np.abs(x) * np.sin(gamma_max_rad))))


CACHED_PATCH_SETS = 16
"""ControlParams keeps the fields of at most this many sets of cancelled patches (a mission
has one per hand-off a group has seen)."""


@dataclass(frozen=True)


class ControlParams:
    """Everything the laws need, read once from a scenario (and the vehicle's parameters)."""

    guidance: GuidanceConfig
    gains: AvoidanceConfig
    limits: VehicleConfig
    """The vehicle's parameters (as read from it, or the scenario's): the allocation keeps its
    speed and rate limits."""
    speed_loop: SpeedLoopParams
    mission: mission.MissionParams
    wind: WindFrame
    offsets_l_m: np.ndarray
    """(N, 3) p_{l,f}^l of UAV ids 1..N (row k-1 is UAV k)."""
    truth: GaussianField | None
    """The cloud itself, for the oracle gradient; None: gradients are measured."""
    dt_s: float
    """Control period."""
    sensor: SensorNoise
    """The density sensor's noise model: each sample's variance in the fit."""
    fit: FitSettings
    """Windows and bandwidths of the measured gradient (fit_settings.FitSettings.derive)."""
    safety: SafetyParams | None = None
    """The safety filter's constants; None: Eq. (40) alone."""
    weave: VerticalWeave | None = None
    """The altitude weave and lock-in of groups whose slots cannot see g_z (weave.py); None:
    no weave (the oracle, which knows g_z)."""
    leader_floor_m: float = -np.inf
    """The lowest altitude (-z, NED) a virtual leader is led to: [safety] min_altitude plus
    the formation's depth below its leader (`formation_depth_m`)."""

    @classmethod
    def from_scenario(cls, scenario: Scenario,
                      vehicle: VehicleConfig | None = None) -> "ControlParams":
        """From a scenario; `vehicle`: the airframe as read from the autopilot, default the
        scenario's own [vehicle]."""
        vehicle = scenario.vehicle if vehicle is None else vehicle
        wind = WindFrame.from_config(scenario.wind)
        oracle = scenario.guidance.gradient == "oracle"
        speed_loop = SpeedLoopParams.from_config(vehicle)
        dt_s = 1.0 / float(scenario.run.rate_hz)
        d_s = float(scenario.safety.min_separation_m)
        fit = FitSettings.derive(
            min(float(m.sigma_m) for m in scenario.field.maxima),
            float(scenario.guidance.holding_radius_m), float(scenario.guidance.speed_mps),
            np.asarray(scenario.formation.offsets_l_m, dtype=float),
            float(scenario.guidance.significance))
        return cls(
            guidance=scenario.guidance,
            gains=scenario.avoidance,
            limits=vehicle,
            speed_loop=speed_loop,
            mission=mission.MissionParams.from_config(
                scenario.mission, scenario.guidance, dt_s=dt_s, fit=fit,
                sigma_m=min(float(m.sigma_m) for m in scenario.field.maxima),
                offsets_l_m=scenario.formation.offsets_l_m),
            wind=wind,
            offsets_l_m=np.asarray(scenario.formation.offsets_l_m, dtype=float),
            truth=GaussianField.from_maxima(scenario.field.maxima, wind) if oracle else None,
            dt_s=dt_s,
            sensor=SensorNoise.from_config(scenario.sensor),
            fit=fit,
            safety=SafetyParams.derive(d_s, vehicle, speed_loop, dt_s) if d_s > 0 else None,
            leader_floor_m=float(scenario.safety.min_altitude_m) + formation_depth_m(
                np.asarray(scenario.formation.offsets_l_m, dtype=float),
                scenario.guidance.gamma_max_rad),
            weave=None if oracle else VerticalWeave.derive(
                float(scenario.guidance.speed_mps), float(scenario.guidance.holding_radius_m),
                float(scenario.guidance.L2_m), float(scenario.guidance.T_gamma_s),
                min(float(m.sigma_m) for m in scenario.field.maxima), float(scenario.run.rate_hz),
                float(scenario.mission.converge_tol_m), float(scenario.guidance.significance),
                float(np.max(np.linalg.norm(np.asarray(scenario.formation.offsets_l_m, dtype=float),
                                            axis=1)))),
        )

    def leader_floor_w_m(self, t_s: float) -> float:
        """`leader_floor_m` as an altitude in the wind frame at t_s (-z_w: the two differ by
        the frame's vertical drift, in a wind with a vertical part)."""
        return self.leader_floor_m + float(self.wind.origin_ned(t_s)[2])

    def group_fit(self, members: tuple[int, ...]) -> "GroupFit":
        """What the measured gradient of a group of these members fits (FitSettings): worked
        out once per membership, which changes only at a hand-off."""
        cache = self._group_fits
        fit = cache.get(members)
        if fit is None:
            ids = np.asarray(members)
            offsets = self.offsets_l_m[ids - 1]
            fitted = self.fit.fitted_slots(offsets)
            fit = cache[members] = GroupFit(ids[fitted], self.fit.patch_levels(offsets),
                                            self.weave is not None
                                            and weaves(offsets[fitted], self.fit.min_extent_m),
                                            ties_vertical(offsets[fitted], self.fit.min_extent_m),
                                            tilted(offsets[fitted], self.fit.min_extent_m))
        return fit

    @cached_property
    def _group_fits(self) -> dict[tuple[int, ...], "GroupFit"]:
        return {}

    def cancelled_fields(self, group: mission.GroupState) -> tuple[GaussianField, GaussianField | None]:
        """`cancelled_field(group)` and, with the oracle, the cloud minus it: built once per
        set of cancelled patches (it changes at a hand-off)."""
        key = tuple((*p.center_w_m.tolist(), p.amplitude, p.sigma_m) for p in group.cancelled)
        cache = self._cancel_fields
        fields = cache.get(key)
        if fields is None:
            if len(cache) >= CACHED_PATCH_SETS:
                cache.clear()
            cancel = cancelled_field(group)
            sensed = None if self.truth is None or not group.cancelled else _combined(self.truth, cancel)
            fields = cache[key] = (cancel, sensed)
        return fields

    @cached_property
    def _cancel_fields(self) -> dict[tuple, tuple[GaussianField, GaussianField | None]]:
        return {}

    def offsets_for(self, uav_ids: Sequence[int], holders: Sequence[bool]) -> np.ndarray:
        """Each UAV's formation offset; a holder flies on its own leader with offset 0
        (DESIGN.md: with its offset it would circle at |r_d e_r + offset|, not r_d)."""
        off = self.offsets_l_m[np.asarray(uav_ids, dtype=int) - 1].copy()
        off[np.asarray(holders, dtype=bool)] = 0.0
        return off


@dataclass(frozen=True)


class GroupFit:
    """A group's measured-gradient fit settings (ControlParams.group_fit)."""

    fitted_ids: np.ndarray
    """The UAV ids whose samples enter the fit (FitSettings.fitted_slots)."""
    patch_levels: tuple[FitLevel, ...]
    """Remark 5's observer's windows for the group's slots (FitSettings.patch_levels)."""
    weaves: bool = False
    """The fitted slots' cross-track offsets lie on a line (weave.weaves): as a holder the
    leader weaves its altitude and the lock-in, not its own fit, gives g_z."""
    ties_vertical: bool = False
    """The fitted slots fly too few tracks for the free 3-D model (fit_settings.ties_vertical):
    the fit takes the vertical curvature for the horizontal one across the gradient."""
    tilted: bool = False
    """The fitted slots sweep a plane tilted about their track (fit_settings.tilted): the fit
    takes each sample where the vertical through it meets the samples' plane."""


def cancelled_field(group: mission.GroupState) -> GaussianField:
    """The repulsive patches of Section 3.1 the group subtracts: -cancel_scale x each found one."""
    if not group.cancelled:
        return GaussianField.empty()
    return GaussianField.empty().with_patches(
        np.array([p.center_w_m for p in group.cancelled]),
        -np.array([p.amplitude for p in group.cancelled]),
        np.array([p.sigma_m for p in group.cancelled]),
    )


def _combined(a: GaussianField, b: GaussianField) -> GaussianField:
    return a.with_patches(b.centers_w_m, b.amplitudes, b.sigmas_m)
