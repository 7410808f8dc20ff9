"""A whole mission over real MAVLink: the SITL and one companion daemon per UAV as separate
processes, a ground station recording the SITL's ground-station link, then the report.

`scripts/run_mission.py` is the command; this module does the work. A run can also fly a
`FaultPlan` (ground.run.faults: a bad radio link, another start order, a killed daemon, an
attacker) and sign every link.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import functools
import logging
import shutil
import signal
import sys
import time
from pathlib import Path

from ground.report.outputs import write_report
from ground.report.tlog import TlogError, record_from_tlog
from ground.run.gcs import GroundStation, open_ground_station
from ground.run.faults import (FaultPlan, Kill, add_fault_arguments, fault_plan_from_args,
                               open_relays)
from ground.run.hostile import attacker
from ground.run.loss_proxy import LossProxy
from ground.run.plot import RUN_SCENARIO, RUN_TLOG
from cloudtrack.wire import Ports
from ground.run.processes import Child, ProcessFailed, entry_point, stop_all
from ground.run import arduplane as arduplane_sitl
from ground.run import px4 as px4_sitl
from ground.sweep.holdable import crossed_warning
from cloudtrack.errors import SettingError
from cloudtrack.scenario import Scenario, ScenarioError, load_scenario

log = logging.getLogger("ground.run")

AUTOPILOTS = ("sitl", "px4", "arduplane")
"""--autopilot: the built-in SITL, or the user's own PX4 SITL (ground.run.px4) or ArduPlane
SITL (ground.run.arduplane)."""
VEHICLE_BOOT_WAIT_S = 60.0
"""Wall time for every PX4 instance to be heard on the ground-station link."""
GCS_TELEMETRY_HZ = 25.0
"""Rate of the positions the ground station records (and the report is made from)."""


def mission_epoch_text(unix_s: float) -> str:
    """The run's mission epoch as given to the SITL and to every daemon: whole milliseconds,
    so that the vehicles' SYSTEM_TIME maps their boot onto it exactly (mission time = sim time)."""
    return f"{unix_s:.3f}"


def sitl_argv(scenario_path: Path, sc: Scenario, ports: Ports, clock: str, epoch: str,
              reach: Ports | None = None) -> list[str]:
    """`reach`: where the vehicles send to their companions and the ground station (a relay's
    ports; default `ports`)."""
    reach = reach or ports
    return entry_point("sitl") + ["--epoch", epoch,
        "--scenario", str(scenario_path), "--clock", clock, "--duration", f"{sc.run.duration_s:g}",
        "--listen-port-base", str(ports.vehicle(1)), "--companion-host", "127.0.0.1",
        "--companion-port-base", str(reach.companion(1)), "--gcs-host", "127.0.0.1",
        "--gcs-port", str(reach.gcs), "--gcs-local-port-base", str(ports.vehicle_gcs(1)),
        "--gcs-telemetry-hz", f"{GCS_TELEMETRY_HZ:g}",
    ]


