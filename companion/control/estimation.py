"""The density gradient at the virtual leader from the UAVs' own measurements (Section 3.1, Remark 5).

The cloud is static in the wind frame (Section 2.2), so every density sample, once its position
is expressed in the wind frame, samples one static function P. The estimator fits, by weighted
least squares over the recent samples of all the group's UAVs,

    P(x) ~ c + g . d + 1/2 d^T H d,    d = x - query,

in the directions the samples span (in 3-D without the vertical cross terms H_xz, H_yz, and
for slots that fly too few tracks across the path with H_zz tied to the horizontal curvature
across the gradient: `_QUAD_PAIRS`), and reports g: the gradient AT THE QUERY (the leader),
not at the samples' centroid. A plane through three simultaneous samples gives the gradient
at their centroid, 13 m behind the paper's leader, which then circles far outside r_d (108 m
for 80 m in DESIGN.md, 94 m in tests/control/test_estimation.py); the quadratic term is what
lets the fit carry the gradient from where the samples are to where the leader is.

What the samples cannot tell is not invented. The fit observes the gradient's components along
the directions the samples span, minus any combination it cannot separate from the curvature
(found from the fit's singular values). From those directional derivatives:
- when they fix all three components (a formation spanning altitude at three levels or more, or
  a leader climbing through the window), the 3-D gradient is reported, `vertical_observable`;
- otherwise g_z is unobserved: it is reported 0 with an infinite standard error and the
  horizontal gradient is solved from the directional derivatives under g_z = 0 (exact at the
  maximum's altitude, where the leader settles): a flat formation, a formation tilted about its
  track (slots at +-2 m), four UAVs on two altitudes (g_z inseparable from H_zz) all give the
  horizontal gradient, not the gradient inside their plane with an invented vertical component.
  A horizontal direction the solve does not reach at all (a vertical plane's across-track
  direction) counts as unknown; one it reaches with gain cos(tilt) has standard errors
  1 / cos(tilt) larger, and the snr judges it (HORIZONTAL_MIN_GAIN);
- a horizontal direction the samples do not fix (one UAV flying straight, one UAV on a level
  circle of the field) gets an infinite standard error, so the estimate is not `significant`.
`snr` and `significant` use the observed components only: the horizontal ones when the
vertical is unobserved (Eq. 26 then gives gamma_d = 0: the leader keeps its altitude).

A formation tilted about its track (`tilted`: fit_settings.tilted, the sweep's stacked
triangle) observes what a flat one observes, the slopes along its track and across it in its
plane, and is fitted in two axes with each sample where the vertical through it meets the
samples' plane, not where its perpendicular does: under g_z = 0 a sample's linear term is
g_h . d_h wherever it lies. On a circle the samples leave the plane through the bend, each
slot by its own (it flies a circle of radius r_d - y), so the perpendicular offset times the
slope across the plane (|grad| sin tilt) is no quadratic of the in-plane offsets, and it
leaked into the slope along the track: robustness seed 3's world 10 (tilt 30 deg, sigma
123 m, r_d 75 m), noise-free, turned the gradient by -2.4 deg (-2.2 deg in a linear field
with g_z = 0; the flat triangle in the same world: -0.4 deg), the group circled at 80 m and
its maximum estimates circled 6 m round the maximum with the lap, so it never converged;
along the vertical: -0.5 deg. What the vertical projection leaves is g_z times each slot's
height, which lies on the plane's line across the track: the cross-track slope reads
g_y + g_z tan(tilt) in length (1.2 |g_h| 21 m below that maximum, where the bearings above
were measured), exact at the maximum's altitude (HORIZONTAL_MIN_GAIN: that bias at any tilt).
Only a plane the solve does not reach across (a vertical one) keeps the perpendicular
projection: its horizontal direction across is unknown anyway.

The noise model is explicit: given each sample's variance (cloudtrack.sensor: noise_std^2, or
the counting variance density / sample_volume), the fit weighs each sample by locality /
variance and its standard errors follow from those variances, inflated by the residuals where
the model misfits more than the noise explains (chi^2 per degree of freedom > 1). Without
variances they come from the residuals alone.

The fit is in density, not log-density: measured on the paper's triangle at the holding circle,
a log fit is exact for a lone Gaussian where the quadratic has a bias (0.2 deg, +3 % over a 1 s
window; growing with the window), but with 1 % noise both scatter by about 3 deg, and only the
density fit survives samples near or below the noise and the negative values left after a found
patch is cancelled (Section 3.1). The Gaussian log fit is kept for the groups of one or two the
quadratic cannot see with (one UAV on its holding circle, two tracks across the path),
`estimate_gradient_patch`: its curvature, the patch's width, fitted where the samples tell it
and a prior where they do not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from companion.control import fit_kernels
from companion.control.fit_settings import (
    DEFAULT_BANDWIDTH_M,
    DEFAULT_FORMATION_WINDOW_S,
    DEFAULT_LONE_BANDWIDTH_M,
    DEFAULT_LONE_WINDOW_S,
    DEFAULT_MIN_EXTENT_M,
    DEFAULT_RCOND,
    FitLevel,
    FitSettings,
)
from companion.control.sample_window import SampleWindow

HORIZONTAL_MIN_GAIN = math.sqrt(DEFAULT_RCOND)
"""The g_z = 0 solve accepts a horizontal direction wherever the observed directions reach it at
all: with a gain sh (a singular value of B_h, at most 1: B's columns are unit) whose square, an
eigenvalue of B_h B_h^T, is at least DEFAULT_RCOND, the relative size below which the fit counts
a combination unobservable; a smaller one is rounding.

No tilt limit beyond that. A plane tilted theta about the track observes across it the slope
cos(theta) g_c + sin(theta) g_z; solved under g_z = 0 that reads g_c + tan(theta) g_z:
1. its noise is amplified by 1 / cos(theta), and the standard errors carry that (P's 1 / sh^2),
   so `snr` and the ladder's significance gate already judge it, at every tilt;
2. its bias tan(theta) g_z is 0 at the maximum's altitude; but a searching group keeps its own
   (Eq. 26 with g_z unobserved) and hands off there, its holder alone climbing to the maximum
   after (weave.py). Off it, for a Gaussian patch g_z / |g_h| = dz / d_h (dz the altitude
   offset, d_h the horizontal distance to the maximum); on the holding circle the track is
   tangent, so the bias is radial: it scales the inward gradient by 1 +- tan(theta) dz / r_d
   and leaves its direction (all that Eq. 13 and p_m = p_l + r_d g / |g| take) while
   tan(theta) dz / r_d < 1.
   That bound is in dz / r_d, which the fit does not know, and a limit on theta alone does not
   guard it: the former cos 45 deg stood for dz < r_d (a 30 deg plane is let through for
   dz < 1.7 r_d, a 50 deg one refused at any dz), and a group it refused was blind on its
   short windows and flew the longest window's noisy 3-D fit: robustness seed 1's world 8
   (3 stacked, 49.8 deg) held 0 of its 3 maxima.
What the standard errors do not carry either, and what bounds the tilt (measured, not yet a
limit here): a slot's height is tan(theta) times its slot's y, not its sample's offset across
the track, which on a circle is y plus the bend, so H_zz z^2 / 2 leaves a term in d_c u_a^2
(u_a along the track) that the quadratic does not absorb. Noise-free at the maximum's altitude
(tests/control/test_estimation.py's circle, r_d 80 m, rms u_a 24 m, slots +-20 m high) it
scales the inward gradient by about 1 - tan^2(theta) <u_a^2> / r_d^2: 0.91 at 45 deg, 0.72 at
60, 0.30 at 70; it turns it outward from about 75 deg (tan(theta) > r_d / rms u_a), and with
slots 35 m high that estimate stands 8 standard errors clear at 80 deg.
The sweep's stacked triangle tilts 51.3 deg at most (25 m over 20 m)."""


# --------------------------------------------------------------------------- the estimate


@dataclass(frozen=True)
class GradientEstimate:
    grad_w: np.ndarray
    """(3,) gradient of the density at the query, wind axes, density units per m."""
    stderr_w: np.ndarray
    """(3,) standard error of each component of grad_w; inf where the samples cannot tell (the
    vertical too, when it is not observed and no weave's lock-in gives it)."""
    n_samples: int
    """Samples that entered the fit (0 for the oracle)."""
    vertical_observable: bool
    """False when the samples' geometry does not fix g_z: grad_w[:2] is the horizontal gradient
    solved under g_z = 0 (module docstring), and g_z is 0 with an infinite standard error, or
    the lock-in's estimate over a weave of the leader's altitude with its standard error
    (companion.control.weave); `snr` counts the horizontal components only."""
    density: float = math.nan
    """The fitted density at the query (the oracle's exact value)."""

    @cached_property
    def snr(self) -> float:
        """|grad| / |stderr| over the observed components (the horizontal ones when the
        vertical is not observed): how many standard errors the gradient stands clear of 0
        (worked out once: the ladder and the mission ask several times)."""
        k = 3 if self.vertical_observable else 2
        se = math.sqrt(sum(x * x for x in self.stderr_w[:k].tolist()))
        g = math.sqrt(sum(x * x for x in self.grad_w[:k].tolist()))
        if se == 0.0:
            return math.inf if g > 0.0 else 0.0
        return g / se

    def significant(self, z: float) -> bool:
        """True when the gradient's direction is known: |grad| > z standard errors."""
        return self.snr > z


def oracle_gradient(field, query_w: np.ndarray) -> GradientEstimate:
    """The analytic gradient of a field (anything with .density_and_gradient, e.g.
    field.GaussianField), stderr 0."""
    q = np.asarray(query_w, dtype=float).reshape(3)
    density, grad = field.density_and_gradient(q)
    return GradientEstimate(
        grad_w=np.asarray(grad, dtype=float).reshape(3),
        stderr_w=np.zeros(3),
        n_samples=0,
        vertical_observable=True,
        density=float(density),
    )


_QUAD_PAIRS = {
    1: ((0, 0),),
    2: ((0, 0), (0, 1), (1, 1)),
    3: ((0, 0), (0, 1), (1, 1), (2, 2)),
}
"""Hessian entries (i, j) of the local model for k spanned axes (fit_kernels.quadratic_fit's
design: columns [1, u_1..u_k, u_i u_j, halved on the diagonal]). In 3-D (world axes) H_xz and
H_yz are left out. A formation samples the vertical with slots at some along-track offset D
from the leader, and over a window T it moves V T; H_xz is seen only as the change of the
vertical difference along the track, so including it leaves g_z at the leader with a variance
about (D / V T)^2 times that of the vertical difference itself (D = 20 m, V T = 20 m: doubled
at best, and far worse where the slots' own motion adds no along-track spread). Left out, it
biases g_z by H_xz D, which vanishes at the maximum's altitude (H_xz = (2 P / sigma^2)
2 d_x d_z / sigma^2 is proportional to d_z), where the leader settles: the bias costs no final
accuracy, while the variance would scatter the climb command all the way.

The tied model (`estimate_gradient`'s tie_w, for slots that fly too few tracks for the free
one: fit_settings.ties_vertical): across the track the free 3-D model has five terms, c, g_y,
g_z, H_yy and H_zz, and a formation whose slots fly four distinct tracks (y, z) (the sweep's
stacked lattice of four or five UAVs: (0, 0), (-20, h), (20, -h), (0, -h)) leaves one
combination of them, g along the normal of the plane of its slots 0, 1, 2 with the two
curvatures, unobservable on a straight path and told on a circle only by the path's bend: the
model's cubic misfit enters it, and on the sweep's world 13 (sigma 129 m on r_d 172 m, h
23.3 m), noise-free, g_z came out +0.025 (|grad| 0.17) at the maximum's altitude, so p_m sat
22-41 m off it and the leader drifted 30-60 m below. For a Gaussian, H = g g^T / P -
(2 P / sigma^2) I: along a horizontal v across the gradient, H_vv = -2 P / sigma^2 exactly,
and H_zz = H_vv + g_z^2 / P. The tied model takes H_zz = H_vv (one coefficient for
(u_v^2 + u_z^2) / 2, in axes [v x z, v, z]), exact at the maximum's altitude, where g_z = 0
and H_xz, H_yz (g_x g_z / P, g_y g_z / P) vanish too: the fit's own fixed point in height is
the maximum's. v is found in two fits: the leader's track first (across the gradient on the
circle), then the horizontal across that fit's gradient (on a radial approach the track lies
along it, where H_rr - H_vv = g_h^2 / P is the curvature's whole size). Such slots span three
dimensions by construction, so the tied fit takes all three axes even where the locality
weights leave the samples' third spread below the floor e: fitted in the plane of the other
two, the off-plane slot's samples bent the horizontal gradient by 3-9 deg on world 9's circle
(five stacked, h 15.1 m), whose first hold came at 351 s instead of 129 s (137 s with three)."""


def _weighted_fit(Phi: np.ndarray, y: np.ndarray, w: np.ndarray, var_scale: np.ndarray,
                  rcond: float, known_variance: bool):
    """Weighted least squares min sum w (y - Phi theta)^2 with Var(y_i) = s^2 var_scale_i.

    known_variance: var_scale is the samples' variance itself, s^2 = max(1, chi^2 / dof) (the
    residuals only ever inflate it, where the model misfits); else s^2 = chi^2 / dof. Returns
    theta, its covariance (inf when s^2 cannot be told) and the rows of V^T spanning the
    coefficient combinations the data cannot separate.
    """
    p = Phi.shape[1]
    theta, cov, null = np.empty(p), np.empty((p, p)), np.empty((p, p))
    m = fit_kernels.wls(Phi, y, w, var_scale, rcond, known_variance, theta, cov, null)
    return theta, cov, null[:m]


def _local_frame(d: np.ndarray, w: np.ndarray, min_extent_m: float):
    """Principal axes of the weighted sample scatter spread by min_extent_m or more, (3, k)
    (fit_kernels.local_frame)."""
    E = np.empty((3, 3))
    return E[:, :fit_kernels.local_frame(d, w, min_extent_m, E)]


def _estimate(grad_k, cov_k, E, g_null, n, density) -> GradientEstimate:
    """The 3-D estimate from the gradient along the spanned axes E (3, k), its covariance, and
    g_null (m, k): the gradient parts of the coefficient combinations the fit cannot separate.

    The observed directional derivatives are b = B^T g, B = E Q^T with Q the directions of
    k-space clear of g_null. Three of them fix g. Fewer leave g_z unobserved: g_z = 0 and the
    horizontal gradient from B_h^T g_h = b (B_h the horizontal rows of B), each horizontal
    direction the solve reaches with a gain below HORIZONTAL_MIN_GAIN unknown (module doc).
    """
    g, se = np.empty(3), np.empty(3)
    seen = fit_kernels.estimate(grad_k, cov_k, E, g_null, HORIZONTAL_MIN_GAIN, g, se)
    if seen == 0:
        return _unknown(n, density)
    return GradientEstimate(g, se, n, seen == 1, density)


def _recent(window: SampleWindow, query_w: np.ndarray, t_s: float, max_age_s: float,
            bandwidth_m: float, sample_var: np.ndarray | None):
    """Offsets from the query, values, locality weights and variances (None: unknown) of the
    samples no older than max_age_s (nor the window's own max_age_s) at t_s: the window is
    oldest first, so they are its last ones, taken as a slice."""
    q = np.asarray(query_w, dtype=float).reshape(3)
    keep = window.recent(t_s, max_age_s)
    d = window.pos_w_m[keep] - q
    w = np.exp(-0.5 * np.einsum("ij,ij->i", d, d) / bandwidth_m**2)
    var = None if sample_var is None else np.asarray(sample_var, dtype=float)[keep]
    return d, window.value[keep], w, var


def _unknown(n: int, density: float = math.nan) -> GradientEstimate:
    return GradientEstimate(np.zeros(3), np.full(3, math.inf), n, False, density)


def _spanned(d: np.ndarray, w: np.ndarray, min_extent_m: float):
    """E (3, k) of the weighted samples, or None when they carry no direction at all."""
    if d.shape[0] == 0 or not np.sum(w) > 0.0:
        return None
    E = _local_frame(d, w, min_extent_m)
    return None if E.shape[1] == 0 else E


def estimate_gradient(
    window: SampleWindow,
    query_w: np.ndarray,
    t_s: float,
    *,
    max_age_s: float = DEFAULT_FORMATION_WINDOW_S,
    bandwidth_m: float = DEFAULT_BANDWIDTH_M,
    min_extent_m: float = DEFAULT_MIN_EXTENT_M,
    rcond: float = DEFAULT_RCOND,
    sample_var: np.ndarray | None = None,
    tie_w: np.ndarray | None = None,
    tilted: bool = False,
) -> GradientEstimate:
    """Local weighted quadratic fit of the window's samples, evaluated at query_w (wind frame).

    P ~ c + g.d + 1/2 d^T H d in the directions the samples span (world axes when they span
    all three); only samples no older than max_age_s at t_s enter (the window may keep more,
    for other uses), each weighted by exp(-|d|^2 / 2 bandwidth^2) / variance. sample_var: the
    variance of each of the window's samples (cloudtrack.sensor), None: unknown, from the
    residuals. tie_w: a horizontal direction (the leader's track) to start `_QUAD_PAIRS`'s tied
    model from, which takes all three axes; None: the free model. tilted: the samples come
    from slots that sweep a plane tilted about their track (fit_settings.tilted): a fit in two
    axes takes each sample where the vertical through it meets their plane (module docstring).
    Cost about 0.15 ms for 300 samples (two fits tied).
    """
    args = (window, query_w, t_s, min(max_age_s, window.max_age_s), bandwidth_m, min_extent_m,
            rcond, sample_var)
    if tie_w is None:
        return _quadratic(*args, _NO_TIE, tilted)
    first = _quadratic(*args, _horizontal_unit(tie_w), tilted)
    if not first.vertical_observable:
        return first
    g_h = first.grad_w[:2]
    return _quadratic(*args, _horizontal_unit(np.array([-g_h[1], g_h[0], 0.0]), tie_w), tilted)


_NO_TIE = np.zeros(3)


def _horizontal_unit(v_w: np.ndarray, otherwise_w: np.ndarray | None = None) -> np.ndarray:
    """v's horizontal part made a unit vector (otherwise_w's where v has none)."""
    h = np.array([float(v_w[0]), float(v_w[1]), 0.0])
    norm = math.hypot(h[0], h[1])
    if not norm > 0.0:
        if otherwise_w is None:
            raise ValueError(f"no horizontal direction in {v_w!r}")
        return _horizontal_unit(otherwise_w)
    return h / norm


def _quadratic(window: SampleWindow, query_w: np.ndarray, t_s: float, max_age_s: float,
               bandwidth_m: float, min_extent_m: float, rcond: float,
               sample_var: np.ndarray | None, tie: np.ndarray, tilted: bool) -> GradientEstimate:
    """One compiled fit (fit_kernels.quadratic_fit), tie = 0 the free model; tilted: in two
    axes along the vertical onto the samples' plane wherever the g_z = 0 solve takes both of
    its horizontal directions (any plane but a vertical one: HORIZONTAL_MIN_GAIN)."""
    known = sample_var is not None
    E, info = np.empty((3, 3)), np.empty(3, dtype=np.int64)
    theta, cov, null = (np.empty(fit_kernels.MAX_COLUMNS),
                        np.empty((fit_kernels.MAX_COLUMNS, fit_kernels.MAX_COLUMNS)),
                        np.empty((fit_kernels.MAX_COLUMNS, fit_kernels.MAX_COLUMNS)))
    fit_kernels.quadratic_fit(window.t_s, window.pos_w_m, window.value,
                              np.asarray(sample_var, dtype=float) if known else window.value,
                              known, float(t_s), float(max_age_s),
                              np.asarray(query_w, dtype=float).reshape(3), float(bandwidth_m),
                              float(min_extent_m), float(rcond), tie,
                              HORIZONTAL_MIN_GAIN if tilted else math.inf, E, theta, cov, null,
                              info)
    k, m, n = (int(x) for x in info)
    if k == 0:
        return _unknown(n)
    g = slice(1, 1 + k)
    return _estimate(theta[g] / bandwidth_m, cov[g, g] / bandwidth_m**2, E[:, :k],
                     null[:m, g], n, float(theta[0]))


def estimate_gradient_adaptive(window: SampleWindow, query_w: np.ndarray, t_s: float,
                               settings: FitSettings,
                               sample_var: np.ndarray | None = None,
                               tie_w: np.ndarray | None = None,
                               tilted: bool = False) -> GradientEstimate:
    """`estimate_gradient` over settings.levels: the shortest window whose estimate stands
    settings.target_snr clear of zero, else the one that stands clearest (FitSettings)."""
    best = None
    for level in settings.levels:
        est = estimate_gradient(window, query_w, t_s, max_age_s=level.window_s,
                                bandwidth_m=level.bandwidth_m, min_extent_m=settings.min_extent_m,
                                rcond=settings.rcond, sample_var=sample_var, tie_w=tie_w,
                                tilted=tilted)
        if est.snr >= settings.target_snr:
            return est
        if best is None or est.snr > best.snr:
            best = est
    return best


def estimate_gradient_patch_adaptive(window: SampleWindow, query_w: np.ndarray, t_s: float,
                                     sigma_m: float, settings: FitSettings,
                                     levels: tuple[FitLevel, ...],
                                     sample_var: np.ndarray | None = None) -> GradientEstimate:
    """`estimate_gradient_patch` over `levels` (FitSettings.patch_levels), chosen as
    `estimate_gradient_adaptive` chooses; the patch's own width where the samples tell it
    (`width_z` = settings.target_snr).

    The width is the patch's, the same in every window, and the longest window (the most arc,
    the most samples) tells it best: where that window fits it, a shorter window that cannot
    takes it instead of sigma_m (the prior, the mean of the patches found so far). With the
    prior the wrong curvature k_p - k times a slot's |d|^2 offsets the slot's log-density:
    a pair's (-20, -20) slot has |d|^2 = 800 m^2, and a prior of 116 m for a 236 m patch
    offsets it by 0.045, the radial slope's whole size over the slots' 20 m at r_d / 2; the
    short window that stood clear first turned the gradient by ~20 deg, and the pair circled
    that patch at half r_d without converging (robustness seed 3, worlds 4 and 6;
    tests/control/test_estimation.py)."""
    width_z = settings.target_snr
    longest_est = None
    if len(levels) > 1:
        longest = levels[-1]
        longest_est, fitted_m = _patch_observer(window, query_w, t_s, sigma_m, longest.window_s,
                                                longest.bandwidth_m, settings.min_extent_m,
                                                settings.rcond, sample_var, width_z)
        if fitted_m is not None:
            sigma_m = fitted_m
    best = None
    for i, level in enumerate(levels):
        if longest_est is not None and i == len(levels) - 1:
            # the longest window's estimate again: with the width it fitted it fits it again
            # (the same samples), with none it took sigma_m, unchanged; so it is the first one
            est = longest_est
        else:
            est, _ = _patch_observer(window, query_w, t_s, sigma_m, level.window_s,
                                     level.bandwidth_m, settings.min_extent_m, settings.rcond,
                                     sample_var, width_z)
        if est.snr >= settings.target_snr:
            return est
        if best is None or est.snr > best.snr:
            best = est
    return best


def estimate_gradient_patch(
    window: SampleWindow,
    query_w: np.ndarray,
    t_s: float,
    sigma_m: float,
    *,
    max_age_s: float = DEFAULT_LONE_WINDOW_S,
    bandwidth_m: float = DEFAULT_LONE_BANDWIDTH_M,
    min_extent_m: float = DEFAULT_MIN_EXTENT_M,
    rcond: float = DEFAULT_RCOND,
    sample_var: np.ndarray | None = None,
    width_z: float | None = None,
) -> GradientEstimate:
    """The lone UAV's observer near a patch of known width sigma_m (Eq. 23, e.g. patch_estimate).

    A Gaussian's log is exactly quadratic with curvature -2/sigma^2 in every direction, so
    log P + |d|^2 / sigma^2 = c + (grad log P) . d is a plane: fitted over the samples (weights
    P^2 / variance for the sensor noise carried into the log), it gives grad P = P grad log P
    at the query. Unlike the free quadratic this sees the gradient from samples along a level
    set of the field (one UAV on its holding circle), where only the known curvature can tell
    how steep the field is across the path. On a straight path the cross-track part stays
    unknown. Only positive samples no older than max_age_s enter.

    width_z: fit the width too where the samples tell it, sigma_m only where they do not. The
    known width is a prior, the mean of the patches found so far (group_gradient._patch_width_prior); the
    next patch may be wider or narrower. A wrong curvature k_p = 1 / sigma_m^2 for the true
    k = 1 / sigma^2 leaves (k_p - k) |d|^2 in the plane fitted, and the samples lie behind the
    query along the track, where |d|^2 correlates with the along-track offset: the plane tilts
    along the track and the gradient turns by an angle that grows with the window. Measured
    (wide-fast.toml, a pair on a 190 m circle over its 279 m lone arc): prior 218 m for a
    250 m patch, 2.5-3 deg, so that its maximum estimates p_m = p_l + r_d grad / |grad| circled
    the true one by ~20 m every orbit and never agreed; the pair tracked the patch for 600 s
    without converging. The width is a fourth coefficient, log P = c + g . d - kappa |d|^2,
    wherever the samples separate |d|^2 from the plane: two tracks across the path at once (a
    pair: their log-density difference is the radial slope, the arc's bend its curvature) or a
    path through the patch (|d|^2 = s^2 along a line). On one track along a level set (a lone
    UAV on its circle) |d|^2 is a linear function of d and kappa has no information. So the
    width is fitted when the four-coefficient fit has no unobservable combination and kappa
    stands width_z standard errors clear of zero (the width known to 1 / (2 width_z)), else
    sigma_m is used. Same pair, width fitted: 242-248 m, the gradient within 1 deg, snr ~20
    (37 with the width known)."""
    return _patch_observer(window, query_w, t_s, sigma_m, max_age_s, bandwidth_m,
                           min_extent_m, rcond, sample_var, width_z)[0]


def _patch_observer(window: SampleWindow, query_w: np.ndarray, t_s: float, sigma_m: float,
                    max_age_s: float, bandwidth_m: float, min_extent_m: float, rcond: float,
                    sample_var: np.ndarray | None, width_z: float | None
                    ) -> tuple[GradientEstimate, float | None]:
    """`estimate_gradient_patch` and the width it fitted (None: it took sigma_m)."""
    if not sigma_m > 0.0:
        raise ValueError(f"sigma_m must be > 0, got {sigma_m!r}")
    d, y, w, var = _recent(window, query_w, t_s, max_age_s, bandwidth_m, sample_var)
    pos = y > 0.0
    known = var is not None
    if not pos.all():
        d, y = d[pos], y[pos]
        var = var[pos] if known else None
    if not known:
        var = np.ones_like(y)
    w = w[pos] * y**2 / var
    E = _spanned(d, w, min_extent_m)
    if E is None:
        return _unknown(int(y.shape[0])), None
    k = E.shape[1]
    u = (d @ E) / bandwidth_m
    r2 = np.einsum("ij,ij->i", d, d)
    Phi = np.empty((u.shape[0], 2 + k))
    Phi[:, 0] = 1.0
    Phi[:, 1:1 + k] = u
    fitted, width_m = None, None
    if width_z is not None:
        Phi[:, 1 + k] = -r2 / bandwidth_m**2
        theta, cov, Vt_null = _weighted_fit(Phi, np.log(y), w, var / y**2, rcond, known)
        if Vt_null.size == 0 and theta[-1] > width_z * math.sqrt(cov[-1, -1]):
            fitted = theta[:-1], cov[:-1, :-1], Vt_null[:, :-1]
            width_m = bandwidth_m / math.sqrt(float(theta[-1]))  # kappa = 1 / sigma^2
    if fitted is None:
        fitted = _weighted_fit(Phi[:, :1 + k], np.log(y) + r2 / sigma_m**2, w, var / y**2,
                               rcond, known)
    theta, cov, Vt_null = fitted
    P = float(np.exp(theta[0]))
    g = slice(1, 1 + k)
    return _estimate(P * theta[g] / bandwidth_m, P**2 * cov[g, g] / bandwidth_m**2, E,
                     Vt_null[:, g], int(y.shape[0]), P), width_m
