"""One PX4 SIH airplane (the user's PX4 SITL, airframe 10041, PX4's default parameters), flown
by one companion daemon with no relay: from a take-off it asks for itself (--takeoff), into
OFFBOARD once airborne, onto the patch its synthetic sensor finds; the holding circle held
to 5 % of r_d and the altitude to +-5 m for 3 minutes; then kill -9 of the daemon and PX4's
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
from tests.autopilot.px4_run import Px4Instances, Px4Station
from tests.companion.peers import free_udp_port
from tests.companion.processes import LISTENING, Process

SCENARIO = "scripts/scenarios/px4/one-plane.toml"
HOLD_S = 180.0
"""The acceptance's 3 minutes."""
RADIUS_TOL = 0.05
ALT_TOL_M = 5.0
SETTLE_S = 120.0
"""Wall time after the hold event for the circle to come within the tolerances."""


def circle_errors(track: np.ndarray, centre_ned: np.ndarray, r_d: float) -> tuple[np.ndarray, np.ndarray]:
    """Relative radius error and altitude error (m) of each sample about the circle's centre
    (the patch as the daemon estimated it: its hold event)."""
    r = np.hypot(track[:, 1] - centre_ned[0], track[:, 2] - centre_ned[1])
    return (r - r_d) / r_d, track[:, 3] - centre_ned[2]


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.autopilot
@pytest.mark.timeout(1200)
def test_one_px4_plane_takes_off_finds_the_patch_holds_it_and_fails_safe_when_its_daemon_dies(
        px4_binary, tmp_path):
    sc = load_scenario(SCENARIO)
    r_d = sc.guidance.holding_radius_m
    centre = sc.field.maxima[0].position_ned_m  # the true patch (no wind: it stays there)
    station = Px4Station(sc)
    vehicle = Px4Instances(px4_binary, sc, tmp_path)
    daemon = None
    figures = {}
    try:
        station.wait_for(lambda: 1 in station.heartbeats, 60, "PX4's heartbeat")
        station.fast_heartbeats(1)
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
        # the circle: the first 180 s run within the tolerances, after at most SETTLE_S
        start = None
        while True:
            station.pump()
            assert station.mode(1) == px4.MainMode.OFFBOARD, "the plane left OFFBOARD"
            now = time.monotonic()
            track = station.track(1, t_hold)
            if track.size:
                rel, dz = circle_errors(track, held, r_d)
                bad = (np.abs(rel) > RADIUS_TOL) | (np.abs(dz) > ALT_TOL_M)
                start = track[np.nonzero(bad)[0][-1] + 1, 0] if bad.any() and not bad[-1] else (
                    None if bad.any() else track[0, 0])
            if start is not None and now - start >= HOLD_S:
                break
            assert now - t_hold < SETTLE_S + HOLD_S, "no 3 minutes within the tolerances"
        window = station.track(1, start)
        rel, dz = circle_errors(window, held, r_d)
        roll = np.array([r for t, r in station.roll[1] if t >= start])
        figures.update(hold_window_s=float(window[-1, 0] - window[0, 0]),
                       settle_after_hold_s=float(start - t_hold),
                       radius_m=[float(r_d * (1 + rel.min())), float(r_d * (1 + rel.mean())),
                                 float(r_d * (1 + rel.max()))],
                       altitude_error_m=[float(dz.min()), float(dz.max())],
                       bank_deg_mean=float(np.degrees(np.abs(roll).mean())),
                       bank_deg_theory=math.degrees(math.atan(sc.guidance.speed_mps ** 2 / (9.80665 * r_d))))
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
    assert figures["hold_centre_error_m"] < 0.1 * sc.field.maxima[0].sigma_m, "the patch found"
