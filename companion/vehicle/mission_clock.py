"""The swarm's one time: mission time from an agreed epoch, not from any vehicle's boot.

Every autopilot stamps its telemetry with its own `time_boot_ms`, and the vehicles of a swarm
boot at different times; the cloud's drift (Section 2.2) and the leader's trajectory need one
clock for all. The mission script gives every daemon the same epoch (`--mission-epoch`, Unix
seconds: the run's start), and each vehicle tells its Unix time beside its boot time in
SYSTEM_TIME (GPS time on a real autopilot; the built-in SITL's epoch plus its sim time). So
    mission ms = time_boot_ms - offset_ms,  offset_ms = epoch_ms - (time_unix_usec / 1000 - time_boot_ms)
learnt from the first SYSTEM_TIME with a Unix time, once per link (an autopilot's clock does not
jump under a flight; a rebooted one is a new link). Without an epoch the mission time is the
vehicle's boot time (offset 0: one vehicle, or the built-in SITL whose clock is everyone's),
which `known` at once. Until the offset is known the daemon flies nothing of the laws.
Pure: no clock of its own.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

logger = logging.getLogger(__name__)

MIN_UNIX_US = 1_000_000_000 * 1_000_000 // 1000
"""A SYSTEM_TIME Unix time below this (1970-01-12) is "no time yet" (PX4 sends 0 without GPS)."""


@dataclass
class MissionClock:
    epoch_unix_s: float | None
    """The swarm's agreed epoch, Unix seconds; None: mission time is the vehicle's boot time."""
    offset_ms: int | None = None
    """Vehicle time minus mission time, ms; None until learnt."""

    def __post_init__(self) -> None:
        if self.epoch_unix_s is None:
            self.offset_ms = 0

    @property
    def known(self) -> bool:
        return self.offset_ms is not None

    def reset(self) -> None:
        """A new link: learn the offset again (the vehicle may have rebooted)."""
        self.offset_ms = 0 if self.epoch_unix_s is None else None

    def on_system_time(self, msg: Any) -> bool:
        """A SYSTEM_TIME of the vehicle; True when it made the offset known."""
        if self.offset_ms is not None or msg.time_unix_usec < MIN_UNIX_US:
            return False
        boot_unix_ms = msg.time_unix_usec // 1000 - int(msg.time_boot_ms)
        self.offset_ms = int(round(self.epoch_unix_s * 1000.0)) - boot_unix_ms
        logger.info("mission time: the vehicle booted %.3f s after the mission epoch",
                    -self.offset_ms / 1000.0)
        return True
