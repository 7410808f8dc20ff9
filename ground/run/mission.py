"""A whole mission over real MAVLink: the SITL and one companion daemon per UAV as separate
processes, a ground station recording the SITL's ground-station link, then the report.

`scripts/run_mission.py` is the command; this module does the work. For trying a swarm on a
bad radio link and with failures, a run can also put a seeded `LossProxy` in every link (each
vehicle and its companion, every daemon to every bus peer, every vehicle to the ground station;
`LinkImpairment`), start the daemons in another order, kill a daemon mid-mission (`Kill`), and
flood every port with hostile datagrams (ground.run.hostile).
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import shutil
import signal
import sys
import time
from pathlib import Path

from ground.report.outputs import write_report
from ground.report.tlog import TlogError, record_from_tlog
from ground.run.gcs import GroundStation, open_ground_station
from ground.run.hostile import attacker
from ground.run.loss_proxy import LossProxy
from ground.run.plot import RUN_SCENARIO, RUN_TLOG
from cloudtrack.wire import Ports
from ground.run.processes import Child, ProcessFailed, entry_point, stop_all
from cloudtrack.errors import SettingError
from cloudtrack.scenario import Scenario, ScenarioError, load_scenario

log = logging.getLogger("ground.run")

GCS_TELEMETRY_HZ = 25.0
"""Rate of the positions the ground station records (and the report is made from)."""
RELAY_PORT_SHIFT = 1000
"""An impaired run's relays listen on the run's ports + this (its vehicles' companion ports,
its bus ports, its ground-station port)."""


@dataclasses.dataclass(frozen=True)
class LinkImpairment:
    """Every link of the run loses `loss` of its datagrams each way, and delays the others by
    `delay_s` +- `jitter_s`."""
    loss: float
    delay_s: float = 0.0
    jitter_s: float = 0.0
    seed: int = 1

    def __post_init__(self) -> None:
        if not (0.0 <= self.loss < 1.0 and self.delay_s >= 0.0 and 0.0 <= self.jitter_s <= self.delay_s):
            raise ValueError(f"need 0 <= loss < 1 and 0 <= jitter <= delay; got loss {self.loss:g}, "
                             f"delay {self.delay_s:g} s, jitter {self.jitter_s:g} s")


@dataclasses.dataclass(frozen=True)
class Kill:
    """SIGKILL UAV `uav`'s daemon once the sim time reaches `at_s` (a companion that crashes)."""
    uav: int
    at_s: float


async def open_relays(sc: Scenario, ports: Ports, relays: Ports,
                      impairment: LinkImpairment) -> list[LossProxy]:
    """One relay in front of every daemon's vehicle port and bus port and the ground station."""
    out = []

    async def relay(listen: int, target: int) -> None:
        out.append(await LossProxy.open(
            ("127.0.0.1", target), to_target=impairment.loss, to_client=impairment.loss,
            delay_s=impairment.delay_s, jitter_s=impairment.jitter_s,
            seed=impairment.seed * 1000 + len(out), listen=("127.0.0.1", listen)))

    try:
        for k in range(1, sc.n_uav + 1):
            await relay(relays.companion(k), ports.companion(k))
            await relay(relays.bus(k), ports.bus(k))
        await relay(relays.gcs, ports.gcs)
    except OSError:
        for r in out:
            r.close()
        raise
    return out


def sitl_argv(scenario_path: Path, sc: Scenario, ports: Ports, clock: str,
              reach: Ports | None = None) -> list[str]:
    """`reach`: where the vehicles send to their companions and the ground station (a relay's
    ports; default `ports`)."""
    reach = reach or ports
    return entry_point("sitl") + [
        "--scenario", str(scenario_path), "--clock", clock, "--duration", f"{sc.run.duration_s:g}",
        "--listen-port-base", str(ports.vehicle(1)), "--companion-host", "127.0.0.1",
        "--companion-port-base", str(reach.companion(1)), "--gcs-host", "127.0.0.1",
        "--gcs-port", str(reach.gcs), "--gcs-local-port-base", str(ports.vehicle_gcs(1)),
        "--gcs-telemetry-hz", f"{GCS_TELEMETRY_HZ:g}",
    ]


def companion_argv(scenario_path: Path, sc: Scenario, ports: Ports, k: int,
                   reach: Ports | None = None) -> list[str]:
    """`reach`: where the bus peers are sent to (a relay's ports; default `ports`)."""
    reach = reach or ports
    argv = entry_point("companion") + [
        "--scenario", str(scenario_path), "--uav", str(k), "--arm",
        "--vehicle", f"udpin://127.0.0.1:{ports.companion(k)}",
        "--bus-bind", f"127.0.0.1:{ports.bus(k)}",
    ]
    for j in range(1, sc.n_uav + 1):
        if j != k:
            argv += ["--bus-peer", f"127.0.0.1:{reach.bus(j)}"]
    return argv


