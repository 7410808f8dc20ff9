"""The daemon's pure core, several nodes in memory on explicit time (tests/companion/harness):
who leads, what a takeover does to the leader, determinism, hand-off requests."""

import math

import numpy as np
import pytest

from cloudtrack.scenario import load_scenario
from companion import node as node_module
from companion.node import EVENT_REPEAT_S, EVENT_REPEATS
from companion.control import mission, orchestration
from companion.control.mission import Phase
from companion.control.tick import leader_from_vehicle
from companion.swarm.groups import START_WAIT_FACTOR
from companion.swarm.neighbours import NeighbourTable
from companion.swarm.wire import GroupBroadcast, MemberState
from tests.companion.harness import Swarm

TRIO = load_scenario("tests/companion/scenarios/trio.toml")


def leader_nodes(swarm, alive=(1, 2, 3)):
    return sorted(k for k, n in swarm.nodes.items() if n.leading is not None and k in alive)


def test_nobody_leads_while_listening_then_the_lowest_starts_the_mission():
    swarm = Swarm(TRIO, leader_timeout_s=1.0)
    swarm.run_until(0.96)
    assert leader_nodes(swarm) == []
    assert not any(o.flying for outs in swarm.outputs.values() for o in outs)
    swarm.run_until(1.2)
    assert leader_nodes(swarm) == [1]
    assert all(swarm.outputs[k][-1].flying for k in (1, 2, 3))
    assert all(swarm.nodes[k].group.members == (1, 2, 3) for k in (1, 2, 3))


def test_the_lowest_id_starts_the_mission_whichever_daemon_comes_up_first():
    swarm = Swarm(TRIO, leader_timeout_s=1.0)
    swarm.run_until(1.5, alive={2, 3})  # UAV 1's daemon comes up 1.5 s after the others'
    assert leader_nodes(swarm) == [], "node 2 waits for UAV 1 rather than start the mission"
    swarm.run_until(3.0)
    assert leader_nodes(swarm) == [1]
    assert not any(o.broadcasts for k in (2, 3) for o in swarm.outputs[k]), "only node 1 led"


def test_without_a_member_ever_heard_the_lowest_alive_starts_after_the_start_wait():
    swarm = Swarm(TRIO, leader_timeout_s=1.0)
    wait_s = START_WAIT_FACTOR * 1.0
    swarm.run_until(wait_s - 0.1, alive={2, 3})
    assert leader_nodes(swarm) == []
    swarm.run_until(wait_s + 0.2, alive={2, 3})
    assert leader_nodes(swarm, alive={2, 3}) == [2]


def test_the_same_run_whatever_order_the_nodes_tick_and_hear_each_other_in():
    a, b = Swarm(TRIO), Swarm(TRIO)
    for _ in range(150):  # 6 s: start, leader broadcasts, avoidance between all three
        a.step(order=[1, 2, 3])
        b.step(order=[3, 1, 2])
    np.testing.assert_array_equal(a.state.pos_ned_m, b.state.pos_ned_m)
    for k in (1, 2, 3):
        ra = np.array([o.rates_rps for o in a.outputs[k]])
        rb = np.array([o.rates_rps for o in b.outputs[k]])
        np.testing.assert_array_equal(ra, rb)


def test_a_silent_leader_node_is_replaced_by_the_next_member_without_a_jump_in_the_leader():
    swarm = Swarm(TRIO, leader_timeout_s=1.0)
    swarm.run_until(4.0)
    assert leader_nodes(swarm) == [1]
    start = len(swarm.outputs[3])
    swarm.run_until(7.0, alive={2, 3})
    assert leader_nodes(swarm, alive={2, 3}) == [2]
    # node 3 flew node 1's last state extrapolated, then node 2's broadcasts: the leader's
    # path has no step larger than a tick's travel at its speed
    path = np.array([o.leader.pos_w_m for o in swarm.outputs[3][start:]])
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() < TRIO.guidance.speed_mps * swarm.params.dt_s * 1.001
    assert steps.min() > TRIO.guidance.speed_mps * swarm.params.dt_s * 0.999


