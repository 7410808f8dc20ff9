"""Three planes of a real autopilot's SITL from `run_mission.py --autopilot px4|arduplane`: the
user's own build, one instance per UAV on the autopilot's multi-vehicle ports (PX4's SIH
airplane; ArduPlane SITL, launched with TKOFF_ALT and mode TAKEOFF), each launched by its daemon
from its runway about the scenario's [origin]; the report made from the ground station's tlog in
the one frame and on the mission epoch: every patch held by a distinct UAV on its circle
(5 % of r_d), no pair closer than 10 m; and each plane, once its daemon flies it, within its
envelope: its pitch within the autopilot's own limit (the scenario's [vehicle] flight_path_max,
PX4's FW_P_LIM_MAX, ArduPlane's PTCH_LIM_MAX_DEG, which the daemon reads from the vehicle) and its
height above its runway within half the mission's altitude of it (a searcher alone after the
second hand-off, at v_min, pitched to +84 and -84 deg, once through the ground, before the
allocation kept the flight path; companion.control.allocation)."""

from __future__ import annotations

import json
import math

import pytest
from pymavlink import mavutil

from cloudtrack.mavio import px4
from cloudtrack.scenario import load_scenario
from cloudtrack.wire import VEHICLE_COMPONENT
from ground.run.mission import main

BINARY_OPTION = {"px4": "--px4", "arduplane": "--ardupilot"}
"""--autopilot -> the option naming its SITL binary (and conftest's fixture `<autopilot>_binary`)."""
FLOWN_BY_DAEMON = {"px4": lambda mode: px4.split_custom_mode(mode)[0] == px4.MainMode.OFFBOARD,
                   "arduplane": lambda mode: mode == 15}
"""--autopilot -> whether a HEARTBEAT's custom_mode is the one the daemon flies in (OFFBOARD,
GUIDED)."""


def envelope(tlog, n_uav: int, flown_by_daemon) -> dict[int, dict[str, float]]:
    """Per UAV the extremes of its pitch (ATTITUDE, deg) and height above its home
    (GLOBAL_POSITION_INT relative_alt, m) while its last HEARTBEAT says the daemon flies it."""
    out = {k: {"pitch_min_deg": math.inf, "pitch_max_deg": -math.inf,
               "height_min_m": math.inf, "height_max_m": -math.inf} for k in range(1, n_uav + 1)}
    flying = {k: False for k in out}
    conn = mavutil.mavlink_connection(str(tlog))
    try:
        while (msg := conn.recv_match(type=["HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT"])) is not None:
            k = msg.get_srcSystem()
            if msg.get_srcComponent() != VEHICLE_COMPONENT or k not in out:
                continue
            kind, e = msg.get_type(), out[k]
            if kind == "HEARTBEAT":
                flying[k] = flown_by_daemon(msg.custom_mode)
            elif flying[k] and kind == "ATTITUDE":
                pitch = math.degrees(msg.pitch)
                e["pitch_min_deg"], e["pitch_max_deg"] = min(e["pitch_min_deg"], pitch), max(e["pitch_max_deg"], pitch)
            elif flying[k]:
                h = msg.relative_alt * 1e-3
                e["height_min_m"], e["height_max_m"] = min(e["height_min_m"], h), max(e["height_max_m"], h)
    finally:
        conn.close()
    return out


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
    sc = load_scenario(scenario)
    limit = sc.vehicle.flight_path_max_deg
    found = envelope(tmp_path / "telemetry.tlog", sc.n_uav, FLOWN_BY_DAEMON[autopilot])
    print("envelope:", json.dumps(found))
    for k, u in zip(sorted(found), sc.uavs):
        e, mission_alt_m = found[k], -float(u.start_position_ned_m[2])
        assert -limit <= e["pitch_min_deg"] and e["pitch_max_deg"] <= limit, (k, e)
        assert 0.5 * mission_alt_m <= e["height_min_m"] and e["height_max_m"] <= 1.5 * mission_alt_m, (k, e)
