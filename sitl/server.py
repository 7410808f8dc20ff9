"""The asyncio shell of the SITL: two UDP sockets per vehicle around a `Fleet`, and a clock.

    async with SitlServer(options) as server:   # binds every socket
        await server.run()                      # until options.duration_s of sim time

Vehicle k's companion link is a socket on `ports.listen` that sends to `ports.companion`; its
ground-station link is a socket on `ports.gcs_local` that sends to `ports.gcs` and to anyone
else who has written to it (up to MAX_GCS_PEERS). All protocol behaviour lives in the pure
`Fleet` / `VehicleEndpoint`; this module only moves datagrams and waits.
"""

from __future__ import annotations

import asyncio
import logging

from cloudtrack.mavio.signing_store import SigningState, save_signing_state
from cloudtrack.mavio.udp import Address, MavUdpEndpoint
from sitl.clock import LockstepGate, Presence, RealtimeClock
from sitl.config import SitlOptions
from sitl.fleet import Fleet, Output
from sitl.routing import Link

logger = logging.getLogger(__name__)

MAX_GCS_PEERS = 8
BEACON_PERIOD_S = 0.2
"""Wall seconds between the HEARTBEATs a lockstep start sends while it waits for companions."""
PROGRESS_PERIOD_S = 10.0
"""Wall seconds between two progress log lines."""
SIGNING_SAVE_PERIOD_S = 1.0
"""Wall seconds between two saves of the signing state (the spec asks for at least one a
minute; a capture younger than the last save can be replayed to a SITL killed before the next)."""
BEHIND_WARNING_S = 1.0
"""Real-time clock: sim seconds behind the wall clock that are worth a warning."""


