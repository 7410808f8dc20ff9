"""A MAVLink 2 codec over pymavlink's `MAVLink` class: datagrams in, message objects out.

`MavCodec.decode(datagram)` returns the messages of one datagram and never raises on bad input:
every frame it cannot deliver is counted under its reason in `codec.counters` (a
`DropCounters`). A datagram's boundaries are frame boundaries, so after a corrupt or truncated
frame the rest of that datagram is dropped (nothing after it can be trusted to be aligned);
frames that are intact but not accepted (unknown message id, signature refused) only skip
themselves. `mis_targeted` and `flood` are counted by the codec's users (routing and the UDP
endpoint), in the same object, so one status line shows them all. Unsigned MAVLink 2 frames (on
a link without signing) the codec decodes itself, into the very message objects pymavlink's
`MAVLink.decode` makes, with the same checks and pymavlink's CRC, at half its cost
(scripts/bench_wire.py); MAVLink 1 and signed frames go through pymavlink's decode.

`MavCodec.encode(msg)` packs a pymavlink message object as MAVLink 2 from this codec's system
and component id, with its own sequence counter, signed when `SigningConfig.sign_outgoing`.
On a link without signing the codec lays out the frame itself, byte for byte pymavlink's
`pack` (the same payload struct, trailing zeros cut, CRC), at a third of its cost.
Build messages with the dialect's classes or the `codec.mav.<name>_encode(...)` helpers.

Signing timestamps follow the MAVLink spec ("Timestamp handling"): 10 us units since
2015-01-01 GMT, monotonic per link; with `SigningConfig.clock_unix_s` a signed frame is never
stamped behind the wall clock, and a new stream is accepted only when it is at most one minute
behind the receiver's own timestamp (itself never behind the wall clock), so a restarted
receiver refuses old captures. A capture younger than that minute is refused by a receiver
that restored its streams' newest timestamps (`signing_streams()`, `signing_timestamp`; saved
and loaded with `cloudtrack.mavio.signing_store`) as the spec asks of a receiver's timestamp.
"""

from __future__ import annotations

import logging
import struct
from dataclasses import dataclass, field, fields
from enum import StrEnum
from types import ModuleType
from typing import Callable, Iterable, Mapping

from cloudtrack.mavio.dialect import mavlink as _default_dialect
from cloudtrack.mavio.layouts import frame_crc, layouts, packers

STX_V1 = 0xFE
STX_V2 = 0xFD
_IFLAG_SIGNED = 0x01
_SIGNATURE_LEN = 13
_V2_OVERHEAD = 12  # 10 header + 2 CRC
_V1_OVERHEAD = 8  # 6 header + 2 CRC
_V2_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
SIGNING_EPOCH_UNIX_S = 1_420_070_400
"""2015-01-01T00:00:00Z, the zero of MAVLink 2 signing timestamps (units of 10 us)."""


class DropReason(StrEnum):
    BAD_CRC = "bad_crc"
    TRUNCATED = "truncated"
    MALFORMED = "malformed"
    UNKNOWN_MSGID = "unknown_msgid"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"
    MIS_TARGETED = "mis_targeted"
    FLOOD = "flood"
    ECHO = "echo"
    """A message that claims to come from the receiver itself (a reflection or a routing loop)."""
    FORGED = "forged"
    """A control message from someone other than the peer bound at link-up."""
    OUT_OF_RANGE = "out_of_range"
    """A value that is not finite or outside its physical bounds (never used)."""


@dataclass
class DropCounters:
    """Frames (or datagrams, for `flood` and `truncated`) dropped, per reason."""

    bad_crc: int = 0
    truncated: int = 0
    malformed: int = 0
    unknown_msgid: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    mis_targeted: int = 0
    flood: int = 0
    echo: int = 0
    forged: int = 0
    out_of_range: int = 0

    def add(self, reason: DropReason, n: int = 1) -> None:
        setattr(self, reason.value, getattr(self, reason.value) + n)

    def total(self) -> int:
        return sum(getattr(self, f.name) for f in fields(self))

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def __str__(self) -> str:
        """The non-zero reasons, e.g. "bad_crc=3 truncated=1" ("none" when nothing dropped)."""
        parts = [f"{k}={v}" for k, v in self.as_dict().items() if v]
        return " ".join(parts) if parts else "none"


