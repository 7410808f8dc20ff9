"""One ArduPlane SITL plane (the user's ArduPilot build, `--model plane` with ArduPilot's own
plane.parm, no parameter of ours), flown by one companion daemon with no relay: from the
take-off it asks for itself (--takeoff: TKOFF_ALT and mode TAKEOFF), into GUIDED once
airborne, onto the patch its synthetic sensor finds; the holding circle held to 5 % of r_d
(its mean radius about the circle it flew; each sample within 10 %) and the altitude to
+-5 m for 3 minutes. Then kill -9 of the daemon: ArduPlane stays in GUIDED (no failsafe is
tied to a companion's setpoints), holds the last attitude target for its hard-coded 3 s and
then flies its own guided navigation; the figures say after how long its bank leaves the
circle's. Written to DIR/figures.json."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.scenario import load_scenario
from companion.vehicle.flavour import ARDUPLANE_GUIDED
from ground.run.arduplane import ardupilot_binary, arduplane_children
from tests.autopilot.autopilot_run import Instances, Station
from tests.autopilot.test_px4_sih_one import ALT_TOL_M, HOLD_S, RADIUS_TOL, settle_s
from tests.companion.peers import free_udp_port
from tests.companion.processes import LISTENING, BusListener, Process

SCENARIO = "scripts/scenarios/arduplane/one-plane.toml"
AFTER_KILL_S = 30.0
"""Wall time watched after the kill."""
BANK_LEFT_DEG = 5.0
"""The bank has left the circle's when it differs from the circle's mean by more than this."""


def arduplane_mode(custom_mode: int) -> int:
    return int(custom_mode)


@pytest.mark.e2e
@pytest.mark.slow
@pytest.mark.autopilot
@pytest.mark.timeout(1200)
def test_one_arduplane_takes_off_finds_the_patch_holds_it_and_flies_on_its_own_when_its_daemon_dies(
        arduplane_binary, tmp_path):
    sc = load_scenario(SCENARIO)
    r_d = sc.guidance.holding_radius_m
    centre = sc.field.maxima[0].position_ned_m  # the true patch (no wind: it stays there)
    station = Station(sc, arduplane_mode)
    vehicle = Instances(arduplane_children(ardupilot_binary(arduplane_binary), sc, tmp_path))
    bus = BusListener(free_udp_port())  # the daemon's member states: its formation error
    daemon = None
    figures = {}

    def heard(condition):
        bus.poll()
        return condition()
    try:
        station.wait_for(lambda: 1 in station.heartbeats, 60, "ArduPlane's heartbeat")
        station.fast_modes(1)
        station.ask_interval(1, mavlink.MAVLINK_MSG_ID_ATTITUDE, 0.05)  # 1 Hz by default: the
        # end of ArduPlane's 3 s hold after the kill is read from the bank
        t0 = time.monotonic()
        daemon = Process(["-m", "companion.cli", "--scenario", SCENARIO, "--uav", "1",
                          "--vehicle", "udpin://127.0.0.1:14540",
                          "--bus-bind", f"127.0.0.1:{free_udp_port()}", "--takeoff",
                          "--bus-peer", f"127.0.0.1:{bus.sock.getsockname()[1]}",
                          "--mission-epoch", f"{time.time():.3f}",
                          "--tlog", str(tmp_path / "companion.tlog")], tmp_path / "companion.log")
        daemon.wait_for_log(LISTENING)
        station.wait_for(lambda: station.flight_mode(1) == ARDUPLANE_GUIDED, 300, "GUIDED")
        figures["start_to_guided_s"] = time.monotonic() - t0
        hold = station.wait_for(lambda: heard(lambda: station.text_starting("ct:hold 1 ")), 500,
                                "the hold event")
        t_hold = time.monotonic()
        figures["start_to_hold_s"] = t_hold - t0
        _, _, north, east, down, _ = hold.split()
        figures["hold_centre_error_m"] = math.dist((float(north), float(east)), centre[:2])
        while time.monotonic() < t_hold + settle_s(sc) + HOLD_S:
            station.pump()
            bus.poll()
            assert station.flight_mode(1) == ARDUPLANE_GUIDED, "the plane left GUIDED"
        figures.update(station.circle_figures(1, t_hold + settle_s(sc), centre[:2]))
        # kill -9: what ArduPlane does on its own
        bank = float(np.degrees(np.mean([x for t, x in station.roll[1] if t >= t_hold + settle_s(sc)])))
        t_kill = time.monotonic()
        daemon.proc.kill()
        while time.monotonic() < t_kill + AFTER_KILL_S:
            station.pump()
        after = [(t - t_kill, math.degrees(x)) for t, x in station.roll[1] if t > t_kill]
        left = next((t for t, x in after if abs(x - bank) > BANK_LEFT_DEG), None)
        figures.update(kill_to_bank_left_s=left, bank_after_kill_deg=after[-1][1],
                       modes_after_kill=[m for t, m in station.mode_changes[1] if t > t_kill],
                       mode_after_kill=station.flight_mode(1))
    finally:
        errors = np.array([m.formation_error_m for m in bus.history if math.isfinite(m.formation_error_m)])
        if errors.size:
            figures["formation_error_m_median_p95"] = [float(np.median(errors)),
                                                       float(np.percentile(errors, 95))]
            series, last_s = [], -math.inf  # every 5 s of the vehicle's time
            for m in bus.history:
                if math.isfinite(m.formation_error_m) and m.t_s >= last_s + 5.0:
                    v = np.asarray(m.vel_ned_mps, dtype=float)
                    along = float(np.dot(m.acc_cmd_ned_mps2, v) / max(np.linalg.norm(v), 1e-9))
                    series.append([round(m.t_s, 1), round(m.formation_error_m, 1),
                                   round(float(np.linalg.norm(v)), 1), round(along, 2)])
                    last_s = m.t_s
            figures["formation_error_m_speed_mps_vdot_cmd_series"] = series
        (tmp_path / "figures.json").write_text(json.dumps(figures, indent=1))
        print("figures:", json.dumps(figures))
        if daemon is not None:
            daemon.stop()
        vehicle.stop()
        station.close()
        bus.sock.close()
    assert figures["circle_centre_error_m"] < 0.1 * sc.field.maxima[0].sigma_m, "the patch found"
    assert abs(figures["radius_m"][1] - r_d) < RADIUS_TOL * r_d, "r_d held (the mean radius)"
    assert max(abs(figures["radius_m"][0] - r_d), abs(figures["radius_m"][2] - r_d)) < 2 * RADIUS_TOL * r_d
    assert max(map(abs, figures["altitude_error_m"])) <= ALT_TOL_M, "the altitude held"
    assert figures["mode_after_kill"] == ARDUPLANE_GUIDED, "no failsafe: ArduPlane stays in GUIDED"
    assert figures["kill_to_bank_left_s"] is not None and figures["kill_to_bank_left_s"] >= 2.5, \
        "the last attitude target held for its 3 s before ArduPlane's own navigation"
