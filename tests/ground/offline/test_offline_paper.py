"""The paper's Section 6 in the offline simulation (the laws closed around the vehicle model in
one process): every maximum held by a distinct UAV in the order of Fig. 4, on the holding
circle, and the separations of Fig. 5."""

from pathlib import Path

import numpy as np
import pytest

from ground.offline.simulation import simulate
from ground.report.summary import summarize
from cloudtrack.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[3] / "scripts" / "scenarios"
FIG4_ORDER = [(3, (0.0, -200.0)), (2, (200.0, 100.0)), (1, (-200.0, 100.0))]
"""Section 6: F3 stays at (0, -200), then F2 at (200, 100), then F1 at (-200, 100)."""


def fly(name: str) -> dict:
    return summarize(simulate(load_scenario(SCENARIOS / name)).record)


@pytest.fixture(scope="module", params=["paper.toml", "paper-measured.toml"])
def paper_run(request):
    return request.param, fly(request.param)


@pytest.mark.slow
def test_each_maximum_is_held_by_a_distinct_uav_in_the_order_of_fig_4(paper_run):
    name, summary = paper_run
    held = sorted((m for m in summary["maxima"] if m["holder"] is not None), key=lambda m: m["t_found_s"])
    assert [(m["holder"], tuple(m["true_w_m"][:2])) for m in held] == FIG4_ORDER, name
    for m in held:  # the estimate of Section 3.1 lands on the true maximum
        assert m["estimate_error_m"] < 5.0


@pytest.mark.slow
def test_holders_circle_within_5_percent_of_r_d(paper_run):
    name, summary = paper_run
    r_d = summary["r_d_m"]
    for m in summary["maxima"]:
        assert abs(m["holding_radius_m"]["mean_m"] - r_d) < 0.05 * r_d, (name, m)
        assert m["holding_radius_m"]["std_m"] < 0.05 * r_d, (name, m)


@pytest.mark.slow
def test_separation_of_fig_5(paper_run):
    name, summary = paper_run
    assert summary["converged_t_s"] is not None
    assert summary["separation_after_converged"]["min_m"] >= summary["r_o_m"], name
    assert summary["separation"]["min_m"] >= 10.0, name
    print(f"\n{name}: min separation {summary['separation']['min_m']:.1f} m, "
          f"{summary['sim_time_s']:.0f} s sim at {summary['real_time_factor']:.1f}x real time")


@pytest.mark.slow
def test_the_safety_filter_never_acts_in_the_paper_run_and_leaves_it_bit_identical():
    # Given paper.toml with the safety filter (d_s = 10 m, the default) and without it
    from dataclasses import replace

    from cloudtrack.scenario import SafetyConfig
    scenario = load_scenario(SCENARIOS / "paper.toml")
    on = simulate(scenario)
    off = simulate(replace(scenario, safety=SafetyConfig(min_separation_m=0.0)))
    # Then no pair is ever at risk: the filter never changes a command
    assert on.safety_active_ticks == 0 and on.record.unsafe_events == 0
    # and the run is the same to the bit, at every tick
    np.testing.assert_array_equal(on.record.pos_ned_m, off.record.pos_ned_m)
    assert on.min_separation_physics_m == off.min_separation_physics_m >= 20.0
