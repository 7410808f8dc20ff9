"""The daemon's MAVLink 2 signing (companion.core): with a key every message in must be signed
(telemetry, commands and the bus, as an autopilot with signing required); the signing state (the
timestamp this end signs with and the newest accepted timestamp of every incoming stream) is
kept across a restart (cloudtrack.mavio.signing_store)."""

from __future__ import annotations

from cloudtrack.mavio.codec import SigningConfig, signing_timestamp
from cloudtrack.mavio.signing_store import SigningState


def signing_config(key: bytes | None, link_id: int, unix_time_s: float,
                   kept: SigningState | None) -> SigningConfig | None:
    """The signing of one link (None without a key): the timestamp starts from the larger of
    the clock (`unix_time_s`) and the kept one, and the kept streams' older frames are replays."""
    if key is None:
        return None
    start = signing_timestamp(unix_time_s)
    if kept is None:
        return SigningConfig(key, link_id=link_id, initial_timestamp=start)
    return SigningConfig(key, link_id=link_id, initial_timestamp=max(start, kept.timestamp),
                         streams=kept.streams)
