"""The same tuning in other worlds, on measured gradients (more UAVs, maxima elsewhere, wind up
to 2 m/s, more sensor noise): every maximum held by a distinct UAV while there are UAVs enough,
on its holding circle, and never a pair closer than 10 m. Flown in the offline simulation."""

import tomllib
from pathlib import Path

import pytest

from ground.offline.simulation import simulate
from ground.report.summary import summarize
from cloudtrack.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[3] / "scripts" / "scenarios"
PAPER_MEASURED = SCENARIOS / "paper-measured.toml"
CORNERS = ("wide-fast.toml", "ten-uavs.toml")
"""The robustness sweep's corners, with tunings of their own (test_corner_worlds.py)."""
OWN_TEST = ("layered-cloud.toml",)
"""Flown by a test of its own that asks more of it (test_layered_cloud.py: the altitudes too)."""
WORLDS = sorted(p for p in SCENARIOS.glob("*.toml")
                if not p.name.startswith("paper") and p.name not in CORNERS + OWN_TEST)
SAME_TUNING = ("guidance", "avoidance", "vehicle", "mission")


def test_there_are_at_least_three_other_worlds():
    assert len(WORLDS) >= 3, [p.name for p in WORLDS]


@pytest.mark.parametrize("path", WORLDS, ids=lambda p: p.stem)
def test_each_world_keeps_the_paper_tuning_and_differs_from_the_paper(path):
    world, paper = tomllib.loads(path.read_text()), tomllib.loads(PAPER_MEASURED.read_text())
    for section in SAME_TUNING:
        assert world[section] == paper[section], f"{path.name} [{section}] is not the same tuning"
    sc = load_scenario(path)
    assert sc.guidance.gradient == "measured"
    assert float((sc.wind.velocity_ned_mps ** 2).sum() ** 0.5) <= 2.0
    assert world["field"] != paper["field"] or len(world["uav"]) != len(paper["uav"])


@pytest.mark.slow
@pytest.mark.parametrize("path", WORLDS, ids=lambda p: p.stem)
def test_every_maximum_is_held_by_a_distinct_uav_on_its_circle(path):
    sc = load_scenario(path)
    summary = summarize(simulate(sc).record)
    held = [m for m in summary["maxima"] if m["holder"] is not None]
    expected = min(len(sc.field.maxima), sc.n_uav)
    assert len(held) == expected, [(m["true_w_m"], m["holder"]) for m in summary["maxima"]]
    assert len({m["holder"] for m in held}) == len(held)
    r_d = summary["r_d_m"]
    for m in held:
        assert abs(m["holding_radius_m"]["mean_m"] - r_d) < 0.05 * r_d, m
    assert summary["separation"]["min_m"] >= 10.0, summary["separation"]
