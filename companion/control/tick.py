"""One control tick (DESIGN.md, "One control tick"): the chain the daemon and the offline
simulation share, so that both fly exactly the same laws.

Two halves, because on the wire they run on different nodes:

- `group_tick` (the group's leader node): gradient at the virtual leader (oracle or measured,
  minus the group's cancelled patches) -> mission state machine -> the leader's next state
  (Eq. 11-26, or a search heading).
- `follower_tick` (every UAV, vectorised over any number of them): desired p, v, a (Eq. 8-10)
  -> Eq. (40) with the neighbours as obstacles -> around holders' circles by rule
  (companion.control.safety.roundabout) -> the safety filter (companion.control.safety:
  unchanged unless a pair is at risk) -> Eq. (34) -> throttle from the speed loop
  (`follower_command`: the same, with the speed loop's next state left until asked for).

Pure: no I/O, no clock; time comes in the states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Sequence

import numpy as np

from cloudtrack.scenario import AvoidanceConfig, GuidanceConfig, Scenario, VehicleConfig
from cloudtrack.sensor import SensorNoise
from companion.control import avoidance, guidance, mission
from companion.control.allocation import (
    BodyRateCommand,
    body_rate_command_one,
    body_rate_commands,
    commanded_acceleration,
    commanded_acceleration_one,
)
from companion.control.estimation import (
    FitLevel,
    FitSettings,
    GradientEstimate,
    SampleWindow,
    empty_window,
    estimate_gradient_adaptive,
    estimate_gradient_patch_adaptive,
    oracle_gradient,
)
from companion.control.encoders import RateEncoder
from companion.control.field import GaussianField
from companion.control.formation import FormationTarget, desired_states
from companion.control.frames import WindFrame, flight_path_angle
from companion.control.leader import LeaderState
from companion.control.safety import Rings, SafetyParams, SafetyResult, filter_acceleration
from companion.control.safety.roundabout import route_around_rings
from companion.control.speed_loop import (
    SpeedLoopParams,
    SpeedLoopState,
    SpeedLoopStep,
    speed_loop_throttle,
)
from companion.control.weave import VerticalWeave, lockin, weaves, with_vertical


PATCH_MIN_DENSITY_SNR = 5.0
"""The patch observer's estimate counts only where the fitted density exceeds this many sensor
noise standard deviations (there: the log of a reading is biased by less than 1 / 2 x 5^2 = 2 %
of its value, its noise Var / P^2 at most 4 %)."""
CACHED_PATCH_SETS = 16
"""ControlParams keeps the fields of at most this many sets of cancelled patches (a mission
has one per hand-off a group has seen)."""
FREE_FIT_MIN_UAVS = 3
"""A free quadratic fit needs three tracks across the path; smaller groups use the patch
observer once a patch width is known."""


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
    """Windows and bandwidths of the measured gradient (estimation.FitSettings.derive)."""
    safety: SafetyParams | None = None
    """The safety filter's constants; None: Eq. (40) alone."""
    weave: VerticalWeave | None = None
    """The altitude weave and lock-in of groups whose slots cannot see g_z (weave.py); None:
    no weave (the oracle, which knows g_z)."""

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
            weave=None if oracle else VerticalWeave.derive(
                float(scenario.guidance.speed_mps), float(scenario.guidance.holding_radius_m),
                float(scenario.guidance.L2_m), float(scenario.guidance.T_gamma_s),
                min(float(m.sigma_m) for m in scenario.field.maxima), float(scenario.run.rate_hz),
                float(scenario.mission.converge_tol_m), float(scenario.guidance.significance),
                float(np.max(np.linalg.norm(np.asarray(scenario.formation.offsets_l_m, dtype=float),
                                            axis=1)))),
        )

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
                                            and weaves(offsets[fitted], self.fit.min_extent_m))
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

    def samples(self, uav_id: np.ndarray) -> np.ndarray:
        """(K,) bool: which of a window's samples (their UAV ids) are the fitted UAVs'."""
        ids = self.fitted_ids.tolist()
        mine = uav_id == ids[0]
        for u in ids[1:]:
            mine |= uav_id == u
        return mine


