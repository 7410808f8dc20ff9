"""The companion core in memory, on explicit time: what it says to the vehicle as a companion
computer, the lockstep answer, the real-time split of a tick and the stop between its halves,
the periods of its heartbeat and poll, link loss, restarts, overruns, commands, bad input and
signing. The vehicle and the ground station are raw pymavlink encoders; nothing sleeps."""

from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.mavio import px4
from cloudtrack.mavio.codec import MavCodec, signing_timestamp
from cloudtrack.mavio.dialects import load
from cloudtrack.wire import HANDOFF_COMMAND
from companion.config import build_config
from companion.core import (HEARTBEAT_PERIOD_S, HOLD_WAIT_S, POLL_PERIOD_S, SIGNING_KEEP_PERIOD_S,
                            STATUS_PERIOD_S, CompanionCore, VehicleUnreachable)
from companion.swarm.wire import BusDecoder, encode_member
from companion.timing import DEFER_FRACTION
from companion.transmit import KeepSigningState, ToBus, ToRecord, ToVehicle
from companion.vehicle.params import REQUESTED_PARAMS
from companion.vehicle.supervisor import Stage

SCENARIO = Path("tests/companion/scenarios/single.toml")
VEHICLE_PARAMS = {"FW_AIRSPD_MIN": 10.0, "FW_AIRSPD_MAX": 25.0, "FW_P_LIM_MAX": 30.0, "CT_OMEGA_MAX": 0.7,
                  "NAV_LOITER_RAD": 100.0, "FW_AIRSPD_TRIM": 16.0,
                  "CT_THR_ACC": 8.0, "CT_DRAG_K": 0.0128, "COM_OF_LOSS_T": 0.5}
PEER = ("127.0.0.1", 45999)
T0 = 1000.0
"""The shell's monotonic clock at start (any value: the core only takes differences)."""


def vehicle_heartbeat(mode=px4.AUTO_LOITER, armed=False):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_PX4,
                                             base, mode, mavlink.MAV_STATE_STANDBY, 3)