class SitlServer:
    def __init__(self, options: SitlOptions, fleet: Fleet | None = None):
        self.options = options
        self.fleet = fleet if fleet is not None else Fleet.from_options(options)
        self.links: dict[tuple[int, Link], MavUdpEndpoint] = {}
        self.gcs_peers: dict[int, list[Address]] = {}
        self.gate = LockstepGate(options.system_ids, options.answer_timeout_s,
                                 options.startup_timeout_s, options.resend_after_s)
        self.resent_ticks = 0
        """Lockstep: how often a tick's telemetry went out again to a companion that had not
        answered it within `options.resend_after_s`."""
        self._answer = asyncio.Event()
        self._wall0_s = 0.0
        self._next_progress_s = 0.0

    # ------------------------------------------------------------------ sockets

    async def open(self) -> None:
        for k in self.options.system_ids:
            ports = self.options.ports[k]
            ep = self.fleet.by_system_id[k]
            flood = dict(max_datagrams_per_s=self.options.max_datagrams_per_s,
                         burst=self.options.flood_burst)
            self.links[k, Link.COMPANION] = await MavUdpEndpoint.open(
                ep.codecs[Link.COMPANION], self._receiver(k, Link.COMPANION),
                local=(self.options.bind_host, ports.listen), remote=ports.companion, **flood)
            self.links[k, Link.GCS] = await MavUdpEndpoint.open(
                ep.codecs[Link.GCS], self._receiver(k, Link.GCS),
                local=(self.options.bind_host, ports.gcs_local), **flood)
            self.gcs_peers[k] = [ports.gcs] if ports.gcs is not None else []
            ep.active[Link.GCS] = bool(self.gcs_peers[k])
            logger.info("[sys %d] companion link %s -> %s:%d, ground-station link %s -> %s", k,
                        self.local_port(k, Link.COMPANION), *ports.companion,
                        self.local_port(k, Link.GCS), self.gcs_peers[k] or "nobody yet")

    def local_port(self, system_id: int, link: Link) -> int:
        """The port a link of vehicle `system_id` is bound to (useful with port 0)."""
        return self.links[system_id, link].local_address[1]

    def close(self) -> None:
        self.save_signing_state()
        for ep in self.links.values():
            ep.close()
        self.links.clear()

    def save_signing_state(self) -> None:
        """Every link's signing timestamps into `options.signing_state_path`, if there is one."""
        path = self.options.signing_state_path
        if path is None or self.options.signing is None:
            return
        state = SigningState(self.options.signing.initial_timestamp)
        for ep in self.fleet.endpoints:
            for codec in ep.codecs.values():
                state = state.merged(SigningState.of(codec))
        save_signing_state(path, state)

    async def __aenter__(self) -> "SitlServer":
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    def _receiver(self, system_id: int, link: Link):
        def on_messages(msgs: list, addr: Address) -> None:
            if link is Link.GCS:
                peers = self.gcs_peers[system_id]
                if addr not in peers and len(peers) < MAX_GCS_PEERS:
                    peers.append(addr)
                    self.fleet.by_system_id[system_id].active[Link.GCS] = True
                self._send(self.fleet.receive_messages(system_id, link, msgs, addr))
                return
            ep = self.fleet.by_system_id[system_id]
            heard, answered = ep.companion_heard, ep.answered_tick_ms
            self._send(self.fleet.receive_messages(system_id, link, msgs, addr))
            if ep.companion_heard != heard:  # only the bound companion is waited for
                self.gate.heard(system_id, ep.answered_tick_ms != answered)
                self._answer.set()
        return on_messages

    def _send(self, out: Output) -> None:
        """Every companion's datagrams first, then the ground station's: in lockstep the
        companions are what the next step waits for, and each send may hand the CPU to the
        process it wakes (each link keeps its own order)."""
        links = self.links
        gcs = []
        for k, link, data in out:
            if link is Link.COMPANION:
                links[k, link].send_bytes(data)
            else:
                gcs.append((k, data))
        for k, data in gcs:
            ep = links[k, Link.GCS]
            for peer in self.gcs_peers[k]:
                ep.send_bytes(data, peer)

    # ------------------------------------------------------------------ clocks

    async def run(self) -> None:
        """Fly until options.duration_s of sim time."""
        loop = asyncio.get_running_loop()
        self._wall0_s = loop.time()
        self._next_progress_s = self._wall0_s + PROGRESS_PERIOD_S
        self._next_save_s = self._wall0_s
        clock = self.options.clock
        if clock == "lockstep":
            await self._run_lockstep(loop)
        elif clock == "realtime":
            await self._run_realtime(loop)
        else:
            await self._run_free(loop)
        wall = loop.time() - self._wall0_s
        logger.info("done: %.1f s sim in %.1f s wall (%.1fx real time), %d ticks resent",
                    self.fleet.t_s, wall, self.fleet.t_s / max(wall, 1e-9), self.resent_ticks)

    def _done(self) -> bool:
        return self.fleet.t_us >= self.options.duration_us

    def _progress(self, wall_s: float) -> None:
        if wall_s >= self._next_save_s:
            self._next_save_s = wall_s + SIGNING_SAVE_PERIOD_S
            self.save_signing_state()
        if wall_s >= self._next_progress_s:
            self._next_progress_s = wall_s + PROGRESS_PERIOD_S
            logger.info("sim time %.1f s, %.1fx real time", self.fleet.t_s,
                        self.fleet.t_s / max(wall_s - self._wall0_s, 1e-9))

    async def _run_free(self, loop: asyncio.AbstractEventLoop) -> None:
        self._send(self.fleet.start())
        while not self._done():
            for _ in range(self.options.tick_steps):
                self._send(self.fleet.step())
            await asyncio.sleep(0)  # let what arrived in
            self._progress(loop.time())

    async def _run_realtime(self, loop: asyncio.AbstractEventLoop) -> None:
        rt = RealtimeClock(self.options.speedup, self._wall0_s)
        self._send(self.fleet.start())
        warned = False
        while not self._done():
            delay = rt.wall_at(self.fleet.t_us + self.fleet.dt_us) - loop.time()
            await asyncio.sleep(max(delay, 0.0))
            self._send(self.fleet.step())
            self._progress(loop.time())
            if not warned and rt.lag_s(self.fleet.t_us, loop.time()) > BEHIND_WARNING_S:
                warned = True
                logger.warning("real time: the sim is more than %.0f s behind the wall clock "
                               "at speed-up %g; this machine cannot keep up", BEHIND_WARNING_S,
                               rt.speedup)

    async def _run_lockstep(self, loop: asyncio.AbstractEventLoop) -> None:
        gate = self.gate
        gate.start(loop.time())
        while not gate.started(loop.time()):  # a HEARTBEAT now and then: udpin companions hear us
            self._send(self.fleet.beacon())
            await self._wait_answer(min(BEACON_PERIOD_S, gate.startup_deadline_s() - loop.time()))
        unheard = [k for k, p in gate.presence.items() if p is Presence.UNHEARD]
        if unheard:
            logger.warning("lockstep: no companion heard for %s; not waiting for them", unheard)
        self._send(self.fleet.start())
        answered = {k: ep.answered_tick_ms for k, ep in self.fleet.by_system_id.items()}
        while True:
            gate.tick_sent(self.fleet.t_us // 1000, loop.time())
            waited = False
            while True:
                for k, ep in self.fleet.by_system_id.items():
                    answered[k] = ep.answered_tick_ms
                ok, absent = gate.ready(answered, loop.time())
                if absent:
                    logger.warning("lockstep: companions %s did not answer tick %d ms within "
                                   "%.2f s; not waiting for them until they answer again",
                                   absent, self.fleet.t_us // 1000, gate.answer_timeout_s)
                if ok:
                    break
                for k in gate.resend_due(answered, loop.time()):
                    self._send(self.fleet.repeat_tick(k))
                    self.resent_ticks += 1
                await self._wait_answer(gate.next_deadline_s(answered) - loop.time())
                waited = True
            if self._done():
                return
            if not waited:
                await asyncio.sleep(0)  # nobody to wait for: still let what arrived in
            for _ in range(self.options.tick_steps):
                self._send(self.fleet.step())
            self._progress(loop.time())

    async def _wait_answer(self, timeout_s: float) -> None:
        """Until a companion sends something or timeout_s passes."""
        self._answer.clear()
        try:
            async with asyncio.timeout(max(timeout_s, 0.0)):
                await self._answer.wait()
        except TimeoutError:
            pass