def test_a_restarted_daemon_follows_the_running_mission_instead_of_starting_another():
    swarm = Swarm(TRIO, leader_timeout_s=1.0)
    swarm.run_until(4.0)
    swarm.run_until(6.0, alive={2, 3})
    assert leader_nodes(swarm, alive={2, 3}) == [2]
    swarm.restart(1)
    swarm.run_until(9.0)
    assert leader_nodes(swarm) == [2], "the restarted lowest id does not take the group back"
    assert swarm.nodes[1].group.members == (1, 2, 3)
    assert swarm.outputs[1][-1].flying


def test_a_handoff_request_is_checked_then_relayed_to_the_leader_node():
    swarm = Swarm(TRIO)
    assert swarm.nodes[3].request_handoff(2, 0.0) == "this UAV flies no group yet"
    swarm.run_until(2.0)
    assert "not in group 0" in swarm.nodes[3].request_handoff(7, swarm.t_s)
    assert swarm.nodes[3].request_handoff(2, swarm.t_s) is None
    swarm.run_until(2.2)
    assert swarm.nodes[1].leading.requested_holder == 2, "leader node 1 took node 3's relay"
    swarm.run_until(2.4)
    assert swarm.nodes[3].handoff_pending is None, "the relay stops once the group has it"


@pytest.mark.slow
def test_the_requested_uav_holds_and_the_others_fly_on_as_a_new_group():
    swarm = Swarm(TRIO)
    swarm.run_until(2.0)
    swarm.nodes[2].request_handoff(2, swarm.t_s)
    swarm.run_until(46.0)  # converged at 18 s, split when the leader heads the release heading
    holder = swarm.nodes[2].group
    assert holder.phase is Phase.HOLD and holder.members == (2,)
    assert swarm.nodes[2].leading is holder, "the holder leads its own group"
    assert swarm.nodes[1].group.members == (1, 3) and swarm.nodes[3].group.members == (1, 3)
    texts = [t for o in swarm.outputs[2] for t in o.statustext]
    assert any(t.startswith("ct:hold 2 ") for t in texts)


@pytest.mark.slow
def test_a_leader_node_that_stays_hands_its_group_to_the_next_member_without_a_jump():
    swarm = Swarm(TRIO)
    swarm.run_until(2.0)
    assert leader_nodes(swarm) == [1]
    swarm.nodes[3].request_handoff(1, swarm.t_s)  # the leader node itself is to stay
    start = len(swarm.outputs[3])
    swarm.run_until(46.0)
    assert swarm.nodes[1].group.phase is Phase.HOLD and swarm.nodes[1].group.members == (1,)
    assert swarm.nodes[2].leading is not None and swarm.nodes[2].leading.members == (2, 3)
    assert "taking over group 0: node 1 left it" in [l for o in swarm.outputs[2] for l in o.log]
    path = np.array([o.leader.pos_w_m for o in swarm.outputs[3][start:]])
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() < TRIO.guidance.speed_mps * swarm.params.dt_s * 1.001


def test_hearing_the_bus_between_ticks_flies_the_same_run_as_hearing_it_at_the_tick():
    at_tick, between = Swarm(TRIO), Swarm(TRIO)
    while at_tick.t_s < 50.0:  # through the convergence and the hand-off
        at_tick.step()
        between.step()
        between.hear_between_ticks()
    np.testing.assert_array_equal(at_tick.state.pos_ned_m, between.state.pos_ned_m)
    for k in (1, 2, 3):
        for a, b in zip(at_tick.outputs[k], between.outputs[k], strict=True):
            assert (a.rates_rps.tobytes(), a.throttle) == (b.rates_rps.tobytes(), b.throttle)
            assert a.member.acc_cmd_ned_mps2.tobytes() == b.member.acc_cmd_ned_mps2.tobytes()
        assert [o.log for o in at_tick.outputs[k]] == [o.log for o in between.outputs[k]]
        assert [o.statustext for o in at_tick.outputs[k]] == [o.statustext for o in between.outputs[k]]
    assert any(t.startswith("ct:hold ") for o in at_tick.outputs[3] for t in o.statustext)


