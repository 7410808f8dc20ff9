"""The mission orchestration (companion/control/orchestration.py), the one implementation the
node's leader node and the offline simulation run: the first leader, the formed rule, the
hand-off's split with the holder's own leader."""

import math

import numpy as np
import pytest

from cloudtrack.scenario import load_scenario
from companion.control import mission
from companion.control.orchestration import advance_group, first_leader, formed, group_error
from companion.control.params import ControlParams
from companion.control.tick import formation_targets, leader_from_vehicle

TRIO = load_scenario("tests/companion/scenarios/trio.toml")
PARAMS = ControlParams.from_scenario(TRIO)
T = 30.0
POS = {1: np.array([10.0, 80.0, -100.0]), 2: np.array([-5.0, 60.0, -100.0]),
       3: np.array([-5.0, 100.0, -100.0])}
VEL = {k: np.array([0.0, 16.0, 0.0]) for k in POS}  # all flying east
TOL = PARAMS.mission.converge_tol_m


def slot_pos(leader, uav, holder=False):
    """Eq. (8): where UAV `uav` is to be on `leader`."""
    return formation_targets([leader], PARAMS.offsets_for([uav], [holder]), PARAMS.wind).pos_ned_m[0]


@pytest.mark.parametrize("uav", [1, 2, 3])
def test_the_first_leader_puts_the_starting_uavs_slot_on_that_uav_eq_8(uav):
    leader = first_leader(uav, POS[uav], VEL[uav], T, PARAMS)
    np.testing.assert_allclose(slot_pos(leader, uav), POS[uav], atol=1e-9)
    assert leader.t_s == T
    v_w = PARAMS.wind.vel_from_ned(VEL[uav])
    assert leader.chi == pytest.approx(math.atan2(v_w[1], v_w[0])), "flying where the UAV flies"


FIRST = mission.initial_groups(3)[0]


def test_the_first_group_has_formed_once_every_member_is_within_the_tolerance_of_its_slot():
    assert formed(FIRST, {1: 0.5 * TOL, 2: 0.9 * TOL, 3: 0.1}, PARAMS)
    assert not formed(FIRST, {1: 0.5 * TOL, 2: 1.01 * TOL, 3: 0.1}, PARAMS)
    assert not formed(FIRST, {1: 0.5 * TOL, 2: math.nan, 3: 0.1}, PARAMS), "UAV 2 flies no leader yet"


def test_a_formation_missing_a_member_has_not_formed():
    assert not formed(FIRST, {1: 0.1, 3: 0.1}, PARAMS)


def test_only_the_first_group_before_any_hand_off_forms():
    after = mission.GroupState(0, (1, 2), mission.Phase.SEARCH, releases=1)
    holder = mission.GroupState(3, (3,), mission.Phase.HOLD)
    assert not formed(after, {1: 0.1, 2: 0.1}, PARAMS)
    assert not formed(holder, {3: 0.1}, PARAMS)


def pending_group(leader, holder_request=None):
    """Group 0 converged on a maximum, its leader heading the release heading: it splits now."""
    patch = mission.FoundPatch(np.array([0.0, 0.0, -100.0]), 100.0, 120.0, 3, T - 5.0)
    return mission.GroupState(0, (1, 2, 3), mission.Phase.TRACK, requested_holder=holder_request,
                              pending=mission.PendingRelease(patch, leader.chi))


def test_at_the_hand_off_the_holder_gets_a_leader_of_its_own_from_its_own_state_ticked_at_once():
    leader = first_leader(1, POS[1], VEL[1], T, PARAMS)
    adv = advance_group(pending_group(leader), leader, {k: 0.1 for k in POS}, T, PARAMS, None,
                        states={k: (POS[k], VEL[k]) for k in POS})
    assert [(e.kind, e.uav) for e in adv.events] == [("handoff", 3), ("hold", 3)]
    rest, (held,) = adv.remaining, adv.split
    assert rest.group.members == (1, 2) and rest.group.phase is mission.Phase.SEARCH
    assert held.group.members == (3,) and held.group.group_id == 3 and held.group.phase is mission.Phase.HOLD
    # both leaders are for the next tick; the holder's starts where UAV 3 is, with offset 0
    assert rest.leader.t_s == pytest.approx(T + PARAMS.dt_s) and held.leader.t_s == pytest.approx(T + PARAMS.dt_s)
    start = leader_from_vehicle(POS[3], VEL[3], T, PARAMS)
    np.testing.assert_allclose(slot_pos(start, 3, holder=True), POS[3], atol=1e-9)
    step = np.linalg.norm(held.leader.pos_w_m - start.pos_w_m)
    assert step == pytest.approx(PARAMS.guidance.speed_mps * PARAMS.dt_s, rel=1e-6)


def test_a_holder_whose_state_the_caller_lacks_comes_out_without_a_leader():
    leader = first_leader(1, POS[1], VEL[1], T, PARAMS)
    adv = advance_group(pending_group(leader), leader, {k: 0.1 for k in POS}, T, PARAMS, None,
                        states={1: (POS[1], VEL[1])})
    (held,) = adv.split
    assert held.group.members == (3,) and held.leader is None
    assert adv.remaining.leader is not None


def test_the_requested_holder_stays_instead_of_the_policys():
    leader = first_leader(1, POS[1], VEL[1], T, PARAMS)
    adv = advance_group(pending_group(leader), leader, {k: 0.1 for k in POS}, T, PARAMS, None,
                        handoff_request=1, states={k: (POS[k], VEL[k]) for k in POS})
    (held,) = adv.split
    assert held.group.members == (1,) and adv.remaining.group.members == (2, 3)
    start = leader_from_vehicle(POS[1], VEL[1], T, PARAMS)
    step = np.linalg.norm(held.leader.pos_w_m - start.pos_w_m)
    assert step == pytest.approx(PARAMS.guidance.speed_mps * PARAMS.dt_s, rel=1e-6)


def test_a_members_non_finite_error_cannot_hold_up_its_groups_convergence_but_it_has_not_formed():
    assert group_error({1: 0.5, 2: math.nan, 3: 1.0}) == 1.0
    assert group_error({1: 0.5, 2: math.inf}) == 0.5
    assert group_error({2: math.nan}) == math.inf
    assert not formed(FIRST, {1: 0.1, 2: math.inf, 3: 0.1}, PARAMS)
