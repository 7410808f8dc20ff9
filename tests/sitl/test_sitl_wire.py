"""The SITL on the wire, seen by raw pymavlink clients over real UDP: parameters, commands,
message rates, arming and modes in HEARTBEAT."""

from __future__ import annotations

import time

import pytest
from conftest import EPOCH_UNIX_US, RawClient, TickAnswerer, arm_msg, mode_msg
from pymavlink.dialects.v20 import common as ml

from cloudtrack.mavio.codec import SigningConfig, signing_timestamp
from cloudtrack.mavio.signing_store import load_signing_state
from cloudtrack.mavio.units import GeoPoint, geo_to_ned
from sitl.routing import Link

EXPECTED_PARAMS = {
    "FW_AIRSPD_MIN": 10.0, "FW_AIRSPD_TRIM": 16.0, "FW_AIRSPD_MAX": 25.0,
    "NAV_LOITER_RAD": 100.0, "FW_P_LIM_MAX": 30.0, "COM_OF_LOSS_T": 0.5, "CT_OMEGA_MAX": 0.7, "CT_THR_ACC": 8.0,
    "CT_DRAG_K": 0.0128, "CT_SENS_NOISE": 0.5,
}
OFFBOARD_MAIN = 6


def _yaw_rate_answerer(sitl, yaw_rate_rps: float) -> TickAnswerer:
    c = sitl.companions[1]
    return TickAnswerer(c, 1, lambda t: (0.0, 0.0, yaw_rate_rps, 0.6),
                        script={100: [arm_msg(c, 1)], 200: [mode_msg(c, 1, OFFBOARD_MAIN)]})


async def test_param_request_list_serves_every_parameter_with_the_scenario_values(start_sitl):
    sitl = await start_sitl(clock="realtime")
    gcs = sitl.gcs
    gcs.send(gcs.mav.param_request_list_encode(1, 1), sitl.address(1, Link.GCS))
    await gcs.wait_for(lambda m: len(gcs.of_type("PARAM_VALUE")) >= len(EXPECTED_PARAMS))
    values = gcs.of_type("PARAM_VALUE")
    assert {m.param_id: m.param_value for m in values} == pytest.approx(EXPECTED_PARAMS, rel=1e-6)
    assert {m.param_count for m in values} == {len(EXPECTED_PARAMS)}
    assert sorted(m.param_index for m in values) == list(range(len(EXPECTED_PARAMS)))
    assert {m.param_type for m in values} == {ml.MAV_PARAM_TYPE_REAL32}


async def test_param_request_read_by_name_and_by_index(start_sitl):
    sitl = await start_sitl(clock="realtime")
    gcs = sitl.gcs
    gcs.send(gcs.mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1), sitl.address(1, Link.GCS))
    by_name = await gcs.wait_for(lambda m: m.get_type() == "PARAM_VALUE")
    gcs.send(gcs.mav.param_request_read_encode(1, 1, b"", by_name.param_index),
             sitl.address(1, Link.GCS))
    by_index = await gcs.wait_for(lambda m: m.get_type() == "PARAM_VALUE",
                                  since=gcs.messages.index(by_name) + 1)
    assert by_name.param_id == by_index.param_id == "COM_OF_LOSS_T"
    assert by_index.param_value == pytest.approx(0.5)


async def test_param_set_takes_effect_at_once_and_out_of_range_is_refused(start_sitl):
    # Given a vehicle in OFFBOARD obeying a yaw rate of 0.5 rad/s (below CT_OMEGA_MAX = 0.7)
    sitl = await start_sitl()
    _yaw_rate_answerer(sitl, 0.5)
    gcs, gcs_addr = sitl.gcs, sitl.address(1, Link.GCS)
    first = await gcs.wait_for(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms > 400)
    assert first.yawspeed == pytest.approx(0.5)
    # When the ground station lowers the rate limit to 0.2 rad/s
    gcs.send(gcs.mav.param_set_encode(1, 1, b"CT_OMEGA_MAX", 0.2, ml.MAV_PARAM_TYPE_REAL32), gcs_addr)
    ack = await gcs.wait_for(lambda m: m.get_type() == "PARAM_VALUE")
    assert ack.param_id == "CT_OMEGA_MAX" and ack.param_value == pytest.approx(0.2)
    # Then the very next telemetry shows the vehicle turning at the new limit
    i = gcs.messages.index(ack)
    att = await gcs.wait_for(lambda m: m.get_type() == "ATTITUDE", since=i)
    assert att.yawspeed == pytest.approx(0.2, rel=1e-6)
    # And a value out of range is refused: the answer carries the value still in force
    gcs.send(gcs.mav.param_set_encode(1, 1, b"CT_OMEGA_MAX", 50.0, ml.MAV_PARAM_TYPE_REAL32), gcs_addr)
    refused = await gcs.wait_for(lambda m: m.get_type() == "PARAM_VALUE", since=i + 1)
    assert refused.param_value == pytest.approx(0.2)
    text = await gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "refused" in m.text,
                              since=i + 1)
    assert "CT_OMEGA_MAX" in text.text
    later = await gcs.wait_for(lambda m: m.get_type() == "ATTITUDE", since=gcs.messages.index(refused))
    assert later.yawspeed == pytest.approx(0.2, rel=1e-6)


