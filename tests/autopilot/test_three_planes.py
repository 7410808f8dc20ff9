"""Three planes of a real autopilot's SITL from `run_mission.py --autopilot px4|arduplane`: the
user's own build, one instance per UAV on the autopilot's multi-vehicle ports (PX4's SIH
airplane; ArduPlane SITL, launched with TKOFF_ALT and mode TAKEOFF), each launched by its daemon
from its runway about the scenario's [origin]; the report made from the ground station's tlog in
the one frame and on the mission epoch: every patch held by a distinct UAV on its circle
(5 % of r_d), no pair closer than 10 m."""

from __future__ import annotations

import json

import pytest

from ground.run.mission import main

BINARY_OPTION = {"px4": "--px4", "arduplane": "--ardupilot"}
"""--autopilot -> the option naming its SITL binary (and conftest's fixture `<autopilot>_binary`)."""


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.autopilot
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("autopilot", sorted(BINARY_OPTION))
def test_three_planes_hold_the_three_patches_each_its_own(autopilot, request, tmp_path):
    binary = request.getfixturevalue(f"{autopilot}_binary")  # skipped without the user's build
    scenario = f"scripts/scenarios/{autopilot}/three-planes.toml"
    assert main([scenario, "--out", str(tmp_path), "--autopilot", autopilot,
                 BINARY_OPTION[autopilot], str(binary), "--wall-timeout", "1500", "-q",
                 "--record-commands"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    print("summary:", json.dumps(summary))
    held = [m for m in summary["maxima"] if m["holder"] is not None]
    assert len(held) == 3 and len({m["holder"] for m in held}) == 3, summary["maxima"]
    r_d = summary["r_d_m"]
    for m in held:
        assert abs(m["holding_radius_m"]["mean_m"] - r_d) < 0.05 * r_d, m
    assert summary["separation"]["min_m"] >= 10.0, summary["separation"]
