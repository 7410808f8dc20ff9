"""What can go wrong in a run, on purpose: `run_mission.py`'s "a bad radio link and failures".

    plan = FaultPlan(impairment=LinkImpairment(0.2, 0.05, 0.01), start_order=(3, 2, 1),
                     start_gap_s=0.5, kills=(Kill(2, 120.0),), hostile_rate_hz=200.0)

- `impairment`: a seeded `LossProxy` in every link (in front of each daemon's vehicle port,
  each bus port and the ground station's port, listening on the run's ports +
  RELAY_PORT_SHIFT): each loses `loss` of the datagrams each way and delays the others;
- `start_order`, `start_gap_s`: the daemons' order of start and the wall time between them;
- `kills`: SIGKILL a daemon once the sim time reaches a time (a companion that crashes);
- `hostile_rate_hz`: an attacker floods every port (ground.run.hostile).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from cloudtrack.errors import SettingError
from cloudtrack.wire import Ports
from ground.run.loss_proxy import LossProxy

RELAY_PORT_SHIFT = 1000
"""An impaired run's relays listen on the run's ports + this."""
MAX_HOSTILE_RATE_HZ = 100_000.0


@dataclass(frozen=True)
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


@dataclass(frozen=True)
class Kill:
    """SIGKILL UAV `uav`'s daemon once the sim time reaches `at_s`."""
    uav: int
    at_s: float


@dataclass(frozen=True)
class FaultPlan:
    impairment: LinkImpairment | None = None
    start_order: tuple[int, ...] | None = None
    """UAV ids in the order their daemons start (None: 1..N)."""
    start_gap_s: float = 0.0
    kills: tuple[Kill, ...] = ()
    hostile_rate_hz: float = 0.0
    hostile_seed: int = 1

    def order(self, n_uav: int) -> tuple[int, ...]:
        """The start order for a swarm of n_uav; raises SettingError when the plan's start
        order or kills do not fit it."""
        uavs = tuple(range(1, n_uav + 1))
        order = self.start_order if self.start_order is not None else uavs
        if sorted(order) != list(uavs):
            raise SettingError("--start-order", f"{','.join(map(str, order))} is not an order of "
                                                f"the scenario's UAVs 1..{n_uav}")
        for kill in self.kills:
            if kill.uav not in uavs:
                raise SettingError("--kill", f"cannot kill UAV {kill.uav}: the scenario has UAVs "
                                             f"1..{n_uav}")
        return order

    def relay_ports(self, ports: Ports) -> Ports | None:
        """Where the relays listen (None without an impairment)."""
        return None if self.impairment is None else Ports(ports.offset + RELAY_PORT_SHIFT)


async def open_relays(n_uav: int, ports: Ports, relays: Ports,
                      impairment: LinkImpairment) -> list[LossProxy]:
    """One relay in front of every daemon's vehicle port and bus port and the ground station."""
    out: list[LossProxy] = []

    async def relay(listen: int, target: int) -> None:
        out.append(await LossProxy.open(
            ("127.0.0.1", target), to_target=impairment.loss, to_client=impairment.loss,
            delay_s=impairment.delay_s, jitter_s=impairment.jitter_s,
            seed=impairment.seed * 1000 + len(out), listen=("127.0.0.1", listen)))

    try:
        for k in range(1, n_uav + 1):
            await relay(relays.companion(k), ports.companion(k))
            await relay(relays.bus(k), ports.bus(k))
        await relay(relays.gcs, ports.gcs)
    except OSError:
        for r in out:
            r.close()
        raise
    return out


def add_fault_arguments(ap: argparse.ArgumentParser) -> None:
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


def fault_plan_from_args(ap: argparse.ArgumentParser, args: argparse.Namespace) -> FaultPlan:
    """The plan the arguments ask for; `ap.error` (exit 2) on a bad one."""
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
    if not args.start_gap >= 0.0:
        ap.error(f"--start-gap must be >= 0, got {args.start_gap:g}")
    if not 0.0 <= args.hostile <= MAX_HOSTILE_RATE_HZ:
        ap.error(f"--hostile must be within 0..{MAX_HOSTILE_RATE_HZ:g} datagrams/s, got "
                 f"{args.hostile:g}")
    kills = []
    for text in args.kill:
        uav, _, at = text.partition("@")
        try:
            kills.append(Kill(int(uav), float(at)))
        except ValueError:
            ap.error(f"--kill must be K@T (a UAV id and a sim time in s), got {text!r}")
    return FaultPlan(impairment, order, args.start_gap, tuple(kills), args.hostile,
                     args.hostile_seed)
