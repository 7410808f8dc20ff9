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

from companion.control import avoidance, guidance, mission
from companion.control.allocation import (
    BodyRateCommand,
    body_rate_command_one,
    body_rate_commands,
    commanded_acceleration,
    commanded_acceleration_one,
)
from companion.control.estimation import GradientEstimate
from companion.control.encoders import RateEncoder
from companion.control.formation import FormationTarget, desired_states
from companion.control.frames import WindFrame, flight_path_angle
from companion.control.leader import LeaderState
from companion.control.safety import Rings, SafetyResult, filter_acceleration
from companion.control.safety.roundabout import route_around_rings
from companion.control.sample_window import SampleWindow
from companion.control.speed_loop import SpeedLoopState, SpeedLoopStep, speed_loop_throttle
from companion.control.wider_turn import widen_turns
from companion.control.group_gradient import group_gradient, weave_gamma_rad
from companion.control.params import ControlParams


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
    floor = params.leader_floor_w_m(leader.t_s)
    if isinstance(command, mission.TrackGradient):
        nxt = guidance.track_gradient(leader, command.grad_w, params.guidance, params.dt_s, bias,
                                      floor)
    else:
        nxt = guidance.fly_heading(leader, command.chi_d_rad, command.gamma_d_rad,
                                   params.guidance, params.dt_s, bias, floor)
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
    safety: SafetyResult | None
    """What the safety filter did (None: no filter); `acc_ned_mps2` is its output."""
    acc_nominal_ned_mps2: np.ndarray
    """Eq. (40)'s a_i itself, before the wider turn, the roundabout and the filter, (N, 3)
    (what a command's record shows beside the terms that changed it)."""
    acc_routed_ned_mps2: np.ndarray
    """a_i after the wider turn (companion.control.wider_turn) and the roundabout rule
    (safety.roundabout), before the filter, (N, 3); the very array of `acc_nominal_ned_mps2`
    where neither applies."""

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
    # whether a group cancelled the patch a holder holds: once per group and holder, not per UAV
    released = {(id(g), id(h)): any(
        float(np.linalg.norm(np.asarray(p.center_w_m) - h.holding.center_w_m)) <= tol_m
        for p in g.cancelled) for g in groups for h in held}

    def binds(u: int, h: mission.GroupState) -> bool:
        own = group_of.get(u)
        return u not in h.members and not (own is not None and released[(id(own), id(h))])

    valid = np.array([[binds(int(u), g) for g in held] for u in ids], dtype=bool)
    shape = (len(ids), len(held))
    return Rings(np.broadcast_to(centres, shape + (3,)),
                 np.broadcast_to(params.wind.vel_ned_mps, shape + (3,)),
                 np.full(shape, params.guidance.holding_radius_m), valid)


def follower_command(own: OwnState, target: FormationTarget, obstacles: Obstacles,
                     speed_state: SpeedLoopState, params: ControlParams,
                     rings: Rings | None = None) -> FollowerCommand:
    """Eq. (40) -> wider turn -> safety filter -> Eq. (34) -> speed loop for N followers at
    once (companion.control.wider_turn flies a brake the speed floor refuses); the loop's
    next state is computed when asked (`speed_loop.next_state`: a daemon asks after its
    setpoint is out). `rings`: the holders' circles the followers keep clear of."""
    a, repulsion = avoidance.control_parts(own.pos_ned_m, own.vel_ned_mps, target,
                                           obstacles.pos_ned_m, obstacles.vel_ned_mps,
                                           obstacles.acc_ned_mps2, obstacles.valid, params.gains)
    nominal = a
    # the wider turn, the roundabout and the filter see the motion through the air mass
    # (velocities minus the wind; positions now and accelerations are the same), where the
    # holders' circles stand still and every pair's distance is the NED one; the filter
    # predicts paths at airspeeds within [v_min, v_max]
    w = own.wind_ned_mps
    air, target_air = own.air_vel_ned_mps, target.vel_ned_mps - w
    a = routed = widen_turns(own.R_vn, own.speed_mps, air, target_air, a, repulsion,
                             params.limits, params.dt_s, params.gains.xi)
    filtered = None
    if params.safety is not None:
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