def test_a_tick_heard_ahead_evaluates_neither_the_neighbours_nor_the_formation_target_again(monkeypatch):
    swarm = Swarm(TRIO)
    swarm.run_until(10.0)
    swarm.hear_between_ticks()
    again = []
    for owner, name in ((NeighbourTable, "_evaluate"), (node_module, "desired_state_one")):
        original = getattr(owner, name)
        monkeypatch.setattr(owner, name, lambda *a, f=original, n=name: again.append(n) or f(*a))
    swarm.step()  # nodes 2 and 3 hear node 1's state of this tick at their tick: not used in it
    assert all(swarm.outputs[k][-1].flying for k in (1, 2, 3)) and again == []


def leading_node_at_a_hand_off(requested_holder):
    """Node 1 leads group 0 of TRIO, converged, its leader on the release heading: the group
    splits at this tick. Returns the node, its sample and the leader it leads."""
    swarm = Swarm(TRIO)
    node, sample = swarm.nodes[1], swarm.sample(0)
    leader = orchestration.first_leader(1, sample.pos_ned_m, sample.vel_ned_mps, sample.t_s, swarm.params)
    patch = mission.FoundPatch(np.array([0.0, 0.0, -100.0]), 100.0, 120.0, 3, 0.0)
    node.leading, node.leader = mission.GroupState(
        0, (1, 2, 3), Phase.TRACK, requested_holder=requested_holder,
        pending=mission.PendingRelease(patch, leader.chi)), leader
    return node, sample, leader


def heard_neighbours(swarm, t_ms):
    """Members 2 and 3 of TRIO as heard one tick before t_ms, flying no leader yet."""
    return [MemberState(k, t_ms - 20, swarm.sample(k - 1).pos_ned_m, swarm.sample(k - 1).vel_ned_mps,
                        np.zeros(3), 0.0, math.nan, 0, False) for k in (2, 3)]


@pytest.mark.parametrize("holder", [1, 3])
def test_a_leader_node_makes_the_orchestrations_decisions_at_a_hand_off(holder):
    node, sample, leader = leading_node_at_a_hand_off(holder)
    group = node.leading
    swarm = Swarm(TRIO)
    out = node.tick(sample, heard_neighbours(swarm, sample.t_ms), [])
    expected = orchestration.advance_group(
        group, leader, {1: out.member.formation_error_m, 2: math.nan, 3: math.nan}, sample.t_s,
        node.params, None, states={1: (sample.pos_ned_m, sample.vel_ned_mps)})
    (held,) = expected.split
    sent = {b.group.group_id: b for b in out.broadcasts}
    assert sorted(sent) == [0, holder] and sent[holder].group.members == (holder,)
    assert sent[0].group.members == expected.remaining.group.members
    np.testing.assert_array_equal(sent[0].leader.pos_w_m, expected.remaining.leader.pos_w_m)
    assert sent[holder].leader is None, "a holder's group is sent without a leader: its node leads it"
    mine = held if holder == 1 else expected.remaining
    assert node.leading.members == mine.group.members and node.leading.phase is mine.group.phase
    np.testing.assert_array_equal(node.leader.pos_w_m, mine.leader.pos_w_m)
    assert (node.leader.t_s, node.leader.chi) == (mine.leader.t_s, mine.leader.chi)
    assert [f"t={e.t_s:.1f} s {e.text}" for e in expected.events] == \
        [l for l in out.log if l.startswith("t=")]


