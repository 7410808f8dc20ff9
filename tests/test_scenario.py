"""Scenario files: the shipped ones load; ones the program cannot run are refused by key."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import ScenarioError, load_scenario, parse_scenario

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
