"""The wire contract every process agrees on (DESIGN.md, "The wire"): ports, system and
component ids, the hand-off command and its deny codes, the `ct:` status texts.

Ports follow PX4's multi-vehicle SITL: UAV k's vehicle listens for its companion on
14580 + k - 1 and sends to it on 14540 + k - 1; its ground-station link listens on
18570 + k - 1 and sends to a ground station on 14550; the daemons' swarm bus binds
14600 + k - 1. A run's `--port-offset` shifts all of them (`Ports`).

The mission events are STATUSTEXT lines, each well inside STATUSTEXT's 50 characters:

- `ct:hold K N E D T`: UAV K (its system id) holds the maximum estimated at (N, E, D), wind-frame
  axes x^w, y^w, z^w in metres with one decimal, found at sim time T seconds (one decimal);
- `ct:formed T`: the formation first converged at sim time T seconds;
- `ct:unsafe K J D T`: UAV K's safety filter found no command within its limits keeping d_s
  from UAV J (0: unknown) and took the least bad, predicted to pass at D m, at sim time T
  (sent once at each onset, with severity WARNING).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

# --- ports -----------------------------------------------------------------------------------
VEHICLE_PORT_BASE = 14580
"""UAV k's vehicle (autopilot or SITL) listens for its companion on 14580 + k - 1."""
COMPANION_PORT_BASE = 14540
"""UAV k's daemon listens for its vehicle on 14540 + k - 1 (as MAVSDK apps do for PX4 SITL)."""
VEHICLE_GCS_PORT_BASE = 18570
"""UAV k's vehicle listens for ground stations on 18570 + k - 1 (PX4 SITL's port)."""
GCS_PORT = 14550
"""Where vehicles send to a ground station."""
BUS_PORT_BASE = 14600
"""UAV k's swarm-bus socket binds 14600 + k - 1 unless configured."""


@dataclass(frozen=True)
class Ports:
    """Every port of a run on one host, shifted by `offset` (to run beside another swarm)."""

    offset: int = 0

    def vehicle(self, k: int) -> int:
        return VEHICLE_PORT_BASE + self.offset + k - 1

    def companion(self, k: int) -> int:
        return COMPANION_PORT_BASE + self.offset + k - 1

    def vehicle_gcs(self, k: int) -> int:
        return VEHICLE_GCS_PORT_BASE + self.offset + k - 1

    def bus(self, k: int) -> int:
        return BUS_PORT_BASE + self.offset + k - 1

    @property
    def gcs(self) -> int:
        return GCS_PORT + self.offset


# --- ids -------------------------------------------------------------------------------------
VEHICLE_COMPONENT = 1
"""MAV_COMP_ID_AUTOPILOT1: UAV k's autopilot (or SITL vehicle) is component 1 of system k."""
COMPANION_COMPONENT = 191
"""MAV_COMP_ID_ONBOARD_COMPUTER: UAV k's daemon."""
GCS_SYSTEM_ID = 255
"""Ground stations and mission scripts."""
GCS_COMPONENT_ID = 190
"""MAV_COMP_ID_MISSIONPLANNER."""
MAX_SYSTEM_ID = 255


# --- the hand-off command --------------------------------------------------------------------
HANDOFF_COMMAND = 31010
"""MAV_CMD_USER_1: param1 is the system id of the UAV that stays at the maximum its group
converges on next (it overrides the scenario's holder policy). Answered with COMMAND_ACK."""


class HandoffDeny(IntEnum):
    """COMMAND_ACK.result_param2 of a DENIED hand-off, with the reason in words (`reason`)."""

    NOT_FLYING = 1
    BAD_UAV = 2
    REFUSED = 3
    UNCONFIRMED = 4

    @property
    def reason(self) -> str:
        return _DENY_REASONS[self]


_DENY_REASONS = {
    HandoffDeny.NOT_FLYING: "the daemon does not fly the laws yet (no vehicle parameters or no group)",
    HandoffDeny.BAD_UAV: "not a UAV of this scenario (or not a whole number)",
    HandoffDeny.REFUSED: "the group cannot take it (it holds already, or the UAV is not a member)",
    HandoffDeny.UNCONFIRMED: "the group's leader node did not confirm it in time",
}


