"""Fig. 4 and Fig. 5 are written as real PNG images (ground/report/plots.py, outputs.py)."""

import json

import numpy as np
from matplotlib.image import imread

from ground.report.outputs import write_report
from ground.report.plots import plot_separation, plot_trajectories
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
