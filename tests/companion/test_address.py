"""Connection strings: the forms MAVSDK and MAVProxy users type, and clear refusals."""

import pytest

from companion.link.address import (
    ConnectionStringError, Serial, Tcp, UdpIn, UdpOut, parse_address,
)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("udpin://0.0.0.0:14540", UdpIn("0.0.0.0", 14540)),
        ("udp://:14540", UdpIn("0.0.0.0", 14540)),  # MAVSDK's listening form
        ("udpin:127.0.0.1:14541", UdpIn("127.0.0.1", 14541)),  # MAVProxy's form
        ("udpout://192.168.1.5:14580", UdpOut("192.168.1.5", 14580)),
        ("udpout:localhost:14580", UdpOut("localhost", 14580)),
        ("tcp://127.0.0.1:5760", Tcp("127.0.0.1", 5760)),
        ("tcp://[::1]:5760", Tcp("::1", 5760)),
        ("serial:///dev/ttyACM0:921600", Serial("/dev/ttyACM0", 921600)),
        ("serial:///dev/ttyUSB0", Serial("/dev/ttyUSB0", 57600)),
        ("serial://COM3:115200", Serial("COM3", 115200)),
    ],
)
def test_accepts_the_usual_connection_strings(text, expected):
    assert parse_address(text) == expected


def test_an_address_prints_as_a_string_it_parses_back_from():
    for a in (UdpIn("0.0.0.0", 14540), UdpOut("10.0.0.2", 1), Tcp("h", 5760), Serial("/dev/x", 9600)):
        assert parse_address(str(a)) == a


@pytest.mark.parametrize(
    "text, why",
    [
        ("14540", "no scheme"),
        ("http://host:80", "unknown scheme 'http'"),
        ("udpout://:14580", "needs a host"),
        ("tcp://host", "expected HOST:PORT"),
        ("udpin://0.0.0.0:0", "port must be a whole number in 1..65535"),
        ("udpin://0.0.0.0:70000", "port must be"),
        ("udpin://0.0.0.0:abc", "port must be"),
        ("serial://", "serial needs a device"),
        ("serial:///dev/ttyACM0:fast", "baud rate must be"),
    ],
)
def test_refuses_bad_strings_saying_why_and_what_is_expected(text, why):
    with pytest.raises(ConnectionStringError, match="expected udpin://") as info:
        parse_address(text)
    assert why in str(info.value)
    assert isinstance(info.value, ValueError)