# --------------------------------------------------------------------------- group (leader node)


def sample_window(params: ControlParams, n_uav: int) -> SampleWindow:
    """An empty window for the samples of n_uav UAVs over the longest window a fit takes
    (params.fit.max_window_s) at the control rate."""
    age = max(params.fit.max_window_s, 0.0 if params.weave is None else params.weave.window_s)
    return empty_window(age, int(round(age / params.dt_s)) * n_uav + n_uav)


def cancelled_field(group: mission.GroupState) -> GaussianField:
    """The repulsive patches of Section 3.1 the group subtracts: -cancel_scale x each found one."""
    if not group.cancelled:
        return GaussianField.empty()
    return GaussianField.empty().with_patches(
        np.array([p.center_w_m for p in group.cancelled]),
        -np.array([p.amplitude for p in group.cancelled]),
        np.array([p.sigma_m for p in group.cancelled]),
    )


def group_gradient(group: mission.GroupState, leader: LeaderState, params: ControlParams,
                   window: SampleWindow | None) -> GradientEstimate:
    """The gradient the group follows, at its leader: the cloud minus its cancelled patches.

    Oracle: analytic, exact, standard error 0 (the paper's own simulation, Section 6: the
    leader follows it from t = 0); once patches are cancelled, the standard error their
    estimates leave (`_cancel_stderr`). Measured: the local quadratic fit over the group members'
    recent samples (estimation.py), each weighted by its variance under the sensor's noise model
    (taken at the raw reading) and corrected by the cancelled patches' modelled density, its
    standard error widened by theirs (`_with_cancel_stderr`).
    """
    cancel, sensed = params.cancelled_fields(group)
    if params.truth is not None:
        if sensed is None:
            return oracle_gradient(params.truth, leader.pos_w_m)
        exact = oracle_gradient(sensed, leader.pos_w_m)
        return replace(exact, stderr_w=np.full(3, _cancel_stderr(cancel, leader.pos_w_m,
                                                                   params.mission.cancel_scale)))
    if window is None:
        raise ValueError("measured gradients need a sample window")
    fit = params.group_fit(group.members)
    recent = _recent(window, leader.t_s, params.fit.max_window_s
                     if params.weave is None or weave_since_s(group, fit) is None
                     else max(params.fit.max_window_s, params.weave.window_s))
    ids = window.uav_id[recent]
    mine = fit.samples(ids)
    pos = window.pos_w_m[recent][mine]
    raw = window.value[recent][mine]
    var = params.sensor.variance(raw)
    values = raw + (cancel.density(pos) if group.cancelled else 0.0)  # negative patches
    own = SampleWindow(window.t_s[recent][mine], pos, values, ids[mine],
                       window.max_age_s, window.capacity)
    few = len(group.members) < FREE_FIT_MIN_UAVS
    sigma = _patch_width_prior(group)
    if few and sigma is not None:
        # Remark 5's observer: one or two UAVs sample one or two tracks (a lone UAV on its
        # circle flies a level set of the field), along which a free quadratic cannot tell the
        # cross-track slope from the curvature; a Gaussian's curvature (the patch width:
        # fitted where the samples tell it, else this prior) can.
        est = _patch_fit(own, leader, sigma, params, fit, var)
        if est is not None:
            return _with_cancel_stderr(_vertical(est, own, var, group, leader, fit, params),
                                       group, cancel, leader.pos_w_m, params)
        # the log-density model holds only well above the noise; below it the density model
        # does, as far as the samples' spread (a weaving searcher's) lets it see
    est = estimate_gradient_adaptive(own, leader.pos_w_m, leader.t_s, params.fit, var)
    expected = params.mission.search_sigma_m
    if few and sigma is None and expected is not None and not est.significant(params.mission.significance):
        # no patch found yet, so no width measured: where the free fit cannot see (the level
        # set of a UAV alone from the start: one ArduPlane at V 16 on r_d 100 had it
        # significant for 12 s of each lap, lost every 25 s and never held), the observer
        # takes the width the scenario expects (search_sigma_m, the narrowest), and only
        # there, so that the free fit decides wherever the samples' spread lets it
        patch = _patch_fit(own, leader, float(expected), params, fit, var)
        if patch is not None and patch.snr > est.snr:
            est = patch
    return _with_cancel_stderr(_vertical(est, own, var, group, leader, fit, params),
                               group, cancel, leader.pos_w_m, params)


