"""Whom the vehicle obeys (issue 13): the companion bound at link-up, setpoints in bounds,
stream commands that cannot starve the companion; and a seeded fuzz of valid-but-hostile
messages on both links (NaN, inf, huge stamps, forged ids and addresses, forged setpoints).
In memory on explicit sim time (the fleet), and once over UDP in lockstep."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SCENARIO as SCENARIO_FILE
from conftest import RawClient, TickAnswerer
from pymavlink.dialects.v20 import common as ml

from cloudtrack.scenario import load_scenario
from sitl.config import SitlOptions, plan_ports
from sitl.fleet import Fleet
from sitl.guard import RATE_BOUND_FACTOR, REBIND_AFTER_US
from sitl.routing import Link

SCENARIO = load_scenario(SCENARIO_FILE)
COMPANION = ("127.0.0.1", 14540)
IMPOSTOR = ("10.0.0.66", 14540)
GCS = ("127.0.0.1", 14550)
OMEGA_MAX = SCENARIO.vehicle.omega_max_rps


class _Peer:
    """A MAVLink sender at an address, in memory."""

    def __init__(self, fleet: Fleet, sysid: int, compid: int, address, link: Link = Link.COMPANION):
        self.fleet, self.address, self.link = fleet, address, link
        self.mav = ml.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    def send(self, msg) -> list:
        frame = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        parser = ml.MAVLink(None)
        out = []
        for _, link, data in self.fleet.receive(1, self.link, frame, self.address):
            out += [(link, m) for m in parser.parse_buffer(data) or []]
        return out

    def heartbeat(self) -> list:
        return self.send(self.mav.heartbeat_encode(ml.MAV_TYPE_ONBOARD_CONTROLLER,
                                                   ml.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def setpoint(self, p, q, r, thrust, t_ms=None) -> list:
        t_ms = self.fleet.t_us // 1000 if t_ms is None else t_ms
        return self.send(self.mav.set_attitude_target_encode(t_ms, 1, 1, 128, [1, 0, 0, 0],
                                                             p, q, r, thrust))

    def command(self, command: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        acks = [m for _, m in self.send(self.mav.command_long_encode(1, 1, command, 0, *p))
                if m.get_type() == "COMMAND_ACK"]
        return acks[0].result if acks else None


def _flying() -> tuple[Fleet, _Peer]:
    """A vehicle in OFFBOARD, its companion bound, setpoint (0, 0, 0.1) at throttle 0.5."""
    opts = SitlOptions(SCENARIO, (1,), plan_ports((1,)), clock="lockstep", duration_s=600.0)
    fleet = Fleet.from_options(opts)
    fleet.start()
    c = _Peer(fleet, 1, 191, COMPANION)
    c.heartbeat()
    c.setpoint(0.0, 0.0, 0.1, 0.5)
    assert c.command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ml.MAV_RESULT_ACCEPTED
    assert c.command(ml.MAV_CMD_DO_SET_MODE, 1, 6) == ml.MAV_RESULT_ACCEPTED
    return fleet, c


def _f32(values) -> tuple[float, ...]:
    """Values as they travel in MAVLink's float fields."""
    return tuple(float(np.float32(v)) for v in values)


def _obeyed(fleet: Fleet):
    sp = fleet.by_system_id[1].command()
    return None if sp is None else (*sp.rates_rps, sp.throttle)


def test_an_impostor_with_the_companions_ids_but_another_address_is_not_obeyed():
    fleet, c = _flying()
    ep = fleet.by_system_id[1]
    impostor = _Peer(fleet, 1, 191, IMPOSTOR)
    impostor.heartbeat()  # cannot take the binding over
    impostor.setpoint(0.0, 0.3, -0.4, 1.0)
    assert impostor.command(ml.MAV_CMD_COMPONENT_ARM_DISARM, 0) is None  # not even answered
    impostor.send(impostor.mav.param_set_encode(1, 1, b"CT_OMEGA_MAX", 0.01, 9))
    assert _obeyed(fleet) == _f32((0.0, 0.0, 0.1, 0.5)) and ep.modes.armed
    assert ep.params["CT_OMEGA_MAX"] == OMEGA_MAX
    assert ep.counters.forged == 3 and ep.setpoints_refused == 1
    c.setpoint(0.0, 0.0, 0.2, 0.6)  # the companion still is
    assert _obeyed(fleet) == _f32((0.0, 0.0, 0.2, 0.6))


