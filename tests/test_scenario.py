"""Scenario files: the shipped ones load; ones the program cannot run are refused by key."""

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import (GuidanceConfig, ScenarioError, VehicleConfig, key_reference,
                                load_scenario, parse_scenario)

SCENARIOS = Path(__file__).resolve().parent.parent / "scripts" / "scenarios"
PAPER = SCENARIOS / "paper.toml"


def paper_dict() -> dict:
    return tomllib.loads(PAPER.read_text())


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_scenarios_load(path):
    sc = load_scenario(path)
    assert sc.n_uav == sc.formation.offsets_l_m.shape[0]
    assert sc.field.maxima


def test_paper_scenario_is_section_6():
    sc = load_scenario(PAPER)
    np.testing.assert_array_equal(
        sc.formation.offsets_l_m, [[0, 0, 0], [-20, -20, 0], [-20, 20, 0]]
    )
    centres = [tuple(m.position_ned_m[:2]) for m in sc.field.maxima]
    assert centres == [(0, -200), (200, 100), (-200, 100)]
    assert sc.avoidance.r_o == 20.0


def test_arrays_are_read_only():
    sc = load_scenario(PAPER)
    with pytest.raises(ValueError):
        sc.uavs[0].start_position_ned_m[0] = 1.0


def _refused(data: dict, key: str, why: str):
    with pytest.raises(ScenarioError, match=why) as info:
        parse_scenario(data)
    assert info.value.key == key


def test_missing_key_is_named():
    d = paper_dict()
    del d["guidance"]["L2"]
    _refused(d, "guidance.L2", "missing")


def test_wrong_shape_is_named():
    d = paper_dict()
    d["uav"][1]["start_position"] = [1.0, 2.0]
    _refused(d, "uav[1].start_position", "3 numbers")


def test_offsets_must_match_uavs():
    d = paper_dict()
    d["formation"]["offsets"] = d["formation"]["offsets"][:2]
    _refused(d, "formation.offsets", "2 offsets for 3")


def test_L1_above_twice_holding_radius_is_refused():
    d = paper_dict()
    d["guidance"]["L1"] = 2 * d["guidance"]["holding_radius"] + 1
    _refused(d, "guidance.L1", "exceeds 2 r_d")


def test_paper_triangle_flies_12_6_and_20_4_m_s_on_its_circle_and_passes():
    # DESIGN.md: the inner slot 12.6, the outer 20.4 m/s around 16 on the 80 m circle
    sc = parse_scenario(paper_dict())
    assert sc.vehicle.v_min_mps <= 16.0 * math.hypot(20, 60) / 80 <= 16.0 * math.hypot(20, 100) / 80 \
        <= sc.vehicle.v_max_mps


@pytest.mark.parametrize("offset, speed", [([-20.0, 40.0, 0.0], "8.9"), ([-120.0, 0.0, 0.0], "28.8")])
def test_a_slot_that_cannot_keep_its_airspeed_on_the_holding_circle_is_refused(offset, speed):
    """Issue 10, defect 2: the inner slot 40 m to the circle's side flies 8.9 m/s (below
    v_min = 10), a slot 120 m behind 28.8 m/s (above v_max = 25); the check names the slot."""
    d = paper_dict()
    d["formation"]["offsets"][2] = offset
    _refused(d, "formation.offsets[2]", f"flies {speed} m/s on the 80 m holding circle")


@pytest.mark.parametrize("speed", [0.0, -3.0])
def test_nonpositive_speed_is_refused(speed):
    d = paper_dict()
    d["uav"][2]["speed"] = speed
    _refused(d, "uav[2].speed", "must be > 0")


def test_speed_outside_vehicle_limits_is_refused():
    d = paper_dict()
    d["guidance"]["speed"] = 40.0
    _refused(d, "guidance.speed", "outside")


def test_misspelt_key_is_refused():
    d = paper_dict()
    d["avoidance"]["r0"] = 20.0
    _refused(d, "avoidance.r0", "unknown key")


def test_bad_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[run\nduration_s = 1")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")


def test_readme_key_reference_is_the_schema():
    readme = (SCENARIOS.parents[1] / "README.md").read_text()
    assert key_reference() in readme


def _file_keys(table: dict, where: str = "") -> set[str]:
    """The dotted keys of a TOML table in the reference's spelling ("uav[i].speed")."""
    keys = set()
    for name, value in table.items():
        here = f"{where}.{name}" if where else name
        if isinstance(value, dict):
            keys |= _file_keys(value, here)
        elif isinstance(value, list) and value and all(isinstance(t, dict) for t in value):
            for t in value:
                keys |= _file_keys(t, here + "[i]")
        else:
            keys.add(here)
    return keys


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.name)
def test_every_key_a_shipped_file_uses_is_in_the_reference(path):
    reference_keys = {row.split("`")[1] for row in key_reference().splitlines()[2:]}
    assert _file_keys(tomllib.loads(path.read_text())) <= reference_keys


@pytest.mark.parametrize("section, key, value, why", [
    ("vehicle", "v_max", 150.0, "must be <= 100, got 150"),
    ("vehicle", "setpoint_timeout", 0.01, "must be >= 0.05, got 0.01"),
    ("guidance", "gamma_max_deg", 90.0, "must be < 90, got 90"),
    ("sensor", "noise_std", -0.1, "must be >= 0, got -0.1"),
    ("run", "clock", "fast", "must be one of lockstep, realtime"),
    ("run", "seed", 1.5, "must be an integer"),
])
def test_out_of_range_values_are_refused_with_the_bound(section, key, value, why):
    d = paper_dict()
    d[section][key] = value
    _refused(d, f"{section}.{key}", why)


def test_sections_built_in_code_are_checked_as_files_are():
    with pytest.raises(ScenarioError, match="guidance.L1: L1 = 200 m exceeds 2 r_d = 160 m"):
        GuidanceConfig(holding_radius_m=80.0, L1_m=200.0, L2_m=80.0, T_chi_s=0.5, T_gamma_s=0.5,
                       speed_mps=16.0)
    with pytest.raises(ScenarioError, match="vehicle.v_min: must be below vehicle.v_max = 12"):
        VehicleConfig(v_min_mps=14.0, v_max_mps=12.0)


def test_missing_uav_tables_and_unknown_sections_are_named():
    d = paper_dict()
    del d["uav"]
    _refused(d, "uav", "missing")
    d = paper_dict()
    d["guidnace"] = {}
    _refused(d, "guidnace", "unknown section")
    d = paper_dict()
    d["field"]["maximum"][1]["sigma_m"] = 3.0
    _refused(d, "field.maximum[1].sigma_m", "unknown key")
    d = paper_dict()
    d["field"]["maximum"][1]["sigma"] = 0.0
    _refused(d, "field.maximum[1].sigma", "must be > 0")
