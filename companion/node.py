"""One UAV's share of the swarm's control, tick by tick: the daemon's pure core.

`UavNode.tick(sample, members, groups)` takes this vehicle's telemetry of one tick and what the
swarm bus brought since the last one, and returns what to send: the setpoint (body rates and
throttle), this UAV's state for the bus, the group states it broadcasts as a leader node, log
lines and STATUSTEXT lines. The laws are those of `companion.control.tick`, the chain the
offline simulation runs, split across nodes as DESIGN.md describes: the group's leader node
(companion.swarm.groups) advances the group by the mission orchestration the offline simulation
also runs (companion.control.orchestration: the first leader, the mission and leader step, the
hand-off's split, the formed rule) and broadcasts the leader's next state; every node runs
`follower_command` for itself with the other UAVs as obstacles (companion.swarm.neighbours).

Timing, so that a lockstep run does not depend on scheduling: at the tick of time t every node
flies the leader state for t that its leader node broadcast at the tick before, and uses the
other UAVs' states (as obstacles, samples, formation errors, hand-off relays) of the tick
before. No I/O, no clock: time is the vehicle's, in the sample.

Mission events (`ct:hold`, `ct:formed`) reach the ground station over two lossy hops (bus-less:
this daemon to its vehicle, the vehicle to the ground station), so each is sent
EVENT_REPEATS times, EVENT_REPEAT_S of vehicle time apart (the ground station counts each
holder once and takes the earliest formed time): with 20 % loss on each hop all copies are lost
with probability 0.36^10 = 4e-5. For the same reason a leader node sends the group of a
holder it split off again every tick until the holder's node is heard leading it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from cloudtrack.wire import format_formed, format_hold, format_unsafe
from companion.command_record import CommandRecord
from companion.control import guidance, mission, orchestration
from companion.control.encoders import PaperRates
from companion.control.formation import FormationTarget, desired_state_one
from companion.control.leader import LeaderState
from companion.control.sample_window import SampleWindow, add_samples
from companion.control.speed_loop import SpeedLoopParams, SpeedLoopState, throttle_feedforward
from companion.control.group_gradient import sample_window
from companion.control.params import ControlParams
from companion.control.tick import (
    FollowerCommand, Obstacles, follower_command, holding_rings, leader_from_vehicle,
)
from companion.swarm.groups import Decision, GroupBook, Leadership
from companion.swarm.neighbours import NeighbourLimits, NeighbourObstacles, NeighbourTable
from companion.swarm.wire import NO_GROUP, GroupBroadcast, MemberState
from companion.vehicle.flavour import SampleEncoder
from companion.vehicle.telemetry import VehicleSample

SPLIT_RELAY_FACTOR = 2.0
"""A split holder group is sent again for this many leader timeouts at most (until its holder
is heard leading it)."""
EVENT_REPEATS = 10
"""Copies of each mission event sent (module docstring)."""
EVENT_REPEAT_S = 2.0
"""Vehicle time between two copies of a mission event."""


@dataclass(frozen=True)
class TickOutput:
    rates_rps: np.ndarray
    """[p, q, r] to command, rad/s."""
    throttle: float
    member: MemberState
    """This UAV's state for the swarm bus."""
    broadcasts: tuple[GroupBroadcast, ...]
    """Group states to broadcast (this node leads them)."""
    log: tuple[str, ...]
    """One line per event."""
    statustext: tuple[str, ...]
    """Mission events for the ground station (cloudtrack.wire)."""
    leader: LeaderState | None
    """The leader this UAV flew at this tick (None: none known yet; neutral setpoint)."""
    handoff: tuple[int, bool] | None = None
    """A hand-off request of this node settled at this tick: (UAV, True when the group state
    now carries it, False when it expired unconfirmed)."""
    unsafe: bool = False
    """The safety filter found no command keeping d_s and flew the least bad one (a
    `ct:unsafe` line and a log line are in `statustext` and `log` at each onset)."""
    record: CommandRecord | None = None
    """Why this tick's command is what it is (UavNode.record; None: not asked, or no command)."""

    @property
    def flying(self) -> bool:
        """The setpoint comes from the laws, not the neutral one."""
        return self.leader is not None


