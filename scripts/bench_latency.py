#!/usr/bin/env python3
"""Benchmark of the companion daemon: telemetry-in to setpoint-out latency, in real time.

This process plays N vehicles at 50 Hz over loopback UDP: every 20 ms it sends each daemon one
tick of telemetry (ATTITUDE_QUATERNION, NAMED_VALUE_FLOAT PDENS, LOCAL_POSITION_NED, one
time_boot_ms; the position closes a daemon's tick), answers their parameter requests and heartbeats, and times from sending the
tick's last message to receiving the SET_ATTITUDE_TARGET stamped with that tick. The daemons are
real `companion` processes flying the laws (a group of N, each with its N-1 neighbours on the
swarm bus), on the standard asyncio loop and on uvloop.

Beside each result, the floor measured in the same run over the same UDP path: N bare pymavlink
echo processes that decode the tick and answer it with one SET_ATTITUDE_TARGET, nothing else.
`p99/floor` is the daemons' p99 over the floor's p99 (the target: within 2x for 10 daemons);
`cpu` is the CPU time (user + system, from /proc) each process spends per tick while measured,
the floor's and the daemons'. `io/floor` is that of the I/O floor, N processes doing the I/O
a daemon of a swarm must do and nothing else (`io_echo`: the telemetry decoded with the
project's codec, one setpoint, its member state sent to each of the N-1 peers and theirs
decoded), against the bare echo's: what no implementation of the laws can go below; `cpu/io`
is the daemons' against it, what the laws and their bookkeeping cost on top. With ten daemons on two cores woken by the same tick, the last
one's setpoint waits for the CPU the others spend before theirs: that column is the one to
push down.

    .venv/bin/python scripts/bench_latency.py [--daemons 1 3 10] [--seconds 10] [--loops asyncio uvloop]
                                              [--repeat N] [--base DIR]

`--base DIR` also runs the daemons of another checkout (e.g. `git worktree add ../base <commit>`
with its `.venv` linked) against the same floor, right after this tree's, so that the two
compare in one run (`tree` column: this / base).
"""

from __future__ import annotations

import argparse
import math
import os
import select
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import common as ml  # noqa: E402

from cloudtrack.scenario import SensorConfig, VehicleConfig  # noqa: E402
from sitl.params import ParamTable  # noqa: E402

RATE_HZ = 50.0
WARMUP_S = 3.0
"""Played before measuring, once every daemon answers (the laws start after 1 s of listening)."""
STARTUP_S = 60.0
HOST = "127.0.0.1"
LOG_LEVEL = "WARNING"
PARAMS = dict(ParamTable.from_config(VehicleConfig(), SensorConfig(noise_std=0.0),
                                trim_speed_mps=16.0).items())
"""What the benchmark's vehicles answer: the built-in SITL's table for the default airframe
(every name a daemon asks for, so that none waits for its fallback)."""


def scenario_text(n: int) -> str:
    """A scenario of n UAVs flying north side by side 40 m apart (the laws' inputs only); the
    holding circle 3 x the formation's width across, at least 80 m, so that every slot's speed
    on it (16 m/s x (r_d -+ its lateral offset) / r_d: 10.7-21.3 m/s) is within the airframe's
    [10, 25] m/s, which the scenario's reader checks."""
    radius = max(80.0, 3.0 * 40.0 * (n - 1))
    offsets = ", ".join(f"[0.0, {40.0 * i:.1f}, 0.0]" for i in range(n))
    uavs = "".join(f"[[uav]]\nstart_position = [-300.0, {40.0 * i:.1f}, -100.0]\n"
                   f"start_heading_deg = 0.0\nspeed = 16.0\n\n" for i in range(n))
    return f"""[run]
duration_s = 3600.0
seed = 1
clock = "realtime"
rate_hz = {RATE_HZ}
[wind]
velocity_ned = [0.0, 0.0, 0.0]
[[field.maximum]]
position = [0.0, 0.0, -100.0]
amplitude = 100.0
sigma = 120.0
[formation]
offsets = [{offsets}]
{uavs}[guidance]
holding_radius = {radius:.1f}
L1 = 80.0
L2 = 80.0
T_chi = 0.5
T_gamma = 0.5
speed = 16.0
[avoidance]
k_a = 0.25
r_a = 10.0
k_r = 1.0e4
r_o = 20.0
k = 0.01
xi = 1.0
[sensor]
noise_std = 0.0
"""


# --------------------------------------------------------------------------- the floor


