"""The daemon in this process against a raw pymavlink vehicle on 127.0.0.1: what it says on the
wire as a companion computer, the lockstep answer, the real-time split of a tick, bad input,
signing."""

import asyncio
import contextlib
import os
import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.mavio import px4
from cloudtrack.mavio.codec import MavCodec, signing_timestamp
from cloudtrack.mavio.dialects import load
from cloudtrack.wire import HANDOFF_COMMAND
from companion.config import build_config
from companion.daemon import Daemon
from companion.swarm.wire import BusDecoder
from tests.companion.peers import RawPeer, eventually, free_udp_port

SCENARIO = "tests/companion/scenarios/single.toml"
VEHICLE_PARAMS = {"FW_AIRSPD_MIN": 10.0, "FW_AIRSPD_MAX": 25.0, "CT_OMEGA_MAX": 0.7,
                  "CT_THR_ACC": 8.0, "CT_DRAG_K": 0.0128, "COM_OF_LOSS_T": 0.5}


def vehicle_heartbeat():
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_PX4,
                                             mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                             px4.AUTO_LOITER, mavlink.MAV_STATE_STANDBY, 3)


def tick(t_ms: int):
    """One tick of telemetry, as the SITL sends it: level flight north at 16 m/s."""
    return [mavlink.MAVLink_attitude_quaternion_message(t_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            mavlink.MAVLink_local_position_ned_message(t_ms, -150.0 + 16.0 * t_ms / 1000, -80.0,
                                                       -100.0, 16.0, 0.0, 0.0),
            mavlink.MAVLink_named_value_float_message(t_ms, b"PDENS", 12.5)]


class Harness:
    def __init__(self, **options):
        self.port = free_udp_port()
        self.vehicle = RawPeer(1, 1)
        self.config = build_config({"scenario": SCENARIO, "uav": 1,
                                    "vehicle": f"udpin://127.0.0.1:{self.port}",
                                    "bus_bind": f"127.0.0.1:{free_udp_port()}", **options})
        self.daemon = Daemon(self.config)
        self.stop = asyncio.Event()
        self.got = []

    async def __aenter__(self):
        self.task = asyncio.create_task(self.daemon.run(self.stop))
        await eventually(lambda: self.daemon.link.codec is not None and self.daemon.bus._sock)
        return self

    async def __aexit__(self, *exc):
        self.stop.set()
        await asyncio.wait_for(self.task, 5)
        self.vehicle.close()

    def send(self, *msgs):
        for m in msgs:
            self.vehicle.send(m, ("127.0.0.1", self.port))

    def send_raw(self, data: bytes):
        self.vehicle.sock.sendto(data, ("127.0.0.1", self.port))

    async def receive(self, kind, timeout_s=2.0, where=lambda m: True):
        def found():
            self.got += self.vehicle.poll()
            return next((m for m in self.got if m.get_type() == kind and where(m)), None)
        return await eventually(found, timeout_s)


async def test_heartbeats_as_an_onboard_controller_and_asks_for_the_parameters_by_name():
    async with Harness() as h:
        h.send(vehicle_heartbeat())
        hb = await h.receive("HEARTBEAT")
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 191)
        assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID)
        req = await h.receive("PARAM_REQUEST_READ", where=lambda m: m.param_id == "CT_THR_ACC")
        assert (req.target_system, req.target_component) == (1, 1)


async def test_answers_each_tick_with_a_setpoint_stamped_with_the_ticks_time_even_before_offboard():
    async with Harness() as h:
        h.send(vehicle_heartbeat())
        await h.receive("HEARTBEAT")
        for t_ms in (20, 40, 60):
            h.send(*tick(t_ms))
            sp = await h.receive("SET_ATTITUDE_TARGET", where=lambda m, t=t_ms: m.time_boot_ms == t)
            assert sp.type_mask == mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
            assert (sp.target_system, sp.target_component) == (1, 1)
        h.send(*tick(80)[:2])  # a tick without its density reading is not answered
        h.send(*tick(100))
        await h.receive("SET_ATTITUDE_TARGET", where=lambda m: m.time_boot_ms == 100)
        assert not any(m.get_type() == "SET_ATTITUDE_TARGET" and m.time_boot_ms == 80 for m in h.got)
        assert h.daemon.assembler.counters.superseded == 2