async def test_unknown_commands_are_answered_unsupported(start_sitl):
    sitl = await start_sitl(clock="realtime")
    gcs, addr = sitl.gcs, sitl.address(1, Link.GCS)
    gcs.send(gcs.mav.command_long_encode(1, 1, ml.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 50), addr)
    gcs.send(gcs.mav.command_int_encode(1, 1, ml.MAV_FRAME_GLOBAL, ml.MAV_CMD_DO_REPOSITION, 0, 0,
                                        -1, 0, 0, 0, 473977420, 85455940, 100), addr)
    acks = []
    await gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and acks.append(m) is None
                       and len(acks) == 2)
    assert {a.command: a.result for a in acks} == {
        ml.MAV_CMD_NAV_TAKEOFF: ml.MAV_RESULT_UNSUPPORTED,
        ml.MAV_CMD_DO_REPOSITION: ml.MAV_RESULT_UNSUPPORTED}
    assert {(a.target_system, a.target_component) for a in acks} == {(255, 190)}


def _count_in(msgs, start_ms: int, length_ms: int) -> int:
    return sum(start_ms <= m.time_boot_ms < start_ms + length_ms for m in msgs)


async def test_set_message_interval_changes_the_measured_rate_on_that_link_only(start_sitl):
    sitl = await start_sitl()
    TickAnswerer(sitl.companions[1], 1, lambda t: (0.0, 0.0, 0.0, 0.5))
    gcs, comp, addr = sitl.gcs, sitl.companions[1], sitl.address(1, Link.GCS)
    await gcs.wait_for(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms >= 2000)
    assert _count_in(gcs.of_type("ATTITUDE"), 0, 2000) == 20  # 10 Hz by default
    # When the ground station asks for ATTITUDE every 40 ms
    gcs.send(gcs.mav.command_long_encode(1, 1, ml.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                         ml.MAVLINK_MSG_ID_ATTITUDE, 40_000, 0, 0, 0, 0, 0), addr)
    ack = await gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK")
    assert ack.result == ml.MAV_RESULT_ACCEPTED
    t0 = gcs.of_type("ATTITUDE")[-1].time_boot_ms + 100
    await gcs.wait_for(lambda m: m.get_type() == "ATTITUDE" and m.time_boot_ms >= t0 + 2000)
    # Then it comes at 25 Hz there, and still at 10 Hz on the companion link
    assert _count_in(gcs.of_type("ATTITUDE"), t0, 2000) == 50
    assert _count_in(comp.of_type("ATTITUDE"), t0, 2000) == 20
    # And -1 stops it
    n = len(gcs.messages)
    gcs.send(gcs.mav.command_long_encode(1, 1, ml.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                         ml.MAVLINK_MSG_ID_ATTITUDE, -1, 0, 0, 0, 0, 0), addr)
    await gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK", since=n)
    t1 = gcs.of_type("ATTITUDE")[-1].time_boot_ms
    await gcs.wait_for(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.time_boot_ms > t1 + 1000)
    assert _count_in(gcs.of_type("ATTITUDE"), t1 + 1, 1000) == 0


async def test_request_message_sends_autopilot_version_once(start_sitl):
    sitl = await start_sitl(clock="realtime")
    gcs, addr = sitl.gcs, sitl.address(1, Link.GCS)
    gcs.send(gcs.mav.command_long_encode(1, 1, ml.MAV_CMD_REQUEST_MESSAGE, 0,
                                         ml.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0), addr)
    version = await gcs.wait_for(lambda m: m.get_type() == "AUTOPILOT_VERSION")
    ack = await gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK")
    assert ack.result == ml.MAV_RESULT_ACCEPTED
    assert version.capabilities & ml.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.uid == 1


