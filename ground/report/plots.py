"""The paper's figures from a run: Fig. 4 (flight paths in the wind frame) and Fig. 5 (pairwise
distances over time). Drawn on matplotlib's Agg canvas (no screen, no pyplot state).

Fig. 4 axes: horizontal y^w (east), vertical x^w (north), so north is up as on a map; starts as
squares, ends as triangles, true maxima as crosses with their holding circle, estimated maxima
as open circles.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ground.report.record import RunRecord
from ground.report.summary import pair_distances

FIG_SIZE_IN = (7.0, 6.0)
DPI = 120


def _new_figure() -> tuple[Figure, object]:
    fig = Figure(figsize=FIG_SIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot(1, 1, 1)


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, format="png")
    return path


def _label(uav: int) -> str:
    return f"F{int(uav)}"


def plot_trajectories(record: RunRecord, path: str | Path) -> Path:
    """Fig. 4: each UAV's path in the wind frame's xy-plane, with the true and found maxima."""
    fig, ax = _new_figure()
    draw_trajectories(ax, record)
    ax.set_title("Flight paths in the wind frame (Fig. 4)")
    ax.legend(loc="best", fontsize="small")
    return _save(fig, path)


def draw_trajectories(ax, record: RunRecord) -> None:
    """Fig. 4's content on `ax` (a matplotlib Axes): paths, starts, ends, maxima, circles."""
    pos_w = record.pos_w_m()
    for k, uav in enumerate(record.uav_ids):
        p = pos_w[:, k]
        known = np.flatnonzero(np.all(np.isfinite(p), axis=1))
        if known.size == 0:
            continue
        (line,) = ax.plot(p[:, 1], p[:, 0], lw=1.0, label=_label(uav))
        first, last = p[known[0]], p[known[-1]]
        ax.plot(first[1], first[0], "s", color=line.get_color(), ms=7, mfc="none")
        ax.plot(last[1], last[0], "^", color=line.get_color(), ms=8)
    theta = np.linspace(0.0, 2.0 * np.pi, 181)
    for i, m in enumerate(record.maxima_true_w_m):
        ax.plot(m[1], m[0], "kx", ms=9, mew=2, label="true maximum" if i == 0 else None)
        ax.plot(m[1] + record.r_d_m * np.sin(theta), m[0] + record.r_d_m * np.cos(theta),
                "k:", lw=0.6)
    for i, h in enumerate(record.holders):
        ax.plot(h.center_w_m[1], h.center_w_m[0], "o", color="crimson", mfc="none", ms=10,
                label="estimated maximum" if i == 0 else None)
    ax.set_xlabel("y$^w$ (east) [m]")
    ax.set_ylabel("x$^w$ (north) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)


def plot_separation(record: RunRecord, path: str | Path) -> Path:
    """Fig. 5: distance between every pair of UAVs over time, r_o dashed, convergence marked."""
    fig, ax = _new_figure()
    dist, pairs = pair_distances(record)
    for p, (a, b) in enumerate(pairs):
        ax.plot(record.t_s, dist[:, p], lw=1.0,
                label=f"{_label(record.uav_ids[a])}-{_label(record.uav_ids[b])}")
    ax.axhline(record.r_o_m, color="k", ls="--", lw=1.0, label=f"r$_o$ = {record.r_o_m:g} m")
    if record.converged_t_s is not None:
        ax.axvline(record.converged_t_s, color="grey", ls=":", lw=1.0, label="formation converged")
    for i, h in enumerate(record.holders):
        ax.axvline(h.t_found_s, color="crimson", ls=":", lw=0.8, label="hand-off" if i == 0 else None)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance between UAVs [m]")
    ax.set_title("Relative distance between the UAVs (Fig. 5)")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize="small")
    return _save(fig, path)
