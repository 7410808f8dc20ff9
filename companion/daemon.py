"""The companion daemon of one UAV: the asyncio shell around `UavNode` and `Supervisor`.

Telemetry drives the loop: each complete tick of vehicle telemetry (companion.vehicle.telemetry)
is answered in the same callback, with no queue in between: drain the swarm bus, run the node,
send SET_ATTITUDE_TARGET stamped with the telemetry's time_boot_ms (the lockstep answer). The
rest of the tick (the leader node's mission and guidance step, this UAV's state onto the bus)
follows at once in lockstep, and a quarter period later in real time, when every daemon on the
machine has sent its setpoint (`Daemon._finish_tick`). Beside it run the 1 Hz HEARTBEAT
(MAV_TYPE_ONBOARD_CONTROLLER from component 191), the supervisor's poll (parameters, telemetry rates, arming, OFFBOARD, link
loss), a status line with the drop and overrun counters, and the stop signal: SIGINT or SIGTERM
puts the vehicle in hold and ends the daemon.
"""

from __future__ import annotations

import asyncio
import logging
import signal
import time
from dataclasses import dataclass

from cloudtrack.mavio.codec import MavCodec, SigningConfig, signing_timestamp
from cloudtrack.mavio.dialects import load as load_dialect
from cloudtrack.mavio.tlog import TlogWriter
from cloudtrack.wire import COMPANION_COMPONENT, UNSAFE_TAG
from companion.commands import CommandHandler
from companion.config import DaemonConfig
from companion.control.tick import ControlParams
from companion.link.vehicle_link import VehicleLink
from companion.control.speed_loop import SpeedLoopParams
from companion.node import UavNode, neutral_throttle
from companion.swarm.bus import SwarmBus
from companion.swarm.wire import encode_group, encode_member
from companion.vehicle.flavour import encoder_for, flavour_for
from companion.vehicle.supervisor import Stage, Supervisor
from companion.vehicle.telemetry import TickAssembler, VehicleSample

logger = logging.getLogger(__name__)

HEARTBEAT_PERIOD_S = 1.0
POLL_PERIOD_S = 0.05
STATUS_PERIOD_S = 10.0
DEFER_FRACTION = 0.25
"""In real time, the second half of a tick runs this fraction of a period after the setpoint."""
HOLD_WAIT_S = 1.0
"""Wall time to wait for the vehicle to acknowledge hold on the way out."""


class VehicleUnreachable(ConnectionError):
    """No heartbeat from the vehicle within the configured wait."""


@dataclass
class DaemonCounters:
    ticks: int = 0
    overruns: int = 0
    """Ticks whose processing took longer than the control period."""
    handoff_commands: int = 0


