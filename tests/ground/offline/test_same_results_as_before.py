"""A change meant to make the offline simulation fast (issue 9) keeps what it computes: the same
positions, hand-offs and formation time for the same seed, against values recorded from the code
(reference_runs.json, which says from which commit; recorded again only by a change that is meant
to change the laws).

Positions must agree to 1e-9 m (bit-identical where the arithmetic is unchanged; 1e-9 leaves room
for a reordered sum, never for a different law), found times and the formed time to 1e-9 s."""

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from cloudtrack.scenario import load_scenario
from ground.offline.simulation import simulate

HERE = Path(__file__).resolve().parent
SCENARIOS = HERE.parents[2] / "scripts" / "scenarios"
REFERENCE = json.loads((HERE / "reference_runs.json").read_text())
TOL_M = 1e-9
TOL_S = 1e-9


def fly(name: str, duration_s: float | None):
    scenario = load_scenario(SCENARIOS / name)
    if duration_s is not None:
        scenario = scenario.with_duration(duration_s)
    return simulate(scenario)


def check(run, ref: dict) -> None:
    pos = run.record.pos_ned_m
    for step, expected in ref["pos_ned_m_at_step"].items():
        np.testing.assert_allclose(pos[int(step)], expected, rtol=0.0, atol=TOL_M, err_msg=f"step {step}")
    holders = [(h.uav, h.center_w_m, h.t_found_s) for h in run.record.holders]
    assert [h[0] for h in holders] == [h[0] for h in ref["holders"]]
    for (_, center, t), (_, ref_center, ref_t) in zip(holders, ref["holders"]):
        np.testing.assert_allclose(center, ref_center, rtol=0.0, atol=TOL_M)
        assert abs(t - ref_t) <= TOL_S
    assert (run.record.converged_t_s is None) == (ref["converged_t_s"] is None)
    if ref["converged_t_s"] is not None:
        assert abs(run.record.converged_t_s - ref["converged_t_s"]) <= TOL_S
    assert len(run.events) == ref["n_events"]


def bit_identical(run, ref: dict) -> bool:
    digest = hashlib.sha256(np.ascontiguousarray(run.record.pos_ned_m).tobytes()).hexdigest()
    return digest == ref["sha256_pos_ned_m"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper.toml", "paper-measured.toml"])
def test_first_60_s_as_before(name):
    run = fly(name, 60.0)
    check(run, REFERENCE[f"{name}@60.0"])
    print(f"\n{name}, 60 s: every position bit-identical: {bit_identical(run, REFERENCE[f'{name}@60.0'])}")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper.toml", "paper-measured.toml"])
def test_whole_mission_as_before(name):
    run = fly(name, None)
    check(run, REFERENCE[f"{name}@full"])
    assert len(run.record.holders) == 3
    print(f"\n{name}, whole run: every position bit-identical: {bit_identical(run, REFERENCE[f'{name}@full'])}")
