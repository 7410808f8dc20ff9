"""The vehicle link over real sockets (UDP in and out, TCP) and a pseudo-terminal (serial),
against raw pymavlink peers."""

import asyncio
import os
import tty

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.tlog import TlogWriter
from companion.link.address import Serial, Tcp, UdpIn, UdpOut
from companion.link.framing import StreamFramer
from companion.link.transports import LinkOpenError
from companion.link.vehicle_link import VehicleLink
from tests.companion.peers import RawPeer, eventually, free_udp_port, heartbeat_from_vehicle

SYSID = 3


def companion_link(address, tlog=None):
    got = []
    link = VehicleLink(address, MavCodec(SYSID, 191), got.extend, vehicle_sysid=SYSID, tlog=tlog)
    return link, got


def statustext(text: str):
    return mavlink.MAVLink_statustext_message(mavlink.MAV_SEVERITY_INFO, text.encode())


async def test_udpin_answers_the_address_the_vehicle_speaks_from():
    port = free_udp_port()
    link, got = companion_link(UdpIn("127.0.0.1", port))
    await link.open()
    vehicle = RawPeer(SYSID, 1)
    try:
        assert not link.send(statustext("before")), "nothing heard yet: nowhere to send"
        assert link.counters.unsent == 1
        vehicle.send(heartbeat_from_vehicle(), ("127.0.0.1", port))
        await eventually(lambda: got)
        assert got[0].get_type() == "HEARTBEAT" and got[0].get_srcSystem() == SYSID
        assert link.send(statustext("hello"))
        msgs = await eventually(vehicle.poll)
        assert msgs[0].text == "hello"
        assert (msgs[0].get_srcSystem(), msgs[0].get_srcComponent()) == (SYSID, 191)
    finally:
        link.close()
        vehicle.close()


async def test_udpin_hears_only_the_address_bound_at_link_up():
    port = free_udp_port()
    link, got = companion_link(UdpIn("127.0.0.1", port))
    await link.open()
    vehicle, attacker, stranger = RawPeer(SYSID, 1), RawPeer(SYSID, 1), RawPeer(255, 190)
    try:
        vehicle.send(heartbeat_from_vehicle(), ("127.0.0.1", port))
        await eventually(lambda: got)
        for _ in range(20):
            attacker.send(heartbeat_from_vehicle(), ("127.0.0.1", port))
        for _ in range(10):  # a ground station's command not routed by the vehicle
            stranger.send(mavlink.MAVLink_command_long_message(SYSID, 191, 31010, 0, 1, 0, 0, 0, 0,
                                                               0, 0), ("127.0.0.1", port))
        vehicle.send(statustext("still me"), ("127.0.0.1", port))
        await eventually(lambda: any(m.get_type() == "STATUSTEXT" for m in got))
        assert link.counters.foreign_source == 30
        assert [m.get_type() for m in got] == ["HEARTBEAT", "STATUSTEXT"], "the forged ones dropped"
        for i in range(5):
            link.send(statustext(f"reply {i}"))
        replies = await eventually(lambda: [m for m in vehicle.poll() if m.get_type() == "STATUSTEXT"])
        # loopback delivers at sendto: a reply sent to the attacker would be in its socket now
        assert len(replies) == 5 and attacker.poll() == [], "every reply to the vehicle, none to the attacker"
    finally:
        link.close()
        vehicle.close()
        attacker.close()
        stranger.close()


async def test_udpout_sends_to_its_address_and_reads_the_answers():
    vehicle = RawPeer(SYSID, 1)
    link, got = companion_link(UdpOut("127.0.0.1", vehicle.port))
    await link.open()
    try:
        link.send(statustext("out"))
        msgs = await eventually(vehicle.poll)
        assert msgs[0].text == "out"
        vehicle.send(heartbeat_from_vehicle(), vehicle.last_sender)
        await eventually(lambda: got)
        assert got[0].get_type() == "HEARTBEAT"
    finally:
        link.close()
        vehicle.close()


