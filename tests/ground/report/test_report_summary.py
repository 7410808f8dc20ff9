"""summary.json from a synthetic run whose answers are known (ground/report/summary.py)."""

import json
import math

import numpy as np
import pytest

from ground.report.record import RunRecord, RunRecordError
from ground.report.summary import summarize, write_summary
from cloudtrack.scenario import load_scenario
from report_fixtures import (CENTER_W, CLOSEST_M, HEIGHT_ABOVE_M, CLOSEST_T_S, OTHER_MAX_W, T_END_S, T_FOUND_S,
                             T_ORBIT_DONE_S, synthetic_paths_w, synthetic_record)


def test_wind_frame_positions_undo_the_drift_and_the_rotation():
    rec = synthetic_record()
    expected = synthetic_paths_w(rec.t_s)
    ok = np.isfinite(rec.pos_ned_m)
    np.testing.assert_allclose(rec.pos_w_m()[ok], expected[ok], atol=1e-9)


def test_holding_radius_is_measured_to_the_true_maximum_after_one_orbit():
    s = summarize(synthetic_record())
    found, unfound = s["maxima"][1], s["maxima"][0]
    assert found["holder"] == 3 and found["t_found_s"] == T_FOUND_S
    assert found["true_w_m"] == list(CENTER_W)
    assert found["estimate_error_m"] == pytest.approx(math.sqrt(0.5))
    r = found["holding_radius_m"]
    # the first orbit (at 120 m) is left out; then 80 + 2 sin(7 theta)
    assert r["from_t_s"] == pytest.approx(T_ORBIT_DONE_S, abs=0.05)
    assert r["mean_m"] == pytest.approx(80.0, abs=0.05)
    assert r["std_m"] == pytest.approx(math.sqrt(2.0), abs=0.02)
    assert r["min_m"] == pytest.approx(78.0, abs=0.01) and r["max_m"] == pytest.approx(82.0, abs=0.01)
    assert r["height_above_maximum_m"] == pytest.approx(HEIGHT_ABOVE_M, abs=1e-9)
    assert unfound["holder"] is None and unfound["holding_radius_m"] is None
    assert unfound["true_w_m"] == list(OTHER_MAX_W)
    assert s["maxima_found"] == 1


def test_minimum_separation_value_time_and_pair():
    s = summarize(synthetic_record())
    sep = s["separation"]
    assert sep["min_m"] == pytest.approx(CLOSEST_M, abs=1e-9)
    assert sep["t_s"] == pytest.approx(CLOSEST_T_S)
    assert sep["pair"] == [1, 2]
    # after the formation converged (t = 60 s) the two are diverging: the minimum is at 60 s
    after = s["separation_after_converged"]
    assert after["t_s"] == pytest.approx(60.0)
    assert after["min_m"] == pytest.approx(math.hypot(100.0, 107.0))


def test_times_and_real_time_factor():
    s = summarize(synthetic_record(wall_time_s=8.0))
    assert s["sim_time_s"] == pytest.approx(T_END_S)
    assert s["wall_time_s"] == 8.0 and s["real_time_factor"] == pytest.approx(T_END_S / 8.0)
    assert s["converged_t_s"] == 60.0
    s = summarize(synthetic_record(converged_t_s=None, wall_time_s=None))
    assert s["separation_after_converged"] is None and s["real_time_factor"] is None


def test_a_holder_that_has_not_flown_one_orbit_yet_has_no_radius():
    rec = synthetic_record()
    short = RunRecord(rec.t_s[rec.t_s < 40.0], rec.pos_ned_m[rec.t_s < 40.0], rec.uav_ids, rec.R_wn,
                      rec.wind_vel_ned_mps, rec.maxima_true_w_m, rec.holders, rec.r_d_m, rec.r_o_m,
                      None, None)
    assert summarize(short)["maxima"][1]["holding_radius_m"] is None


def test_write_summary_is_plain_json(tmp_path):
    path = write_summary(synthetic_record(), tmp_path / "summary.json")
    loaded = json.loads(path.read_text())
    assert loaded == json.loads(json.dumps(summarize(synthetic_record())))
    assert loaded["maxima"][1]["holder"] == 3


def test_for_scenario_puts_the_scenario_maxima_in_the_wind_frame():
    sc = load_scenario("scripts/scenarios/paper.toml")
    t = np.array([0.0, 1.0])
    rec = RunRecord.for_scenario(sc, t, np.zeros((2, 3, 3)), np.array([1, 2, 3]), [], None, None)
    np.testing.assert_allclose(rec.maxima_true_w_m, [m.position_ned_m for m in sc.field.maxima])
    assert rec.r_d_m == sc.guidance.holding_radius_m and rec.r_o_m == sc.avoidance.r_o


def test_inconsistent_arrays_are_refused():
    rec = synthetic_record()
    with pytest.raises(RunRecordError, match="pos_ned_m"):
        RunRecord(rec.t_s, rec.pos_ned_m[:, :2], rec.uav_ids, rec.R_wn, rec.wind_vel_ned_mps,
                  rec.maxima_true_w_m, (), 80.0, 20.0, None, None)


def test_the_sweeps_worst_radius_and_height_are_nan_when_a_later_maximum_is_not_held():
    # the held maximum listed first, the unheld one second: max() alone would report the first
    from ground.sweep.outcome import judge

    rec = synthetic_record()
    swapped = RunRecord(rec.t_s, rec.pos_ned_m, rec.uav_ids, rec.R_wn, rec.wind_vel_ned_mps,
                        rec.maxima_true_w_m[::-1].copy(), rec.holders, rec.r_d_m, rec.r_o_m,
                        rec.converged_t_s, rec.wall_time_s)
    for record in (rec, swapped):
        out = judge(0, record, wall_time_s=1.0)
        assert out.maxima_held == 1 and not out.success
        assert math.isnan(out.radius_error_worst) and math.isnan(out.height_error_worst_m)
    heights = judge(0, swapped, wall_time_s=1.0).height_error_per_maximum_m.split(";")
    assert float(heights[0]) == pytest.approx(HEIGHT_ABOVE_M, abs=0.005) and heights[1] == "nan"