async def test_garbage_is_dropped_and_counted_and_the_daemon_keeps_answering():
    async with Harness() as h:
        h.send(vehicle_heartbeat())
        await h.receive("HEARTBEAT")
        good = b"".join(m.pack(h.vehicle.mav) for m in tick(20))
        corrupt = bytearray(good)
        corrupt[15] ^= 0xFF
        for data in (os.urandom(300), good[:17], bytes(corrupt), b"\xfd" * 2000, b""):
            h.send_raw(data)
        h.send(*tick(40))
        await h.receive("SET_ATTITUDE_TARGET", where=lambda m: m.time_boot_ms == 40)
        drops = h.daemon.codec.counters
        assert drops.bad_crc >= 1 and drops.truncated >= 1 and drops.total() >= 3


@pytest.mark.parametrize("signed", [False, True])
async def test_with_a_signing_key_only_signed_commands_are_answered(signed):
    key = "ab" * 32
    async with Harness(signing_key=key) as h:
        h.send(vehicle_heartbeat())  # unsigned telemetry from the autopilot stays usable
        await h.receive("HEARTBEAT")
        gcs = RawPeer(255, 190)
        if signed:
            gcs.mav.signing.secret_key = bytes.fromhex(key)
            gcs.mav.signing.sign_outgoing = True
            gcs.mav.signing.link_id = 3
            gcs.mav.signing.timestamp = signing_timestamp(time.time())
        cmd = mavlink.MAVLink_command_long_message(1, 191, HANDOFF_COMMAND, 0, 1, 0, 0, 0, 0, 0, 0)
        gcs.send(cmd, ("127.0.0.1", h.port))
        try:
            if signed:  # not flying yet: refused, but answered
                ack = await h.receive("COMMAND_ACK")
                assert ack.result == mavlink.MAV_RESULT_DENIED and ack.target_system == 255
            else:
                await eventually(lambda: h.daemon.codec.counters.unsigned == 1)
                await asyncio.sleep(0.05)
                h.got += h.vehicle.poll()
                assert not any(m.get_type() == "COMMAND_ACK" for m in h.got)
        finally:
            gcs.close()
        hb = await h.receive("HEARTBEAT")
        assert hb.get_msgbuf()[2] & 0x01, "what the daemon sends is signed"


async def test_a_lost_vehicle_link_stops_setpoints_is_logged_and_is_picked_up_again(caplog):
    caplog.set_level("INFO")
    async with Harness(link_timeout=0.3) as h:
        h.send(vehicle_heartbeat())
        await h.receive("HEARTBEAT")
        h.send(*tick(20))
        await h.receive("SET_ATTITUDE_TARGET", where=lambda m: m.time_boot_ms == 20)
        await eventually(lambda: "vehicle link lost" in caplog.text, 2.0)  # the vehicle goes quiet
        assert not h.daemon.supervisor.link_up
        h.send(vehicle_heartbeat())  # it returns
        await eventually(lambda: h.daemon.supervisor.link_epoch == 2)
        h.send(*tick(40))
        await h.receive("SET_ATTITUDE_TARGET", where=lambda m: m.time_boot_ms == 40)
        h.got.clear()
        await h.receive("PARAM_REQUEST_READ")  # the parameters are read again


async def test_in_real_time_a_ticks_bus_state_follows_its_setpoint_and_is_not_lost_on_stop(tmp_path):
    scenario = tmp_path / "single-realtime.toml"
    scenario.write_text(Path(SCENARIO).read_text().replace('clock = "lockstep"', 'clock = "realtime"'))
    bus = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    bus.bind(("127.0.0.1", 0))
    bus.setblocking(False)
    try:
        async with Harness(scenario=str(scenario), bus_peer=[f"127.0.0.1:{bus.getsockname()[1]}"]) as h:
            h.send(vehicle_heartbeat())
            await h.receive("HEARTBEAT")
            while h.daemon.supervisor.params is None:  # answer the parameter requests
                request = await h.receive("PARAM_REQUEST_READ")
                h.got.remove(request)
                h.send(mavlink.MAVLink_param_value_message(
                    request.param_id.encode(), VEHICLE_PARAMS[request.param_id],
                    mavlink.MAV_PARAM_TYPE_REAL32, len(VEHICLE_PARAMS), 0))
                await asyncio.sleep(0.01)
            for t_ms in (20, 40, 60):
                h.send(*tick(t_ms))
                await h.receive("SET_ATTITUDE_TARGET", where=lambda m, t=t_ms: m.time_boot_ms == t)
            h.stop.set()  # right after the last setpoint: the rest of its tick is still due
        codec, decoder, sent = MavCodec(250, 191, dialect=load()), BusDecoder(), []
        with contextlib.suppress(BlockingIOError):
            while True:
                sent += decoder.decode(codec.decode(bus.recv(65536)))[0]
        assert [m.time_boot_ms for m in sent] == [20, 40, 60]
    finally:
        bus.close()