def tick(t_ms: int):
    """One tick of telemetry, as the SITL sends it: level flight north at 16 m/s (the
    position closes the tick)."""
    return [mavlink.MAVLink_attitude_quaternion_message(t_ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            mavlink.MAVLink_named_value_float_message(t_ms, b"PDENS", 12.5),
            mavlink.MAVLink_local_position_ned_message(t_ms, -150.0 + 16.0 * t_ms / 1000, -80.0,
                                                       -100.0, 16.0, 0.0, 0.0)]


def realtime_scenario(tmp_path: Path, source: Path = SCENARIO) -> str:
    path = tmp_path / f"{source.stem}-realtime.toml"
    path.write_text(source.read_text().replace('clock = "lockstep"', 'clock = "realtime"'))
    return str(path)


class Bench:
    """One core, a pymavlink vehicle and ground station, and a clock that only moves when told."""

    def __init__(self, kept_signing=None, **options):
        self.config = build_config({"scenario": str(SCENARIO), "uav": 1,
                                    "bus_peer": [f"{PEER[0]}:{PEER[1]}"], **options})
        self.core = CompanionCore(self.config, unix_time_s=1.8e9, signing_state=kept_signing)
        self.now = T0
        self.vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self._reader = mavlink.MAVLink(None)
        self._reader.robust_parsing = True
        self.got = []
        """Every message the core sent to the vehicle link, in order."""
        self.datagrams = 0
        self.bus = []
        """Every ToBus the core returned, in order."""
        self.kept = []
        """Every signing state the core handed out to be kept, in order."""
        self.records = []
        """Every command record line the core handed out (--record), in order."""
        self.take(self.core.start(self.now))

    def take(self, out):
        for d in out:
            if isinstance(d, ToVehicle):
                self.datagrams += 1
                self.got += self._reader.parse_buffer(b"".join(d.frames)) or []
            elif isinstance(d, KeepSigningState):
                self.kept.append(d.state)
            elif isinstance(d, ToRecord):
                self.records.append(d.line)
            else:
                assert isinstance(d, ToBus)
                self.bus.append(d)
        return out

    def send(self, *msgs, sender=None):
        mav = sender or self.vehicle
        return self.take(self.core.vehicle_datagram(b"".join(m.pack(mav) for m in msgs), self.now))

    def run_until(self, t_s: float):
        """Every timer due until T0 + t_s, each at its own time."""
        while (at := self.core.next_timer_s) is not None and at <= T0 + t_s:
            self.now = max(self.now, at)
            self.take(self.core.timer(self.now))
        self.now = max(self.now, T0 + t_s)

    def of(self, kind, where=lambda m: True):
        return [m for m in self.got if m.get_type() == kind and where(m)]

    def up(self, params=VEHICLE_PARAMS):
        """The vehicle heard and its parameters answered (in lockstep the requests go out on
        the vehicle's ticks: one at time 0 before the test's own)."""
        self.send(vehicle_heartbeat())
        while self.core.supervisor.params is None:
            self.run_until(self.now - T0 + POLL_PERIOD_S)
            if self.config.scenario.run.clock == "lockstep":
                self.send(*tick(0))
            for req in self.of("PARAM_REQUEST_READ"):
                self.send(mavlink.MAVLink_param_value_message(
                    req.param_id.encode(), params[req.param_id],
                    mavlink.MAV_PARAM_TYPE_REAL32, len(VEHICLE_PARAMS), 0))
            self.got.clear()


def bus_states(bench: Bench):
    codec, decoder = MavCodec(250, 191, dialect=load()), BusDecoder()
    return [m for d in bench.bus for m in decoder.decode(codec.decode(d.data))[0]]


def test_heartbeats_once_a_second_as_an_onboard_controller_and_asks_for_the_parameters_by_name(
        tmp_path):
    b = Bench()
    b.run_until(3.5)
    hbs = b.of("HEARTBEAT")
    assert len(hbs) == 4, "at 0, 1, 2, 3 s"
    assert (hbs[0].get_srcSystem(), hbs[0].get_srcComponent()) == (1, 191)
    assert (hbs[0].type, hbs[0].autopilot) == (mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID)
    assert not b.of("PARAM_REQUEST_READ"), "nothing asked before the vehicle is heard"
    b.got.clear()
    b.send(vehicle_heartbeat())
    assert b.of("HEARTBEAT"), "the vehicle learns of its companion at once"
    b.run_until(3.5 + POLL_PERIOD_S)
    assert not b.of("PARAM_REQUEST_READ"), "in lockstep they go out on the vehicle's ticks"
    b.send(*tick(20))
    names = {m.param_id for m in b.of("PARAM_REQUEST_READ")}
    assert names == set(REQUESTED_PARAMS)
    assert all((m.target_system, m.target_component) == (1, 1) for m in b.of("PARAM_REQUEST_READ"))
    rt = Bench(scenario=realtime_scenario(tmp_path))  # on a real-time vehicle, at the poll
    rt.send(vehicle_heartbeat())
    rt.run_until(POLL_PERIOD_S)
    assert {m.param_id for m in rt.of("PARAM_REQUEST_READ")} == set(REQUESTED_PARAMS)


def test_the_poll_runs_every_period_and_the_status_line_every_status_period(caplog):
    caplog.set_level("INFO")
    b = Bench(vehicle_wait=60.0)
    instants = []
    while (at := b.core.next_timer_s) < T0 + 0.999:
        b.run_until(at - T0)
        instants.append(at - T0)
    assert instants == pytest.approx([POLL_PERIOD_S * n for n in range(1, 20)]), "start ran the first"
    assert b.core.next_timer_s == pytest.approx(T0 + HEARTBEAT_PERIOD_S)
    b.run_until(STATUS_PERIOD_S * 0.999)
    assert "status: stage" not in caplog.text
    b.run_until(STATUS_PERIOD_S)
    assert caplog.text.count("status: stage WAIT_VEHICLE") == 1


def test_answers_each_tick_with_a_setpoint_stamped_with_the_ticks_time_even_before_offboard():
    b = Bench()
    b.send(vehicle_heartbeat())
    for t_ms in (20, 40, 60):
        b.got.clear()
        b.send(*tick(t_ms))
        sp, = b.of("SET_ATTITUDE_TARGET")
        assert sp.time_boot_ms == t_ms and sp.type_mask == mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
        assert (sp.target_system, sp.target_component) == (1, 1)
    b.got.clear()
    b.send(*tick(80)[:2])  # no position, no tick (the density is not part of it)
    assert not b.of("SET_ATTITUDE_TARGET")
    b.send(*tick(100))
    assert [m.time_boot_ms for m in b.of("SET_ATTITUDE_TARGET")] == [100]
    assert b.core.feed.assembler.counters.ticks == 4


def test_before_the_vehicle_is_heard_telemetry_is_not_answered_and_it_must_be_heard_in_time():
    b = Bench(vehicle_wait=2.0)
    b.send(*tick(20))
    assert not b.of("SET_ATTITUDE_TARGET")
    b.run_until(1.99)
    with pytest.raises(VehicleUnreachable, match="no heartbeat from vehicle 1 .* within 2 s"):
        b.run_until(2.0)
    assert b.core.closed and b.core.next_timer_s is None
    ok = Bench(vehicle_wait=2.0)
    ok.send(vehicle_heartbeat())
    ok.run_until(30.0)  # heard once is enough, even when it then goes quiet
    assert ok.core.supervisor.stage is Stage.WAIT_VEHICLE


def test_garbage_and_messages_for_others_are_dropped_and_counted_and_the_core_keeps_answering():
    b = Bench()
    b.send(vehicle_heartbeat())
    good = b"".join(m.pack(b.vehicle) for m in tick(20))
    corrupt = bytearray(good)
    corrupt[15] ^= 0xFF
    for data in (os.urandom(300), good[:17], bytes(corrupt), b"\xfd" * 2000, b""):
        b.take(b.core.vehicle_datagram(data, b.now))
    for target in [(2, 191), (1, 1), (1, 191), (0, 0), (1, 0)]:
        b.send(mavlink.MAVLink_command_long_message(*target, 31999, 0, 0, 0, 0, 0, 0, 0, 0),
               sender=b.gcs)
    b.send(*tick(40))
    assert [m.time_boot_ms for m in b.of("SET_ATTITUDE_TARGET")] == [40]
    drops = b.core.codec.counters
    assert drops.bad_crc >= 1 and drops.truncated >= 1 and drops.mis_targeted == 2
    acks = b.of("COMMAND_ACK")
    assert len(acks) == 3 and {a.result for a in acks} == {mavlink.MAV_RESULT_UNSUPPORTED}


KEY_HEX = "ab" * 32


def signer(mav, link_id, unix_time_s=1.8e9):
    """`mav` signs from now on with KEY_HEX, its timestamp from `unix_time_s`."""
    mav.signing.secret_key = bytes.fromhex(KEY_HEX)
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp(unix_time_s)
    return mav


def handoff_command():
    return mavlink.MAVLink_command_long_message(1, 191, HANDOFF_COMMAND, 0, 1, 0, 0, 0, 0, 0, 0)


def test_with_a_signing_key_unsigned_telemetry_and_commands_are_refused_and_signed_ones_answered():
    b = Bench(signing_key=KEY_HEX)
    # Given unsigned telemetry, as a forger who does not have the key sends it
    b.send(vehicle_heartbeat())
    assert not b.core.supervisor.link_up and b.core.codec.counters.unsigned == 1
    # When the autopilot signs (signing required, as on PX4 or ArduPilot with a key)
    signer(b.vehicle, 0)
    b.send(vehicle_heartbeat())
    assert b.core.supervisor.link_up
    b.got.clear()
    b.send(handoff_command(), sender=b.gcs)
    assert b.of("COMMAND_ACK") == [] and b.core.codec.counters.unsigned == 2
    signer(b.gcs, 3)
    b.send(handoff_command(), sender=b.gcs)
    acks = b.of("COMMAND_ACK")  # not flying yet: refused, but answered
    assert [(a.result, a.target_system) for a in acks] == [(mavlink.MAV_RESULT_DENIED, 255)]
    b.run_until(b.now - T0 + HEARTBEAT_PERIOD_S)
    hb = b.of("HEARTBEAT")[-1]
    assert hb.get_msgbuf()[2] & 0x01, "what the core sends is signed"


def test_a_core_restarted_from_its_kept_signing_state_refuses_a_replayed_command(tmp_path):
    # Given a signed core that answered a signed command, and the capture of that command
    keeping = {"signing_key": KEY_HEX, "signing_state": str(tmp_path / "signing.json")}
    b = Bench(**keeping)
    signer(b.vehicle, 0)
    b.send(vehicle_heartbeat())
    gcs = signer(b.gcs, 3)
    capture = handoff_command().pack(gcs)
    b.take(b.core.vehicle_datagram(capture, b.now))
    assert len(b.of("COMMAND_ACK")) == 1
    kept = b.kept[-1]
    assert kept.streams[3, 255, 190] >= signing_timestamp(1.8e9), "kept right after the command"
    # When the daemon restarts 25 s later from what it kept, and hears the capture again
    again = Bench(kept_signing=kept, **keeping)
    signer(again.vehicle, 0, 1.8e9 + 25)
    again.send(vehicle_heartbeat())
    again.got.clear()
    again.take(again.core.vehicle_datagram(capture, again.now))
    # Then it is refused as a replay, unanswered
    assert again.of("COMMAND_ACK") == []
    assert again.core.codec.counters.bad_signature == 1
    # While a core restarted without it would have obeyed the same capture
    forgetful = Bench(signing_key=KEY_HEX)
    signer(forgetful.vehicle, 0, 1.8e9 + 25)
    forgetful.send(vehicle_heartbeat())
    forgetful.take(forgetful.core.vehicle_datagram(capture, forgetful.now))
    assert len(forgetful.of("COMMAND_ACK")) == 1


def test_the_signing_state_is_handed_out_to_be_kept_at_least_every_keep_period_and_at_the_stop(
        tmp_path):
    b = Bench(signing_key=KEY_HEX, signing_state=str(tmp_path / "signing.json"), vehicle_wait=60.0)
    assert len(b.kept) == 1, "at start"
    b.run_until(3 * SIGNING_KEEP_PERIOD_S)
    assert len(b.kept) == 4
    b.take(b.core.stop(b.now))
    assert b.core.closed and len(b.kept) == 5
    assert b.kept[-1].timestamp >= b.kept[0].timestamp + 1, "it signed heartbeats since"
    assert Bench(signing_key=KEY_HEX, vehicle_wait=60.0).kept == [], "nowhere to keep it"


def test_a_lost_vehicle_link_stops_setpoints_and_is_picked_up_again_with_fresh_parameters(caplog):
    caplog.set_level("INFO")
    b = Bench(link_timeout=0.3)
    b.up()
    b.send(*tick(20))
    b.run_until(b.now - T0 + 0.3)
    assert b.core.supervisor.link_up, "0.3 s of silence is not yet a loss"
    b.run_until(b.now - T0 + POLL_PERIOD_S)
    assert not b.core.supervisor.link_up and "vehicle link lost" in caplog.text
    b.got.clear()
    b.send(*tick(40))
    assert not b.of("SET_ATTITUDE_TARGET"), "no setpoints while the link is lost"
    b.send(vehicle_heartbeat())  # it returns
    assert b.core.supervisor.link_epoch == 2
    b.send(*tick(60))
    assert [m.time_boot_ms for m in b.of("SET_ATTITUDE_TARGET")] == [60]
    b.run_until(b.now - T0 + POLL_PERIOD_S)
    assert b.of("PARAM_REQUEST_READ"), "the parameters are read again"


def test_the_node_is_built_once_the_parameters_are_known_and_afresh_when_the_vehicle_restarts(caplog):
    b = Bench(link_timeout=0.3)
    b.send(vehicle_heartbeat())
    b.send(*tick(20))
    assert b.core.node is None, "no parameters yet: a neutral setpoint"
    b.up({**VEHICLE_PARAMS, "CT_OMEGA_MAX": 0.55})
    b.send(*tick(40))
    node = b.core.node
    assert node is not None and node.params.limits.omega_max_rps == pytest.approx(0.55, rel=1e-6), "float32 on the wire; the vehicle's own limits"
    b.send(*tick(60))
    assert b.core.node is node
    b.run_until(b.now - T0 + 0.4)  # it rebooted: silent, then back with its clock from zero
    b.send(vehicle_heartbeat())
    b.send(*tick(20))
    assert b.core.node is not node and "it restarted; starting afresh" in caplog.text


def test_in_lockstep_a_ticks_bus_state_goes_out_before_its_setpoint():
    # The lockstep SITL advances once every daemon has answered: a state sent after the answer
    # could reach a neighbour after that neighbour's next tick (a run that depends on the
    # scheduling); sent before it, it is in every neighbour's socket when the vehicles advance.
    b = Bench()
    b.up()
    out = b.send(*tick(20))
    kinds = [type(d) for d in out]
    assert ToBus in kinds and kinds[-1] is ToVehicle, kinds  # the setpoint, last
    assert len(kinds) - 1 > max(i for i, k in enumerate(kinds) if k is ToBus)
    assert b.of("SET_ATTITUDE_TARGET")[-1].time_boot_ms == 20
    assert [m.time_boot_ms for m in bus_states(b)] == [20]
    assert b.core.counters.ticks == 1 and b.core.counters.overruns == 0
    b.run_until(b.now - T0 + 1.0 / 25)
    assert [m.time_boot_ms for m in bus_states(b)] == [20], "nothing of the tick left to run"


def test_in_real_time_a_ticks_bus_state_follows_its_setpoint_a_quarter_period_later(tmp_path):
    b = Bench(scenario=realtime_scenario(tmp_path))
    period = b.core.timing.wall_period_s
    b.up()
    b.send(*tick(40))
    t_tick = b.now
    assert b.bus == [] and b.core.next_timer_s == pytest.approx(t_tick + DEFER_FRACTION * period)
    b.run_until(b.now - T0 + DEFER_FRACTION * period * 0.99)
    assert b.bus == []
    b.run_until(b.now - T0 + DEFER_FRACTION * period * 0.02)
    assert [m.time_boot_ms for m in bus_states(b)] == [40] and b.bus[0].peer == PEER
    assert b.core.counters.overruns == 0


def test_a_tick_whose_rest_runs_more_than_a_period_late_is_an_overrun(tmp_path):
    b = Bench(scenario=realtime_scenario(tmp_path))
    period = b.core.timing.wall_period_s
    b.up()
    b.send(*tick(40))
    b.now += 1.5 * period  # the process was busy elsewhere: the timer fires late
    b.take(b.core.timer(b.now))
    b.send(*tick(80))
    b.now += 1.1 * period  # the next tick arrives before the rest of this one ran
    b.send(*tick(120))
    assert b.core.counters.ticks == 2 and b.core.counters.overruns == 2


def test_stopped_between_the_halves_of_a_tick_its_bus_state_goes_out_and_nothing_runs_after(tmp_path):
    b = Bench(scenario=realtime_scenario(tmp_path))
    b.up()
    for t_ms in (20, 40, 60):
        b.send(*tick(t_ms))
        b.run_until(b.now - T0 + b.core.timing.wall_period_s)
    b.send(*tick(80))
    assert [m.time_boot_ms for m in bus_states(b)] == [20, 40, 60]
    b.take(b.core.stop(b.now))  # right after the setpoint: the rest of its tick is still due
    assert [m.time_boot_ms for m in bus_states(b)] == [20, 40, 60, 80]
    assert b.core.closed and b.core.next_timer_s is None, "not ours yet: closed at once, no timer"
    sent = len(b.bus), b.datagrams
    b.send(*tick(100))
    b.take(b.core.timer(b.now + 1.0))
    b.core.bus_datagram(b"\xfd" * 20, b.now)
    assert (len(b.bus), b.datagrams) == sent, "a closed core sends nothing, to the bus or the vehicle"


def test_a_vehicle_flown_in_offboard_is_put_in_hold_on_stop_and_the_core_closes_on_its_ack(caplog):
    b = Bench(arm=True)
    b.up()
    t_ms = 20
    while b.core.supervisor.stage is not Stage.ENGAGING:  # streaming, armed: offboard requested
        b.send(*tick(t_ms))
        b.send(vehicle_heartbeat(armed=True))
        b.run_until(b.now - T0 + 0.04)
        t_ms += 40
        assert t_ms < 5000
    b.send(vehicle_heartbeat(mode=px4.OFFBOARD, armed=True))
    assert b.core.supervisor.stage is Stage.OFFBOARD
    b.got.clear()
    b.take(b.core.stop(b.now))
    hold, = b.of("COMMAND_LONG")
    assert hold.command == mavlink.MAV_CMD_DO_SET_MODE and hold.param2 == px4.MainMode.AUTO
    assert not b.core.closed
    b.send(*tick(t_ms))  # the vehicle's ticks are still answered while the hold is due
    assert [m.time_boot_ms for m in b.of("SET_ATTITUDE_TARGET")] == [t_ms]
    b.send(mavlink.MAVLink_command_ack_message(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED,
                                               0, 0, 1, 191))
    assert b.core.closed
    late = Bench(arm=True)  # a vehicle that never acknowledges: closed after HOLD_WAIT_S
    late.core.supervisor.stage = Stage.OFFBOARD
    late.take(late.core.stop(late.now))
    late.run_until(late.now - T0 + HOLD_WAIT_S * 0.99)
    assert not late.core.closed
    late.run_until(late.now - T0 + HOLD_WAIT_S * 0.02)
    assert late.core.closed and "did not acknowledge hold" in caplog.text


def test_in_real_time_the_bus_is_heard_between_ticks_for_the_coming_one(tmp_path):
    b = Bench(scenario=realtime_scenario(tmp_path, SCENARIO.with_name("duo.toml")))
    period = b.core.timing.wall_period_s
    b.up()
    b.send(*tick(40))
    b.run_until(b.now - T0 + DEFER_FRACTION * period)  # the rest of the tick
    own = bus_states(b)[-1]
    state = replace(own, sysid=2, pos_ned_m=own.pos_ned_m + [0.0, 40.0, 0.0])
    b.core.bus_datagram(MavCodec(2, 191, dialect=load()).encode_all([encode_member(b.core.mavlink, state)]), b.now)
    neighbours = b.core.node.neighbours
    assert neighbours.latest_before(2, 1.0) is None, "read, not yet heard"
    b.run_until(b.now - T0 + DEFER_FRACTION * period)  # heard while idle
    assert neighbours.latest_before(2, 1.0).time_boot_ms == 40
    assert b.core.inbox.take() == ([], [])


def test_a_tick_that_comes_again_is_answered_with_its_setpoint_and_the_laws_do_not_run_again():
    # Given a core flying the laws, its answer to the tick at 40 ms sent
    b = Bench()
    b.send(vehicle_heartbeat())
    b.up()
    b.send(*tick(20))
    b.send(*tick(40))
    first, = b.of("SET_ATTITUDE_TARGET", lambda m: m.time_boot_ms == 40)
    ticks = b.core.counters.ticks
    # When a lockstep SITL that lost that answer sends the tick again
    b.got.clear()
    b.send(*tick(40))
    # Then the same setpoint goes out once more, and no tick is flown twice
    again, = b.of("SET_ATTITUDE_TARGET")
    assert (again.time_boot_ms, again.body_roll_rate, again.body_pitch_rate, again.body_yaw_rate,
            again.thrust) == (first.time_boot_ms, first.body_roll_rate, first.body_pitch_rate,
                              first.body_yaw_rate, first.thrust)
    assert b.core.counters.ticks == ticks and b.core.counters.answered_again == 1
    # and the next tick is flown as usual
    b.got.clear()
    b.send(*tick(60))
    assert [m.time_boot_ms for m in b.of("SET_ATTITUDE_TARGET")] == [60]


def test_with_a_record_file_each_flown_tick_hands_out_its_command_record_after_its_setpoint(tmp_path):
    # Given a core told to record (--record) and one not told
    from companion.command_record import CommandRecord
    for path, expect in ((tmp_path / "commands.jsonl", True), (None, False)):
        b = Bench(**({"record": str(path)} if path else {}))
        b.up()
        # When it flies for 3 s (its node starts the mission and flies the laws)
        for t_ms in range(20, 3000, 20):
            b.send(*tick(t_ms))
        b.run_until(b.now - T0 + 0.1)
        # Then each flown tick's record is handed out, one JSON line, for its own time and
        # setpoint; without the option none
        records = [CommandRecord.from_json_line(line) for line in b.records]
        if not expect:
            assert records == []
            continue
        sent = {m.time_boot_ms: m for m in b.of("SET_ATTITUDE_TARGET")}
        assert len(records) > 50 and [round(r.t_s * 1000) for r in records] == \
            list(range(round(records[0].t_s * 1000), 3000, 20))
        for r in records:
            m = sent[round(r.t_s * 1000)]
            assert r.body_rates_rps == pytest.approx((m.body_roll_rate, m.body_pitch_rate,
                                                      m.body_yaw_rate), abs=1e-6)
            wind = b.config.scenario.wind.velocity_ned_mps  # airspeed |v - w|, v = 16 m/s north
            assert r.airspeed_mps == pytest.approx(math.hypot(16.0 - wind[0], wind[1]), abs=1e-4)
            assert r.pos_ned_m[2] == -100.0


def _engaged_at_tick(wall_gap_s: float) -> list[tuple[int, str]]:
    """A lockstep core whose vehicle answers at once, as the SITL does before it steps: the
    tick (time_boot_ms) at which each request went out, with `wall_gap_s` of wall time
    between ticks."""
    b = Bench(arm=True)
    b.send(vehicle_heartbeat())
    sent: list[tuple[int, str]] = []
    armed = offboard = False
    for t_ms in range(20, 4000, 20):
        b.got.clear()
        b.send(*tick(t_ms))
        b.run_until(b.now - T0 + wall_gap_s)
        for m in list(b.got):
            if m.get_type() == "PARAM_REQUEST_READ":
                sent.append((t_ms, m.param_id))
                b.send(mavlink.MAVLink_param_value_message(
                    m.param_id.encode(), VEHICLE_PARAMS[m.param_id], mavlink.MAV_PARAM_TYPE_REAL32,
                    len(VEHICLE_PARAMS), 0))
            elif m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                sent.append((t_ms, "arm"))
                armed = True
            elif m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_SET_MODE:
                sent.append((t_ms, "offboard"))
                offboard = True
        if armed:
            b.send(vehicle_heartbeat(mode=px4.OFFBOARD if offboard else px4.AUTO_LOITER, armed=True))
        if b.core.supervisor.stage is Stage.OFFBOARD:
            return sent
    raise AssertionError(f"never in offboard: {sent}")


def test_in_lockstep_the_vehicle_is_asked_for_its_parameters_arming_and_offboard_at_the_same_ticks_whatever_the_wall_time():
    # A lockstep SITL steps only once every daemon has answered, so what the daemon asks on a
    # tick the vehicle takes before its next one; asked on the wall clock, the tick would
    # depend on how fast the machine runs, and two runs would differ from the start
    fast, slow = _engaged_at_tick(0.0005), _engaged_at_tick(0.3)
    assert fast == slow
    assert [what for _, what in fast][-2:] == ["arm", "offboard"]
