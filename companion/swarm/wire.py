"""The swarm bus's values and their MAVLink messages (cloudtrack/mavio/dialects/cloudtrack.xml).

`MemberState` is one UAV's state as its daemon broadcasts it every tick; `GroupBroadcast` is a
group's mission state and virtual leader as its leader node broadcasts it. `encode_*` build the
messages, `BusDecoder` turns the messages of one datagram back into values (a group's state
travels as a CT_GROUP_STATE followed by the CT_PATCH, CT_SEARCH and CT_FORCED_LEG that complete
it, all in one datagram). Leader and mission values travel as doubles, so a decoded group state
equals the one sent, except its convergence window, which stays with the node that measured it
(a node taking the group over starts a fresh one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.control.leader import LeaderState
from companion.control.mission import FoundPatch, ForcedLeg, GroupState, PendingRelease, Phase
from companion.control.search import SearchState

MAX_MEMBERS = 16
NO_GROUP = 255
"""group_id of a UAV that flies no group yet."""
PHASES = (Phase.SEARCH, Phase.TRACK, Phase.HOLD)
"""Wire value = index (CT_PHASE)."""
CARRIED_FIELDS = frozenset({"group_id", "members", "phase", "cancelled", "search", "releases",
                            "holding", "forced_leg", "acquired_w_m", "lost_since_s",
                            "estimate_w_m", "requested_holder", "pending"})
"""The GroupState fields a broadcast carries; the one it does not is `window`."""


@dataclass(frozen=True)
class MemberState:
    sysid: int
    time_boot_ms: int
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    acc_cmd_ned_mps2: np.ndarray
    """The acceleration this UAV's limited command achieves (Eq. 34 back to NED): what its
    neighbours use as its a_o,j in Eq. (40)."""
    density: float
    formation_error_m: float
    """|p - p_d|; NaN while the UAV flies no leader."""
    group_id: int
    leader_node: bool
    handoff_request: int = 0
    """A mission script's hand-off request relayed to the group's leader node (0: none)."""

    @property
    def t_s(self) -> float:
        return self.time_boot_ms / 1000.0

    @property
    def finite(self) -> bool:
        """Position, velocity and acceleration finite, the density finite or NaN (no new
        reading at this tick), the formation error finite or NaN (no leader yet), never
        infinite or negative: what may go on, and come off, the bus."""
        e, d = self.formation_error_m, self.density
        isfinite = math.isfinite  # plain floats: checked for every state sent and heard
        return (all(map(isfinite, self.pos_ned_m.tolist()))
                and all(map(isfinite, self.vel_ned_mps.tolist()))
                and all(map(isfinite, self.acc_cmd_ned_mps2.tolist())) and not math.isinf(d)
                and (math.isnan(e) or 0.0 <= e < math.inf))


@dataclass(frozen=True)
class GroupBroadcast:
    sender: int
    """System id of the leader node that sent it."""
    group: GroupState
    leader: LeaderState | None
    """The group's leader at `t_s`; None for a holder's new group (its member starts one)."""
    t_s: float
    """The time this state is for (the leader's time)."""
    formed: bool = False
    """The formation has converged once already (its `ct:formed` event was sent)."""

    @property
    def time_boot_ms(self) -> int:
        return int(round(self.t_s * 1000.0))

    @property
    def finite(self) -> bool:
        """Its time and its leader state (if any) finite."""
        ld = self.leader
        return math.isfinite(self.t_s) and (ld is None or bool(np.isfinite(ld.pos_w_m).all()) and all(
            math.isfinite(x) for x in (ld.t_s, ld.chi, ld.gamma, ld.chi_dot, ld.gamma_dot,
                                       ld.chi_ddot, ld.gamma_ddot, ld.speed_mps)))


def encode_member(m: Any, s: MemberState) -> Any:
    """`m`: the dialect module."""
    return m.MAVLink_ct_member_state_message(
        s.time_boot_ms, s.pos_ned_m.tolist(), s.vel_ned_mps.tolist(),
        s.acc_cmd_ned_mps2.tolist(), float(s.density), float(s.formation_error_m),
        s.group_id, m.CT_ROLE_LEADER_NODE if s.leader_node else m.CT_ROLE_FOLLOWER,
        s.handoff_request)


def _vec(x: np.ndarray | None) -> list[float]:
    return [math.nan] * 3 if x is None else [float(v) for v in x]


def encode_group(m: Any, b: GroupBroadcast) -> list:
    """The messages of one group broadcast, in the order BusDecoder expects."""
    g, ld, ms = b.group, b.leader, b.time_boot_ms
    if len(g.members) > MAX_MEMBERS:
        raise ValueError(f"a group of {len(g.members)} exceeds the wire's {MAX_MEMBERS} members")
    patches = [(p, m.CT_PATCH_CANCELLED) for p in g.cancelled]
    if g.holding is not None:
        patches.append((g.holding, m.CT_PATCH_HOLDING))
    if g.pending is not None:
        patches.append((g.pending.patch, m.CT_PATCH_PENDING))
    nan = math.nan
    out = [m.MAVLink_ct_group_state_message(
        ms, b.t_s, _vec(ld.pos_w_m if ld else None),
        *((ld.chi, ld.gamma, ld.chi_dot, ld.gamma_dot, ld.chi_ddot, ld.gamma_ddot, ld.speed_mps)
          if ld else (nan,) * 7),
        nan if g.lost_since_s is None else g.lost_since_s, _vec(g.acquired_w_m),
        _vec(g.estimate_w_m), nan if g.pending is None else g.pending.heading_rad,
        g.group_id, PHASES.index(g.phase), g.releases, int(ld is not None),
        g.requested_holder or 0, len(patches), int(g.search is not None),
        int(g.forced_leg is not None), int(b.formed),
        list(g.members) + [0] * (MAX_MEMBERS - len(g.members)))]
    for i, (p, kind) in enumerate(patches):
        out.append(m.MAVLink_ct_patch_message(ms, _vec(p.center_w_m), p.amplitude, p.sigma_m,
                                              p.t_found_s, p.altitude_se_m, g.group_id, i, kind,
                                              p.holder))
    if g.search is not None:
        s = g.search
        out.append(m.MAVLink_ct_search_message(ms, _vec(s.origin_w_m), _vec(s.leg_start_w_m),
                                               s.heading0_rad, s.leg_length_m, s.t_start_s,
                                               s.leg_index, g.group_id))
    if g.forced_leg is not None:
        f = g.forced_leg
        out.append(m.MAVLink_ct_forced_leg_message(ms, _vec(f.center_w_m), f.heading_rad,
                                                   f.margin_m, g.group_id))
    return out


def encode_tick(m: Any, member: MemberState, broadcasts: tuple[GroupBroadcast, ...]) -> list | None:
    """What a node sends at the end of a tick: its own state, then the group states it
    broadcasts; None when any has a non-finite value (none of them is sent then)."""
    if not member.finite or not all(b.finite for b in broadcasts):
        return None
    msgs = [encode_member(m, member)]
    for b in broadcasts:
        msgs += encode_group(m, b)
    return msgs


def _arr(x: list[float]) -> np.ndarray | None:
    a = np.array(x, dtype=float)
    if np.isnan(a).any():
        return None
    a.setflags(write=False)
    return a


@dataclass
class _Pending:
    sender: int
    head: Any
    patches: list = field(default_factory=list)
    search: Any = None
    forced_leg: Any = None

    def complete(self) -> bool:
        h = self.head
        return (len(self.patches) == h.n_patches and (self.search is not None) == bool(h.has_search)
                and (self.forced_leg is not None) == bool(h.has_forced_leg))


_PARTS = {
    "CT_PATCH": lambda p, msg: p.patches.append(msg),
    "CT_SEARCH": lambda p, msg: setattr(p, "search", msg),
    "CT_FORCED_LEG": lambda p, msg: setattr(p, "forced_leg", msg),
}


@dataclass
class BusDecoder:
    """Values out of the messages of one datagram (call `decode` per datagram)."""

    incomplete: int = 0
    """Group states whose completing messages were missing or did not match."""

    def decode(self, msgs: list) -> tuple[list[MemberState], list[GroupBroadcast]]:
        members, groups = [], []
        pending: _Pending | None = None
        for msg in msgs:
            kind = msg.get_type()
            if kind == "CT_MEMBER_STATE":
                members.append(_member(msg))
                continue
            if kind == "CT_GROUP_STATE":
                if pending is not None:
                    self.incomplete += 1
                pending = _Pending(msg.get_srcSystem(), msg)
            elif kind in _PARTS:
                if pending is None or msg.group_id != pending.head.group_id or \
                        msg.time_boot_ms != pending.head.time_boot_ms:
                    self.incomplete += 1
                    continue
                _PARTS[kind](pending, msg)
            else:
                continue
            if pending.complete():
                groups.append(_group(pending))
                pending = None
        if pending is not None:
            self.incomplete += 1
        return members, groups


def _member(msg: Any) -> MemberState:
    # positional, in MemberState's field order: a frozen dataclass takes keywords 30 % slower;
    # the decoded floats are Python floats already
    return MemberState(msg.get_srcSystem(), msg.time_boot_ms, np.array(msg.pos_ned),
                       np.array(msg.vel_ned), np.array(msg.acc_cmd_ned), msg.density,
                       msg.formation_error, msg.group_id, msg.role == 1, msg.handoff_request)


def _patch(p: Any) -> FoundPatch:
    # an altitude error that is no number >= 0 (NaN too) says nothing: unobserved, as a flat
    # formation's, so a holder relies on its own lock-in
    se = p.altitude_se if p.altitude_se >= 0.0 else math.inf
    return FoundPatch(_arr(p.center_w), p.amplitude, p.sigma, p.holder, p.t_found, se)


def _group(p: _Pending) -> GroupBroadcast:
    h = p.head
    leader = None
    if h.has_leader:
        leader = LeaderState(t_s=h.t, pos_w_m=np.array(h.pos_w, dtype=float), chi=h.chi,
                             gamma=h.gamma, chi_dot=h.chi_dot, gamma_dot=h.gamma_dot,
                             chi_ddot=h.chi_ddot, gamma_ddot=h.gamma_ddot, speed_mps=h.speed)
    patches = sorted(p.patches, key=lambda x: x.index)
    cancelled = tuple(_patch(x) for x in patches if x.kind == 0)
    holding = next((_patch(x) for x in patches if x.kind == 1), None)
    pending = next((PendingRelease(_patch(x), h.release_heading) for x in patches if x.kind == 2), None)
    search = None
    if p.search is not None:
        s = p.search
        search = SearchState(origin_w_m=_arr(s.origin_w), heading0_rad=s.heading0,
                             leg_index=s.leg_index, leg_start_w_m=_arr(s.leg_start_w),
                             leg_length_m=s.leg_length, t_start_s=s.t_start)
    forced = None
    if p.forced_leg is not None:
        f = p.forced_leg
        forced = ForcedLeg(heading_rad=f.heading, center_w_m=_arr(f.center_w), margin_m=f.margin)
    group = GroupState(
        group_id=h.group_id, members=tuple(x for x in h.members if x), phase=PHASES[h.phase],
        cancelled=cancelled, search=search, releases=h.releases, holding=holding,
        forced_leg=forced, acquired_w_m=_arr(h.acquired_w), estimate_w_m=_arr(h.estimate_w),
        lost_since_s=None if math.isnan(h.lost_since) else h.lost_since, window=None,
        requested_holder=h.requested_holder or None, pending=pending)
    return GroupBroadcast(sender=p.sender, group=group, leader=leader, t_s=h.t, formed=bool(h.formed))
