"""A follower ahead of its slot at its slowest speed on a turn falls back onto it.

On the holding circle the rigid formation turns about a centre r_d to the leader's right, and a
slot on the inner side flies V rho / r_d, little above v_min. A follower that overshot such a
slot and came to rest beside its neighbour, inside the neighbour's track and at the edge of its
obstacle radius r_o, gains on its slot even at v_min (it turns tighter than the formation), and
Eq. (40)'s brake is refused by the speed floor tick after tick: seed 1's world 11 of the
robustness sweep, ten UAVs, never converged. Closed around the SITL's vehicle model here, with
the formation's motion written out analytically, the follower must reach its slot within the
mission's converge_tol in three orbits, and the pair never come below d_s; and whatever the
state, the wider turn (companion.control.wider_turn) only ever turns less."""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cloudtrack.scenario import load_scenario
from companion.control.avoidance import min_pairwise_distance, neighbours_all_pairs
from companion.control.formation import FormationTarget
from companion.control.params import ControlParams
from companion.control.speed_loop import SpeedLoopState
from companion.control.allocation import slowest_vdot_mps2
from companion.control.tick import Obstacles, OwnState, follower_tick
from companion.control.wider_turn import widen_turns
from sitl import vehicle_model

PAPER = load_scenario(Path(__file__).resolve().parents[2] / "scripts" / "scenarios" / "paper.toml")
HALF = 20.0
"""Half the diagonal of the lattice (slot spacing 28.3 m, the paper's triangle)."""
SLOTS = np.array([[-HALF, HALF], [-2.0 * HALF, 2.0 * HALF]])
"""(forward, right) of the neighbour's slot and the inner one behind it on the circle."""
SUBSTEPS = 2


def world(r_d: float, V: float):
    """paper.toml's airframe scaled to V (limits 0.625 V and 1.5625 V, drag balancing full
    throttle at v_max, L1 as the sweep draws them: ground/sweep/worlds.py), holding r_d."""
    v = PAPER.vehicle
    v_max = 1.5625 * V
    vehicle = replace(v, v_min_mps=0.625 * V, v_max_mps=v_max,
                      drag_coeff_per_m=v.thrust_accel_mps2 / v_max**2)
    L1 = max(r_d, 2.5 * V / v.omega_max_rps)  # the leader's turn rate 2 V / L1 <= omega_max / 1.25
    guidance = replace(PAPER.guidance, holding_radius_m=r_d, speed_mps=V, L1_m=L1, L2_m=L1)
    return replace(PAPER, vehicle=vehicle, guidance=guidance)


def formation_target(t: float, r_d: float, V: float) -> FormationTarget:
    """The slots of a rigid formation whose leader circles clockwise (seen from above in NED) at
    V about the origin, heading north at t = 0: position x f + (y - r_d) r about the centre
    (f forward, r right), velocity omega (x r - (y - r_d) f), acceleration -omega^2 position."""
    omega = V / r_d
    chi = omega * t
    f = np.array([math.cos(chi), math.sin(chi), 0.0])
    r = np.array([-math.sin(chi), math.cos(chi), 0.0])
    x, y = SLOTS[:, :1], SLOTS[:, 1:]
    pos = x * f + (y - r_d) * r
    vel = omega * (x * r - (y - r_d) * f)
    return FormationTarget(pos, vel, -omega**2 * pos)


