"""Three ArduPlane SITL planes from `run_mission.py --autopilot arduplane`: the user's
ArduPilot build, one instance per UAV as ArduPilot's multi-vehicle SITL runs them, each
launched by its daemon (TKOFF_ALT and mode TAKEOFF) from its runway about the scenario's
[origin]; the report made from the ground station's tlog in the one frame and on the mission
epoch: every patch held by a distinct UAV on its circle (5 % of r_d), no pair closer than 10 m."""

from __future__ import annotations

import json

import pytest

from ground.run.mission import main

SCENARIO = "scripts/scenarios/arduplane/three-planes.toml"


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.autopilot
@pytest.mark.timeout(1800)
def test_three_arduplanes_hold_the_three_patches_each_its_own(arduplane_binary, tmp_path):
    assert main([SCENARIO, "--out", str(tmp_path), "--autopilot", "arduplane",
                 "--ardupilot", str(arduplane_binary), "--wall-timeout", "1500", "-q"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    print("summary:", json.dumps(summary))
    held = [m for m in summary["maxima"] if m["holder"] is not None]
    assert len(held) == 3 and len({m["holder"] for m in held}) == 3, summary["maxima"]
    r_d = summary["r_d_m"]
    for m in held:
        assert abs(m["holding_radius_m"]["mean_m"] - r_d) < 0.05 * r_d, m
    assert summary["separation"]["min_m"] >= 10.0, summary["separation"]
