"""cloudtrack.mavio.codec: datagrams in, messages out, every drop counted under its reason,
MAVLink 2 signing."""

from __future__ import annotations

import struct
import types

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as ml

from cloudtrack.mavio.codec import (
    DropCounters, DropReason, MavCodec, SigningConfig, target_of,
)
from cloudtrack.mavio.dialects import load
from cloudtrack.mavio.layouts import frame_crc
from cloudtrack.mavio.signing_store import (SigningState, SigningStateError, load_signing_state,
                                            save_signing_state)

KEY = bytes(range(32))


def _frames(codec: MavCodec) -> list[bytes]:
    m = codec.mav
    return [codec.encode(m.heartbeat_encode(1, 12, 0, 0, 3)),
            codec.encode(m.attitude_encode(1234, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03)),
            codec.encode(m.named_value_float_encode(1234, b"PDENS", 42.5))]


def test_several_frames_in_one_datagram_come_out_in_order_with_their_values():
    tx, rx = MavCodec(1, 1), MavCodec(255, 190)
    msgs = rx.decode(b"".join(_frames(tx)))
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "ATTITUDE", "NAMED_VALUE_FLOAT"]
    assert msgs[1].pitch == pytest.approx(-0.2) and msgs[2].name == "PDENS"
    assert [m.get_seq() for m in msgs] == [0, 1, 2]
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in msgs} == {(1, 1)}
    assert rx.counters.total() == 0


def _v2_frame(msg_id: int, payload: bytes, incompat: int = 0) -> bytes:
    head = struct.pack("<BBBBBBB", 0xFD, len(payload), incompat, 0, 0, 1, 1)
    return head + msg_id.to_bytes(3, "little") + payload + b"\x00\x00"


@pytest.mark.parametrize("datagram, reason", [
    (lambda f: f[:5] + bytes([f[5] ^ 0xFF]) + f[6:], DropReason.BAD_CRC),
    (lambda f: f[:-3], DropReason.TRUNCATED),
    (lambda f: f[:7], DropReason.TRUNCATED),
    (lambda f: b"\x00garbage" + f, DropReason.MALFORMED),
    (lambda f: _v2_frame(0xF0F0F0, b"abc"), DropReason.UNKNOWN_MSGID),
    (lambda f: _v2_frame(0, b"abc", incompat=0x02), DropReason.MALFORMED),
])
def test_a_bad_datagram_is_dropped_and_counted_under_its_reason(datagram, reason):
    rx = MavCodec(255, 190)
    frame = MavCodec(1, 1).encode(MavCodec(1, 1).mav.attitude_encode(1, 0, 0, 0, 0, 0, 0))
    assert rx.decode(datagram(frame)) == []
    assert rx.counters.as_dict() == {**DropCounters().as_dict(), reason.value: 1}


def test_frames_before_a_corrupt_one_are_kept_and_the_rest_of_the_datagram_dropped():
    tx, rx = MavCodec(1, 1), MavCodec(255, 190)
    a, b, c = _frames(tx)
    b = b[:12] + bytes([b[12] ^ 1]) + b[13:]
    assert [m.get_type() for m in rx.decode(a + b + c)] == ["HEARTBEAT"]
    assert rx.counters.bad_crc == 1 and rx.counters.total() == 1


def test_an_unknown_message_skips_only_itself():
    tx, rx = MavCodec(1, 1), MavCodec(255, 190)
    a, _, c = _frames(tx)
    msgs = rx.decode(a + _v2_frame(0xF0F0F0, b"xyz") + c)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "NAMED_VALUE_FLOAT"]
    assert rx.counters.unknown_msgid == 1


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_arbitrary_bytes_never_raise_and_are_counted_when_not_delivered(data):
    rx = MavCodec(255, 190)
    msgs = rx.decode(data)
    assert all(hasattr(m, "get_msgId") for m in msgs)
    if data and not msgs:
        assert rx.counters.total() >= 1


def _state(msg) -> str:
    """Everything a decoded message carries, header included, as text (so that NaN == NaN)."""
    return repr((type(msg), {**vars(msg), "_header": vars(msg.get_header())}))


def _valid_v2_frame(dialect, msg_id: int, payload: bytes, seq: int, compat: int) -> bytes:
    head = struct.pack("<BBBBBBB", 0xFD, len(payload), 0, compat, seq, 7, 191)
    body = head[1:] + msg_id.to_bytes(3, "little") + payload
    crc = dialect.x25crc(body)
    crc.accumulate(bytes([dialect.mavlink_map[msg_id].crc_extra]))
    return b"\xfd" + body + struct.pack("<H", crc.crc)