def fly(r_d: float, V: float, inside: float):
    """The neighbour on its slot, the inner follower `inside` r_o inside it (towards the
    centre), level with it, at v_min; flown three orbits. Returns (the scenario, the inner
    slot's speed, each follower's largest |p - p_d| over the last orbit, the closest the pair
    came at the physics rate)."""
    scenario = world(r_d, V)
    params = ControlParams.from_scenario(scenario)
    slot = formation_target(0.0, r_d, V)
    toward_centre = -slot.pos_ned_m[0] / np.linalg.norm(slot.pos_ned_m[0])
    start = np.array([slot.pos_ned_m[0],
                      slot.pos_ned_m[0] + inside * scenario.avoidance.r_o * toward_centre])
    heading = math.atan2(slot.vel_ned_mps[0][1], slot.vel_ned_mps[0][0])
    state = vehicle_model.initial_state(start, np.array([heading, heading]),
                                        np.array([np.linalg.norm(slot.vel_ned_mps[0]),
                                                  scenario.vehicle.v_min_mps]))
    speed_state = SpeedLoopState.initial(state.speed_mps)
    dt = params.dt_s
    orbit_s = 2.0 * math.pi * r_d / V
    acc_prev, min_sep, err = np.zeros((2, 3)), math.inf, []
    for k in range(int(round(3.0 * orbit_s / dt))):
        target = formation_target(k * dt, r_d, V)
        own = OwnState(state.pos_ned_m, state.vel_ned_mps, state.R_vn, state.speed_mps,
                       state.wind_ned_mps)
        obs = Obstacles(*neighbours_all_pairs(own.pos_ned_m, own.vel_ned_mps, acc_prev))
        cmd, speed_state = follower_tick(own, target, obs, speed_state, params)
        acc_prev = cmd.acc_achieved_ned_mps2
        command = vehicle_model.VehicleCommand(cmd.body.rates_rps, cmd.throttle)
        for _ in range(SUBSTEPS):
            state = vehicle_model.step(state, command, scenario.vehicle, dt / SUBSTEPS)
            min_sep = min(min_sep, min_pairwise_distance(state.pos_ned_m))
        err.append(np.linalg.norm(state.pos_ned_m - formation_target((k + 1) * dt, r_d, V).pos_ned_m,
                                  axis=1))
    last_orbit = np.array(err[-int(round(orbit_s / dt)):]).max(axis=0)
    return scenario, float(np.linalg.norm(slot.vel_ned_mps[1])), last_orbit, min_sep


@pytest.mark.parametrize("r_d, V", [(60.0, 14.0), (70.0, 15.0), (80.0, 14.0), (80.0, 20.0),
                                    (90.0, 17.0), (120.0, 25.0), (200.0, 20.0)])
def test_an_inner_follower_beside_its_neighbour_at_v_min_falls_back_onto_its_slot(r_d, V):
    scenario, inner_speed, last_orbit, closest = fly(r_d, V, inside=0.95)
    assert inner_speed > scenario.vehicle.v_min_mps  # the slot can be flown (the scenario check)
    print(f"\nr_d {r_d:g} m, V {V:g} m/s: inner slot {inner_speed:.2f} m/s, v_min "
          f"{scenario.vehicle.v_min_mps:.2f}; |p - p_d| over the last orbit <= {last_orbit[1]:.2f} m "
          f"(neighbour {last_orbit[0]:.2f} m); closest {closest:.2f} m")
    assert last_orbit.max() < scenario.mission.converge_tol_m
    assert closest >= scenario.safety.min_separation_m


def rejoin(r_d: float, V: float, off_m: float, orbits: float):
    """One follower of the inner slot (-20, 20) (SLOTS[0]) `off_m` outside the circle from its
    slot, flying at v_min across the slot's way (its heading the slot's - 90 deg); flown
    `orbits` orbits. Returns (the scenario, |p - p_d| at each tick, ticks per orbit)."""
    scenario = world(r_d, V)
    params = ControlParams.from_scenario(scenario)
    slot = formation_target(0.0, r_d, V)
    p0, v0 = slot.pos_ned_m[:1], slot.vel_ned_mps[0]
    outward = p0[0] / np.linalg.norm(p0[0])
    heading = math.atan2(v0[1], v0[0]) - 0.5 * math.pi
    state = vehicle_model.initial_state(p0 + off_m * outward, np.array([heading]),
                                        np.array([scenario.vehicle.v_min_mps]))
    speed_state = SpeedLoopState.initial(state.speed_mps)
    dt = params.dt_s
    orbit_s = 2.0 * math.pi * r_d / V
    err = []
    for k in range(int(round(orbits * orbit_s / dt))):
        t = formation_target(k * dt, r_d, V)
        target = FormationTarget(t.pos_ned_m[:1], t.vel_ned_mps[:1], t.acc_ned_mps2[:1])
        own = OwnState(state.pos_ned_m, state.vel_ned_mps, state.R_vn, state.speed_mps,
                       state.wind_ned_mps)
        obs = Obstacles(*neighbours_all_pairs(own.pos_ned_m, own.vel_ned_mps, np.zeros((1, 3))))
        cmd, speed_state = follower_tick(own, target, obs, speed_state, params)
        command = vehicle_model.VehicleCommand(cmd.body.rates_rps, cmd.throttle)
        for _ in range(SUBSTEPS):
            state = vehicle_model.step(state, command, scenario.vehicle, dt / SUBSTEPS)
        err.append(float(np.linalg.norm(state.pos_ned_m[0] - formation_target((k + 1) * dt, r_d, V).pos_ned_m[0])))
    return scenario, np.array(err), int(round(orbit_s / dt))


