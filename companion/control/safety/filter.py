"""The safety filter (companion.control.safety): per follower the accept check compiled
(`one`), then for the followers it does not accept the backup manoeuvre and the choice among
the candidates, vectorised over followers, candidates, neighbours and samples.

No I/O, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from companion.control.safety import one
from companion.control.safety.candidates import (
    REFINE_POINTS,
    TIERS,
    candidates,
    cost,
    left_of,
    pick,
    vertical_sense,
)
from companion.control.safety.params import Rings, SafetyParams, SafetyResult
from companion.control.safety.prediction import (
    horizon_times,
    motion,
    ring_distance,
)

if TYPE_CHECKING:  # tick imports this package
    from companion.control.tick import Obstacles


@dataclass(frozen=True)
class _World:
    """What own paths starting at t0 are checked against (rows: the followers checked)."""

    nb_paths: np.ndarray
    """(n, 1, M, K+1, 3) the neighbours' predicted paths at t0 + k step."""
    reach: np.ndarray
    """(n, 1, M)"""
    pair_thr: np.ndarray
    """(n, 1, M) smallest allowed predicted separation per pair (minus reach); -inf: ignored."""
    ring_paths: np.ndarray | None
    """(n, 1, R, K+1, 3) the rings' centres at t0 + k step."""
    ring_radius: np.ndarray | None
    """(n, 1, R, 1)"""
    ring_thr: np.ndarray | None
    """(n, 1, R) smallest allowed distance to each circle; -inf: ignored."""



def _slacks(p: np.ndarray, v: np.ndarray, acc: np.ndarray, world: _World,
            prm: SafetyParams) -> tuple[np.ndarray, np.ndarray]:
    """Own paths from (p, v) (n, 3) under the accelerations acc (n, C, 3), against `world`:
    (the slack of each tier, (n, C, len(TIERS)), >= 0 when met; the predicted separation from
    each neighbour (n, C, M))."""
    shape = acc.shape
    own = motion(np.broadcast_to(p[:, None], shape), np.broadcast_to(v[:, None], shape), acc,
                 horizon_times(prm), prm)  # (n, C, K+1, 3)
    sep = one.chord_min_pairs(own, world.nb_paths[:, 0]) - world.reach  # (n, C, M)
    pair = (sep - world.pair_thr).min(axis=-1, initial=np.inf)
    floor = np.minimum(world.pair_thr, prm.min_separation_m)  # -inf entries stay ignored
    hard = (sep - floor).min(axis=-1, initial=np.inf)
    ring = np.full(pair.shape, np.inf)
    if world.ring_paths is not None:
        dist = ring_distance(own[:, :, None], world.ring_paths, world.ring_radius).min(-1)
        ring = (dist - world.ring_thr).min(axis=-1, initial=np.inf)
    return np.stack([np.minimum(pair, ring), pair, hard, hard], -1), sep


def _threshold(now_m: np.ndarray, prm: SafetyParams) -> np.ndarray:
    """d_s + margin; a pair already inside it may not close further (the margin is not spent
    on the way in: the filter then slides along the pair's present distance)."""
    return np.minimum(prm.min_separation_m + prm.margin_m, now_m)