def _recent(window: SampleWindow, t_s: float, max_age_s: float) -> slice:
    """The window's samples no older than max_age_s at t_s, the only ones a group's fits and
    lock-in read (the window, oldest first, keeps the longest of them for every UAV): its last
    ones, by the test the fits apply (estimation._recent, weave.lockin), so that they see the
    same samples."""
    return slice(window.n_samples - int(np.count_nonzero((t_s - window.t_s) <= max_age_s)), None)


def _vertical(est: GradientEstimate, own: SampleWindow, var: np.ndarray,
              group: mission.GroupState, leader: LeaderState, fit: "GroupFit",
              params: ControlParams) -> GradientEstimate:
    """A weaving group's estimate (`weave_since_s`) with g_z from its lock-in (weave.py),
    carried to the leader's altitude with the patch width prior's curvature; every other
    group's unchanged.

    Only a holder weaves. Its lock-in takes the samples since its hand-off: its window then
    holds one circle, the holder's own, where the lock-in's model holds; its own fit's g_z is
    not used (the weave spans altitude; the lock-in separates it from the circle's harmonics).
    A group follows its own fit while it searches and tracks, and hands off on it. A tracking
    group that wove instead, its own fit's g_z dropped, on
    vert7: its lock-in, offered samples of the approach, of the turn onto the circle and of a
    leader whose altitude nothing held while it wove, read 9-20 standard errors off at its
    first windows on the paper-measured world (the leader climbed 19 m in 8 s on one), its
    found centres lay 6-16 m off their maxima's altitude, and the ten UAVs, whose own fit sees
    g_z in 169 ticks of their first 160 s, handed off 28 s later."""
    since = weave_since_s(group, fit)
    if since is None or params.weave is None:
        return est
    if est.vertical_observable:
        est = replace(est, grad_w=np.array([est.grad_w[0], est.grad_w[1], 0.0]),
                      stderr_w=np.array([est.stderr_w[0], est.stderr_w[1], math.inf]),
                      vertical_observable=False)
    slope = lockin(own, leader.pos_w_m, leader.t_s, params.weave, var, since)
    sigma = _patch_width_prior(group)
    return with_vertical(est, slope, float(leader.pos_w_m[2]),
                         params.weave.sigma_m if sigma is None else sigma)


def weave_since_s(group: mission.GroupState, fit: "GroupFit") -> float | None:
    """Since when a group weaves its altitude and its lock-in takes samples: a weaving holder
    since its hand-off; None for every other group, which follows its own fit."""
    if not fit.weaves or group.phase is not mission.Phase.HOLD or group.holding is None:
        return None
    return group.holding.t_found_s


def weave_gamma_rad(group: mission.GroupState, grad: GradientEstimate, t_s: float,
                    params: ControlParams) -> float:
    """The flight-path angle a group's leader adds for its altitude weave at t_s: 0 for a group
    that does not weave (`weave_since_s`), else weave.VerticalWeave.gamma_rad at the amplitude
    the density measured at the leader asks for."""
    if params.weave is None:
        return 0.0
    fit = params.group_fit(group.members)
    if weave_since_s(group, fit) is None:
        return 0.0
    density = grad.density
    var = float(params.sensor.variance(density)) if math.isfinite(density) else math.inf
    amplitude = params.weave.amplitude_m(density, var, int(fit.fitted_ids.size))
    return params.weave.gamma_rad(t_s, amplitude)