@pytest.mark.parametrize("r_d, V", [(61.3, 22.8), (60.0, 14.0), (80.0, 20.0), (120.0, 25.0),
                                    (200.0, 20.0)])
def test_a_follower_far_off_its_slot_on_the_circle_turns_onto_it(r_d, V):
    """The sweep's seed 3 world 2: a follower thrown 150 m off its inner slot while the
    formation circles r_d is on its slot within the time Eq. (40)'s pull closes the gap, plus
    two orbits to settle (its bounded cone pulls at k_a r_a against the velocity loop's xi: it
    closes at k_a r_a / xi, 2.5 m/s with the paper's gains), and stays there over the third.
    With the wider turn cutting the turn that aligns it (heading errors past omega_max / xi),
    it circled 140-260 m off its slot for good here, and 80-200 m for 700 s in that world."""
    g = PAPER.avoidance
    off_m = 150.0
    closing_s = off_m * g.xi / (g.k_a * g.r_a)
    scenario, err, per_orbit = rejoin(r_d, V, off_m, orbits=closing_s * V / (2.0 * math.pi * r_d) + 3.0)
    print(f"\nr_d {r_d:g} m, V {V:g} m/s: |p - p_d| over the last orbit <= {err[-per_orbit:].max():.2f} m")
    assert err[-per_orbit:].max() < scenario.mission.converge_tol_m


def _frame(chi: float, gamma: float) -> np.ndarray:
    """R_v^n of a velocity frame at heading chi and flight path gamma (no roll)."""
    c, s, cg, sg = math.cos(chi), math.sin(chi), math.cos(gamma), math.sin(gamma)
    return np.array([[c * cg, -s, c * sg], [s * cg, c, s * sg], [-sg, 0.0, cg]])


angles = st.floats(-math.pi, math.pi)
accel = st.floats(-30.0, 30.0)


@settings(max_examples=300, deadline=None)
@given(chi=angles, gamma=st.floats(-0.5, 0.5), speed=st.floats(5.0, 40.0), slot_chi=angles,
       a=st.tuples(accel, accel, accel))
def test_the_wider_turn_only_ever_turns_less_and_leaves_speed_and_climb_alone(chi, gamma, speed,
                                                                              slot_chi, a):
    """Whatever the state: the command along the path and the vertical are kept, the turn
    across the track shrinks by at most the refused brake and never changes side, and nothing
    changes where the brake is flown or the follower's heading is off its slot's by
    omega_max / xi or more (or 90 deg)."""
    limits = PAPER.vehicle
    dt = 1.0 / PAPER.run.rate_hz
    R = _frame(chi, gamma)
    v = speed * R[:, 0]
    vd = 12.0 * np.array([math.cos(slot_chi), math.sin(slot_chi), 0.0])
    a = np.array([a], dtype=float)
    xi = PAPER.avoidance.xi
    out = widen_turns(R[None], np.array([speed]), v[None], vd[None], a, np.zeros((1, 3)), limits, dt,
                      xi)[0]
    h = np.array([R[0, 0], R[1, 0], 0.0]) / math.hypot(R[0, 0], R[1, 0])
    n = np.array([-h[1], h[0], 0.0])
    refused = slowest_vdot_mps2(limits, speed, dt) - float(a[0] @ R[:, 0])
    assert out[2] == a[0, 2]
    assert float(out @ h) == pytest.approx(float(a[0] @ h), abs=1e-9)
    before, after = float(a[0] @ n), float(out @ n)
    assert before * after >= -1e-12 and abs(after) <= abs(before) + 1e-12  # to rounding
    assert abs(before) - abs(after) <= max(refused, 0.0) + 1e-9
    off = math.acos(max(-1.0, min(1.0, float(v @ vd) / (np.linalg.norm(v) * np.linalg.norm(vd)))))
    if refused <= 0.0 or off >= min(0.5 * math.pi, limits.omega_max_rps / xi) + 1e-9:
        assert np.array_equal(out, a[0])
    else:
        assert abs(after) == pytest.approx(max(0.0, abs(before) - refused), abs=1e-9)
