"""Three patches at three altitudes 50 m apart (scripts/scenarios/layered-cloud.toml), flown on
measured gradients in the offline simulation: by the paper's flat triangle, whose holders weave
their altitude to see the vertical gradient (companion.control.weave), and by the same triangle
with vertical extent (slots 10 m above and below the leader; three slots are coplanar with the
track, so its holders weave too). Each maximum is held by a distinct UAV on its holding circle (radius within 5 % of r_d) at the maximum's altitude:
the holder's mean height over its last orbit of the run within 5 m of the maximum's (a holder
knows the altitude only once its lock-in has a window after the hand-off, two laps, and then
climbs or descends the 50 m: the summary's height, over every sample from its first orbit on,
includes that climb)."""

import tomllib
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import parse_scenario
from ground.offline.simulation import simulate
from ground.report.summary import summarize

LAYERED = Path(__file__).resolve().parents[3] / "scripts" / "scenarios" / "layered-cloud.toml"
STACKED = [[0.0, 0.0, 0.0], [-20.0, -20.0, 10.0], [-20.0, 20.0, -10.0]]
HEIGHT_TOL_M = 5.0
RADIUS_TOL = 0.05


def layered(offsets=None):
    raw = tomllib.loads(LAYERED.read_text())
    if offsets is not None:
        raw["formation"]["offsets"] = offsets
    return parse_scenario(raw, LAYERED)


def test_the_layered_cloud_spans_three_altitudes_50_m_apart_about_the_start():
    sc = layered()
    z = sorted(float(m.position_ned_m[2]) for m in sc.field.maxima)
    start = float(sc.uavs[0].start_position_ned_m[2])
    assert z == [start - 50.0, start, start + 50.0]
    assert {float(o[2]) for o in sc.formation.offsets_l_m} == {0.0}


@pytest.mark.slow
@pytest.mark.timeout(1800)  # about 60 s of CPU each; several times that on a loaded machine
@pytest.mark.parametrize("offsets", [
    pytest.param(None, id="flat"),
    pytest.param(STACKED, id="stacked"),
])
def test_each_layer_is_held_at_its_altitude_by_a_distinct_uav(offsets):
    sc = layered(offsets)
    record = simulate(sc).record
    summary = summarize(record)
    held = [m for m in summary["maxima"] if m["holder"] is not None]
    assert len(held) == 3, [(m["true_w_m"], m["holder"]) for m in summary["maxima"]]
    assert len({m["holder"] for m in held}) == 3
    r_d = summary["r_d_m"]
    for m in held:
        hr = m["holding_radius_m"]
        assert hr is not None, m
        assert abs(hr["mean_m"] - r_d) <= RADIUS_TOL * r_d, m
    orbit_s = 2.0 * np.pi * r_d / sc.guidance.speed_mps
    last = record.t_s >= record.t_s[-1] - orbit_s
    for m in held:
        z = record.pos_ned_m[last, record.uav_index(m["holder"]), 2]
        assert abs(float(z.mean()) - m["true_w_m"][2]) <= HEIGHT_TOL_M, m
