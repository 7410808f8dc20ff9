"""One control tick's worth of vehicle telemetry, assembled from MAVLink messages.

The vehicle sends, per tick, ATTITUDE_QUATERNION, LOCAL_POSITION_NED and NAMED_VALUE_FLOAT
"PDENS" (the particle sensor), all stamped with one `time_boot_ms` (its clock; in lockstep the
sim time). `TickAssembler.add(msg)` returns a `VehicleSample` when the message completes a tick:
each of the three has been received since the last tick and their stamps lie within
`window_ms` of each other (0, exact, for the SITL; a few ms for an autopilot that stamps its
streams separately). A message older than the last tick is dropped and counted, never used.
Pure: no I/O, no clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cloudtrack.mavio.units import R_from_quat

DENSITY_NAME = "PDENS"
"""NAMED_VALUE_FLOAT name of the particle sensor reading."""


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


@dataclass
class TickAssembler:
    window_ms: int = 0
    counters: AssemblerCounters = field(default_factory=AssemblerCounters)
    _attitude: Any = None
    _position: Any = None
    _density: Any = None
    _last_tick_ms: int = -1

    def reset(self) -> None:
        """Forget everything (the vehicle rebooted or the link was re-established)."""
        self._attitude = self._position = self._density = None
        self._last_tick_ms = -1

    def add(self, msg: Any) -> VehicleSample | None:
        """Feed one decoded message; returns the sample it completes, if any."""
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
        return self._complete()

    def _complete(self) -> VehicleSample | None:
        a, p, d = self._attitude, self._position, self._density
        if a is None or p is None or d is None:
            return None
        stamps = (a.time_boot_ms, p.time_boot_ms, d.time_boot_ms)
        if max(stamps) - min(stamps) > self.window_ms:
            return None
        self._attitude = self._position = self._density = None
        self._last_tick_ms = max(stamps)
        self.counters.ticks += 1
        q_wxyz = np.array([a.q1, a.q2, a.q3, a.q4], dtype=float)
        return VehicleSample(
            time_boot_ms=self._last_tick_ms,
            pos_ned_m=np.array([p.x, p.y, p.z], dtype=float),
            vel_ned_mps=np.array([p.vx, p.vy, p.vz], dtype=float),
            q_wxyz=q_wxyz,
            R_vn=R_from_quat(q_wxyz),
            density=float(d.value),
        )