def echo(port: int) -> None:
    """The floor: decode a tick with pymavlink, answer it with one setpoint. Runs until killed."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((HOST, port))
    mav = ml.MAVLink(None, srcSystem=1, srcComponent=191)
    while True:
        data, addr = sock.recvfrom(4096)
        for msg in mav.parse_buffer(data) or []:
            if msg.get_type() == "LOCAL_POSITION_NED":  # the last of the tick, as for the daemons
                sp = ml.MAVLink_set_attitude_target_message(msg.time_boot_ms, 1, 1, 128,
                                                            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5)
                sock.sendto(sp.pack(mav), addr)


def io_echo(vehicle_port: int, bus_port: int, peers: list[int]) -> None:
    """The I/O floor: what a daemon of a swarm must do whatever its laws cost, and nothing
    else. Each tick: decode the telemetry with the project's codec, answer with one setpoint,
    send its member state (the wire's CT_MEMBER_STATE, as `encode_member` builds it) to every
    peer, and decode every peer's state (codec and `BusDecoder`), on plain sockets. Runs until
    killed."""
    from cloudtrack.mavio.codec import MavCodec
    from cloudtrack.mavio.dialects import load as load_dialect
    from companion.swarm.wire import BusDecoder, MemberState, encode_member

    m = load_dialect()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind((HOST, vehicle_port))
    bus = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bus.bind((HOST, bus_port))
    vehicle_codec, bus_codec, decoder = MavCodec(1, 191, dialect=m), MavCodec(1, 191, dialect=m), BusDecoder()
    state = MemberState(1, 0, np.zeros(3), np.zeros(3), np.zeros(3), 10.0, 0.0, 0, False)
    targets = [(HOST, p) for p in peers]
    while True:
        ready, _, _ = select.select([vehicle, bus], [], [])
        if bus in ready:
            decoder.decode(bus_codec.decode(bus.recv(65536)))
        if vehicle in ready:
            data, addr = vehicle.recvfrom(4096)
            for msg in vehicle_codec.decode(data):
                if msg.get_type() == "LOCAL_POSITION_NED":
                    sp = m.MAVLink_set_attitude_target_message(msg.time_boot_ms, 1, 1, 128,
                                                               [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.5)
                    vehicle.sendto(vehicle_codec.encode(sp), addr)
                    own = vehicle_codec.encode(encode_member(m, state))
                    for target in targets:
                        bus.sendto(own, target)


# --------------------------------------------------------------------------- the vehicles


class Vehicles:
    """N vehicle endpoints in this process, each on its own socket."""

    def __init__(self, targets: list[int]):
        self.targets = targets
        self.socks, self.mavs = [], []
        for k in range(1, len(targets) + 1):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((HOST, 0))
            s.setblocking(False)
            self.socks.append(s)
            self.mavs.append(ml.MAVLink(None, srcSystem=k, srcComponent=1))
        self.sent_at: dict[tuple[int, int], float] = {}
        self.latencies: list[list[float]] = [[] for _ in targets]
        self.answered: set[int] = set()
        """Endpoints that have answered a tick."""

    def _send(self, i: int, msg) -> None:
        self.socks[i].sendto(msg.pack(self.mavs[i]), (HOST, self.targets[i]))

    def tick(self, t_ms: int, record: bool) -> None:
        for i in range(len(self.targets)):
            x = -300.0 + 16.0 * t_ms / 1000.0
            y = 40.0 * i
            self._send(i, ml.MAVLink_attitude_quaternion_message(t_ms, 1.0, 0, 0, 0, 0, 0, 0))
            self._send(i, ml.MAVLink_named_value_float_message(t_ms, b"PDENS", 10.0))
            self._send(i, ml.MAVLink_local_position_ned_message(t_ms, x, y, -100.0, 16.0, 0, 0))
            if record:
                self.sent_at[(i, t_ms)] = time.perf_counter()

    def heartbeat(self) -> None:
        for i in range(len(self.targets)):
            self._send(i, ml.MAVLink_heartbeat_message(ml.MAV_TYPE_FIXED_WING, ml.MAV_AUTOPILOT_PX4,
                                                       1, 0, ml.MAV_STATE_STANDBY, 3))

    def receive_until(self, deadline: float) -> None:
        while True:
            left = deadline - time.perf_counter()
            if left <= 0:
                return
            ready, _, _ = select.select(self.socks, [], [], left)
            now = time.perf_counter()
            for s in ready:
                i = self.socks.index(s)
                while True:
                    try:
                        data = s.recv(65536)
                    except BlockingIOError:
                        break
                    for msg in self.mavs[i].parse_buffer(data) or []:
                        self._handle(i, msg, now)

    def _handle(self, i: int, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            self.answered.add(i)
            sent = self.sent_at.pop((i, msg.time_boot_ms), None)
            if sent is not None:
                self.latencies[i].append(now - sent)
        elif kind == "PARAM_REQUEST_READ" and msg.param_id in PARAMS:
            self._send(i, ml.MAVLink_param_value_message(msg.param_id.encode(), PARAMS[msg.param_id],
                                                         ml.MAV_PARAM_TYPE_REAL32, len(PARAMS), 0))

    def close(self) -> None:
        for s in self.socks:
            s.close()


def cpu_s(pids: list[int]) -> float:
    """CPU time (user + system) the processes have used so far, from /proc."""
    total = 0
    for pid in pids:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        total += int(fields[11]) + int(fields[12])  # utime, stime (fields 14 and 15 of stat)
    return total / os.sysconf("SC_CLK_TCK")


@dataclass
class Result:
    latencies_s: np.ndarray
    unanswered: int
    cpu_per_tick_ms: float
    """CPU time per process and tick while measuring."""


def measure(targets: list[int], seconds: float, pids: list[int]) -> Result:
    """Play the vehicles until every endpoint answers, then WARMUP_S, then `seconds` measured."""
    v = Vehicles(targets)
    cpu_from = None
    period = 1.0 / RATE_HZ
    t0 = time.perf_counter()
    k = 0
    record_from: float | None = None
    try:
        while record_from is None or k * period < record_from + seconds:
            t = k * period
            if record_from is None and len(v.answered) == len(targets):
                record_from = t + WARMUP_S
            if cpu_from is None and record_from is not None and t >= record_from:
                cpu_from = cpu_s(pids)
            if t > STARTUP_S and record_from is None:
                raise RuntimeError(f"only {len(v.answered)} of {len(targets)} endpoints answer")
            if k % int(RATE_HZ) == 0:
                v.heartbeat()
            v.tick(int(round(t * 1000)), record=record_from is not None and t >= record_from)
            k += 1
            v.receive_until(t0 + k * period)
        cpu = cpu_s(pids) - cpu_from
        v.receive_until(time.perf_counter() + 0.2)
    finally:
        v.close()
    return Result(np.concatenate([np.array(x) for x in v.latencies]), len(v.sent_at),
                  1e3 * cpu / (len(pids) * seconds * RATE_HZ))


# --------------------------------------------------------------------------- runs


def free_ports(n: int) -> list[int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind((HOST, 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def _measure_floor(targets: list[int], argvs: list[list[str]], seconds: float) -> Result:
    """Start one floor process per argument list (this script's hidden modes), measure them on
    `targets`, kill them."""
    procs = [subprocess.Popen([sys.executable, __file__, *argv]) for argv in argvs]
    try:
        return measure(targets, seconds, [p.pid for p in procs])
    finally:
        for p in procs:
            p.kill()
            p.wait()


def run_floor(n: int, seconds: float) -> Result:
    ports = free_ports(n)
    return _measure_floor(ports, [["--echo", str(p)] for p in ports], seconds)


def run_io_floor(n: int, seconds: float) -> Result:
    ports = free_ports(2 * n)
    vehicle_ports, bus_ports = ports[:n], ports[n:]
    argvs = [["--io-echo", str(vehicle_ports[k]), str(bus_ports[k])]
             + [str(p) for j, p in enumerate(bus_ports) if j != k] for k in range(n)]
    return _measure_floor(vehicle_ports, argvs, seconds)


def run_daemons(n: int, seconds: float, loop: str, workdir: Path, tree: Path = ROOT) -> Result:
    """n daemons of `tree`'s code (run in its root, with its venv's interpreter)."""
    scenario = workdir / f"bench{n}.toml"
    scenario.write_text(scenario_text(n))
    ports = free_ports(2 * n)
    vehicle_ports, bus_ports = ports[:n], ports[n:]
    procs = []
    for k in range(1, n + 1):
        python = sys.executable if tree == ROOT else str(tree / ".venv" / "bin" / "python")
        args = [python, "-m", "companion.cli", "--scenario", str(scenario), "--uav", str(k),
                "--vehicle", f"udpin://{HOST}:{vehicle_ports[k - 1]}",
                "--bus-bind", f"{HOST}:{bus_ports[k - 1]}", "--event-loop", loop,
                "--log-level", LOG_LEVEL]
        for j in range(n):
            if j != k - 1:
                args += ["--bus-peer", f"{HOST}:{bus_ports[j]}"]
        procs.append(subprocess.Popen(args, cwd=tree))
    try:
        return measure(vehicle_ports, seconds, [p.pid for p in procs])
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)


def stats(lat: np.ndarray) -> tuple[float, float]:
    if lat.size == 0:
        return math.nan, math.nan
    return float(np.median(lat) * 1e3), float(np.percentile(lat, 99) * 1e3)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--daemons", type=int, nargs="+", default=[1, 3, 10])
    p.add_argument("--seconds", type=float, default=10.0, help="measured seconds per run")
    p.add_argument("--loops", nargs="+", default=["asyncio", "uvloop"], choices=["asyncio", "uvloop"])
    p.add_argument("--repeat", type=int, default=1,
                   help="measure each size this many times, floor and daemons again each time, "
                        "and end with the median ratio per size and loop (the floor's own p99 "
                        "moves by tens of percent from run to run)")
    p.add_argument("--base", type=Path, help="also run this checkout's daemons (see above)")
    p.add_argument("--echo", type=int, help=argparse.SUPPRESS)
    p.add_argument("--io-echo", type=int, nargs="+", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.echo:
        echo(args.echo)
        return
    if args.io_echo:
        io_echo(args.io_echo[0], args.io_echo[1], args.io_echo[2:])
        return
    print(f"telemetry-in to setpoint-out at {RATE_HZ:g} Hz, real time, {args.seconds:g} s each "
          "(ms; floor: bare pymavlink echo, same UDP path, same run)")
    print("cpu: CPU time per process and tick (ms), floor's / daemons'; io: the I/O floor's "
          "(the daemons' telemetry, setpoint and bus exchange, no laws)")
    trees = [("this", ROOT)] + ([("base", args.base.resolve())] if args.base else [])
    print(f"{'daemons':>7} {'loop':>8} {'tree':>4} {'floor med':>9} {'floor p99':>9} {'med':>7} "
          f"{'p99':>7} {'p99/floor':>9} {'cpu':>11} {'cpu/floor':>9} {'io/floor':>8} "
          f"{'cpu/io':>6} {'unanswered':>10}")
    ratios: dict[tuple[int, str, str], list[float]] = {}
    cpu_ratios: dict[tuple[int, str, str], list[float]] = {}
    io_ratios: dict[int, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.daemons:
            for _ in range(args.repeat):
                floor = run_floor(n, args.seconds)
                floor_med, floor_p99 = stats(floor.latencies_s)
                io = run_io_floor(n, args.seconds)
                io_ratio = io.cpu_per_tick_ms / floor.cpu_per_tick_ms
                io_ratios.setdefault(n, []).append(io_ratio)
                for loop in args.loops:
                    for name, tree in trees:
                        r = run_daemons(n, args.seconds, loop, Path(tmp), tree)
                        med, p99 = stats(r.latencies_s)
                        cpu_ratio = r.cpu_per_tick_ms / floor.cpu_per_tick_ms
                        ratios.setdefault((n, loop, name), []).append(p99 / floor_p99)
                        cpu_ratios.setdefault((n, loop, name), []).append(cpu_ratio)
                        cpu = f"{floor.cpu_per_tick_ms:.2f}/{r.cpu_per_tick_ms:.2f}"
                        print(f"{n:>7} {loop:>8} {name:>4} {floor_med:>9.3f} {floor_p99:>9.3f} "
                              f"{med:>7.3f} {p99:>7.3f} {p99 / floor_p99:>9.2f} {cpu:>11} "
                              f"{cpu_ratio:>9.2f} {io_ratio:>8.2f} "
                              f"{r.cpu_per_tick_ms / io.cpu_per_tick_ms:>6.2f} {r.unanswered:>10}",
                              flush=True)
    if args.repeat > 1:
        print("over the repeats: median (min..max) of p99/floor, of cpu/floor and of io/floor")
        for key, values in ratios.items():
            n, loop, name = key
            c, io = cpu_ratios[key], io_ratios[n]
            print(f"{n:>7} {loop:>8} {name:>4} {np.median(values):.2f} ({min(values):.2f}.."
                  f"{max(values):.2f})  {np.median(c):.2f} ({min(c):.2f}..{max(c):.2f})  "
                  f"{np.median(io):.2f} ({min(io):.2f}..{max(io):.2f})")


if __name__ == "__main__":
    main()
