"""The messages a vehicle sends about itself, built from one sample of its state.

`VehicleSample` is one vehicle's state at one sim time in plain floats; `build(msg_id, ...)`
turns it into a pymavlink message. Units are converted by `cloudtrack.mavio.units` only.
Rates and throttle in the sample are what the physics obeyed over the last step (after the
omega_max clip), so ATTITUDE, ATTITUDE_QUATERNION and ATTITUDE_TARGET echo what it obeys.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

from cloudtrack.mavio import units
from cloudtrack.mavio.codec import DropCounters
from cloudtrack.mavio.dialect import mavlink as ml
from cloudtrack.mavio.units import GeoPoint
from sitl.modes import FlightModes
from sitl.streams import DISABLED

PDENS_NAME = b"PDENS"
ATTITUDE_IGNORE = ml.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255
"""Reported as PX4 v1.15.0 (official release), the version whose fixed-wing offboard rate
interface this vehicle imitates."""
CAPABILITIES = (ml.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | ml.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | ml.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | ml.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)
_SENSORS = (ml.MAV_SYS_STATUS_SENSOR_3D_GYRO | ml.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | ml.MAV_SYS_STATUS_SENSOR_3D_MAG | ml.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | ml.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | ml.MAV_SYS_STATUS_SENSOR_GPS
            | ml.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | ml.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION)


@dataclass(frozen=True, slots=True)
class VehicleSample:
    t_us: int
    """Sim time since boot, us."""
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    q_wxyz: tuple[float, float, float, float]
    rpy_rad: tuple[float, float, float]
    rates_rps: tuple[float, float, float]
    """[p, q, r] obeyed over the last step."""
    throttle: float
    speed_mps: float
    density: float
    """True particle density at the vehicle (the sensor adds the noise)."""

    @property
    def time_boot_ms(self) -> int:
        return units.us_to_ms(self.t_us)


class TelemetrySource(Protocol):
    """What the builders read besides the sample (the vehicle endpoint provides it)."""

    system_id: int
    modes: FlightModes
    home: GeoPoint
    counters: DropCounters
    density_reading: float
    epoch_unix_us: int


Builder = Callable[[object, VehicleSample, TelemetrySource], object]


def _heartbeat(mav, s: VehicleSample, src: TelemetrySource):
    m = src.modes
    return mav.heartbeat_encode(ml.MAV_TYPE_FIXED_WING, ml.MAV_AUTOPILOT_PX4, m.base_mode,
                                m.custom_mode, m.system_status)


def _sys_status(mav, s: VehicleSample, src: TelemetrySource):
    errors = min(src.counters.total(), 0xFFFF)
    return mav.sys_status_encode(_SENSORS, _SENSORS, _SENSORS, 0, 12600, -1, -1, 0, errors,
                                 0, 0, 0, 0)


def _system_time(mav, s: VehicleSample, src: TelemetrySource):
    return mav.system_time_encode(src.epoch_unix_us + s.t_us, s.time_boot_ms)


def _extended_sys_state(mav, s: VehicleSample, src: TelemetrySource):
    return mav.extended_sys_state_encode(ml.MAV_VTOL_STATE_UNDEFINED, ml.MAV_LANDED_STATE_IN_AIR)


def _attitude(mav, s: VehicleSample, src: TelemetrySource):
    return mav.attitude_encode(s.time_boot_ms, *s.rpy_rad, *s.rates_rps)


def _attitude_quaternion(mav, s: VehicleSample, src: TelemetrySource):
    return mav.attitude_quaternion_encode(s.time_boot_ms, *s.q_wxyz, *s.rates_rps)


def _local_position_ned(mav, s: VehicleSample, src: TelemetrySource):
    return mav.local_position_ned_encode(s.time_boot_ms, *s.pos_ned_m, *s.vel_ned_mps)


def _global_position_int(mav, s: VehicleSample, src: TelemetrySource):
    lat, lon, alt = units.ned_to_geo(s.pos_ned_m, src.home)
    vn, ve, vd = s.vel_ned_mps
    return mav.global_position_int_encode(
        s.time_boot_ms, units.deg_e7(float(lat)), units.deg_e7(float(lon)),
        units.m_to_mm(float(alt)), units.m_to_mm(-s.pos_ned_m[2]), units.mps_to_cmps(vn),
        units.mps_to_cmps(ve), units.mps_to_cmps(vd), units.heading_cdeg(vn, ve))


def _attitude_target(mav, s: VehicleSample, src: TelemetrySource):
    return mav.attitude_target_encode(s.time_boot_ms, ATTITUDE_IGNORE, s.q_wxyz, *s.rates_rps,
                                      s.throttle)


def _named_value_float(mav, s: VehicleSample, src: TelemetrySource):
    return mav.named_value_float_encode(s.time_boot_ms, PDENS_NAME, src.density_reading)


def _vfr_hud(mav, s: VehicleSample, src: TelemetrySource):
    vn, ve, vd = s.vel_ned_mps
    heading_deg = int(round(math.degrees(s.rpy_rad[2]))) % 360
    return mav.vfr_hud_encode(s.speed_mps, math.hypot(vn, ve), heading_deg,
                              int(round(100 * s.throttle)), src.home.alt_amsl_m - s.pos_ned_m[2],
                              -vd)


def _home_position(mav, s: VehicleSample, src: TelemetrySource):
    h = src.home
    return mav.home_position_encode(units.deg_e7(h.lat_deg), units.deg_e7(h.lon_deg),
                                    units.m_to_mm(h.alt_amsl_m), 0.0, 0.0, 0.0,
                                    (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, s.t_us)


def _autopilot_version(mav, s: VehicleSample, src: TelemetrySource):
    return mav.autopilot_version_encode(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8,
                                        [0] * 8, [0] * 8, 0, 0, src.system_id)


BUILDERS: dict[int, Builder] = {
    ml.MAVLINK_MSG_ID_HEARTBEAT: _heartbeat,
    ml.MAVLINK_MSG_ID_SYS_STATUS: _sys_status,
    ml.MAVLINK_MSG_ID_SYSTEM_TIME: _system_time,
    ml.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _extended_sys_state,
    ml.MAVLINK_MSG_ID_HOME_POSITION: _home_position,
    ml.MAVLINK_MSG_ID_AUTOPILOT_VERSION: _autopilot_version,
    ml.MAVLINK_MSG_ID_ATTITUDE: _attitude,
    ml.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global_position_int,
    ml.MAVLINK_MSG_ID_VFR_HUD: _vfr_hud,
    ml.MAVLINK_MSG_ID_ATTITUDE_TARGET: _attitude_target,
    # the lockstep tick telemetry, last and in this order (DESIGN.md "Time"): the position
    # closes a companion's tick (companion.vehicle.telemetry), so the attitude and the sensor
    # reading of its stamp come before it
    ml.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _attitude_quaternion,
    ml.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: _named_value_float,
    ml.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _local_position_ned,
}
TICK_MESSAGES = (ml.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, ml.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
                 ml.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
SLOW_MESSAGES = (ml.MAVLINK_MSG_ID_HEARTBEAT, ml.MAVLINK_MSG_ID_SYS_STATUS,
                 ml.MAVLINK_MSG_ID_SYSTEM_TIME, ml.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
"""1 Hz on every link."""
REQUEST_ONLY = (ml.MAVLINK_MSG_ID_HOME_POSITION, ml.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
"""Sent on MAV_CMD_REQUEST_MESSAGE, streamed only when someone sets an interval."""


def default_intervals_us(fast_us: int, tick_us: int) -> dict[int, int]:
    """Default stream intervals of one link, in BUILDERS order: tick telemetry every `tick_us`,
    the other fast messages every `fast_us`, status at 1 Hz."""
    out = {}
    for msg_id in BUILDERS:
        if msg_id in SLOW_MESSAGES:
            out[msg_id] = 1_000_000
        elif msg_id in REQUEST_ONLY:
            out[msg_id] = DISABLED
        elif msg_id in TICK_MESSAGES:
            out[msg_id] = tick_us
        else:
            out[msg_id] = fast_us
    return out


def build(msg_id: int, mav, sample: VehicleSample, src: TelemetrySource):
    return BUILDERS[msg_id](mav, sample, src)


STATUSTEXT_CHUNK = 50


def statustext_messages(mav, severity: int, text: str, text_id: int) -> list:
    """STATUSTEXT for `text`: one message when it fits in 50 characters, else MAVLink 2 chunks
    sharing `text_id` (1..65535) with chunk_seq 0, 1, ... (the last one shorter than 50 or
    followed by an empty chunk)."""
    data = text.encode("utf-8", errors="replace")
    if len(data) <= STATUSTEXT_CHUNK:
        return [mav.statustext_encode(severity, data, 0, 0)]
    chunks = [data[i:i + STATUSTEXT_CHUNK] for i in range(0, len(data), STATUSTEXT_CHUNK)]
    if len(chunks[-1]) == STATUSTEXT_CHUNK:
        chunks.append(b"")
    return [mav.statustext_encode(severity, c, text_id, k) for k, c in enumerate(chunks)]
