"""Each MAVLink message class of a dialect as `MavCodec` lays it out on the wire, worked out once
per dialect: `Layout` for the unsigned MAVLink 2 decode (the struct, the CRC extra, and how the
unpacked values become the class's constructor arguments, as pymavlink's `MAVLink.decode` makes
them), `Packer` for the encode (byte for byte the generated `pack`), and `frame_crc`, pymavlink's
own CRC."""

from __future__ import annotations

import functools
import operator
import struct
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Callable


@dataclass(frozen=True)
class Layout:
    """One message class as pymavlink's `MAVLink.decode` unpacks it, worked out once: its struct,
    its CRC extra, and how the unpacked values (in wire order, arrays flat) become the class's
    constructor arguments (in field order)."""

    cls: type
    unpacker: struct.Struct
    crc_extra: bytes
    pick: Callable[[tuple], tuple]
    """Wire-ordered values -> arguments: an index per scalar or string, a slice per array."""
    arrays: tuple[int, ...]
    """Arguments that are numeric arrays (pymavlink makes them lists)."""
    strings: tuple[int, ...]
    """Arguments that are char fields (pymavlink strips their trailing NULs)."""

    @classmethod
    def of(cls, msg_cls: Any) -> "Layout":
        lengths = msg_cls.lengths
        blank = msg_cls.unpacker.unpack(bytes(msg_cls.unpacker.size))
        plan, arrays, strings = [], [], []
        for arg, k in enumerate(msg_cls.orders):
            tip, n = sum(lengths[:k]), lengths[k]
            if isinstance(blank[tip], bytes):  # a char array unpacks as one bytes value
                strings.append(arg)
                plan.append(tip)
            elif n > 1:
                arrays.append(arg)
                plan.append(slice(tip, tip + n))
            else:
                plan.append(tip)
        pick = operator.itemgetter(*plan)
        if len(plan) == 1:  # itemgetter of one index returns the item itself
            pick = lambda values, one=pick: (one(values),)  # noqa: E731
        return cls(msg_cls, msg_cls.unpacker, bytes((msg_cls.crc_extra,)), pick, tuple(arrays),
                   tuple(strings))


@dataclass(frozen=True)
class Packer:
    """One message class as its generated `pack` lays out the payload, worked out once."""

    packer: struct.Struct
    crc_extra: bytes
    id_low: int
    id_high: int
    values: Callable[[Any], tuple]
    """A message -> its fields in wire order (a char field as its raw bytes, an array whole)."""
    arrays: frozenset[int]
    """Positions in `values` of numeric arrays (packed element by element)."""

    @classmethod
    def of(cls, msg_cls: Any) -> "Packer":
        kinds = dict(zip(msg_cls.fieldnames, msg_cls.fieldtypes))  # declaration order
        names, arrays = [], []
        for k, (name, n) in enumerate(zip(msg_cls.ordered_fieldnames, msg_cls.array_lengths)):
            if kinds[name] == "char" and n > 0:  # array_lengths are in wire order
                names.append(f"_{name}_raw")
            else:
                names.append(name)
                if n > 0:
                    arrays.append(k)
        getter = operator.attrgetter(*names)
        if len(names) == 1:  # attrgetter of one name returns the value itself
            getter = lambda msg, one=getter: (one(msg),)  # noqa: E731
        return cls(msg_cls.unpacker, bytes((msg_cls.crc_extra,)), msg_cls.id & 0xFFFF,
                   msg_cls.id >> 16, getter, frozenset(arrays))


@functools.cache
def packers(dialect: ModuleType) -> dict[int, Packer]:
    return {msg_id: Packer.of(c) for msg_id, c in dialect.mavlink_map.items()}


@functools.cache
def layouts(dialect: ModuleType) -> dict[int, Layout]:
    return {msg_id: Layout.of(c) for msg_id, c in dialect.mavlink_map.items()}


def frame_crc(dialect: ModuleType) -> Callable[[bytes | bytearray, bytes], int]:
    """pymavlink's CRC-16/MCRF4XX over a frame's bytes after its start marker and then its CRC
    extra: fastcrc's mcrf4xx as pymavlink uses it when installed, else pymavlink's x25crc."""
    mcrf4xx = getattr(dialect, "mcrf4xx", None)
    if mcrf4xx is not None:
        return lambda buf, extra: mcrf4xx(extra, mcrf4xx(buf, 0xFFFF))

    def x25(buf: bytes | bytearray, extra: bytes) -> int:
        crc = dialect.x25crc(buf)
        crc.accumulate(extra)
        return crc.crc
    return x25
