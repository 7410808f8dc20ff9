"""The shipped PX4 and ArduPlane scenarios fit what ground.run.px4 and ground.run.arduplane
need (no autopilot needed): an [origin], the synthetic sensor, real time, launch points apart,
start altitudes above the safe height; and each ArduPlane instance's argv."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from cloudtrack.errors import SettingError
from cloudtrack.mavio.units import GeoPoint, geo_to_ned
from cloudtrack.scenario import load_scenario
from cloudtrack.wire import COMPANION_PORT_BASE, GCS_PORT
from ground.run.arduplane import arduplane_children
from ground.run.px4 import launch_points

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scripts" / "scenarios"
SCENARIOS = sorted(SCENARIO_DIR.glob("px4/*.toml")) + sorted(SCENARIO_DIR.glob("arduplane/*.toml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: f"{p.parent.name}-{p.stem}")
def test_a_real_autopilot_scenario_launches_each_plane_from_its_own_runway(path):
    sc = load_scenario(path)
    assert sc.origin is not None and sc.sensor.source == "synthetic" and sc.run.clock == "realtime"
    points = launch_points(sc)
    o = sc.origin
    # in the frame the daemons put them in (the project's geodesy, checked against Vincenty's
    # geodesic in tests/sitl/test_mavio_units_tlog_udp.py), within a centimetre
    ned = [geo_to_ned(p.lat_deg, p.lon_deg, p.alt_m, GeoPoint.of_origin(o))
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


def test_each_arduplane_instance_has_its_own_ports_system_id_home_and_folder(tmp_path):
    sc = load_scenario(SCENARIO_DIR / "px4" / "three-planes.toml")
    binary = tmp_path / "ardupilot" / "build" / "sitl" / "bin" / "arduplane"
    children = arduplane_children(binary, sc, tmp_path / "run")
    assert len(children) == 3 and len({c.cwd for c in children}) == 3
    for k, (c, p) in enumerate(zip(children, launch_points(sc)), start=1):
        a = c.argv
        def arg(flag):
            return a[a.index(flag) + 1]
        assert a[0] == str(binary) and arg("--model") == "plane" and "-w" in a
        assert arg("-I") == str(k - 1) and arg("--sysid") == str(k)
        assert arg("--serial0") == f"udpclient:127.0.0.1:{COMPANION_PORT_BASE + k - 1}"
        assert arg("--serial1") == f"udpclient:127.0.0.1:{GCS_PORT}"
        assert arg("--defaults") == str(tmp_path / "ardupilot" / "Tools" / "autotest" / "models" / "plane.parm")
        lat, lon, alt, heading = map(float, arg("--home").split(","))
        assert (abs(lat - p.lat_deg) < 1e-7 and abs(lon - p.lon_deg) < 1e-7 and abs(alt - p.alt_m) < 0.01
                and heading == sc.uavs[k - 1].start_heading_deg)