def filter_acceleration(pos_ned_m: np.ndarray, vel_ned_mps: np.ndarray, R_vn: np.ndarray,
                        speed_mps: np.ndarray, a_nom: np.ndarray, obstacles: Obstacles,
                        prm: SafetyParams, rings: Rings | None = None,
                        dt_s: float = 0.0) -> SafetyResult:
    """The filter (module docstring) for N followers: p, v, a_nom (N, 3), R_vn (N, 3, 3),
    speed (N,); `obstacles` with (N, M, ...) `pos_ned_m`, `vel_ned_mps`, `acc_ned_mps2`,
    `valid` and optional `reach_m` (N, M) (a control.tick.Obstacles); dt_s the control period
    over which the nominal command would be held before a backup manoeuvre."""
    p, v = np.asarray(pos_ned_m, dtype=float), np.asarray(vel_ned_mps, dtype=float)
    n = p.shape[0]
    valid = np.asarray(obstacles.valid, dtype=bool)
    reach = getattr(obstacles, "reach_m", None)
    reach = np.zeros(valid.shape) if reach is None else np.asarray(reach, dtype=float)
    ring_near = None
    ring_rows = [False] * n
    if rings is not None:
        c_now = np.asarray(rings.centre_ned_m, dtype=float)
        d = p[:, None] - c_now
        rho = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
        # a wall for those outside the circle, within what they can fly over the horizon
        ring_near = (np.asarray(rings.valid, dtype=bool) & (rho >= rings.radius_m)
                     & (ring_distance(p[:, None], c_now, rings.radius_m)
                        < prm.min_separation_m + prm.margin_m + prm.v_max_mps * prm.horizon_s))
        ring_rows = ring_near.any(axis=1).tolist()
    # steps 1-2 per follower, compiled (companion.control.safety.one): Eq. (34)'s limits on
    # the nominal command and the bound on what they leave of it, the gate, the cheap bound
    # (pairs it clears cannot fail the check of the nominal command, so only the others are
    # predicted) and the nominal command held
    a_own, a_limited = one.limits(R_vn, speed_mps, a_nom, prm)
    sc = one.screen(p, v, speed_mps, a_own, obstacles.pos_ned_m, obstacles.vel_ned_mps,
                    obstacles.acc_ned_mps2, valid, reach, prm, dt_s)
    rows = [i for i in range(n) if ring_rows[i] or sc.any_check[i]]
    closest, closest_nb = np.full(n, math.inf), np.full(n, -1)
    if not rows:
        none = np.zeros(n, dtype=bool)
        return SafetyResult(a_nom, none, none, closest, closest_nb)
    a0_rows = a_limited[rows]
    pending = [k for k, i in enumerate(rows) if ring_rows[i]]
    unheld = [k for k, i in enumerate(rows) if not ring_rows[i]]
    if unheld:
        ok_held = one.held([rows[k] for k in unheld], p, v, a0_rows[unheld], obstacles.pos_ned_m,
                           obstacles.vel_ned_mps, obstacles.acc_ned_mps2, reach, sc,
                           horizon_times(prm, dt_s, True).times_s, prm, closest, closest_nb)
        pending = sorted(pending + [k for k, good in zip(unheld, ok_held) if not good])
    none = np.zeros(n, dtype=bool)
    if not pending:
        return SafetyResult(a_nom, none, none, closest, closest_nb)
    # the rest vectorised over the pending rows (and their candidates)
    idx = np.array([rows[k] for k in pending])
    a0 = a0_rows[pending]
    near, check = sc.near, sc.check
    dist_now = sc.dist_m
    Ri, si = np.asarray(R_vn, dtype=float)[idx], np.asarray(speed_mps, dtype=float)[idx]
    # the nominal command for one period, then a backup manoeuvre from where it leads: the
    # nominal command held on (checked first: it almost always does), else any candidate
    # turning right of it or straight on
    v1 = v[idx] + a0 * dt_s
    p1 = p[idx] + (v[idx] + 0.5 * a0 * dt_s) * dt_s
    ok = np.zeros(len(idx), dtype=bool)
    by_ring = np.array([ring_rows[i] for i in idx.tolist()])
    if by_ring.any():
        ahead = _world(idx[by_ring], p, obstacles, check, reach, dist_now, rings, ring_near, prm,
                       dt_s)
        held, sep1 = _slacks(p1[by_ring], v1[by_ring], a0[by_ring][:, None], ahead, prm)
        ok[by_ring] = held[:, 0, 0] >= 0.0
        _record(closest, closest_nb, idx[by_ring], sep1[:, 0], check[idx[by_ring]])
    sense = _sense(v, obstacles, idx, closest_nb)
    if not ok.all():
        rest = np.nonzero(~ok)[0]
        ahead = _world(idx[rest], p, obstacles, near, reach, dist_now, rings, ring_near, prm, dt_s)
        cand1 = candidates(Ri[rest], si[rest], a0[rest], sense[rest], prm)
        backup, _ = _slacks(p1[rest], v1[rest], cand1, ahead, prm)
        ok[rest] = ((backup[..., 0] >= 0.0) & ~left_of(Ri[rest], cand1, a0[rest])).any(axis=1)
    if ok.all():
        return SafetyResult(a_nom, none, none, closest, closest_nb)
    bad = ~ok
    rows_bad = idx[bad]
    now = _world(rows_bad, p, obstacles, near, reach, dist_now, rings, ring_near, prm, 0.0)
    chosen, unsafe, sep = _choose(p[rows_bad], v[rows_bad], Ri[bad], si[bad], a0[bad],
                                  sense[bad], now, prm)
    acc = np.array(a_nom, dtype=float, copy=True)
    acc[rows_bad] = chosen
    active, flag = none.copy(), none.copy()
    active[rows_bad] = True
    flag[rows_bad] = unsafe
    _record(closest, closest_nb, rows_bad, sep, near[rows_bad])
    return SafetyResult(acc, active, flag, closest, closest_nb)