def companion_argv(scenario_path: Path, sc: Scenario, ports: Ports, k: int, epoch: str,
                   reach: Ports | None = None) -> list[str]:
    """`reach`: where the bus peers are sent to (a relay's ports; default `ports`)."""
    reach = reach or ports
    argv = entry_point("companion") + [
        "--scenario", str(scenario_path), "--uav", str(k), "--arm", "--mission-epoch", epoch,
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
                    kills: tuple[Kill, ...] = (), vehicles: list[Child] | None = None,
                    end_unix_s: float | None = None) -> None:
    """Until the SITL ends its run (children[0], exit 0): any early exit (but a planned kill's),
    a stall or the wall timeout fails the run. children[k] is UAV k's daemon. With
    `end_unix_s` (real autopilots: `vehicles`, whose mission time is the wall clock from the
    epoch) the run ends at that Unix time instead, and any vehicle's exit fails it."""
    sitl = children[0]
    start = time.monotonic()
    for v in vehicles or ():
        if not v.running:
            raise v.failure(f"exited early with status {v.proc.returncode}")
    due = sorted(kills, key=lambda kill: kill.at_s)
    while True:
        await asyncio.sleep(0.25)
        progress.update(station)
        while due and station.sim_time_s >= due[0].at_s:
            kill = due.pop(0)
            children[kill.uav].kill()
            station.notices.append(f"killed UAV {kill.uav}'s daemon (SIGKILL) at sim time "
                                   f"{station.sim_time_s:.1f} s")
        if end_unix_s is not None:
            for v in vehicles or ():
                if not v.running:
                    raise v.failure(f"exited early with status {v.proc.returncode}")
            if time.time() >= end_unix_s:
                return
        elif not sitl.running:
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
                      quiet: bool = False, faults: FaultPlan = FaultPlan(),
                      signing_key: str | None = None, autopilot: str = "sitl",
                      px4: Path | None = None, ardupilot: Path | None = None,
                      record_commands: bool = False) -> dict[str, Path]:
    """`signing_key` (64 hex digits): the SITL and every daemon sign and require signed input,
    each keeping its signing state in DIR/logs/; `autopilot` "px4": the user's PX4 SITL at
    `px4` (ground.run.px4), "arduplane": the user's ArduPlane SITL at `ardupilot`
    (ground.run.arduplane), instead of the built-in SITL; `record_commands`: every daemon writes
    its command record (companion --record) to DIR/logs/commands-K.jsonl; raises ScenarioError, SettingError (a
    fault plan or an autopilot that does not fit the scenario), OSError, ProcessFailed or
    TlogError."""
    sc = load_scenario(scenario_path)
    if duration_s is not None:
        sc = sc.with_duration(duration_s)
    clock = clock or sc.run.clock
    if autopilot != "sitl":
        _check_autopilot_run(sc, autopilot, px4 if autopilot == "px4" else ardupilot, port_offset,
                             faults, signing_key, clock)
    if (crossed := crossed_warning(sc)) is not None:
        log.warning("scenario %s: %s", scenario_path, crossed)
    order = faults.order(sc.n_uav)
    ports = Ports(port_offset)
    relays = faults.relay_ports(ports)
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

    epoch = mission_epoch_text(time.time())  # the run's start: one mission time for the swarm
    vehicles = autopilot_children(autopilot, px4 if autopilot == "px4" else ardupilot, sc, out)
    launch = ["--takeoff"] if vehicles else []

    def record(k: int) -> list[str]:
        return ["--record", str(logs / f"commands-{k}.jsonl")] if record_commands else []

    children = [vehicles[0] if vehicles else
                Child("sitl", sitl_argv(scenario_path, sc, ports, clock, epoch, relays)
                      + signing("sitl"), logs / "sitl.log")]
    children += [Child(f"companion UAV {k}",
                       companion_argv(scenario_path, sc, ports, k, epoch, relays)
                       + launch + signing(f"companion-{k}") + record(k),
                       logs / f"companion-{k}.log") for k in range(1, sc.n_uav + 1)]
    progress = Progress(sc, quiet)
    wall0 = time.monotonic()
    asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, asyncio.current_task().cancel)
    proxies: list[LossProxy] = []
    attack = attacker(sc.n_uav, ports, faults.hostile_rate_hz, lambda: station.sim_time_s,
                      operator_commands=signing_key is not None) if faults.hostile_rate_hz > 0 else None
    attacking = heartbeats = None
    try:
        if faults.impairment is not None:
            proxies = await open_relays(sc.n_uav, ports, relays, faults.impairment)
        if vehicles:
            await _start_autopilots(vehicles, station)
            if autopilot == "px4":
                await px4_sitl.set_parameters(len(vehicles), px4_sitl.PX4_PARAMETERS)
                gcs_links = functools.partial(px4_sitl.gcs_addresses, len(vehicles))
            else:  # ArduPlane's SERIAL1 sends from a port of its own: where it was heard from
                gcs_links = station.vehicle_addr.values
            heartbeats = asyncio.ensure_future(px4_sitl.gcs_heartbeats(endpoint, gcs_links))
        else:
            await children[0].start()
        for i, k in enumerate(order):
            if i and faults.start_gap_s > 0.0:
                await asyncio.sleep(faults.start_gap_s)
            await children[k].start()
        station.last_advance_wall_s = time.monotonic()
        if attack is not None:
            attacking = asyncio.ensure_future(attack.run(faults.hostile_seed))
        await supervise(children, station, progress, wall_timeout_s, stall_timeout_s, faults.kills,
                        vehicles, float(epoch) + sc.run.duration_s if vehicles else None)
    finally:
        for task in (attacking, heartbeats):
            if task is not None:
                task.cancel()
        await stop_all(children[1:] + vehicles if vehicles else children)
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
    record = dataclasses.replace(record_from_tlog(tlog_path, sc, float(epoch) if vehicles else None),
                                 wall_time_s=wall)
    paths = write_report(record, out)
    return {"tlog": tlog_path, **paths}


AUTOPILOT_OPTION = {"px4": "--px4", "arduplane": "--ardupilot"}
AUTOPILOT_NAME = {"px4": "PX4", "arduplane": "ArduPlane"}


