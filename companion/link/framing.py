"""MAVLink frames out of a byte stream (TCP, serial), for a codec that decodes whole frames.

A datagram link hands the codec one datagram at a time; a stream has no boundaries, so
`StreamFramer.feed(data, take)` cuts it into candidate frames by their headers (MAVLink 1 or 2,
signed or not), hands each to `take(frame) -> bool` (the codec: False when the frame is corrupt)
and keeps an incomplete tail for the next call. What is not a frame (line noise, a partial
frame after a reconnect, a false start marker inside a corrupt frame) is skipped byte by byte
until the next start marker and counted in `skipped_bytes`. A false start marker whose length
byte promises a long frame holds the stream until that many bytes have arrived (at most 280),
as any MAVLink parser does. Pure: bytes in, frames out.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

STX_V1 = 0xFE
STX_V2 = 0xFD
_V2_OVERHEAD = 12
_V1_OVERHEAD = 8
_SIGNATURE_LEN = 13
_IFLAG_SIGNED = 0x01
MAX_BUFFER_BYTES = 65536
"""An incomplete frame never needs more than 280 bytes; beyond this the buffer is reset."""


@dataclass
class StreamFramer:
    skipped_bytes: int = 0
    _buf: bytearray = field(default_factory=bytearray)

    def feed(self, data: bytes, take: Callable[[bytes], bool]) -> int:
        """Hand every complete candidate frame the stream now holds to `take`, in order;
        returns how many it took."""
        buf = self._buf
        buf += data
        taken = 0
        i = 0
        n = len(buf)
        while i < n:
            stx = buf[i]
            if stx == STX_V2:
                if n - i < 3:
                    break
                if buf[i + 2] & ~_IFLAG_SIGNED:  # no MAVLink 2 frame has other incompat flags
                    i += 1
                    self.skipped_bytes += 1
                    continue
                size = _V2_OVERHEAD + buf[i + 1] + (_SIGNATURE_LEN if buf[i + 2] & _IFLAG_SIGNED else 0)
            elif stx == STX_V1:
                if n - i < 2:
                    break
                size = _V1_OVERHEAD + buf[i + 1]
            else:
                i += 1
                self.skipped_bytes += 1
                continue
            if n - i < size:
                break
            if take(bytes(buf[i:i + size])):
                taken += 1
                i += size
            else:  # not a frame after all: its start marker was noise
                i += 1
                self.skipped_bytes += 1
        del buf[:i]
        if len(buf) > MAX_BUFFER_BYTES:
            self.skipped_bytes += len(buf)
            buf.clear()
        return taken
