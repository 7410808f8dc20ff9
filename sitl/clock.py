"""The SITL's clocks, as pure bookkeeping; the server does the waiting.

- Lockstep (DESIGN.md "Time"): the sim advances past a telemetry tick only when every
  participating companion has answered it with a SET_ATTITUDE_TARGET whose time_boot_ms is the
  tick's (or later). `LockstepGate` decides whom to wait for: at start-up every companion until
  its first message or the start-up timeout; then the companions that have been heard, each
  until it answers or the answer timeout passes in wall time. A lost datagram costs a resend,
  not the timeout: a companion that has not answered within its resend interval is sent the
  tick's telemetry again (`resend_due`), and answers a repeated tick with its setpoint again.
  The interval is TCP's retransmission timeout (RFC 6298) on the companion's own answer times:
  srtt + 4 rttvar, at least MIN_RESEND_S, at most `resend_after_s` (and that until the first
  answer times are in); a tick that was resent gives no sample (Karn's rule), since which copy
  it answers is unknown. On this machine an answer takes a few milliseconds, so a lost datagram
  costs that, not three telemetry periods. The sim never advances past an unanswered tick before
  the answer timeout. A companion that misses the timeout is absent, and not waited for, until
  it answers a tick again; its vehicle meanwhile fails safe in sim time like any vehicle whose
  setpoints stop.
- Real time: `RealtimeClock` maps sim time to wall time at a speed-up factor.
- Free-running: no waiting at all (benchmarks).
"""

from __future__ import annotations

from enum import Enum
from typing import Mapping


class Presence(Enum):
    UNHEARD = "unheard"
    PRESENT = "present"
    ABSENT = "absent"


MIN_RESEND_S = 0.002
"""The floor of the resend interval: a few loopback round trips and an event-loop wake-up."""
RTT_GAIN = 1.0 / 8.0
"""RFC 6298's alpha: the weight of a new answer time in the smoothed one."""
RTTVAR_GAIN = 1.0 / 4.0
"""RFC 6298's beta: the weight of a new deviation in the smoothed deviation."""


class LockstepGate:
    def __init__(self, system_ids: tuple[int, ...], answer_timeout_s: float,
                 startup_timeout_s: float, resend_after_s: float):
        self.presence = {k: Presence.UNHEARD for k in system_ids}
        self.answer_timeout_s = answer_timeout_s
        self.startup_timeout_s = startup_timeout_s
        self.resend_after_s = resend_after_s
        self._sent_wall_s = {k: 0.0 for k in system_ids}
        """When each companion was last sent the current tick (first or again)."""
        self._unanswered: set[int] = set()
        """Companions that have not answered the current tick yet (for the answer times)."""
        self._resent: set[int] = set()
        """Companions the current tick went out to again (their answer gives no time sample)."""
        self._srtt_s: dict[int, float] = {}
        self._rttvar_s: dict[int, float] = {}
        self._start_wall_s: float | None = None
        self._tick_ms = -1
        self._tick_wall_s = 0.0

    # ------------------------------------------------------------------ events

    def start(self, wall_s: float) -> None:
        self._start_wall_s = wall_s

    def heard(self, system_id: int, answered: bool) -> None:
        """A message from a companion; `answered`: it was a SET_ATTITUDE_TARGET."""
        p = self.presence[system_id]
        if p is Presence.UNHEARD or (p is Presence.ABSENT and answered):
            self.presence[system_id] = Presence.PRESENT

    def tick_sent(self, tick_ms: int, wall_s: float) -> None:
        self._tick_ms = tick_ms
        self._tick_wall_s = wall_s
        for k in self._sent_wall_s:
            self._sent_wall_s[k] = wall_s
        self._unanswered = {k for k, p in self.presence.items() if p is Presence.PRESENT}
        self._resent = set()

    def _answer_time(self, k: int, rtt_s: float) -> None:
        """RFC 6298's smoothing of one answer time."""
        if k not in self._srtt_s:
            self._srtt_s[k], self._rttvar_s[k] = rtt_s, rtt_s / 2.0
            return
        self._rttvar_s[k] += RTTVAR_GAIN * (abs(self._srtt_s[k] - rtt_s) - self._rttvar_s[k])
        self._srtt_s[k] += RTT_GAIN * (rtt_s - self._srtt_s[k])

    def resend_interval_s(self, k: int) -> float:
        """How long companion k is given to answer before the tick goes out to it again."""
        if k not in self._srtt_s:
            return self.resend_after_s
        rto = self._srtt_s[k] + 4.0 * self._rttvar_s[k]
        return min(max(rto, MIN_RESEND_S), self.resend_after_s)

    # ------------------------------------------------------------------ decisions

    def startup_deadline_s(self) -> float:
        assert self._start_wall_s is not None, "start() first"
        return self._start_wall_s + self.startup_timeout_s

    def started(self, wall_s: float) -> bool:
        """Every companion has been heard, or the start-up wait is over."""
        return (all(p is not Presence.UNHEARD for p in self.presence.values())
                or wall_s >= self.startup_deadline_s())

    def answer_deadline_s(self) -> float:
        return self._tick_wall_s + self.answer_timeout_s

    def next_deadline_s(self, answered_ms: Mapping[int, int]) -> float:
        """The answer deadline or the next resend to a companion still waited for, whichever
        comes first."""
        return min([self.answer_deadline_s()] + [self._sent_wall_s[k] + self.resend_interval_s(k)
                                                  for k in self.waiting_for(answered_ms)])

    def resend_due(self, answered_ms: Mapping[int, int], wall_s: float) -> list[int]:
        """Companions still waited for whose tick went out their resend interval ago or longer;
        the caller sends them the tick again now."""
        due = [k for k in self.waiting_for(answered_ms)
               if wall_s >= self._sent_wall_s[k] + self.resend_interval_s(k)]
        for k in due:
            self._sent_wall_s[k] = wall_s
            self._resent.add(k)
        return due

    def waiting_for(self, answered_ms: Mapping[int, int]) -> list[int]:
        """Present companions that have not answered the current tick."""
        return [k for k, p in self.presence.items()
                if p is Presence.PRESENT and answered_ms[k] < self._tick_ms]

    def ready(self, answered_ms: Mapping[int, int], wall_s: float) -> tuple[bool, list[int]]:
        """(may the sim advance, companions just marked absent)."""
        for k in [k for k in self._unanswered if answered_ms[k] >= self._tick_ms]:
            self._unanswered.discard(k)
            if k not in self._resent:
                self._answer_time(k, wall_s - self._tick_wall_s)
        waiting = self.waiting_for(answered_ms)
        if not waiting:
            return True, []
        if wall_s < self.answer_deadline_s():
            return False, []
        for k in waiting:
            self.presence[k] = Presence.ABSENT
        return True, waiting


class RealtimeClock:
    """Sim time runs `speedup` times as fast as wall time from `wall0_s`."""

    def __init__(self, speedup: float, wall0_s: float):
        self.speedup = speedup
        self.wall0_s = wall0_s

    def wall_at(self, t_us: int) -> float:
        return self.wall0_s + t_us * 1e-6 / self.speedup

    def lag_s(self, t_us: int, wall_s: float) -> float:
        """How far the sim is behind where it should be, in sim seconds."""
        return (wall_s - self.wall0_s) * self.speedup - t_us * 1e-6
