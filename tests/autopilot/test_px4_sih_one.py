"""One PX4 SIH airplane (the user's PX4 SITL, airframe 10041, PX4's default parameters), flown
by one companion daemon with no relay: from a take-off it asks for itself (--takeoff), into
OFFBOARD once airborne, onto the patch its synthetic sensor finds; the holding circle held
to 5 % of r_d (its mean radius about the circle it flew; each sample within 10 %) and the
altitude to +-5 m for 3 minutes once its lock-in knows the altitude; then kill -9 of the daemon and PX4's
own failsafe within COM_OF_LOSS_T + 0.5 s. The figures are written to DIR/figures.json."""

from __future__ import annotations

import json
import math
import re
import time

import numpy as np
import pytest

from cloudtrack.mavio import px4
from cloudtrack.scenario import load_scenario
from companion.control.weave import WINDOW_LAPS
from ground.run.px4 import px4_binary as checked_px4, px4_children
from tests.autopilot.autopilot_run import Instances, Station
from tests.companion.peers import free_udp_port
from tests.companion.processes import LISTENING, Process

SCENARIO = "scripts/scenarios/px4/one-plane.toml"
HOLD_S = 180.0
"""The acceptance's 3 minutes."""
RADIUS_TOL = 0.05
ALT_TOL_M = 5.0
SETTLE_LAPS = WINDOW_LAPS + 1.0
"""Laps of the holding circle after the hold event before the 3 minutes are measured: a lone
holder learns its maximum's altitude from its own lock-in only once that has a window of
WINDOW_LAPS laps of its circle (companion/control/weave.py), and then climbs or descends to
it within about a lap; before, it circles at the altitude its search left it at (taken at
90 m of its climb at some 23 deg, it levels off at about 112 m). Its leader moves its circle
onto its converging estimate of the patch meanwhile."""



def settle_s(sc) -> float:
    """SETTLE_LAPS of the scenario's holding circle, s."""
    return SETTLE_LAPS * 2.0 * math.pi * sc.guidance.holding_radius_m / sc.guidance.speed_mps


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.autopilot
@pytest.mark.timeout(1200)
def test_one_px4_plane_takes_off_finds_the_patch_holds_it_and_fails_safe_when_its_daemon_dies(
        px4_binary, tmp_path):
    sc = load_scenario(SCENARIO)
    r_d = sc.guidance.holding_radius_m
    settle = settle_s(sc)
    centre = sc.field.maxima[0].position_ned_m  # the true patch (no wind: it stays there)
    station = Station(sc)
    vehicle = Instances(px4_children(checked_px4(px4_binary), sc, tmp_path))
    daemon = None
    figures = {}
    try:
        station.wait_for(lambda: 1 in station.heartbeats, 60, "PX4's heartbeat")
        station.fast_modes(1)
        t0 = time.monotonic()
        daemon = Process(["-m", "companion.cli", "--scenario", SCENARIO, "--uav", "1",
                          "--vehicle", "udpin://127.0.0.1:14540",
                          "--bus-bind", f"127.0.0.1:{free_udp_port()}", "--takeoff",
                          "--mission-epoch", f"{time.time():.3f}",
                          "--tlog", str(tmp_path / "companion.tlog")], tmp_path / "companion.log")
        daemon.wait_for_log(LISTENING)
        station.wait_for(lambda: station.mode(1) == px4.MainMode.OFFBOARD, 240, "OFFBOARD")
        figures["start_to_offboard_s"] = time.monotonic() - t0
        hold = station.wait_for(lambda: station.text_starting("ct:hold 1 "), 400, "the hold event")
        t_hold = time.monotonic()
        figures["start_to_hold_s"] = t_hold - t0
        _, _, north, east, down, _ = hold.split()
        held = np.array([float(north), float(east), float(down)])
        figures["hold_centre_error_m"] = math.dist(held[:2], centre[:2])
        # the circle: the 3 minutes from settle_s(sc) after the hold event
        while time.monotonic() < t_hold + settle + HOLD_S:
            station.pump()
            assert station.mode(1) == px4.MainMode.OFFBOARD, "the plane left OFFBOARD"
        figures.update(station.circle_figures(1, t_hold + settle, centre[:2]))
        # kill -9: PX4's own failsafe after its offboard timeout
        timeout_s = float(re.search(r"setpoint timeout ([0-9.]+) s", daemon.log()).group(1))
        t_kill = time.monotonic()
        daemon.proc.kill()
        station.wait_for(lambda: station.mode(1) != px4.MainMode.OFFBOARD, 10, "PX4's failsafe")
        t_fs, mode = next((t, m) for t, m in station.mode_changes[1] if t > t_kill)
        figures.update(com_of_loss_t_s=timeout_s, kill_to_failsafe_s=t_fs - t_kill,
                       failsafe_main_mode=int(mode))
    finally:
        (tmp_path / "figures.json").write_text(json.dumps(figures, indent=1))
        print("figures:", json.dumps(figures))
        if daemon is not None:
            daemon.stop()
        vehicle.stop()
        station.close()
    assert figures["kill_to_failsafe_s"] <= figures["com_of_loss_t_s"] + 0.5
    assert figures["circle_centre_error_m"] < 0.1 * sc.field.maxima[0].sigma_m, "the patch found"
    assert abs(figures["radius_m"][1] - r_d) < RADIUS_TOL * r_d, "r_d held (the mean radius)"
    assert max(abs(figures["radius_m"][0] - r_d), abs(figures["radius_m"][2] - r_d)) < 2 * RADIUS_TOL * r_d
    assert max(map(abs, figures["altitude_error_m"])) <= ALT_TOL_M, "the altitude held"