@dataclass
class UavNode:
    uav: int
    params: ControlParams
    """From the scenario and the vehicle's own parameters."""
    n_uav: int
    neighbour_timeout_s: float
    leader_timeout_s: float
    encoder: SampleEncoder = field(default_factory=lambda: SampleEncoder(PaperRates()))
    """Eq. (34)'s velocity frame and the body rates of its command (companion.vehicle.flavour)."""
    record: bool = False
    """Build each tick's CommandRecord (companion.command_record; the daemon's --record)."""
    loiter: tuple[float, float] = (0.0, 0.0)
    """The autopilots' failsafe loiter (NAV_LOITER_RAD m, FW_AIRSPD_TRIM m/s): what a dead
    neighbour flies (radius 0: held where it was)."""
    bad_broadcasts: int = 0
    """Group broadcasts heard with a non-finite value, dropped."""
    neighbours: NeighbourTable = field(init=False)
    book: GroupBook = field(default_factory=GroupBook)
    leading: mission.GroupState | None = None
    """The group this node is the leader node of."""
    leader: LeaderState | None = None
    """That group's leader, at the time of the coming tick."""
    group: mission.GroupState | None = None
    """The group this UAV flies in (as of the last tick)."""
    handoff_pending: int | None = None
    _speed: SpeedLoopState | None = None
    _window: SampleWindow | None = None
    _samples_through_ms: int = -1
    _previous: MemberState | None = None
    _leadership: Leadership = field(init=False)
    _formed_sent: bool = False
    _hold_sent: bool = False
    _handoff_until_s: float = -math.inf
    _flown: tuple | None = None
    """What `fly` computed, for `finish`."""
    unsafe_events: int = 0
    """Onsets of `TickOutput.unsafe` so far."""
    filter_ticks: int = 0
    """Ticks at which the safety filter changed Eq. (40)'s command (the offline simulation's
    safety_active_ticks); each onset and end of a run of them is logged."""
    _unsafe: bool = False
    _filtering_since_s: float | None = None
    _obstacle_ids: tuple[int, ...] = ()
    """The system ids of the rows of the obstacles of the last command."""
    _offsets: dict[bool, tuple[float, float, float]] = field(init=False)
    """This UAV's formation offset, by whether it holds (ControlParams.offsets_for)."""
    _kept_target: tuple[LeaderState, bool, FormationTarget] | None = None
    """The last `_target` and what it was for."""
    _splits: list[tuple[GroupBroadcast, float]] = field(default_factory=list)
    """Holder groups split off by this leader node, sent again each tick until their holder's
    own node is heard leading them or the time given passes: (broadcast, until)."""
    _repeats: list[tuple[str, float, int]] = field(default_factory=list)
    """Mission events still to repeat: (text, when next, copies left)."""
    _log: list[str] = field(default_factory=list)
    _heard_log: list[str] = field(default_factory=list)
    """Log lines of what was heard since the last tick."""

    def __post_init__(self) -> None:
        self.neighbours = NeighbourTable(self.uav, self.neighbour_timeout_s,
                                         loiter_radius_m=self.loiter[0],
                                         loiter_speed_mps=self.loiter[1],
                                         wind_ned_mps=tuple(self.params.wind.vel_ned_mps.tolist()),
                                         failsafe_s=self.params.limits.setpoint_timeout_s,
                                         n_uav=self.n_uav,
                                         limits=NeighbourLimits.of(self.params.limits))
        initial = mission.initial_groups(self.n_uav)[0]
        self._leadership = Leadership(self.uav, self.leader_timeout_s, initial.members)
        if self.params.truth is None:
            self._window = sample_window(self.params, self.n_uav)
        self._offsets = {holder: tuple(self.params.offsets_for([self.uav], [holder])[0].tolist())
                         for holder in (False, True)}

    # ------------------------------------------------------------------ commands

    def request_handoff(self, uav: int, t_s: float) -> str | None:
        """A mission script wants `uav` to stay at the next maximum. None when taken up (it is
        relayed to the group's leader node and settles in a later tick's `handoff`), else the
        reason it is refused."""
        g = self.group
        if g is None:
            return "this UAV flies no group yet"
        if g.phase is mission.Phase.HOLD:
            return f"group {g.group_id} holds already"
        if uav not in g.members:
            return f"UAV {uav} is not in group {g.group_id} (members {', '.join(map(str, g.members))})"
        self.handoff_pending = uav
        self._handoff_until_s = t_s + 2.0 * self.leader_timeout_s
        return None

    # ------------------------------------------------------------------ the tick

    def tick(self, sample: VehicleSample, members: list[MemberState],
             groups: list[GroupBroadcast]) -> TickOutput:
        """`fly` then `finish`: one whole tick."""
        self.fly(sample, members, groups)
        return self.finish()

    def hear(self, members: list[MemberState], groups: list[GroupBroadcast], t_s: float) -> None:
        """What came over the bus, for the tick at vehicle time t_s (`fly` hears what it is
        given; a daemon may hear between ticks, for the coming one, while its CPU is idle).
        What that tick needs and its sample does not change is then evaluated ahead (the
        neighbours as obstacles, the formation target of the leader it will fly, if known):
        its `fly` at exactly t_s waits for less and returns the same."""
        self._hear(members, groups, t_s)
        self.neighbours.prepare(t_s)
        if self.leading is not None:
            group, leader = self.leading, self.leader
        else:  # as a follower, the heard leader (`_decide`)
            heard = self.book.group_of(self.uav, t_s)
            group, leader = (None, None) if heard is None else (heard.group, heard.leader)
        if leader is not None:
            self._target(group, leader)

    def _hear(self, members: list[MemberState], groups: list[GroupBroadcast], t_s: float) -> None:
        for m in members:
            self._heard_log += self.neighbours.add(m, t_s)
        for b in groups:
            if not b.finite:
                self.bad_broadcasts += 1
                continue
            self.book.add(_in_own_clock(b, self.neighbours.offset_s(b.sender)))

    def fly(self, sample: VehicleSample, members: list[MemberState],
            groups: list[GroupBroadcast]) -> tuple[np.ndarray, float]:
        """The first half of a tick: this UAV's setpoint, (rates [p, q, r] rad/s, throttle),
        to be sent before `finish` does the rest (the speed loop's next state, |p - p_d|, the
        samples of measured gradients, the leader node's mission and guidance step, this UAV's
        bus state), which this setpoint does not depend on."""
        t = sample.t_s
        self._hear(members, groups, t)
        self._log, self._heard_log = self._heard_log, []
        obstacles, log = self.neighbours.update(t)
        self._log += log
        group, leader = self._decide(sample, self._log)
        rates, throttle, cmd = self._fly(sample, group, leader, obstacles)
        self._flown = (sample, group, leader, rates, throttle, cmd)
        return rates, throttle

    def finish(self) -> TickOutput:
        """The second half of the tick `fly` began."""
        sample, group, leader, rates, throttle, cmd = self._flown
        acc, err = np.zeros(3), math.nan  # while it flies no leader
        if cmd is not None:
            # what neighbours are told as this UAV's a_o,j in Eq. (40), as in the offline simulation
            acc = cmd.acc_achieved_ned_mps2[0]
            err = float(np.linalg.norm(sample.pos_ned_m - cmd.target.pos_ned_m[0]))  # |p - p_d|
            self._speed = cmd.speed_loop.next_state
        self._add_samples(sample)
        t, log, texts = sample.t_s, self._log, []
        unsafe = self._check_unsafe(cmd, t, log, texts)
        broadcasts: tuple[GroupBroadcast, ...] = ()
        if self.leading is not None and leader is not None:
            broadcasts = self._lead(sample, leader, err, log, texts)
        broadcasts += self._relayed_splits(t)
        self.group = self.leading if self.leading is not None else group
        if self.group is not None and self.group.phase is mission.Phase.HOLD and \
                self.group.holding is not None and not self._hold_sent:
            self._announce(format_hold(self.uav, self.group.holding.center_w_m,
                                       self.group.holding.t_found_s), t, texts)
            self._hold_sent = True
        self._repeat(t, texts)
        handoff = None
        if self.handoff_pending is not None:
            if self.group is not None and self.group.requested_holder == self.handoff_pending:
                handoff = (self.handoff_pending, True)
            elif t > self._handoff_until_s:
                handoff = (self.handoff_pending, False)
                log.append(f"hand-off request for UAV {self.handoff_pending} expired unconfirmed")
            if handoff is not None:
                self.handoff_pending = None
        member = MemberState(
            self.uav, sample.t_ms, sample.pos_ned_m, sample.vel_ned_mps, acc,
            sample.density, err, NO_GROUP if self.group is None else self.group.group_id,
            self.leading is not None, self.handoff_pending or 0)
        self._previous = _as_sent(member)
        record = (CommandRecord.of(sample, cmd, rates, throttle)
                  if self.record and cmd is not None else None)
        return TickOutput(rates, throttle, member, broadcasts, tuple(log), tuple(texts), leader,
                          handoff, unsafe, record)

    def _check_unsafe(self, cmd: FollowerCommand | None, t_s: float, log: list[str],
                      texts: list[str]) -> bool:
        """Whether the safety filter flew the least-bad command; its onset counted and told.
        The filter's acting at all is counted and its runs logged (what a real vehicle's flight
        is read for afterwards: a command that is not Eq. (40)'s)."""
        safety = None if cmd is None else cmd.safety
        active = safety is not None and bool(safety.active[0])
        if active:
            self.filter_ticks += 1
            if self._filtering_since_s is None:
                self._filtering_since_s = t_s
                log.append(f"safety filter: Eq. (40)'s command changed at t = {t_s:.2f} s "
                           f"(closest predicted {float(safety.closest_m[0]):.1f} m)")
        elif self._filtering_since_s is not None:
            log.append(f"safety filter: Eq. (40) flown again at t = {t_s:.2f} s, after "
                       f"{t_s - self._filtering_since_s:.2f} s")
            self._filtering_since_s = None
        unsafe = safety is not None and bool(safety.unsafe[0])
        if unsafe and not self._unsafe:
            self.unsafe_events += 1
            j = int(safety.closest_neighbour[0])
            other = self._obstacle_ids[j] if 0 <= j < len(self._obstacle_ids) else 0
            closest = float(safety.closest_m[0])
            texts.append(format_unsafe(self.uav, other, closest, t_s))
            log.append(f"unsafe: no command within the limits keeps d_s from UAV {other}; the "
                       f"least bad passes at {closest:.1f} m (event {self.unsafe_events})")
        self._unsafe = unsafe
        return unsafe

    def _decide(self, sample: VehicleSample, log: list[str]) -> tuple[mission.GroupState | None,
                                                                        LeaderState | None]:
        """Who leads, and the group and leader this UAV flies at this tick."""
        t = sample.t_s
        heard = self.book.group_of(self.uav, t)
        alive = lambda s: self.neighbours.alive(s, t)  # noqa: E731
        running = lambda: any(  # noqa: E731 (only asked before any group was heard)
            s is not None and s.group_id != NO_GROUP and alive(s.sysid)
            for s in (self.neighbours.latest_before(k, t) for k in range(1, self.n_uav + 1)))
        decision, why = self._leadership.decide(t, self.leading, heard, alive, running)
        if why:
            log.append(why)
        if decision is Decision.LEAD:
            self.leader = self._propagate(self.leader, t)
        elif decision is Decision.TAKE_OVER:
            self.leading = heard.group
            self._formed_sent = self._formed_sent or heard.formed
            self.leader = (self._propagate(heard.leader, t) if heard.leader is not None else
                           leader_from_vehicle(sample.pos_ned_m, sample.vel_ned_mps, t, self.params))
        elif decision is Decision.START:
            self.leading = mission.initial_groups(self.n_uav)[0]
            self.leader = orchestration.first_leader(self.uav, sample.pos_ned_m, sample.vel_ned_mps,
                                                     t, self.params)
        else:
            self.leading = None
            self.leader = None
            if heard is None or heard.leader is None:
                return (None if heard is None else heard.group), None
            return heard.group, self._propagate(heard.leader, t)
        return self.leading, self.leader

    def _fly(self, sample: VehicleSample, group: mission.GroupState | None,
             leader: LeaderState | None,
             obstacles: NeighbourObstacles) -> tuple[np.ndarray, float, FollowerCommand | None]:
        """follower_command for this UAV: (rates, throttle, its command); no command while it
        flies no leader."""
        own = self.encoder.own_state(sample, self.params.wind.vel_ned_mps)
        if leader is None:
            return (self.encoder.body_rates(sample, own, np.zeros(3)),
                    neutral_throttle(sample, self.params.speed_loop, self.params.wind.vel_ned_mps), None)
        target = self._target(group, leader)
        # a stale neighbour may be anywhere within v_max x the time it was not extrapolated over:
        # until its failsafe, where the table predicts its loiter (then the set stops growing)
        unseen_s = obstacles.age_s - self.neighbour_timeout_s
        table = self.neighbours
        if table.loiter_radius_m > 0.0:
            unseen_s = np.minimum(unseen_s, table.failsafe_s - self.neighbour_timeout_s)
        reach = self.params.limits.v_max_mps * np.maximum(unseen_s, 0.0)
        obs = Obstacles(obstacles.pos_ned_m[None], obstacles.vel_ned_mps[None],
                        obstacles.acc_ned_mps2[None], np.ones((1, len(obstacles)), dtype=bool),
                        reach[None])
        self._obstacle_ids = obstacles.sysid
        if self._speed is None:
            self._speed = SpeedLoopState.initial(own.speed_mps)
        rings = holding_rings([self.uav], [b.group for b in self.book.all_visible(sample.t_s)],
                              self.params, sample.t_s)
        cmd = follower_command(own, target, obs, self._speed, self.params, rings)
        rates = self.encoder.body_rates(sample, own, cmd.body.rates_rps[0])
        return rates, float(cmd.throttle[0]), cmd

    def _target(self, group: mission.GroupState | None, leader: LeaderState) -> FormationTarget:
        """Eq. (8)-(10) for this UAV on `leader`; kept for the next call with the same one."""
        holder = group is not None and group.phase is mission.Phase.HOLD
        kept = self._kept_target
        if kept is None or kept[0] is not leader or kept[1] is not holder:
            kept = self._kept_target = (leader, holder, desired_state_one(
                leader, self._offsets[holder], self.params.wind))
        return kept[2]

    def _lead(self, sample: VehicleSample, leader: LeaderState, own_err: float, log: list[str],
              texts: list[str]) -> tuple[GroupBroadcast, ...]:
        """The orchestration's tick of the group this node leads; the broadcasts of its
        successor(s)."""
        g, t = self.leading, sample.t_s
        errors = {self.uav: own_err}  # the members present: this node and the fresh neighbours
        requests = [self.handoff_pending]
        for sysid in g.members:
            s = self.neighbours.latest_before(sysid, t) if sysid != self.uav else None
            if s is not None and self.neighbours.alive(sysid, t):
                errors[sysid] = s.formation_error_m
                requests.append(s.handoff_request or None)
        request = next((r for r in requests if r is not None and r != g.requested_holder), None)
        adv = orchestration.advance_group(g, leader, errors, t, self.params, self._window, request,
                                          {self.uav: (sample.pos_ned_m, sample.vel_ned_mps)})
        if adv.formed and not self._formed_sent:
            self._announce(format_formed(t), t, texts)
            log.append(f"formation formed at t = {t:.1f} s")
            self._formed_sent = True
        log.extend(f"t={ev.t_s:.1f} s {ev.text}" for ev in adv.events)
        remaining, stamp_s = adv.remaining, adv.remaining.leader.t_s
        out = [GroupBroadcast(self.uav, remaining.group, remaining.leader, stamp_s, self._formed_sent)]
        split = [GroupBroadcast(self.uav, s.group, None, stamp_s, self._formed_sent) for s in adv.split]
        out += split
        self._splits += [(b, t + SPLIT_RELAY_FACTOR * self.leader_timeout_s) for b in split
                         if self.uav not in b.group.members]
        mine = next((s for s in adv.split if self.uav in s.group.members), None)
        if mine is not None:  # this node stays: it leads its own holding group
            self.leading, self.leader = mine.group, mine.leader
            log.append(f"leaving group {remaining.group.group_id} to hold; leading group {mine.group.group_id}")
        else:
            self.leading, self.leader = remaining.group, remaining.leader
        return tuple(out)

    # ------------------------------------------------------------------ helpers

    def _relayed_splits(self, t_s: float) -> tuple[GroupBroadcast, ...]:
        """The split holder groups to send again at t_s (`_splits`): one lost datagram must not
        leave a holder without its group (it would fly no leader)."""
        kept = []
        for b, until in self._splits:
            own = self.book.visible(b.group.group_id, t_s)
            taken = own is not None and own.sender != self.uav and own.leader is not None
            if t_s <= until and not taken:
                kept.append((b, until))
        self._splits = kept
        return tuple(b for b, _ in kept)

    def _announce(self, text: str, t_s: float, texts: list[str]) -> None:
        """A mission event now, and its repeats later (module docstring)."""
        texts.append(text)
        self._repeats.append((text, t_s + EVENT_REPEAT_S, EVENT_REPEATS - 1))

    def _repeat(self, t_s: float, texts: list[str]) -> None:
        """The copies of mission events due at t_s."""
        kept = []
        for text, at, left in self._repeats:
            if t_s >= at:
                texts.append(text)
                at, left = at + EVENT_REPEAT_S, left - 1
            if left > 0:
                kept.append((text, at, left))
        self._repeats = kept

    def _propagate(self, leader: LeaderState, t_s: float) -> LeaderState:
        """The leader at t_s along its own turn and climb rates (no jump), when it is older."""
        dt = t_s - leader.t_s
        if dt <= 1e-9:
            return leader
        return guidance.leader_step(leader, leader.chi_dot, leader.gamma_dot, self.params.guidance, dt)

    def _add_samples(self, sample: VehicleSample) -> None:
        """Measured gradients: every UAV's samples of the tick before, own included, into the
        window (the same window on every node, whoever leads)."""
        if self._window is None:
            return
        new = self.neighbours.states_between(self._samples_through_ms, sample.t_ms)
        if self._previous is not None and self._previous.time_boot_ms > self._samples_through_ms:
            new.append(self._previous)
        new.sort(key=lambda s: (s.time_boot_ms, s.sysid))
        wind = self.params.wind
        for s in new:
            if self._window.n_samples and s.t_s < self._window.t_s[-1] or math.isnan(s.density):
                continue  # (NaN: no new reading of that UAV's sensor at that tick)
            pos_w = wind.pos_from_ned(s.pos_ned_m, s.t_s)
            self._window = add_samples(self._window, s.t_s, pos_w[None], np.array([s.density]),
                                       np.array([s.sysid]))
            self._samples_through_ms = max(self._samples_through_ms, s.time_boot_ms)


