"""What a SITL run is: the scenario, which vehicles, their ports, the clock and the rates.

`SitlOptions` is built once (by `sitl.cli` from the command line, or by a test) and checked
here; an option the SITL cannot run raises `OptionsError` naming it. Ports follow PX4's
multi-vehicle SITL (DESIGN.md "The wire"): vehicle k's companion link listens on
14580 + k - 1 and sends to its companion on 14540 + k - 1; its ground-station link listens on
18570 + k - 1 and sends to 14550 (and answers whoever else writes to it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from cloudtrack.errors import SettingError
from cloudtrack.mavio.codec import SigningConfig
from cloudtrack.mavio.dialect import mavlink as ml
from cloudtrack.mavio.units import GeoPoint
from cloudtrack import wire
from cloudtrack.scenario import Scenario
from sitl.telemetry import BUILDERS

LISTEN_PORT_BASE = wire.VEHICLE_PORT_BASE
COMPANION_PORT_BASE = wire.COMPANION_PORT_BASE
GCS_LOCAL_PORT_BASE = wire.VEHICLE_GCS_PORT_BASE
GCS_PORT = wire.GCS_PORT
DEFAULT_HOME = GeoPoint(47.397742, 8.545594, 488.0)
"""PX4 SITL's default home (Zurich)."""

Address = tuple[str, int]


class OptionsError(SettingError):
    """An option the SITL cannot run with; `option` names it."""

    @property
    def option(self) -> str:
        return self.key


@dataclass(frozen=True)
class VehiclePorts:
    listen: int
    """Local UDP port of the companion link (0: any free port)."""
    companion: Address
    """Where the companion listens."""
    gcs_local: int
    """Local UDP port of the ground-station link (0: any free port)."""
    gcs: Address | None
    """Where the ground station listens; None: no ground-station link."""


def plan_ports(system_ids: tuple[int, ...], *, listen_base: int = LISTEN_PORT_BASE,
               companion_host: str = "127.0.0.1", companion_base: int = COMPANION_PORT_BASE,
               gcs_local_base: int = GCS_LOCAL_PORT_BASE, gcs_host: str = "127.0.0.1",
               gcs_port: int | None = GCS_PORT) -> dict[int, VehiclePorts]:
    """Ports of each vehicle from the bases, vehicle k at base + k - 1."""
    return {
        k: VehiclePorts(
            listen=listen_base + k - 1 if listen_base else 0,
            companion=(companion_host, companion_base + k - 1),
            gcs_local=gcs_local_base + k - 1 if gcs_local_base else 0,
            gcs=(gcs_host, gcs_port) if gcs_port else None,
        )
        for k in system_ids
    }


def message_id(name: str) -> int:
    """The id of a message this vehicle can send, by name (e.g. "ATTITUDE")."""
    msg_id = getattr(ml, f"MAVLINK_MSG_ID_{name.upper()}", None)
    if msg_id not in BUILDERS:
        known = ", ".join(sorted(ml.mavlink_map[m].msgname for m in BUILDERS))
        raise OptionsError("--rate", f"{name!r} is not a message this vehicle sends ({known})")
    return msg_id


@dataclass(frozen=True)
class SitlOptions:
    scenario: Scenario
    system_ids: tuple[int, ...]
    """Which vehicles of the scenario run here (system id k = the k-th [[uav]])."""
    ports: dict[int, VehiclePorts]
    clock: str
    """"lockstep", "realtime" or "free" (as fast as possible, waiting for nobody)."""
    duration_s: float
    """Sim time at which the run ends (inf: never)."""
    speedup: float = 1.0
    """Real-time clock: sim seconds per wall second."""
    physics_hz: float = 100.0
    telemetry_hz: float = 50.0
    """Companion tick: sensor reading, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, PDENS."""
    fast_hz: float = 10.0
    """ATTITUDE, GLOBAL_POSITION_INT, VFR_HUD, ATTITUDE_TARGET on the companion link."""
    gcs_telemetry_hz: float = 10.0
    """Everything but the 1 Hz status on the ground-station link."""
    rate_overrides_hz: dict[int, float] = field(default_factory=dict)
    """Message id -> rate on both links (0: not streamed)."""
    bind_host: str = "0.0.0.0"
    home: GeoPoint = DEFAULT_HOME
    epoch_unix_us: int = 0
    """Unix time of sim time 0 in SYSTEM_TIME."""
    answer_timeout_s: float = 1.0
    """Lockstep: wall time to wait for a companion's answer before marking it absent."""
    startup_timeout_s: float = 5.0
    """Lockstep: wall time to wait at start for companions to send their first message."""
    resend_ticks: float = 3.0
    """Lockstep: a tick not answered within this many telemetry periods of wall time goes out
    again (so a lost datagram costs 60 ms at 50 Hz, not answer_timeout_s); a companion answers
    within a fraction of a period when nothing is lost (DESIGN.md: 0.16 ms median)."""
    max_datagrams_per_s: float = 20_000.0
    """Per link; beyond it datagrams are dropped as `flood`."""
    flood_burst: float = 2_000.0
    """Datagrams a link takes at once above `max_datagrams_per_s` (token bucket depth)."""
    signing: SigningConfig | None = None
    signing_state_path: Path | None = None
    """With signing: where the signing timestamps are kept across restarts (saved every
    SIGNING_SAVE_PERIOD_S of wall time and at the end; `cloudtrack.mavio.signing_store`)."""

    def __post_init__(self) -> None:
        n = self.scenario.n_uav
        if not self.system_ids or any(not 1 <= k <= n for k in self.system_ids):
            raise OptionsError("--uav", f"must name vehicles 1..{n} of the scenario, got "
                               f"{list(self.system_ids)}")
        if len(set(self.system_ids)) != len(self.system_ids):
            raise OptionsError("--uav", "names a vehicle twice")
        if set(self.ports) != set(self.system_ids):
            raise OptionsError("ports", "need one VehiclePorts per vehicle")
        if self.clock not in ("lockstep", "realtime", "free"):
            raise OptionsError("--clock", f"must be lockstep, realtime or free, got {self.clock!r}")
        for name in ("speedup", "physics_hz", "telemetry_hz", "fast_hz", "gcs_telemetry_hz",
                     "answer_timeout_s", "startup_timeout_s", "resend_ticks",
                     "max_datagrams_per_s", "flood_burst"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise OptionsError(f"--{name.replace('_', '-')}", f"must be > 0, got {value}")
        if not self.duration_s > 0:
            raise OptionsError("--duration", f"must be > 0, got {self.duration_s}")
        ratio = self.physics_hz / self.telemetry_hz
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise OptionsError("--telemetry-hz", f"{self.telemetry_hz:g} Hz must divide the "
                               f"physics rate {self.physics_hz:g} Hz a whole number of times")
        for msg_id, hz in self.rate_overrides_hz.items():
            if msg_id not in BUILDERS or not (math.isfinite(hz) and hz >= 0):
                raise OptionsError("--rate", f"bad rate {hz} for message {msg_id}")

    @property
    def dt_us(self) -> int:
        """Physics step, integer microseconds."""
        return int(round(1e6 / self.physics_hz))

    @property
    def tick_steps(self) -> int:
        """Physics steps per telemetry tick."""
        return int(round(self.physics_hz / self.telemetry_hz))

    @property
    def tick_us(self) -> int:
        return self.tick_steps * self.dt_us

    @property
    def resend_after_s(self) -> float:
        """Lockstep: wall time after which an unanswered tick goes out again."""
        return self.resend_ticks * self.tick_us * 1e-6

    @property
    def duration_us(self) -> float:
        return self.duration_s * 1e6
