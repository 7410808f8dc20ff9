"""A Sensirion SPS30 stand-in on a pseudo-terminal: a test tool that answers the SHDLC protocol
the sensor speaks on its UART with a density it is given (the cloud at the vehicle).

SHDLC (SPS30 datasheet, section 5): a frame is 0x7E, then the content byte-stuffed (0x7E, 0x7D,
0x11, 0x13 sent as 0x7D and the byte XOR 0x20), then 0x7E. The master's content is address,
command, length, data, checksum; the slave's is address, command, state, length, data,
checksum; the checksum is the inverted low byte of the sum of the content before it.
`Sps30Protocol.feed(data)` takes bytes from the master and returns the answer bytes, pure; it
answers start (0x00, float format only) / stop (0x01) measurement, read measured values (0x03:
ten big-endian floats, mass concentrations PM1..PM10, number concentrations PM0.5..PM10,
typical size; an empty frame when no new measurement was made since the last read), device
information (0xD0), version (0xD1), status register (0xD2), reset (0xD3), sleep / wake-up
(0x10 / 0x11), fan cleaning (0x56) and its interval (0x80); anything else with state 0x02
(unknown command). A new measurement is made every PERIOD_S of the caller's clock (`now_s`).
The density goes out as the number concentration of PM10 (its unit the scenario's), the
smaller size bins and mass concentrations in fixed ratios of it.

`PtySps30` runs it on the master side of `os.openpty()` in a thread; the driver opens
`port_path`, the slave's name.
"""

from __future__ import annotations

import os
import select
import struct
import threading
import time
from typing import Callable

START = 0x7E
ESCAPE = 0x7D
ESCAPED = (0x7E, 0x7D, 0x11, 0x13)
PERIOD_S = 1.0
STATE_OK = 0x00
STATE_UNKNOWN_COMMAND = 0x02
STATE_NOT_ALLOWED = 0x43
"""The command is not allowed in the current state (e.g. start while measuring)."""
NC_FRACTIONS = (0.70, 0.85, 0.95, 0.99, 1.0)
"""NC0.5, NC1.0, NC2.5, NC4.0, NC10 as fractions of the PM10 count (cumulative bins)."""
MC_PER_NC = 0.35
"""ug/m^3 of PM10 mass per particle/cm^3 (any fixed ratio: the daemon reads the counts)."""
TYPICAL_SIZE_UM = 0.6


def checksum(content: bytes) -> int:
    return ~sum(content) & 0xFF


def stuff(content: bytes) -> bytes:
    out = bytearray([START])
    for b in content:
        out += bytes([ESCAPE, b ^ 0x20]) if b in ESCAPED else bytes([b])
    out.append(START)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    out, esc = bytearray(), False
    for b in body:
        if esc:
            out.append(b ^ 0x20)
            esc = False
        elif b == ESCAPE:
            esc = True
        else:
            out.append(b)
    return bytes(out)


class Sps30Protocol:
    def __init__(self, density: Callable[[], float], now_s: Callable[[], float] = time.monotonic):
        self.density = density
        self.now_s = now_s
        self.measuring = False
        self.frames = 0
        self.bad_frames = 0
        self._buf = bytearray()
        self._next_s = 0.0
        self._fresh: tuple[float, ...] | None = None

    def feed(self, data: bytes) -> bytes:
        """Bytes from the master; the answers to every complete frame in them."""
        self._buf += data
        out = bytearray()
        while True:
            try:
                start = self._buf.index(START)
                end = self._buf.index(START, start + 1)
            except ValueError:
                return bytes(out)
            body = bytes(self._buf[start + 1:end])
            del self._buf[:end + 1]
            if not body:  # two start bytes in a row: the second one opens a frame
                self._buf[:0] = bytes([START])
                continue
            out += self._answer(unstuff(body))

    def _answer(self, content: bytes) -> bytes:
        if len(content) < 4 or content[2] != len(content) - 4 or checksum(content[:-1]) != content[-1]:
            self.bad_frames += 1
            return b""
        self.frames += 1
        addr, cmd, data = content[0], content[1], content[3:-1]
        state, payload = self._command(cmd, data)
        reply = bytes([addr, cmd, state, len(payload)]) + payload
        return stuff(reply + bytes([checksum(reply)]))

    def _measure(self) -> None:
        now = self.now_s()
        if self.measuring and now >= self._next_s:
            nc10 = float(self.density())
            ncs = tuple(f * nc10 for f in NC_FRACTIONS)
            mcs = tuple(MC_PER_NC * n for n in ncs[1:])
            self._fresh = mcs + ncs + (TYPICAL_SIZE_UM,)
            self._next_s = now + PERIOD_S

    def _command(self, cmd: int, data: bytes) -> tuple[int, bytes]:
        if cmd == 0x00:  # start measurement: subcommand 0x01, format 0x03 (float)
            if self.measuring or data != bytes([0x01, 0x03]):
                return STATE_NOT_ALLOWED, b""
            self.measuring, self._next_s, self._fresh = True, self.now_s() + PERIOD_S, None
            return STATE_OK, b""
        if cmd == 0x01:
            self.measuring, self._fresh = False, None
            return STATE_OK, b""
        if cmd == 0x03:
            self._measure()
            fresh, self._fresh = self._fresh, None
            return STATE_OK, b"" if fresh is None else struct.pack(">10f", *fresh)
        if cmd == 0xD0:
            text = {0x00: b"00080000", 0x03: b"CLOUDTRACKEMULATOR"}.get(data[:1] and data[0], b"")
            return STATE_OK, text + b"\x00"
        if cmd == 0xD1:
            return STATE_OK, bytes([2, 2, 0, 7, 0, 2, 0])
        if cmd == 0xD2:
            return STATE_OK, bytes(5)
        if cmd in (0xD3, 0x10, 0x11, 0x56):
            if cmd == 0xD3:
                self.measuring, self._fresh = False, None
            return STATE_OK, b""
        if cmd == 0x80:
            return STATE_OK, struct.pack(">I", 604800) if len(data) == 1 else b""
        return STATE_UNKNOWN_COMMAND, b""


class PtySps30:
    """The protocol on a pseudo-terminal, served by a thread until `close`."""

    def __init__(self, protocol: Sps30Protocol):
        import tty

        self.protocol = protocol
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port_path = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="sps30-emulator", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(self._master, 1024)
            except OSError:
                return
            reply = self.protocol.feed(data)
            if reply:
                os.write(self._master, reply)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        os.close(self._master)
        os.close(self._slave)