def test_a_requested_holder_whose_state_is_not_fresh_is_never_named_holder():
    node, sample, _ = leading_node_at_a_hand_off(3)
    out = node.tick(sample, [], [])  # UAVs 2 and 3 unheard (dead): only node 1 is present
    sent = {b.group.group_id: b for b in out.broadcasts}
    assert sorted(sent) == [0, 1], "the leader node holds itself rather than name a dead UAV"
    assert sent[0].group.members == (2, 3)


def test_a_holder_node_starts_its_own_leader_from_its_own_state_when_its_group_comes_without_one():
    swarm = Swarm(TRIO)
    swarm.run_until(4.0)
    sample = swarm.sample(2)
    swarm.restart(3)  # it hears only its new group's first broadcast (by node 1, which split it)
    node3 = swarm.nodes[3]
    hold = mission.GroupState(3, (3,), Phase.HOLD)
    b = GroupBroadcast(1, hold, None, sample.t_s, True)
    node3.tick(sample, [], [b])
    assert node3.leading.members == (3,)
    np.testing.assert_array_equal(node3.leader.pos_w_m, orchestration.advance_group(
        hold, leader_from_vehicle(sample.pos_ned_m, sample.vel_ned_mps, sample.t_s, swarm.params),
        {3: 0.0}, sample.t_s, swarm.params, None).remaining.leader.pos_w_m)


def head_on_trio():
    """TRIO with UAVs 2 and 3 nose to nose 34 m apart (3 due north of 2, facing it)."""
    from dataclasses import replace
    u2, u3 = TRIO.uavs[1], TRIO.uavs[2]
    return replace(TRIO, uavs=(TRIO.uavs[0],
                               replace(u2, start_heading_deg=0.0),
                               replace(u3, start_position_ned_m=u2.start_position_ned_m + [34.0, 0.0, 0.0],
                                       start_heading_deg=180.0)))


def test_a_node_that_cannot_keep_d_s_flies_the_least_bad_command_and_says_so_once():
    # Given UAVs 2 and 3 nose to nose 34 m apart at 16 m/s: once the nodes fly (after a short
    # leader time-out) no turn within omega_max opens 10 m before they meet
    from cloudtrack.wire import parse_unsafe
    swarm = Swarm(head_on_trio(), leader_timeout_s=0.1)
    # When they fly two seconds
    swarm.run_until(2.0)
    # Then each of them took the least-bad command, counted it once and told the ground station
    for k, other in ((2, 3), (3, 2)):
        outs = swarm.outputs[k]
        assert any(o.unsafe for o in outs)
        events = [parse_unsafe(t) for o in outs for t in o.statustext if parse_unsafe(t)]
        assert len(events) == swarm.nodes[k].unsafe_events >= 1
        assert events[0].uav == k and events[0].neighbour == other and events[0].closest_m < 10.0
        assert any(line.startswith("unsafe:") for o in outs for line in o.log)
        # and counted every tick its filter changed Eq. (40)'s command, logging when it began
        acting = [line for o in outs for line in o.log if line.startswith("safety filter:")]
        assert swarm.nodes[k].filter_ticks >= swarm.nodes[k].unsafe_events
        assert acting and "command changed" in acting[0]


