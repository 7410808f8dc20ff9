"""The daemon's configuration: what `companion --scenario FILE --uav K` and a config file say.

A config file is TOML with the long option names as keys (dashes or underscores), e.g.

    scenario = "scripts/scenarios/paper.toml"
    uav = 2
    vehicle = "udpin://0.0.0.0:14541"
    bus_bind = "0.0.0.0:14601"
    bus_peer = ["10.0.0.1:14600", "10.0.0.3:14602"]
    arm = true

Options given on the command line override the file. Everything is checked here, once, into a
frozen `DaemonConfig`; a value the daemon cannot use raises `ConfigError` naming the option.
"""

from __future__ import annotations

import hashlib
import ipaddress
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cloudtrack.errors import SettingError
from cloudtrack.loop_choice import EVENT_LOOPS, EventLoopUnavailable, checked_event_loop, default_event_loop
from cloudtrack.scenario import Scenario, SensorConfig, load_scenario
from cloudtrack.schema import ScenarioError, key_of
from cloudtrack.wire import BUS_PORT_BASE, COMPANION_PORT_BASE
from companion.control.encoders import ENCODER_OF_AIRFRAME, ENCODERS
from companion.link.address import LinkAddress, parse_address



class ConfigError(SettingError):
    """A configuration the daemon cannot run; `option` names the option at fault."""

    @property
    def option(self) -> str:
        return self.key


@dataclass(frozen=True)
class HostPort:
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.host}:{self.port}"


@dataclass(frozen=True)
class BusConfig:
    """Where the swarm bus listens and where it sends (DESIGN.md, "Swarm bus")."""

    bind: HostPort
    """Local address of the bus socket."""
    peers: tuple[HostPort, ...]
    """Unicast destinations of every message this daemon puts on the bus."""
    group: HostPort | None = None
    """A multicast group to send to (and join) in addition to the peers."""

    @property
    def targets(self) -> tuple[tuple[str, int], ...]:
        """Where every bus datagram goes: each peer, then the group."""
        return tuple((p.host, p.port) for p in self.peers + ((self.group,) if self.group else ()))


@dataclass(frozen=True)
class DaemonConfig:
    scenario: Scenario
    uav: int
    """This UAV's system id k (1..N, scenario order)."""
    vehicle: LinkAddress
    """The link to this UAV's autopilot."""
    bus: BusConfig
    arm: bool = False
    """Arm the vehicle before switching to offboard (else wait for someone else to arm it)."""
    tlog_path: Path | None = None
    """Record every message of the vehicle link (both ways) as a tlog."""
    record_path: Path | None = None
    """Write each tick's command record (companion.command_record) here, one JSON line a tick."""
    signing_key: bytes | None = None
    """MAVLink 2 signing key (32 bytes): sign what is sent, require everything heard signed."""
    signing_state_path: Path | None = None
    """Where the signing state is kept across restarts (needs signing_key)."""
    vehicle_wait_s: float = 10.0
    """Wall time to wait for the vehicle's first heartbeat at start-up before giving up."""
    link_timeout_s: float = 3.0
    """Wall time without any message from the vehicle after which its link counts as lost."""
    neighbour_timeout_s: float = 1.0
    """Sim time after which a neighbour's state is stale (see companion.swarm.neighbours)."""
    leader_timeout_s: float = 1.0
    """Sim time without the group's leader-node broadcast after which the next node takes over."""
    event_loop: str = field(default_factory=default_event_loop)
    """"asyncio" (the standard loop) or "uvloop"; uvloop where it is installed."""
    encoder: str = "paper"
    force_encoder: bool = False
    """Fly the paper encoder on a real fixed-wing all the same (companion.core refuses it)."""
    sensor: str = "vehicle"
    """Where the particle density comes from ([sensor] source; companion.sensor.sources)."""
    takeoff: bool = False
    """Launch the vehicle: arm it and send MAV_CMD_NAV_TAKEOFF, take it once airborne
    (companion.vehicle.launch); else wait for someone else to launch it."""
    mission_epoch_unix_s: float | None = None
    """The swarm's agreed epoch of mission time, Unix seconds (companion.vehicle.mission_clock);
    None: the vehicle's boot time is mission time."""
    """How Eq. (34)'s command becomes body rates (companion.vehicle.flavour): "paper" for the
    SITL's paper airframe, "coordinated" for a plane that banks to turn (a real PX4 plane, the
    SITL's banked airframe). Default: "coordinated" when the scenario's [vehicle] airframe is
    "banked", else "paper"."""


