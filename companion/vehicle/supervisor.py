"""The companion's side of the vehicle: find it, read its parameters, ask for its telemetry
rates, then hand it to the setpoints (arm if configured, OFFBOARD) and notice when it is lost.

A pure state machine on wall time (the link is a wall-time thing; the laws run on the vehicle's
time): `on_message(msg, now_s)` for what the vehicle sends, `poll(now_s, ready)` for the messages
to send now (`watch`, the link's watch, and `advance`, the stages' progress; a lockstep daemon
calls `advance` on the vehicle's ticks instead, so that a run repeats). Setpoints themselves
are streamed by the daemon on every telemetry tick, before and during offboard (PX4 accepts
OFFBOARD only while they stream).

Stages: WAIT_VEHICLE (no heartbeat yet, or the link was lost) -> PARAMS -> STANDBY (parameters
known; streaming; waiting for the vehicle to be airborne (companion.vehicle.launch; with
`takeoff` arming it and sending the take-off command until accepted), for the laws to be ready,
for `min_setpoints` setpoints to have gone out and for the vehicle to be armed, arming it when
`arm`) -> ENGAGING (OFFBOARD requested) ->
OFFBOARD. The vehicle leaving OFFBOARD into a failsafe (its HEARTBEAT says MAV_STATE_CRITICAL
or EMERGENCY, as PX4's does: our setpoints did not reach it in time, e.g. a lockstep SITL that
stopped waiting for a slow daemon) is taken back: STANDBY, and OFFBOARD again as soon as the
conditions hold. Leaving it otherwise while the link is up is an operator's decision and is
not fought: stage OVERRIDDEN until the link is lost and found again or the daemon restarts.
`shutdown()` asks for the hold mode.

The telemetry rates are asked for (one SET_MESSAGE_INTERVAL per tick message) until the
vehicle has acknowledged every one of them, again every COMMAND_RETRY_S: a lost request would
leave a stream at the vehicle's default rate, and the laws step once per tick.

Telemetry that goes silent while the link is up (heartbeats still come; a stream was stopped,
e.g. by someone's SET_MESSAGE_INTERVAL(-1)) is asked for again: after TELEMETRY_SILENCE_S
without a tick (`note_telemetry`), once every COMMAND_RETRY_S, first by SET_MESSAGE_INTERVAL
again (INTERVAL_TRIES times), then by MAV_CMD_REQUEST_MESSAGE of each message, the two in
turn from then on. A vehicle flown in offboard that has had no tick for TELEMETRY_GIVE_UP_S
cannot be fed setpoints: it is handed to its autopilot's hold (stage STARVED), and taken back
(STANDBY, then OFFBOARD as above) once its telemetry flows again.
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass, field
from typing import Any

from cloudtrack.scenario import VehicleConfig
from companion.vehicle.flavour import VEHICLE_COMPONENT, AutopilotFlavour, flavour_for_heartbeat
from companion.vehicle.params import ParamRequests

logger = logging.getLogger(__name__)

COMMAND_RETRY_S = 1.0
"""Wall time between repeats of an arm or mode command that has not taken effect."""
TICK_IDS = ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED")
"""The streams a tick is made of (companion.vehicle.telemetry)."""
DENSITY_ID = "NAMED_VALUE_FLOAT"
"""The vehicle's particle sensor stream, asked for when the daemon's sensor is the vehicle's."""
TELEMETRY_SILENCE_S = 1.0
"""Wall time without a tick before it is asked for: a lockstep SITL waits up to its 1 s answer
timeout for a slow daemon, sending nothing meanwhile."""
INTERVAL_TRIES = 2
"""SET_MESSAGE_INTERVAL repeats before REQUEST_MESSAGE is tried."""
TELEMETRY_GIVE_UP_S = TELEMETRY_SILENCE_S + 2 * INTERVAL_TRIES * COMMAND_RETRY_S
"""Wall time without a tick after which a vehicle in offboard goes to its own hold: every kind
of request has been tried twice."""


