"""A control tick out of the vehicle's telemetry, as any autopilot streams it.

A tick runs on each LOCAL_POSITION_NED, with the newest ATTITUDE_QUATERNION aligned to the
position's stamp: the attitude is turned on by its own body rates over the stamps' difference
(exactly itself when the two share a stamp, as in the built-in SITL's lockstep tick). An
autopilot stamps its streams separately and at rates of its own (PX4 sends the attitude and the
position from different modules), so the attitude may be older or newer than the position by up
to `attitude_bound_ms`: ATTITUDE_BOUND_INTERVALS intervals of the attitude stream, the interval
asked for (SET_MESSAGE_INTERVAL) or the one measured from its stamps, whichever is longer (one
lost attitude datagram is tolerated; a position with no attitude that close is no tick, counted
`no_attitude`). The particle density is not part of the tick (companion.sensor).

`TickAssembler.add(msg, now_s)` returns a `VehicleSample` when the message completes a tick.
Its times: `vehicle_ms`, the position's own `time_boot_ms` (what the setpoint is stamped with: the lockstep
answer), and `t_ms`, the mission's time, `vehicle_ms - offset_ms` (companion.vehicle.mission_clock:
0 while mission time is the vehicle's own). A message older than the last tick is dropped and
counted, never used. `rates` measures each stream's interval from its stamps (the asked rates
are checked against it).

Every tick is checked before it is used (`TelemetryLimits`), each refusal counted by reason:
- its values: all finite, the quaternion of unit norm, the position within `max_distance_m`
  of home and the ground speed within `max_speed_mps`;
- its stamp: at most `max_step_ms` past the last tick's. A tick stamped further ahead (one
  forged tick stamped 0xFFFFFF00 would otherwise make every real one stale for good) is held
  as the start of another timeline, used only once that timeline has gone on for
  JUMP_CONFIRM_S of the caller's wall time, each tick within `max_step_ms` of the one before,
  and the current timeline brought no tick meanwhile (the vehicle's clock did jump). A stamp
  that goes back is stale here; a rebooted vehicle is picked up through the link (its
  heartbeats after a silence reset this assembler).
Pure: no I/O; the wall time comes with each message.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cloudtrack.mavio.units import R_from_quat_one

JUMP_CONFIRM_S = 1.0
"""Wall time another timeline must go on, with no tick of the current one, before it is taken
(module docstring): longer than any period of the tick streams a daemon asks for (1 Hz or
faster), so that while the vehicle still feeds its own ticks a forger's, however many and
however fast, never take over."""
QUATERNION_NORM_TOL = 1e-3
"""| |q| - 1 | allowed (float32 rounding is 1e-7; an autopilot normalises its attitude)."""
MAX_DISTANCE_M = 1.0e6
"""A local NED position beyond this (1000 km from home) is no local position."""
ATTITUDE_BOUND_INTERVALS = 2
"""How many attitude intervals apart the attitude and the position of a tick may be stamped."""
RATE_WINDOW = 9
"""Stamps of a stream over which its interval is measured."""
ATTITUDE_KIND = "ATTITUDE_QUATERNION"
POSITION_KIND = "LOCAL_POSITION_NED"
TICK_KINDS = (ATTITUDE_KIND, POSITION_KIND)
"""The telemetry a tick is made of, the position last."""


@dataclass(frozen=True)
class TelemetryLimits:
    max_speed_mps: float
    """Highest plausible ground speed, m/s."""
    max_step_ms: int
    """Largest plausible step of `time_boot_ms` from one tick to the next."""
    max_distance_m: float = MAX_DISTANCE_M

    @classmethod
    def of(cls, v_max_mps: float, link_timeout_s: float, time_rate: float) -> "TelemetryLimits":
        """A vehicle that flies at most v_max_mps through the air, in a wind slower than that
        (else it could not fly a mission: twice v_max over the ground); its clock runs
        `time_rate` times the wall clock's, and a link silent for link_timeout_s is lost
        (the assembler is reset then), so no step between two ticks is longer."""
        return cls(2.0 * v_max_mps, int(math.ceil(1000.0 * link_timeout_s * time_rate)))


@dataclass(frozen=True)
class VehicleSample:
    t_ms: int
    """Mission time of this tick, ms (the control's clock; module docstring)."""
    pos_ned_m: np.ndarray
    """Position, NED, (3,), m."""
    vel_ned_mps: np.ndarray
    """Velocity, NED, (3,), m/s."""
    q_wxyz: np.ndarray
    """Attitude quaternion w, x, y, z at the position's stamp (body = velocity frame for the
    paper's model)."""
    R_vn: np.ndarray
    """R_v^n, (3, 3): velocity (body) frame to NED."""
    density: float = math.nan
    """The particle sensor's reading this tick carries (companion.sensor), NaN: none new."""
    vehicle_ms: int | None = None
    """The vehicle's `time_boot_ms` of the position (the setpoint's stamp); None: t_ms."""

    @property
    def t_s(self) -> float:
        """Mission time in seconds: the control's clock."""
        return self.t_ms / 1000.0

    @property
    def stamp_ms(self) -> int:
        """The vehicle's own stamp of this tick: what its setpoint answers."""
        return self.t_ms if self.vehicle_ms is None else self.vehicle_ms

    def airspeed_mps(self, wind_ned_mps: np.ndarray) -> float:
        """V = |v - w| in the wind w (3,) NED m/s: the paper's model flies along its velocity
        frame's x axis through the air mass (Eq. 30 in the wind frame)."""
        return float(np.linalg.norm(self.vel_ned_mps - wind_ned_mps))


@dataclass
class AssemblerCounters:
    ticks: int = 0
    stale: int = 0
    """Messages older than the last assembled tick (reordered or duplicated datagrams)."""
    no_attitude: int = 0
    """Positions with no attitude stamped within the bound of them (a lost or late stream)."""
    non_finite: int = 0
    """Ticks with a NaN or infinite value."""
    out_of_range: int = 0
    """Ticks with a finite value no vehicle has (quaternion norm, position, speed)."""
    implausible_step: int = 0
    """Ticks stamped more than max_step_ms past the last one (held as another timeline)."""
    clock_jumps: int = 0
    """Jumps of the vehicle's clock confirmed (JUMP_CONFIRM_S) and taken."""

    def __str__(self) -> str:
        return (f"stale {self.stale} no attitude {self.no_attitude} non-finite {self.non_finite} "
                f"out of range {self.out_of_range} implausible step {self.implausible_step} "
                f"clock jumps {self.clock_jumps}")


class StreamRates:
    """Each stream's interval measured from its last RATE_WINDOW stamps (vehicle time)."""

    def __init__(self) -> None:
        self._stamps: dict[str, deque] = {}

    def note(self, kind: str, stamp_ms: int) -> None:
        q = self._stamps.get(kind)
        if q is None:
            q = self._stamps[kind] = deque(maxlen=RATE_WINDOW)
        if not q or stamp_ms > q[-1]:
            q.append(stamp_ms)

    def interval_ms(self, kind: str) -> float | None:
        """The mean interval over the window; None until 3 stamps are in."""
        q = self._stamps.get(kind)
        if q is None or len(q) < 3:
            return None
        return (q[-1] - q[0]) / (len(q) - 1)

    def reset(self) -> None:
        self._stamps.clear()


def align_attitude(q_wxyz, rates_rps, dt_s: float) -> tuple[float, float, float, float]:
    """The attitude (w, x, y, z) dt_s later, turned at the constant body rates [p, q, r]:
    q (x) [cos(|w| dt / 2), w / |w| sin(|w| dt / 2)]."""
    aw, ax, ay, az = (float(v) for v in q_wxyz)
    if dt_s == 0.0:
        return aw, ax, ay, az
    p, q, r = (float(v) for v in rates_rps)
    w = math.sqrt(p * p + q * q + r * r)
    if w * abs(dt_s) < 1e-12:
        return aw, ax, ay, az
    half = 0.5 * w * dt_s
    k = math.sin(half) / w
    bw, bx, by, bz = math.cos(half), k * p, k * q, k * r
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


@dataclass
class TickAssembler:
    attitude_interval_ms: float = 0.0
    """The attitude stream's interval asked for (0: the stamps must be equal until measured)."""
    limits: TelemetryLimits | None = None
    """None: values and stamps are not checked (tests of the assembly alone)."""
    offset_ms: int = 0
    """Vehicle time minus mission time (companion.vehicle.mission_clock)."""
    counters: AssemblerCounters = field(default_factory=AssemblerCounters)
    rates: StreamRates = field(default_factory=StreamRates)
    _attitude: Any = None
    _last_tick_ms: int = -1
    _jump: tuple[int, float] | None = None
    """The other timeline: (its newest stamp, the wall time of its first tick)."""

    def reset(self) -> None:
        """Forget everything (the vehicle rebooted or the link was re-established)."""
        self._attitude = None
        self._last_tick_ms = -1
        self._jump = None
        self.rates.reset()

    @property
    def attitude_bound_ms(self) -> float:
        """How far apart a tick's attitude and position may be stamped (module docstring)."""
        measured = self.rates.interval_ms(ATTITUDE_KIND) or 0.0
        return ATTITUDE_BOUND_INTERVALS * max(self.attitude_interval_ms, measured)

    def add(self, msg: Any, now_s: float) -> VehicleSample | None:
        """Feed one decoded message, heard at the caller's wall time `now_s`; returns the
        sample it completes, if any."""
        kind = msg.get_type()
        if kind == ATTITUDE_KIND:
            if msg.time_boot_ms <= self._last_tick_ms - self.attitude_bound_ms:
                self.counters.stale += 1
                return None
            self.rates.note(kind, msg.time_boot_ms)
            a = self._attitude  # the newest one, unless the held one is a forged stamp ahead
            if (a is None or msg.time_boot_ms >= a.time_boot_ms or self.limits is not None
                    and a.time_boot_ms - msg.time_boot_ms > self.limits.max_step_ms):
                self._attitude = msg
            return None
        if kind != POSITION_KIND:
            return None
        if msg.time_boot_ms <= self._last_tick_ms:
            self.counters.stale += 1
            return None
        self.rates.note(kind, msg.time_boot_ms)
        return self._complete(msg, now_s)

    def _complete(self, p: Any, now_s: float) -> VehicleSample | None:
        a, stamp = self._attitude, p.time_boot_ms
        if a is None or abs(stamp - a.time_boot_ms) > self.attitude_bound_ms:
            self.counters.no_attitude += 1
            return None
        q = align_attitude((a.q1, a.q2, a.q3, a.q4), (a.rollspeed, a.pitchspeed, a.yawspeed),
                           (stamp - a.time_boot_ms) / 1000.0)
        pos, vel = (float(p.x), float(p.y), float(p.z)), (float(p.vx), float(p.vy), float(p.vz))
        if self.limits is not None and not (self._plausible(q, pos, vel)
                                            and self._in_step(stamp, now_s)):
            return None
        self._last_tick_ms = stamp
        self.counters.ticks += 1
        return VehicleSample(t_ms=stamp - self.offset_ms, pos_ned_m=np.array(pos),
                             vel_ned_mps=np.array(vel), q_wxyz=np.array(q), R_vn=R_from_quat_one(*q),
                             vehicle_ms=stamp)

    def _plausible(self, q_wxyz: tuple, pos: tuple, vel: tuple) -> bool:
        c, lim = self.counters, self.limits
        if not all(map(math.isfinite, q_wxyz + pos + vel)):
            c.non_finite += 1
            return False
        if (abs(math.sqrt(sum(v * v for v in q_wxyz)) - 1.0) > QUATERNION_NORM_TOL
                or math.sqrt(sum(v * v for v in pos)) > lim.max_distance_m
                or math.sqrt(sum(v * v for v in vel)) > lim.max_speed_mps):
            c.out_of_range += 1
            return False
        return True

    def _in_step(self, stamp: int, now_s: float) -> bool:
        """The stamp continues this timeline, or confirms a jump (module docstring)."""
        step = self.limits.max_step_ms
        if self._last_tick_ms < 0 or stamp - self._last_tick_ms <= step:
            self._jump = None
            return True
        j = self._jump
        since_s = j[1] if j is not None and 0 < stamp - j[0] <= step else now_s
        if now_s - since_s >= JUMP_CONFIRM_S:
            self._jump = None
            self.counters.clock_jumps += 1
            return True
        self._jump = (stamp, since_s)
        self.counters.implausible_step += 1
        return False
