"""The SITL's pure parts on explicit time: modes and failsafe, routing, parameters, message
schedules, the lockstep gate."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as ml

from cloudtrack.mavio.codec import DropReason
from cloudtrack.scenario import SensorConfig, VehicleConfig
from sitl.clock import MIN_RESEND_S, LockstepGate, Presence
from sitl.modes import CommandRefused, FlightModes, Mode, RateSetpoint
from sitl.params import NAMES, ParamError, ParamTable
from sitl.routing import Link, Route, route
from sitl.streams import MessageSchedule

TIMEOUT_US = 500_000


def _streaming(t_us: int) -> FlightModes:
    m = FlightModes()
    m.arm(True)
    m.setpoint = RateSetpoint((0.0, 0.0, 0.1), 0.5, t_us)
    return m


def test_offboard_is_refused_until_armed_and_streaming():
    m = FlightModes()
    with pytest.raises(CommandRefused, match="not armed") as exc:
        m.request(Mode.OFFBOARD, 0, TIMEOUT_US)
    assert exc.value.result == ml.MAV_RESULT_TEMPORARILY_REJECTED
    m.arm(True)
    with pytest.raises(CommandRefused, match="no setpoints"):
        m.request(Mode.OFFBOARD, 0, TIMEOUT_US)
    m.setpoint = RateSetpoint((0.0, 0.0, 0.0), 0.5, 0)
    with pytest.raises(CommandRefused, match="no setpoints"):  # a stale one does not count
        m.request(Mode.OFFBOARD, TIMEOUT_US + 1, TIMEOUT_US)
    assert m.request(Mode.OFFBOARD, TIMEOUT_US, TIMEOUT_US).mode is Mode.OFFBOARD
    assert m.custom_mode == 6 << 16


def test_failsafe_fires_once_the_newest_setpoint_is_older_than_the_timeout():
    m = _streaming(1_000_000)
    m.request(Mode.OFFBOARD, 1_000_000, TIMEOUT_US)
    assert m.update(1_000_000 + TIMEOUT_US, TIMEOUT_US) is None
    t = m.update(1_000_000 + TIMEOUT_US + 10_000, TIMEOUT_US)
    assert t is not None and t.mode is Mode.HOLD and t.text.startswith("Failsafe")
    assert (m.mode, m.failsafe, m.system_status) == (Mode.HOLD, True, ml.MAV_STATE_CRITICAL)
    assert m.update(5_000_000, TIMEOUT_US) is None  # said once
    m.request(Mode.HOLD, 5_000_000, TIMEOUT_US)  # a commanded mode clears it
    assert (m.failsafe, m.system_status) == (False, ml.MAV_STATE_ACTIVE)


def test_disarming_leaves_offboard_and_the_armed_flag_follows():
    m = _streaming(0)
    m.request(Mode.OFFBOARD, 0, TIMEOUT_US)
    assert m.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED
    assert m.arm(False).mode is Mode.HOLD
    assert not m.base_mode & ml.MAV_MODE_FLAG_SAFETY_ARMED
    assert m.system_status == ml.MAV_STATE_STANDBY


K = 3  # the vehicle's system id
C, G = Link.COMPANION, Link.GCS


@pytest.mark.parametrize("link, source, target, expected", [
    (G, (255, 190), None, Route(True, forward=C)),                  # HEARTBEAT: both
    (G, (255, 190), (K, 1), Route(True)),                            # for the autopilot
    (G, (255, 190), (K, 0), Route(True, forward=C)),                 # for every component
    (G, (255, 190), (K, 191), Route(False, forward=C)),              # for the companion
    (G, (255, 190), (2, 1), Route(False, drop=DropReason.MIS_TARGETED)),
    (G, (255, 190), (K, 55), Route(False, drop=DropReason.MIS_TARGETED)),
    (C, (K, 191), (255, 190), Route(False, forward=G)),              # COMMAND_ACK to the GCS
    (C, (K, 191), (K, 1), Route(True)),                              # SET_ATTITUDE_TARGET
    (C, (K, 191), (K, 191), Route(False, drop=DropReason.MIS_TARGETED)),
    (C, (K, 1), None, Route(False, drop=DropReason.ECHO)),           # our own, reflected
    (G, (K, 191), None, Route(False, drop=DropReason.ECHO)),         # companion's, looped back
])
def test_routing_between_the_two_links(link, source, target, expected):
    assert route(link, K, source, target) == expected


def _params() -> ParamTable:
    return ParamTable.from_config(VehicleConfig(), SensorConfig(noise_std=0.5), trim_speed_mps=16.0)


def test_params_come_from_the_scenario_and_drive_the_vehicle_model():
    p = _params()
    assert len(p) == len(NAMES) == 10
    assert p.set("CT_DRAG_K", 0.02) == 0.02
    vp = p.vehicle_params()
    assert (vp.drag_coeff_per_m, vp.v_min_mps, vp.omega_max_rps) == (0.02, 10.0, 0.7)


@pytest.mark.parametrize("name, value, why", [
    ("CT_OMEGA_MAX", 0.0, "outside"),
    ("COM_OF_LOSS_T", float("nan"), "outside"),
    ("FW_AIRSPD_MIN", 30.0, "below FW_AIRSPD_MAX"),
    ("FW_AIRSPD_MAX", 12.0, "FW_AIRSPD_TRIM"),
    ("NO_SUCH_PARAM", 1.0, "unknown"),
])
def test_a_refused_param_set_says_why_and_keeps_the_old_value(name, value, why):
    p = _params()
    before = p.items()
    with pytest.raises(ParamError, match=why):
        p.set(name, value)
    assert p.items() == before


def test_schedule_streams_at_intervals_in_table_order_and_follows_set_interval():
    s = MessageSchedule({1: 100, 2: 50, 3: -1})
    assert [s.due(t) for t in (0, 50, 100, 120)] == [[1, 2], [2], [1, 2], []]
    s.set_interval(3, 30, now_us=120)  # a requestable message starts streaming
    assert s.due(120) == [3] and s.due(150) == [2, 3]
    s.set_interval(2, -1, now_us=150)
    s.set_interval(1, 0, now_us=150)  # back to its default, which it has: nothing changes
    assert s.due(180) == [3] and s.due(200) == [1] and s.due(210) == [3] and s.due(220) == []
    with pytest.raises(KeyError):
        s.set_interval(99, 10, now_us=0)


def test_streams_of_one_interval_stay_in_phase_whenever_each_was_asked_for():
    # Given the three tick messages, asked for 50 Hz at three different steps (as separate
    # SET_MESSAGE_INTERVAL commands may arrive)
    s = MessageSchedule({1: 100_000, 2: 100_000, 3: 100_000})
    for t, msg in ((10_000, 1), (30_000, 2), (70_000, 3)):
        s.due(t)
        s.set_interval(msg, 20_000, now_us=t)
    # Then from the last request on they come out together, on the 20 ms grid
    fired = {t: s.due(t) for t in range(70_000, 200_001, 10_000)}
    assert {t: ids for t, ids in fired.items() if ids} == {
        t: [1, 2, 3] for t in range(80_000, 200_001, 20_000)}


def test_lockstep_gate_waits_for_present_companions_and_gives_up_on_silent_ones():
    g = LockstepGate((1, 2), answer_timeout_s=1.0, startup_timeout_s=5.0, resend_after_s=0.06)
    g.start(0.0)
    g.heard(1, answered=False)
    assert not g.started(4.9) and g.started(5.0)  # 2 was never heard: start without it
    g.tick_sent(0, wall_s=10.0)
    assert g.ready({1: -1, 2: -1}, 10.5) == (False, [])
    assert g.ready({1: 0, 2: -1}, 10.5) == (True, [])  # 2 is not waited for
    g.tick_sent(20, wall_s=11.0)
    assert g.ready({1: 0, 2: -1}, 12.0) == (True, [1])  # 1 missed the timeout
    assert g.presence[1] is Presence.ABSENT
    g.heard(1, answered=False)
    assert g.presence[1] is Presence.ABSENT  # a heartbeat does not bring it back
    g.heard(1, answered=True)
    g.heard(2, answered=False)  # a late starter's first message
    g.tick_sent(40, wall_s=13.0)
    assert g.waiting_for({1: 20, 2: -1}) == [1, 2]


def test_lockstep_gate_resends_an_unanswered_tick_every_resend_period_and_never_advances_early():
    # Given two companions, one of which answered tick 20 ms at once
    g = LockstepGate((1, 2), answer_timeout_s=1.0, startup_timeout_s=5.0, resend_after_s=0.06)
    g.heard(1, answered=True)
    g.heard(2, answered=True)
    g.tick_sent(20, wall_s=10.0)
    answered = {1: 20, 2: 0}
    # Then the other is sent the tick again after each resend period, not before
    assert g.next_deadline_s(answered) == pytest.approx(10.06)
    assert g.resend_due(answered, 10.05) == []
    assert g.resend_due(answered, 10.06) == [2]
    assert g.resend_due(answered, 10.07) == []
    assert g.next_deadline_s(answered) == pytest.approx(10.12)
    # And the sim waits for it until the answer timeout, however many resends that takes
    assert g.ready(answered, 10.99) == (False, [])
    assert g.ready({1: 20, 2: 20}, 10.99) == (True, [])
    assert g.next_deadline_s({1: 20, 2: 20}) == pytest.approx(11.0)  # nobody to resend to


def test_lockstep_resends_after_the_companions_own_answer_time_not_after_a_fixed_period():
    # Given a companion that answers each tick 3 ms after it went out
    g = LockstepGate((1,), answer_timeout_s=1.0, startup_timeout_s=5.0, resend_after_s=0.06)
    g.heard(1, answered=True)
    assert g.resend_interval_s(1) == pytest.approx(0.06), "no answer time yet: the cap"
    t = 10.0
    for tick_ms in range(20, 420, 20):
        g.tick_sent(tick_ms, wall_s=t)
        assert g.ready({1: tick_ms}, t + 0.003) == (True, [])
        t += 0.01
    # Then a lost answer is resent after RFC 6298's srtt + 4 rttvar, some milliseconds, not 60 ms
    assert 0.003 <= g.resend_interval_s(1) < 0.01
    g.tick_sent(420, wall_s=t)
    assert g.resend_due({1: 400}, t + 0.002) == []
    assert g.resend_due({1: 400}, t + 0.01) == [1]
    # And the answer to a resent tick is no time sample (which copy it answers is unknown)
    before = g.resend_interval_s(1)
    assert g.ready({1: 420}, t + 0.9) == (True, [])
    assert g.resend_interval_s(1) == before
    # And the interval never goes below the floor, nor above the configured cap
    slow = LockstepGate((1,), answer_timeout_s=1.0, startup_timeout_s=5.0, resend_after_s=0.06)
    slow.heard(1, answered=True)
    slow.tick_sent(20, wall_s=0.0)
    slow.ready({1: 20}, 0.5)
    assert slow.resend_interval_s(1) == pytest.approx(0.06)
    fast = LockstepGate((1,), answer_timeout_s=1.0, startup_timeout_s=5.0, resend_after_s=0.06)
    fast.heard(1, answered=True)
    for i in range(50):
        fast.tick_sent(20 * (i + 1), wall_s=float(i))
        fast.ready({1: 20 * (i + 1)}, float(i) + 1e-6)
    assert fast.resend_interval_s(1) == pytest.approx(MIN_RESEND_S)
