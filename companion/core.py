"""The companion daemon of one UAV, free of sockets and of clocks (aioquic's QuicConnection style).

    core = CompanionCore(config, unix_time_s=time.time())
    out = core.start(now_s)                     # [ToVehicle | ToBus]: datagrams to send now
    out = core.vehicle_datagram(data, now_s)    # a datagram of the vehicle link (or its messages,
    out = core.vehicle_messages(msgs, now_s)    #   decoded by `core.codec`, as a transport does)
    core.bus_datagram(data, now_s)              # a datagram read from the swarm bus
                                                # (KeepSigningState: the shell writes it down)
    out = core.timer(now_s)                     # at core.next_timer_s (None: no timer)
    out = core.stop(now_s)                      # SIGINT/SIGTERM: hold, then `core.closed`

`now_s` is the caller's monotonic wall time (the link and the real-time split are wall-time
things); the laws run on mission time, from the vehicle's telemetry. Every decision of the daemon is
here: telemetry drives the loop, each complete tick (companion.vehicle.telemetry) answered in
the same event: the particle density's newest reading taken (companion.sensor.sources), the
mission time known (companion.vehicle.mission_clock: until then the neutral setpoint), the
position put in the scenario's frame (companion.vehicle.geo_frame: likewise), the bus heard,
the node built when the vehicle's parameters are known and it is airborne
(companion.vehicle.launch) (and
built afresh when the vehicle's time goes back: it restarted), the node's `fly`, the
SET_ATTITUDE_TARGET stamped with the tick's time_boot_ms (the lockstep answer). The rest of the
tick (the node's `finish`: the leader node's mission and guidance step, this UAV's state onto
the bus, logs, command answers, status texts) is due DEFER_FRACTION of a period later in real
time, when every daemon on the machine has sent its setpoint; in lockstep it runs before the
setpoint goes out, so that the vehicles advance only once every daemon's state of the tick is
in its neighbours' sockets (a lockstep run does not depend on scheduling); anything that needs
the node (the next tick, a command, the stop) runs it first if it is still due. In real time
the bus is heard again DEFER_FRACTION after that, for the coming tick (`UavNode.hear`). Beside
it: the 1 Hz HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER, component 191, and at once when the link
comes up), the supervisor's 20 Hz poll (parameters, telemetry rates, arming, OFFBOARD, link
loss), a status line every STATUS_PERIOD_S, and the wait for the vehicle at start-up.
With a signing key every message in must be signed (companion.signing), and the signing state
goes out, when the config names a signing-state file, as KeepSigningState every
SIGNING_KEEP_PERIOD_S, after every accepted command and at the close: a daemon restarted from
it refuses a capture replayed to it (the MAVLink spec's "Timestamp handling").
`stop` runs what is due, asks for the hold and closes once the vehicle acknowledges it or
HOLD_WAIT_S passes; a closed core does nothing and has no timer, so no half of a tick can run
after the daemon closed its sockets.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace

import numpy as np

from cloudtrack.mavio.codec import DropReason, MavCodec, target_of
from cloudtrack.mavio.dialects import load as load_dialect
from cloudtrack.mavio.signing_store import SigningState
from cloudtrack.wire import COMPANION_COMPONENT, UNSAFE_TAG, VEHICLE_COMPONENT
from companion.commands import CommandHandler
from companion.config import DaemonConfig
from companion.control.speed_loop import SpeedLoopParams
from companion.control.params import ControlParams
from companion.counters import BusSendCounters, CoreCounters, LinkCounters
from companion.finite_setpoint import FiniteSetpoints
from companion.node import UavNode, neutral_throttle
from companion.sensor.sources import SensorFeed, source_for
from companion.signing import signing_config
from companion.status import check_rates, status_line
from companion.swarm.inbox import BusInbox
from companion.swarm.wire import encode_tick
from companion.telemetry_feed import TELEMETRY_KINDS, TelemetryFeed
from companion.timing import Timing
from companion.transmit import KeepSigningState, ToBus, ToRecord, ToVehicle, Transmit
from companion.vehicle.flavour import encoder_for, flavour_for
from companion.vehicle.params import CLOUDTRACK_PARAM
from companion.vehicle.supervisor import Stage, Supervisor
from companion.vehicle.telemetry import VehicleSample

logger = logging.getLogger(__name__)

HEARTBEAT_PERIOD_S = 1.0
POLL_PERIOD_S = 0.05
STATUS_PERIOD_S = 10.0
SIGNING_KEEP_PERIOD_S = 10.0
"""The spec asks for the signing timestamp to be stored at least once a minute."""
HOLD_WAIT_S = 1.0
"""Wall time to wait for the vehicle to acknowledge hold on the way out."""


class VehicleUnreachable(ConnectionError):
    """No heartbeat from the vehicle within the configured wait."""


class CompanionCore:
    def __init__(self, config: DaemonConfig, unix_time_s: float,
                 signing_state: SigningState | None = None):
        """`unix_time_s`: the wall clock now, for the signing timestamps only;
        `signing_state`: the one kept before a restart (None: none yet)."""
        self.config = config
        self.mavlink = m = load_dialect()
        k = config.uav
        self.codec = MavCodec(k, COMPANION_COMPONENT, dialect=m,
                              signing=signing_config(config.signing_key, 0, unix_time_s, signing_state))
        """The vehicle link's codec (its transports decode with it)."""
        self.inbox = BusInbox(MavCodec(k, COMPANION_COMPONENT, dialect=m,
                                       signing=signing_config(config.signing_key, 1, unix_time_s,
                                                              signing_state)))
        self.counters = CoreCounters()
        self.link_counters = LinkCounters()
        """Messages in (counted here) and sent / unsent (counted by the link that sends)."""
        self.bus_counters = BusSendCounters()
        """Filled by the bus socket that sends."""
        scenario = config.scenario
        self.sensor = SensorFeed(source_for(config.sensor, scenario, k))
        """The particle density (companion.sensor.sources): the vehicle's, synthetic or a device's."""
        self.supervisor = Supervisor(m, flavour_for("px4", m, k), k, scenario.vehicle,
                                     scenario.run.rate_hz, config.link_timeout_s, arm=config.arm,
                                     density_stream=self.sensor.source.asks_vehicle,
                                     takeoff=config.takeoff)
        run = scenario.run
        self._time_rate = run.speedup if run.clock == "realtime" else 0.0
        """Mission seconds per wall second (0: lockstep, time stands still between ticks)."""
        self.feed = TelemetryFeed(scenario, k, self.sensor, m, config.link_timeout_s,
                                  config.mission_epoch_unix_s)
        """The tick, the mission time, the frame, the launch and the density from the
        vehicle's telemetry (companion.telemetry_feed)."""
        self._tick_wall: tuple[float, int] | None = None
        """The newest tick's (wall time, mission ms): a device reading's stamp is taken from it."""
        self._measured_gradient = scenario.guidance.gradient == "measured"
        self._refusal_logged = False
        self.commands = CommandHandler(m)
        self.node: UavNode | None = None
        self.timing = Timing.of(scenario.run)
        self.closed = False
        self._targets = config.bus.targets
        self._fallback_speed_loop = SpeedLoopParams.from_config(scenario.vehicle)
        self._wind_ned_mps = np.asarray(scenario.wind.velocity_ned_mps, dtype=float)
        """The wind the vehicle flies in (the scenario's): airspeed is |v - w|."""
        self._own = (k, COMPANION_COMPONENT)
        self._epoch = 0
        self._flying = False
        self._stopping = False
        self.last_t_s = 0.0
        self._finite = FiniteSetpoints(1000.0 * scenario.vehicle.setpoint_timeout_s)
        self._last_setpoint = None
        """The last SET_ATTITUDE_TARGET sent: the answer to its tick if that tick comes again."""
        self._unfinished: float | None = None
        """Wall time the tick whose second half is still due arrived."""
        self._out: list[Transmit] = []
        inf = math.inf
        self._finish_at = self._hear_at = self._heartbeat_at = self._poll_at = inf
        self._status_at = self._vehicle_deadline = self._hold_deadline = inf
        self._keeps_signing = config.signing_state_path is not None
        self._keep_signing_at = 0.0 if self._keeps_signing else inf

    def signing_state(self) -> SigningState | None:
        """Both links' signing state in one (None without a key)."""
        if self.config.signing_key is None:
            return None
        return SigningState.of(self.codec).merged(SigningState.of(self.inbox.codec))

    def _keep_signing(self, now_s: float) -> None:
        if self._keeps_signing:
            self._keep_signing_at = now_s + SIGNING_KEEP_PERIOD_S
            self._out.append(KeepSigningState(self.signing_state()))

    # ------------------------------------------------------------------ events

    def start(self, now_s: float) -> list[Transmit]:
        """The daemon's sockets are open: the first HEARTBEAT, the timers."""
        self._vehicle_deadline = now_s + self.config.vehicle_wait_s
        self._status_at = now_s + STATUS_PERIOD_S
        self._heartbeat_at = self._poll_at = now_s
        return self.timer(now_s)

    @property
    def next_timer_s(self) -> float | None:
        """When `timer` is next due; None once closed."""
        if self.closed:
            return None
        return min(self._finish_at, self._hear_at, self._heartbeat_at, self._poll_at,
                   self._status_at, self._vehicle_deadline, self._hold_deadline,
                   self._keep_signing_at)

    def bus_datagram(self, data: bytes, now_s: float) -> None:
        """A datagram read from the swarm bus (it is heard at the next tick; nothing to send)."""
        if not self.closed:
            self.inbox.add(data, now_s)

    def vehicle_datagram(self, data: bytes, now_s: float) -> list[Transmit]:
        """A datagram (or a frame of a stream) of the vehicle link."""
        return self.vehicle_messages(self.codec.decode(data), now_s)

    def vehicle_messages(self, msgs: list, now_s: float) -> list[Transmit]:
        """Messages of the vehicle link decoded by `self.codec`. Those addressed to someone else
        (a target system other than 0 or this UAV, a component other than 0 or 191) are
        counted `mis_targeted` and dropped."""
        if self.closed:
            return []
        own_system, own_component = self._own
        for msg in msgs:
            target = target_of(msg)
            if target is not None and target[0] != 0 and (
                    target[0] != own_system or target[1] not in (0, own_component)):
                self.codec.counters.add(DropReason.MIS_TARGETED)
                continue
            self.link_counters.received += 1
            self._on_message(msg, now_s)
        if self._stopping and self.supervisor.hold_acknowledged:
            self._close(now_s)
        return self._flush()

    def timer(self, now_s: float) -> list[Transmit]:
        """Everything due by now_s; raises VehicleUnreachable when the vehicle was never heard
        within the configured wait (the core is closed then)."""
        if self.closed:
            return []
        if now_s >= self._finish_at:
            self._finish_tick(now_s)
        if now_s >= self._hear_at:
            self._hear_at = math.inf
            self._hear_between_ticks()
        if now_s >= self._vehicle_deadline:
            self.closed = True
            c = self.config
            raise VehicleUnreachable(f"no heartbeat from vehicle {c.uav} on {c.vehicle} within "
                                     f"{c.vehicle_wait_s:g} s")
        if now_s >= self._heartbeat_at:
            self._heartbeat_at = now_s + HEARTBEAT_PERIOD_S
            self._send_heartbeat()
        if now_s >= self._poll_at:
            self._poll_at = now_s + POLL_PERIOD_S
            if self._time_rate == 0.0:  # lockstep: the stages advance on the ticks (_tick)
                msgs = self.supervisor.watch(now_s)
            else:
                msgs = self.supervisor.poll(now_s, self._ready)
            if msgs:  # in one datagram: the tick telemetry's rate requests take effect together
                self._to_vehicle(*msgs)
        if now_s >= self._status_at:
            self._status_at = now_s + STATUS_PERIOD_S
            check_rates(self.feed.assembler.rates, self.config.scenario.run.rate_hz)
            logger.info("status: %s", status_line(self))
        if now_s >= self._keep_signing_at:
            self._keep_signing(now_s)
        if now_s >= self._hold_deadline:
            logger.warning("vehicle did not acknowledge hold within %.1f s", HOLD_WAIT_S)
            self._close(now_s)
        return self._flush()

    def stop(self, now_s: float) -> list[Transmit]:
        """Leave the vehicle to itself: the rest of the last tick, the hold command; closed once
        the vehicle acknowledges it (or at once when it was not ours)."""
        if self.closed or self._stopping:
            return []
        self._stopping = True
        self._vehicle_deadline = math.inf
        self._finish_tick(now_s)
        msgs = self.supervisor.shutdown(now_s)
        if msgs:
            self._to_vehicle(*msgs)
        if self.supervisor.hold_acknowledged:
            self._close(now_s)
        else:
            self._hold_deadline = now_s + HOLD_WAIT_S
        return self._flush()

    def _close(self, now_s: float) -> None:
        self._finish_tick(now_s)  # its bus state is not lost
        self._keep_signing(now_s)
        self.closed = True

    def _flush(self) -> list[Transmit]:
        out, self._out = self._out, []
        return out

    def _to_vehicle(self, *msgs) -> None:
        encode = self.codec.encode
        self._out.append(ToVehicle(tuple(encode(m) for m in msgs)))

    # ------------------------------------------------------------------ the tick

    def _on_message(self, msg, now_s: float) -> None:
        supervisor = self.supervisor
        supervisor.on_message(msg, now_s)
        if supervisor.link_epoch != self._epoch:  # (re)connected: telemetry starts afresh
            self._epoch = supervisor.link_epoch
            self._vehicle_deadline = math.inf
            self.feed.reset()
            self._tick_wall = None
            self._last_setpoint = None
            self._send_heartbeat()  # the vehicle learns of its companion at once
        kind = msg.get_type()
        if kind == "COMMAND_LONG" or kind == "COMMAND_INT":
            self._finish_tick(now_s)
            replies = self.commands.handle(msg, self.node, self.last_t_s)
            if replies:
                self._to_vehicle(*replies)
            self._keep_signing(now_s)  # a replay of this command is refused after a restart
            return
        if kind in TELEMETRY_KINDS and (msg.get_srcSystem(), msg.get_srcComponent()) != \
                (self.config.uav, VEHICLE_COMPONENT):
            self.counters.foreign_telemetry += 1
            return
        if kind == REPEAT_KIND and self._last_setpoint is not None and \
                msg.time_boot_ms == self._last_setpoint.time_boot_ms:
            # the tick came again: its answer was lost on the way (a lockstep SITL resends)
            self.counters.answered_again += 1
            self._to_vehicle(self._last_setpoint)
            return
        if kind not in TELEMETRY_KINDS:
            return
        sample = self.feed.add(kind, msg, now_s)
        if sample is not None and supervisor.link_up:
            self._tick(sample, now_s)

    def sensor_reading(self, value: float, now_s: float) -> None:
        """A reading of the particle sensor on this computer (companion.sensor.devices), made
        at wall time now_s; stamped on the mission clock from the newest tick."""
        if not self.closed:
            self.sensor.add(self.sensor.source.on_device(value, now_s, self._tick_wall,
                                                         self._time_rate))

    @property
    def _ready(self) -> bool:
        """The laws have what they need to fly (the supervisor may hand them the vehicle)."""
        return self.node is not None and self._flying

    def _tick(self, sample: VehicleSample, now_s: float) -> None:
        self._finish_tick(now_s)
        self.supervisor.note_telemetry(now_s)
        if self._time_rate == 0.0:
            # lockstep: the supervisor's requests on the vehicle's clock, before this tick's
            # setpoint, so the vehicle takes them at the same tick in every run
            msgs = self.supervisor.advance(now_s, self._ready)
            if msgs:
                self._to_vehicle(*msgs)
        self._hear_at = math.inf  # the tick hears the bus itself
        feed = self.feed
        if not feed.frame.known:  # no shared frame yet: level, the speed held
            self.supervisor.airborne = False
            self.supervisor.airborne_why = "the vehicle's position in the scenario's frame unknown"
            self._setpoint(sample, (0.0, 0.0, 0.0),
                           neutral_throttle(sample, self._fallback_speed_loop, self._wind_ned_mps))
            return
        sample = replace(sample, pos_ned_m=feed.frame.to_scenario(sample.pos_ned_m))
        feed.check_airborne(sample, self.supervisor,
                            (self.supervisor.params or self.config.scenario.vehicle).v_min_mps)
        if not feed.mission_clock.known:  # no mission time yet: level, the speed held
            self._setpoint(sample, (0.0, 0.0, 0.0),
                           neutral_throttle(sample, self._fallback_speed_loop, self._wind_ned_mps))
            return
        self._tick_wall = (now_s, sample.t_ms)
        sensor = self.sensor
        sensor.add(sensor.source.on_tick(sample))
        sample = replace(sample, density=sensor.for_tick(sample.t_ms))
        self.supervisor.sensor_stale = sensor.stale and self._measured_gradient and self._alone()
        if self.node is not None and sample.t_s < self.last_t_s:
            logger.warning("vehicle time went back from %.2f s to %.2f s: it restarted; "
                           "starting afresh", self.last_t_s, sample.t_s)
            self.node = None
        self.last_t_s = sample.t_s
        params = self.supervisor.params
        if self.node is None and params is not None and self.supervisor.airborne \
                and not self._encoder_refused():
            # built once airborne (companion.vehicle.launch): the mission, its leader and
            # formation start from the vehicle in the air, never from its runway
            c = self.config
            control = ControlParams.from_scenario(c.scenario, params)
            self.node = UavNode(c.uav, control, c.scenario.n_uav, c.neighbour_timeout_s,
                                c.leader_timeout_s, encoder=encoder_for(c.encoder, control.limits),
                                loiter=self.supervisor.loiter,
                                record=c.record_path is not None)
        members, groups = self.inbox.take()
        if self.node is None:  # no vehicle parameters yet, or not airborne: level, speed held on
            # the scenario's model
            self._setpoint(sample, (0.0, 0.0, 0.0), self._neutral_throttle(sample))
            return
        if sample.airspeed_mps(self._wind_ned_mps) < 0.5 * self.node.params.limits.v_min_mps:
            # below the stall floor (on the ground, or a forged tick): Eq. (33)'s B is singular
            # at V = 0, the laws cannot fly it; level, the speed held, and the node skips it
            self.counters.below_stall += 1
            self._setpoint(sample, (0.0, 0.0, 0.0), self._neutral_throttle(sample))
            return
        rates, throttle = self.node.fly(sample, members, groups)
        self._unfinished = now_s
        if self.timing.defer_s == 0.0:
            # lockstep: the rest of the tick first, so that this UAV's state is in every
            # neighbour's socket before its vehicle can advance (the SITL steps once every
            # daemon has answered): each daemon's next tick hears it, whatever the scheduling
            self._finish_tick(now_s)
            self._setpoint(sample, rates, throttle)
            return
        self._setpoint(sample, rates, throttle)
        self._finish_at = now_s + self.timing.defer_s

    def _setpoint(self, sample: VehicleSample, rates, throttle: float) -> None:
        """The setpoint for this tick; one with a non-finite value never goes out
        (companion.finite_setpoint), counted and logged."""
        rates, throttle, instead = self._finite.choose(sample.stamp_ms, rates, throttle,
                                                       lambda: self._neutral_throttle(sample))
        if instead is not None:
            c = self.counters
            c.nonfinite_setpoints += 1
            if c.nonfinite_setpoints & (c.nonfinite_setpoints - 1) == 0:  # 1, 2, 4, ...: logged
                logger.warning("non-finite setpoint at t = %.2f s (%d so far): %s sent instead",
                               sample.t_s, c.nonfinite_setpoints, instead)
        self._last_setpoint = self.supervisor.flavour.setpoint(sample.stamp_ms, rates, throttle,
                                                               sample.q_wxyz, sample.vel_ned_mps)
        self._to_vehicle(self._last_setpoint)
        self.supervisor.note_setpoint()

    def _neutral_throttle(self, sample: VehicleSample) -> float:
        """Level, the speed held: on the vehicle's speed loop once the node knows it, else on
        the scenario's model."""
        speed_loop = self.node.params.speed_loop if self.node is not None else self._fallback_speed_loop
        return neutral_throttle(sample, speed_loop, self._wind_ned_mps)

    def _finish_tick(self, now_s: float) -> None:
        """The second half of the last tick, if it has not run yet."""
        if self._unfinished is None:
            return
        started, self._unfinished = self._unfinished, None
        self._finish_at = math.inf
        out = self.node.finish()
        m = self.mavlink
        bus_msgs = encode_tick(m, out.member, out.broadcasts)
        if bus_msgs is not None:
            data = self.inbox.codec.encode_all(bus_msgs)
            self._out += [ToBus(data, peer) for peer in self._targets]
        else:
            self.counters.nonfinite_bus_states += 1
        self._flying = out.flying
        if out.record is not None:
            self._out.append(ToRecord(out.record.json_line()))
        for line in out.log:
            logger.info("%s", line)
        replies = self.commands.settle(out.handoff)
        for text in out.statustext:
            logger.info("status: %s", text)
            severity = m.MAV_SEVERITY_WARNING if text.startswith(UNSAFE_TAG) else m.MAV_SEVERITY_NOTICE
            replies.append(m.MAVLink_statustext_message(severity, text.encode()))
        for reply in replies:
            self._to_vehicle(reply)
        self.counters.ticks += 1
        if now_s - started > self.timing.wall_period_s:
            self.counters.overruns += 1
        if self.timing.defer_s > 0.0 and not self._stopping:  # the neighbours' states of this
            self._hear_at = now_s + self.timing.defer_s       # tick, heard while idle

    def _hear_between_ticks(self) -> None:
        """The bus, heard by the node for the coming tick (its time: one period on)."""
        members, groups = self.inbox.take()
        if self.node is not None:
            t_next_ms = int(round(self.last_t_s * 1000.0)) + self.timing.period_ms
            self.node.hear(members, groups, t_next_ms / 1000.0)

    # ------------------------------------------------------------------ the slow path

    def _send_heartbeat(self) -> None:
        m = self.mavlink
        state = m.MAV_STATE_ACTIVE if self.supervisor.stage is Stage.OFFBOARD else m.MAV_STATE_STANDBY
        self._to_vehicle(m.MAVLink_heartbeat_message(m.MAV_TYPE_ONBOARD_CONTROLLER,
                                                     m.MAV_AUTOPILOT_INVALID, 0, 0, state, 3))

    def _encoder_refused(self) -> bool:
        """The paper encoder on a real fixed-wing (a MAV_TYPE_FIXED_WING that is not the
        built-in SITL): its body rates without roll skid a plane that banks to turn (README);
        refused, logged once, unless --force-encoder. The vehicle is then streamed the neutral
        setpoint and never taken into offboard."""
        c, s = self.config, self.supervisor
        refused = (c.encoder == "paper" and not c.force_encoder and not s.cloudtrack_vehicle
                   and s.vehicle_type == self.mavlink.MAV_TYPE_FIXED_WING)
        if refused and not self._refusal_logged:
            self._refusal_logged = True
            logger.error("refusing --encoder paper on a real fixed-wing (it has no %s: not the "
                         "built-in SITL): it would skid; use --encoder coordinated, or "
                         "--force-encoder", CLOUDTRACK_PARAM)
        return refused

    def _alone(self) -> bool:
        """No other UAV's samples reach this one's estimator: its group is itself alone (or
        it has none yet, in a swarm of one)."""
        n = self.node
        if n is None or n.group is None:
            return self.config.scenario.n_uav == 1
        return len(n.group.members) == 1

    def status_line(self) -> str:
        return status_line(self)


REPEAT_KIND = "LOCAL_POSITION_NED"
"""The message of a tick that, arriving again with an answered tick's stamp, is answered again
(the one that closes a tick; one answer per resent tick)."""