def _record(closest: np.ndarray, closest_nb: np.ndarray, rows: np.ndarray, sep: np.ndarray,
            near: np.ndarray, cols: np.ndarray | None = None) -> None:
    """The smallest predicted separation over the neighbours predicted (`near`), per follower
    row; `cols`: the neighbours' columns in the obstacles when sep has only those."""
    if sep.shape[-1] == 0:
        return
    s = np.where(near, sep, np.inf)
    j = s.argmin(axis=-1)
    best = s[np.arange(len(rows)), j]
    closest[rows] = best
    closest_nb[rows] = np.where(best < np.inf, j if cols is None else cols[j], -1)


def _world(idx: np.ndarray, p: np.ndarray, obstacles: Obstacles, near: np.ndarray, reach: np.ndarray,
           dist_now: np.ndarray, rings: Rings | None, ring_near: np.ndarray | None,
           prm: SafetyParams, t0_s: float) -> _World:
    """The neighbours' paths from t0_s over the horizon and every threshold, for the rows idx."""
    sel = lambda x: np.nan_to_num(np.asarray(x, dtype=float)[idx])  # noqa: E731 (masked: NaN ok)
    t = horizon_times(prm, t0_s, t0_s > 0.0)
    nb = motion(sel(obstacles.pos_ned_m), sel(obstacles.vel_ned_mps), sel(obstacles.acc_ned_mps2), t, prm)
    nb = nb[..., -(prm.n_steps + 1):, :]  # (n, M, K+1, 3)
    now = np.where(near[idx], dist_now[idx] - reach[idx], np.inf)
    thr = np.where(near[idx], _threshold(now, prm), -np.inf)
    ring_paths = ring_radius = ring_thr = None
    if rings is not None:
        tr = horizon_times(prm, t0_s).times_s
        c = np.nan_to_num(np.asarray(rings.centre_ned_m, dtype=float)[idx])
        w = np.nan_to_num(np.asarray(rings.vel_ned_mps, dtype=float)[idx])
        ring_paths = (c[:, :, None] + w[:, :, None] * tr[:, None])[:, None]  # (n, 1, R, K+1, 3)
        radius = np.asarray(rings.radius_m, dtype=float)[idx]
        ring_radius = radius[:, None, :, None]
        r_now = ring_distance(p[idx][:, None], c, radius)
        ring_thr = np.where(ring_near[idx], np.minimum(prm.min_separation_m + prm.margin_m, r_now),
                            -np.inf)[:, None]
    return _World(nb[:, None], reach[idx][:, None], thr[:, None], ring_paths, ring_radius, ring_thr)


def _sense(v: np.ndarray, obstacles: Obstacles, idx: np.ndarray,
           closest_nb: np.ndarray) -> np.ndarray:
    """The vertical rule's sense (candidates.vertical_sense) for the rows idx, against the
    neighbour of the smallest predicted separation under the nominal command (none: climb)."""
    j = closest_nb[idx]
    vj = np.asarray(obstacles.vel_ned_mps, dtype=float)[idx, np.maximum(j, 0)]
    return np.where(j >= 0, vertical_sense(v[idx], np.nan_to_num(vj)), -1.0)


def _choose(p: np.ndarray, v: np.ndarray, R_vn: np.ndarray, speed: np.ndarray, a0: np.ndarray,
            sense: np.ndarray, world: _World,
            prm: SafetyParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 2 and 3 for followers whose nominal command leaves no backup: (the command (n, 3),
    unsafe (n,), its predicted separations (n, M)); `sense` the vertical rule's (n,)."""
    cand = candidates(R_vn, speed, a0, sense, prm)  # (n, C, 3)
    slack, sep = _slacks(p, v, cand, world, prm)
    rows = np.arange(len(p))
    best, tier = pick(slack, cost(R_vn, cand, a0, prm), left_of(R_vn, cand, a0))
    chosen, sep_out = cand[rows, best], sep[rows, best]
    unsafe = slack[rows, best, TIERS.index("d_s")] < 0.0
    # refine: the nearest point on the segment from the nominal to the chosen candidate that
    # meets the same tier (the least-bad one is not refined)
    lam = np.arange(1, REFINE_POINTS + 1) / (REFINE_POINTS + 1)
    seg = a0[:, None] + lam[None, :, None] * (chosen - a0)[:, None]
    seg_slack, seg_sep = _slacks(p, v, seg, world, prm)
    fits = np.take_along_axis(seg_slack, np.minimum(tier, 2)[:, None, None], axis=2)[..., 0] >= 0.0
    fits &= (tier < len(TIERS) - 1)[:, None]
    take = fits.any(axis=1)
    first = fits.argmax(axis=1)
    out = chosen.copy()
    out[take] = seg[rows[take], first[take]]
    sep_out[take] = seg_sep[rows[take], first[take]]
    return out, unsafe, sep_out

