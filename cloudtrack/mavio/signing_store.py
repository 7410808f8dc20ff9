"""MAVLink 2 signing state kept across restarts, as the spec's "Timestamp handling" asks.

    state = load_signing_state(path)              # None when there is no file yet
    config = SigningConfig(key, initial_timestamp=state.timestamp, streams=state.streams, ...)
    save_signing_state(path, SigningState.of(codec))   # now and then, and at shutdown

The spec: store the timestamp regularly (at least every minute), start from the larger of the
stored one and the clock. Stored with it here, the newest accepted timestamp of each incoming
stream, so that a restarted receiver refuses a capture replayed within the minute that the
spec's new-stream rule lets through. The file is JSON, written atomically (a crash leaves the
old one); it holds no key.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from cloudtrack.errors import SettingError
from cloudtrack.mavio.codec import MavCodec

_MAX_TIMESTAMP = (1 << 48) - 1


class SigningStateError(SettingError):
    """A signing-state file that cannot be read back (`path` names it)."""

    def __init__(self, path: Path, why: str):
        super().__init__(str(path), why)
        self.path = path


@dataclass(frozen=True)
class SigningState:
    timestamp: int
    """The timestamp this end signs with next (never below what it has accepted)."""
    streams: Mapping[tuple[int, int, int], int] = field(default_factory=dict)
    """(link id, system id, component id) -> newest accepted timestamp."""

    @classmethod
    def of(cls, codec: MavCodec) -> "SigningState":
        return cls(codec.signing_timestamp, codec.signing_streams())

    def merged(self, other: "SigningState") -> "SigningState":
        """The newer of two states per field (several codecs saved into one file)."""
        streams = dict(self.streams)
        for k, t in other.streams.items():
            streams[k] = max(t, streams.get(k, 0))
        return SigningState(max(self.timestamp, other.timestamp), streams)


def save_signing_state(path: Path | str, state: SigningState) -> None:
    path = Path(path)
    data = {"timestamp": state.timestamp,
            "streams": [[*k, t] for k, t in sorted(state.streams.items())]}
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data))
    os.replace(tmp, path)


def load_signing_state(path: Path | str) -> SigningState | None:
    """The saved state, None when the file does not exist; SigningStateError when it is not a
    state this module wrote."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise SigningStateError(path, f"unreadable ({exc})") from None
    try:
        timestamp = _stamp(data["timestamp"])
        streams = {}
        for link_id, sysid, compid, t in data["streams"]:
            if not all(isinstance(v, int) and 0 <= v <= 255 for v in (link_id, sysid, compid)):
                raise ValueError(f"bad stream id {[link_id, sysid, compid]}")
            streams[link_id, sysid, compid] = _stamp(t)
    except (KeyError, TypeError, ValueError) as exc:
        raise SigningStateError(path, f"not a signing state ({exc})") from None
    return SigningState(timestamp, streams)


def _stamp(value: object) -> int:
    if not isinstance(value, int) or not 0 <= value <= _MAX_TIMESTAMP:
        raise ValueError(f"bad timestamp {value!r}")
    return value