def neutral_throttle(sample: VehicleSample, speed_loop: SpeedLoopParams,
                     wind_ned_mps: np.ndarray) -> float:
    """The throttle that holds the airspeed (in the wind w, (3,) NED m/s) on the current path,
    for the setpoints streamed while the laws cannot fly yet (ignored outside offboard;
    harmless should the vehicle still be in it, e.g. right after a daemon restart)."""
    gamma = -math.asin(max(-1.0, min(1.0, sample.R_vn[2, 0])))
    return float(np.clip(throttle_feedforward(speed_loop, 0.0, sample.airspeed_mps(wind_ned_mps),
                                              gamma), 0.0, 1.0))


def _in_own_clock(b: GroupBroadcast, offset_s: float) -> GroupBroadcast:
    """A broadcast with its times shifted by its sender's clock offset (0: as it is)."""
    if offset_s == 0.0:
        return b
    leader = None if b.leader is None else replace(b.leader, t_s=b.leader.t_s + offset_s)
    return replace(b, leader=leader, t_s=b.t_s + offset_s)


def _as_sent(m: MemberState) -> MemberState:
    """The state as the other nodes decode it (float32 on the wire), so that this node's own
    samples equal everyone else's copy of them."""
    f32 = lambda a: np.asarray(a, dtype=np.float32).astype(float)  # noqa: E731
    return MemberState(m.sysid, m.time_boot_ms, f32(m.pos_ned_m), f32(m.vel_ned_mps),
                       f32(m.acc_cmd_ned_mps2), float(np.float32(m.density)),
                       float(np.float32(m.formation_error_m)), m.group_id, m.leader_node,
                       m.handoff_request)
