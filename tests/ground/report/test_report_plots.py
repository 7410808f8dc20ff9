"""Fig. 4 and Fig. 5 are written as real PNG images (ground/report/plots.py, outputs.py)."""

import json

import numpy as np
import pytest
from matplotlib.image import imread

from ground.report.outputs import write_report
from ground.report.plots import (CLOSEST_PAIRS, plot_separation, plot_trajectories,
                                 separation_figure, trajectories_figure)
from ground.report.record import RunRecord
from report_fixtures import synthetic_record

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def assert_drawn_png(path):
    assert path.read_bytes()[:8] == PNG_MAGIC
    img = imread(path)
    assert img.shape[0] >= 400 and img.shape[1] >= 400
    rgb = img[..., :3].reshape(-1, 3)
    coloured = np.ptp(rgb, axis=1) > 0.2  # pixels of the coloured lines, not grey or white
    assert coloured.mean() > 0.001


def test_trajectories_png_fig4(tmp_path):
    path = plot_trajectories(synthetic_record(), tmp_path / "trajectories.png")
    assert path == tmp_path / "trajectories.png"
    assert_drawn_png(path)


def test_separation_png_fig5(tmp_path):
    assert_drawn_png(plot_separation(synthetic_record(), tmp_path / "separation.png"))


def test_write_report_makes_the_run_folder(tmp_path):
    out = write_report(synthetic_record(), tmp_path / "runs" / "one")
    assert sorted(p.name for p in (tmp_path / "runs" / "one").iterdir()) == [
        "separation.png", "summary.json", "trajectories.png"]
    assert json.loads(out["summary"].read_text())["maxima_found"] == 1
    assert_drawn_png(out["trajectories"])


def ten_uav_record() -> RunRecord:
    """Ten UAVs on parallel tracks 30 m apart; UAVs 4 and 5 close to 6 m at t = 50 s."""
    t = np.arange(0.0, 100.0, 0.5)
    p = np.zeros((t.size, 10, 3))
    p[:, :, 0] = 15.0 * t[:, None]
    p[:, :, 1] = 30.0 * np.arange(10)[None, :]
    p[:, :, 2] = -100.0
    p[:, 4, 1] -= 24.0 * np.exp(-((t - 50.0) / 10.0) ** 2)
    return RunRecord(t_s=t, pos_ned_m=p, uav_ids=np.arange(1, 11), R_wn=np.eye(3),
                     wind_vel_ned_mps=np.zeros(3), maxima_true_w_m=np.zeros((0, 3)), holders=(),
                     r_d_m=80.0, r_o_m=20.0, converged_t_s=None, wall_time_s=None, d_s_m=10.0)


def _legend_outside_axes(fig):
    fig.canvas.draw()
    ax = fig.axes[0]
    legend = ax.get_legend().get_window_extent()
    return not legend.overlaps(ax.get_window_extent())


def test_fig5_at_ten_uavs_draws_the_band_and_the_closest_pairs_not_45_lines():
    fig = separation_figure(ten_uav_record())
    ax = fig.axes[0]
    labels = [line.get_label() for line in ax.get_lines() if not line.get_label().startswith("_")]
    pair_lines = [lab for lab in labels if lab.startswith("F") and "-F" in lab]
    assert len(pair_lines) == CLOSEST_PAIRS
    assert pair_lines[0] == "F4-F5 (closest 6.0 m)"  # the pair that came closest comes first
    assert "closest pair at each time" in labels and "d$_s$ = 10 m" in labels
    closest = next(line for line in ax.get_lines() if line.get_label() == "closest pair at each time")
    assert np.min(closest.get_ydata()) == pytest.approx(6.0, abs=1e-9)
    assert any(c.get_label() == "all 45 pairs: range" for c in ax.collections)
    assert _legend_outside_axes(fig)


def test_fig5_of_three_uavs_keeps_the_papers_three_pair_lines():
    ax = separation_figure(synthetic_record()).axes[0]
    labels = [line.get_label() for line in ax.get_lines()]
    assert [lab for lab in labels if "-F" in lab] == ["F1-F2", "F1-F3", "F2-F3"]


def test_fig4_at_ten_uavs_keeps_its_legend_off_the_paths():
    fig = trajectories_figure(ten_uav_record())
    colours = {line.get_color() for line in fig.axes[0].get_lines() if line.get_label().startswith("F")}
    assert len(colours) == 10
    assert _legend_outside_axes(fig)


def test_fig5_band_keeps_the_near_pairs_readable_when_groups_are_far_apart():
    rec = ten_uav_record()
    far = rec.pos_ned_m.copy()
    far[:, 5:, 1] += 3000.0  # half the swarm 3 km away, as after a hand-off
    rec = RunRecord(rec.t_s, far, rec.uav_ids, rec.R_wn, rec.wind_vel_ned_mps, rec.maxima_true_w_m,
                    (), rec.r_d_m, rec.r_o_m, None, None, rec.d_s_m)
    bottom, top = separation_figure(rec).axes[0].get_ylim()
    assert bottom == 0.0 and top == pytest.approx(5.0 * rec.r_o_m)  # nearest pairs: 30 m apart