class Daemon:
    def __init__(self, config: DaemonConfig):
        self.config = config
        self.mavlink = load_dialect()
        self.counters = DaemonCounters()
        k = config.uav
        self.codec = MavCodec(k, COMPANION_COMPONENT, dialect=self.mavlink,
                              signing=self._signing(vehicle_link=True))
        tlog = TlogWriter(config.tlog_path) if config.tlog_path else None
        self.link = VehicleLink(config.vehicle, self.codec, self._on_message, vehicle_sysid=k, tlog=tlog)
        self.bus = SwarmBus(config.bus, MavCodec(k, COMPANION_COMPONENT, dialect=self.mavlink,
                                                 signing=self._signing(vehicle_link=False)))
        self.flavour = flavour_for("px4", self.mavlink, k)
        scenario = config.scenario
        self.supervisor = Supervisor(self.mavlink, self.flavour, k, scenario.vehicle,
                                     scenario.run.rate_hz, config.link_timeout_s, arm=config.arm)
        self.assembler = TickAssembler()
        self.commands = CommandHandler(self.mavlink)
        self.node: UavNode | None = None
        self._epoch = 0
        self._flying = False
        self._last_t_s = 0.0
        run = scenario.run
        self._wall_period_s = 1.0 / (run.rate_hz * (run.speedup if run.clock == "realtime" else 1.0))
        self._defer_s = DEFER_FRACTION * self._wall_period_s if run.clock == "realtime" else None
        """Wall time from a setpoint to the rest of its tick (None: at once, in lockstep)."""
        self._period_ms = int(round(1000.0 / run.rate_hz))
        self._unfinished: float | None = None
        """Wall time the tick whose second half is still due started."""
        self._finish_handle: asyncio.TimerHandle | None = None
        self._fallback_speed_loop = SpeedLoopParams.from_config(scenario.vehicle)

    def _signing(self, vehicle_link: bool) -> SigningConfig | None:
        key = self.config.signing_key
        if key is None:
            return None
        # On the vehicle link only commands must be signed (telemetry from an autopilot that
        # does not sign stays usable); on the bus everything must be.
        allow = frozenset(self.mavlink.mavlink_map) - {self.mavlink.MAVLINK_MSG_ID_COMMAND_LONG,
                                                        self.mavlink.MAVLINK_MSG_ID_COMMAND_INT}
        return SigningConfig(key, link_id=0 if vehicle_link else 1,
                             initial_timestamp=signing_timestamp(time.time()),
                             allow_unsigned=allow if vehicle_link else frozenset())

    # ------------------------------------------------------------------ the fast path

    def _on_message(self, msg) -> None:
        now = time.monotonic()
        self.supervisor.on_message(msg, now)
        if self.supervisor.link_epoch != self._epoch:  # (re)connected: telemetry starts afresh
            self._epoch = self.supervisor.link_epoch
            self.assembler.reset()
            self._send_heartbeat()  # the vehicle learns of its companion at once
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._finish_tick()
            for reply in self.commands.handle(msg, self.node, self._last_t_s):
                self.link.send(reply)
            return
        sample = self.assembler.add(msg)
        if sample is not None and self.supervisor.link_up:
            self._tick(sample, now)

    def _tick(self, sample: VehicleSample, started: float) -> None:
        self._finish_tick()
        if self.node is not None and sample.t_s < self._last_t_s:
            logger.warning("vehicle time went back from %.2f s to %.2f s: it restarted; "
                           "starting afresh", self._last_t_s, sample.t_s)
            self.node = None
        self._last_t_s = sample.t_s
        params = self.supervisor.params
        if self.node is None and params is not None:
            s = self.config.scenario
            control = ControlParams.from_scenario(s, params)
            self.node = UavNode(self.config.uav, control, s.n_uav,
                                self.config.neighbour_timeout_s, self.config.leader_timeout_s,
                                encoder=encoder_for(self.config.encoder, control.limits))
        members, groups = self.bus.take()
        if self.node is None:  # no vehicle parameters yet: level, speed held on the scenario's model
            throttle = neutral_throttle(sample, self._fallback_speed_loop)
            self.link.send(self.flavour.setpoint(sample.time_boot_ms, (0.0, 0.0, 0.0), throttle))
            self.supervisor.note_setpoint()
            return
        rates, throttle = self.node.fly(sample, members, groups)
        self.link.send(self.flavour.setpoint(sample.time_boot_ms, rates, throttle))
        self.supervisor.note_setpoint()
        self._unfinished = started
        if self._defer_s is None:
            self._finish_tick()
        else:
            self._finish_handle = asyncio.get_running_loop().call_later(self._defer_s,
                                                                        self._finish_tick)

    def _finish_tick(self) -> None:
        """The second half of the last tick, if it has not run yet: the node's `finish` (the
        leader node's mission and guidance step), this UAV's state onto the bus, logs, command
        answers and status texts. In lockstep it follows the setpoint at once. In real time it
        runs DEFER_FRACTION of a period later, when the setpoints of every daemon on the machine
        are out (ten of them wake together on two cores), and anything that needs the node
        (the next tick, a command, the shutdown) runs it first if it is still due."""
        if self._unfinished is None:
            return
        started, self._unfinished = self._unfinished, None
        if self._finish_handle is not None:
            self._finish_handle.cancel()
            self._finish_handle = None
        out = self.node.finish()
        m = self.mavlink
        bus_msgs = [encode_member(m, out.member)]
        for b in out.broadcasts:
            bus_msgs += encode_group(m, b)
        self.bus.send(bus_msgs)
        self._flying = out.flying
        for line in out.log:
            logger.info("%s", line)
        for reply in self.commands.settle(out.handoff):
            self.link.send(reply)
        for text in out.statustext:
            logger.info("status: %s", text)
            severity = m.MAV_SEVERITY_WARNING if text.startswith(UNSAFE_TAG) else m.MAV_SEVERITY_NOTICE
            self.link.send(m.MAVLink_statustext_message(severity, text.encode()))
        self.counters.ticks += 1
        if time.monotonic() - started > self._wall_period_s:
            self.counters.overruns += 1
        if self._defer_s is not None:  # the neighbours' states of this tick, heard while idle
            asyncio.get_running_loop().call_later(self._defer_s, self._hear_between_ticks)

    def _hear_between_ticks(self) -> None:
        """The bus, read and heard by the node for the coming tick (its time: one period on)."""
        members, groups = self.bus.take()
        if self.node is not None:
            t_next_ms = int(round(self._last_t_s * 1000.0)) + self._period_ms
            self.node.hear(members, groups, t_next_ms / 1000.0)

    # ------------------------------------------------------------------ the slow path

    def _send_heartbeat(self) -> None:
        m = self.mavlink
        state = m.MAV_STATE_ACTIVE if self.supervisor.stage is Stage.OFFBOARD else m.MAV_STATE_STANDBY
        self.link.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_ONBOARD_CONTROLLER,
                                                   m.MAV_AUTOPILOT_INVALID, 0, 0, state, 3))

    async def _heartbeat(self) -> None:
        while True:
            self._send_heartbeat()
            await asyncio.sleep(HEARTBEAT_PERIOD_S)

    async def _poll(self) -> None:
        while True:
            self.bus.drain()  # the socket is read here and at each tick only (companion.swarm.bus)
            ready = self.node is not None and self._flying
            msgs = self.supervisor.poll(time.monotonic(), ready)
            if msgs:  # in one datagram: the tick telemetry's rate requests take effect together
                self.link.send(*msgs)
            await asyncio.sleep(POLL_PERIOD_S)

    async def _status(self) -> None:
        while True:
            await asyncio.sleep(STATUS_PERIOD_S)
            logger.info("status: %s", self.status_line())

    def status_line(self) -> str:
        a, b, c, n = self.assembler.counters, self.bus.counters, self.counters, self.node
        return (f"stage {self.supervisor.stage.name}, t {self._last_t_s:.1f} s, ticks {c.ticks}, "
                f"overruns {c.overruns}; vehicle link in {self.link.counters.received} out "
                f"{self.link.counters.sent} unsent {self.link.counters.unsent} drops "
                f"[{self.codec.counters}] stale telemetry {a.stale} lost ticks {a.superseded}; "
                f"bus in {b.datagrams_in} (own echoes {b.own_echoes}) out {b.datagrams_out} send errors "
                f"{b.send_errors} drops "
                f"[{self.bus.codec.counters}] incomplete {self.bus.decoder.incomplete}"
                + (f" late {n.neighbours.late}" if n is not None else ""))

    async def _wait_for_vehicle(self) -> None:
        try:
            async with asyncio.timeout(self.config.vehicle_wait_s):
                while not self.supervisor.link_up:
                    await asyncio.sleep(POLL_PERIOD_S)
        except TimeoutError:
            raise VehicleUnreachable(
                f"no heartbeat from vehicle {self.config.uav} on {self.config.vehicle} within "
                f"{self.config.vehicle_wait_s:g} s") from None

    async def run(self, stop: asyncio.Event | None = None) -> None:
        """Fly until `stop` is set (SIGINT/SIGTERM set it when not given); raises
        LinkOpenError, BusOpenError or VehicleUnreachable before anything flies."""
        stop = stop or self._stop_on_signals()
        await self.link.open()
        try:
            self.bus.open()
            logger.info("companion of UAV %d: vehicle link %s, swarm bus %s -> %s", self.config.uav,
                        self.config.vehicle, self.config.bus.bind,
                        ", ".join(map(str, self.config.bus.peers + ((self.config.bus.group,)
                                                                  if self.config.bus.group else ()))))
            async with asyncio.TaskGroup() as tasks:
                for job in (self._heartbeat(), self._poll(), self._status()):
                    tasks.create_task(job)
                waiting = tasks.create_task(self._wait_for_vehicle())
                stopping = tasks.create_task(stop.wait())
                await asyncio.wait([waiting, stopping], return_when=asyncio.FIRST_COMPLETED)
                await stopping
                await self._shutdown()
                raise _Done
        except* _Done:
            pass
        finally:
            logger.info("status: %s", self.status_line())
            self.bus.close()
            self.link.close()

    async def _shutdown(self) -> None:
        self._finish_tick()
        for msg in self.supervisor.shutdown(time.monotonic()):
            self.link.send(msg)
        try:
            async with asyncio.timeout(HOLD_WAIT_S):
                while not self.supervisor.hold_acknowledged:
                    await asyncio.sleep(0.01)
        except TimeoutError:
            logger.warning("vehicle did not acknowledge hold within %.1f s", HOLD_WAIT_S)

    @staticmethod
    def _stop_on_signals() -> asyncio.Event:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        return stop


class _Done(Exception):
    """Ends the task group once the daemon has shut down."""
