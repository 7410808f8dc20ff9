"""The SITL and companion daemons as separate processes on free local ports, a raw pymavlink
ground station that watches them (what a mission script sees), and a listener on the swarm bus."""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.mavio import px4
from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.dialects import load
from companion.swarm.wire import BusDecoder
from tests.companion.peers import RawPeer

ROOT = Path(__file__).resolve().parents[2]


def _worker_port_range() -> tuple[int, int]:
    """This test process's share of 20000-40000: pytest-xdist's workers (gw0, gw1, ...) each draw
    from their own part, so two workers never pick the same block between its check and its use."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    width = 20000 // max(count, 1)
    lo = 20000 + width * int(worker.removeprefix("gw") or 0)
    return lo, lo + width


def free_port_block(n: int) -> int:
    """A base port such that base .. base + n - 1 are free UDP ports on 127.0.0.1 now."""
    lo, hi = _worker_port_range()
    for _ in range(200):
        base = random.randrange(lo, hi - n)
        socks = []
        try:
            for p in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free block of UDP ports")


class Ports:
    """Every port of one run: vehicles, companions, bus, ground station, test bus listener."""

    def __init__(self, n_uav: int):
        base = free_port_block(4 * n_uav + 2)
        self.vehicle = base
        self.companion = base + n_uav
        self.bus = base + 2 * n_uav
        self.gcs = base + 4 * n_uav
        self.bus_listener = base + 4 * n_uav + 1
        self.n_uav = n_uav


class Process:
    def __init__(self, args: list[str], log: Path):
        self.log_path = log
        self._log = log.open("w")
        self.proc = subprocess.Popen([sys.executable, *args], cwd=ROOT, stdout=self._log,
                                     stderr=subprocess.STDOUT, env={**os.environ, "PYTHONPATH": str(ROOT)})

    def signal(self, sig: int = signal.SIGINT) -> None:
        self.proc.send_signal(sig)

    def wait(self, timeout_s: float = 10.0) -> int:
        return self.proc.wait(timeout_s)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(5)
        self._log.close()

    def wait_for_log(self, text: str, timeout_s: float = 20.0) -> None:
        """Until `text` appears in the process's output (e.g. a daemon listening)."""
        t_end = time.monotonic() + timeout_s
        while text not in self.log():
            if self.proc.poll() is not None or time.monotonic() > t_end:
                raise AssertionError(f"{text!r} not in the output:\n{self.log()}")
            time.sleep(0.02)

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()


def sitl(scenario: str, ports: Ports, log: Path, duration_s: float, *extra: str) -> Process:
    return Process(["-m", "sitl.cli", "--scenario", scenario, "--duration", str(duration_s),
                    "--listen-port-base", str(ports.vehicle),
                    "--companion-port-base", str(ports.companion),
                    "--gcs-local-port-base", "0", "--gcs-host", "127.0.0.1",
                    "--gcs-port", str(ports.gcs), "--startup-timeout", "0.3",
                    "--answer-timeout", "1.0", "--epoch", "0", *extra], log)


LISTENING = "companion of UAV"
"""A daemon's first log line: its sockets are open (start the SITL after it, so that lockstep
waits for the daemon from the first ticks)."""


def companion(scenario: str, ports: Ports, k: int, log: Path, *extra: str) -> Process:
    peers = [f"127.0.0.1:{ports.bus + j - 1}" for j in range(1, ports.n_uav + 1) if j != k]
    peers.append(f"127.0.0.1:{ports.bus_listener}")
    args = ["-m", "companion.cli", "--scenario", scenario, "--uav", str(k),
            "--vehicle", f"udpin://127.0.0.1:{ports.companion + k - 1}",
            "--bus-bind", f"127.0.0.1:{ports.bus + k - 1}", "--arm"]
    for p in peers:
        args += ["--bus-peer", p]
    return Process(args + list(extra), log)


class GroundStation(RawPeer):
    """System 255 on the SITL's ground-station port: follows time, modes, positions, texts."""

    def __init__(self, port: int):
        super().__init__(255, 190, port)
        self.t_s = 0.0
        self.heartbeats: dict[int, object] = {}
        self.positions: dict[int, list[tuple[float, float, float]]] = {}
        self.texts: list[tuple[int, int, str]] = []
        self.acks: list[object] = []
        self.vehicle_addr: dict[int, tuple] = {}

    def pump(self, timeout_s: float = 0.05) -> None:
        """Wait up to timeout_s for a datagram, then take every one that is waiting."""
        self.sock.settimeout(timeout_s)
        try:
            while True:
                try:
                    data, addr = self.sock.recvfrom(65536)
                except (socket.timeout, BlockingIOError):
                    return
                self.sock.setblocking(False)
                for msg in self.mav.parse_buffer(data) or []:
                    self._note(msg, addr)
        finally:
            self.sock.setblocking(False)

    def _note(self, msg, addr) -> None:
        sysid, comp, kind = msg.get_srcSystem(), msg.get_srcComponent(), msg.get_type()
        if comp == 1:
            self.vehicle_addr[sysid] = addr
        if kind == "HEARTBEAT" and comp == 1:
            self.heartbeats[sysid] = msg
        elif kind == "LOCAL_POSITION_NED":
            self.t_s = max(self.t_s, msg.time_boot_ms / 1000.0)
            self.positions.setdefault(sysid, []).append((msg.time_boot_ms / 1000.0, msg.x, msg.y))
        elif kind == "STATUSTEXT":
            self.texts.append((sysid, comp, msg.text))
        elif kind == "COMMAND_ACK":
            self.acks.append(msg)

    def wait_for(self, condition, timeout_s: float, what: str):
        t_end = time.monotonic() + timeout_s
        while not (value := condition()):
            if time.monotonic() > t_end:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what} "
                                     f"(sim time {self.t_s:.1f} s)")
            self.pump()
        return value

    def mode(self, sysid: int) -> int | None:
        hb = self.heartbeats.get(sysid)
        return None if hb is None else px4.split_custom_mode(hb.custom_mode)[0]

    def command_companion(self, sysid: int, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mavlink.MAVLink_command_long_message(sysid, 191, command, 0, *p),
                  self.vehicle_addr[sysid])

    def text_starting(self, prefix: str) -> str | None:
        return next((t for _, _, t in self.texts if t.startswith(prefix)), None)


class BusListener:
    """The test on the swarm bus (every daemon lists it as a peer): the newest member states."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.codec = MavCodec(250, 191, dialect=load())
        self.decoder = BusDecoder()
        self.members = {}
        self.history = []

    def poll(self) -> None:
        while True:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                return
            members, _ = self.decoder.decode(self.codec.decode(data))
            for m in members:
                self.members[m.sysid] = m
                self.history.append(m)