async def test_heartbeat_follows_arming_and_mode(start_sitl):
    # Given a vehicle that starts disarmed in the hold (PX4 AUTO.LOITER)
    sitl = await start_sitl()
    c = sitl.companions[1]
    TickAnswerer(c, 1, lambda t: (0.0, 0.0, 0.1, 0.6),
                 script={500: [arm_msg(c, 1)], 1000: [mode_msg(c, 1, OFFBOARD_MAIN)]})
    hb0 = await c.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1)
    assert (hb0.type, hb0.autopilot) == (ml.MAV_TYPE_FIXED_WING, ml.MAV_AUTOPILOT_PX4)
    assert not hb0.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb0.base_mode & ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb0.custom_mode == (4 << 16) | (3 << 24) and hb0.system_status == ml.MAV_STATE_STANDBY
    # When armed, then switched to OFFBOARD: each change shows in a HEARTBEAT sent at once
    armed = await c.wait_for(lambda m: m.get_type() == "HEARTBEAT"
                             and m.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED)
    assert armed.system_status == ml.MAV_STATE_ACTIVE
    offboard = await c.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == 6 << 16)
    assert offboard.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED
    texts = [m.text for m in c.of_type("STATUSTEXT")]
    assert "Armed" in texts and "Mode OFFBOARD" in texts


async def test_timesync_and_system_time_carry_sim_time(start_sitl):
    sitl = await start_sitl()
    TickAnswerer(sitl.companions[1], 1, lambda t: (0.0, 0.0, 0.0, 0.5))
    gcs, addr = sitl.gcs, sitl.address(1, Link.GCS)
    st = await gcs.wait_for(lambda m: m.get_type() == "SYSTEM_TIME" and m.time_boot_ms >= 1000)
    assert st.time_unix_usec == EPOCH_UNIX_US + st.time_boot_ms * 1000
    n = len(gcs.messages)
    gcs.send(gcs.mav.timesync_encode(0, 123_456_789), addr)
    reply = await gcs.wait_for(lambda m: m.get_type() == "TIMESYNC", since=n)
    assert reply.ts1 == 123_456_789
    last_ms = [m.time_boot_ms for m in gcs.messages[:gcs.messages.index(reply)]
               if hasattr(m, "time_boot_ms")][-1]
    # sim time in ns (on the 10 ms physics grid), not wall time; the ground station hears a
    # time-stamped message at least every 100 ms
    assert reply.tc1 % 10_000_000 == 0
    assert last_ms * 1_000_000 <= reply.tc1 <= (last_ms + 100) * 1_000_000


async def test_global_position_is_the_ned_position_from_the_configured_home(start_sitl):
    home = GeoPoint(-33.0, 151.0, 20.0)
    sitl = await start_sitl(clock="realtime", home=home)
    c = sitl.companions[1]
    gpi = await c.wait_for(lambda m: m.get_type() == "GLOBAL_POSITION_INT")
    lpn = next(m for m in c.messages if m.get_type() == "LOCAL_POSITION_NED"
               and m.time_boot_ms == gpi.time_boot_ms)
    ned = geo_to_ned(gpi.lat * 1e-7, gpi.lon * 1e-7, gpi.alt * 1e-3, home)
    assert ned == pytest.approx([lpn.x, lpn.y, lpn.z], abs=0.02)
    assert gpi.relative_alt == pytest.approx(-lpn.z * 1000, abs=1)
    assert gpi.alt == pytest.approx((20.0 - lpn.z) * 1000, abs=1)


async def test_message_rates_can_be_configured_at_start(start_sitl):
    sitl = await start_sitl(rate_overrides_hz={ml.MAVLINK_MSG_ID_ATTITUDE: 25.0,
                                               ml.MAVLINK_MSG_ID_VFR_HUD: 0.0})
    TickAnswerer(sitl.companions[1], 1, lambda t: (0.0, 0.0, 0.0, 0.5))
    c = sitl.companions[1]
    await c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms >= 2000)
    assert _count_in(c.of_type("ATTITUDE"), 0, 2000) == 50
    assert c.of_type("VFR_HUD") == []


async def test_the_vehicle_routes_between_ground_station_and_companion(start_sitl):
    sitl = await start_sitl(clock="realtime")
    gcs, comp = sitl.gcs, sitl.companions[1]
    # a command for the companion, from the ground station, arrives unchanged
    cmd = gcs.mav.command_long_encode(1, 191, 31000, 0, 3, 0, 0, 0, 0, 0, 0)
    frame = gcs.pack(cmd)
    gcs.send_raw(frame, sitl.address(1, Link.GCS))
    fwd = await comp.wait_for(lambda m: m.get_type() == "COMMAND_LONG")
    assert bytes(fwd.get_msgbuf()) == frame
    # and its answer goes back to the ground station
    comp.send(comp.mav.command_ack_encode(31000, ml.MAV_RESULT_ACCEPTED, 0, 0, 255, 190),
              sitl.address(1, Link.COMPANION))
    ack = await gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK")
    assert (ack.get_srcSystem(), ack.get_srcComponent(), ack.command) == (1, 191, 31000)
    # the vehicle itself did not take the companion's command
    assert not [m for m in gcs.of_type("COMMAND_ACK") if m.get_srcComponent() == 1]