def _patch_fit(own: SampleWindow, leader: LeaderState, sigma_m: float, params: ControlParams,
               fit: "GroupFit", var: np.ndarray) -> GradientEstimate | None:
    """Remark 5's known-curvature observer for a patch of width sigma_m, or None where the
    density it sees is too close to the noise for its log-density model."""
    est = estimate_gradient_patch_adaptive(own, leader.pos_w_m, leader.t_s, sigma_m,
                                           params.fit, fit.patch_levels, var)
    noise = math.sqrt(float(params.sensor.variance(est.density))) if math.isfinite(est.density) else math.inf
    return est if est.density > PATCH_MIN_DENSITY_SNR * noise else None


def _with_cancel_stderr(est: GradientEstimate, group: mission.GroupState, cancel: GaussianField,
                        pos_w_m: np.ndarray, params: ControlParams) -> GradientEstimate:
    """A measured gradient of the field minus the cancelled patches carries their uncertainty
    too (`_cancel_stderr`, independent of the sensor's, so added in quadrature): without it a
    search released from a patch of sigma 228 m estimated 1 % narrow acquired the residue's
    slope 310 m out (snr ~ 4 on the sensor noise alone, ~ 1.4 with the patch's margin),
    followed it outwards and lost it, again and again, and never searched for the next
    patch."""
    if not group.cancelled:
        return est
    c = _cancel_stderr(cancel, pos_w_m, params.mission.cancel_scale)
    return replace(est, stderr_w=np.sqrt(np.asarray(est.stderr_w, dtype=float) ** 2 + c * c))


def _cancel_stderr(cancel: GaussianField, pos_w_m: np.ndarray, cancel_scale: float) -> float:
    """Per-component standard error of a gradient that subtracts the found patches: what the
    patches' own uncertainty leaves. They are estimates, subtracted cancel_scale times over
    because they are known only so well (Section 3.1; mission.py), so the gradient of the
    subtracted field is uncertain by the margin (1 - 1 / cancel_scale) of it: where that
    outweighs the rest, an exact gradient leads into the residue of an imperfect cancellation
    (a sigma 1 % short leaves a positive ring 400 m out), not to a maximum."""
    margin = max(1.0 - 1.0 / cancel_scale, 0.0)
    return margin * float(np.linalg.norm(cancel.gradient(pos_w_m))) / math.sqrt(3.0)


def _patch_width_prior(group: mission.GroupState) -> float | None:
    """sigma of the patch a lone UAV holds, else the mean of the patches found so far."""
    if group.holding is not None:
        return float(group.holding.sigma_m)
    if group.cancelled:
        return float(np.mean([p.sigma_m for p in group.cancelled]))
    return None


def _combined(a: GaussianField, b: GaussianField) -> GaussianField:
    return a.with_patches(b.centers_w_m, b.amplitudes, b.sigmas_m)


@dataclass(frozen=True)
class GroupTick:
    step: mission.MissionStep
    """The group's successor(s) and the events of this tick."""
    leader: LeaderState
    """The (remaining) group's leader at t + dt."""
    grad: GradientEstimate


def group_tick(group: mission.GroupState, leader: LeaderState, formation_error_m: float,
               params: ControlParams, window: SampleWindow | None,
               handoff_request: int | None = None,
               present: frozenset[int] | None = None) -> GroupTick:
    """One mission step and one leader step for a group (`present`: the members whose states
    are fresh, None: all). A holder split off by a hand-off gets no leader here:
    companion.control.orchestration starts one from the holder's own state
    (`leader_from_vehicle`)."""
    grad = group_gradient(group, leader, params, window)
    density = grad.density if math.isfinite(grad.density) else 0.0
    obs = mission.GroupObservation(leader.t_s, leader, grad, density, formation_error_m, present)
    step = mission.step_group(group, obs, params.mission, handoff_request)
    command = mission.leader_command(step.groups[0], obs, params.mission)
    bias = weave_gamma_rad(step.groups[0], grad, leader.t_s, params)
    if isinstance(command, mission.TrackGradient):
        nxt = guidance.track_gradient(leader, command.grad_w, params.guidance, params.dt_s, bias)
    else:
        nxt = guidance.fly_heading(leader, command.chi_d_rad, command.gamma_d_rad,
                                   params.guidance, params.dt_s, bias)
    return GroupTick(step, nxt, grad)