def test_setpoints_are_refused_from_the_ground_station_link_and_other_ids_on_the_companion_port():
    fleet, c = _flying()
    ep = fleet.by_system_id[1]
    _Peer(fleet, 255, 190, GCS, Link.GCS).setpoint(0.0, 0.0, -0.3, 0.9)
    _Peer(fleet, 1, 192, COMPANION).setpoint(0.0, 0.0, -0.3, 0.9)  # same host, another component
    assert _obeyed(fleet) == _f32((0.0, 0.0, 0.1, 0.5)) and ep.counters.forged == 2


def test_a_new_companion_binds_only_after_the_bound_one_has_been_silent_for_the_rebind_time():
    fleet, c = _flying()
    other = _Peer(fleet, 1, 191, ("127.0.0.1", 24540))  # the daemon restarted on another port
    while fleet.t_us < REBIND_AFTER_US:
        fleet.step()
    other.heartbeat()
    other.setpoint(0.0, 0.0, 0.3, 0.5)
    assert fleet.by_system_id[1].counters.forged == 1  # silent for exactly the rebind time
    fleet.step()
    other.heartbeat()
    other.setpoint(0.0, 0.0, 0.3, 0.5)
    c.setpoint(0.0, 0.0, 0.1, 0.5)  # and the old address is now the stranger
    assert fleet.by_system_id[1].counters.forged == 2
    assert fleet.by_system_id[1].binding.peer.address == ("127.0.0.1", 24540)


@pytest.mark.parametrize("values", [
    (math.nan, 0.0, 0.1, 0.5), (0.0, math.inf, 0.1, 0.5), (0.0, 0.0, 0.1, -math.inf),
    (0.0, 0.0, 1.01 * RATE_BOUND_FACTOR * OMEGA_MAX, 0.5), (0.0, 0.0, 0.1, -0.01),
    (0.0, 0.0, 0.1, 1.01), (3e38, 0.0, 0.0, 0.5),
])
def test_a_setpoint_out_of_bounds_never_reaches_the_physics(values):
    fleet, c = _flying()
    c.setpoint(*values)
    ep = fleet.by_system_id[1]
    assert ep.counters.out_of_range == 1 and _obeyed(fleet) == _f32((0.0, 0.0, 0.1, 0.5))
    fleet.step()
    assert np.isfinite(fleet.state.pos_ned_m).all() and np.isfinite(fleet.state.speed_mps).all()


def test_a_setpoint_at_the_rate_bound_is_obeyed_and_saturated_by_the_airframe():
    fleet, c = _flying()
    c.setpoint(0.0, 0.0, RATE_BOUND_FACTOR * OMEGA_MAX, 1.0)
    assert _obeyed(fleet) == _f32((0.0, 0.0, RATE_BOUND_FACTOR * OMEGA_MAX, 1.0))
    fleet.step()
    assert fleet._rates[0, 2] == pytest.approx(OMEGA_MAX)


def test_a_stamp_from_the_future_answers_no_tick():
    fleet, c = _flying()
    c.setpoint(0.0, 0.0, 0.1, 0.5, t_ms=0xFFFFFF00)
    assert fleet.by_system_id[1].answered_tick_ms == fleet.t_us // 1000


def test_an_interval_faster_than_the_physics_step_is_denied_and_counted():
    fleet, c = _flying()
    result = c.command(ml.MAV_CMD_SET_MESSAGE_INTERVAL, ml.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 5)
    assert result == ml.MAV_RESULT_DENIED
    assert fleet.by_system_id[1].counters.out_of_range == 1


def _hostile(rng: np.random.Generator, mav, t_ms: int):
    """One valid MAVLink message with a hostile value or a forged purpose."""
    bad = [math.nan, math.inf, -math.inf, 3e38, -3e38, 1e9]
    pick = int(rng.integers(0, 6))
    x = float(rng.choice(bad))
    if pick == 0:
        v = [0.0, 0.0, 0.1, 0.5]
        v[int(rng.integers(0, 4))] = x
        return mav.set_attitude_target_encode(t_ms, 1, 1, 128, [1, 0, 0, 0], *v)
    if pick == 1:  # a finite setpoint that would steer the vehicle away
        return mav.set_attitude_target_encode(int(rng.integers(0, 2**32)), 1, 1, 128,
                                              [1, 0, 0, 0], 0.0, 0.4, -0.6, 1.0)
    if pick == 2:  # stop or starve the companion's tick telemetry
        msg_id = int(rng.choice([ml.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                 ml.MAVLINK_MSG_ID_ATTITUDE_QUATERNION]))
        return mav.command_long_encode(1, 1, ml.MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(msg_id),
                                       float(rng.choice([-1.0, 3e9, 1.0, x])), 0, 0, 0, 0, 0)
    if pick == 3:
        return mav.command_long_encode(1, 1, ml.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0.0, 21196.0,
                                       0, 0, 0, 0, 0)
    if pick == 4:
        return mav.param_set_encode(1, 1, b"CT_OMEGA_MAX", x, 9)
    return mav.command_long_encode(1, 1, ml.MAV_CMD_DO_SET_MODE, 0, 1.0, x, 0, 0, 0, 0, 0)