def test_a_node_asked_for_its_record_says_per_tick_which_term_made_its_command():
    # Given UAVs 2 and 3 nose to nose 34 m apart (the filter must act), nodes keeping records
    from companion.command_record import CommandRecord
    from companion.control.allocation import commanded_acceleration_one
    from companion.control.frames import flight_path_angle
    swarm = Swarm(head_on_trio(), leader_timeout_s=0.1, record=True)
    samples = {k: [] for k in (1, 2, 3)}
    while swarm.t_s < 2.0:
        for k in samples:
            samples[k].append(swarm.sample(k - 1))
        swarm.step()
    for k in (2, 3):
        flown = [(o, s) for o, s in zip(swarm.outputs[k], samples[k]) if o.flying]
        assert flown and all(o.record is not None for o, _ in flown)
        assert all(o.record is None for o in swarm.outputs[k] if not o.flying)
        records = [CommandRecord.from_json_line(o.record.json_line()) for o, _ in flown]
        assert records == [o.record for o, _ in flown]  # the JSON line loses nothing
        for (o, s), rec in zip(flown, records):
            # Then each record is the tick's: the vehicle's state, the setpoint sent, Eq. (34)'s
            # [Vdot, q, r] (the paper encoder sends q, r as they are) and what they ask (Eq. 32)
            assert rec.t_s == s.t_s and rec.pos_ned_m == tuple(s.pos_ned_m.tolist())
            assert rec.airspeed_mps == pytest.approx(s.airspeed_mps(swarm.wind.vel_ned_mps), abs=1e-12)
            assert rec.gamma_rad == pytest.approx(float(flight_path_angle(s.R_vn)), abs=1e-12)
            assert rec.body_rates_rps == tuple(o.rates_rps.tolist()) and rec.throttle == o.throttle
            assert (rec.q_v_rps, rec.r_v_rps) == rec.body_rates_rps[1:]
            np.testing.assert_allclose(rec.a_allocated_ned_mps2, commanded_acceleration_one(
                s.R_vn, rec.airspeed_mps, rec.vdot_mps2, rec.q_v_rps, rec.r_v_rps), atol=1e-12)
            # and the filter's output is the routed command exactly where the filter did not
            # act, another where it did; with no ring here, routed is Eq. (40)'s command or its
            # wider turn (companion.control.wider_turn), which only ever turns less
            nom, routed = np.array(rec.a_nominal_ned_mps2), np.array(rec.a_routed_ned_mps2)
            assert routed[2] == nom[2] and np.hypot(*routed[:2]) <= np.hypot(*nom[:2]) + 1e-12
            assert (rec.a_filtered_ned_mps2 != rec.a_routed_ned_mps2) == rec.filter_active
        assert sum(r.filter_active for r in records) == swarm.nodes[k].filter_ticks > 0
        assert any(r.unsafe for r in records)


def test_a_node_not_asked_for_its_record_builds_none():
    swarm = Swarm(TRIO, leader_timeout_s=0.1)
    swarm.run_until(1.0)
    assert all(o.record is None for k in (1, 2, 3) for o in swarm.outputs[k])
    assert any(o.flying for o in swarm.outputs[1])


def test_a_node_whose_filter_never_acts_counts_and_logs_nothing_of_it():
    # Given the paper's triangle flying its formation (no pair at risk)
    swarm = Swarm(TRIO, leader_timeout_s=0.1)
    swarm.run_until(5.0)
    # Then no node's filter changed a command, and none said so
    for k in (1, 2, 3):
        assert swarm.nodes[k].filter_ticks == 0
        assert not any(line.startswith("safety filter:") for o in swarm.outputs[k] for line in o.log)


def test_a_hold_event_is_sent_again_every_repeat_period_until_all_its_copies_are_out():
    swarm = Swarm(TRIO)
    node, sample = swarm.nodes[1], swarm.sample(0)
    leader = orchestration.first_leader(1, sample.pos_ned_m, sample.vel_ned_mps, sample.t_s, swarm.params)
    patch = mission.FoundPatch(np.array([0.0, 0.0, -100.0]), 100.0, 120.0, 1, 0.0)
    node.leading, node.leader = mission.GroupState(
        0, (1, 2, 3), Phase.TRACK, requested_holder=1,
        pending=mission.PendingRelease(patch, leader.chi)), leader
    swarm.run_until(EVENT_REPEATS * EVENT_REPEAT_S + 1.0)
    sent = [(o.leader.t_s, t) for o in swarm.outputs[1] for t in o.statustext if t.startswith("ct:hold")]
    assert len(sent) == EVENT_REPEATS and len({t for _, t in sent}) == 1, "the same line each time"
    gaps = np.diff([t for t, _ in sent])
    np.testing.assert_allclose(gaps, EVENT_REPEAT_S, atol=swarm.params.dt_s)