async def test_command_int_sets_the_mode_as_command_long_does(start_sitl):
    sitl = await start_sitl(clock="realtime")
    gcs, addr = sitl.gcs, sitl.address(1, Link.GCS)
    gcs.send(gcs.mav.command_int_encode(1, 1, 0, ml.MAV_CMD_DO_SET_MODE, 0, 0,
                                        ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0), addr)
    refused = await gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK")
    assert refused.result == ml.MAV_RESULT_TEMPORARILY_REJECTED  # not armed, no setpoints
    n = len(gcs.messages)
    gcs.send(gcs.mav.command_int_encode(1, 1, 0, ml.MAV_CMD_DO_SET_MODE, 0, 0,
                                        ml.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3, 0, 0, 0, 0), addr)
    ok = await gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK", since=n)
    assert ok.result == ml.MAV_RESULT_ACCEPTED


async def test_with_signing_configured_only_signed_input_is_obeyed_and_output_is_signed(start_sitl):
    key = bytes(range(100, 132))
    sitl = await start_sitl(clock="realtime", hello=False,
                            signing=SigningConfig(key, initial_timestamp=10))
    gcs, addr = sitl.gcs, sitl.address(1, Link.GCS)
    hb = await gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1)
    assert hb.get_msgbuf()[2] & 0x01  # the signed flag
    gcs.send(gcs.mav.param_request_read_encode(1, 1, b"CT_DRAG_K", -1), addr)  # unsigned
    gcs.mav.signing.secret_key = key
    gcs.mav.signing.sign_outgoing = True
    gcs.mav.signing.timestamp = 1000
    gcs.send(gcs.mav.param_request_read_encode(1, 1, b"CT_OMEGA_MAX", -1), addr)  # signed
    value = await gcs.wait_for(lambda m: m.get_type() == "PARAM_VALUE")
    assert value.param_id == "CT_OMEGA_MAX"
    assert sitl.endpoint(1).counters.unsigned == 1


async def test_a_restarted_signed_vehicle_refuses_a_replayed_capture_and_hears_the_live_sender(
        start_sitl, tmp_path):
    # Given a signed vehicle keeping its signing state in a file, and a signed ground station
    key, path = bytes(range(100, 132)), tmp_path / "signing.json"

    def signing() -> SigningConfig:
        state = load_signing_state(path)
        return SigningConfig(key, initial_timestamp=signing_timestamp(time.time()),
                             streams=state.streams if state else {}, clock_unix_s=time.time)

    first = await start_sitl(clock="realtime", hello=False, signing=signing(),
                             signing_state_path=path)
    gcs = first.gcs
    gcs.mav.signing.secret_key = key
    gcs.mav.signing.sign_outgoing = True
    gcs.mav.signing.timestamp = signing_timestamp(time.time())
    capture = gcs.pack(gcs.mav.param_request_read_encode(1, 1, b"CT_DRAG_K", -1))
    gcs.send_raw(capture, first.address(1, Link.GCS))
    await gcs.wait_for(lambda m: m.get_type() == "PARAM_VALUE")
    first.task.cancel()
    first.server.close()  # saves the signing state
    # When it restarts and the capture is replayed to it, then a live request follows
    second = await start_sitl(clock="realtime", hello=False, signing=signing(), gcs=False)
    client = await RawClient.open(255, 190)
    client.mav.signing.secret_key = key
    client.mav.signing.sign_outgoing = True
    client.mav.signing.timestamp = gcs.mav.signing.timestamp + 1
    client.mav.seq = gcs.mav.seq
    try:
        addr = second.address(1, Link.GCS)
        client.send_raw(capture, addr)
        client.send(client.mav.param_request_read_encode(1, 1, b"CT_OMEGA_MAX", -1), addr)
        live = await client.wait_for(lambda m: m.get_type() == "PARAM_VALUE")
    finally:
        client.close()
    # Then only the live one was answered: the capture was refused as a replay
    assert live.param_id == "CT_OMEGA_MAX"
    assert [m.param_id for m in client.of_type("PARAM_VALUE")] == ["CT_OMEGA_MAX"]
    assert second.endpoint(1).counters.bad_signature == 1