def leader_from_vehicle(pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray, t_s: float,
                        params: ControlParams) -> LeaderState:
    """A leader where a vehicle is, flying where it flies (wind frame), at the guidance speed:
    a holder's own leader starts from its state so that nothing jumps."""
    pos_w = params.wind.pos_from_ned(np.asarray(pos_ned_m, dtype=float), t_s)
    v_w = params.wind.vel_from_ned(np.asarray(vel_ned_mps, dtype=float))
    chi = math.atan2(v_w[1], v_w[0])
    gamma = math.asin(float(np.clip(-v_w[2] / max(np.linalg.norm(v_w), 1e-9), -1.0, 1.0)))
    gamma = float(np.clip(gamma, -params.guidance.gamma_max_rad, params.guidance.gamma_max_rad))
    return guidance.initial_leader(pos_w, chi, gamma, params.guidance.speed_mps, t_s)


# --------------------------------------------------------------------------- followers


@dataclass(frozen=True)
class OwnState:
    """The followers' measured states, (N, ...) arrays.

    Which V is which (Section 2.2): the paper's follower model, Eq. (27)-(33), is the motion
    relative to the air mass, i.e. in the wind frame, where the cloud is static and a fixed-wing
    flies its airspeed. The wind w is constant, so accelerations are the same in NED and in the
    wind frame, and every velocity difference (Eq. 40's v_i - v_o,j, v_i - v_d,i) too: Eq. (40)
    reads the ground velocities as they are. Eq. (33)-(34)'s V and the velocity frame R_v^n are
    the airspeed's (the plane's own speed and its path through the air), so are the speed
    limits, the speed loop's V and the flight-path angle of its longitudinal model.
    """

    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    """(N, 3) ground velocity, m/s."""
    R_vn: np.ndarray
    """(N, 3, 3) velocity frame -> NED: x along the airspeed vector (the SITL's body frame is
    the velocity frame)."""
    speed_mps: np.ndarray
    """(N,) V: the airspeed |v - w|, m/s."""
    wind_ned_mps: np.ndarray
    """(N, 3) w: the wind the followers fly in, m/s (the scenario's on the built-in SITL; an
    autopilot's own wind estimate would enter here)."""

    @property
    def air_vel_ned_mps(self) -> np.ndarray:
        """(N, 3) v - w: the velocity through the air mass, NED axes, m/s."""
        return self.vel_ned_mps - self.wind_ned_mps

    @classmethod
    def flying(cls, pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray, R_bn: np.ndarray,
               wind_ned_mps: np.ndarray, encoder: RateEncoder) -> "OwnState":
        """The states of followers at positions and ground velocities (N, 3) with attitudes
        R_b^n (N, 3, 3) in the wind w ((3,) or (N, 3)): V = |v - w|, and the velocity frame the
        encoder gives Eq. (34) for the velocity through the air."""
        vel = np.asarray(vel_ned_mps, dtype=float)
        wind = np.broadcast_to(np.asarray(wind_ned_mps, dtype=float), vel.shape)
        air = vel - wind
        speed = np.sqrt(np.add.reduce(air * air, axis=-1))
        return cls(np.asarray(pos_ned_m, dtype=float), vel, encoder.velocity_frame(air, R_bn, speed),
                   speed, wind)


@dataclass(frozen=True)
class Obstacles:
    """Per follower the neighbours to keep clear of (Eq. 37-40), (N, M, ...) arrays."""

    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    acc_ned_mps2: np.ndarray
    valid: np.ndarray
    """(N, M) bool: False entries are ignored (self, stale, unknown)."""
    reach_m: np.ndarray | None = None
    """(N, M) radius of each obstacle's worst-case reachable set around its position, m (a
    stale neighbour: v_max x the time it was not extrapolated over); None: all 0."""


