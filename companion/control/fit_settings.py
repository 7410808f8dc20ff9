"""The measured gradient's windows and bandwidths, derived from the world (`FitSettings.derive`:
the narrowest patch width, r_d, V, the formation's slots, the significance), and those of the
paper's world (`PAPER_FIT`, the defaults of companion.control.estimation's functions). Pure."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


DEFAULT_RCOND = 1e-9
"""Relative singular value below which a combination of fit coefficients counts as unobservable."""
LADDER_STEPS = 4
"""A formation fit tries windows T0, 2 T0, 4 T0, 8 T0 (FitSettings)."""


@dataclass(frozen=True)
class FitLevel:
    window_s: float
    """Samples no older than this enter."""
    bandwidth_m: float
    """h of the locality weight exp(-|d|^2 / 2 h^2) around the query."""


@dataclass(frozen=True)
class FitSettings:
    """The fit's windows, bandwidths and spread floor, derived from the scenario (`derive`).

    - Bandwidth h0 = max(sigma / 3, R_f), R_f the distance from the leader of the third
      nearest slot (the leader's own counts): a Gaussian of width sigma departs from its local
      quadratic by its cubic Taylor term, of relative size |d| / sigma, so within sigma / 3 the
      model holds to about a third and the fit's bias (DESIGN.md: 0.2 deg at the paper's
      circle) stays small; and the three slots nearest the leader, which alone span a plane
      through it, keep a weight of exp(-1/2) or more. The paper's world: max(40, 28.3) = 40 m.
      Slots that span three dimensions (a stacked formation) need a fourth off that plane to
      see g_z (`_fit_radius_m`), and R_f reaches the nearest such slot.
    - Fitted slots (`fitted_slots`): only the slots within h0 of the leader (at least the
      nearest R_f takes). Farther ones sample where the quadratic no longer holds: the sweep's
      eight-UAV column reaches 105 m behind its leader, and even at h0 = 40 m its far rows bent the
      gradient on the paper's circle by 8 deg (17 deg with h0 widened to the column's length;
      the triangle alone: 0.4 deg), and such a formation circled 17 % wide of r_d. Of those,
      a slot whose mirror across the track, (x, -y), is not fitted too is left out
      (`mirror_paired`): the Gaussian's cubic terms at the circle are odd across the track
      and over an asymmetric design turn the gradient (the sweep's five: 3.7-4.6 deg at
      sigma 84 m, flown 16 % wide). The cost, noise-free at sigma 84 m on r_d 100 m, seed 1's
      world 17 (0.84 % noise): the bearing's standard error at the first window 1.69 ->
      2.51 deg stacked (five slots -> four), 2.07 -> 2.96 deg flat (four -> three), for a
      bias of 4.61 -> 1.11 and 3.69 -> 0.34 deg; a cubic column x^2 y instead, with every
      slot, left 1.30 and 0.32 deg at 2.38 and 3.00 deg: no better, and a column more.
    - Spread floor e = h0 / 10: a direction whose samples spread less gives a directional
      slope with more than 10x the standard error of one spread over h0 (the slope's error
      scales as 1 / spread): it carries no information worth the model's extra terms.
    - Formation windows T_k = T0 2^k, k < LADDER_STEPS, T0 = h0 / 2V (the leader moves h0 / 2
      in it, so the oldest samples keep a weight of exp(-1/8) = 0.88), each with bandwidth
      max(h0, V T_k / 2) capped at sigma. The fit takes the shortest that makes the gradient
      stand `target_snr` standard errors clear of zero, else the one that stands clearest
      (`estimate_gradient_adaptive`): near a maximum a short window, the least bias; far out,
      or with more noise, more samples over a wider patch of the cloud.
    - target_snr = the mission's significance z: the shortest window in which the gradient is
      significant, because every longer one carries more of the quadratic's bias over a turning
      path (with r_d / converge_tol = 16 instead, 1.5 % noise picked 2.5-5 s windows on the
      circle, which flew it at ~92 m for 80 and never converged).
    - Lone window (Remark 5): one UAV on its holding circle spreads its samples across its
      track only by the circle's bend. Over an arc of half-angle theta of a circle of radius r
      the cross-chord spread is r sqrt(1/2 + sin 2 theta / 4 theta - (sin theta / theta)^2);
      the window is the arc 2 theta r / V whose spread is twice the floor e (the locality
      weight and the fit's extra column take about half), with bandwidth the arc's length.
      Paper: 8.4 s, 134 m of its 80 m circle; r_d = 300 m with sigma = 450 m: 31 s.
    """

    levels: tuple[FitLevel, ...]
    lone: FitLevel
    min_extent_m: float
    target_snr: float
    rcond: float = DEFAULT_RCOND

    def patch_levels(self, offsets_l_m: np.ndarray) -> tuple[FitLevel, ...]:
        """The windows of Remark 5's observer for a group flying these slots: the lone window
        when the slots spread less than twice the floor across the track (one UAV: its path
        must bend first), else the formation's own (two tracks 20 m apart spread at once, and a
        short window keeps the bias of a wrong patch width, which grows with the samples'
        distance from the query, small)."""
        y = np.asarray(offsets_l_m, dtype=float).reshape(-1, 3)[:, 1]
        return self.levels if float(np.std(y)) >= 2.0 * self.min_extent_m else (self.lone,)

    def fitted_slots(self, offsets_l_m: np.ndarray) -> np.ndarray:
        """(K,) bool: which of these slots (a group's, leader frame) enter the fit: those
        within h0 of the leader, and those within R_f whatever h0, less those without their
        mirror across the track (`mirror_paired`; class doc)."""
        off = np.asarray(offsets_l_m, dtype=float).reshape(-1, 3)
        dist = np.linalg.norm(off, axis=1)
        near = dist <= max(self.levels[0].bandwidth_m,
                           _fit_radius_m(off, self.min_extent_m)) * (1.0 + 1e-9)
        return mirror_paired(off, near, self.min_extent_m)

    @property
    def max_window_s(self) -> float:
        return max([lv.window_s for lv in self.levels] + [self.lone.window_s])

    @classmethod
    def derive(cls, sigma_m: float, holding_radius_m: float, speed_mps: float,
               offsets_l_m: np.ndarray, significance: float) -> "FitSettings":
        """sigma_m: the narrowest patch width expected (the scenario's); significance: z."""
        if not (sigma_m > 0 and holding_radius_m > 0 and speed_mps > 0 and significance > 0):
            raise ValueError("sigma, r_d, V and significance must be > 0")
        off = np.asarray(offsets_l_m, dtype=float).reshape(-1, 3)
        floor = max(sigma_m / 3.0, _third_nearest_m(off)) / 10.0  # e, were R_f the third's
        h0 = max(sigma_m / 3.0, _fit_radius_m(off, floor))
        e = h0 / 10.0
        T0 = h0 / (2.0 * speed_mps)
        levels = tuple(FitLevel(T0 * 2**k, min(sigma_m, max(h0, speed_mps * T0 * 2**k / 2.0)))
                       for k in range(LADDER_STEPS))
        theta = _arc_half_angle(holding_radius_m, 2.0 * e)
        arc_m = 2.0 * theta * holding_radius_m
        lone = FitLevel(arc_m / speed_mps, max(h0, arc_m))
        return cls(levels, lone, e, float(significance))


def mirror_paired(offsets_l_m: np.ndarray, near: np.ndarray, min_extent_m: float) -> np.ndarray:
    """(K,) bool: the slots of `near` whose mirror across the track, (x, -y) in plan, is in
    `near` too (a slot on the track is its own), where dropping the others leaves at least
    three slots spread across as many directions (`_dimensions`: a stacked group's only slot
    off the plane of the others stays, for g_z is worth more than the bias). Else `near`.

    Why (issue 10): at the holding circle, at the maximum's altitude, the gradient is across
    the track, a = grad log P = a_y e_y, and a Gaussian's third derivatives there,
    T_ijk = P (a_i a_j a_k - (a_i d_jk + a_j d_ik + a_k d_ij) / sigma^2), are T_yyy =
    P (a_y^3 - 3 a_y / sigma^2) and T_xxy = T_yzz = -P a_y / sigma^2: every cubic term the
    quadratic model leaves out (y^3, x^2 y, y z^2) is odd in y. Least squares projects them
    onto the model's columns; over samples symmetric in y (each slot's mirror flown at the
    same height, or every one at the opposite height) they reach only the columns odd in y
    (y, x y, and z when the heights are opposite), which bias |g| a little and turn nothing. A slot without its mirror projects them
    onto x too: a gradient turned by delta ~ (d / sigma)^2 with d the slots' offsets, against
    which Eq. (13) flies the circle at L1 / (2 sin(phi + delta)), sin phi = L1 / 2 r_d. The
    sweep's five (slot (20, -20) without (20, 20)) turned it by -4.6 deg stacked, -3.7 deg
    flat at sigma 84 m (noise-free, about as 1 / sigma^2) and circled at 1.16 r_d. Weights
    restore the symmetry only at a small weight: the odd moments sum w y x^m over the tracks
    match only where the unpaired slot's samples, 40 m ahead of their track's other slot,
    are offset by that slot's own, which spread V T along it (14 m at the first window), so
    the unpaired slot keeps a weight of about V T / 80 m of its track's at most (an
    estimate, not flown). A cubic column x^2 y fitted over every slot
    is told by just the samples the unpaired slot adds (no smaller bias at the same
    standard error: FitSettings), so the unpaired slot is dropped. It flies a track another
    fitted slot flies ((20, -20) ahead of (-20, -20)), so the fit keeps its tracks across
    the path and loses that slot's samples. The pairing is in plan: the stacked lattice's
    four left, (0, 0, 0), (-20, -20, h), (-20, 20, -h), (-40, 0, -h), are symmetric with
    neither heights kept nor flipped, and keep -1.1 deg at world 17's sigma 84 m on r_d
    100 m (-1.7 deg in a world of five, whose slots set h0 41.6 m)."""
    off = np.asarray(offsets_l_m, dtype=float).reshape(-1, 3)
    near = np.asarray(near, dtype=bool)
    tol = 1e-6 * max(float(np.max(np.abs(off[:, :2]))), 1.0)
    plan = off[near, :2]
    paired = near.copy()
    for i in np.flatnonzero(near):
        mirror = np.array([off[i, 0], -off[i, 1]])
        paired[i] = bool(np.any(np.all(np.abs(plan - mirror) <= tol, axis=1)))
    if paired.sum() < 3 or _dimensions(off[paired], min_extent_m) < _dimensions(off[near], min_extent_m):
        return near
    return paired


def _dimensions(offsets_l_m: np.ndarray, min_extent_m: float) -> int:
    """How many directions slots flying along x spread across: 1 for one track, 2 for tracks
    on a line (`sweeps_plane`), 3 else."""
    yz = offsets_l_m[:, 1:]
    if float(np.max(np.linalg.norm(yz - yz.mean(axis=0), axis=1))) < min_extent_m:
        return 1
    return 2 if sweeps_plane(offsets_l_m, min_extent_m) else 3


def _fit_radius_m(offsets_l_m: np.ndarray, floor_m: float) -> float:
    """R_f (FitSettings): the distance from the leader of the third nearest slot, or, for slots
    that do not sweep a plane (`sweeps_plane`: a stacked formation), of the nearest slot that
    with the nearer ones does not.

    Three slots span a plane through the leader. Where that plane contains the track (the
    sweep's stacked lattice: slots 1, 2 and 4 at +-h alternating across it, all on
    z = -h y / 20 m) the samples leave it only by the path's bend: on a circle of radius r_d a
    slot at x_s along the track is seen, an arc s behind, at nu = sin(phi) (x^2 - x_s^2) / 2 r_d
    off that plane (phi its tilt, x = x_s - s the sample's along-track offset; r_d - y_s, not
    r_d, for a slot y_s across: the part the in-plane curvature terms do not absorb is why a
    tilted plane's samples are taken along the vertical, estimation.py); the slope across the
    plane is then told only by the model's misfit and the followers' errors, and g_z and the
    cross-track slope with it (the sweep's world 13: 0.14 density units per m rms off across
    that plane where the fit claimed 0.03, |grad| 0.2). A fourth slot off the plane (slot 3,
    h below it) sees that slope at once. floor_m: the fit's spread floor e."""
    off = np.asarray(offsets_l_m, dtype=float).reshape(-1, 3)
    third = _third_nearest_m(off)
    if sweeps_plane(off, floor_m):
        return third
    dist = np.linalg.norm(off, axis=1)
    order = np.argsort(dist, kind="stable")
    k = next(k for k in range(1, off.shape[0] + 1) if not sweeps_plane(off[order[:k]], floor_m))
    return max(third, float(dist[order[k - 1]]))


def sweeps_plane(offsets_l_m: np.ndarray, min_extent_m: float) -> bool:
    """True when slots (K, 3) flying along x sweep a plane (level, or tilted about the track):
    their offsets across the track (y, z) lie within min_extent_m of a line (the smaller
    principal spread below it). Their fit sees the gradient only in that plane (estimation.py):
    a flat formation, a group of one or two, the triangle with slots 10 m above and below."""
    yz = np.asarray(offsets_l_m, dtype=float).reshape(-1, 3)[:, 1:]
    centred = yz - yz.mean(axis=0)
    spread = np.linalg.eigvalsh(centred.T @ centred / yz.shape[0])
    return math.sqrt(max(float(spread[0]), 0.0)) < min_extent_m


def tilted(offsets_l_m: np.ndarray, min_extent_m: float) -> bool:
    """True when slots (K, 3) sweep a plane (`sweeps_plane`) that is not level: their heights
    differ (the sweep's stacked triangle, slots +-h on either side of the track). Their
    two-axis fit takes each sample where the vertical through it meets the samples' plane
    (estimation.py): on a circle the plane's slots fly circles of radii r_d - y, and their
    samples leave the plane by their own bend, a different one for each slot, which the
    quadratic in the plane does not absorb (module docstring there). A level formation's
    samples stay in its plane, and the two projections are one."""
    off = np.asarray(offsets_l_m, dtype=float).reshape(-1, 3)
    return sweeps_plane(off, min_extent_m) and bool(np.ptp(off[:, 2]) > 0.0)


def ties_vertical(offsets_l_m: np.ndarray, min_extent_m: float) -> bool:
    """True when slots (K, 3) that do not sweep a plane fly too few distinct tracks across the
    path for the free 3-D quadratic's across-track terms (c, g_y, g_z, H_yy, H_zz: the design
    [1, y, z, y^2, z^2] over their (y, z) has rank below 5), so that their fit takes the tied
    model (estimation._QUAD_PAIRS): the sweep's stacked lattice of four to five UAVs, and the
    five slots of seven to ten that fall within h0."""
    off = np.asarray(offsets_l_m, dtype=float).reshape(-1, 3)
    if sweeps_plane(off, min_extent_m):
        return False
    yz = off[:, 1:] / max(float(np.max(np.abs(off[:, 1:]))), min_extent_m)
    design = np.column_stack([np.ones(len(yz)), yz, yz * yz])
    return int(np.linalg.matrix_rank(design)) < design.shape[1]


def _third_nearest_m(offsets_l_m: np.ndarray) -> float:
    """Distance from the leader of the third nearest slot (the nearest, if fewer)."""
    dist = np.sort(np.linalg.norm(np.asarray(offsets_l_m, dtype=float).reshape(-1, 3), axis=1))
    return float(dist[min(2, dist.size - 1)])


def _arc_spread_m(r: float, theta: float) -> float:
    """Cross-chord standard deviation of points spread evenly over an arc of half-angle theta."""
    if theta < 1e-4:
        return r * theta**2 / (3.0 * math.sqrt(5.0))
    var = 0.5 + math.sin(2 * theta) / (4 * theta) - (math.sin(theta) / theta) ** 2
    return r * math.sqrt(max(var, 0.0))


def _arc_half_angle(r: float, spread_m: float) -> float:
    """The half-angle whose arc of radius r spreads by spread_m across its chord (bisection;
    pi when even the whole circle does not)."""
    lo, hi = 0.0, math.pi
    if _arc_spread_m(r, hi) < spread_m:
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _arc_spread_m(r, mid) < spread_m else (lo, mid)
    return hi


PAPER_FIT = FitSettings.derive(120.0, 80.0, 16.0, np.array([[0, 0, 0], [-20, -20, 0], [-20, 20, 0]]), 4.0)
"""The paper's world (paper.toml): the defaults of a fit called without settings."""
DEFAULT_BANDWIDTH_M = PAPER_FIT.levels[0].bandwidth_m
DEFAULT_MIN_EXTENT_M = PAPER_FIT.min_extent_m
DEFAULT_FORMATION_WINDOW_S = PAPER_FIT.levels[0].window_s
DEFAULT_LONE_WINDOW_S = PAPER_FIT.lone.window_s
DEFAULT_LONE_BANDWIDTH_M = PAPER_FIT.lone.bandwidth_m
