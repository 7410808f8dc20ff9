"""One companion daemon flies one SITL vehicle over UDP in lockstep onto the holding circle;
its tlog records its link."""

import math
import signal

import numpy as np
import pytest
from pymavlink import mavutil

from cloudtrack.mavio import px4
from cloudtrack.scenario import load_scenario
from tests.companion.processes import LISTENING, GroundStation, Ports, companion, sitl

SCENARIO = "tests/companion/scenarios/single.toml"


@pytest.mark.e2e
def test_one_uav_alone_converges_onto_the_holding_circle_and_holds_on_sigint(tmp_path):
    sc = load_scenario(SCENARIO)
    ports = Ports(1)
    gcs = GroundStation(ports.gcs)
    daemon = companion(SCENARIO, ports, 1, tmp_path / "companion.log", "--tlog", str(tmp_path / "c.tlog"),
                       "--event-loop", "asyncio")  # the other end-to-end runs use uvloop, the default
    daemon.wait_for_log(LISTENING)
    vehicle = sitl(SCENARIO, ports, tmp_path / "sitl.log", 75.0)
    try:
        gcs.wait_for(lambda: gcs.mode(1) == px4.MainMode.OFFBOARD, 15, "offboard")
        hold = gcs.wait_for(lambda: gcs.text_starting("ct:hold 1 "), 30, "the hold event")
        gcs.wait_for(lambda: gcs.t_s >= 65.0, 30, "65 s of sim time")
        t_stop = gcs.t_s
        daemon.signal(signal.SIGINT)
        assert daemon.wait(10) == 0
        gcs.wait_for(lambda: gcs.mode(1) == px4.MainMode.AUTO, 5, "the vehicle in hold")
    finally:
        daemon.stop()
        vehicle.stop()
        gcs.close()
    # the circle around the maximum, drifting with the wind (wind frame = NED at t = 0)
    t, n, e = np.array(gcs.positions[1]).T
    late = (t >= 45.0) & (t <= t_stop)
    centre = sc.field.maxima[0].position_ned_m[:2]
    drift = np.outer(t[late], sc.wind.velocity_ned_mps[:2])
    r = np.linalg.norm(np.stack([n[late], e[late]], 1) - drift - centre, axis=1)
    r_d = sc.guidance.holding_radius_m
    assert np.abs(r - r_d).max() < 0.05 * r_d, f"radius {r.min():.1f}..{r.max():.1f} m"
    _, _, north, east, down, _ = hold.split()
    assert math.hypot(float(north) - centre[0], float(east) - centre[1]) < 5.0
    assert "vehicle in offboard" in daemon.log() and "shutting down: vehicle to hold" in daemon.log()
    log = mavutil.mavlink_connection(str(tmp_path / "c.tlog"))
    seen = set()
    while (m := log.recv_match()) is not None:
        seen.add((m.get_type(), m.get_srcComponent()))
    assert {("HEARTBEAT", 191), ("SET_ATTITUDE_TARGET", 191), ("STATUSTEXT", 191),
            ("LOCAL_POSITION_NED", 1), ("PARAM_VALUE", 1), ("COMMAND_ACK", 1)} <= seen
