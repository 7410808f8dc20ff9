"""The standard MAVLink telemetry log: per packet an 8-byte big-endian Unix timestamp in
microseconds, then the raw packet, as QGroundControl and MAVProxy write it and pymavlink's
`mavlogdump.py` / MAVExplorer read it.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import BinaryIO

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Append packets to a .tlog file; use as a context manager or call `close`."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._file: BinaryIO = self.path.open("ab")
        self.packets = 0

    def write(self, packet: bytes | bytearray, t_unix_us: int) -> None:
        """One MAVLink frame (not a whole datagram of several) stamped with `t_unix_us`."""
        self._file.write(_STAMP.pack(int(t_unix_us)) + bytes(packet))
        self.packets += 1

    def write_message(self, msg, t_unix_us: int) -> None:
        """A decoded or sent pymavlink message, by its raw frame."""
        self.write(msg.get_msgbuf(), t_unix_us)

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