async def test_a_port_already_in_use_is_a_clear_open_error():
    port = free_udp_port()
    first, _ = companion_link(UdpIn("127.0.0.1", port))
    await first.open()
    second, _ = companion_link(UdpIn("127.0.0.1", port))
    try:
        with pytest.raises(LinkOpenError, match=f"cannot open udpin://127.0.0.1:{port}"):
            await second.open()
    finally:
        first.close()


async def test_tcp_link_exchanges_frames_and_reconnects_after_the_server_drops_it():
    mav = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=1)
    connections = asyncio.Queue()

    async def serve(reader, writer):
        await connections.put((reader, writer))

    server = await asyncio.start_server(serve, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    link, got = companion_link(Tcp("127.0.0.1", port))
    await link.open()
    try:
        reader, writer = await asyncio.wait_for(connections.get(), 2)
        hb = heartbeat_from_vehicle().pack(mav)
        writer.write(hb[:5])  # a frame split across segments, then noise, then two frames
        await writer.drain()
        await asyncio.sleep(0.01)
        writer.write(hb[5:] + b"\x00garbage\xfd" + hb + hb)
        await eventually(lambda: len(got) == 3)
        link.send(statustext("tcp"))
        receiver = mavlink.MAVLink(None)
        data = await asyncio.wait_for(reader.read(1000), 2)
        assert receiver.parse_buffer(data)[0].text == "tcp"

        writer.close()  # the vehicle side drops the connection: the link reopens it
        reader2, writer2 = await asyncio.wait_for(connections.get(), 3)
        await eventually(lambda: link.is_up)
        writer2.write(hb)
        await eventually(lambda: len(got) == 4)
    finally:
        link.close()
        server.close()


async def test_tcp_to_a_closed_port_is_an_open_error():
    link, _ = companion_link(Tcp("127.0.0.1", free_udp_port()))
    with pytest.raises(LinkOpenError, match="cannot connect to tcp://127.0.0.1"):
        await link.open()


async def test_serial_link_over_a_pseudo_terminal_both_ways(tmp_path):
    master, slave = os.openpty()
    tty.setraw(master)
    path = tmp_path / "link.tlog"
    link, got = companion_link(Serial(os.ttyname(slave), 921600), tlog=TlogWriter(path))
    await link.open()
    try:
        mav = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=1)
        os.write(master, b"\x55\xaa" + heartbeat_from_vehicle().pack(mav))
        await eventually(lambda: got)
        link.send(statustext("serial"))
        receiver = mavlink.MAVLink(None)
        msgs = await eventually(lambda: receiver.parse_buffer(os.read(master, 1000)))
        assert msgs[0].text == "serial"
    finally:
        link.close()
        os.close(master)
        os.close(slave)
    log = mavutil.mavlink_connection(str(path))
    kinds = [log.recv_match().get_type(), log.recv_match().get_type()]
    assert kinds == ["HEARTBEAT", "STATUSTEXT"], "the tlog records both directions, in order"


async def test_a_missing_serial_device_is_an_open_error():
    link, _ = companion_link(Serial("/dev/does-not-exist", 57600))
    with pytest.raises(LinkOpenError, match="cannot open serial:///dev/does-not-exist"):
        await link.open()


def test_framer_cuts_a_stream_into_frames_skipping_noise_and_false_starts():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    hb = heartbeat_from_vehicle().pack(mav)
    codec = MavCodec(9, 191)
    framer = StreamFramer()
    got = []

    def take(frame):
        before = codec.counters.bad_crc + codec.counters.malformed
        got.extend(codec.decode(frame))
        return codec.counters.bad_crc + codec.counters.malformed == before

    # a false start marker whose "frame" swallows the real one: rescanned byte by byte
    stream = b"\x01\x02" + b"\xfd\x05" + b"\x00" * 3 + hb + hb[:7]
    framer.feed(stream, take)
    assert len(got) == 1
    framer.feed(hb[7:], take)
    assert len(got) == 2
    assert framer.skipped_bytes >= 2
