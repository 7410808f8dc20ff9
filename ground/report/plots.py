"""The paper's figures from a run: Fig. 4 (flight paths in the wind frame) and Fig. 5 (pairwise
distances over time). Drawn on matplotlib's Agg canvas (no screen, no pyplot state).

Fig. 4 axes: horizontal y^w (east), vertical x^w (north), so north is up as on a map; starts as
squares, ends as triangles, true maxima as crosses with their holding circle, estimated maxima
as open circles.

Fig. 5 stays readable at any N: up to PAIR_LINES_MAX pairs (four UAVs; the paper's three give
three) every pair is a line as in the paper. Beyond that N (N - 1) / 2 lines are a tangle (45 at
ten UAVs), so the figure shows the range of all pairs as a band, their median, the closest pair
at each instant, and lines only for the CLOSEST_PAIRS pairs that came closest over the run.
With many UAVs the legends move beside the axes instead of over the data.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ground.report.record import RunRecord
from ground.report.summary import pair_distances

FIG_SIZE_IN = (7.0, 6.0)
WIDE_FIG_SIZE_IN = (9.0, 6.0)
"""With a legend beside the axes: the axes keep about the width they have without it."""
DPI = 120
LEGEND_INSIDE_MAX = 8
"""Legend entries that fit inside the axes without hiding the data; more go beside them."""
PAIR_LINES_MAX = 6
"""Fig. 5 draws every pair up to this many pairs (N = 4)."""
CLOSEST_PAIRS = 3
"""Pairs drawn as lines beyond PAIR_LINES_MAX: those with the smallest distance over the run."""
BAND_TOP_R_O, BAND_TOP_CLOSEST = 5.0, 1.5
"""With the band, the distance axis ends at the larger of 5 r_o and 1.5 x the largest closest-pair
distance: groups kilometres apart after a hand-off would otherwise squash the near pairs, the
ones the figure is for, into its bottom pixels."""


def _new_figure(wide: bool = False) -> tuple[Figure, object]:
    fig = Figure(figsize=WIDE_FIG_SIZE_IN if wide else FIG_SIZE_IN, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot(1, 1, 1)


def _legend(ax, n_entries: int) -> None:
    if n_entries <= LEGEND_INSIDE_MAX:
        ax.legend(loc="best", fontsize="small")
    else:
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0,
                  fontsize="small", ncol=1 if n_entries <= 24 else 2)


def _save(fig: Figure, path: str | Path) -> Path:
    path = Path(path)
    fig.savefig(path, format="png")
    return path


def _label(uav: int) -> str:
    return f"F{int(uav)}"


def plot_trajectories(record: RunRecord, path: str | Path) -> Path:
    """Fig. 4 written to `path` (PNG)."""
    return _save(trajectories_figure(record), path)


def trajectories_figure(record: RunRecord) -> Figure:
    """Fig. 4: each UAV's path in the wind frame's xy-plane, with the true and found maxima."""
    n_entries = record.n_uav + (record.maxima_true_w_m.shape[0] > 0) + (len(record.holders) > 0)
    fig, ax = _new_figure(wide=n_entries > LEGEND_INSIDE_MAX)
    draw_trajectories(ax, record)
    ax.set_title("Flight paths in the wind frame (Fig. 4)")
    _legend(ax, n_entries)
    fig.tight_layout()
    return fig


def draw_trajectories(ax, record: RunRecord) -> None:
    """Fig. 4's content on `ax` (a matplotlib Axes): paths, starts, ends, maxima, circles."""
    pos_w = record.pos_w_m()
    colours = _colours(record.n_uav)
    for k, uav in enumerate(record.uav_ids):
        p = pos_w[:, k]
        known = np.flatnonzero(np.all(np.isfinite(p), axis=1))
        if known.size == 0:
            continue
        (line,) = ax.plot(p[:, 1], p[:, 0], lw=1.0, color=colours[k], label=_label(uav))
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


def _colours(n: int) -> list:
    """n distinct line colours: matplotlib's ten-colour cycle, tab20 beyond ten."""
    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(k % cmap.N) for k in range(n)]


def _pair_label(record: RunRecord, a: int, b: int) -> str:
    return f"{_label(record.uav_ids[a])}-{_label(record.uav_ids[b])}"


def plot_separation(record: RunRecord, path: str | Path) -> Path:
    """Fig. 5 written to `path` (PNG)."""
    return _save(separation_figure(record), path)


def separation_figure(record: RunRecord) -> Figure:
    """Fig. 5: distance between the UAVs over time (every pair, or with many pairs their band,
    the closest pair and the few closest pairs), r_o dashed, d_s solid, convergence marked."""
    dist, pairs = pair_distances(record)
    many = len(pairs) > PAIR_LINES_MAX
    n_entries = (CLOSEST_PAIRS + 3 if many else len(pairs)) + 2 + (record.d_s_m > 0) \
        + (len(record.holders) > 0)
    fig, ax = _new_figure(wide=n_entries > LEGEND_INSIDE_MAX)
    if many:
        _draw_pair_band(ax, record, dist, pairs)
    else:
        for p, (a, b) in enumerate(pairs):
            ax.plot(record.t_s, dist[:, p], lw=1.0, label=_pair_label(record, a, b))
    ax.axhline(record.r_o_m, color="k", ls="--", lw=1.0, label=f"r$_o$ = {record.r_o_m:g} m")
    if record.d_s_m > 0:
        ax.axhline(record.d_s_m, color="crimson", ls="-", lw=1.0,
                   label=f"d$_s$ = {record.d_s_m:g} m")
    if record.converged_t_s is not None:
        ax.axvline(record.converged_t_s, color="grey", ls=":", lw=1.0, label="formation converged")
    for i, h in enumerate(record.holders):
        ax.axvline(h.t_found_s, color="crimson", ls=":", lw=0.8, label="hand-off" if i == 0 else None)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance between UAVs [m]")
    ax.set_title("Relative distance between the UAVs (Fig. 5)")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, lw=0.3)
    _legend(ax, n_entries)
    fig.tight_layout()
    return fig


def _draw_pair_band(ax, record: RunRecord, dist: np.ndarray, pairs: list[tuple[int, int]]) -> None:
    """All pairs as their range and median over time, the closest pair at each instant, and the
    CLOSEST_PAIRS pairs with the smallest distance over the run as lines."""
    known = np.any(np.isfinite(dist), axis=1)
    t, d = record.t_s[known], dist[known]
    ax.fill_between(t, np.nanmin(d, axis=1), np.nanmax(d, axis=1), color="0.85", lw=0.0,
                    label=f"all {len(pairs)} pairs: range")
    ax.plot(t, np.nanmedian(d, axis=1), color="0.45", lw=0.8, label="all pairs: median")
    closest = np.nanmin(d, axis=1)
    ax.plot(t, closest, color="k", lw=2.4, zorder=1.9, label="closest pair at each time")
    pair_min = np.array([np.nanmin(d[:, p]) if np.any(np.isfinite(d[:, p])) else np.inf
                         for p in range(len(pairs))])
    for p in np.argsort(pair_min, kind="stable")[:CLOSEST_PAIRS]:
        a, b = pairs[p]
        ax.plot(t, d[:, p], lw=0.9, label=f"{_pair_label(record, a, b)} (closest {pair_min[p]:.1f} m)")
    ax.set_ylim(top=max(BAND_TOP_R_O * record.r_o_m, BAND_TOP_CLOSEST * float(np.max(closest))))
