"""How one autopilot flavour is flown: the setpoint encoders and the mode commands.

The laws end in the velocity frame's rates [0, q_v, r_v] and a throttle (Eq. 34 and the speed
loop). A rate encoder (companion.control.encoders: "paper" or "coordinated", the daemon's
`--encoder`) turns those into the airframe's body rates and says which velocity frame Eq. (34)
is to use; `SampleEncoder` applies it to this vehicle's samples (`encoder_for`).

Then the setpoint message itself, by the autopilot the vehicle's HEARTBEAT names
(`flavour_for_heartbeat`). `Px4BodyRates` is PX4's way (and the built-in SITL's):
SET_ATTITUDE_TARGET with ATTITUDE_IGNORE, body rates in rad/s and `thrust` the normalised
throttle, streamed before and during OFFBOARD (MAV_CMD_DO_SET_MODE, custom main mode 6); its
hold is AUTO.LOITER. `ArduPlaneGuided` is ArduPlane's: in GUIDED (mode 15) it takes an attitude
target, not rates (ArduPlane/GCS_Mavlink.cpp, handle_set_attitude_target: with the yaw rate
ignored, the roll and pitch of `q` and the throttle `thrust` x 100 %, each held for 3 s,
hard-coded, then its own guided navigation again); its hold is LOITER (mode 12). The body
rates become that target through ArduPlane's own angle loops, which command rate = angle error /
time constant: the target is the attitude now advanced along the Euler rates of the commanded
body rates by ARDUPLANE_TCONST_S. Each flavour says which parameter names its autopilot has
(companion.vehicle.params), so nothing else in the daemon changes.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from cloudtrack.geometry import euler_rpy_from_R
from cloudtrack.mavio import px4
from cloudtrack.mavio.units import R_from_quat, quat_from_R
from cloudtrack.scenario import VehicleConfig
from cloudtrack.wire import VEHICLE_COMPONENT
from companion.control import encoders
from companion.control.tick import OwnState
from companion.vehicle.params import ARDUPLANE_PARAMS, PX4_PARAMS, ParamSet
from companion.vehicle.telemetry import VehicleSample


class AutopilotFlavour(Protocol):
    params: ParamSet
    """The autopilot's parameter names."""

    def setpoint(self, time_boot_ms: int, rates_rps: np.ndarray, throttle: float,
                 q_wxyz: np.ndarray) -> Any:
        """The setpoint message for body rates [p, q, r] (rad/s) and a throttle in 0..1, the
        vehicle's attitude now being q_wxyz."""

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

    params = PX4_PARAMS

    def __init__(self, mavlink: Any, vehicle_sysid: int):
        self._m = mavlink
        self._target = vehicle_sysid
        self._q_ignored = [1.0, 0.0, 0.0, 0.0]

    def setpoint(self, time_boot_ms: int, rates_rps: np.ndarray, throttle: float,
                 q_wxyz: np.ndarray) -> Any:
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


ARDUPLANE_GUIDED = 15
ARDUPLANE_LOITER = 12
"""ArduPlane's mode numbers (its HEARTBEAT custom_mode, MAV_CMD_DO_SET_MODE param2)."""
ARDUPLANE_TCONST_S = 0.5
"""ArduPlane's roll and pitch angle-loop time constants, RLL2SRV_TCONST and PTCH2SRV_TCONST,
at their default (not yet read from the vehicle)."""


class ArduPlaneGuided(Px4BodyRates):
    """ArduPlane GUIDED with an attitude target + throttle (module docstring)."""

    params = ARDUPLANE_PARAMS

    def setpoint(self, time_boot_ms: int, rates_rps: np.ndarray, throttle: float,
                 q_wxyz: np.ndarray) -> Any:
        m = self._m
        phi, theta, psi = euler_rpy_from_R(R_from_quat(np.asarray(q_wxyz, dtype=float)))
        p, q, r = (float(x) for x in rates_rps)
        phi_dot = p + (q * math.sin(phi) + r * math.cos(phi)) * math.tan(theta)
        theta_dot = q * math.cos(phi) - r * math.sin(phi)
        R = Rz_Ry_Rx(float(psi), float(theta) + theta_dot * ARDUPLANE_TCONST_S,
                     float(phi) + phi_dot * ARDUPLANE_TCONST_S)
        return m.MAVLink_set_attitude_target_message(
            int(time_boot_ms), self._target, VEHICLE_COMPONENT,
            m.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE, [float(x) for x in quat_from_R(R)],
            0.0, 0.0, 0.0, float(throttle))

    def offboard_command(self) -> Any:
        return self._command(self._m.MAV_CMD_DO_SET_MODE, self._m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                             ARDUPLANE_GUIDED)

    def hold_command(self) -> Any:
        return self._command(self._m.MAV_CMD_DO_SET_MODE, self._m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                             ARDUPLANE_LOITER)

    def in_offboard(self, heartbeat: Any) -> bool:
        custom = heartbeat.base_mode & self._m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return bool(custom) and heartbeat.custom_mode == ARDUPLANE_GUIDED


def Rz_Ry_Rx(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll): body vectors into NED (cloudtrack.geometry's order)."""
    cy, sy, cp, sp, cr, sr = (math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch),
                              math.cos(roll), math.sin(roll))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


FLAVOURS = {"px4": Px4BodyRates, "arduplane": ArduPlaneGuided}


class SampleEncoder:
    """A rate encoder of companion.control.encoders for this vehicle's own samples."""

    def __init__(self, encoder: encoders.RateEncoder):
        self.encoder = encoder

    def own_state(self, sample: VehicleSample, wind_ned_mps: np.ndarray) -> OwnState:
        """This vehicle's state for the laws, (1, ...) rows, in the wind w (3,) NED m/s: its
        airspeed |v - w| and the velocity frame Eq. (34) is to use (tick.OwnState)."""
        return OwnState.flying(sample.pos_ned_m[None], sample.vel_ned_mps[None], sample.R_vn[None],
                               wind_ned_mps, self.encoder)

    def body_rates(self, sample: VehicleSample, own: OwnState,
                   rates_v_rps: np.ndarray) -> np.ndarray:
        """The body rates [p, q, r] (rad/s) that fly the velocity frame's rates [p_v, q_v, r_v]
        at this sample, `own` its `own_state`."""
        return self.encoder.body_rates(sample.t_s, own.air_vel_ned_mps, sample.R_vn[None],
                                       own.speed_mps, np.asarray(rates_v_rps, dtype=float)[None])[0]


def encoder_for(name: str, limits: VehicleConfig) -> SampleEncoder:
    """The rate encoder called `name` (one of companion.control.encoders.ENCODERS), within the
    vehicle's rate limit."""
    return SampleEncoder(encoders.encoder_for(name, limits.omega_max_rps))


def flavour_for(name: str, mavlink: Any, vehicle_sysid: int) -> AutopilotFlavour:
    """The flavour called `name` (a key of FLAVOURS)."""
    return FLAVOURS[name](mavlink, vehicle_sysid)


def flavour_for_heartbeat(heartbeat: Any, mavlink: Any, vehicle_sysid: int) -> AutopilotFlavour:
    """ArduPlane for an ArduPilot fixed-wing's HEARTBEAT, PX4's way for any other."""
    arduplane = (heartbeat.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
                 and heartbeat.type == mavlink.MAV_TYPE_FIXED_WING)
    return flavour_for("arduplane" if arduplane else "px4", mavlink, vehicle_sysid)
