"""`sitl --scenario FILE`: every UAV of a scenario as a MAVLink 2 vehicle on UDP.

Each vehicle behaves on the wire like a PX4 fixed-wing (MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_PX4):
it starts disarmed and already airborne, in a level loiter at its start altitude and speed (a
plane cannot hover); a companion arms it, streams SET_ATTITUDE_TARGET body rates + throttle and
switches it to OFFBOARD; without a setpoint for COM_OF_LOSS_T it fails safe into the loiter.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from cloudtrack.event_loop import runner
from cloudtrack.loop_choice import EVENT_LOOPS, EventLoopUnavailable
from cloudtrack.mavio.codec import SigningConfig, signing_timestamp
from cloudtrack.mavio.signing_store import SigningStateError, load_signing_state
from cloudtrack.mavio.dialect import mavlink as ml
from cloudtrack.mavio.units import GeoPoint
from cloudtrack.scenario import ScenarioError, load_scenario
from sitl import config as cfg
from sitl.config import OptionsError, SitlOptions, message_id, plan_ports
from sitl.guard import CONTROL_MESSAGES
from sitl.server import SitlServer

logger = logging.getLogger("sitl")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sitl", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Vehicle k (the k-th [[uav]] of the scenario) has MAVLink system id k, component 1.")
    p.add_argument("--scenario", required=True, metavar="FILE", help="scenario TOML file")
    p.add_argument("--uav", type=int, action="append", metavar="K",
                   help="run only vehicle K (repeat for several); default: all of them")
    g = p.add_argument_group("clock")
    g.add_argument("--clock", choices=("lockstep", "realtime", "free"),
                   help="lockstep: advance a tick only when every companion has answered it; "
                   "realtime: wall clock times --speedup; free: as fast as possible, waiting "
                   "for nobody (default: the scenario's run.clock)")
    g.add_argument("--speedup", type=float, metavar="X",
                   help="realtime clock: sim seconds per wall second (default: run.speedup)")
    g.add_argument("--duration", type=float, metavar="S",
                   help="stop after S seconds of sim time (default: run.duration_s; inf: never)")
    g.add_argument("--answer-timeout", type=float, default=1.0, metavar="S",
                   help="lockstep: wall seconds to wait for a companion's answer before "
                   "treating it as absent (default 1.0)")
    g.add_argument("--resend-ticks", type=float, default=3.0, metavar="N",
                   help="lockstep: send a tick's telemetry again to a companion that has not "
                   "answered it within N telemetry periods of wall time (default 3)")
    g.add_argument("--startup-timeout", type=float, default=5.0, metavar="S",
                   help="lockstep: wall seconds to wait at start for every companion's first "
                   "message (default 5.0)")
    g = p.add_argument_group("rates")
    g.add_argument("--physics-hz", type=float, default=100.0, metavar="HZ",
                   help="physics rate (default 100)")
    g.add_argument("--telemetry-hz", type=float, metavar="HZ",
                   help="companion tick: sensor, ATTITUDE_QUATERNION, LOCAL_POSITION_NED and "
                   "PDENS; must divide the physics rate (default: run.rate_hz)")
    g.add_argument("--fast-hz", type=float, default=10.0, metavar="HZ",
                   help="ATTITUDE, GLOBAL_POSITION_INT, VFR_HUD, ATTITUDE_TARGET to the "
                   "companion (default 10)")
    g.add_argument("--gcs-telemetry-hz", type=float, default=10.0, metavar="HZ",
                   help="all but the 1 Hz status messages to the ground station (default 10)")
    g.add_argument("--rate", action="append", default=[], metavar="NAME=HZ",
                   help="rate of one message on both links, e.g. ATTITUDE=25; 0 stops it")
    g = p.add_argument_group("network (vehicle k uses base + k - 1)")
    g.add_argument("--bind", default="0.0.0.0", metavar="HOST",
                   help="address the vehicles listen on (default 0.0.0.0)")
    g.add_argument("--listen-port-base", type=int, default=cfg.LISTEN_PORT_BASE, metavar="PORT",
                   help=f"companion link, local port (default {cfg.LISTEN_PORT_BASE}; 0: any)")
    g.add_argument("--companion-host", default="127.0.0.1", metavar="HOST",
                   help="host of the companions (default 127.0.0.1)")
    g.add_argument("--companion-port-base", type=int, default=cfg.COMPANION_PORT_BASE,
                   metavar="PORT", help="where companion k listens "
                   f"(default {cfg.COMPANION_PORT_BASE})")
    g.add_argument("--gcs-local-port-base", type=int, default=cfg.GCS_LOCAL_PORT_BASE,
                   metavar="PORT", help="ground-station link, local port "
                   f"(default {cfg.GCS_LOCAL_PORT_BASE}; 0: any)")
    g.add_argument("--gcs-host", default="127.0.0.1", metavar="HOST",
                   help="host of the ground station (default 127.0.0.1)")
    g.add_argument("--gcs-port", type=int, default=cfg.GCS_PORT, metavar="PORT",
                   help=f"where the ground station listens (default {cfg.GCS_PORT}; 0: only "
                   "answer those who write to the vehicle)")
    g.add_argument("--max-datagram-rate", type=float, default=20_000.0, metavar="N",
                   help="datagrams per second per link beyond which input is dropped as a flood "
                   "(default 20000)")
    g.add_argument("--flood-burst", type=float, default=2_000.0, metavar="N",
                   help="datagrams a link takes at once above that rate (default 2000)")
    g = p.add_argument_group("vehicle")
    g.add_argument("--home", default=None, metavar="LAT,LON,ALT",
                   help="geodetic position of the NED origin, degrees and metres AMSL "
                   f"(default {cfg.DEFAULT_HOME.lat_deg},{cfg.DEFAULT_HOME.lon_deg},"
                   f"{cfg.DEFAULT_HOME.alt_amsl_m:g})")
    g.add_argument("--epoch", type=float, metavar="UNIX_S",
                   help="Unix time of sim time 0 in SYSTEM_TIME (default: now); fix it for "
                   "byte-identical lockstep runs")
    g.add_argument("--signing-key", metavar="HEX",
                   help="MAVLink 2 signing: 32-byte key as 64 hex digits; sign everything and "
                   "refuse unsigned input")
    g.add_argument("--signing-state", metavar="FILE",
                   help="with --signing-key: keep the signing timestamps in FILE across "
                   "restarts, so that a restarted vehicle refuses replayed captures")
    g.add_argument("--allow-unsigned", action="store_true",
                   help="with --signing-key: accept unsigned input (badly signed is refused), "
                   "but never unsigned setpoints, commands or PARAM_SET")
    p.add_argument("--event-loop", choices=EVENT_LOOPS, default=None,
                   help="event loop (default: uvloop where it is installed, else asyncio's)")
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                   help="log threshold (default INFO); drops, mode changes and failsafes are "
                   "WARNING or INFO")
    return p


def _home(text: str | None) -> GeoPoint:
    if text is None:
        return cfg.DEFAULT_HOME
    try:
        lat, lon, alt = (float(x) for x in text.split(","))
    except ValueError:
        raise OptionsError("--home", f"expected LAT,LON,ALT, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise OptionsError("--home", f"latitude/longitude out of range: {text!r}")
    return GeoPoint(lat, lon, alt)


def _rates(items: list[str]) -> dict[int, float]:
    out = {}
    for item in items:
        name, sep, hz = item.partition("=")
        try:
            out[message_id(name)] = float(hz)
        except ValueError:
            raise OptionsError("--rate", f"expected NAME=HZ, got {item!r}") from None
        if not sep:
            raise OptionsError("--rate", f"expected NAME=HZ, got {item!r}")
    return out


def _signing(key_hex: str | None, allow_unsigned: bool, state_path: str | None,
             now_s: float) -> SigningConfig | None:
    if key_hex is None:
        if state_path is not None:
            raise OptionsError("--signing-state", "needs --signing-key")
        return None
    try:
        state = load_signing_state(state_path) if state_path is not None else None
    except SigningStateError as exc:
        raise OptionsError("--signing-state", str(exc)) from None
    try:
        key = bytes.fromhex(key_hex)
        allow = (frozenset(ml.mavlink_map) - CONTROL_MESSAGES if allow_unsigned
                 else frozenset())
        return SigningConfig(key, initial_timestamp=max(signing_timestamp(now_s),
                                                        state.timestamp if state else 0),
                             streams=state.streams if state else {},
                             allow_unsigned=allow, clock_unix_s=time.time)
    except ValueError as exc:
        raise OptionsError("--signing-key", str(exc)) from None


def options_from_args(args: argparse.Namespace, now_s: float) -> SitlOptions:
    """SitlOptions from parsed arguments; raises ScenarioError or OptionsError."""
    sc = load_scenario(args.scenario)
    ids = tuple(args.uav) if args.uav else tuple(range(1, sc.n_uav + 1))
    ports = plan_ports(ids, listen_base=args.listen_port_base, companion_host=args.companion_host,
                       companion_base=args.companion_port_base,
                       gcs_local_base=args.gcs_local_port_base, gcs_host=args.gcs_host,
                       gcs_port=args.gcs_port or None)
    return SitlOptions(
        scenario=sc, system_ids=ids, ports=ports,
        clock=args.clock or sc.run.clock,
        duration_s=sc.run.duration_s if args.duration is None else args.duration,
        speedup=sc.run.speedup if args.speedup is None else args.speedup,
        physics_hz=args.physics_hz,
        telemetry_hz=sc.run.rate_hz if args.telemetry_hz is None else args.telemetry_hz,
        fast_hz=args.fast_hz, gcs_telemetry_hz=args.gcs_telemetry_hz,
        rate_overrides_hz=_rates(args.rate), bind_host=args.bind, home=_home(args.home),
        epoch_unix_us=int(round((now_s if args.epoch is None else args.epoch) * 1e6)),
        answer_timeout_s=args.answer_timeout, startup_timeout_s=args.startup_timeout,
        resend_ticks=args.resend_ticks,
        max_datagrams_per_s=args.max_datagram_rate, flood_burst=args.flood_burst,
        signing=_signing(args.signing_key, args.allow_unsigned, args.signing_state, now_s),
        signing_state_path=Path(args.signing_state) if args.signing_state else None,
    )


async def _serve(options: SitlOptions) -> None:
    async with SitlServer(options) as server:
        await server.run()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        options = options_from_args(args, time.time())
    except (ScenarioError, OptionsError) as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 2
    try:
        run = runner(args.event_loop)
    except EventLoopUnavailable as exc:
        print(f"sitl: --event-loop: {exc}", file=sys.stderr)
        return 2
    try:
        run(_serve(options))
    except KeyboardInterrupt:
        logger.info("interrupted")
    except OSError as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
