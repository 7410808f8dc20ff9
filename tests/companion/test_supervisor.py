"""The companion's side of the vehicle as a pure state machine on explicit (wall) time:
parameters, telemetry rates, arming, OFFBOARD, failsafes, link loss, hold on the way out."""

import pytest

from cloudtrack.mavio import px4
from cloudtrack.mavio.dialects import load
from cloudtrack.scenario import VehicleConfig
from companion.vehicle.flavour import Px4BodyRates
from companion.vehicle.params import ATTEMPTS, REQUESTED_PARAMS, RETRY_S
from companion.vehicle.supervisor import (COMMAND_RETRY_S, INTERVAL_TRIES, TELEMETRY_GIVE_UP_S,
                                          TELEMETRY_SILENCE_S, Stage, Supervisor)

M = load()
K = 2


class FromVehicle:
    """Messages as the vehicle's codec would deliver them (source system K, component 1)."""

    mav = M.MAVLink(None, srcSystem=K, srcComponent=1)

    @classmethod
    def _stamp(cls, msg):
        return cls.mav.decode(bytearray(msg.pack(cls.mav)))

    @classmethod
    def heartbeat(cls, armed=False, mode=px4.AUTO_LOITER, status=M.MAV_STATE_STANDBY):
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
        return cls._stamp(M.MAVLink_heartbeat_message(M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_PX4,
                                                      base, mode, status, 3))

    @classmethod
    def param(cls, name, value):
        return cls._stamp(M.MAVLink_param_value_message(name.encode(), value, 9, 9, 0))

    @classmethod
    def ack(cls, command, result=M.MAV_RESULT_ACCEPTED):
        return cls._stamp(M.MAVLink_command_ack_message(command, result, 0, 0, K, 191))


VALUES = {"FW_AIRSPD_MIN": 11.0, "FW_AIRSPD_MAX": 24.0, "FW_P_LIM_MAX": 25.0, "CT_OMEGA_MAX": 0.6,
          "NAV_LOITER_RAD": 90.0, "FW_AIRSPD_TRIM": 16.0,
          "CT_THR_ACC": 7.5, "CT_DRAG_K": 0.012, "COM_OF_LOSS_T": 0.4}


def supervisor(arm=True):
    return Supervisor(M, Px4BodyRates(M, K), K, VehicleConfig(), rate_hz=50.0, link_timeout_s=2.0,
                      arm=arm)


def commands(msgs):
    return [(m.command, m.param1, m.param2, m.param3) for m in msgs if m.get_type() == "COMMAND_LONG"]


def fed(s, now, ready):
    """The poll of a vehicle whose telemetry flows (a tick just assembled)."""
    s.note_telemetry(now)
    return s.poll(now, ready)


def ready_to_fly(s, now=0.0):
    s.on_message(FromVehicle.heartbeat(), now)
    s.poll(now, False)
    for name, value in VALUES.items():
        s.on_message(FromVehicle.param(name, value), now)
    rates = [m for m in s.poll(now, False) if m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL]
    for _ in rates:
        s.on_message(FromVehicle.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL), now)
    for _ in range(s.min_setpoints):
        s.note_setpoint()


def test_waits_for_the_vehicles_heartbeat_then_asks_for_its_parameters_by_name():
    s = supervisor()
    assert s.poll(0.0, True) == []
    other = FromVehicle.heartbeat()
    other._header.srcSystem = K + 1
    s.on_message(other, 0.0)
    assert s.stage is Stage.WAIT_VEHICLE, "another system's vehicle is not ours"
    s.on_message(FromVehicle.heartbeat(), 0.1)
    sent = s.poll(0.1, True)
    assert sorted(m.param_id for m in sent) == sorted(REQUESTED_PARAMS)
    assert all((m.target_system, m.target_component, m.param_index) == (K, 1, -1) for m in sent)
    assert s.poll(0.1 + RETRY_S / 2, True) == [], "not asked again before the retry interval"
    for name, value in VALUES.items():
        s.on_message(FromVehicle.param(name, value), 0.2)
    assert s.stage is Stage.STANDBY
    p = s.params
    assert (p.v_min_mps, p.v_max_mps, p.flight_path_max_deg, p.omega_max_rps, p.thrust_accel_mps2,
            p.drag_coeff_per_m, p.setpoint_timeout_s) == pytest.approx(
                (11.0, 24.0, 25.0, 0.6, 7.5, 0.012, 0.4), rel=1e-6)
    rates = commands(s.poll(0.3, False))
    assert sorted(r[1] for r in rates) == [M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                                           M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                           M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT]
    assert {(r[0], r[2]) for r in rates} == {(M.MAV_CMD_SET_MESSAGE_INTERVAL, 20000.0)}