def autopilot_children(autopilot: str, binary: Path | None, sc: Scenario, out: Path) -> list[Child]:
    """The user's autopilot SITL instances, one per UAV ([] for the built-in SITL)."""
    if autopilot == "px4":
        return px4_sitl.px4_children(px4_sitl.px4_binary(binary), sc, out)
    if autopilot == "arduplane":
        return arduplane_sitl.arduplane_children(arduplane_sitl.ardupilot_binary(binary), sc, out)
    return []


def _check_autopilot_run(sc: Scenario, autopilot: str, binary: Path | None, port_offset: int,
                         faults: FaultPlan, signing_key: str | None, clock: str) -> None:
    """What a run of real autopilots' SITL instances cannot do; raises SettingError."""
    option, name = AUTOPILOT_OPTION[autopilot], AUTOPILOT_NAME[autopilot]
    if binary is None:
        raise SettingError(option, f"--autopilot {autopilot} needs {option} PATH (your build's SITL binary)")
    px4_sitl.launch_points(sc)  # needs [origin]
    if port_offset:
        raise SettingError("--port-offset", f"{name}'s SITL ports are its own (14540+ for the companions)")
    if faults != FaultPlan():
        raise SettingError("--autopilot", "the fault plans need the built-in SITL")
    if signing_key is not None:
        raise SettingError("--signing-key", f"{name} SITL is not set up for signing here")
    if clock != "realtime":
        raise SettingError("--clock", f"{name} SITL flies in real time: run.clock must be \"realtime\"")
    if sc.sensor.source == "vehicle":
        raise SettingError("sensor.source", f"{name} sends no particle density (PDENS): use "
                                            "\"synthetic\" or a device")


async def _start_autopilots(vehicles: list[Child], station: GroundStation) -> None:
    """Start every autopilot instance and wait until each is heard."""
    for v in vehicles:
        await v.start()
    want = set(range(1, len(vehicles) + 1))
    try:
        async with asyncio.timeout(VEHICLE_BOOT_WAIT_S):
            while want - station.heard:
                for v in vehicles:
                    if not v.running:
                        raise v.failure(f"exited at start with status {v.proc.returncode}")
                await asyncio.sleep(0.25)
    except TimeoutError:
        raise ProcessFailed(f"vehicles {sorted(want - station.heard)} not heard within "
                            f"{VEHICLE_BOOT_WAIT_S:g} s; last lines of "
                            f"{vehicles[0].log_path}:\n{vehicles[0].tail()}") from None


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
    ap.add_argument("--autopilot", choices=AUTOPILOTS, default="sitl",
                    help="sitl: the built-in SITL (default); px4: one PX4 SITL SIH airplane per UAV "
                    "from your own PX4 build (--px4), arduplane: one ArduPlane SITL plane per UAV "
                    "from your own ArduPilot build (--ardupilot); each launched by its daemon "
                    "(--takeoff) from its start position about the scenario's [origin]")
    ap.add_argument("--px4", type=Path, metavar="PATH",
                    help="your PX4 build's SITL binary, build/px4_sitl_default/bin/px4")
    ap.add_argument("--ardupilot", type=Path, metavar="PATH",
                    help="your ArduPilot build's ArduPlane SITL binary, build/sitl/bin/arduplane "
                    "(inside its source tree: its Tools/autotest/models/plane.parm is used)")
    add_fault_arguments(ap)
    ap.add_argument("--signing-key", metavar="HEX",
                    help="MAVLink 2 signing on every link: 64 hex digits; the SITL and the daemons "
                    "sign and accept only signed input, keeping their signing state in DIR/logs/ "
                    "(scripts/handoff.py --signing-key with the same key)")
    ap.add_argument("--record-commands", action="store_true",
                    help="every daemon writes why each tick's command is what it is to "
                    "DIR/logs/commands-K.jsonl (companion --record)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    if args.duration is not None and not args.duration > 0:
        ap.error(f"--duration must be > 0, got {args.duration:g}")
    if not 0 <= args.port_offset <= 40000:
        ap.error(f"--port-offset must be within 0..40000, got {args.port_offset}")
    faults = fault_plan_from_args(ap, args)
    if args.signing_key is not None:
        try:
            if len(bytes.fromhex(args.signing_key)) != 32:
                raise ValueError
        except ValueError:
            ap.error("--signing-key must be 64 hex digits (32 bytes)")
    try:
        paths = asyncio.run(run_mission(
            args.scenario, args.out, clock=args.clock, duration_s=args.duration,
            port_offset=args.port_offset, wall_timeout_s=args.wall_timeout,
            stall_timeout_s=args.stall_timeout, quiet=args.quiet, faults=faults,
            signing_key=args.signing_key, autopilot=args.autopilot, px4=args.px4,
            ardupilot=args.ardupilot, record_commands=args.record_commands))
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