@dataclass(frozen=True)
class FollowerCommand:
    target: FormationTarget
    acc_ned_mps2: np.ndarray
    """Eq. (40)'s a_i as the safety filter passed it on, (N, 3)."""
    body: BodyRateCommand
    """Eq. (34): Vdot and [p, q, r]."""
    speed_loop: SpeedLoopStep
    """The speed loop's throttle, and its next state when asked."""
    own: OwnState
    """The states the command was computed for."""
    safety: SafetyResult | None = None
    """What the safety filter did (None: no filter); `acc_ned_mps2` is its output."""
    acc_nominal_ned_mps2: np.ndarray | None = None
    """Eq. (40)'s a_i itself, before the roundabout and the filter, (N, 3) (what a command's
    record shows beside the terms that changed it)."""
    acc_routed_ned_mps2: np.ndarray | None = None
    """a_i after the roundabout rule (safety.roundabout), before the filter, (N, 3); the very
    array of `acc_nominal_ned_mps2` where the rule does not apply or there is no filter."""

    @property
    def throttle(self) -> np.ndarray:
        """(N,) in [0, 1], from the speed loop."""
        return self.speed_loop.throttle

    @cached_property
    def acc_achieved_ned_mps2(self) -> np.ndarray:
        """The acceleration the limited command produces, (N, 3): what neighbours are told as
        a_o,j. The raw a_i fed back through the neighbours' Eq. (40) amplifies near a close
        pass. Computed when first asked (a daemon's tick does not)."""
        if self.own.speed_mps.shape == (1,):  # one follower: plain floats (allocation's docstring)
            b = self.body
            _, q, r = b.rates_rps[0].tolist()
            return commanded_acceleration_one(self.own.R_vn[0], self.own.speed_mps[0],
                                              float(b.vdot_mps2[0]), q, r)[None]
        return commanded_acceleration(self.own.R_vn, self.own.speed_mps, self.body)


def formation_targets(leaders: Sequence[LeaderState], offsets_l_m: np.ndarray,
                      wind: WindFrame) -> FormationTarget:
    """Eq. (8)-(10) for followers that may fly on different leaders: leaders[i] is follower i's."""
    by_leader: dict[int, list[int]] = {}
    for i, ld in enumerate(leaders):
        by_leader.setdefault(id(ld), []).append(i)
    if len(by_leader) == 1:  # one leader for all (a daemon's own follower, a single group)
        return desired_states(leaders[0], offsets_l_m, wind)
    n = len(leaders)
    pos, vel, acc = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    for rows in by_leader.values():
        t = desired_states(leaders[rows[0]], offsets_l_m[rows], wind)
        pos[rows], vel[rows], acc[rows] = t.pos_ned_m, t.vel_ned_mps, t.acc_ned_mps2
    return FormationTarget(pos, vel, acc)


def holding_rings(uav_ids: Sequence[int], groups: Sequence[mission.GroupState],
                  params: ControlParams, t_s: float) -> Rings | None:
    """The circles of the holding groups among `groups` as obstacles (safety.Rings) for the
    followers `uav_ids`: centre (its estimate of the maximum, in NED at t_s, drifting with the
    wind) and r_d, for everyone but the holder itself and the group that released it (its
    searchers start on the circle, and Section 3.1's cancelled patch already sends them away
    from it; the pair barrier keeps them from the holder). A patch the group cancelled is the
    holder's when the two estimates of its centre lie within converge_tol of each other, the
    mission's own "same maximum" (on the daemons they come over the bus as float32, so they are
    not bit-equal); None when nobody holds."""
    held = [g for g in groups if g.phase is mission.Phase.HOLD and g.holding is not None]
    if not held:
        return None
    ids = np.asarray(uav_ids, dtype=int)
    centres = params.wind.pos_to_ned(np.array([g.holding.center_w_m for g in held]), t_s)
    group_of = {m: g for g in groups for m in g.members}
    tol_m = params.mission.converge_tol_m

    def binds(u: int, h: mission.GroupState) -> bool:
        own = group_of.get(u)
        released = own is not None and any(
            float(np.linalg.norm(np.asarray(p.center_w_m) - h.holding.center_w_m)) <= tol_m
            for p in own.cancelled)
        return u not in h.members and not released

    valid = np.array([[binds(int(u), g) for g in held] for u in ids], dtype=bool)
    shape = (len(ids), len(held))
    return Rings(np.broadcast_to(centres, shape + (3,)),
                 np.broadcast_to(params.wind.vel_ned_mps, shape + (3,)),
                 np.full(shape, params.guidance.holding_radius_m), valid)


