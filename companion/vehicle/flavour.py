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
hard-coded, then its own guided navigation again); its hold is LOITER (mode 12); its take-off is
mode TAKEOFF (13) to TKOFF_ALT (it refuses MAV_CMD_NAV_TAKEOFF). With the attitude used,
ArduPlane forces all three Euler angles of `q` whatever the rate bits say (its mask test
`attitude_mask & 0b10000100` holds for the attitude bit alone), and the yaw it takes is not a
heading: Attitude.cpp, calc_nav_yaw_coordinated, sets the rudder to it, commanded_rudder =
forced_rpy_cd.z, the Euler yaw in centidegrees clipped to +-4500 (full rudder). The target's yaw
is therefore the rudder asked for, 0: neutral, the turn made by the bank (flown with the yaw
the heading, SITL's plane skidded on full rudder, 1100 or 1900 us by the heading's sign, turned
left banked right, and fell 200 m behind its leader). The body
rates become that target through ArduPlane's own angle loops, which command rate = angle error /
time constant, so the roll target is the bank now advanced along the commanded roll rate by
ARDUPLANE_TCONST_S. The pitch target is not the pitch now advanced (that integrates whatever
pitch ArduPlane holds off its target, 2-3 deg above it at 30-40 deg of bank in SITL, and
climbed the plane 65 m): it comes from the commanded flight path. In GUIDED with a forced
pitch ArduPlane runs no TECS (mode_guided.cpp: nav_pitch_cd = the target, calc_nav_pitch
skipped) and flies nav_pitch + PTCH_TRIM_DEG + throttle x KFF_THR2PTCH (Attitude.cpp,
stabilize_pitch); what pitch gives level flight beyond that (the angle of attack, more in a
turn, and the angle loop's own offset) is the airframe's. So

    theta_target = gamma + gamma_dot_c ARDUPLANE_TCONST_S + theta_0,

gamma the measured flight-path angle, gamma_dot_c the commanded one's rate (the Euler pitch
rate of the commanded body rates: the coordinated encoder's climb command, theta_dot =
gamma_dot), theta_0 the pitch target that flies level. That is the airframe's and ArduPlane's
(SITL's plane: about -1 deg wings level, +4 deg at 30 deg of bank), so it is learnt as
theta_0(phi) = c_0 + c_2 x_2, x_2 = sin^2 phi / sin^2 phi_max of the measured bank (the form
the first SITL flight fitted; phi_max the coordinated encoder's largest bank): c = [theta -
gamma, 0] while ArduPlane flies itself (not in GUIDED), and in GUIDED each setpoint corrects c
by normalised least mean squares on what was flown, x = [1, x_2] of the last setpoint,
e = theta_target,last - gamma - c . x, c <- c + e x / |x|^2 (1 - exp(-dt / ARDUPLANE_TRIM_TC_S)):
it settles where the laws ask no climb on average, so the altitude error does not depend on it.
Each flavour says which parameter names its autopilot has (companion.vehicle.params), so
nothing else in the daemon changes.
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
from companion.control.coordinated import CoordinatedParams
from companion.control.tick import OwnState
from companion.vehicle.params import ARDUPLANE_PARAMS, PX4_PARAMS, ParamSet
from companion.vehicle.telemetry import VehicleSample


class AutopilotFlavour(Protocol):
    params: ParamSet
    """The autopilot's parameter names."""

    def setpoint(self, time_boot_ms: int, rates_rps: np.ndarray, throttle: float,
                 q_wxyz: np.ndarray, vel_ned_mps: np.ndarray) -> Any:
        """The setpoint message for body rates [p, q, r] (rad/s) and a throttle in 0..1, the
        vehicle's attitude now being q_wxyz and its velocity vel_ned_mps (NED, m/s)."""

    def offboard_command(self) -> Any:
        """The command that hands the vehicle to the companion's setpoints."""

    def hold_command(self) -> Any:
        """The command that makes the vehicle hold on its own (on exit, on request)."""

    def arm_command(self) -> Any:
        """The command that arms the vehicle."""

    def takeoff_messages(self, alt_amsl_m: float, home_alt_amsl_m: float | None) -> list:
        """What launches the armed vehicle on the ground to alt_amsl_m (metres above mean sea
        level), its home being at home_alt_amsl_m (None: not heard yet); the last one is the
        command whose acceptance says it goes; [] while it cannot be said yet."""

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
                 q_wxyz: np.ndarray, vel_ned_mps: np.ndarray) -> Any:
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

    def takeoff_messages(self, alt_amsl_m: float, home_alt_amsl_m: float | None) -> list:
        """MAV_CMD_NAV_TAKEOFF (param7: metres above mean sea level, as PX4 takes it; latitude,
        longitude and yaw NaN: straight ahead from where it stands; param1, the minimum pitch,
        -1: none of ours, the autopilot's own take-off pitch)."""
        nan = math.nan
        return [self._command(self._m.MAV_CMD_NAV_TAKEOFF, -1.0, 0.0, 0.0, nan, nan, nan,
                              float(alt_amsl_m))]

    def in_offboard(self, heartbeat: Any) -> bool:
        custom = heartbeat.base_mode & self._m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        return bool(custom) and px4.split_custom_mode(heartbeat.custom_mode)[0] == px4.MainMode.OFFBOARD