def test_a_seeded_fuzz_of_hostile_messages_on_both_links_obeys_none_and_telemetry_flows():
    # Given a vehicle flying its companion's setpoints, in lockstep order (answer, then step)
    fleet, c = _flying()
    ep = fleet.by_system_id[1]
    rng = np.random.default_rng(13)
    senders = [_Peer(fleet, 1, 191, IMPOSTOR),                      # the companion's ids
               _Peer(fleet, 1, 191, ("127.0.0.1", 14541)),          # ... from the next port
               _Peer(fleet, 7, 191, COMPANION),                     # another system's daemon
               _Peer(fleet, 255, 190, GCS, Link.GCS),               # the ground-station side
               c]                                                    # and the companion itself
    good, telemetry, n_hostile = set(), 0, 0
    for tick in range(500):  # 10 s of sim time
        for _ in range(8):
            sender = senders[int(rng.integers(0, len(senders)))]
            msg = _hostile(rng, sender.mav, fleet.t_us // 1000)
            if sender in (c, senders[3]) and msg.get_msgId() == ml.MAVLINK_MSG_ID_COMMAND_LONG:
                continue  # the companion and, unsigned, a ground station may arm and set modes
            if sender is c and msg.get_msgId() != ml.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
                continue  # the companion may set parameters and rates
            if sender is c and math.isfinite(msg.thrust + msg.body_pitch_rate):
                continue  # and fly where it likes: only its non-finite setpoints are hostile
            sender.send(msg)
            n_hostile += 1
            assert _obeyed(fleet) in good | {_f32((0.0, 0.0, 0.1, 0.5))}
        sp = (0.0, 0.01 * math.sin(tick / 30), 0.1 + 0.05 * math.cos(tick / 40), 0.5)
        c.setpoint(*sp)
        good.add(_f32(sp))
        assert _obeyed(fleet) == _f32(sp)
        for _ in range(2):
            for _, link, data in fleet.step():
                msgs = ml.MAVLink(None).parse_buffer(data) or []
                telemetry += sum(link is Link.COMPANION and m.get_type() == "LOCAL_POSITION_NED"
                                 for m in msgs)
    # Then nothing hostile was obeyed, the vehicle stayed armed in OFFBOARD, every tick's
    # telemetry went out and every value in the physics stayed finite
    assert n_hostile > 2500
    assert ep.modes.armed and ep.command() is not None and telemetry == 500
    assert ep.params["CT_OMEGA_MAX"] == OMEGA_MAX
    assert np.isfinite(fleet.state.pos_ned_m).all() and np.isfinite(fleet._rates).all()
    assert ep.counters.forged > 0 and ep.counters.out_of_range > 0
    assert ep.answered_tick_ms <= fleet.t_us // 1000


async def test_over_udp_an_impostor_can_neither_stop_the_telemetry_nor_steer_in_lockstep(start_sitl):
    # Given a vehicle in lockstep with its companion
    sitl = await start_sitl()
    c = sitl.companions[1]
    answerer = TickAnswerer(c, 1, lambda t: (0.0, 0.0, 0.1, 0.5))
    await c.wait_for(lambda m: len(answerer.ticks) >= 5)
    # When an impostor with the companion's ids stops its telemetry and sends setpoints
    impostor = await RawClient.open(1, 191)
    addr = sitl.address(1, Link.COMPANION)
    try:
        impostor.send(impostor.mav.command_long_encode(1, 1, ml.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                             ml.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1,
                                             0, 0, 0, 0, 0), addr)
        for t in range(0, 2000, 20):
            impostor.send(impostor.mav.set_attitude_target_encode(
                t, 1, 1, 128, [1, 0, 0, 0], 0.0, 0.0, -0.5, 1.0), addr)
        ep = sitl.endpoint(1)
        n = len(answerer.ticks)
        # Then the ticks go on (the telemetry flows) and none of its setpoints was obeyed
        await c.wait_for(lambda m: len(answerer.ticks) >= n + 50 and ep.counters.forged >= 101)
        positions = c.of_type("LOCAL_POSITION_NED")
        assert positions[-1].time_boot_ms >= answerer.ticks[n + 49]
        assert ep.counters.forged == 101 and ep.modes.setpoint.rates_rps == _f32((0.0, 0.0, 0.1))
        assert impostor.messages == []  # and nothing was sent to it
    finally:
        impostor.close()
