"""The robustness sweep's stacked formations measure the altitude of the maximum they circle
(issue 10): world 13 of seed 1 (five stacked UAVs, slots +-23.3 m, which held none of its five
maxima) circling one of its patches, its samples exact (no noise), through the group's own
measured gradient (companion.control.group_gradient): the maximum estimates p_m = p_l + r_d
grad / |grad| (Section 3.1) lie at the maximum's altitude where the leader does, and above or
below the leader as the maximum does where it does not, against the analytic field."""

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import parse_scenario
from companion.control import mission
from companion.control.field import GaussianField
from companion.control.formation import desired_states
from companion.control.group_gradient import group_gradient, sample_window
from companion.control.guidance import maximum_estimate
from companion.control.leader import LeaderState
from companion.control.params import ControlParams
from companion.control.sample_window import add_samples
from ground.sweep.spec import load_spec
from ground.sweep.worlds import WorldDrawer

ROBUSTNESS = Path(__file__).resolve().parents[3] / "scripts" / "sweeps" / "robustness.toml"
WORLD = 13
PATCH = 1
"""Its second maximum: sigma 129 m on the world's 172 m circle."""


@pytest.fixture(scope="module")
def world():
    text = WorldDrawer(load_spec(ROBUSTNESS)).draw(WORLD).toml_text
    sc = parse_scenario(tomllib.loads(text))
    assert sc.n_uav == 5 and np.ptp(sc.formation.offsets_l_m[:, 2]) > 40.0  # stacked, +-23.3 m
    return sc, ControlParams.from_scenario(sc)


def _circling(params: ControlParams, centre_w: np.ndarray, dz_m: float, t_s: float) -> LeaderState:
    """The leader on the r_d circle about the maximum, dz_m below it (NED), turning right at
    V / r_d as Eq. (13) flies the circle (its centre r_d to the leader's right)."""
    V, r_d = params.guidance.speed_mps, params.guidance.holding_radius_m
    omega = V / r_d
    th = 0.3 + omega * t_s
    pos = centre_w + np.array([r_d * math.cos(th), r_d * math.sin(th), dz_m])
    return LeaderState(t_s, pos, th + math.pi / 2, 0.0, omega, 0.0, speed_mps=V)


def _p_m(sc, params: ControlParams, dz_m: float):
    """The group's p_m at the end of a window its five UAVs fill in their slots, and the truth's."""
    field = GaussianField.from_maxima([sc.field.maxima[PATCH]], params.wind)
    centre = np.asarray(field.centers_w_m[0], dtype=float)
    ids = np.arange(1, sc.n_uav + 1)
    window = sample_window(params, sc.n_uav)
    t_end = 60.0
    for t in np.arange(t_end - params.fit.max_window_s, t_end + params.dt_s / 2, params.dt_s):
        leader = _circling(params, centre, dz_m, t)
        pos_w = params.wind.pos_from_ned(
            desired_states(leader, params.offsets_l_m, params.wind).pos_ned_m, t)
        window = add_samples(window, t, pos_w, field.density(pos_w), ids)
    leader = _circling(params, centre, dz_m, t_end)
    group = mission.GroupState(mission.FIRST_GROUP_ID, tuple(ids.tolist()), mission.Phase.TRACK)
    est = group_gradient(group, leader, params, window)
    r_d = params.guidance.holding_radius_m
    truth = maximum_estimate(leader.pos_w_m, field.gradient(leader.pos_w_m), r_d)
    return est, maximum_estimate(leader.pos_w_m, est.grad_w, r_d), truth, centre


def test_at_the_maximums_altitude_the_group_finds_it_there(world):
    """For a Gaussian H = g g^T / P - (2 P / sigma^2) I, so where g_z = 0 the tied model the
    group's fit takes (estimation._QUAD_PAIRS) is exact in height: its p_m lies within the
    mission's converge_tol of the maximum's altitude (measured 1.8 m; the free quadratic over
    all five slots 22 m off it)."""
    sc, params = world
    est, p_m, truth, centre = _p_m(sc, params, 0.0)
    assert est.vertical_observable and est.significant(params.mission.significance)
    assert abs(p_m[2] - centre[2]) < params.mission.converge_tol_m, (p_m, centre)
    assert abs(truth[2] - centre[2]) < 1e-6


@pytest.mark.parametrize("dz_m", [-40.0, -20.0, 20.0, 40.0])
def test_off_its_altitude_the_group_climbs_or_descends_towards_it(world, dz_m):
    """Off the maximum's altitude p_m lies on the maximum's side of the leader, within half the
    leader's offset of the truth's: a leader that climbs or descends towards it (Eq. 26) halves
    its offset at least, so its altitude converges on the maximum's. The tied model leaves out
    g_z^2 / P of H_zz and H_xz, H_yz (g_x g_z / P, g_y g_z / P), all 0 at the maximum's
    altitude and growing with the offset (measured: 0.7-4.6 m off at 20 m, 2.5-7.3 m at
    40 m; main's fit, its four fitted slots on one plane through the track, saw no gradient
    here at all)."""
    sc, params = world
    est, p_m, truth, centre = _p_m(sc, params, dz_m)
    leader_z = centre[2] + dz_m
    assert est.vertical_observable
    assert np.sign(p_m[2] - leader_z) == np.sign(centre[2] - leader_z)
    assert abs(p_m[2] - truth[2]) < 0.5 * abs(dz_m), (p_m, truth)
