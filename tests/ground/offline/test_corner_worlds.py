"""The robustness sweep's corners as shipped scenarios (issue 10), flown offline:
`wide-fast.toml` (V = 24.5 m/s on a 190 m circle, patches of sigma 220-250 m, 22 % wind, a
particle counter at 4.5-5 % of the peak, four UAVs, three patches) and `ten-uavs.toml` (ten
UAVs, five patches, 1.8 m/s wind, 2 % noise). Each holds every maximum with a distinct UAV on
its circle, and no pair comes closer than d_s at the physics rate."""

from pathlib import Path

import pytest

from cloudtrack.scenario import load_scenario
from ground.offline.simulation import simulate
from ground.report.summary import summarize

SCENARIOS = Path(__file__).resolve().parents[3] / "scripts" / "scenarios"
CORNERS = ("wide-fast.toml", "ten-uavs.toml")


@pytest.mark.parametrize("name", CORNERS)
def test_each_corner_is_a_corner_of_the_robustness_sweep(name):
    sc = load_scenario(SCENARIOS / name)
    V, r_d = sc.guidance.speed_mps, sc.guidance.holding_radius_m
    assert 14.0 <= V <= 25.0 and 60.0 <= r_d <= 200.0
    assert sc.vehicle.v_min_mps < V < sc.vehicle.v_max_mps
    assert len(sc.field.maxima) <= sc.n_uav <= 10
    assert all(80.0 <= m.sigma_m <= 250.0 for m in sc.field.maxima)
    assert (sc.wind.velocity_ned_mps ** 2).sum() ** 0.5 <= 0.25 * V
    assert sc.guidance.gradient == "measured"


@pytest.mark.slow
@pytest.mark.timeout(1800)  # ten-uavs: about 140 s of CPU; several times that on a loaded machine
@pytest.mark.parametrize("name", CORNERS)
def test_every_maximum_is_held_by_a_distinct_uav_on_its_circle_and_d_s_is_kept(name):
    sc = load_scenario(SCENARIOS / name)
    run = simulate(sc)
    summary = summarize(run.record)
    held = [m for m in summary["maxima"] if m["holder"] is not None]
    assert len(held) == len(sc.field.maxima), [(m["true_w_m"], m["holder"]) for m in summary["maxima"]]
    assert len({m["holder"] for m in held}) == len(held)
    r_d = summary["r_d_m"]
    for m in held:
        assert abs(m["holding_radius_m"]["mean_m"] - r_d) < 0.05 * r_d, m
    assert run.min_separation_physics_m >= sc.safety.min_separation_m, (
        run.min_separation_physics_pair, run.min_separation_physics_t_s)