def signing_timestamp(unix_time_s: float) -> int:
    """A MAVLink 2 signing timestamp (10 us since 2015-01-01) for a Unix time."""
    return max(0, int((unix_time_s - SIGNING_EPOCH_UNIX_S) * 100_000))


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 message signing of one link."""

    secret_key: bytes
    """The 32-byte shared secret."""
    link_id: int = 0
    """This end's link id (0..255), written into every signature."""
    initial_timestamp: int = 0
    """Signing timestamp to start from (see `signing_timestamp`); it only ever increases, by one
    per signed message and up to the newest accepted incoming timestamp. A fixed value makes
    signed output reproducible; entry points pass `signing_timestamp(time.time())`."""
    clock_unix_s: Callable[[], float] | None = None
    """The wall clock (Unix seconds), e.g. `time.time`: the timestamp never falls behind it, so
    that a receiver started later accepts this sender and refuses stale captures. None: the
    timestamp only counts (reproducible output, for tests)."""
    streams: Mapping[tuple[int, int, int], int] = field(default_factory=dict)
    """Newest accepted timestamp per incoming stream (link id, system id, component id), as a
    receiver saved it before a restart: older frames of those streams are replays."""
    sign_outgoing: bool = True
    require_signed: bool = True
    """Refuse unsigned incoming messages (`unsigned`), except the ids in `allow_unsigned`.
    A badly signed message is refused (`bad_signature`) either way."""
    allow_unsigned: frozenset[int] = field(default_factory=frozenset)

    def __post_init__(self) -> None:
        if len(self.secret_key) != 32:
            raise ValueError(f"MAVLink 2 signing needs a 32-byte key, got {len(self.secret_key)}")
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"signing link id must be 0..255, got {self.link_id}")


