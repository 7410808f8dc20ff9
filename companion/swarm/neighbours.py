"""The other UAVs as this daemon knows them from the swarm bus, each with its age.

Only states stamped strictly before the current tick are used: in lockstep a neighbour's state
for tick T-1 is always in the socket (it was sent before that daemon answered its vehicle, and
the vehicles advanced only after every answer), while its state for tick T may or may not be;
using the newest state older than T makes the run independent of event-loop scheduling.

What a neighbour's age does (sim time, `timeout_s` = --neighbour-timeout):
- FRESH, age <= timeout_s: an obstacle of Eq. (40) where it will be now, extrapolated from its
  state with its commanded acceleration (p + v age + a age^2 / 2), and alive (it can lead).
- STALE, timeout_s < age <= forget_s: never used as if fresh. It is no longer alive (it cannot
  lead, hold or be waited for) and its samples are not used; with loiter_radius_m 0 it is held
  where the extrapolation put it at the timeout, with zero velocity and acceleration.
- Failsafe. With `loiter_radius_m` (the vehicles' NAV_LOITER_RAD) a neighbour unheard for
  longer than `failsafe_s` (their setpoint timeout: whether its daemon died or only its bus
  states are lost, its vehicle flies on its last setpoint that long, and 0.5 s of states lost
  in a row does not happen on a working bus) is where its autopilot's failsafe puts it: its
  state extrapolated to failsafe_s, then a level right turn of that radius at its speed from
  there, its speed settling on the loiter's airspeed `loiter_speed_mps` (FW_AIRSPD_TRIM)
  (sitl.hold's loiter), with the turn's velocity and centripetal acceleration, for as long as
  the mission runs. The turn is flown through the air mass, so its circle drifts with the wind
  `wind_ned_mps` (the built-in SITL's hold; PX4's holds a fixed ground circle, the same only
  in calm air). The phase of the turn is a
  prediction: a speed off by 1 % moves it 1 % of the distance flown since.
- FORGOTTEN, age > forget_s: dropped. By default forget_s is infinite: a dead member's loiter
  is avoided for as long as the mission runs.
Each change of a neighbour's standing is returned once as a log line. Pure: time is an argument.

Plausible states only: a state of an id that is no UAV of the swarm is dropped and counted
`foreign`; with `NeighbourLimits` (from the airframe), a state with a non-finite value
(`MemberState.finite`) is dropped and counted `non_finite`; one whose ground speed is past
twice v_max, or that does not follow from the sender's newest earlier state (its position off
the trapezoid p + (v + v') dt / 2 by more than a_max dt^2 + POSITION_NOISE_M: a forged state
of a real member's id 1 m away, a teleport) is dropped and counted `implausible`. A sender
whose newest state is older than the timeout starts afresh (as after a restart), so a real
vehicle whose estimate did jump is back within the timeout.

Clocks. Stamps are the sender's vehicle time. With one clock for all (one SITL; autopilots on
GPS time) they are used as they are, so a lockstep run stays exact: a state arrives at most a
tick after its stamp. A vehicle with a clock of its own (another SITL, an autopilot's boot
time) would look stale for ever, or never become usable (stamps in the future), so each
neighbour's offset is estimated from when its states arrive: m = the smallest apparent age
(own tick time minus stamp) of its last OFFSET_WINDOW states. When m < 0 (its clock runs ahead)
or m > timeout_s / 2 (behind by more than a shared clock and a sane network explain), its
stamps are shifted by m into this vehicle's clock, which is logged; otherwise by nothing. Once
shifted, they stay shifted by m as m moves (a shift by m >= 0 is harmless: the earliest arrival
is then 0 s old), until the neighbour restarts: a clock a few ms ahead puts m's jitter about 0,
and switching the shift off and on with it made three PX4 SITLs' daemons log it 187 times in
15 minutes and shift the neighbour's stamps back and forth by those ms. A
neighbour whose stamps jump back by more than the timeout has restarted, but only once its
old timeline has gone silent for the timeout (it is stale by then): its history is reset. A
state stamped that far back while the sender's own states still arrive is a forgery (counted
`implausible`): it would otherwise wipe a live member's history with a single datagram.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field, replace

import numpy as np

from cloudtrack.geometry import GRAVITY_MPS2
from cloudtrack.scenario import VehicleConfig
from companion.swarm.wire import MemberState

HISTORY = 3
"""States kept per neighbour (the newest older than the tick is the one used)."""
OFFSET_WINDOW = 50
"""Arrivals over which a neighbour's clock offset is estimated."""