def test_an_unsigned_frame_decodes_to_the_very_message_pymavlink_makes_of_it():
    """For every message of the dialect, payloads full, cut short (MAVLink 2 drops trailing
    zeros), longer than known (a newer sender's extensions) and all zero."""
    dialect = load()
    rng = np.random.default_rng(7)
    for msg_id, cls in dialect.mavlink_map.items():
        size = cls.unpacker.size
        full = rng.integers(0, 256, min(size + 5, 255), dtype=np.uint8).tobytes()
        for payload in (full[:size], full[:int(rng.integers(0, size))], full, bytes(size)):
            frame = _valid_v2_frame(dialect, msg_id, payload, int(rng.integers(256)), 1)
            rx = MavCodec(1, 1, dialect=dialect)
            [got] = rx.decode(frame)
            assert _state(got) == _state(dialect.MAVLink(None).decode(bytearray(frame))), cls.msgname
            assert rx.counters.total() == 0


def test_an_unsigned_message_encodes_to_the_very_frame_pymavlink_packs_of_it():
    """For every message of the dialect (decoded from a full, a cut short and an all-zero
    payload): the same bytes as pymavlink's `pack`, the same state left on the message, and the
    sequence advanced once."""
    dialect = load()
    rng = np.random.default_rng(11)
    tx, packer = MavCodec(7, 191, dialect=dialect), dialect.MAVLink(None, srcSystem=7, srcComponent=191)
    for msg_id, cls in dialect.mavlink_map.items():
        size = cls.unpacker.size
        full = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
        for payload in (full, full[:int(rng.integers(0, size))], bytes(size)):
            frame = _valid_v2_frame(dialect, msg_id, payload, 0, 1)
            msg = dialect.MAVLink(None).decode(bytearray(frame))
            packer.seq = seq = tx.mav.seq
            got = tx.encode(msg)
            state = _state(msg)
            assert got == msg.pack(packer), cls.msgname
            assert state == _state(msg), cls.msgname
            assert tx.mav.seq == (seq + 1) & 0xFF


def test_a_signed_frame_to_a_codec_without_a_key_decodes_as_pymavlink_decodes_it():
    tx = MavCodec(1, 1, signing=SigningConfig(KEY, link_id=3, initial_timestamp=1000))
    frame = tx.encode(tx.mav.named_value_float_encode(1234, b"PDENS", 42.5))
    [got] = MavCodec(255, 190).decode(frame)
    assert _state(got) == _state(ml.MAVLink(None).decode(bytearray(frame)))


def test_the_frame_crc_without_fastcrc_is_pymavlinks_own_x25crc():
    frame = MavCodec(1, 1).encode(ml.MAVLink_attitude_message(1234, 0.1, -0.2, 0.3, 0.01, 0.02, 0.03))
    extra = bytes([ml.MAVLink_attitude_message.crc_extra])
    without = types.SimpleNamespace(x25crc=ml._x25crc_slow)
    assert frame_crc(without)(frame[1:-2], extra) == frame_crc(ml)(frame[1:-2], extra) == \
        struct.unpack("<H", frame[-2:])[0]


def test_signed_frames_are_accepted_and_unsigned_tampered_or_replayed_ones_refused():
    tx = MavCodec(1, 1, signing=SigningConfig(KEY, link_id=3, initial_timestamp=1000))
    rx = MavCodec(255, 190, signing=SigningConfig(KEY))
    signed = tx.encode(tx.mav.heartbeat_encode(1, 12, 0, 0, 3))
    [msg] = rx.decode(signed)
    assert msg.get_signed() and msg.get_link_id() == 3
    assert rx.decode(MavCodec(1, 1).encode(MavCodec(1, 1).mav.heartbeat_encode(1, 12, 0, 0, 3))) == []
    assert rx.counters.unsigned == 1
    later = tx.encode(tx.mav.heartbeat_encode(1, 12, 0, 0, 3))
    tampered = later[:-1] + bytes([later[-1] ^ 1])
    assert rx.decode(tampered) == []
    assert rx.decode(signed) == []  # replayed: its timestamp is not newer than the last one
    assert rx.counters.bad_signature == 2
    assert len(rx.decode(later)) == 1


def test_unsigned_input_can_be_allowed_but_a_bad_signature_never_is():
    rx = MavCodec(255, 190, signing=SigningConfig(KEY, require_signed=False))
    plain = MavCodec(1, 1)
    assert len(rx.decode(plain.encode(plain.mav.heartbeat_encode(1, 12, 0, 0, 3)))) == 1
    other = MavCodec(1, 1, signing=SigningConfig(bytes(32)))
    assert rx.decode(other.encode(other.mav.heartbeat_encode(1, 12, 0, 0, 3))) == []
    assert rx.counters.bad_signature == 1