class Progress:
    """The terminal line: sim time, real-time factor, maxima held; notices on lines of their own."""

    def __init__(self, sc: Scenario, quiet: bool):
        self.sc, self.quiet = sc, quiet
        self.tty = sys.stderr.isatty()
        self.wall0 = time.monotonic()
        self._last_line = 0.0
        self._last_text = ""

    def update(self, station: GroundStation, final: bool = False) -> None:
        if self.quiet:
            station.notices.clear()
            return
        for note in station.notices:
            print(("\r\033[K" if self.tty else "") + "  " + note, file=sys.stderr)
        station.notices.clear()
        now = time.monotonic()
        if not (final or self.tty or now - self._last_line >= 10.0):
            return
        self._last_line = now
        wall = now - self.wall0
        rtf = station.sim_time_s / wall if wall > 0 else 0.0
        line = (f"sim {station.sim_time_s:6.1f} / {self.sc.run.duration_s:.0f} s  (x{rtf:4.1f} real time)"
                f"  formed: {'yes' if station.formed_t_s is not None else 'no '}"
                f"  maxima held: {len(station.holders)}/{len(self.sc.field.maxima)}"
                + (f" by UAV {', '.join(map(str, sorted(station.holders)))}" if station.holders else ""))
        if self.tty:
            print("\r\033[K" + line, end="\n" if final else "", file=sys.stderr, flush=True)
        elif line.split("(")[0] != self._last_text.split("(")[0]:  # not the same sim time again
            print(line, file=sys.stderr, flush=True)
        self._last_text = line


async def supervise(children: list[Child], station: GroundStation, progress: Progress,
                    wall_timeout_s: float, stall_timeout_s: float,
                    kills: tuple[Kill, ...] = ()) -> None:
    """Until the SITL ends its run (children[0], exit 0): any early exit (but a planned kill's),
    a stall or the wall timeout fails the run. children[k] is UAV k's daemon."""
    sitl = children[0]
    start = time.monotonic()
    due = sorted(kills, key=lambda kill: kill.at_s)
    while True:
        await asyncio.sleep(0.25)
        progress.update(station)
        while due and station.sim_time_s >= due[0].at_s:
            kill = due.pop(0)
            children[kill.uav].kill()
            station.notices.append(f"killed UAV {kill.uav}'s daemon (SIGKILL) at sim time "
                                   f"{station.sim_time_s:.1f} s")
        if not sitl.running:
            if sitl.proc.returncode != 0:
                raise sitl.failure(f"exited with status {sitl.proc.returncode}")
            return
        for c in children[1:]:
            if not c.running and not c.expected_exit:
                raise c.failure(f"exited early with status {c.proc.returncode}")
        now = time.monotonic()
        if now - start > wall_timeout_s:
            raise ProcessFailed(f"the run took longer than --wall-timeout {wall_timeout_s:g} s; "
                                f"sim time reached {station.sim_time_s:.1f} s")
        if now - station.last_advance_wall_s > stall_timeout_s:
            raise ProcessFailed(f"sim time stalled at {station.sim_time_s:.1f} s for {stall_timeout_s:g} s "
                                f"of wall time; last lines of the SITL's log:\n{sitl.tail()}")