POSITION_NOISE_M = 0.5
"""What a vehicle's position estimate may step by between two states beyond its motion (an
EKF's correction); a 1 m teleport is past it."""


@dataclass(frozen=True)
class NeighbourLimits:
    max_speed_mps: float
    """Ground speed: v_max in a wind slower than v_max."""
    max_accel_mps2: float
    """|a| bound: the turn at v_max and omega_max, full thrust and gravity."""

    @classmethod
    def of(cls, vehicle: VehicleConfig) -> "NeighbourLimits":
        v = vehicle.v_max_mps
        return cls(2.0 * v, v * vehicle.omega_max_rps + vehicle.thrust_accel_mps2 + GRAVITY_MPS2)

    def follows(self, prev: MemberState | None, s: MemberState) -> bool:
        """`s` is a vehicle's state, and where a vehicle in state `prev` (None: unknown) can
        be (module docstring). Plain floats: it runs for every state heard (9 a tick with 9
        neighbours), where numpy's per-call cost on 3-vectors was most of it."""
        vn, ve, vd = s.vel_ned_mps.tolist()
        if math.sqrt(vn * vn + ve * ve + vd * vd) > self.max_speed_mps:
            return False
        if prev is None:
            return True
        dt = s.t_s - prev.t_s
        if dt <= 0.0:
            return True
        (pn, pe, pd), (qn, qe, qd) = prev.pos_ned_m.tolist(), prev.vel_ned_mps.tolist()
        un, ue, ud = s.pos_ned_m.tolist()
        # off the trapezoid p + (v + v') dt / 2
        en = un - (pn + 0.5 * (qn + vn) * dt)
        ee = ue - (pe + 0.5 * (qe + ve) * dt)
        ed = ud - (pd + 0.5 * (qd + vd) * dt)
        tol = self.max_accel_mps2 * dt * dt + POSITION_NOISE_M
        return math.sqrt(en * en + ee * ee + ed * ed) <= tol


class Standing(enum.Enum):
    FRESH = "fresh"
    STALE = "stale"
    FORGOTTEN = "forgotten"


@dataclass(frozen=True)
class NeighbourObstacles:
    """The neighbours as obstacles at one time, one row per neighbour (M rows, by system id)."""

    sysid: tuple[int, ...]
    pos_ned_m: np.ndarray
    """(M, 3), m."""
    vel_ned_mps: np.ndarray
    """(M, 3), m/s."""
    acc_ned_mps2: np.ndarray
    """(M, 3), m/s^2."""
    age_s: np.ndarray
    """(M,) age of the state each row comes from, s."""
    standing: tuple[Standing, ...]

    def __len__(self) -> int:
        return len(self.sysid)


