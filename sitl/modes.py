"""Arming, flight mode and the offboard failsafe of one vehicle, as PX4 fixed-wing does them.

Two modes: HOLD (PX4 AUTO.LOITER, the level loiter of `sitl.hold`) and OFFBOARD. The vehicle
starts disarmed in HOLD, already airborne. OFFBOARD is entered only while armed and while rate
setpoints already stream (one arrived within the setpoint timeout); without a fresh setpoint
for the timeout it drops back to HOLD with the failsafe flag raised (system status CRITICAL)
until a mode is commanded again. Time is the sim time in integer microseconds, given by the
caller.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from cloudtrack.mavio import px4
from cloudtrack.mavio.dialect import mavlink


class Mode(Enum):
    HOLD = px4.AUTO_LOITER
    OFFBOARD = px4.OFFBOARD


@dataclass(frozen=True)
class RateSetpoint:
    """An obeyed SET_ATTITUDE_TARGET: body rates of the velocity frame and throttle."""

    rates_rps: tuple[float, float, float]
    throttle: float
    """Normalised 0..1."""
    t_us: int
    """Sim time of arrival."""


@dataclass(frozen=True)
class Transition:
    """What changed and what the vehicle says about it (STATUSTEXT)."""

    mode: Mode
    text: str
    severity: int


class CommandRefused(Exception):
    """A mode or arming request that is not accepted now; `result` is the MAV_RESULT."""

    def __init__(self, result: int, why: str):
        super().__init__(why)
        self.result = result


_GUIDED_FLAGS = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
                 | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)


class FlightModes:
    def __init__(self) -> None:
        self.armed = False
        self.mode = Mode.HOLD
        self.failsafe = False
        self.setpoint: RateSetpoint | None = None

    def fresh(self, t_us: int, timeout_us: int) -> bool:
        """A setpoint arrived within the timeout."""
        return self.setpoint is not None and t_us - self.setpoint.t_us <= timeout_us

    def arm(self, armed: bool) -> Transition | None:
        """Arm or disarm; disarming leaves OFFBOARD for HOLD (the plane keeps flying)."""
        if armed == self.armed:
            return None
        self.armed = armed
        if armed:
            return Transition(self.mode, "Armed", mavlink.MAV_SEVERITY_INFO)
        self.mode, self.failsafe = Mode.HOLD, False
        return Transition(Mode.HOLD, "Disarmed, holding", mavlink.MAV_SEVERITY_INFO)

    def request(self, mode: Mode, t_us: int, timeout_us: int) -> Transition | None:
        """A commanded mode change; raises CommandRefused when it cannot be entered now."""
        if mode is Mode.OFFBOARD:
            if not self.armed:
                raise CommandRefused(mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                                     "Offboard refused: not armed")
            if not self.fresh(t_us, timeout_us):
                raise CommandRefused(mavlink.MAV_RESULT_TEMPORARILY_REJECTED,
                                     "Offboard refused: no setpoints streaming")
        was_failsafe, self.failsafe = self.failsafe, False
        if mode is self.mode and not was_failsafe:
            return None
        self.mode = mode
        return Transition(mode, f"Mode {mode.name}", mavlink.MAV_SEVERITY_INFO)

    def update(self, t_us: int, timeout_us: int) -> Transition | None:
        """The failsafe check of one step."""
        if self.mode is Mode.OFFBOARD and not self.fresh(t_us, timeout_us):
            self.mode, self.failsafe = Mode.HOLD, True
            return Transition(Mode.HOLD, f"Failsafe: no offboard setpoint for "
                              f"{timeout_us / 1e6:.2f} s, loitering", mavlink.MAV_SEVERITY_WARNING)
        return None

    # --------------------------------------------------------------------- HEARTBEAT fields

    @property
    def base_mode(self) -> int:
        return _GUIDED_FLAGS | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)

    @property
    def custom_mode(self) -> int:
        return self.mode.value

    @property
    def system_status(self) -> int:
        if self.failsafe:
            return mavlink.MAV_STATE_CRITICAL
        return mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
