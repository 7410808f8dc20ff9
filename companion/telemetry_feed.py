"""What the vehicle's telemetry tells the core (companion.core), message by message: the tick's
sample (companion.vehicle.telemetry), the mission time (companion.vehicle.mission_clock), the
scenario's frame (companion.vehicle.geo_frame), whether the vehicle is airborne
(companion.vehicle.launch) and its particle density readings (companion.sensor.sources); all of
it forgotten when the link comes up afresh. Pure: time is an argument."""

from __future__ import annotations

from typing import Any

from cloudtrack.scenario import Scenario
from companion.sensor.sources import SensorFeed
from companion.vehicle.geo_frame import GeoFrame
from companion.vehicle.launch import LaunchGate, takeoff_alt_amsl
from companion.vehicle.mission_clock import MissionClock
from companion.vehicle.supervisor import Supervisor
from companion.vehicle.telemetry import TelemetryLimits, TickAssembler, VehicleSample

FRAME_KINDS = frozenset({"HOME_POSITION", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"})
"""What the shared frame is learnt from (companion.vehicle.geo_frame)."""
LAUNCH_KINDS = frozenset({"EXTENDED_SYS_STATE", "VFR_HUD"})
"""What says whether the vehicle is airborne (companion.vehicle.launch)."""
TELEMETRY_KINDS = frozenset({"ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "NAMED_VALUE_FLOAT",
                             "SYSTEM_TIME"}) | FRAME_KINDS | LAUNCH_KINDS
"""What the tick, the density and the mission time come from: only the autopilot's count."""


class TelemetryFeed:
    def __init__(self, scenario: Scenario, uav: int, sensor: SensorFeed, mavlink: Any,
                 link_timeout_s: float, mission_epoch_unix_s: float | None):
        run = scenario.run
        self.sensor = sensor
        self.mavlink = mavlink
        self.assembler = TickAssembler(1000.0 / run.rate_hz, limits=TelemetryLimits.of(
            scenario.vehicle.v_max_mps, link_timeout_s,
            run.speedup if run.clock == "realtime" else 1.0))
        self.mission_clock = MissionClock(mission_epoch_unix_s)
        self.frame = GeoFrame(scenario.origin)
        """The scenario's NED frame from the vehicle's local one (companion.vehicle.geo_frame)."""
        self.launch = LaunchGate(scenario.launch.min_height_m, scenario.wind.velocity_ned_mps)
        self._start_z_m = float(scenario.uavs[uav - 1].start_position_ned_m[2])
        """The take-off's altitude: this UAV's start position's z (companion.vehicle.launch)."""

    def reset(self) -> None:
        """The link came up (again): telemetry starts afresh."""
        self.assembler.reset()
        self.sensor.reset()
        self.mission_clock.reset()
        self.frame.reset()
        self.launch.reset()
        self.assembler.offset_ms = self.mission_clock.offset_ms or 0

    def add(self, kind: str, msg: Any, now_s: float) -> VehicleSample | None:
        """One of the autopilot's messages (of a TELEMETRY_KINDS kind, `kind`), heard at wall
        time now_s; the tick's sample when it completes one."""
        if kind == "NAMED_VALUE_FLOAT":
            self.sensor.add(self.sensor.source.on_message(msg, self.assembler.offset_ms))
            return None
        if kind == "SYSTEM_TIME":
            if self.mission_clock.on_system_time(msg):
                self.assembler.offset_ms = self.mission_clock.offset_ms
            return None
        if kind in FRAME_KINDS:
            self.frame.on_message(msg)
            if kind != "LOCAL_POSITION_NED":
                return None
        if kind in LAUNCH_KINDS:
            self.launch.on_message(msg, self.mavlink)
            return None
        return self.assembler.add(msg, now_s)

    def check_airborne(self, sample: VehicleSample, supervisor: Supervisor, v_min_mps: float) -> None:
        """Whether the vehicle may be taken (companion.vehicle.launch), for the supervisor;
        while it may not and the daemon takes off, the take-off's messages."""
        s, frame = supervisor, self.frame
        s.airborne = self.launch.airborne(sample, frame, v_min_mps, self.mavlink)
        if not s.airborne:
            s.airborne_why = self.launch.why_not(v_min_mps)
            if s.takeoff:
                alt, home = takeoff_alt_amsl(self._start_z_m, frame), frame.home
                s.takeoff_msgs = [] if alt is None else s.flavour.takeoff_messages(
                    alt, None if home is None else home.alt_amsl_m)