def test_signing_needs_a_32_byte_key():
    with pytest.raises(ValueError, match="32-byte"):
        SigningConfig(b"short")


def test_sequence_numbers_wrap_and_target_of_reads_the_target_fields():
    tx = MavCodec(7, 191)
    for _ in range(256):
        tx.encode(tx.mav.heartbeat_encode(18, 8, 0, 0, 0))
    [msg] = MavCodec(1, 1).decode(tx.encode(tx.mav.command_long_encode(
        1, 0, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)))
    assert msg.get_seq() == 0
    assert target_of(msg) == (1, 0)
    assert target_of(ml.MAVLink_heartbeat_message(1, 12, 0, 0, 3, 3)) is None
    assert target_of(ml.MAVLink_param_request_list_message(4, 1)) == (4, 1)


def test_drop_counters_print_the_reasons_that_happened():
    c = DropCounters()
    assert str(c) == "none"
    c.add(DropReason.BAD_CRC, 3)
    c.add(DropReason.FLOOD)
    assert str(c) == "bad_crc=3 flood=1" and c.total() == 4


class _Clock:
    """A wall clock the test sets (Unix seconds)."""

    def __init__(self, t_s: float):
        self.t_s = t_s

    def __call__(self) -> float:
        return self.t_s


def test_signing_timestamps_are_10_us_since_2015_and_never_behind_the_wall_clock():
    clock = _Clock(1_700_000_000.0)
    tx = MavCodec(1, 191, signing=SigningConfig(KEY, clock_unix_s=clock))
    first = tx.encode(tx.mav.heartbeat_encode(18, 8, 0, 0, 0))
    clock.t_s += 30.0  # half a minute later, after only one more message
    second = tx.encode(tx.mav.heartbeat_encode(18, 8, 0, 0, 0))
    stamps = [int.from_bytes(f[-12:-6], "little") for f in (first, second)]
    assert stamps[0] == (1_700_000_000 - 1_420_070_400) * 100_000
    assert stamps[1] == stamps[0] + 30 * 100_000  # the clock, not stamps[0] + 1


def test_a_capture_replayed_25_s_later_to_a_restarted_receiver_is_refused(tmp_path):
    # Given a sender and a receiver on the wall clock; the receiver saves its signing state
    clock = _Clock(1_700_000_000.0)
    tx = MavCodec(255, 190, signing=SigningConfig(KEY, clock_unix_s=clock))
    rx = MavCodec(1, 191, signing=SigningConfig(KEY, clock_unix_s=clock))
    capture = [tx.encode(tx.mav.command_long_encode(1, 191, 31010, i, 2, 0, 0, 0, 0, 0, 0))
               for i in range(3)]
    assert all(len(rx.decode(f)) == 1 for f in capture)
    path = tmp_path / "signing.json"
    save_signing_state(path, SigningState.of(rx))
    # When the receiver restarts 25 s later and the capture is replayed to it
    clock.t_s += 25.0
    state = load_signing_state(path)
    restarted = MavCodec(1, 191, signing=SigningConfig(
        KEY, initial_timestamp=state.timestamp, streams=state.streams, clock_unix_s=clock))
    # Then every frame of it is refused, and the live sender is still heard
    assert [restarted.decode(f) for f in capture] == [[], [], []]
    assert restarted.counters.bad_signature == 3
    assert len(restarted.decode(tx.encode(tx.mav.heartbeat_encode(6, 8, 0, 0, 0)))) == 1


def test_a_new_stream_more_than_a_minute_behind_the_receivers_clock_is_refused():
    clock = _Clock(1_700_000_000.0)
    tx = MavCodec(255, 190, signing=SigningConfig(KEY, clock_unix_s=clock))
    old = tx.encode(tx.mav.heartbeat_encode(6, 8, 0, 0, 0))
    clock.t_s += 61.0  # a receiver that knows nothing of the stream, started a minute later
    rx = MavCodec(1, 191, signing=SigningConfig(KEY, clock_unix_s=clock))
    assert rx.decode(old) == [] and rx.counters.bad_signature == 1


def test_a_signing_state_file_that_is_not_one_is_refused_by_name(tmp_path):
    path = tmp_path / "signing.json"
    assert load_signing_state(path) is None
    path.write_text('{"timestamp": -4, "streams": []}')
    with pytest.raises(SigningStateError, match="signing.json.*bad timestamp"):
        load_signing_state(path)
