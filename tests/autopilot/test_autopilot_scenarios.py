"""The shipped PX4 and ArduPlane scenarios fit what ground.run.px4 and ground.run.arduplane
need (no autopilot needed): an [origin], the synthetic sensor, real time, launch points apart,
start altitudes above the safe height; the three-plane search plans send the searchers at the
next patch and clear of the holders' circles; and each ArduPlane instance's argv."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

import pytest

from cloudtrack.errors import SettingError
from cloudtrack.mavio.units import GeoPoint, geo_to_ned
from cloudtrack.scenario import load_scenario
from cloudtrack.wire import COMPANION_PORT_BASE, GCS_PORT
from companion.control.params import ControlParams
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


def _leg(centre: np.ndarray, heading_rad: float, r_d_m: float, length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The forced leg after a release (companion.control.mission), horizontal (north, east):
    the leader circles clockwise (guidance: chi = lambda + pi / 2 on the circle), so it heads
    `heading_rad` at the point of bearing heading - 90 deg from the centre, and flies on until
    `length_m` past the centre along the heading."""
    h = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    bearing = heading_rad - math.pi / 2
    start = centre + r_d_m * np.array([math.cos(bearing), math.sin(bearing)])
    return start, start + length_m * h


def _distance_to_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    s = float(np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0))
    return float(np.linalg.norm(p - (a + s * (b - a))))


@pytest.mark.parametrize("autopilot", ["px4", "arduplane"])
def test_a_three_plane_search_plan_sends_the_searchers_at_the_next_patch_clear_of_the_holders(autopilot):
    """The k-th release's leg (`search_heading_deg[k]`, wind frame = NED here: no wind) leaves the
    k-th patch found within asin(sigma / d) of the bearing of a patch not yet held, d away, so it
    passes within sigma of that patch, where its slope is steepest; and stays r_d + r_o clear of
    every other held patch, outside its holder's circle and the avoidance's reach. The first patch
    is the one nearest the launch points (the group climbs the gradient to the closest maximum).
    The plan flown until session 12, [45, 270], read "west" with x drawn east (Fig. 4's plot): from
    the second patch its leg ended 125 m from the first, inside its holder's circle (PX4), and
    90 deg off the third's bearing (both)."""
    sc = load_scenario(SCENARIO_DIR / autopilot / "three-planes.toml")
    assert not np.any(sc.wind.velocity_ned_mps)
    mission = ControlParams.from_scenario(sc).mission
    r_d, r_o = sc.guidance.holding_radius_m, sc.avoidance.r_o
    maxima = [(np.asarray(m.position_ned_m[:2], dtype=float), m.sigma_m) for m in sc.field.maxima]
    launch = np.mean([u.start_position_ned_m[:2] for u in sc.uavs], axis=0)
    held = [min(range(len(maxima)), key=lambda i: np.linalg.norm(maxima[i][0] - launch))]
    for heading_deg in mission.search_heading_deg:
        centre, sigma = maxima[held[-1]]
        h = math.radians(heading_deg)
        start, end = _leg(centre, h, r_d, mission.leave_margin_for(sigma))
        for i in held[:-1]:
            assert _distance_to_segment(maxima[i][0], start, end) >= r_d + r_o, (heading_deg, i)
        def off(i):
            d = maxima[i][0] - centre
            return abs(math.remainder(math.atan2(d[1], d[0]) - h, math.tau))
        nxt = min((i for i in range(len(maxima)) if i not in held), key=off)
        d_m = float(np.linalg.norm(maxima[nxt][0] - centre))
        assert off(nxt) <= math.asin(maxima[nxt][1] / d_m), (heading_deg, nxt, math.degrees(off(nxt)))
        held.append(nxt)
    assert sorted(held) == list(range(len(maxima))), "the plan leads to every patch"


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
