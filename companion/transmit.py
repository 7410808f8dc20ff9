"""What the pure core (companion.core) hands its shell to send or keep: a datagram for the
vehicle link, one for a peer of the swarm bus, the signing state to store, a line of the
command record (--record)."""

from __future__ import annotations

from dataclasses import dataclass

from cloudtrack.mavio.signing_store import SigningState

Address = tuple[str, int]


@dataclass(frozen=True, slots=True)
class ToVehicle:
    """One datagram (one write on a stream) for the vehicle link, as its frames (a tlog
    records them one by one)."""
    frames: tuple[bytes, ...]


@dataclass(frozen=True, slots=True)
class ToBus:
    """One datagram for one peer (or the group) of the swarm bus."""
    data: bytes
    peer: Address


@dataclass(frozen=True, slots=True)
class KeepSigningState:
    """The signing state to store (the shell writes it to the daemon's signing-state file)."""
    state: SigningState


@dataclass(frozen=True, slots=True)
class ToRecord:
    """One line of the command record (companion.command_record), for the --record file."""
    line: str


Transmit = ToVehicle | ToBus | KeepSigningState | ToRecord