class Stage(enum.Enum):
    WAIT_VEHICLE = "waiting for the vehicle"
    PARAMS = "reading parameters"
    STANDBY = "streaming setpoints, not yet in offboard"
    ENGAGING = "switching to offboard"
    OFFBOARD = "offboard"
    OVERRIDDEN = "vehicle left offboard; not re-engaging"
    STARVED = "no telemetry: vehicle handed to its own hold; asking for telemetry"
    NO_SENSOR = "particle sensor stale, flying alone: vehicle handed to its own hold"
    HOLD = "hold requested"


@dataclass
class Supervisor:
    mavlink: Any
    """The dialect module (message classes and constants)."""
    flavour: AutopilotFlavour
    vehicle_sysid: int
    fallback: VehicleConfig
    """Parameters the vehicle lacks come from here."""
    rate_hz: float
    """Telemetry rate to ask for."""
    link_timeout_s: float
    arm: bool = False
    density_stream: bool = True
    """Ask for the vehicle's NAMED_VALUE_FLOAT stream too (the sensor is the vehicle's)."""
    sensor_stale: bool = False
    """Set by the daemon: the particle sensor is stale and no other UAV's samples reach this
    one (companion.sensor.sources): a vehicle in offboard is handed to its own hold (stage
    NO_SENSOR) and taken back once the sensor reads again."""
    takeoff: bool = False
    """Launch the vehicle itself (--takeoff): arm, the flavour's take-off (`takeoff_msgs`),
    then offboard once airborne (companion.vehicle.launch)."""
    airborne: bool = True
    """Set by the daemon on each tick: the vehicle may be taken (companion.vehicle.launch)."""
    takeoff_msgs: list = field(default_factory=list)
    """Set by the daemon: the take-off messages, the last one a command (flavour
    `takeoff_messages`; [] while its altitude is not known)."""
    airborne_why: str = ""
    """Set by the daemon: what the vehicle lacks to be airborne (logged once)."""
    min_setpoints: int = 10
    """Setpoints streamed since the link came up before OFFBOARD is requested."""
    stage: Stage = Stage.WAIT_VEHICLE
    params: VehicleConfig | None = None
    loiter: tuple[float, float] | None = None
    """The vehicle's loiter (NAV_LOITER_RAD m, FW_AIRSPD_TRIM m/s; companion.vehicle.params),
    with `params`."""
    armed: bool = False
    vehicle_type: int | None = None
    """MAV_TYPE of the vehicle's HEARTBEAT."""
    cloudtrack_vehicle: bool = False
    """The vehicle answered the paper model's own parameters: the built-in SITL."""
    link_epoch: int = 0
    """Counts the times the link came up; the daemon resets its telemetry on a change."""
    setpoints_since_up: int = 0
    _requests: ParamRequests | None = None
    _last_rx_s: float | None = None
    _last_command_s: float = -float("inf")
    _waiting_logged: bool = False
    _takeoff_accepted: bool = False
    _pending: dict[int, str] = field(default_factory=dict)
    _outbox: list = field(default_factory=list)
    _interval_acks: int = 0
    """SET_MESSAGE_INTERVAL acknowledged since the last requests went out."""
    _interval_sent_s: float | None = None
    _now_s: float = 0.0
    """The time of the last poll or message (the rate requests are stamped with it)."""
    """When the rate requests last went out (None: not yet due)."""
    _telemetry_s: float | None = None
    """Wall time of the last tick (or since when one is expected)."""
    _telemetry_asks: int = 0
    _telemetry_asked_s: float = -float("inf")
    telemetry_requests: int = 0
    """Requests for silent telemetry sent (SET_MESSAGE_INTERVAL or REQUEST_MESSAGE rounds)."""

    # ------------------------------------------------------------------ input

    def on_message(self, msg: Any, now_s: float) -> None:
        if msg.get_srcSystem() != self.vehicle_sysid:
            return
        self._last_rx_s = self._now_s = now_s
        kind = msg.get_type()
        if self.stage is Stage.WAIT_VEHICLE:
            if kind != "HEARTBEAT" or msg.get_srcComponent() != VEHICLE_COMPONENT:
                return
            self.link_epoch += 1
            self.setpoints_since_up = 0
            self._takeoff_accepted = False
            self._telemetry_s, self._telemetry_asks = None, 0
            self.flavour = flavour_for_heartbeat(msg, self.mavlink, self.vehicle_sysid)
            self._requests = ParamRequests(self.fallback, self.flavour.params)
            self._enter(Stage.PARAMS, f"vehicle {self.vehicle_sysid} found (link epoch {self.link_epoch})")
        if kind == "HEARTBEAT" and msg.get_srcComponent() == VEHICLE_COMPONENT:
            self._heartbeat(msg)
        elif kind == "PARAM_VALUE" and self.stage is Stage.PARAMS:
            if self._requests.answer(msg.param_id, msg.param_value) and self._requests.complete:
                self._params_done()
        elif kind == "COMMAND_ACK":
            self._ack(msg)

    def _heartbeat(self, hb: Any) -> None:
        self.armed = bool(hb.base_mode & self.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.vehicle_type = hb.type
        offboard = self.flavour.in_offboard(hb)
        if offboard and self.stage is Stage.ENGAGING:
            self._enter(Stage.OFFBOARD, "vehicle in offboard: flying the laws")
        elif not offboard and self.stage is Stage.OFFBOARD:
            m = self.mavlink
            why = f"vehicle left offboard (custom mode {hb.custom_mode:#x}, armed {self.armed})"
            if hb.system_status in (m.MAV_STATE_CRITICAL, m.MAV_STATE_EMERGENCY):
                self._enter(Stage.STANDBY, f"{why} in a failsafe: re-engaging")
            else:
                self._enter(Stage.OVERRIDDEN, f"{why}: not re-engaging")

    def _ack(self, ack: Any) -> None:
        m = self.mavlink
        if ack.command == m.MAV_CMD_SET_MESSAGE_INTERVAL and ack.result == m.MAV_RESULT_ACCEPTED:
            self._interval_acks += 1
        what = self._pending.pop(ack.command, None)
        if what is None:
            return
        if ack.result != self.mavlink.MAV_RESULT_ACCEPTED:
            name = self.mavlink.enums["MAV_RESULT"][ack.result].name if ack.result in \
                self.mavlink.enums["MAV_RESULT"] else str(ack.result)
            logger.warning("vehicle refused %s: %s", what, name)
        elif what == "take-off":
            self._takeoff_accepted = True
            logger.info("take-off accepted: waiting for the vehicle to be airborne")
        elif ack.command == self.mavlink.MAV_CMD_DO_SET_MODE and self.stage is Stage.ENGAGING:
            self._enter(Stage.OFFBOARD, "offboard accepted: flying the laws")

    def _params_done(self) -> None:
        self.params = self._requests.result()
        self.loiter = self._requests.loiter
        self.cloudtrack_vehicle = self._requests.cloudtrack_vehicle
        self._outbox.extend(self._interval_requests())
        p = self.params
        self._enter(Stage.STANDBY, f"vehicle parameters: V {p.v_min_mps:g}..{p.v_max_mps:g} m/s, "
                                   f"omega_max {p.omega_max_rps:g} rad/s, thrust {p.thrust_accel_mps2:g} "
                                   f"m/s^2, drag {p.drag_coeff_per_m:g} 1/m, setpoint timeout "
                                   f"{p.setpoint_timeout_s:g} s")

    def note_telemetry(self, now_s: float) -> None:
        """A tick of telemetry was assembled."""
        self._telemetry_s = now_s
        self._telemetry_asks = 0
        if self.stage is Stage.STARVED:
            self._enter(Stage.STANDBY, "telemetry flows again: re-engaging")

    @property
    def telemetry_ids(self) -> tuple[str, ...]:
        """The streams whose rates are asked for."""
        return TICK_IDS + ((DENSITY_ID,) if self.density_stream else ())

    def note_setpoint(self) -> None:
        """The daemon sent a setpoint."""
        self.setpoints_since_up += 1

    # ------------------------------------------------------------------ output

    def poll(self, now_s: float, ready: bool) -> list:
        """The messages to send now: `watch` and `advance` together (a vehicle on the wall
        clock); `ready`: the laws have what they need to fly."""
        out = self.watch(now_s)
        return out + self.advance(now_s, ready)

    def watch(self, now_s: float) -> list:
        """The link's own watch, on the wall clock whatever the vehicle's: a link lost, the
        telemetry silent, rate requests unacknowledged."""
        self._now_s = now_s
        if self.stage is Stage.WAIT_VEHICLE or self.stage is Stage.HOLD:
            return []
        if self._last_rx_s is not None and now_s - self._last_rx_s > self.link_timeout_s:
            self._enter(Stage.WAIT_VEHICLE, f"vehicle link lost: nothing for "
                                            f"{now_s - self._last_rx_s:.1f} s; setpoints stopped")
            return []
        if self.stage in (Stage.PARAMS, Stage.OVERRIDDEN):
            return []
        out = self._telemetry_watch(now_s)
        if (self._interval_sent_s is not None and self._interval_acks < len(self.telemetry_ids)
                and now_s - self._interval_sent_s >= COMMAND_RETRY_S
                and now_s - self._telemetry_s < TELEMETRY_SILENCE_S):  # else asked for above
            out += self._interval_requests()
        return out

    def advance(self, now_s: float, ready: bool) -> list:
        """The stages' progress: the parameter requests, arming, OFFBOARD, the sensor's hold.
        A lockstep daemon calls it on each tick, before the tick's setpoint, so that a vehicle
        that steps only when every setpoint is in takes each request at the same tick of every
        run (the SITL answers a request at once, before it steps); otherwise `poll` does."""
        self._now_s = now_s
        if self.stage is Stage.WAIT_VEHICLE or self.stage is Stage.HOLD:
            return []
        out, self._outbox = self._outbox, []
        if self.sensor_stale and self.stage in (Stage.ENGAGING, Stage.OFFBOARD):
            self._enter(Stage.NO_SENSOR, "the particle sensor is stale and no other UAV's samples "
                                         "reach this one: handing the vehicle to its own hold")
            out.append(self._command(now_s, self.flavour.hold_command(), "hold"))
        elif self.stage is Stage.NO_SENSOR and not self.sensor_stale:
            self._enter(Stage.STANDBY, "the particle sensor reads again: re-engaging")
        if self.stage is Stage.PARAMS:
            out += [self._param_request(n) for n in self._requests.due(now_s)]
            if self._requests.complete:  # the last ones fell back to the scenario
                self._params_done()
                out += self._outbox
                self._outbox = []
        elif self.stage is Stage.STANDBY and not self.sensor_stale:
            out += self._standby(now_s, ready)
        elif self.stage is Stage.ENGAGING and now_s - self._last_command_s >= COMMAND_RETRY_S:
            out.append(self._command(now_s, self.flavour.offboard_command(), "offboard"))
        return out

    def _standby(self, now_s: float, ready: bool) -> list:
        if not self.airborne:
            if self.takeoff:
                return self._launch(now_s)
            if not self._waiting_logged:
                logger.info("waiting for the vehicle to be airborne: %s", self.airborne_why)
                self._waiting_logged = True
            return []
        if not ready or self.setpoints_since_up < self.min_setpoints:
            return []
        if not self.armed:
            if not self.arm:
                if not self._waiting_logged:
                    logger.info("waiting for the vehicle to be armed (not configured to arm it)")
                    self._waiting_logged = True
                return []
            if now_s - self._last_command_s >= COMMAND_RETRY_S:
                return [self._command(now_s, self.flavour.arm_command(), "arming")]
            return []
        self._enter(Stage.ENGAGING, "requesting offboard")
        return [self._command(now_s, self.flavour.offboard_command(), "offboard")]

    def _launch(self, now_s: float) -> list:
        """--takeoff on the ground: arm, then the take-off command until it is accepted."""
        if now_s - self._last_command_s < COMMAND_RETRY_S:
            return []
        if not self.armed:
            return [self._command(now_s, self.flavour.arm_command(), "arming")]
        if self._takeoff_accepted or not self.takeoff_msgs:
            return []
        *before, command = self.takeoff_msgs
        return before + [self._command(now_s, command, "take-off")]

    def _telemetry_watch(self, now_s: float) -> list:
        """Requests for silent telemetry, and the hand-back to the hold (module docstring)."""
        if self._telemetry_s is None:
            self._telemetry_s = now_s  # expected from now on
        silent = now_s - self._telemetry_s
        out = []
        if self.stage in (Stage.ENGAGING, Stage.OFFBOARD) and silent >= TELEMETRY_GIVE_UP_S:
            self._enter(Stage.STARVED, f"no telemetry for {silent:.1f} s: the vehicle cannot be "
                                       f"fed setpoints; handing it to its own hold")
            out.append(self._command(now_s, self.flavour.hold_command(), "hold"))
        if silent < TELEMETRY_SILENCE_S or now_s - self._telemetry_asked_s < COMMAND_RETRY_S:
            return out
        self._telemetry_asked_s = now_s
        self._telemetry_asks += 1
        self.telemetry_requests += 1
        by_interval = (self._telemetry_asks <= INTERVAL_TRIES
                       or (self._telemetry_asks - INTERVAL_TRIES) % 2 == 0)
        logger.warning("no telemetry for %.1f s: asking again (%s)", silent,
                       "SET_MESSAGE_INTERVAL" if by_interval else "REQUEST_MESSAGE")
        return out + (self._interval_requests() if by_interval else self._message_requests())

    def _message_requests(self) -> list:
        """MAV_CMD_REQUEST_MESSAGE for each tick telemetry message."""
        m = self.mavlink
        return [m.MAVLink_command_long_message(
            self.vehicle_sysid, VEHICLE_COMPONENT, m.MAV_CMD_REQUEST_MESSAGE, 0,
            getattr(m, f"MAVLINK_MSG_ID_{name}"), 0, 0, 0, 0, 0, 0) for name in self.telemetry_ids]

    def _interval_requests(self) -> list:
        """MAV_CMD_SET_MESSAGE_INTERVAL for the tick telemetry at `rate_hz`."""
        m = self.mavlink
        interval_us = 1e6 / self.rate_hz
        self._pending[m.MAV_CMD_SET_MESSAGE_INTERVAL] = "telemetry rate"
        self._interval_acks, self._interval_sent_s = 0, self._now_s
        return [m.MAVLink_command_long_message(
            self.vehicle_sysid, VEHICLE_COMPONENT, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
            getattr(m, f"MAVLINK_MSG_ID_{name}"), interval_us, 0, 0, 0, 0, 0) for name in self.telemetry_ids]

    def shutdown(self, now_s: float) -> list:
        """Leave the vehicle to itself: the hold mode, when it was ours."""
        flying = self.stage in (Stage.ENGAGING, Stage.OFFBOARD)
        self._enter(Stage.HOLD, "shutting down: vehicle to hold" if flying else "shutting down")
        return [self._command(now_s, self.flavour.hold_command(), "hold")] if flying else []

    @property
    def hold_acknowledged(self) -> bool:
        return self.mavlink.MAV_CMD_DO_SET_MODE not in self._pending

    @property
    def link_up(self) -> bool:
        return self.stage is not Stage.WAIT_VEHICLE

    def _param_request(self, name: str) -> Any:
        return self.mavlink.MAVLink_param_request_read_message(
            self.vehicle_sysid, VEHICLE_COMPONENT, name.encode(), -1)

    def _command(self, now_s: float, msg: Any, what: str) -> Any:
        self._last_command_s = now_s
        self._pending[msg.command] = what
        return msg

    def _enter(self, stage: Stage, why: str) -> None:
        logger.info("%s -> %s: %s", self.stage.name, stage.name, why)
        self.stage = stage
        if stage is Stage.STANDBY:
            self._waiting_logged = False

