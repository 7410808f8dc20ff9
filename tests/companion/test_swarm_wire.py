"""The swarm bus's messages: the generated dialect matches its XML, and values survive the wire
exactly (so that a node taking a group over continues from the very state that was sent)."""

import dataclasses
import math
import re

import numpy as np
import pytest

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.dialects import XML_DIR, load
from companion.control.leader import LeaderState
from companion.control.convergence import add_estimate
from companion.control.mission import FoundPatch, ForcedLeg, GroupState, PendingRelease, Phase
from companion.control.search import start_search
from companion.swarm.wire import (
    CARRIED_FIELDS, BusDecoder, GroupBroadcast, MemberState, encode_group, encode_member,
)

M = load()


def through_the_wire(msgs, sender=2):
    tx, rx = MavCodec(sender, 191, dialect=M), MavCodec(9, 191, dialect=M)
    return rx.decode(tx.encode_all(msgs))


def test_generated_dialect_has_every_message_and_field_of_the_xml():
    xml = (XML_DIR / "cloudtrack.xml").read_text()
    for block in re.findall(r'<message id="(\d+)" name="(\w+)">(.*?)</message>', xml, re.S):
        msg_id, name, body = block
        cls = M.mavlink_map[int(msg_id)]
        assert cls.msgname == name
        assert cls.fieldnames == re.findall(r'<field type="[^"]+" name="(\w+)"', body)


def test_member_state_round_trip():
    s = MemberState(3, 12340, np.array([1.5, -2.25, -100.0]), np.array([16.0, 0.5, 0.0]),
                    np.array([0.1, -0.2, 0.0]), 12.5, 0.75, 0, True, handoff_request=2)
    members, groups = BusDecoder().decode(through_the_wire([encode_member(M, s)], sender=3))
    assert groups == []
    (r,) = members
    assert (r.sysid, r.time_boot_ms, r.group_id, r.leader_node, r.handoff_request) == (3, 12340, 0, True, 2)
    np.testing.assert_array_equal(r.pos_ned_m, s.pos_ned_m)  # these values are exact in float32
    assert r.density == 12.5 and r.formation_error_m == 0.75


def a_group():
    patch = FoundPatch(np.array([0.1, -200.3, -100.0]), 120.0, 118.5, 3, 301.02, 4.25)
    window = add_estimate(None, 300.0, np.array([0.1, -200.3, -100.0]), 100.0, 120.0, 5.0, 40.0)
    return GroupState(
        group_id=0, members=(1, 2), phase=Phase.SEARCH, cancelled=(patch,),
        search=start_search(np.array([1.0 / 3.0, 2.0, -100.0]), 0.3, 300.0, 12.345),
        releases=1, forced_leg=ForcedLeg(math.pi / 7, patch.center_w_m, 198.5),
        acquired_w_m=np.array([-150.0, -330.0, -100.0]), lost_since_s=None,
        estimate_w_m=np.array([0.2, -200.1, -99.9]), window=window, requested_holder=2)


def test_a_broadcast_carries_every_field_of_the_mission_group_state_but_its_window():
    names = {f.name for f in dataclasses.fields(GroupState)}
    assert names - CARRIED_FIELDS == {"window"}, "a new GroupState field must go on the wire"
    assert CARRIED_FIELDS <= names


