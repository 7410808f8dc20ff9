"""One vehicle's MAVLink behaviour, free of sockets and of clocks (aioquic style).

    ep = VehicleEndpoint(config, params)
    out = ep.step(sample)                     # after each physics step: [(Link, datagram)]
    out = ep.receive(Link.GCS, datagram, addr, t_us)  # a datagram that arrived on a link
    ep.command()                              # the rate setpoint to fly, None: the hold

Everything the vehicle says goes out as datagrams per link, several frames to a datagram.
Each link has its own sequence numbers and its own message rates (SET_MESSAGE_INTERVAL acts on
the link it came in on); both links share one `DropCounters`. What it does with what arrives:
routing (`sitl.routing`), commands (`sitl.commands`), the parameter protocol (`sitl.params`),
TIMESYNC, and SET_ATTITUDE_TARGET with ATTITUDE_IGNORE (body rates in rad/s, thrust a throttle
0..1). Whom it obeys and what (`sitl.guard`): control messages on the companion link only from
the companion bound at link-up (else `forged`), setpoints only from it and only in bounds (else
`out_of_range`); a setpoint with any other mask is refused too, never half-obeyed; every refused
setpoint is counted in `setpoints_refused`. Drops and refusals are reported in a log line and a
STATUSTEXT at most once per status period, when they changed.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from cloudtrack.mavio.codec import DropCounters, DropReason, MavCodec, SigningConfig, target_of
from cloudtrack.mavio.dialect import mavlink as ml
from cloudtrack.mavio.units import GeoPoint
from cloudtrack.sensor import SensorNoise
from sitl import commands
from sitl.guard import (CONTROL_MESSAGES, Address, CompanionBinding, interval_in_range,
                        may_control, setpoint_in_bounds)
from sitl.modes import CommandRefused, FlightModes, Mode, RateSetpoint, Transition
from sitl.params import NAMES, ParamError, ParamTable
from sitl.routing import VEHICLE_COMPONENT, Link, route
from sitl.sensor import DensitySensor
from sitl.streams import MessageSchedule
from sitl.telemetry import (ATTITUDE_IGNORE, BUILDERS, TICK_MESSAGES, VehicleSample, build,
                            statustext_messages)

logger = logging.getLogger(__name__)

MAX_DATAGRAM_BYTES = 1200
"""Frames are packed into datagrams up to this size (below any Ethernet MTU)."""
_KNOWN_MASK_BITS = 0b1110_0111
"""Defined bits of ATTITUDE_TARGET_TYPEMASK (bits 3-4 are unused)."""


@dataclass(frozen=True)
class EndpointConfig:
    system_id: int
    home: GeoPoint
    """Geodetic position of the NED origin (GLOBAL_POSITION_INT, HOME_POSITION)."""
    seed: int
    """Scenario seed; the sensor noise of vehicle k is drawn from (seed, k)."""
    tick_us: int
    """Telemetry tick: the sensor is read every tick."""
    physics_step_us: int
    """The physics step: no stream can be faster."""
    companion_intervals_us: dict[int, int]
    gcs_intervals_us: dict[int, int]
    epoch_unix_us: int = 0
    """Unix time of sim time 0 (SYSTEM_TIME)."""
    status_period_us: int = 5_000_000
    """Shortest interval between two drop reports, sim time."""
    signing: SigningConfig | None = None
    sensor: SensorNoise | None = None
    """The sensor's noise model (its noise_std is CT_SENS_NOISE's); None: Gaussian."""


class _SysLog(logging.LoggerAdapter):
    def process(self, msg, kwargs):
        return f"[sys {self.extra['sysid']}] {msg}", kwargs


class _Outbox:
    """Frames waiting to go out, per link, packed into datagrams on `flush`. A link with nobody
    on it (`active[link]` false) is sent nothing."""

    def __init__(self, codecs: dict[Link, MavCodec], active: dict[Link, bool]):
        self._codecs = codecs
        self._active = active
        self._frames: dict[Link, list[bytes]] = {link: [] for link in codecs}

    def send(self, link: Link, msg) -> None:
        if self._active[link]:
            self._frames[link].append(self._codecs[link].encode(msg))

    def raw(self, link: Link, frame: bytes) -> None:
        if self._active[link]:
            self._frames[link].append(bytes(frame))

    def flush(self) -> list[tuple[Link, bytes]]:
        out = []
        for link, frames in self._frames.items():
            datagram = b""
            for f in frames:
                if datagram and len(datagram) + len(f) > MAX_DATAGRAM_BYTES:
                    out.append((link, datagram))
                    datagram = b""
                datagram += f
            if datagram:
                out.append((link, datagram))
            frames.clear()
        return out


class VehicleEndpoint:
    def __init__(self, config: EndpointConfig, params: ParamTable):
        self.config = config
        self.system_id = config.system_id
        self.home = config.home
        self.epoch_unix_us = config.epoch_unix_us
        self.counters = DropCounters()
        self.codecs = {link: MavCodec(config.system_id, VEHICLE_COMPONENT,
                                      signing=config.signing, counters=self.counters)
                       for link in Link}
        self.params = params
        self.modes = FlightModes()
        self.schedules = {Link.COMPANION: MessageSchedule(config.companion_intervals_us),
                          Link.GCS: MessageSchedule(config.gcs_intervals_us)}
        self.sample: VehicleSample | None = None
        """The newest state, from the last `step`."""
        self.density_reading = 0.0
        """The newest sensor reading (PDENS)."""
        self.hold_down_m: float | None = None
        """Altitude the hold keeps (NED down), set when the hold begins."""
        self.answered_tick_ms = -1
        """time_boot_ms of the newest SET_ATTITUDE_TARGET from the bound companion."""
        self.binding = CompanionBinding()
        self.companion_heard = 0
        """Messages heard from the bound companion (the lockstep gate's sign of life)."""
        self.setpoints_refused = 0
        self.forwarded = 0
        self.log = _SysLog(logger, {"sysid": config.system_id})
        self._sensor = DensitySensor(config.seed, config.system_id, config.sensor)
        self._next_sensor_us = 0
        self._next_status_us = config.status_period_us
        self._reported = (0, 0)
        self._text_id = 0
        self.active = {link: True for link in Link}
        """Whether anyone is on a link; the server says (no ground station: GCS inactive)."""
        self._out = _Outbox(self.codecs, self.active)

    # ------------------------------------------------------------------ what physics reads

    @property
    def setpoint_timeout_us(self) -> int:
        return int(round(self.params["COM_OF_LOSS_T"] * 1e6))

    @property
    def sample_ms(self) -> int:
        """time_boot_ms of the newest telemetry (-1 before the first step)."""
        return -1 if self.sample is None else self.sample.t_us // 1000

    def command(self) -> RateSetpoint | None:
        """The setpoint the vehicle flies in OFFBOARD; None when the autopilot holds."""
        return self.modes.setpoint if self.modes.mode is Mode.OFFBOARD else None

    def hold_target(self) -> tuple[float, float, float]:
        """(NED down to hold, airspeed, loiter radius) of the hold."""
        assert self.hold_down_m is not None, "step() has not been called yet"
        return self.hold_down_m, self.params["FW_AIRSPD_TRIM"], self.params["NAV_LOITER_RAD"]

    # ------------------------------------------------------------------ time passes

    @property
    def next_event_us(self) -> int:
        """Sim time of the next thing `step` has to do: a stream, a sensor reading, a drop
        report or the failsafe. Stepping it earlier changes nothing but `sample`."""
        t = min(self._next_sensor_us, self._next_status_us)
        for link, schedule in self.schedules.items():
            if self.active[link] and schedule.next_us is not None:
                t = min(t, schedule.next_us)
        sp = self.modes.setpoint
        if self.modes.mode is Mode.OFFBOARD and sp is not None:
            t = min(t, sp.t_us + self.setpoint_timeout_us + 1)
        return t

    def step(self, sample: VehicleSample) -> list[tuple[Link, bytes]]:
        """The state after a physics step (or the initial state): sensor, failsafe, streams."""
        self.sample = sample
        t = sample.t_us
        if self.hold_down_m is None:
            self.hold_down_m = sample.pos_ned_m[2]
        if t >= self._next_sensor_us:
            self.density_reading = self._sensor.read(sample.density, self.params["CT_SENS_NOISE"])
            self._next_sensor_us = max(self._next_sensor_us + self.config.tick_us, t + 1)
        transition = self.modes.update(t, self.setpoint_timeout_us)
        if transition is not None:
            self._announce(transition)
        if t >= self._next_status_us:
            self._report_drops()
            self._next_status_us = t + self.config.status_period_us
        for link, schedule in self.schedules.items():
            if self.active[link]:
                for msg_id in schedule.due(t):
                    self._out.send(link, build(msg_id, self.codecs[link].mav, sample, self))
        return self._out.flush()

    def repeat_tick(self) -> list[tuple[Link, bytes]]:
        """The tick telemetry of the newest sample to the companion once more (lockstep: it has
        not answered, a datagram may have been lost), encoded afresh: a signed copy of the first
        would be refused as a replay."""
        link = Link.COMPANION
        if self.sample is not None and self.active[link]:
            for msg_id in TICK_MESSAGES:
                if self.schedules[link].interval_us(msg_id) > 0:
                    self._out.send(link, build(msg_id, self.codecs[link].mav, self.sample, self))
        return self._out.flush()

    # ------------------------------------------------------------------ input

    def receive(self, link: Link, datagram: bytes, source: Address,
                t_us: int) -> list[tuple[Link, bytes]]:
        """A datagram from `source` on `link` at sim time t_us; returns what goes out because
        of it."""
        return self.receive_messages(link, self.codecs[link].decode(datagram), source, t_us)

    def receive_messages(self, link: Link, msgs: list, source: Address,
                         t_us: int) -> list[tuple[Link, bytes]]:
        """Messages already decoded by `self.codecs[link]` (the UDP endpoint does that)."""
        for msg in msgs:
            r = route(link, self.system_id, (msg.get_srcSystem(), msg.get_srcComponent()),
                      target_of(msg))
            if r.drop is not None:
                self.counters.add(r.drop)
                continue
            bound = link is Link.COMPANION and self.binding.hear(msg, source, t_us)
            if bound:
                self.companion_heard += 1
            msg_id = msg.get_msgId()
            if r.process and msg_id in CONTROL_MESSAGES and not may_control(
                    link is Link.COMPANION, bound, msg_id):
                self.counters.add(DropReason.FORGED)
                if msg_id == ml.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
                    self.setpoints_refused += 1
                continue
            if r.forward is not None:
                self._out.raw(r.forward, msg.get_msgbuf())
                self.forwarded += 1
            if r.process:
                self._handle(msg, link, t_us)
        return self._out.flush()

    def _handle(self, msg, link: Link, t_us: int) -> None:
        msg_id = msg.get_msgId()
        if msg_id == ml.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            self._on_setpoint(msg, t_us)
        elif msg_id in (ml.MAVLINK_MSG_ID_COMMAND_LONG, ml.MAVLINK_MSG_ID_COMMAND_INT):
            result = commands.execute(self, msg, link, t_us)
            if result != ml.MAV_RESULT_ACCEPTED:
                self.log.debug("command %d from %d/%d: result %d", msg.command,
                               msg.get_srcSystem(), msg.get_srcComponent(), result)
            self._out.send(link, self.codecs[link].mav.command_ack_encode(
                msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        elif msg_id == ml.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            for name in NAMES:
                self._out.send(link, self._param_value(link, name))
        elif msg_id == ml.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            self._on_param_read(msg, link)
        elif msg_id == ml.MAVLINK_MSG_ID_PARAM_SET:
            self._on_param_set(msg, link)
        elif msg_id == ml.MAVLINK_MSG_ID_TIMESYNC and msg.tc1 == 0:
            self._out.send(link, self.codecs[link].mav.timesync_encode(t_us * 1000, msg.ts1))

    def _on_setpoint(self, msg, t_us: int) -> None:
        """A setpoint of the bound companion (`receive_messages` lets no other through)."""
        if msg.time_boot_ms <= self.sample_ms:  # an answer to the tick even when refused
            # below: lockstep waits for the companion, not for the companion to be right; a
            # stamp from the future answers nothing (it would let the sim run ahead)
            self.answered_tick_ms = max(self.answered_tick_ms, msg.time_boot_ms)
        rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        if (msg.type_mask & _KNOWN_MASK_BITS) != ATTITUDE_IGNORE:
            self.setpoints_refused += 1
            return
        if not setpoint_in_bounds(rates, msg.thrust, self.params["CT_OMEGA_MAX"]):
            self.counters.add(DropReason.OUT_OF_RANGE)
            self.setpoints_refused += 1
            return
        self.modes.setpoint = RateSetpoint(rates, msg.thrust, t_us)

    # ------------------------------------------------------------------ parameters

    def _param_value(self, link: Link, name: str):
        return self.codecs[link].mav.param_value_encode(
            name.encode(), self.params[name], ml.MAV_PARAM_TYPE_REAL32, len(NAMES),
            ParamTable.index(name))

    def _on_param_read(self, msg, link: Link) -> None:
        if msg.param_index == -1:
            name = msg.param_id
        elif 0 <= msg.param_index < len(NAMES):
            name = NAMES[msg.param_index]
        else:
            return
        if name in NAMES:
            self._out.send(link, self._param_value(link, name))

    def _on_param_set(self, msg, link: Link) -> None:
        name = msg.param_id
        try:
            value = self.params.set(name, msg.param_value)
        except ParamError as exc:
            self.log.warning("PARAM_SET refused: %s", exc)
            self._statustext(ml.MAV_SEVERITY_WARNING, f"Param refused: {exc}", link)
            if name in NAMES:
                self._out.send(link, self._param_value(link, name))
            return
        self.log.info("%s = %g", name, value)
        for out_link in Link:
            self._out.send(out_link, self._param_value(out_link, name))

    # ------------------------------------------------------------------ command targets

    def arm(self, armed: bool) -> None:
        transition = self.modes.arm(armed)
        if transition is not None:
            self._announce(transition)

    def set_mode(self, mode: Mode, t_us: int) -> None:
        try:
            transition = self.modes.request(mode, t_us, self.setpoint_timeout_us)
        except CommandRefused as exc:
            self.log.warning("%s", exc)
            self._statustext(ml.MAV_SEVERITY_WARNING, str(exc))
            raise
        if transition is not None:
            self._announce(transition)

    def request_message(self, msg_id: int, link: Link) -> bool:
        if msg_id not in BUILDERS or self.sample is None:
            return False
        self._out.send(link, build(msg_id, self.codecs[link].mav, self.sample, self))
        return True

    def beacon(self, sample: VehicleSample) -> list[tuple[Link, bytes]]:
        """A HEARTBEAT of `sample` to the companion, outside every stream (see Fleet.beacon)."""
        link = Link.COMPANION
        self._out.send(link, build(ml.MAVLINK_MSG_ID_HEARTBEAT, self.codecs[link].mav, sample, self))
        return self._out.flush()

    def set_message_interval(self, msg_id: int, interval_us: int, link: Link, t_us: int) -> bool:
        if not interval_in_range(interval_us, self.config.physics_step_us):
            self.counters.add(DropReason.OUT_OF_RANGE)
            return False
        try:
            self.schedules[link].set_interval(msg_id, interval_us, t_us)
        except KeyError:
            return False
        return True

    # ------------------------------------------------------------------ saying things

    def _statustext(self, severity: int, text: str, link: Link | None = None) -> None:
        self._text_id = self._text_id % 0xFFFF + 1
        for out_link in (Link if link is None else (link,)):
            for m in statustext_messages(self.codecs[out_link].mav, severity, text, self._text_id):
                self._out.send(out_link, m)

    def _announce(self, transition: Transition) -> None:
        """A mode change: STATUSTEXT and an immediate HEARTBEAT on both links; a hold begins at
        the altitude the vehicle has now."""
        if transition.mode is Mode.HOLD and self.sample is not None:
            self.hold_down_m = self.sample.pos_ned_m[2]
        level = logging.WARNING if transition.severity <= ml.MAV_SEVERITY_WARNING else logging.INFO
        self.log.log(level, "%s", transition.text)
        self._statustext(transition.severity, transition.text)
        if self.sample is not None:
            for link in Link:
                self._out.send(link, build(ml.MAVLINK_MSG_ID_HEARTBEAT, self.codecs[link].mav,
                                           self.sample, self))

    def _report_drops(self) -> None:
        state = (self.counters.total(), self.setpoints_refused)
        if state == self._reported:
            return
        self._reported = state
        text = f"Dropped: {self.counters}; setpoints refused: {self.setpoints_refused}"
        self.log.warning("%s", text)
        self._statustext(ml.MAV_SEVERITY_NOTICE, text)
