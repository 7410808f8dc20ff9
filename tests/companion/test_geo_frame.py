"""The swarm's one frame (companion.vehicle.geo_frame): a vehicle's local NED positions put in
the scenario's NED frame about its [origin], from HOME_POSITION or GLOBAL_POSITION_INT as a
PX4 sends them (real MAVLink bytes through the core; explicit time)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from cloudtrack.mavio.units import GeoPoint, ned_to_geo
from cloudtrack.scenario import OriginConfig, load_scenario
from cloudtrack.schema import ScenarioError
from companion.vehicle.geo_frame import GeoFrame
from tests.companion.test_core import SCENARIO, Bench, bus_states

ORIGIN = OriginConfig(lat_deg=47.397742, lon_deg=8.545594, alt_m=488.0)


def geodetic_e7(ned_m, origin=ORIGIN):
    # the geodesy itself is checked against Vincenty's geodesic in tests/sitl/test_mavio_units_tlog_udp.py
    lat, lon, alt = ned_to_geo(np.asarray(ned_m, dtype=float), GeoPoint.of_origin(origin))
    return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000))


def home_position(home_ned_m, home_local_m):
    lat, lon, alt = geodetic_e7(home_ned_m)
    return mavlink.MAVLink_home_position_message(lat, lon, alt, *home_local_m, [1, 0, 0, 0],
                                                 0, 0, 0, 0)


def origin_scenario(tmp_path: Path) -> str:
    path = tmp_path / "single-origin.toml"
    path.write_text(SCENARIO.read_text() + "\n[origin]\nlat_deg = 47.397742\nlon_deg = 8.545594\n"
                                           "alt_m = 488.0\n")
    return str(path)


def test_origin_is_optional_and_checked_with_its_key(tmp_path):
    assert load_scenario(SCENARIO).origin is None, "absent: each vehicle's local frame"
    assert load_scenario(origin_scenario(tmp_path)).origin == ORIGIN
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO.read_text() + "\n[origin]\nlat_deg = 91.0\nlon_deg = 8.5\n")
    with pytest.raises(ScenarioError, match=r"origin\.lat_deg"):
        load_scenario(bad)


def test_home_position_puts_the_local_frame_about_the_scenario_origin():
    # Given a PX4 whose home stands 300 m north and 200 m west of the origin, 12 m higher,
    # while its local origin is 5 m south, 3 m east and 1 m above its home
    frame = GeoFrame(ORIGIN)
    assert not frame.known
    home_ned = np.array([300.0, -200.0, -12.0])
    home_local = np.array([5.0, -3.0, 1.0])
    assert frame.on_message(home_position(home_ned, home_local))
    # Then a local position maps to the scenario frame to the precision of degE7 and mm
    p_local = np.array([105.0, 47.0, -99.0])
    np.testing.assert_allclose(frame.to_scenario(p_local), home_ned + p_local - home_local, atol=0.02)
    np.testing.assert_allclose(frame.home.pos_ned_m, home_ned, atol=0.02)
    assert frame.zero_alt_amsl_m == ORIGIN.alt_m


def test_global_position_is_paired_with_the_local_position_along_the_velocity():
    # Given a plane flying east at 12 m/s, its GLOBAL_POSITION_INT stamped 40 ms after the local
    frame = GeoFrame(ORIGIN)
    offset = np.array([-250.0, 80.0, 3.0])
    local = np.array([10.0, 20.0, -60.0])
    vel = np.array([0.0, 12.0, 0.0])
    frame.on_message(mavlink.MAVLink_local_position_ned_message(1000, *local, *vel))
    lat, lon, alt = geodetic_e7(local + offset + vel * 0.040)
    assert frame.on_message(mavlink.MAVLink_global_position_int_message(
        1040, lat, lon, alt, 60000, 0, 1200, 0, 9000))
    np.testing.assert_allclose(frame.offset_ned_m, offset, atol=0.02)


def test_a_global_position_far_from_any_local_one_in_time_teaches_nothing():
    frame = GeoFrame(ORIGIN)
    frame.on_message(mavlink.MAVLink_local_position_ned_message(1000, 0, 0, -50, 12, 0, 0))
    lat, lon, alt = geodetic_e7([0, 0, -50])
    assert not frame.on_message(mavlink.MAVLink_global_position_int_message(
        1500, lat, lon, alt, 50000, 1200, 0, 0, 0))
    assert not frame.known


def test_a_vehicle_hundreds_of_km_away_is_refused(caplog):
    frame = GeoFrame(ORIGIN)
    assert not frame.on_message(home_position([3.0e5, 0.0, 0.0], [0.0, 0.0, 0.0]))
    assert not frame.known and "refusing" in caplog.text


def test_without_origin_the_local_frame_is_the_scenarios_and_the_home_gives_the_altitude():
    frame = GeoFrame(None)
    assert frame.known and frame.zero_alt_amsl_m is None
    lat, lon, alt = geodetic_e7([0, 0, 0])
    frame.on_message(mavlink.MAVLink_home_position_message(lat, lon, alt, 0, 0, -2.0, [1, 0, 0, 0],
                                                           0, 0, 0, 0))
    assert frame.zero_alt_amsl_m == pytest.approx(ORIGIN.alt_m - 2.0, abs=1e-3)
    np.testing.assert_array_equal(frame.to_scenario(np.array([1.0, 2.0, 3.0])), [1.0, 2.0, 3.0])


def test_the_daemon_flies_nothing_until_the_frame_is_known_then_in_the_scenario_frame(tmp_path):
    # Given a daemon whose scenario has an [origin], a PX4-like vehicle in the air at local
    # (0, 0, -100) whose home stands 150 m south and 80 m west of the origin
    b = Bench(scenario=origin_scenario(tmp_path))
    b.up()
    t = 0

    def tick():
        nonlocal t
        t += 40
        b.send(mavlink.MAVLink_attitude_quaternion_message(t, 1.0, 0, 0, 0, 0, 0, 0),
               mavlink.MAVLink_local_position_ned_message(t, 16.0 * t / 1000, 0.0, -100.0,
                                                          16.0, 0.0, 0.0))
        b.run_until(t / 1000)

    for _ in range(25):
        tick()
    assert b.core.node is None, "no laws before the frame is known"
    assert b.of("SET_ATTITUDE_TARGET"), "the neutral setpoint streams meanwhile"
    # When its HOME_POSITION comes (home at local (0, 0, 0))
    b.send(home_position([-150.0, -80.0, 0.0], [0.0, 0.0, 0.0]))
    for _ in range(25):
        tick()
    # Then the node flies and puts its position on the bus in the scenario frame
    state = bus_states(b)[-1]
    np.testing.assert_allclose(state.pos_ned_m, [-150.0 + 16.0 * t / 1000, -80.0, -100.0], atol=0.05)
