"""How one autopilot flavour is flown: the setpoint encoders and the mode commands.

The laws end in the velocity frame's rates [0, q_v, r_v] and a throttle (Eq. 34 and the speed
loop). A rate encoder (companion.control.encoders: "paper" or "coordinated", the daemon's
`--encoder`) turns those into the airframe's body rates and says which velocity frame Eq. (34)
is to use; `SampleEncoder` applies it to this vehicle's samples (`encoder_for`).

Then the setpoint message itself. `Px4BodyRates`
is PX4's way: SET_ATTITUDE_TARGET with ATTITUDE_IGNORE, body rates in rad/s and `thrust` the
normalised throttle, streamed before and during OFFBOARD (MAV_CMD_DO_SET_MODE, custom main mode
6); its hold is AUTO.LOITER. Another autopilot (ArduPlane GUIDED takes an attitude target, not
rates; DESIGN.md) is another class with the same four methods, chosen in one place
(`flavour_for`), so nothing else in the daemon changes.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from cloudtrack.mavio import px4
from cloudtrack.scenario import VehicleConfig
from cloudtrack.wire import VEHICLE_COMPONENT
from companion.control import encoders
from companion.vehicle.telemetry import VehicleSample


class AutopilotFlavour(Protocol):
    def setpoint(self, time_boot_ms: int, rates_rps: np.ndarray, throttle: float) -> Any:
        """The setpoint message for body rates [p, q, r] (rad/s) and a throttle in 0..1."""

    def offboard_command(self) -> Any:
        """The command that hands the vehicle to the companion's setpoints."""

    def hold_command(self) -> Any:
        """The command that makes the vehicle hold on its own (on exit, on request)."""

    def arm_command(self) -> Any:
        """The command that arms the vehicle."""

    def in_offboard(self, heartbeat: Any) -> bool:
        """Whether the vehicle's HEARTBEAT says it flies the companion's setpoints."""


class Px4BodyRates:
    """PX4 OFFBOARD with body-rate + thrust setpoints (fixed-wing: thrust passes straight to
    the throttle; DESIGN.md, "The wire")."""

    def __init__(self, mavlink: Any, vehicle_sysid: int):
        self._m = mavlink
        self._target = vehicle_sysid
        self._q_ignored = [1.0, 0.0, 0.0, 0.0]

    def setpoint(self, time_boot_ms: int, rates_rps: np.ndarray, throttle: float) -> Any:
        p, q, r = (float(x) for x in rates_rps)
        return self._m.MAVLink_set_attitude_target_message(
            int(time_boot_ms), self._target, VEHICLE_COMPONENT,
            self._m.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE, self._q_ignored,
            p, q, r, float(throttle))

    def _command(self, command: int, *params: float) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        return self._m.MAVLink_command_long_message(self._target, VEHICLE_COMPONENT, command, 0, *p)

    def _set_mode(self, main: int, sub: int = 0) -> Any:
        return self._command(self._m.MAV_CMD_DO_SET_MODE,
                             self._m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def offboard_command(self) -> Any:
        return self._set_mode(px4.MainMode.OFFBOARD)

    def hold_command(self) -> Any:
        return self._set_mode(px4.MainMode.AUTO, px4.AutoSubMode.LOITER)

    def arm_command(self) -> Any:
        return self._command(self._m.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)

    def in_offboard(self, heartbeat: Any) -> bool:
        custom = heartbeat.base_mode & self._m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return bool(custom) and px4.split_custom_mode(heartbeat.custom_mode)[0] == px4.MainMode.OFFBOARD


FLAVOURS = {"px4": Px4BodyRates}


class SampleEncoder:
    """A rate encoder of companion.control.encoders for this vehicle's own samples."""

    def __init__(self, encoder: encoders.RateEncoder):
        self.encoder = encoder

    def velocity_frame(self, sample: VehicleSample) -> np.ndarray:
        """R_v^n (3, 3) for Eq. (34) at this sample."""
        return self.encoder.velocity_frame(sample.vel_ned_mps[None], sample.R_vn[None],
                                           np.array([sample.speed_mps]))[0]

    def body_rates(self, sample: VehicleSample, rates_v_rps: np.ndarray) -> np.ndarray:
        """The body rates [p, q, r] (rad/s) that fly the velocity frame's rates [p_v, q_v, r_v]
        at this sample."""
        return self.encoder.body_rates(sample.t_s, sample.vel_ned_mps[None], sample.R_vn[None],
                                       np.array([sample.speed_mps]),
                                       np.asarray(rates_v_rps, dtype=float)[None])[0]


def encoder_for(name: str, limits: VehicleConfig) -> SampleEncoder:
    """The rate encoder called `name` (one of companion.control.encoders.ENCODERS), within the
    vehicle's rate limit."""
    return SampleEncoder(encoders.encoder_for(name, limits.omega_max_rps))


def flavour_for(name: str, mavlink: Any, vehicle_sysid: int) -> AutopilotFlavour:
    """The flavour called `name` (a key of FLAVOURS)."""
    return FLAVOURS[name](mavlink, vehicle_sysid)