def read_config_file(path: str | Path) -> dict[str, Any]:
    """A config file's keys, with dashes turned into underscores; raises ConfigError."""
    try:
        with Path(path).open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError("--config", f"no such file {str(path)!r}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("--config", f"{path} is not valid TOML: {exc}") from None
    return {k.replace("-", "_"): v for k, v in data.items()}


def build_config(options: dict[str, Any]) -> DaemonConfig:
    """Check the merged options (config file overridden by the command line) into a config.

    Keys are the CLI's long option names with underscores; missing optional keys take the
    defaults of DaemonConfig. Raises ConfigError, or ScenarioError for a bad scenario.
    """
    known = {"scenario", "uav", "vehicle", "bus_bind", "bus_peer", "bus_group", "arm", "tlog",
             "signing_key", "signing_state", "vehicle_wait", "link_timeout", "neighbour_timeout",
             "leader_timeout", "event_loop", "encoder", "log_level", "sensor", "mission_epoch",
             "force_encoder", "takeoff", "record"}
    for key in options:
        if key not in known:
            raise ConfigError(key, "unknown option")
    if options.get("scenario") is None:
        raise ConfigError("--scenario", "required (the scenario file of the run)")
    scenario = load_scenario(options["scenario"])
    uav = options.get("uav")
    if isinstance(uav, bool) or not isinstance(uav, int) or not 1 <= uav <= scenario.n_uav:
        raise ConfigError("--uav", f"must be a UAV of the scenario, 1..{scenario.n_uav}; got {uav!r}")
    vehicle_text = options.get("vehicle") or f"udpin://0.0.0.0:{COMPANION_PORT_BASE + uav - 1}"
    try:
        vehicle = parse_address(vehicle_text)
    except ValueError as exc:
        raise ConfigError("--vehicle", str(exc)) from None
    d = DaemonConfig
    tlog = options.get("tlog")
    record = options.get("record")
    signing_key = _signing_key(options.get("signing_key"))
    signing_state = options.get("signing_state")
    if signing_state and signing_key is None:
        raise ConfigError("--signing-state", "needs --signing-key (it keeps that key's timestamps)")
    return DaemonConfig(
        scenario=scenario,
        uav=uav,
        vehicle=vehicle,
        bus=_bus(options, uav, scenario.n_uav),
        arm=bool(options.get("arm") or False),
        tlog_path=Path(tlog) if tlog else None,
        record_path=Path(record) if record else None,
        signing_key=signing_key,
        signing_state_path=Path(signing_state) if signing_state else None,
        vehicle_wait_s=_positive(options, "vehicle_wait", d.vehicle_wait_s),
        link_timeout_s=_positive(options, "link_timeout", d.link_timeout_s),
        neighbour_timeout_s=_positive(options, "neighbour_timeout", d.neighbour_timeout_s),
        leader_timeout_s=_positive(options, "leader_timeout", d.leader_timeout_s),
        event_loop=_event_loop(options, default_event_loop()),
        encoder=_choice(options, "encoder", ENCODERS, ENCODER_OF_AIRFRAME[scenario.vehicle.airframe]),
        force_encoder=bool(options.get("force_encoder") or False),
        sensor=_sensor(options.get("sensor"), scenario),
        mission_epoch_unix_s=_epoch(options.get("mission_epoch")),
        takeoff=bool(options.get("takeoff") or False),
    )


def _sensor(text: Any, scenario: Scenario) -> str:
    """--sensor, checked by the scenario's own [sensor] source key; default the scenario's."""
    if text is None or text == "":
        source = scenario.sensor.source
    else:
        try:
            source = key_of(SensorConfig, "source").value("--sensor", text)
        except ScenarioError as exc:
            raise ConfigError("--sensor", exc.why) from None
    if ":" in source and scenario.run.clock != "realtime":
        raise ConfigError("--sensor", f"{source} measures on the wall clock: it needs run.clock = "
                                      f"\"realtime\", not {scenario.run.clock!r}")
    return source


def _epoch(v: Any) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 1e11:
        raise ConfigError("--mission-epoch", f"must be Unix seconds >= 0, got {v!r}")
    return float(v)


def parse_host_port(option: str, text: str) -> HostPort:
    """"host:port" (IPv4 or a name) into a HostPort; raises ConfigError."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ConfigError(option, f"expected HOST:PORT with a port in 1..65535, got {text!r}")
    return HostPort(host, int(port))


def _bus(options: dict[str, Any], uav: int, n_uav: int) -> BusConfig:
    bind_text = options.get("bus_bind") or f"0.0.0.0:{BUS_PORT_BASE + uav - 1}"
    bind = parse_host_port("--bus-bind", bind_text)
    peer_texts = options.get("bus_peer")
    if peer_texts is None and options.get("bus_group"):
        peers = ()  # the group reaches everyone
    elif peer_texts is None:
        peers = tuple(
            HostPort("127.0.0.1", BUS_PORT_BASE + j - 1) for j in range(1, n_uav + 1) if j != uav
        )
    else:
        if isinstance(peer_texts, str) or not isinstance(peer_texts, (list, tuple)):
            raise ConfigError("--bus-peer", f"must be a list of HOST:PORT, got {peer_texts!r}")
        peers = tuple(parse_host_port("--bus-peer", p) for p in peer_texts)
    group = None
    if options.get("bus_group"):
        group = parse_host_port("--bus-group", options["bus_group"])
        try:
            is_multicast = ipaddress.IPv4Address(group.host).is_multicast
        except ValueError:
            is_multicast = False
        if not is_multicast:
            raise ConfigError("--bus-group", f"{group.host} is not an IPv4 multicast address")
    return BusConfig(bind=bind, peers=peers, group=group)


def _signing_key(text: Any) -> bytes | None:
    """64 hex digits are the key itself; any other text is a passphrase hashed with SHA-256
    (MAVProxy's `signing setup` convention)."""
    if text is None or text == "":
        return None
    if not isinstance(text, str):
        raise ConfigError("--signing-key", "must be 64 hex digits or a passphrase")
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    return key if len(key) == 32 else hashlib.sha256(text.encode()).digest()


def _positive(options: dict[str, Any], key: str, default: float) -> float:
    v = options.get(key)
    if v is None:
        return default
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
        raise ConfigError("--" + key.replace("_", "-"), f"must be a number > 0, got {v!r}")
    return float(v)


def _event_loop(options: dict[str, Any], default: str) -> str:
    loop = _choice(options, "event_loop", EVENT_LOOPS, default)
    try:
        return checked_event_loop(loop)
    except EventLoopUnavailable as exc:
        raise ConfigError("--event-loop", str(exc)) from None


def _choice(options: dict[str, Any], key: str, choices: tuple[str, ...], default: str) -> str:
    v = options.get(key) or default
    if v not in choices:
        raise ConfigError("--" + key.replace("_", "-"), f"must be one of {', '.join(choices)}")
    return v