def test_a_parameter_the_vehicle_lacks_comes_from_the_scenario_after_the_retries():
    s = supervisor()
    s.on_message(FromVehicle.heartbeat(), 0.0)
    t = 0.0
    for name, value in VALUES.items():
        if name != "CT_THR_ACC":
            s.on_message(FromVehicle.param(name, value), t)
    asked = 0
    while s.stage is Stage.PARAMS:
        asked += sum(m.get_type() == "PARAM_REQUEST_READ" for m in s.poll(t, False))
        t += RETRY_S
        assert t < 10
    assert asked == ATTEMPTS
    assert s.params.thrust_accel_mps2 == VehicleConfig().thrust_accel_mps2
    assert s.params.v_min_mps == 11.0


def test_a_parameter_outside_its_scenario_range_is_refused_and_asked_again(caplog):
    # Given a vehicle that answers FW_AIRSPD_MAX = 0 m/s (outside vehicle.v_max's [1, 100])
    s = supervisor()
    s.on_message(FromVehicle.heartbeat(), 0.0)
    for name, value in VALUES.items():
        s.on_message(FromVehicle.param(name, 0.0 if name == "FW_AIRSPD_MAX" else value), 0.0)
    # Then the laws do not start on it: the daemon asks again, and in the end flies the scenario's
    assert s.stage is Stage.PARAMS
    assert "FW_AIRSPD_MAX: must be >= 1, got 0" in caplog.text
    t = 0.0
    while s.stage is Stage.PARAMS:
        s.poll(t, False)
        t += RETRY_S
        assert t < 10
    assert s.params.v_max_mps == VehicleConfig().v_max_mps
    assert s.params.airframe == VehicleConfig().airframe


def test_parameters_in_range_each_but_contradicting_are_refused_together(caplog):
    # Given a vehicle whose stall speed is above its top speed, each within its own range
    s = supervisor()
    s.on_message(FromVehicle.heartbeat(), 0.0)
    for name, value in {**VALUES, "FW_AIRSPD_MIN": 30.0, "FW_AIRSPD_MAX": 20.0}.items():
        s.on_message(FromVehicle.param(name, value), 0.0)
    # Then the supervisor does not crash: the laws fly the scenario's airframe, and it says why
    assert s.stage is not Stage.PARAMS
    assert (s.params.v_min_mps, s.params.v_max_mps) == (VehicleConfig().v_min_mps, VehicleConfig().v_max_mps)
    assert "vehicle parameters refused together" in caplog.text


def test_arms_then_switches_to_offboard_only_once_setpoints_stream_and_the_laws_are_ready():
    s = supervisor(arm=True)
    ready_to_fly(s)
    assert commands(fed(s, 1.0, ready=False)) == []
    assert commands(fed(s, 1.0, ready=True)) == [(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0, 0.0)]
    assert commands(fed(s, 1.5, ready=True)) == [], "the arm command is repeated only after 1 s"
    s.on_message(FromVehicle.heartbeat(armed=True), 1.6)
    assert commands(fed(s, 1.6, ready=True)) == [(M.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0)]
    assert s.stage is Stage.ENGAGING
    s.on_message(FromVehicle.heartbeat(armed=True, mode=px4.OFFBOARD, status=M.MAV_STATE_ACTIVE), 1.7)
    assert s.stage is Stage.OFFBOARD


def test_without_arm_it_waits_for_someone_else_to_arm_the_vehicle():
    s = supervisor(arm=False)
    ready_to_fly(s)
    assert commands(fed(s, 1.0, ready=True)) == []
    assert s.stage is Stage.STANDBY
    s.on_message(FromVehicle.heartbeat(armed=True), 2.0)
    assert commands(fed(s, 2.0, ready=True)) == [(M.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0)]


def flying():
    s = supervisor()
    ready_to_fly(s)
    s.on_message(FromVehicle.heartbeat(armed=True), 0.5)
    fed(s, 0.5, True)
    s.on_message(FromVehicle.ack(M.MAV_CMD_DO_SET_MODE), 0.6)
    assert s.stage is Stage.OFFBOARD
    return s


def test_a_failsafe_out_of_offboard_is_taken_back_an_operators_mode_change_is_not():
    s = flying()
    s.on_message(FromVehicle.heartbeat(armed=True, status=M.MAV_STATE_CRITICAL), 1.0)
    assert s.stage is Stage.STANDBY
    assert commands(fed(s, 1.0, True)) == [(M.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0)]

    s = flying()
    s.on_message(FromVehicle.heartbeat(armed=True, status=M.MAV_STATE_ACTIVE), 1.0)
    assert s.stage is Stage.OVERRIDDEN
    assert commands(fed(s, 1.0, True)) == [] and commands(fed(s, 5.0, True)) == []


def test_a_silent_vehicle_is_a_lost_link_and_its_return_a_new_epoch():
    s = flying()
    s.on_message(FromVehicle.heartbeat(armed=True, mode=px4.OFFBOARD), 3.0)
    fed(s, 4.9, True)
    assert s.link_up, "2 s of silence is not yet a lost link"
    fed(s, 5.1, True)
    assert s.stage is Stage.WAIT_VEHICLE and not s.link_up
    s.on_message(FromVehicle.heartbeat(armed=True, mode=px4.OFFBOARD), 9.0)
    assert s.link_epoch == 2 and s.stage is Stage.PARAMS