@dataclass
class NeighbourTable:
    own_sysid: int
    timeout_s: float
    forget_s: float = float("inf")
    loiter_radius_m: float = 0.0
    """A stale neighbour's loiter radius (0: a point where it was)."""
    loiter_speed_mps: float = 0.0
    """The loiter's airspeed (FW_AIRSPD_TRIM; 0: the neighbour's own airspeed)."""
    wind_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """The wind the loiter drifts with, NED m/s."""
    failsafe_s: float = float("inf")
    """With a loiter radius: a neighbour unheard for this long (the vehicles' setpoint timeout,
    COM_OF_LOSS_T) is flying its failsafe loiter (module docstring)."""
    limits: NeighbourLimits | None = None
    """None: states are not checked for plausibility (only for finite values)."""
    n_uav: int | None = None
    """The swarm's UAV ids are 1..n_uav: a state of another id is dropped (`foreign`); None:
    any id."""
    foreign: int = 0
    """States of an id that is no UAV of the swarm."""
    late: int = 0
    """States that arrived older than one already held (reordered datagrams)."""
    non_finite: int = 0
    """States dropped for a NaN or infinite value."""
    implausible: int = 0
    """States dropped as too fast or not following from the sender's earlier state."""
    _states: dict[int, list[MemberState]] = field(default_factory=dict)
    """Per neighbour its last states, stamps in this vehicle's clock."""
    _standing: dict[int, Standing] = field(default_factory=dict)
    _ages: dict[int, deque] = field(default_factory=dict)
    """Per neighbour the apparent ages (own time - its stamp) of its last arrivals."""
    _offset: dict[int, float] = field(default_factory=dict)
    _raw_newest: dict[int, int] = field(default_factory=dict)
    _prepared: tuple | None = None
    """`_evaluate` of a time ahead (`prepare`); dropped when a state arriving changes it."""

    def add(self, s: MemberState, t_now_s: float) -> list[str]:
        """A state arrived (processed at this vehicle's time t_now_s); log lines of a clock
        offset found or gone, or a restart."""
        if s.sysid == self.own_sysid:
            return []
        if self.n_uav is not None and not 1 <= s.sysid <= self.n_uav:
            self.foreign += 1
            return []
        if not s.finite:
            self.non_finite += 1
            return []
        if not self._plausible(s, t_now_s):
            self.implausible += 1
            return []
        used = self._used_prepared(s.sysid)
        log = []
        newest = self._raw_newest.get(s.sysid)
        if newest is not None and s.time_boot_ms < newest - 1000.0 * self.timeout_s:
            kept = self._states.get(s.sysid)
            if kept and t_now_s - kept[-1].t_s <= self.timeout_s:
                self.implausible += 1  # its own timeline is alive: no restart
                return []
            log.append(f"neighbour {s.sysid}: its time went back from {newest / 1000:.2f} s to "
                       f"{s.t_s:.2f} s: it restarted")
            for table in (self._states, self._ages, self._offset):
                table.pop(s.sysid, None)
            newest = None
        self._raw_newest[s.sysid] = s.time_boot_ms if newest is None else max(newest, s.time_boot_ms)
        ages = self._ages.setdefault(s.sysid, deque(maxlen=OFFSET_WINDOW))
        ages.append(t_now_s - s.t_s)
        m = min(ages)
        if s.sysid not in self._offset and (m < 0.0 or m > 0.5 * self.timeout_s):
            log.append(f"neighbour {s.sysid}: its clock is {-m:+.3f} s from ours; its times "
                       f"are shifted into ours")
            self._offset[s.sysid] = m
        offset = self._offset.get(s.sysid)
        if offset is not None:  # shifted once: by m from here on (module docstring)
            offset = self._offset[s.sysid] = m
        if offset:
            s = replace(s, time_boot_ms=s.time_boot_ms + int(round(offset * 1000.0)))
        self._keep(s)
        if used is not self._used_prepared(s.sysid):
            self._prepared = None
        return log

    def _plausible(self, s: MemberState, t_now_s: float) -> bool:
        """`s` (its stamp in its sender's clock) against its sender's newest earlier state
        (ours: shifted by the offset known so far)."""
        if self.limits is None:
            return True
        offset_ms = int(round(self._offset.get(s.sysid, 0.0) * 1000.0))
        shifted = replace(s, time_boot_ms=s.time_boot_ms + offset_ms) if offset_ms else s
        prev = _newest_before(self._states.get(s.sysid, ()), shifted.time_boot_ms + 1)
        if prev is not None and t_now_s - prev.t_s > self.timeout_s:
            prev = None  # silent past the timeout: it starts afresh
        return self.limits.follows(prev, shifted)

    def offset_s(self, sysid: int) -> float:
        """What is added to `sysid`'s times to put them in this vehicle's clock."""
        return self._offset.get(sysid, 0.0)

    def _keep(self, s: MemberState) -> None:
        kept = self._states.setdefault(s.sysid, [])
        if kept and s.time_boot_ms <= kept[-1].time_boot_ms:
            if all(k.time_boot_ms != s.time_boot_ms for k in kept):
                self.late += 1
                kept.append(s)
                kept.sort(key=lambda k: k.time_boot_ms)
        else:
            kept.append(s)
        del kept[:-HISTORY]

    def latest_before(self, sysid: int, t_s: float) -> MemberState | None:
        """The newest state of `sysid` stamped before t_s."""
        return _newest_before(self._states.get(sysid, ()), _ms(t_s))

    def prepare(self, t_s: float) -> None:
        """Evaluate `update(t_s)` ahead (between ticks, for the coming one); the next `update`
        at exactly t_s uses it unless a state that arrived since changes it. The results are
        the same."""
        self._prepared = self._evaluate(t_s)

    def _used_prepared(self, sysid: int) -> MemberState | None:
        """The state of `sysid` a prepared evaluation would use (`_evaluate` depends on the
        states only through these): while it stays the same, so does that evaluation."""
        return None if self._prepared is None else self.latest_before(sysid, self._prepared[0])

    def update(self, t_s: float) -> tuple[NeighbourObstacles, list[str]]:
        """Every known neighbour as an obstacle at t_s (FORGOTTEN ones left out), and the log
        lines of the neighbours whose standing changed."""
        prepared, self._prepared = self._prepared, None
        if prepared is None or prepared[0] != t_s:
            prepared = self._evaluate(t_s)
        _, obstacles, changes, standing = prepared
        self._standing.update(standing)
        return obstacles, changes

    def _evaluate(self, t_s: float) -> tuple[float, NeighbourObstacles, list[str], dict[int, Standing]]:
        """`update(t_s)` without its effect: (t_s, the obstacles, the log lines, the standings
        that changed)."""
        t_ms = _ms(t_s)
        used, ages, standings, changes, changed = [], [], [], [], {}
        for sysid, kept in sorted(self._states.items()):
            s = _newest_before(kept, t_ms)
            if s is None:
                continue
            age = t_s - s.t_s
            standing = (Standing.FRESH if age <= self.timeout_s else
                        Standing.STALE if age <= self.forget_s else Standing.FORGOTTEN)
            if standing is not self._standing.get(sysid):
                changes.append(self._describe(sysid, standing, age))
                changed[sysid] = standing
            if standing is not Standing.FORGOTTEN:
                used.append(s)
                ages.append(age)
                standings.append(standing)
        return t_s, self._extrapolate(used, ages, tuple(standings)), changes, changed

    def _extrapolate(self, used: list[MemberState], ages: list[float],
                     standings: tuple[Standing, ...]) -> NeighbourObstacles:
        """Fresh states where they are now (p + v dt + a dt^2 / 2), stale ones frozen at the
        timeout with zero velocity and acceleration; all rows at once."""
        p = np.array([s.pos_ned_m for s in used]).reshape(-1, 3)
        v = np.array([s.vel_ned_mps for s in used]).reshape(-1, 3)
        a = np.array([s.acc_cmd_ned_mps2 for s in used]).reshape(-1, 3)
        age = np.array(ages, dtype=float)
        dt = np.minimum(age, self.timeout_s)[:, None]
        fresh = (age <= self.timeout_s)[:, None]
        if self.loiter_radius_m > 0.0:  # its own command until its failsafe, then the loiter
            dt = np.minimum(age, self.failsafe_s)[:, None]
        pos, vel = p + v * dt + 0.5 * a * dt * dt, v + a * dt
        acc = np.where(fresh, a, 0.0)
        loitering = age > self.failsafe_s
        if self.loiter_radius_m > 0.0 and loitering.any():
            pos, vel, acc = pos.copy(), vel.copy(), np.where(loitering[:, None], 0.0, a)
            pos[loitering], vel[loitering], acc[loitering] = _loiter(
                pos[loitering], vel[loitering], age[loitering] - self.failsafe_s,
                self.loiter_radius_m, self.loiter_speed_mps, np.asarray(self.wind_ned_mps, dtype=float))
        else:
            vel = np.where(fresh, vel, 0.0)
        return NeighbourObstacles(tuple(s.sysid for s in used), pos, vel, acc, age, standings)

    def alive(self, sysid: int, t_s: float) -> bool:
        """Itself, or a neighbour whose newest state before t_s is fresh."""
        if sysid == self.own_sysid:
            return True
        s = self.latest_before(sysid, t_s)
        return s is not None and t_s - s.t_s <= self.timeout_s

    def states_between(self, after_ms: int, before_ms: int) -> list[MemberState]:
        """The neighbours' states stamped after after_ms and before before_ms (the samples a
        tick has not used yet), in time order, ties by system id."""
        out = [s for sysid in sorted(self._states) for s in self._states[sysid]
               if after_ms < s.time_boot_ms < before_ms]
        return sorted(out, key=lambda s: s.time_boot_ms)

    def _describe(self, sysid: int, standing: Standing, age: float) -> str:
        if standing is Standing.FRESH:
            return f"neighbour {sysid}: fresh (state {age:.2f} s old)"
        if standing is Standing.STALE:
            return (f"neighbour {sysid}: stale, no state for {age:.2f} s: held as a fixed obstacle "
                    f"where it was extrapolated at {self.timeout_s:g} s, not alive")
        return f"neighbour {sysid}: forgotten after {age:.1f} s without a state"


