"""record_from_tlog round trip: a tlog written with the project's codec and TlogWriter, read
back through pymavlink (ground/report/tlog.py)."""

import numpy as np
import pytest

from cloudtrack.mavio.codec import MavCodec
from cloudtrack.mavio.tlog import TlogWriter
from cloudtrack.wire import format_formed, format_hold, format_unsafe
from ground.report.summary import summarize
from ground.report.tlog import TlogError, record_from_tlog
from cloudtrack.scenario import load_scenario

T0_UNIX_US = 1_700_000_000_000_000
SCENARIO = load_scenario("scripts/scenarios/paper.toml")


def lpn(codec, t_s, pos):
    return codec.encode(codec.mav.local_position_ned_encode(
        int(round(t_s * 1000)), float(pos[0]), float(pos[1]), float(pos[2]), 0.0, 0.0, 0.0))


def statustext(codec, text):
    return codec.encode(codec.mav.statustext_encode(6, text.encode()))


def path_of(uav, t_s):
    """UAV k flies north at 10 m/s from (0, 100 k, -100)."""
    return np.array([10.0 * t_s, 100.0 * uav, -100.0])


def write_run(path):
    """Three vehicles at 10 Hz for 20 s, UAV 2 a half step late and silent from 8 to 11 s;
    daemons report a hold (twice), the formation converged (twice), and UAV 2 two unsafe events
    (the first sent twice); UAV 1 claiming one of UAV 3's does not count."""
    vehicles = {k: MavCodec(k, 1) for k in (1, 2, 3)}
    daemons = {k: MavCodec(k, 191) for k in (1, 2, 3)}
    gcs = MavCodec(255, 190)
    with TlogWriter(path) as tlog:
        for step in range(201):
            t = step * 0.1
            stamp = T0_UNIX_US + int(t * 0.5e6)  # the run went at 2x real time
            for k, codec in vehicles.items():
                tk = t + (0.05 if k == 2 else 0.0)
                if k == 2 and 8.0 <= tk <= 11.0:
                    continue
                tlog.write(lpn(codec, tk, path_of(k, tk)), stamp)
            # a daemon's own LOCAL_POSITION_NED and a ground station's are not vehicle positions
            tlog.write(lpn(daemons[1], t, [9e3, 9e3, 9e3]), stamp)
            tlog.write(lpn(gcs, t, [9e3, 9e3, 9e3]), stamp)
            if step in (50, 51):
                tlog.write(statustext(daemons[1 if step == 50 else 2], format_formed(12.5 - step + 50)), stamp)
            if step in (150, 160):
                tlog.write(statustext(daemons[3], format_hold(3, [0.4, -199.7, -100.0], 15.0)), stamp)
            if step == 170:
                tlog.write(statustext(vehicles[2], format_hold(2, [1.0, 2.0, 3.0], 17.0)), stamp)
            if step in (90, 91):
                tlog.write(statustext(daemons[2], format_unsafe(2, 1, 8.5, 9.0)), stamp)
            if step == 120:
                tlog.write(statustext(daemons[2], format_unsafe(2, 3, 9.1, 12.0)), stamp)
                tlog.write(statustext(daemons[1], format_unsafe(3, 2, 9.1, 12.0)), stamp)


def test_positions_holders_and_times_from_a_tlog(tmp_path):
    path = tmp_path / "telemetry.tlog"
    write_run(path)
    rec = record_from_tlog(path, SCENARIO)
    # positions: vehicles 1 and 3 exactly at their stamps, UAV 2 interpolated onto them
    assert rec.uav_ids.tolist() == [1, 2, 3]
    at = np.flatnonzero(np.isclose(rec.t_s, 5.0))[0]
    np.testing.assert_allclose(rec.pos_ned_m[at], [path_of(k, 5.0) for k in (1, 2, 3)], atol=1e-4)
    # UAV 2 is unknown before its first sample and across its 3 s silence, known elsewhere
    assert np.all(np.isnan(rec.pos_ned_m[rec.t_s < 0.05, 1]))
    gap = (rec.t_s > 7.951) & (rec.t_s < 11.049)  # between its samples at 7.95 s and 11.05 s
    assert np.all(np.isnan(rec.pos_ned_m[gap, 1])) and np.all(np.isfinite(rec.pos_ned_m[gap, 0]))
    known = (rec.t_s >= 0.05) & ~gap & (rec.t_s <= 20.05)
    assert np.all(np.isfinite(rec.pos_ned_m[known, 1]))
    np.testing.assert_allclose(rec.pos_ned_m[known, 1], [path_of(2, t) for t in rec.t_s[known]], atol=1e-4)
    # events: one holder (the daemons' line, not the vehicle's), the earliest convergence
    assert [(h.uav, h.t_found_s) for h in rec.holders] == [(3, 15.0)]
    np.testing.assert_allclose(rec.holders[0].center_w_m, [0.4, -199.7, -100.0])
    assert rec.converged_t_s == pytest.approx(11.5)
    # times: sim time from time_boot_ms, wall time from the tlog's stamps
    assert rec.t_s[0] == pytest.approx(0.0) and rec.t_s[-1] == pytest.approx(20.05)
    assert rec.wall_time_s == pytest.approx(10.0)
    s = summarize(rec)
    assert s["maxima"][0]["holder"] == 3 and s["real_time_factor"] == pytest.approx(2.005)
    assert rec.unsafe_events == s["unsafe_events"] == 2


def test_a_tlog_without_vehicle_positions_is_refused(tmp_path):
    path = tmp_path / "empty.tlog"
    with TlogWriter(path) as tlog:
        tlog.write(statustext(MavCodec(1, 191), format_formed(1.0)), T0_UNIX_US)
    with pytest.raises(TlogError, match="LOCAL_POSITION_NED"):
        record_from_tlog(path, SCENARIO)
    with pytest.raises(TlogError, match="no such tlog"):
        record_from_tlog(tmp_path / "missing.tlog", SCENARIO)


def test_a_vehicle_has_no_global_position_before_its_home(tmp_path):
    """ArduPlane streams GLOBAL_POSITION_INT about lat = lon = 0 until its EKF has an origin
    (then HOME_POSITION): three planes doing so are not metres apart, they are nowhere yet."""
    sc = load_scenario("scripts/scenarios/arduplane/three-planes.toml")
    path = tmp_path / "telemetry.tlog"
    with TlogWriter(path) as tlog:
        for step in range(40):
            t = step * 0.1
            for k in (1, 2, 3):
                codec = MavCodec(k, 1)
                known = step >= 10
                lat = int(round((47.397742 + 0.001 * k) * 1e7)) if known else 20 * step
                lon = int(round(8.545594 * 1e7)) if known else -step
                if step == 10:
                    tlog.write(codec.encode(codec.mav.home_position_encode(
                        lat, lon, 489400, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
                        int(t * 1e6))), T0_UNIX_US + int(t * 1e6))
                tlog.write(codec.encode(codec.mav.global_position_int_encode(
                    int(round(t * 1000)), lat, lon, 589400 if known else 0, 100000, 0, 0, 0, 0)),
                    T0_UNIX_US + int(t * 1e6))
    rec = record_from_tlog(path, sc, epoch_unix_s=T0_UNIX_US * 1e-6)
    assert rec.t_s[0] == pytest.approx(1.0), "the first position is the first after the home"
    s = summarize(rec)
    assert s["separation"]["min_m"] > 100.0, s["separation"]
