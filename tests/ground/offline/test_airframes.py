"""The offline simulation flies the scenario's `[vehicle] airframe` as the SITL does, with the
rate encoder the daemon picks for it: a lone UAV on the airframe that banks to turn holds the
holding circle like the one on the paper's airframe; the paper's encoder cannot fly it."""

import numpy as np
import pytest

from cloudtrack.scenario import load_scenario
from ground.offline.simulation import simulate

PAPER = "tests/companion/scenarios/single.toml"
BANKED = "tests/companion/scenarios/single-banked.toml"
"""The same world and UAV; BANKED's [vehicle] airframe is "banked"."""


def radius_about_the_maximum(run, scenario, t_from_s):
    """|p - p_m| in the horizontal, the maximum drifting with the wind, from t_from_s on."""
    rec = run.record
    late = rec.t_s >= t_from_s
    centre = scenario.field.maxima[0].position_ned_m[:2]
    drift = np.outer(rec.t_s[late], scenario.wind.velocity_ned_mps[:2])
    return np.linalg.norm(rec.pos_ned_m[late, 0, :2] - drift - centre, axis=1)


@pytest.fixture(scope="module")
def runs():
    return {name: (load_scenario(name), simulate(load_scenario(name))) for name in (PAPER, BANKED)}


@pytest.mark.parametrize("name", [PAPER, BANKED])
def test_a_lone_uav_holds_its_circle_within_5_percent_of_r_d_on_either_airframe(runs, name):
    scenario, run = runs[name]
    r_d = scenario.guidance.holding_radius_m
    assert [h.uav for h in run.record.holders] == [1]
    r = radius_about_the_maximum(run, scenario, 45.0)  # as the e2e banked run measures it
    assert np.all(np.abs(r - r_d) < 0.05 * r_d), (name, r.min(), r.max())


def test_the_paper_encoder_does_not_hold_the_circle_on_the_banked_airframe():
    # its pure yaw rate skids the banked airframe flat (sitl.banked): the path barely turns,
    # as the same UAV shows over MAVLink (tests/companion/test_e2e_banked.py)
    scenario = load_scenario(BANKED)
    r = radius_about_the_maximum(simulate(scenario, encoder="paper"), scenario, 45.0)
    assert np.abs(r - scenario.guidance.holding_radius_m).max() > 0.05 * scenario.guidance.holding_radius_m
