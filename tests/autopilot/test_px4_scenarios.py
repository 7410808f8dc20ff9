"""The shipped PX4 scenarios fit what ground.run.px4 needs (no PX4 needed): an [origin], the
synthetic sensor, real time, launch points apart, start altitudes above the safe height."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from cloudtrack.errors import SettingError
from cloudtrack.mavio.units import GeoPoint, geo_to_ned
from cloudtrack.scenario import load_scenario
from ground.run.px4 import launch_points

SCENARIOS = sorted((Path(__file__).resolve().parents[2] / "scripts" / "scenarios" / "px4").glob("*.toml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_a_px4_scenario_launches_each_plane_from_its_own_runway(path):
    sc = load_scenario(path)
    assert sc.origin is not None and sc.sensor.source == "synthetic" and sc.run.clock == "realtime"
    points = launch_points(sc)
    o = sc.origin
    # in the frame the daemons put them in (the project's geodesy, checked against Vincenty's
    # geodesic in tests/sitl/test_mavio_units_tlog_udp.py), within a centimetre
    ned = [geo_to_ned(p.lat_deg, p.lon_deg, p.alt_m, GeoPoint(o.lat_deg, o.lon_deg, o.alt_m))
           for p in points]
    for (n, e, d), u in zip(ned, sc.uavs):
        assert abs(n - u.start_position_ned_m[0]) < 0.01 and abs(e - u.start_position_ned_m[1]) < 0.01
        assert d == 0.0, "on the ground at the origin's altitude"
        assert -u.start_position_ned_m[2] > sc.launch.min_height_m, "it climbs above the safe height"
    for a, b in itertools.combinations(ned, 2):
        assert ((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2) ** 0.5 >= 2 * sc.safety.min_separation_m


def test_a_scenario_without_origin_cannot_fly_px4():
    with pytest.raises(SettingError, match="origin"):
        launch_points(load_scenario("scripts/scenarios/paper.toml"))
