"""The companion daemon of one UAV: the asyncio shell around `CompanionCore` (companion.core).

It only moves bytes and keeps one timer: the vehicle link's transport hands each decoded
datagram to the core at once (the setpoint goes out in the same callback), the swarm bus socket
is read right before each of the core's events (companion.swarm.bus: the loop never watches
it), and one `loop.call_at` timer runs the core's `timer` at `core.next_timer_s`; a timer due
already when an event's output has been sent runs in the same
callback. SIGINT or SIGTERM stop the core (the vehicle is put in hold) and end the daemon once
the core has closed; the timer is cancelled then and the sockets closed, so nothing of the
core runs after them. With `--signing-state FILE` the signing state is read from FILE at
start and written to it whenever the core hands one out (KeepSigningState), atomically.
"""

from __future__ import annotations

import asyncio
import logging
import signal
import time

from cloudtrack.mavio.signing_store import load_signing_state, save_signing_state
from cloudtrack.mavio.tlog import TlogWriter
from companion.config import DaemonConfig
from companion.core import CompanionCore
from companion.link.vehicle_link import VehicleLink
from companion.sensor.devices import DEVICES, DeviceReader
from companion.swarm.bus import BusSocket
from companion.transmit import KeepSigningState, ToRecord, ToVehicle, Transmit

logger = logging.getLogger(__name__)


class Daemon:
    def __init__(self, config: DaemonConfig):
        """Raises SigningStateError when the signing-state file cannot be read back."""
        self.config = config
        path = config.signing_state_path
        kept = load_signing_state(path) if path is not None else None
        self.core = CompanionCore(config, unix_time_s=time.time(), signing_state=kept)
        tlog = TlogWriter(config.tlog_path) if config.tlog_path else None
        self.link = VehicleLink(config.vehicle, self.core.codec, self._on_vehicle,
                                vehicle_sysid=config.uav, tlog=tlog, counters=self.core.link_counters)
        self.bus = BusSocket(config.bus, self.core.bus_counters)
        self.record = config.record_path.open("w") if config.record_path else None
        """The command record's file (--record)."""
        name, _, port = config.sensor.partition(":")
        self.device = DeviceReader(DEVICES[name](port), self._on_device_thread) if port else None
        """The particle sensor on this computer, read in a thread (None: the vehicle's or synthetic)."""
        self._loop: asyncio.AbstractEventLoop | None = None
        self._timer: asyncio.TimerHandle | None = None
        self._timer_at: float | None = None
        self._done: asyncio.Future | None = None

    # ------------------------------------------------------------------ events into the core

    def _on_vehicle(self, msgs: list) -> None:
        now = self._loop.time()
        self._read_bus(now)
        self._send(self.core.vehicle_messages(msgs, now), now)

    def _on_device_thread(self, value: float) -> None:
        """A reading, in the device's thread: handed to the loop."""
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self._on_device, value)

    def _on_device(self, value: float) -> None:
        if self._done is not None and not self._done.done():
            self.core.sensor_reading(value, self._loop.time())

    def _on_timer(self) -> None:
        self._timer = self._timer_at = None
        now = self._loop.time()
        self._read_bus(now)
        self._run_timer(now)

    def _read_bus(self, now: float) -> None:
        heard = self.core.bus_datagram
        for data in self.bus.receive_all():
            heard(data, now)

    def _run_timer(self, now: float) -> None:
        try:
            out = self.core.timer(now)
        except Exception as exc:  # VehicleUnreachable, or a bug: either ends the daemon
            self._end(exc)
            return
        self._send(out, now)

    def _send(self, out: list[Transmit], now: float) -> None:
        """Send what an event returned; then run the core's timer if it is due already, else
        set the one timer to when it is."""
        link, bus = self.link, self.bus
        for d in out:
            kind = type(d)
            if kind is ToVehicle:
                link.send_frames(d.frames)
            elif kind is KeepSigningState:
                save_signing_state(self.config.signing_state_path, d.state)
            elif kind is ToRecord:
                self.record.write(d.line + "\n")
            else:
                bus.send(d.data, d.peer)
        core = self.core
        if core.closed:
            self._end(None)
            return
        at = core.next_timer_s
        if at <= now:
            self._run_timer(now)
        elif at != self._timer_at:
            if self._timer is not None:
                self._timer.cancel()
            self._timer, self._timer_at = self._loop.call_at(at, self._on_timer), at

    def _end(self, error: BaseException | None) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = self._timer_at = None
        if self._done is not None and not self._done.done():
            if error is None:
                self._done.set_result(None)
            else:
                self._done.set_exception(error)

    # ------------------------------------------------------------------ lifetime

    async def run(self, stop: asyncio.Event | None = None) -> None:
        """Fly until `stop` is set (SIGINT/SIGTERM set it when not given); raises
        LinkOpenError, BusOpenError or VehicleUnreachable before anything flies."""
        self._loop = loop = asyncio.get_running_loop()
        stop = stop or self._stop_on_signals()
        await self.link.open()
        stopping = None
        try:
            self.bus.open()
            c = self.config
            logger.info("companion of UAV %d: vehicle link %s, swarm bus %s -> %s", c.uav,
                        c.vehicle, c.bus.bind,
                        ", ".join(map(str, c.bus.peers + ((c.bus.group,) if c.bus.group else ()))))
            self._done = loop.create_future()
            if self.device is not None:
                self.device.start()
            now = loop.time()
            self._send(self.core.start(now), now)
            stopping = asyncio.ensure_future(stop.wait())
            await asyncio.wait([self._done, stopping], return_when=asyncio.FIRST_COMPLETED)
            if not self._done.done():
                now = loop.time()
                self._send(self.core.stop(now), now)
            await self._done
        finally:
            self._end(None)
            if self.device is not None:
                self.device.stop()
            if stopping is not None:
                stopping.cancel()
            logger.info("status: %s", self.core.status_line())
            self.bus.close()
            self.link.close()
            if self.record is not None:
                self.record.close()

    @staticmethod
    def _stop_on_signals() -> asyncio.Event:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        return stop
