"""Raw pymavlink peers for the companion's tests: a vehicle or ground station on a plain socket,
with no help from the project's MAVLink code."""

from __future__ import annotations

import asyncio
import socket

from pymavlink.dialects.v20 import common as mavlink


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class RawPeer:
    """A pymavlink MAVLink 2 endpoint on a UDP socket bound to 127.0.0.1."""

    def __init__(self, system_id: int = 1, component_id: int = 1, port: int = 0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.port = self.sock.getsockname()[1]
        self.last_sender = None

    def send(self, msg, addr) -> None:
        self.sock.sendto(msg.pack(self.mav), addr)
        self.mav.seq = (self.mav.seq + 1) & 0xFF

    def poll(self) -> list:
        """Every message waiting in the socket now."""
        out = []
        while True:
            try:
                data, self.last_sender = self.sock.recvfrom(4096)
            except BlockingIOError:
                return out
            out.extend(self.mav.parse_buffer(data) or [])

    def close(self) -> None:
        self.sock.close()


def heartbeat_from_vehicle():
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_STANDBY, 3)


async def eventually(condition, timeout_s: float = 2.0):
    """Await until `condition()` is truthy (letting the event loop run); returns its value."""
    async with asyncio.timeout(timeout_s):
        while not (value := condition()):
            await asyncio.sleep(0.001)
    return value