def test_group_state_round_trip_is_exact_but_for_the_convergence_window():
    leader = LeaderState(302.04, np.array([10.0 / 3.0, -150.123456789, -100.0]), 1.234567890123,
                         0.01, 0.2, -0.001, 0.05, 0.0, 16.0)
    sent = GroupBroadcast(sender=1, group=a_group(), leader=leader, t_s=302.04)
    assert sent.group.window is not None
    members, groups = BusDecoder().decode(through_the_wire(encode_group(M, sent), sender=1))
    assert members == []
    (got,) = groups
    assert got.sender == 1 and got.t_s == sent.t_s and got.time_boot_ms == 302040
    for name in ("t_s", "chi", "gamma", "chi_dot", "gamma_dot", "chi_ddot", "gamma_ddot", "speed_mps"):
        assert getattr(got.leader, name) == getattr(leader, name)
    np.testing.assert_array_equal(got.leader.pos_w_m, leader.pos_w_m)
    g, e = got.group, sent.group
    assert (g.group_id, g.members, g.phase, g.releases, g.requested_holder, g.lost_since_s) == \
           (e.group_id, e.members, e.phase, e.releases, e.requested_holder, e.lost_since_s)
    assert g.window is None, "the convergence window stays with the node that measured it"
    (p,) = g.cancelled
    np.testing.assert_array_equal(p.center_w_m, e.cancelled[0].center_w_m)
    assert (p.amplitude, p.sigma_m, p.holder, p.t_found_s, p.altitude_se_m) == \
           (120.0, 118.5, 3, 301.02, 4.25)
    for name in ("heading0_rad", "leg_index", "leg_length_m", "t_start_s"):
        assert getattr(g.search, name) == getattr(e.search, name)
    np.testing.assert_array_equal(g.search.origin_w_m, e.search.origin_w_m)
    assert (g.forced_leg.heading_rad, g.forced_leg.margin_m) == (math.pi / 7, 198.5)
    np.testing.assert_array_equal(g.acquired_w_m, e.acquired_w_m)
    np.testing.assert_array_equal(g.estimate_w_m, e.estimate_w_m)
    assert got.formed is False


def test_a_converged_group_waiting_for_its_release_heading_keeps_its_found_patch():
    patch = FoundPatch(np.array([0.5, -199.0, -100.0]), 99.0, 121.0, 3, 250.0)
    waiting = GroupState(group_id=0, members=(1, 2, 3), phase=Phase.TRACK,
                         pending=PendingRelease(patch, -2.5))
    _, (got,) = BusDecoder().decode(through_the_wire(encode_group(M, GroupBroadcast(1, waiting, None, 250.0))))
    assert got.group.pending.heading_rad == -2.5 and got.group.holding is None
    np.testing.assert_array_equal(got.group.pending.patch.center_w_m, patch.center_w_m)
    assert got.group.pending.patch.sigma_m == 121.0


def test_a_holders_new_group_travels_without_a_leader():
    patch = FoundPatch(np.array([0.0, -200.0, -100.0]), 100.0, 120.0, 3, 300.0)
    hold = GroupState(group_id=3, members=(3,), phase=Phase.HOLD, holding=patch)
    sent = GroupBroadcast(1, hold, None, 300.02, formed=True)
    _, (got,) = BusDecoder().decode(through_the_wire(encode_group(M, sent)))
    assert got.leader is None and got.group.phase is Phase.HOLD and got.formed
    assert got.group.holding.holder == 3 and got.group.cancelled == ()
    assert math.isinf(got.group.holding.altitude_se_m), "a flat formation's altitude: unobserved"


@pytest.mark.parametrize("bad", [math.nan, -1.0])
def test_a_found_altitude_error_that_is_no_standard_error_comes_off_the_bus_as_unobserved(bad):
    patch = FoundPatch(np.array([0.0, -200.0, -100.0]), 100.0, 120.0, 3, 300.0, bad)
    hold = GroupState(group_id=3, members=(3,), phase=Phase.HOLD, holding=patch)
    _, (got,) = BusDecoder().decode(through_the_wire(encode_group(M, GroupBroadcast(1, hold, None, 300.02))))
    assert math.isinf(got.group.holding.altitude_se_m)


def test_a_group_state_missing_a_part_is_not_delivered_and_is_counted():
    sent = GroupBroadcast(1, a_group(), None, 10.0)
    msgs = encode_group(M, sent)
    decoder = BusDecoder()
    _, groups = decoder.decode(through_the_wire(msgs[:-1]))  # the forced leg lost
    assert groups == [] and decoder.incomplete == 1