def follower_command(own: OwnState, target: FormationTarget, obstacles: Obstacles,
                     speed_state: SpeedLoopState, params: ControlParams,
                     rings: Rings | None = None) -> FollowerCommand:
    """Eq. (40) -> safety filter -> Eq. (34) -> speed loop for N followers at once; the loop's
    next state is computed when asked (`speed_loop.next_state`: a daemon asks after its
    setpoint is out). `rings`: the holders' circles the followers keep clear of."""
    a = avoidance.control(own.pos_ned_m, own.vel_ned_mps, target, obstacles.pos_ned_m,
                          obstacles.vel_ned_mps, obstacles.acc_ned_mps2, obstacles.valid,
                          params.gains)
    nominal = routed = a
    filtered = None
    if params.safety is not None:
        # the roundabout and the filter predict paths at airspeeds within [v_min, v_max]: in the
        # air mass (velocities minus the wind; positions now and accelerations are the same),
        # where the holders' circles stand still and every pair's distance is the NED one
        w = own.wind_ned_mps
        air, target_air = own.air_vel_ned_mps, target.vel_ned_mps - w
        obstacles_air, rings_air = _in_air_mass(obstacles, rings, w)
        a = routed = route_around_rings(own.pos_ned_m, air, own.speed_mps, target.pos_ned_m,
                                        target_air, a, rings_air, params.safety)
        filtered = filter_acceleration(own.pos_ned_m, air, own.R_vn, own.speed_mps,
                                       a, obstacles_air, params.safety, rings_air, params.dt_s)
        a = filtered.acc_ned_mps2
    tau = params.speed_loop.tau_s
    if own.speed_mps.shape == (1,):  # one follower (a daemon): plain floats, allocation's docstring
        vdot, q, r = body_rate_command_one(own.R_vn[0], own.speed_mps[0], a[0], params.limits,
                                           params.dt_s, tau)
        body = BodyRateCommand(np.array([vdot]), np.array([[0.0, q, r]]))
    else:
        body = body_rate_commands(own.R_vn, own.speed_mps, a, params.limits, params.dt_s, tau)
    gamma = flight_path_angle(own.R_vn)
    speed_loop = speed_loop_throttle(speed_state, params.speed_loop, body.vdot_mps2,
                                     own.speed_mps, gamma, params.dt_s)
    return FollowerCommand(target, a, body, speed_loop, own, filtered, nominal, routed)


def _in_air_mass(obstacles: Obstacles, rings: Rings | None,
                 wind_ned_mps: np.ndarray) -> tuple[Obstacles, Rings | None]:
    """The obstacles and rings with their velocities relative to the air mass the followers
    (N, 3 wind) fly in (a Galilean change of frame: positions and accelerations are kept)."""
    if not np.any(wind_ned_mps):
        return obstacles, rings
    w = np.asarray(wind_ned_mps, dtype=float)[:, None, :]  # (N, 1, 3) against (N, M, 3)
    obstacles = replace(obstacles, vel_ned_mps=obstacles.vel_ned_mps - w)
    if rings is not None:
        rings = replace(rings, vel_ned_mps=rings.vel_ned_mps - w)
    return obstacles, rings


def follower_tick(own: OwnState, target: FormationTarget, obstacles: Obstacles,
                  speed_state: SpeedLoopState, params: ControlParams,
                  rings: Rings | None = None) -> tuple[FollowerCommand, SpeedLoopState]:
    """`follower_command` and the speed loop's next state."""
    cmd = follower_command(own, target, obstacles, speed_state, params, rings)
    return cmd, cmd.speed_loop.next_state