LOITER_SPEED_TAU_S = 2.0
"""Time constant of the loiter's speed settling on its airspeed (sitl.hold's speed gain of
0.5 /s; a PX4 TECS is of that order)."""


def _loiter(pos: np.ndarray, vel: np.ndarray, dt_s: np.ndarray, radius_m: float,
            speed_mps: float, wind_ned_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where a level right turn of radius_m through the air mass (drifting with the wind w,
    (3,)) begun at (pos, vel) (K, 3) is dt_s (K,) later, its airspeed settling from |v - w| on
    speed_mps (0: |v - w|) with LOITER_SPEED_TAU_S: position, velocity and acceleration; a row
    without horizontal speed (over the ground, or through the air) stays where it is."""
    air = vel[:, :2] - wind_ned_mps[:2]
    v0 = np.hypot(air[:, 0], air[:, 1])
    moving = (v0 > 1e-9) & (np.hypot(vel[:, 0], vel[:, 1]) > 1e-9)
    vt = v0 if speed_mps <= 0.0 else np.full_like(v0, speed_mps)
    tau = LOITER_SPEED_TAU_S
    decay = np.exp(-dt_s / tau)
    flown = vt * dt_s + (v0 - vt) * tau * (1.0 - decay)
    speed = vt + (v0 - vt) * decay
    u = np.where(moving[:, None], air / np.maximum(v0, 1e-9)[:, None], [1.0, 0.0])
    centre = pos[:, :2] + radius_m * np.stack([-u[:, 1], u[:, 0]], -1)  # to the right
    phi = np.arctan2(pos[:, 1] - centre[:, 1], pos[:, 0] - centre[:, 0]) + flown / radius_m
    c, s = np.cos(phi), np.sin(phi)
    wn, we = float(wind_ned_mps[0]), float(wind_ned_mps[1])
    out_pos = np.where(moving[:, None], np.stack([centre[:, 0] + radius_m * c + wn * dt_s,
                                                  centre[:, 1] + radius_m * s + we * dt_s,
                                                  pos[:, 2]], -1), pos)
    zero = np.zeros_like(c)
    out_vel = np.where(moving[:, None], np.stack([wn - speed * s, we + speed * c, zero], -1), 0.0)
    w2r = speed * speed / radius_m
    out_acc = np.where(moving[:, None], np.stack([-w2r * c, -w2r * s, zero], -1), 0.0)
    return out_pos, out_vel, out_acc


def _ms(t_s: float) -> int:
    return int(round(t_s * 1000.0))


def _newest_before(kept, t_ms: int) -> MemberState | None:
    """The newest of `kept` (in time order) stamped before t_ms."""
    for s in reversed(kept):
        if s.time_boot_ms < t_ms:
            return s
    return None
