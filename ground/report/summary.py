"""summary.json: what a run achieved, in numbers (DESIGN.md, "What a mission run leaves behind").

Per true maximum: its true and estimated position (wind frame), the UAV that holds it, when it
was found, and the holding radius: mean and spread of the holder's horizontal distance to the
TRUE maximum in the wind frame, counted from one full orbit after the hand-off (the holder first
has to settle onto its circle), with the holder's mean height above the maximum over the same
samples (the holding pattern belongs at the maximum's altitude). Then the minimum pairwise separation over the run and after the
formation converged, with when and which pair; sim time, wall time and real-time factor.
Plain JSON types only (floats, ints, lists, dicts, None).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ground.report.record import HolderRecord, RunRecord


def summarize(record: RunRecord) -> dict[str, Any]:
    """The run summary as a JSON-friendly dict."""
    pos_w = record.pos_w_m()
    matched, extra = _match_holders(record)
    maxima = []
    for i, true_w in enumerate(record.maxima_true_w_m):
        h = matched.get(i)
        maxima.append({
            "index": i,
            "true_w_m": _vec(true_w),
            "estimated_w_m": None if h is None else _vec(h.center_w_m),
            "estimate_error_m": None if h is None else float(np.linalg.norm(h.center_w_m - true_w)),
            "holder": None if h is None else int(h.uav),
            "t_found_s": None if h is None else float(h.t_found_s),
            "holding_radius_m": None if h is None else holding_radius(record, pos_w, h, true_w),
        })
    sim = record.sim_time_s
    wall = record.wall_time_s
    return {
        "n_uav": record.n_uav,
        "uav_ids": [int(u) for u in record.uav_ids],
        "r_d_m": float(record.r_d_m),
        "r_o_m": float(record.r_o_m),
        "maxima": maxima,
        "maxima_found": sum(m["holder"] is not None for m in maxima),
        "unmatched_holders": [{"uav": int(h.uav), "estimated_w_m": _vec(h.center_w_m),
                               "t_found_s": float(h.t_found_s)} for h in extra],
        "converged_t_s": None if record.converged_t_s is None else float(record.converged_t_s),
        "separation": min_separation(record),
        "separation_after_converged": (
            None if record.converged_t_s is None else min_separation(record, record.converged_t_s)
        ),
        "d_s_m": float(record.d_s_m),
        "unsafe_events": int(record.unsafe_events),
        "sim_time_s": sim,
        "wall_time_s": None if wall is None else float(wall),
        "real_time_factor": None if not wall else sim / float(wall),
    }


def write_summary(record: RunRecord, path: str | Path) -> Path:
    """Write summarize(record) as indented JSON to `path`."""
    path = Path(path)
    path.write_text(json.dumps(summarize(record), indent=2, allow_nan=False) + "\n")
    return path


def holding_radius(record: RunRecord, pos_w: np.ndarray, holder: HolderRecord,
                   true_w_m: np.ndarray) -> dict[str, Any] | None:
    """Mean and spread of the holder's horizontal distance to the true maximum, from one full
    orbit (2 pi of bearing around the maximum) after the hand-off, and its mean height above
    the maximum over the same samples; None before that orbit completes."""
    k = record.uav_index(holder.uav)
    after = (record.t_s >= holder.t_found_s) & np.all(np.isfinite(pos_w[:, k]), axis=1)
    t, d = record.t_s[after], pos_w[after, k] - true_w_m
    if t.size < 2:
        return None
    bearing = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    orbit_done = np.flatnonzero(np.abs(bearing - bearing[0]) >= 2.0 * math.pi)
    if orbit_done.size == 0:
        return None
    d = d[orbit_done[0]:]
    r = np.hypot(d[:, 0], d[:, 1])
    return {
        "mean_m": float(r.mean()),
        "std_m": float(r.std()),
        "min_m": float(r.min()),
        "max_m": float(r.max()),
        "height_above_maximum_m": float(-d[:, 2].mean()),
        "from_t_s": float(t[orbit_done[0]]),
        "samples": int(r.size),
    }


def min_separation(record: RunRecord, from_t_s: float | None = None,
                   to_t_s: float | None = None) -> dict[str, Any] | None:
    """Smallest distance between two UAVs (3-D) at from_t_s <= t < to_t_s (either bound None:
    open): value, time and pair."""
    if record.n_uav < 2:
        return None
    sel = ((record.t_s >= (-math.inf if from_t_s is None else from_t_s))
           & (record.t_s < (math.inf if to_t_s is None else to_t_s)))
    dist, pairs = pair_distances(record)
    dist = dist[sel]
    if not np.any(np.isfinite(dist)):
        return None
    ti, pi = np.unravel_index(np.nanargmin(dist), dist.shape)
    a, b = pairs[pi]
    return {
        "min_m": float(dist[ti, pi]),
        "t_s": float(record.t_s[sel][ti]),
        "pair": [int(record.uav_ids[a]), int(record.uav_ids[b])],
    }


def pair_distances(record: RunRecord) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """(T, P) distances of every pair i < j (NaN where a position is unknown), and the pairs
    as column indices."""
    i, j = np.triu_indices(record.n_uav, k=1)
    d = np.linalg.norm(record.pos_ned_m[:, i] - record.pos_ned_m[:, j], axis=-1)
    return d, list(zip(i.tolist(), j.tolist()))


def _match_holders(record: RunRecord) -> tuple[dict[int, HolderRecord], list[HolderRecord]]:
    """Each holder to the true maximum nearest its estimate; the first holder of a maximum
    holds it, later ones (or all, when there are no true maxima) are unmatched."""
    matched: dict[int, HolderRecord] = {}
    extra: list[HolderRecord] = []
    for h in sorted(record.holders, key=lambda h: h.t_found_s):
        if record.maxima_true_w_m.shape[0] == 0:
            extra.append(h)
            continue
        i = int(np.argmin(np.linalg.norm(record.maxima_true_w_m - h.center_w_m, axis=1)))
        if i in matched:
            extra.append(h)
        else:
            matched[i] = h
    return matched, extra


def _vec(v: np.ndarray) -> list[float]:
    return [float(x) for x in v]
