"""One control tick's worth of vehicle telemetry, assembled from MAVLink messages.

The vehicle sends, per tick, ATTITUDE_QUATERNION, LOCAL_POSITION_NED and NAMED_VALUE_FLOAT
"PDENS" (the particle sensor), all stamped with one `time_boot_ms` (its clock; in lockstep the
sim time). `TickAssembler.add(msg, now_s)` returns a `VehicleSample` when the message completes a tick:
each of the three has been received since the last tick and their stamps lie within
`window_ms` of each other (0, exact, for the SITL; a few ms for an autopilot that stamps its
streams separately). A message older than the last tick is dropped and counted, never used.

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
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cloudtrack.mavio.units import R_from_quat

DENSITY_NAME = "PDENS"
"""NAMED_VALUE_FLOAT name of the particle sensor reading."""
JUMP_CONFIRM_S = 1.0
"""Wall time another timeline must go on, with no tick of the current one, before it is taken
(module docstring): longer than any period of the tick streams a daemon asks for (1 Hz or
faster), so that while the vehicle still feeds its own ticks a forger's, however many and
however fast, never take over."""
QUATERNION_NORM_TOL = 1e-3
"""| |q| - 1 | allowed (float32 rounding is 1e-7; an autopilot normalises its attitude)."""
MAX_DISTANCE_M = 1.0e6
"""A local NED position beyond this (1000 km from home) is no local position."""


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
    time_boot_ms: int
    """The vehicle's stamp of this tick (the latest of the three messages)."""
    pos_ned_m: np.ndarray
    """Position, NED, (3,), m."""
    vel_ned_mps: np.ndarray
    """Velocity, NED, (3,), m/s."""
    q_wxyz: np.ndarray
    """Attitude quaternion w, x, y, z (body = velocity frame for the paper's model)."""
    R_vn: np.ndarray
    """R_v^n, (3, 3): velocity (body) frame to NED."""
    density: float
    """Particle density at the vehicle (sensor units)."""

    @property
    def t_s(self) -> float:
        """The vehicle's time in seconds: the control's clock."""
        return self.time_boot_ms / 1000.0

    @property
    def speed_mps(self) -> float:
        """V = |v| (the paper's model flies along its velocity frame's x axis, Eq. 30)."""
        return float(np.linalg.norm(self.vel_ned_mps))


@dataclass
class AssemblerCounters:
    ticks: int = 0
    stale: int = 0
    """Messages older than the last assembled tick (reordered or duplicated datagrams)."""
    superseded: int = 0
    """Incomplete ticks overwritten by a newer message of the same kind (a lost datagram)."""
    non_finite: int = 0
    """Ticks with a NaN or infinite value."""
    out_of_range: int = 0
    """Ticks with a finite value no vehicle has (quaternion norm, position, speed)."""
    implausible_step: int = 0
    """Ticks stamped more than max_step_ms past the last one (held as another timeline)."""
    clock_jumps: int = 0
    """Jumps of the vehicle's clock confirmed (JUMP_CONFIRM_S) and taken."""

    def __str__(self) -> str:
        return (f"stale {self.stale} lost {self.superseded} non-finite {self.non_finite} "
                f"out of range {self.out_of_range} implausible step {self.implausible_step} "
                f"clock jumps {self.clock_jumps}")


@dataclass
class TickAssembler:
    window_ms: int = 0
    limits: TelemetryLimits | None = None
    """None: values and stamps are not checked (tests of the assembly alone)."""
    counters: AssemblerCounters = field(default_factory=AssemblerCounters)
    _attitude: Any = None
    _position: Any = None
    _density: Any = None
    _last_tick_ms: int = -1
    _jump: tuple[int, float] | None = None
    """The other timeline: (its newest stamp, the wall time of its first tick)."""

    def reset(self) -> None:
        """Forget everything (the vehicle rebooted or the link was re-established)."""
        self._attitude = self._position = self._density = None
        self._last_tick_ms = -1
        self._jump = None

    def add(self, msg: Any, now_s: float) -> VehicleSample | None:
        """Feed one decoded message, heard at the caller's wall time `now_s`; returns the
        sample it completes, if any."""
        kind = msg.get_type()
        if kind == "ATTITUDE_QUATERNION":
            slot = "_attitude"
        elif kind == "LOCAL_POSITION_NED":
            slot = "_position"
        elif kind == "NAMED_VALUE_FLOAT" and msg.name == DENSITY_NAME:
            slot = "_density"
        else:
            return None
        if msg.time_boot_ms <= self._last_tick_ms:
            self.counters.stale += 1
            return None
        if getattr(self, slot) is not None:
            self.counters.superseded += 1
        setattr(self, slot, msg)
        return self._complete(now_s)

    def _complete(self, now_s: float) -> VehicleSample | None:
        a, p, d = self._attitude, self._position, self._density
        if a is None or p is None or d is None:
            return None
        stamps = (a.time_boot_ms, p.time_boot_ms, d.time_boot_ms)
        if max(stamps) - min(stamps) > self.window_ms:
            return None
        self._attitude = self._position = self._density = None
        stamp = max(stamps)
        q_wxyz = np.array([a.q1, a.q2, a.q3, a.q4], dtype=float)
        pos = np.array([p.x, p.y, p.z], dtype=float)
        vel = np.array([p.vx, p.vy, p.vz], dtype=float)
        density = float(d.value)
        if self.limits is not None and not (self._plausible(q_wxyz, pos, vel, density)
                                            and self._in_step(stamp, now_s)):
            return None
        self._last_tick_ms = stamp
        self.counters.ticks += 1
        return VehicleSample(time_boot_ms=stamp, pos_ned_m=pos, vel_ned_mps=vel, q_wxyz=q_wxyz,
                             R_vn=R_from_quat(q_wxyz), density=density)

    def _plausible(self, q_wxyz: np.ndarray, pos: np.ndarray, vel: np.ndarray,
                   density: float) -> bool:
        c, lim = self.counters, self.limits
        if not (np.isfinite(q_wxyz).all() and np.isfinite(pos).all() and np.isfinite(vel).all()
                and math.isfinite(density)):
            c.non_finite += 1
            return False
        if (abs(float(np.linalg.norm(q_wxyz)) - 1.0) > QUATERNION_NORM_TOL
                or float(np.linalg.norm(pos)) > lim.max_distance_m
                or float(np.linalg.norm(vel)) > lim.max_speed_mps):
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