async def run_mission(scenario_path: Path, out: Path, *, clock: str | None = None,
                      duration_s: float | None = None, port_offset: int = 0,
                      wall_timeout_s: float = 900.0, stall_timeout_s: float = 30.0,
                      quiet: bool = False, impairment: LinkImpairment | None = None,
                      start_order: tuple[int, ...] | None = None, start_gap_s: float = 0.0,
                      kills: tuple[Kill, ...] = (), hostile_rate_hz: float = 0.0,
                      hostile_seed: int = 1, signing_key: str | None = None) -> dict[str, Path]:
    """`start_order`: the daemons' order of start (UAV ids, default 1..N), `start_gap_s` of
    wall time apart; `signing_key` (64 hex digits): the SITL and every daemon sign and require
    signed input, each keeping its signing state in DIR/logs/; raises ScenarioError, SettingError (a start order or a kill that does not
    fit the scenario), OSError, ProcessFailed or TlogError."""
    sc = load_scenario(scenario_path)
    if duration_s is not None:
        sc = sc.with_duration(duration_s)
    clock = clock or sc.run.clock
    uavs = tuple(range(1, sc.n_uav + 1))
    order = tuple(start_order) if start_order is not None else uavs
    if sorted(order) != list(uavs):
        raise SettingError("--start-order", f"{','.join(map(str, order))} is not an order of "
                                            f"the scenario's UAVs 1..{sc.n_uav}")
    for kill in kills:
        if kill.uav not in uavs:
            raise SettingError("--kill", f"cannot kill UAV {kill.uav}: the scenario has UAVs "
                                         f"1..{sc.n_uav}")
    ports = Ports(port_offset)
    relays = Ports(port_offset + RELAY_PORT_SHIFT) if impairment is not None else None
    out.mkdir(parents=True, exist_ok=True)
    tlog_path = out / RUN_TLOG
    tlog_path.unlink(missing_ok=True)
    shutil.copyfile(scenario_path, out / RUN_SCENARIO)  # plot_run.py reads the run alone later
    station, endpoint = await open_ground_station("127.0.0.1", ports.gcs, tlog_path)
    logs = out / "logs"

    def signing(name: str) -> list[str]:
        if signing_key is None:
            return []
        return ["--signing-key", signing_key, "--signing-state", str(logs / f"signing-{name}.json")]

    children = [Child("sitl", sitl_argv(scenario_path, sc, ports, clock, relays) + signing("sitl"),
                      logs / "sitl.log")]
    children += [Child(f"companion UAV {k}",
                       companion_argv(scenario_path, sc, ports, k, relays) + signing(f"companion-{k}"),
                       logs / f"companion-{k}.log") for k in uavs]
    progress = Progress(sc, quiet)
    wall0 = time.monotonic()
    asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, asyncio.current_task().cancel)
    proxies: list[LossProxy] = []
    attack = attacker(sc.n_uav, ports, hostile_rate_hz, lambda: station.sim_time_s,
                      operator_commands=signing_key is not None) if hostile_rate_hz > 0.0 else None
    attacking = None
    try:
        if impairment is not None:
            proxies = await open_relays(sc, ports, relays, impairment)
        await children[0].start()
        for i, k in enumerate(order):
            if i and start_gap_s > 0.0:
                await asyncio.sleep(start_gap_s)
            await children[k].start()
        station.last_advance_wall_s = time.monotonic()
        if attack is not None:
            attacking = asyncio.ensure_future(attack.run(hostile_seed))
        await supervise(children, station, progress, wall_timeout_s, stall_timeout_s, kills)
    finally:
        if attacking is not None:
            attacking.cancel()
        await stop_all(children)
        for proxy in proxies:
            proxy.close()
        endpoint.close()
        station.tlog.close()
    if attack is not None and not quiet:
        fewest = min(attack.targets, key=lambda t: t.sent)
        print(f"hostile: {attack.sent} datagrams to {len(attack.targets)} ports, at least "
              f"{fewest.sent} each ({fewest.name})", file=sys.stderr)
    if proxies and not quiet:
        lost = sum(p.to_target.counters.lost + p.to_client.counters.lost for p in proxies)
        passed = sum(p.to_target.counters.passed + p.to_client.counters.passed for p in proxies)
        print(f"links: {lost} of {lost + passed} datagrams lost ({lost / max(1, lost + passed):.1%})",
              file=sys.stderr)
    wall = time.monotonic() - wall0
    progress.update(station, final=True)
    record = dataclasses.replace(record_from_tlog(tlog_path, sc), wall_time_s=wall)
    paths = write_report(record, out)
    return {"tlog": tlog_path, **paths}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="run_mission.py",
        description="Fly a scenario over real MAVLink: start the SITL and one companion daemon "
        "per UAV as separate processes, record the ground-station link as DIR/telemetry.tlog, "
        "show progress, stop at the scenario's duration and write DIR/summary.json, "
        "DIR/trajectories.png (Fig. 4) and DIR/separation.png (Fig. 5). Each process logs to "
        "DIR/logs/.",
    )
    ap.add_argument("scenario", type=Path, help="scenario TOML file, e.g. scripts/scenarios/paper.toml")
    ap.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder (made if missing)")
    ap.add_argument("--clock", choices=("lockstep", "realtime"), help="override run.clock")
    ap.add_argument("--duration", type=float, metavar="S", help="override run.duration_s (sim seconds)")
    ap.add_argument("--port-offset", type=int, default=0, metavar="N",
                    help="add N to every UDP port (vehicles 14580+, companions 14540+, bus 14600+, "
                    "ground station 14550), to run beside another swarm (default 0)")
    ap.add_argument("--wall-timeout", type=float, default=900.0, metavar="S",
                    help="fail the run after S wall seconds (default %(default)g)")
    ap.add_argument("--stall-timeout", type=float, default=30.0, metavar="S",
                    help="fail the run when sim time does not advance for S wall seconds (default %(default)g)")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    bad = ap.add_argument_group(
        "a bad radio link and failures (a seeded relay in every link listens on the run's "
        f"ports + {RELAY_PORT_SHIFT})")
    bad.add_argument("--loss", type=float, metavar="P",
                     help="lose this fraction of the datagrams each way on every link: vehicle-"
                     "companion, bus, ground station (e.g. 0.2)")
    bad.add_argument("--delay", type=float, default=0.0, metavar="MS",
                     help="with --loss: delay every datagram by MS milliseconds (default 0)")
    bad.add_argument("--jitter", type=float, default=0.0, metavar="MS",
                     help="with --loss: +- MS milliseconds around --delay, uniform (default 0)")
    bad.add_argument("--loss-seed", type=int, default=1, metavar="N",
                     help="seed of the losses and delays (default %(default)s)")
    bad.add_argument("--start-order", metavar="K,K,...",
                     help="start the daemons in this order of UAV ids (default 1..N)")
    bad.add_argument("--start-gap", type=float, default=0.0, metavar="S",
                     help="wall seconds between two daemons' starts (default 0)")
    bad.add_argument("--kill", action="append", default=[], metavar="K@T",
                     help="SIGKILL UAV K's daemon when the sim time reaches T s (repeatable)")
    bad.add_argument("--hostile", type=float, default=0.0, metavar="RATE",
                     help="flood every port of the run (vehicles, daemons, bus) with RATE "
                     "datagrams/s each of garbage and valid hostile MAVLink (ground/run/hostile.py)")
    bad.add_argument("--hostile-seed", type=int, default=1, metavar="N",
                     help="seed of the hostile traffic (default %(default)s)")
    ap.add_argument("--signing-key", metavar="HEX",
                    help="MAVLink 2 signing on every link: 64 hex digits; the SITL and the daemons "
                    "sign and accept only signed input, keeping their signing state in DIR/logs/ "
                    "(scripts/handoff.py --signing-key with the same key)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    if args.duration is not None and not args.duration > 0:
        ap.error(f"--duration must be > 0, got {args.duration:g}")
    if not 0 <= args.port_offset <= 40000:
        ap.error(f"--port-offset must be within 0..40000, got {args.port_offset}")
    impairment = None
    if args.loss is not None:
        try:
            impairment = LinkImpairment(args.loss, args.delay / 1000.0, args.jitter / 1000.0,
                                        args.loss_seed)
        except ValueError as exc:
            ap.error(f"--loss/--delay/--jitter: {exc}")
    elif args.delay or args.jitter:
        ap.error("--delay and --jitter need --loss (0 for delay alone)")
    order = None
    if args.start_order is not None:
        try:
            order = tuple(int(k) for k in args.start_order.split(","))
        except ValueError:
            ap.error(f"--start-order must be UAV ids separated by commas, got {args.start_order!r}")
    if args.signing_key is not None:
        try:
            if len(bytes.fromhex(args.signing_key)) != 32:
                raise ValueError
        except ValueError:
            ap.error("--signing-key must be 64 hex digits (32 bytes)")
    if not 0.0 <= args.hostile <= 100_000.0:
        ap.error(f"--hostile must be within 0..100000 datagrams/s, got {args.hostile:g}")
    if not args.start_gap >= 0.0:
        ap.error(f"--start-gap must be >= 0, got {args.start_gap:g}")
    kills = []
    for text in args.kill:
        uav, sep, at = text.partition("@")
        try:
            kills.append(Kill(int(uav), float(at)))
        except ValueError:
            ap.error(f"--kill must be K@T (a UAV id and a sim time in s), got {text!r}")
    try:
        paths = asyncio.run(run_mission(
            args.scenario, args.out, clock=args.clock, duration_s=args.duration,
            port_offset=args.port_offset, wall_timeout_s=args.wall_timeout,
            stall_timeout_s=args.stall_timeout, quiet=args.quiet, impairment=impairment,
            start_order=order, start_gap_s=args.start_gap, kills=tuple(kills),
            hostile_rate_hz=args.hostile, hostile_seed=args.hostile_seed,
            signing_key=args.signing_key))
    except ScenarioError as exc:
        print(f"error: scenario {args.scenario}: {exc}", file=sys.stderr)
        return 2
    except SettingError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: {exc} (is another swarm using these ports? try --port-offset)", file=sys.stderr)
        return 3
    except (ProcessFailed, TlogError) as exc:
        print(f"error: the run failed: {exc}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, asyncio.CancelledError):
        print("interrupted: every process of the run was stopped", file=sys.stderr)
        return 130
    for name, path in paths.items():
        print(f"{name}: {path}")
    return 0
