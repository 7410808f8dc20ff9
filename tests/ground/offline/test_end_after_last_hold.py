"""A sweep's run ends when its mission is done (ground.sweep.outcome.MEASURED_ORBITS orbits after
the hold of its last maximum) and flies, until then, exactly what the whole duration flies: the
paper world ended early against its recorded whole mission (reference_runs.json)."""

import math

import numpy as np
import pytest

from cloudtrack.scenario import load_scenario
from ground.offline.simulation import simulate
from ground.sweep.outcome import MEASURED_ORBITS, judge
from tests.ground.offline.test_same_results_as_before import REFERENCE, SCENARIOS, TOL_M


@pytest.mark.slow
def test_the_paper_world_ended_after_its_last_hold_flies_the_whole_missions_positions():
    scenario = load_scenario(SCENARIOS / "paper.toml")
    g = scenario.guidance
    orbit_s = 2.0 * math.pi * g.holding_radius_m / g.speed_mps
    run = simulate(scenario, end_after_last_hold_s=MEASURED_ORBITS * orbit_s)
    ref = REFERENCE["paper.toml@full"]
    last_hold = ref["holders"][-1][2]
    t_end = run.record.t_s[-1]
    dt = 1.0 / scenario.run.rate_hz
    assert last_hold + MEASURED_ORBITS * orbit_s <= t_end + 1e-9 < last_hold + MEASURED_ORBITS * orbit_s + dt
    assert t_end < scenario.run.duration_s
    assert [h.uav for h in run.record.holders] == [h[0] for h in ref["holders"]]
    flown = [int(k) for k in ref["pos_ned_m_at_step"] if int(k) < len(run.record.t_s)]
    assert len(flown) >= 6  # the recorded steps up to 350 s of the 371 s flown
    for step in flown:
        np.testing.assert_allclose(run.record.pos_ned_m[step], ref["pos_ned_m_at_step"][str(step)],
                                   rtol=0.0, atol=TOL_M)
    outcome = judge(0, run.record, 1.0, run)
    print(f"\nended at {t_end:.2f} s of {scenario.run.duration_s:g} s; radius errors "
          f"{outcome.radius_error_per_maximum}")
    assert outcome.success