ARDUPLANE_GUIDED = 15
ARDUPLANE_LOITER = 12
ARDUPLANE_TAKEOFF = 13
"""ArduPlane's mode numbers (its HEARTBEAT custom_mode, MAV_CMD_DO_SET_MODE param2)."""
ARDUPLANE_TCONST_S = 0.5
"""ArduPlane's roll and pitch angle-loop time constants, RLL2SRV_TCONST and PTCH2SRV_TCONST,
at their default (not yet read from the vehicle)."""
ARDUPLANE_RUDDER_YAW_RAD = 0.0
"""The attitude target's Euler yaw, which ArduPlane flies as its rudder (module docstring):
neutral."""
ARDUPLANE_TRIM_TC_S = 2.0
"""Time constant of the learned level-flight pitch theta_0 (module docstring): several of the
pitch loop's ARDUPLANE_TCONST_S, so that it does not fight the loop, and short against the
L1 / V of a turn onto the circle (6 s at 16 m/s on L1 = 100 m), over which the pitch a turn
needs changes."""
SIN2_BANK_MAX = math.sin(CoordinatedParams.bank_max_rad) ** 2
"""sin^2 of the largest bank the coordinated encoder commands: the bank term's regressor is
sin^2 phi over it, 0..1 like the constant term's, so NLMS learns both at one pace."""


class ArduPlaneGuided(Px4BodyRates):
    """ArduPlane GUIDED with an attitude target + throttle (module docstring). Keeps the
    learned level-flight pitch and whether the vehicle flies GUIDED (`in_offboard`)."""

    params = ARDUPLANE_PARAMS

    def __init__(self, mavlink: Any, vehicle_sysid: int):
        super().__init__(mavlink, vehicle_sysid)
        self.guided = False
        """The vehicle's last HEARTBEAT said GUIDED."""
        self.level_pitch_coef: np.ndarray | None = None
        """[c_0, c_2] of theta_0(phi), rad (module docstring); None until the first setpoint."""
        self._last: tuple[int, float, float] | None = None
        """(time_boot_ms, pitch target, the bank's regressor) of the last setpoint."""

    def setpoint(self, time_boot_ms: int, rates_rps: np.ndarray, throttle: float,
                 q_wxyz: np.ndarray, vel_ned_mps: np.ndarray) -> Any:
        m = self._m
        phi, theta, _ = (float(x) for x in euler_rpy_from_R(R_from_quat(np.asarray(q_wxyz, dtype=float))))
        p, q, r = (float(x) for x in rates_rps)
        phi_dot = p + (q * math.sin(phi) + r * math.cos(phi)) * math.tan(theta)
        theta_dot = q * math.cos(phi) - r * math.sin(phi)  # the commanded gamma_dot
        vn, ve, vd = (float(x) for x in vel_ned_mps)
        speed = math.sqrt(vn * vn + ve * ve + vd * vd)
        gamma = (math.asin(max(-1.0, min(1.0, -vd / speed)))
                 if speed > encoders.DIRECTIONLESS_MPS else 0.0)
        s2 = math.sin(phi) ** 2 / SIN2_BANK_MAX
        theta_0 = self._level_pitch(int(time_boot_ms), theta, gamma, s2)
        pitch = gamma + theta_dot * ARDUPLANE_TCONST_S + theta_0
        self._last = (int(time_boot_ms), pitch, s2)
        R = Rz_Ry_Rx(ARDUPLANE_RUDDER_YAW_RAD, pitch, phi + phi_dot * ARDUPLANE_TCONST_S)
        return m.MAVLink_set_attitude_target_message(
            int(time_boot_ms), self._target, VEHICLE_COMPONENT,
            m.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE, [float(x) for x in quat_from_R(R)],
            0.0, 0.0, 0.0, float(throttle))

    def _level_pitch(self, time_boot_ms: int, theta: float, gamma: float, s2: float) -> float:
        """theta_0 at this setpoint, sin^2 phi / sin^2 phi_max = s2 (module docstring)."""
        last, c = self._last, self.level_pitch_coef
        dt_s = None if last is None else (time_boot_ms - last[0]) / 1000.0
        if not self.guided or c is None or not 0.0 < dt_s <= ARDUPLANE_TCONST_S:
            c = np.array([theta - gamma, 0.0])  # what it flies on its own, or a fresh start
        else:
            x = np.array([1.0, last[2]])
            error = last[1] - gamma - float(c @ x)
            c = c + error * x / float(x @ x) * (1.0 - math.exp(-dt_s / ARDUPLANE_TRIM_TC_S))
        self.level_pitch_coef = c
        return float(c[0] + c[1] * s2)

    def takeoff_messages(self, alt_amsl_m: float, home_alt_amsl_m: float | None) -> list:
        """A fixed-wing ArduPlane refuses MAV_CMD_NAV_TAKEOFF (flown against its SITL): its
        take-off is mode TAKEOFF (13), which climbs to TKOFF_ALT, metres above home
        (ArduPlane/mode_takeoff.cpp); so that parameter, then the mode. Nothing before the
        home is heard."""
        if home_alt_amsl_m is None:
            return []
        m = self._m
        return [m.MAVLink_param_set_message(self._target, VEHICLE_COMPONENT, b"TKOFF_ALT",
                                            float(alt_amsl_m - home_alt_amsl_m),
                                            m.MAV_PARAM_TYPE_REAL32),
                self._command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                              ARDUPLANE_TAKEOFF)]

    def offboard_command(self) -> Any:
        return self._command(self._m.MAV_CMD_DO_SET_MODE, self._m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                             ARDUPLANE_GUIDED)

    def hold_command(self) -> Any:
        return self._command(self._m.MAV_CMD_DO_SET_MODE, self._m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                             ARDUPLANE_LOITER)

    def in_offboard(self, heartbeat: Any) -> bool:
        custom = heartbeat.base_mode & self._m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        self.guided = bool(custom) and heartbeat.custom_mode == ARDUPLANE_GUIDED
        return self.guided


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