# --- the mission events as STATUSTEXT --------------------------------------------------------
STATUSTEXT_MAX_CHARS = 50
"""The text field of MAVLink's STATUSTEXT."""
HOLD_TAG = "ct:hold"
FORMED_TAG = "ct:formed"
UNSAFE_TAG = "ct:unsafe"


class EventTextError(ValueError):
    """An event that does not fit a STATUSTEXT line."""


@dataclass(frozen=True)
class HoldEvent:
    uav: int
    """System id of the holder."""
    center_w_m: np.ndarray
    """Estimated maximum, wind frame, shape (3,)."""
    t_s: float
    """Sim time of the hand-off."""


def _fit(text: str) -> str:
    if len(text) > STATUSTEXT_MAX_CHARS:
        raise EventTextError(f"{text!r} is {len(text)} characters, STATUSTEXT takes {STATUSTEXT_MAX_CHARS}")
    return text


def _finite(*values: float) -> None:
    if not all(math.isfinite(v) for v in values):
        raise EventTextError(f"event values must be finite, got {values}")


def format_hold(uav: int, center_w_m: np.ndarray, t_s: float) -> str:
    """`ct:hold K N E D T`; raises EventTextError if it would not fit 50 characters."""
    n, e, d = (float(x) for x in np.asarray(center_w_m, dtype=float).reshape(3))
    _finite(n, e, d, float(t_s))
    return _fit(f"{HOLD_TAG} {int(uav)} {n:.1f} {e:.1f} {d:.1f} {float(t_s):.1f}")


def parse_hold(text: str) -> HoldEvent | None:
    """The hold event of a STATUSTEXT line, None if the line is not one (or is malformed)."""
    parts = text.rstrip("\x00").split()
    if len(parts) != 6 or parts[0] != HOLD_TAG:
        return None
    try:
        uav = int(parts[1])
        n, e, d, t = (float(p) for p in parts[2:])
    except ValueError:
        return None
    center = np.array([n, e, d])
    center.setflags(write=False)
    return HoldEvent(uav, center, t)


def format_formed(t_s: float) -> str:
    """`ct:formed T`."""
    _finite(float(t_s))
    return _fit(f"{FORMED_TAG} {float(t_s):.1f}")


def parse_formed(text: str) -> float | None:
    """The sim time of a `ct:formed` line, None if the line is not one."""
    parts = text.rstrip("\x00").split()
    if len(parts) != 2 or parts[0] != FORMED_TAG:
        return None
    try:
        return float(parts[1])
    except ValueError:
        return None


@dataclass(frozen=True)
class UnsafeEvent:
    uav: int
    """System id of the UAV whose safety filter found no command keeping d_s."""
    neighbour: int
    """System id of the neighbour it passes closest to (0: unknown)."""
    closest_m: float
    """The smallest separation predicted under the command it took (the least bad), m."""
    t_s: float
    """Sim time."""


def format_unsafe(uav: int, neighbour: int, closest_m: float, t_s: float) -> str:
    """`ct:unsafe K J D T`: UAV K found no command within its limits keeping d_s from UAV J,
    took the least bad one, predicted to pass at D m, at sim time T."""
    _finite(float(closest_m), float(t_s))
    return _fit(f"{UNSAFE_TAG} {int(uav)} {int(neighbour)} {float(closest_m):.1f} {float(t_s):.1f}")


def parse_unsafe(text: str) -> UnsafeEvent | None:
    """The unsafe event of a STATUSTEXT line, None if the line is not one (or is malformed)."""
    parts = text.rstrip("\x00").split()
    if len(parts) != 5 or parts[0] != UNSAFE_TAG:
        return None
    try:
        return UnsafeEvent(int(parts[1]), int(parts[2]), float(parts[3]), float(parts[4]))
    except ValueError:
        return None