class MavCodec:
    """Encode and decode MAVLink 2 for one (system id, component id)."""

    def __init__(self, system_id: int, component_id: int, *, dialect: ModuleType = _default_dialect,
                 signing: SigningConfig | None = None, counters: DropCounters | None = None):
        """`counters`: share one DropCounters between codecs (several links of one vehicle)."""
        self.dialect = dialect
        self.mav = dialect.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        """The pymavlink MAVLink object; its `<name>_encode(...)` methods build messages."""
        self.counters = counters if counters is not None else DropCounters()
        self.signing = signing
        self._frame_signed = False
        self._error = dialect.MAVError
        self._unknown_type = dialect.MAVLink_unknown
        self._layouts = layouts(dialect)
        self._packers = packers(dialect)
        self._crc = frame_crc(dialect)
        self._header = dialect.MAVLink_header
        self._lean = signing is None and not dialect.MAVLINK_IGNORE_CRC
        """Unsigned MAVLink 2 frames take `_decode_lean`; everything else pymavlink's decode."""
        if signing is not None:
            # pymavlink logs every frame it refuses for its signature at INFO ("old timestamp"
            # for each one a link reordered); this codec counts them (`bad_signature`) instead
            logging.getLogger(dialect.__name__).setLevel(logging.WARNING)
            s = self.mav.signing
            s.secret_key = signing.secret_key
            s.link_id = signing.link_id
            s.timestamp = max([signing.initial_timestamp, *signing.streams.values()])
            s.stream_timestamps = dict(signing.streams)
            s.sign_outgoing = signing.sign_outgoing
            s.allow_unsigned_callback = self._allow_unsigned

    @property
    def system_id(self) -> int:
        return self.mav.srcSystem

    @property
    def component_id(self) -> int:
        return self.mav.srcComponent

    def signing_streams(self) -> dict[tuple[int, int, int], int]:
        """Newest accepted timestamp per incoming stream (to save across a restart)."""
        return dict(self.mav.signing.stream_timestamps)

    @property
    def signing_timestamp(self) -> int:
        """The timestamp the next signed frame goes out with (to save across a restart)."""
        return self.mav.signing.timestamp

    def _follow_clock(self) -> None:
        clock = self.signing.clock_unix_s if self.signing is not None else None
        if clock is not None:
            s = self.mav.signing
            s.timestamp = max(s.timestamp, signing_timestamp(clock()))

    def _allow_unsigned(self, _mav: object, msg_id: int) -> bool:
        # pymavlink asks this for unsigned frames and for frames whose signature failed; a bad
        # signature is never excused.
        assert self.signing is not None
        if self._frame_signed:
            return False
        return not self.signing.require_signed or msg_id in self.signing.allow_unsigned

    # ----------------------------------------------------------------------------- decode

    def decode(self, datagram: bytes | bytearray | memoryview) -> list:
        """The messages in one datagram, in order; what cannot be delivered is counted."""
        data = bytes(datagram)
        n = len(data)
        out = []
        i = 0
        while i < n:
            stx = data[i]
            if stx == STX_V2:
                if n - i < _V2_OVERHEAD:
                    self.counters.add(DropReason.TRUNCATED)
                    break
                incompat = data[i + 2]
                if incompat & ~_IFLAG_SIGNED:
                    self.counters.add(DropReason.MALFORMED)
                    break
                signed = bool(incompat & _IFLAG_SIGNED)
                size = _V2_OVERHEAD + data[i + 1] + (_SIGNATURE_LEN if signed else 0)
            elif stx == STX_V1:
                if n - i < _V1_OVERHEAD:
                    self.counters.add(DropReason.TRUNCATED)
                    break
                signed = False
                size = _V1_OVERHEAD + data[i + 1]
            else:
                self.counters.add(DropReason.MALFORMED)
                break
            if i + size > n:
                self.counters.add(DropReason.TRUNCATED)
                break
            frame = bytearray(data[i:i + size])
            i += size
            if self._lean and stx == STX_V2 and not signed:
                reason = self._decode_lean(frame, out)
            else:
                reason = self._decode_frame(frame, signed, out)
            if reason is not None:
                self.counters.add(reason)
                if reason in (DropReason.BAD_CRC, DropReason.MALFORMED):
                    break
        return out

    def _decode_lean(self, frame: bytearray, out: list) -> DropReason | None:
        """An unsigned MAVLink 2 frame decoded as pymavlink's `MAVLink.decode` does it (the same
        checks in the same order, the same message object), without its per-field generic work."""
        _, mlen, incompat, compat, seq, sysid, compid, id_low, id_high = _V2_HEADER.unpack_from(frame)
        msg_id = id_low | id_high << 16
        layout = self._layouts.get(msg_id)
        if layout is None:
            return DropReason.UNKNOWN_MSGID
        crc = frame[-2] | frame[-1] << 8
        if self._crc(frame[1:-2], layout.crc_extra) != crc:
            return DropReason.BAD_CRC
        unpacker = layout.unpacker
        missing = unpacker.size - mlen  # a MAVLink 2 sender cuts the payload's trailing zeros
        values = (unpacker.unpack(frame[10:-2] + bytes(missing)) if missing > 0
                  else unpacker.unpack_from(frame, 10))
        args = layout.pick(values)
        if layout.arrays or layout.strings:
            args = list(args)
            for k in layout.arrays:
                args[k] = list(args[k])
            for k in layout.strings:
                args[k] = args[k].rstrip(b"\x00")
        msg = layout.cls(*args)
        msg._msgbuf = frame
        msg._payload = frame[6:-2]  # pymavlink's own offset, kept so that messages compare equal
        msg._crc = crc
        msg._header = self._header(msg_id, incompat, compat, mlen, seq, sysid, compid)
        out.append(msg)
        return None

    def _decode_frame(self, frame: bytearray, signed: bool, out: list) -> DropReason | None:
        self._frame_signed = signed
        if signed:
            self._follow_clock()  # a new stream may be one minute behind the wall clock at most
        # pymavlink records a stream's signing timestamp before it checks the signature; a
        # forged frame must not advance it (else it could lock the genuine sender out)
        stream = (frame[-13], frame[5], frame[6]) if signed and self.signing else None
        stamps = self.mav.signing.stream_timestamps
        before = stamps.get(stream) if stream else None
        try:
            msg = self.mav.decode(frame)
        except self._error as exc:
            text = str(exc)
            if "CRC" in text:
                return DropReason.BAD_CRC
            if "signature" in text:
                if stream is not None:
                    if before is None:
                        stamps.pop(stream, None)
                    else:
                        stamps[stream] = before
                return DropReason.BAD_SIGNATURE if signed else DropReason.UNSIGNED
            return DropReason.MALFORMED
        except (struct.error, ValueError, IndexError, TypeError, UnicodeDecodeError):
            return DropReason.MALFORMED
        if isinstance(msg, self._unknown_type):
            return DropReason.UNKNOWN_MSGID
        out.append(msg)
        return None

    # ----------------------------------------------------------------------------- encode

    def encode(self, msg) -> bytes:
        """One message as a MAVLink 2 frame from this codec's ids (advances the sequence)."""
        mav = self.mav
        if self._lean:
            buf = self._encode_lean(msg)
        else:
            self._follow_clock()
            buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    def _encode_lean(self, msg) -> bytes:
        """An unsigned MAVLink 2 frame, byte for byte pymavlink's `msg.pack(mav)` (the payload's
        trailing zeros cut, CRC-16/MCRF4XX with the CRC extra) and the same `_header`, `_payload`,
        `_msgbuf` and `_crc` left on the message, without its generic per-frame work."""
        msg_id = msg.get_msgId()  # not msg.id: some messages have a field of that name
        p = self._packers[msg_id]
        values = p.values(msg)
        if p.arrays:
            flat = []
            for k, v in enumerate(values):
                if k in p.arrays:
                    flat.extend(v)
                else:
                    flat.append(v)
            values = flat
        payload = p.packer.pack(*values)
        payload = payload.rstrip(b"\x00") or payload[:1]
        mav = self.mav
        mlen, seq, sysid, compid = len(payload), mav.seq, mav.srcSystem, mav.srcComponent
        frame = _V2_HEADER.pack(STX_V2, mlen, 0, 0, seq, sysid, compid, p.id_low, p.id_high) + payload
        crc = self._crc(frame[1:], p.crc_extra)
        frame += _CRC.pack(crc)
        msg._header = self._header(msg_id, 0, 0, mlen, seq, sysid, compid)
        msg._payload = payload
        msg._msgbuf = bytearray(frame)
        msg._crc = crc
        return frame

    def encode_all(self, msgs: Iterable) -> bytes:
        """Several messages back to back, to travel in one datagram."""
        return b"".join(self.encode(m) for m in msgs)


def target_of(msg) -> tuple[int, int] | None:
    """(target_system, target_component) of a message, None when it has no target (broadcast
    by nature, like HEARTBEAT). A message with only target_system has component 0."""
    system = getattr(msg, "target_system", None)
    if system is None:
        return None
    return int(system), int(getattr(msg, "target_component", 0))
