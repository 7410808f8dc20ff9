"""The sweep's plots: what a person looks at instead of the table.

- sweep.png: top row, the success rate against the wind (fraction of V), the sensor noise
  (fraction of the peak density), N and sigma (the world's mean), each bin a dot with its 95 %
  Wilson interval and its number of runs; the dashed line is the overall rate. Bottom row, the
  closest pair of each run against the same four: open markers while the formation formed,
  filled after it converged, green runs succeeded, red fell short; r_o dashed.
- worst.png: Fig. 4 (ground.report.plots.draw_trajectories) of the worst runs, fewest maxima
  held first, then the largest holding radius error; each titled with its world file.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ground.report.plots import draw_trajectories
from ground.report.record import RunRecord
from ground.sweep.table import wilson_interval

SWEEP_PLOT_FILE = "sweep.png"
WORST_PLOT_FILE = "worst.png"
AXES = (
    ("wind_fraction_of_V", "wind speed / V"),
    ("noise_fraction_of_peak", "noise std / peak density"),
    ("n_uav", "number of UAVs N"),
    ("sigma_mean_m", "sigma (mean of the world's maxima) [m]"),
)
MAX_BINS = 6
RUNS_PER_BIN = 4
"""Bins are no finer than this many runs each on average."""


def _figure(w_in: float, h_in: float) -> Figure:
    fig = Figure(figsize=(w_in, h_in), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def plot_sweep(rows: list[dict[str, Any]], r_o_m: float, path: Path) -> Path:
    fig = _figure(4.0 * len(AXES), 7.5)
    axes = fig.subplots(2, len(AXES), squeeze=False)
    ok = np.array([bool(r["success"]) for r in rows])
    overall = ok.mean() if ok.size else math.nan
    for col, (key, label) in enumerate(AXES):
        x = np.array([float(r[key]) for r in rows])
        ax = axes[0, col]
        for centre, k, n in _bins(x, ok, integer=key == "n_uav"):
            lo, hi = wilson_interval(k, n)
            yerr = [[max(0.0, k / n - lo)], [max(0.0, hi - k / n)]]
            ax.errorbar([centre], [k / n], yerr=yerr, fmt="o", color="C0", capsize=3)
            ax.annotate(f"{n}", (centre, hi), textcoords="offset points", xytext=(0, 3),
                        ha="center", fontsize="x-small")
        ax.axhline(overall, color="grey", ls="--", lw=0.8)
        ax.set_ylim(-0.05, 1.1)
        ax.set_xlabel(label)
        ax.grid(True, lw=0.3)
        ax2 = axes[1, col]
        for name, mark in (("min_separation_forming_m", "none"), ("min_separation_after_m", None)):
            y = np.array([float(r[name]) for r in rows])
            for good, colour in ((True, "tab:green"), (False, "tab:red")):
                sel = (ok == good) & np.isfinite(y)
                ax2.plot(x[sel], y[sel], "o", ms=4, color=colour,
                         mfc=colour if mark is None else "none", lw=0)
        ax2.axhline(r_o_m, color="k", ls="--", lw=0.8)
        ax2.set_ylim(bottom=0.0)
        ax2.set_xlabel(label)
        ax2.grid(True, lw=0.3)
    axes[0, 0].set_ylabel("success rate (95 % Wilson interval)")
    axes[1, 0].set_ylabel("closest pair [m] (open: forming, filled: formed)")
    fig.suptitle(f"{len(rows)} runs, {int(ok.sum())} succeeded; "
                 f"dashed: overall rate / r_o = {r_o_m:g} m")
    fig.tight_layout()
    fig.savefig(path, format="png")
    return path


def _bins(x: np.ndarray, ok: np.ndarray, integer: bool):
    """(centre, successes, runs) per non-empty bin of x."""
    finite = np.isfinite(x)
    x, ok = x[finite], ok[finite]
    if x.size == 0:
        return []
    if integer:
        return [(float(v), int(ok[x == v].sum()), int((x == v).sum())) for v in np.unique(x)]
    n_bins = max(1, min(MAX_BINS, x.size // RUNS_PER_BIN))
    lo, hi = float(x.min()), float(x.max())
    if hi <= lo:
        return [(lo, int(ok.sum()), int(x.size))]
    edges = np.linspace(lo, hi, n_bins + 1)
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, n_bins - 1)
    out = []
    for b in range(n_bins):
        sel = which == b
        if sel.any():
            out.append((float(edges[b:b + 2].mean()), int(ok[sel].sum()), int(sel.sum())))
    return out


def worst_first(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows that fell short, fewest maxima held (as a fraction) first, then the largest
    holding radius error (NaN worst)."""
    short = [r for r in rows if not r["success"]]

    def badness(r):
        err = float(r["radius_error_worst"])
        return (int(r["maxima_held"]) / max(1, int(r["n_maxima"])),
                -(math.inf if math.isnan(err) else err))

    return sorted(short, key=badness)


def plot_worst(runs: list[tuple[dict[str, Any], RunRecord]], path: Path) -> Path:
    """Fig. 4 thumbnails of `runs` (row, thinned record), in the order given."""
    n = len(runs)
    cols = min(3, n)
    rows_n = math.ceil(n / cols)
    fig = _figure(4.2 * cols, 4.0 * rows_n)
    for i, (r, record) in enumerate(runs):
        ax = fig.add_subplot(rows_n, cols, i + 1)
        draw_trajectories(ax, record)
        ax.set_title(f"{Path(r['scenario']).name}: {r['maxima_held']}/{r['n_maxima']} held, "
                     f"N={r['n_uav']} {r['formation']}\n"
                     f"radius error {_pct(r['radius_error_worst'])}, "
                     f"wind {float(r['wind_fraction_of_V']):.0%} V, "
                     f"noise {float(r['noise_fraction_of_peak']):.1%}", fontsize="small")
        ax.tick_params(labelsize="x-small")
        ax.xaxis.label.set_size("x-small")
        ax.yaxis.label.set_size("x-small")
    fig.tight_layout()
    fig.savefig(path, format="png")
    return path


def _pct(v: Any) -> str:
    v = float(v)
    return "n/a" if math.isnan(v) else f"{v:.1%}"
