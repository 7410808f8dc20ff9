"""Issue 10, defect 2: the speed limits are airspeed limits. In the paper's world with 4 m/s of
wind the triangle's slots on the holding circle need 12.7-20.4 m/s through the air (the scenario
check, cloudtrack.scenario) but 8.7-24.4 m/s over the ground: a limit on ground speed
(v_min = 10 m/s) keeps the inner slot from flying its circle downwind and the group never
converges; limited in the air mass, it flies it. Flown in the offline simulation (the SITL's
vehicle model, carried by the wind), oracle gradient, as paper.toml."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import parse_scenario
from ground.offline.simulation import simulate
from ground.report.summary import summarize

PAPER = Path(__file__).resolve().parents[3] / "scripts" / "scenarios" / "paper.toml"
WIND_NED_MPS = [0.0, 4.0, 0.0]
FIRST = 0
"""The first maximum of paper.toml, the one the triangle holds first."""


def paper_in_wind(wind_ned_mps):
    """paper.toml in another wind, for 150 s: the first hand-off (88 s) and an orbit after it."""
    data = tomllib.loads(PAPER.read_text())
    data["wind"]["velocity_ned"] = list(wind_ned_mps)
    data["run"]["duration_s"] = 150.0
    return parse_scenario(data)


@pytest.fixture(scope="module")
def windy_run():
    scenario = paper_in_wind(WIND_NED_MPS)
    return scenario, simulate(scenario)


@pytest.mark.slow
def test_in_4_mps_of_wind_the_paper_triangle_converges_on_its_circle_and_hands_off(windy_run):
    scenario, run = windy_run
    summary = summarize(run.record)
    first = summary["maxima"][FIRST]
    assert first["holder"] == 3  # the mission converged (formation error below converge_tol)
    r_d = scenario.guidance.holding_radius_m
    assert abs(first["holding_radius_m"]["mean_m"] - r_d) <= 0.05 * r_d


@pytest.mark.slow
def test_in_4_mps_of_wind_every_uav_keeps_its_airspeed_within_the_limits(windy_run):
    """Airspeed |v - w| from the flown positions (the chord of one control step: its speed
    differs from the arc's by (omega dt)^2 / 24 < 1e-4); the allocation keeps V + Vdot dt within
    [v_min, v_max], the speed loop's lag adds at most one step of full thrust, T dt."""
    scenario, run = windy_run
    rec, v = run.record, scenario.vehicle
    vel = np.diff(rec.pos_ned_m, axis=0) / np.diff(rec.t_s)[:, None, None]
    air = np.linalg.norm(vel - np.asarray(WIND_NED_MPS), axis=-1)
    slack = v.thrust_accel_mps2 / scenario.run.rate_hz
    assert air.min() >= v.v_min_mps - slack
    assert air.max() <= v.v_max_mps + slack


@pytest.mark.slow
def test_in_the_wind_frame_the_mission_does_not_depend_on_the_wind(windy_run):
    """Section 2.2: the cloud drifts with the wind and the vehicles fly in the same air mass, so
    in the wind frame the whole closed loop (Eq. 8-40, the limits, the safety filter) is the
    same in any constant wind. Calm, 4 m/s east and (-3, 2) m/s: the wind-frame paths agree to
    1e-6 m (double rounding of NED positions of order |w| t = 600 m leaves 1e-13 m a step; a law
    that took ground speed for airspeed anywhere moves them by metres) and the hand-off is the
    same UAV at the same step."""
    _, windy = windy_run
    calm, other = simulate(paper_in_wind([0.0, 0.0, 0.0])), simulate(paper_in_wind([-3.0, 2.0, 0.0]))
    for run in (windy, other):
        np.testing.assert_allclose(run.record.pos_w_m(), calm.record.pos_w_m(), rtol=0.0, atol=1e-6)
        assert [(h.uav, h.t_found_s) for h in run.record.holders] == \
            [(h.uav, h.t_found_s) for h in calm.record.holders]
    assert [h.uav for h in calm.record.holders] == [3]
