"""Which group this UAV flies in, who computes its virtual leader, and when to take that over.

Every group has one *leader node*: the daemon that runs the mission state machine and the
leader's guidance for it and broadcasts the result (`GroupBroadcast`, stamped with the time the
leader state is for, one tick ahead). `GroupBook` keeps the newest broadcasts per group; at a
tick only those stamped at or before the tick's time count (determinism, as for neighbours).

Who leads (`Leadership.decide`), evaluated by every member at every tick:
- the node that leads keeps leading until it leaves the group (a hand-off made it a holder) or
  it sees a current broadcast for its group from a lower-numbered member (two nodes took over
  at once: the lower id wins, the other yields);
- a member takes the group over when the current leader node has left the group, or has been
  silent for more than `leader_timeout_s` (sim time), or the group has no leader yet (a holder's
  new group), and it is the lowest-numbered member that is alive (itself, or a member whose
  state is fresh); it continues from the last broadcast, its leader state propagated to now
  along its own turn and climb rates, so nothing jumps;
- before any broadcast was heard, the lowest alive member of the initial group starts the
  mission once it has listened `leader_timeout_s` and every member of the initial group is
  alive, or, with members missing, once it has listened START_WAIT_FACTOR x
  `leader_timeout_s`; never while an alive neighbour already flies in a group (a restarted
  daemon waits for the running mission's broadcasts instead of starting a second one). So who
  starts the mission, and from whose state its first leader is built, depends on the ids, not
  on which daemon came up first: a daemon started before UAV 1's waits for it.
Pure: time is an argument.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Callable

from companion.control.mission import FIRST_GROUP_ID, GroupState
from companion.swarm.wire import GroupBroadcast

HISTORY = 3
"""Broadcasts kept per group."""
START_WAIT_FACTOR = 10.0
"""Leader timeouts of listening after which the mission starts without the members not heard
(a daemon that never came up)."""


@dataclass
class GroupBook:
    _kept: dict[int, list[GroupBroadcast]] = field(default_factory=dict)

    def add(self, b: GroupBroadcast) -> None:
        kept = self._kept.setdefault(b.group.group_id, [])
        for i, k in enumerate(kept):
            if k.time_boot_ms == b.time_boot_ms:
                if b.sender < k.sender:  # two leader nodes at once: the lower id counts
                    kept[i] = b
                return
        kept.append(b)
        kept.sort(key=lambda k: k.time_boot_ms)
        del kept[:-HISTORY]

    def visible(self, group_id: int, t_s: float) -> GroupBroadcast | None:
        """The newest broadcast for the group stamped at or before t_s."""
        t_ms = int(round(t_s * 1000.0))
        for b in reversed(self._kept.get(group_id, ())):
            if b.time_boot_ms <= t_ms:
                return b
        return None

    def all_visible(self, t_s: float) -> list[GroupBroadcast]:
        """The newest visible broadcast of every group known, by group id."""
        seen = (self.visible(gid, t_s) for gid in sorted(self._kept))
        return [b for b in seen if b is not None]

    def group_of(self, uav: int, t_s: float) -> GroupBroadcast | None:
        """The newest visible broadcast that lists `uav` as a member."""
        best = None
        for gid in self._kept:
            b = self.visible(gid, t_s)
            if b is not None and uav in b.group.members and (best is None or b.t_s > best.t_s):
                best = b
        return best


class Decision(enum.Enum):
    FOLLOW = "follow"
    """Fly the broadcast leader."""
    LEAD = "lead"
    """Keep leading (this node's own state)."""
    TAKE_OVER = "take over"
    """Start leading from the visible broadcast."""
    START = "start"
    """Start the mission: no broadcast was ever heard."""
    WAIT = "wait"
    """No leader to fly yet."""


@dataclass
class Leadership:
    own: int
    leader_timeout_s: float
    initial_members: tuple[int, ...]
    first_tick_s: float | None = None

    def decide(self, t_s: float, leading: GroupState | None, heard: GroupBroadcast | None,
               alive: Callable[[int], bool], running: Callable[[], bool]) -> tuple[Decision, str]:
        """What to do at t_s, and why (a log line when it is a change).

        `leading`: the group this node leads now, if any. `heard`: the newest visible broadcast
        listing this UAV. `alive(sysid)`: whether that member's state is fresh. `running()`: an
        alive neighbour flies in a group already.
        """
        if self.first_tick_s is None:
            self.first_tick_s = t_s
        if leading is not None:
            if (heard is not None and heard.group.group_id == leading.group_id
                    and heard.sender < self.own and heard.sender in heard.group.members
                    and t_s - heard.t_s <= self.leader_timeout_s):
                return Decision.FOLLOW, f"yielding group {leading.group_id} to node {heard.sender}"
            return Decision.LEAD, ""
        if heard is None:
            listened = t_s - self.first_tick_s
            everyone = all(m == self.own or alive(m) for m in self.initial_members)
            waited = listened >= (self.leader_timeout_s if everyone else
                                  START_WAIT_FACTOR * self.leader_timeout_s)
            if (waited and not running()
                    and self._lowest_alive(self.initial_members, alive, None)):
                return Decision.START, (f"no group heard for {listened:.1f} s: starting the mission "
                                        f"as leader node of group {FIRST_GROUP_ID}")
            return Decision.WAIT, ""
        g, node = heard.group, heard.sender
        silent = t_s - heard.t_s > self.leader_timeout_s
        if heard.leader is None or node not in g.members or silent:
            excluded = node if silent else None
            if self._lowest_alive(g.members, alive, excluded):
                why = ("its new group has no leader yet" if heard.leader is None else
                       f"node {node} left it" if node not in g.members else
                       f"node {node} silent for {t_s - heard.t_s:.2f} s")
                return Decision.TAKE_OVER, f"taking over group {g.group_id}: {why}"
        return Decision.FOLLOW, ""

    def _lowest_alive(self, members: tuple[int, ...], alive: Callable[[int], bool],
                      excluded: int | None) -> bool:
        for m in members:
            if m != excluded and (m == self.own or alive(m)):
                return m == self.own
        return False
