"""Connection strings, as MAVSDK and MAVProxy users already type them.

    udpin://0.0.0.0:14540        listen on a UDP port, answer whoever sends (MAVSDK `udpin://`)
    udpout://192.168.1.5:14580   send to a UDP address, read the answers on the same socket
    tcp://127.0.0.1:5760         connect to a TCP server (SITL, a telemetry radio bridge)
    serial:///dev/ttyACM0:921600 a serial port and its baud rate (default 57600)

MAVProxy's forms without the slashes (`udpin:0.0.0.0:14540`, `udpout:host:port`, `tcp:host:port`)
and MAVSDK's `udp://[host]:port` (a listening socket, the same as `udpin`) are accepted too.
`parse_address` turns a string into one of the typed addresses below or raises
`ConnectionStringError` saying what is wrong and what is expected.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

DEFAULT_BAUD = 57600
FORMS = (
    "udpin://HOST:PORT, udpout://HOST:PORT, tcp://HOST:PORT or serial://DEVICE[:BAUD] "
    "(e.g. udpin://0.0.0.0:14540, serial:///dev/ttyACM0:921600)"
)


class ConnectionStringError(ValueError):
    """A connection string that names no link this program can open."""

    def __init__(self, text: str, why: str):
        super().__init__(f"bad connection string {text!r}: {why}; expected {FORMS}")
        self.text = text
        self.why = why


@dataclass(frozen=True)
class UdpIn:
    """Listen on host:port; answers go to the address the last datagram came from."""

    host: str
    port: int

    def __str__(self) -> str:
        return f"udpin://{self.host}:{self.port}"


@dataclass(frozen=True)
class UdpOut:
    """Send to host:port from an ephemeral port; what comes back there is read."""

    host: str
    port: int

    def __str__(self) -> str:
        return f"udpout://{self.host}:{self.port}"


@dataclass(frozen=True)
class Tcp:
    """A TCP client connection to host:port."""

    host: str
    port: int

    def __str__(self) -> str:
        return f"tcp://{self.host}:{self.port}"


@dataclass(frozen=True)
class Serial:
    """A serial device at a baud rate (8N1, no flow control)."""

    device: str
    baud: int = DEFAULT_BAUD

    def __str__(self) -> str:
        return f"serial://{self.device}:{self.baud}"


LinkAddress = UdpIn | UdpOut | Tcp | Serial

_SCHEME = re.compile(r"^(?P<scheme>[a-z]+):(?://)?(?P<rest>.*)$")
_HOST_PORT = re.compile(r"^(?:\[(?P<v6>[^\]]*)\]|(?P<host>[^:\[\]]*)):(?P<port>[^:]*)$")


def parse_address(text: str) -> LinkAddress:
    """Parse a connection string; raises ConnectionStringError."""
    m = _SCHEME.match(text.strip())
    if m is None:
        raise ConnectionStringError(text, "no scheme")
    scheme, rest = m["scheme"], m["rest"]
    if scheme == "serial":
        return _serial(text, rest)
    kinds = {"udpin": UdpIn, "udp": UdpIn, "udpout": UdpOut, "tcp": Tcp}
    if scheme not in kinds:
        raise ConnectionStringError(text, f"unknown scheme {scheme!r}")
    host, port = _host_port(text, rest)
    if not host:
        if kinds[scheme] is not UdpIn:
            raise ConnectionStringError(text, f"{scheme} needs a host to connect to")
        host = "0.0.0.0"
    return kinds[scheme](host, port)


def _host_port(text: str, rest: str) -> tuple[str, int]:
    m = _HOST_PORT.match(rest)
    if m is None:
        raise ConnectionStringError(text, "expected HOST:PORT")
    return (m["v6"] if m["v6"] is not None else m["host"]), _number(text, m["port"], "port", 65535)


def _serial(text: str, rest: str) -> Serial:
    device, sep, baud = rest.rpartition(":")
    if not sep or "/" in baud:  # no baud given ("/dev/ttyUSB0")
        device, baud = rest, ""
    if not device:
        raise ConnectionStringError(text, "serial needs a device, e.g. serial:///dev/ttyACM0:921600")
    return Serial(device, _number(text, baud, "baud rate", 10_000_000) if baud else DEFAULT_BAUD)


def _number(text: str, value: str, what: str, top: int) -> int:
    if not value.isdigit() or not 1 <= int(value) <= top:
        raise ConnectionStringError(text, f"{what} must be a whole number in 1..{top}, got {value!r}")
    return int(value)