def test_shutdown_puts_a_flying_vehicle_in_hold_and_waits_for_the_ack():
    s = flying()
    assert commands(s.shutdown(2.0)) == [(M.MAV_CMD_DO_SET_MODE, 1.0, 4.0, 3.0)]
    assert not s.hold_acknowledged
    s.on_message(FromVehicle.ack(M.MAV_CMD_DO_SET_MODE), 2.1)
    assert s.hold_acknowledged
    assert supervisor().shutdown(0.0) == [], "a vehicle that was never ours is left alone"


@pytest.mark.parametrize("result", [M.MAV_RESULT_DENIED, M.MAV_RESULT_TEMPORARILY_REJECTED])
def test_a_refused_offboard_is_logged_and_retried(result, caplog):
    s = supervisor()
    ready_to_fly(s)
    s.on_message(FromVehicle.heartbeat(armed=True), 0.5)
    fed(s, 0.5, True)
    s.on_message(FromVehicle.ack(M.MAV_CMD_DO_SET_MODE, result), 0.6)
    assert "vehicle refused offboard" in caplog.text
    assert s.stage is Stage.ENGAGING
    assert commands(fed(s, 1.6, True)) == [(M.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0)]


def test_silent_telemetry_is_asked_for_again_then_the_vehicle_is_handed_to_its_hold():
    s = flying()
    s.note_telemetry(1.0)
    assert commands(s.poll(1.0 + TELEMETRY_SILENCE_S - 0.05, True)) == []
    asked = []
    t = 1.0 + TELEMETRY_SILENCE_S
    while s.stage is Stage.OFFBOARD:
        s.on_message(FromVehicle.heartbeat(armed=True, mode=px4.OFFBOARD), t)  # the link lives
        asked.append((t, [c[0] for c in commands(s.poll(t, True))]))
        t += 0.05
    interval, request = M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE
    rounds = [(at, kinds) for at, kinds in asked if interval in kinds or request in kinds]
    assert [kinds for _, kinds in rounds[:INTERVAL_TRIES]] == [[interval] * 3] * INTERVAL_TRIES
    assert rounds[INTERVAL_TRIES][1] == [request] * 3, "then REQUEST_MESSAGE of each message"
    assert all(b - a >= COMMAND_RETRY_S - 1e-9 for (a, _), (b, _) in zip(rounds, rounds[1:]))
    assert s.stage is Stage.STARVED and M.MAV_CMD_DO_SET_MODE in asked[-1][1]
    assert asked[-1][0] - 1.0 >= TELEMETRY_GIVE_UP_S - 1e-9
    hold = [c for c in commands(s.shutdown(t)) if c[0] == M.MAV_CMD_DO_SET_MODE]
    assert hold == [] , "already in its own hold: nothing more to ask on the way out"


def test_a_starved_vehicle_is_taken_back_once_its_telemetry_flows_again():
    s = flying()
    s.note_telemetry(1.0)
    t = 1.0
    while s.stage is not Stage.STARVED:
        t += 0.05
        s.on_message(FromVehicle.heartbeat(armed=True, mode=px4.OFFBOARD), t)
        s.poll(t, True)
    s.on_message(FromVehicle.ack(M.MAV_CMD_DO_SET_MODE), t)
    s.on_message(FromVehicle.heartbeat(armed=True, mode=px4.AUTO_LOITER), t + 0.1)
    s.note_telemetry(t + 0.2)
    assert s.stage is Stage.STANDBY
    modes = [c for c in commands(s.poll(t + 0.2, True)) if c[0] == M.MAV_CMD_DO_SET_MODE]
    assert modes == [(M.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0)], "offboard again"


def test_the_telemetry_rates_are_asked_for_again_until_every_request_is_acknowledged():
    s = supervisor()
    s.on_message(FromVehicle.heartbeat(), 0.0)
    s.poll(0.0, False)
    for name, value in VALUES.items():
        s.on_message(FromVehicle.param(name, value), 0.0)
    interval = M.MAV_CMD_SET_MESSAGE_INTERVAL
    first = [c for c in commands(s.poll(0.0, False)) if c[0] == interval]
    assert len(first) == 3
    s.on_message(FromVehicle.ack(interval), 0.1)  # two of the three were lost
    s.note_telemetry(0.5)
    assert commands(s.poll(0.5, False)) == []
    again = [c for c in commands(s.poll(1.0, False)) if c[0] == interval]
    assert again == first, "all three asked for again after the retry interval"
    for _ in range(3):
        s.on_message(FromVehicle.ack(interval), 1.1)
    s.note_telemetry(2.5)
    assert commands(s.poll(2.5, False)) == [], "all acknowledged: no more"
