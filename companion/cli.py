"""`companion --scenario FILE --uav K`: the daemon of UAV K (DESIGN.md; `companion --help`).

Every option can also come from a TOML config file (`--config FILE`, keys = the long option
names); the command line overrides the file. Exit status: 0 after a clean stop (SIGINT or
SIGTERM: the vehicle is put in hold first), 2 for a configuration the daemon cannot run (a bad
option, connection string or scenario), 3 when the vehicle never answered, 4 when a link or the
swarm bus cannot be opened. Errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import gc
import logging
import sys

from cloudtrack.event_loop import runner
from cloudtrack.loop_choice import EVENT_LOOPS
from cloudtrack.mavio.signing_store import SigningStateError
from cloudtrack.scenario import ScenarioError
from companion.config import ConfigError, build_config, read_config_file
from companion.control.encoders import ENCODERS
from companion.core import VehicleUnreachable
from companion.daemon import Daemon
from companion.link.address import FORMS
from companion.link.transports import LinkOpenError
from companion.swarm.bus import BusOpenError

EXIT_CONFIG = 2
EXIT_NO_VEHICLE = 3
EXIT_LINK = 4


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="companion",
        description="The companion daemon of one UAV: reads its vehicle's telemetry and particle "
                    "sensor over MAVLink, flies the paper's guidance, formation and collision-"
                    "avoidance laws with the other UAVs over the swarm bus, and streams body-rate "
                    "and throttle setpoints to the autopilot (PX4 OFFBOARD).",
        epilog="Exit status: 0 clean stop, 2 bad configuration, 3 vehicle unreachable, "
               "4 link or bus cannot be opened.")
    p.add_argument("--config", metavar="FILE",
                   help="TOML file with any of these options (long names as keys); the command "
                        "line overrides it")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML file of the run (required)")
    p.add_argument("--uav", metavar="K", type=int,
                   help="this UAV's system id, 1..N in the scenario's order (required)")
    p.add_argument("--vehicle", metavar="URL",
                   help=f"link to the autopilot: {FORMS}; default udpin://0.0.0.0:14540+K-1")
    p.add_argument("--arm", action="store_true", default=None,
                   help="arm the vehicle before switching it to offboard (default: wait for it "
                        "to be armed)")
    p.add_argument("--tlog", metavar="FILE", help="record every message of the vehicle link, both "
                                                  "ways, as a tlog")
    p.add_argument("--record", metavar="FILE",
                   help="write why each tick's command is what it is (Eq. 40, the roundabout, the "
                        "safety filter, Eq. 34's [Vdot, q, r], V, gamma), one JSON line a tick")
    p.add_argument("--signing-key", metavar="KEY",
                   help="MAVLink 2 signing: 64 hex digits, or a passphrase (SHA-256 of it, as "
                        "MAVProxy); signs what is sent, requires everything heard (telemetry, "
                        "commands, bus) signed")
    p.add_argument("--signing-state", metavar="FILE",
                   help="keep the signing timestamps in FILE across restarts (read at start, "
                        "written every 10 s, after each command and at the end), so that a "
                        "restarted daemon refuses a replayed capture; needs --signing-key")
    bus = p.add_argument_group("swarm bus (MAVLink 2 over UDP)")
    bus.add_argument("--bus-bind", metavar="HOST:PORT",
                     help="local address of the bus socket (default 0.0.0.0:14600+K-1)")
    bus.add_argument("--bus-peer", metavar="HOST:PORT", action="append",
                     help="send the bus to this address (repeat for every peer; default "
                          "127.0.0.1:14600+J-1 for every other UAV J of the scenario, none with "
                          "--bus-group)")
    bus.add_argument("--bus-group", metavar="GROUP:PORT",
                     help="also send to and listen on this IPv4 multicast group (e.g. "
                          "239.255.77.1:14600; every daemon then binds that port)")
    t = p.add_argument_group("timeouts")
    t.add_argument("--vehicle-wait", metavar="S", type=float,
                   help="wall seconds to wait for the vehicle's first heartbeat (default 10)")
    t.add_argument("--link-timeout", metavar="S", type=float,
                   help="wall seconds of silence after which the vehicle link is lost (default 3)")
    t.add_argument("--neighbour-timeout", metavar="S", type=float,
                   help="sim seconds after which a neighbour's state is stale (default 1)")
    t.add_argument("--leader-timeout", metavar="S", type=float,
                   help="sim seconds of silence of a group's leader node before the next member "
                        "takes over (default 1)")
    p.add_argument("--encoder", choices=ENCODERS,
                   help="how the laws' velocity-frame rates become body rates: 'paper' (the "
                        "paper's kinematic model: body = velocity frame, turns with yaw rate "
                        "alone) or 'coordinated' (banks into a coordinated turn; a real PX4 "
                        "plane needs this). Default: coordinated when the scenario's [vehicle] "
                        "airframe is banked, else paper")
    p.add_argument("--takeoff", action="store_true", default=None,
                   help="launch the vehicle: arm it, MAV_CMD_NAV_TAKEOFF to its scenario start "
                        "altitude, and take it into offboard once airborne (above [launch] "
                        "min_height and v_min). Default: wait for it to be airborne")
    p.add_argument("--force-encoder", action="store_true", default=None,
                   help="fly --encoder paper on a real fixed-wing (refused otherwise: it skids)")
    p.add_argument("--sensor", metavar="SOURCE",
                   help="where the particle density comes from: 'vehicle' (its NAMED_VALUE_FLOAT "
                        "PDENS), 'synthetic' (the scenario's cloud at the vehicle, through its "
                        "noise model), 'sps30:PORT' (a Sensirion SPS30 on a serial port). "
                        "Default: the scenario's [sensor] source")
    p.add_argument("--mission-epoch", metavar="UNIX_S", type=float,
                   help="the swarm's agreed start of mission time, Unix seconds (give every "
                        "daemon of a swarm the same; each vehicle's SYSTEM_TIME maps its boot "
                        "time onto it). Default: the vehicle's boot time is mission time")
    p.add_argument("--event-loop", choices=EVENT_LOOPS,
                   help="event loop (default: uvloop where it is installed, else asyncio's)")
    p.add_argument("--log-level", choices=("DEBUG", "INFO", "WARNING", "ERROR"), default=None,
                   help="default INFO")
    return p


def _configure_logging(level: str, uav: int) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(
        f"%(asctime)s uav {uav} %(levelname)s %(name)s: %(message)s"))
    logging.basicConfig(level=level, handlers=[handler], force=True)


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = vars(p.parse_args(argv))
    config_file = args.pop("config")
    try:
        options = read_config_file(config_file) if config_file else {}
        options.update({k: v for k, v in args.items() if v is not None})
        level = options.pop("log_level", None) or "INFO"
        config = build_config(options)
    except (ConfigError, ScenarioError) as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    _configure_logging(level, config.uav)
    try:
        daemon = Daemon(config)
    except SigningStateError as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    gc.freeze()  # what start-up made (modules, the dialect's classes) is never collected: short ticks
    try:
        runner(config.event_loop)(daemon.run())
    except (VehicleUnreachable, LinkOpenError, BusOpenError) as exc:
        print(f"companion: error: {exc}", file=sys.stderr)
        return EXIT_NO_VEHICLE if isinstance(exc, VehicleUnreachable) else EXIT_LINK
    return 0


if __name__ == "__main__":
    sys.exit(main())
