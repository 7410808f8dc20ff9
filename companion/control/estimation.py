"""The density gradient at the virtual leader from the UAVs' own measurements (Section 3.1, Remark 5).

The cloud is static in the wind frame (Section 2.2), so every density sample, once its position
is expressed in the wind frame, samples one static function P. The estimator fits, by weighted
least squares over the recent samples of all the group's UAVs,

    P(x) ~ c + g . d + 1/2 d^T H d,    d = x - query,

in the directions the samples span (in 3-D without the vertical cross terms H_xz, H_yz, see
`_QUAD_PAIRS`), and reports g: the gradient AT THE QUERY (the leader), not at the samples'
centroid. A plane through three simultaneous samples gives the gradient at their centroid,
13 m behind the paper's leader, which then circles far outside r_d (108 m for 80 m in
DESIGN.md, 94 m in tests/control/test_estimation.py); the quadratic term is what lets the fit
carry the gradient from where the samples are to where the leader is.

What the samples cannot tell is not invented:
- samples that span only a plane (a flat formation, all at one altitude) leave the gradient
  along its normal unobservable: that direction's column is dropped, the gradient is reported
  without it (0) and `vertical_observable` is False;
- samples on a line (one UAV flying straight) leave the cross-track direction unknown, and
  combinations the quadratic cannot separate (one UAV on a level circle of the field) are
  detected from the fit's singular values: those components get an infinite standard error,
  so the estimate is not `significant`.
Standard errors come from the residuals (sensor noise and model misfit alike).

The fit is in density, not log-density: measured on the paper's triangle at the holding circle,
a log fit is exact for a lone Gaussian where the quadratic has a bias (0.2 deg, +3 % over a 1 s
window; growing with the window), but with 1 % noise both scatter by about 3 deg, and only the
density fit survives samples near or below the noise and the negative values left after a found
patch is cancelled (Section 3.1). The known-curvature log fit is kept for one case the quadratic
cannot see at all: one UAV on its holding circle, `estimate_gradient_patch`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DEFAULT_BANDWIDTH_M = 40.0
"""Scale of the Gaussian locality weight exp(-|d|^2 / 2 h^2) around the query."""
DEFAULT_MIN_EXTENT_M = 2.0
"""Sample spread (weighted standard deviation) below which a direction counts as unsampled."""
DEFAULT_RCOND = 1e-9
"""Relative singular value below which a combination of fit coefficients counts as unobservable."""
DEFAULT_FORMATION_WINDOW_S = 1.0
"""Sample age estimate_gradient fits by default (a formation's samples): longer windows average more noise but carry the quadratic's
cubic-term bias further (paper triangle on its circle, noise-free: 0.2 deg at 1 s, 0.9 deg at
2 s; closed loop with 1 % noise: radius +0.8 % at 1 s, +2.6 % at 2 s)."""
DEFAULT_LONE_WINDOW_S = 5.0
"""Sample age estimate_gradient_patch fits by default (one UAV alone): its path must curve by more than the spread that
`DEFAULT_MIN_EXTENT_M` asks for (80 m of a holding circle of 80 m bend by 10 m)."""
_FLAT_NORMAL_MIN_Z = math.cos(math.radians(45.0))
"""A dropped plane normal within 45 deg of vertical is 'flat formation', not 'unknown direction'."""


# --------------------------------------------------------------------------- the samples


@dataclass(frozen=True)
class SampleWindow:
    """The recent density samples of a group, oldest first (times non-decreasing)."""

    t_s: np.ndarray
    """(K,) sim time of each sample, s."""
    pos_w_m: np.ndarray
    """(K, 3) where it was taken, wind frame, m."""
    value: np.ndarray
    """(K,) measured density (sensor units)."""
    uav_id: np.ndarray
    """(K,) which UAV took it."""
    max_age_s: float
    """Samples older than this (relative to the newest time given) are dropped."""
    capacity: int
    """At most this many samples are kept (the newest)."""

    @property
    def n_samples(self) -> int:
        return int(self.t_s.shape[0])


def empty_window(max_age_s: float, capacity: int) -> SampleWindow:
    if not (max_age_s > 0.0 and capacity > 0):
        raise ValueError(f"need max_age_s > 0 and capacity > 0, got {max_age_s!r}, {capacity!r}")
    return SampleWindow(
        t_s=np.zeros(0),
        pos_w_m=np.zeros((0, 3)),
        value=np.zeros(0),
        uav_id=np.zeros(0, dtype=np.int64),
        max_age_s=float(max_age_s),
        capacity=int(capacity),
    )


def add_samples(
    window: SampleWindow,
    t_s: float,
    pos_w_m: np.ndarray,
    values: np.ndarray,
    uav_ids: np.ndarray | None = None,
) -> SampleWindow:
    """The window with n samples taken at t_s appended, trimmed by age and capacity.

    pos_w_m (n, 3) in the wind frame, values (n,); uav_ids (n,) default 0..n-1. Samples must
    arrive in time order (a sample older than the newest one is refused with ValueError).
    """
    pos = np.asarray(pos_w_m, dtype=float).reshape(-1, 3)
    val = np.asarray(values, dtype=float).reshape(-1)
    n = pos.shape[0]
    ids = np.arange(n) if uav_ids is None else np.asarray(uav_ids, dtype=np.int64).reshape(-1)
    if val.shape[0] != n or ids.shape[0] != n:
        raise ValueError(f"{n} positions, {val.shape[0]} values and {ids.shape[0]} uav ids")
    if window.n_samples and t_s < window.t_s[-1]:
        raise ValueError(f"sample time {t_s} is older than the newest sample {window.t_s[-1]}")
    t = np.concatenate([window.t_s, np.full(n, float(t_s))])
    first = max(int(np.searchsorted(t, t_s - window.max_age_s)), t.shape[0] - window.capacity)
    return SampleWindow(
        t_s=t[first:],
        pos_w_m=np.concatenate([window.pos_w_m, pos])[first:],
        value=np.concatenate([window.value, val])[first:],
        uav_id=np.concatenate([window.uav_id, ids])[first:],
        max_age_s=window.max_age_s,
        capacity=window.capacity,
    )


# --------------------------------------------------------------------------- the estimate


@dataclass(frozen=True)
class GradientEstimate:
    grad_w: np.ndarray
    """(3,) gradient of the density at the query, wind axes, density units per m."""
    stderr_w: np.ndarray
    """(3,) standard error of each component of grad_w; inf where the samples cannot tell; 0 for
    the vertical of a flat sample set, which is not estimated (see vertical_observable)."""
    n_samples: int
    """Samples that entered the fit (0 for the oracle)."""
    vertical_observable: bool
    """False when the samples span only a plane: the gradient along its normal is reported 0."""
    density: float = math.nan
    """The fitted density at the query (the oracle's exact value)."""

    @property
    def snr(self) -> float:
        """|grad| / |stderr|: how many standard errors the gradient stands clear of zero."""
        se = float(np.linalg.norm(self.stderr_w))
        g = float(np.linalg.norm(self.grad_w))
        if se == 0.0:
            return math.inf if g > 0.0 else 0.0
        return g / se

    def significant(self, z: float) -> bool:
        """True when the gradient's direction is known: |grad| > z standard errors."""
        return self.snr > z


def oracle_gradient(field, query_w: np.ndarray) -> GradientEstimate:
    """The analytic gradient of a field (anything with .gradient and .density), stderr 0."""
    q = np.asarray(query_w, dtype=float).reshape(3)
    return GradientEstimate(
        grad_w=np.asarray(field.gradient(q), dtype=float).reshape(3),
        stderr_w=np.zeros(3),
        n_samples=0,
        vertical_observable=True,
        density=float(field.density(q)),
    )


_QUAD_PAIRS = {
    1: (np.array([0]), np.array([0])),
    2: (np.array([0, 0, 1]), np.array([0, 1, 1])),
    3: (np.array([0, 0, 1, 2]), np.array([0, 1, 1, 2])),
}
"""Hessian entries (i, j) of the local model for k spanned axes. In 3-D (world axes) H_xz and
H_yz are left out: the UAVs that sample the vertical fly behind the leader, so over a short
window those terms are barely separable from the vertical gradient at the leader (with them,
1 % noise scattered g_z by 70 % of |grad| on a 5-UAV formation; without, by 1 %). They vanish at
the maximum's altitude, where the leader settles, so leaving them out costs no final accuracy."""


def _quadratic_design(u: np.ndarray) -> np.ndarray:
    """Columns [1, u_1..u_k, u_i u_j (halved on the diagonal)]: c, g and H of the local model."""
    iu, ju = _QUAD_PAIRS[u.shape[1]]
    quad = u[:, iu] * u[:, ju] * np.where(iu == ju, 0.5, 1.0)
    return np.hstack([np.ones((u.shape[0], 1)), u, quad])


def _weighted_fit(Phi: np.ndarray, y: np.ndarray, w: np.ndarray, var_scale: np.ndarray,
                  rcond: float):
    """Weighted least squares min sum w (y - Phi theta)^2 with Var(y_i) = s^2 var_scale_i.

    Returns theta, its covariance (s^2 from the residuals; inf when no degree of freedom is
    left) and the rows of V^T spanning the coefficient combinations the data cannot separate.
    """
    sw = np.sqrt(w)
    M = Phi * sw[:, None]
    U, s, Vt = np.linalg.svd(M, full_matrices=False)
    ok = s > rcond * s[0]
    U, s, Vt, Vt_null = U[:, ok], s[ok], Vt[ok], Vt[~ok]
    theta = Vt.T @ ((U.T @ (sw * y)) / s)
    resid = y - Phi @ theta
    d = w * var_scale  # pinv(M) diag(d) pinv(M)^T is Cov(theta) / s^2
    leverage = np.einsum("ij,ij->i", U, U)
    dof = float(np.sum(d * (1.0 - leverage)))  # E[sum w r^2] = s^2 dof
    s2 = float(np.sum(w * resid**2)) / dof if dof > 1e-9 else math.inf
    Minv = Vt.T / s
    cov = Minv @ ((U * d[:, None]).T @ U) @ Minv.T
    return theta, (cov * s2 if math.isfinite(s2) else np.full_like(cov, math.inf)), Vt_null


def _local_frame(d: np.ndarray, w: np.ndarray, min_extent_m: float):
    """Principal axes of the weighted sample scatter: (spanned (3, k), unspanned (3, 3 - k))."""
    wn = w / w.sum()
    centred = d - wn @ d
    evals, evecs = np.linalg.eigh((centred * wn[:, None]).T @ centred)
    spanned = np.sqrt(np.maximum(evals, 0.0)) >= min_extent_m
    return evecs[:, spanned], evecs[:, ~spanned]


def _estimate(grad_k, cov_k, E, unspanned, g_null, n, density) -> GradientEstimate:
    """Assemble the estimate from the gradient in the spanned axes E and its covariance.

    An unspanned direction within 45 deg of vertical with two spanned ones is the flat
    formation: its component is reported 0. Any other unspanned direction, and the gradient
    part of any inseparable coefficient combination, makes the components it reaches unknown.
    """
    k = E.shape[1]
    flat = k == 2 and abs(unspanned[2, 0]) >= _FLAT_NORMAL_MIN_Z
    finite = np.all(np.isfinite(cov_k))
    var_w = np.einsum("ik,kl,il->i", E, cov_k, E) if finite else np.full(3, math.inf)
    stderr_w = np.sqrt(np.maximum(var_w, 0.0))
    unknown = [] if flat or unspanned.size == 0 else [unspanned]
    if g_null.size:
        unknown.append(E @ g_null.T)
    if unknown:
        reach = np.abs(np.hstack(unknown)).max(axis=1)
        stderr_w = np.where(reach > 1e-6, math.inf, stderr_w)
    return GradientEstimate(
        grad_w=E @ grad_k, stderr_w=stderr_w, n_samples=n, vertical_observable=k == 3,
        density=density,
    )


def _recent(window: SampleWindow, query_w: np.ndarray, t_s: float, max_age_s: float,
            bandwidth_m: float):
    """Offsets from the query, values and locality weights of the samples no older than
    max_age_s (nor the window's own max_age_s) at t_s."""
    q = np.asarray(query_w, dtype=float).reshape(3)
    keep = (t_s - window.t_s) <= min(max_age_s, window.max_age_s)
    d = window.pos_w_m[keep] - q
    w = np.exp(-0.5 * np.einsum("ij,ij->i", d, d) / bandwidth_m**2)
    return d, window.value[keep], w


def _unknown(n: int) -> GradientEstimate:
    return GradientEstimate(np.zeros(3), np.full(3, math.inf), n, False)


def _spanned(d: np.ndarray, w: np.ndarray, min_extent_m: float):
    """(E, unspanned) of the weighted samples, or None when they carry no direction at all."""
    if d.shape[0] == 0 or not np.sum(w) > 0.0:
        return None
    E, unspanned = _local_frame(d, w, min_extent_m)
    return None if E.shape[1] == 0 else (E, unspanned)


def estimate_gradient(
    window: SampleWindow,
    query_w: np.ndarray,
    t_s: float,
    *,
    max_age_s: float = DEFAULT_FORMATION_WINDOW_S,
    bandwidth_m: float = DEFAULT_BANDWIDTH_M,
    min_extent_m: float = DEFAULT_MIN_EXTENT_M,
    rcond: float = DEFAULT_RCOND,
) -> GradientEstimate:
    """Local weighted quadratic fit of the window's samples, evaluated at query_w (wind frame).

    P ~ c + g.d + 1/2 d^T H d in the directions the samples span (world axes when they span
    all three); only samples no older than max_age_s at t_s enter (the window may keep more,
    for other uses), each weighted by exp(-|d|^2 / 2 bandwidth^2). Cost about 0.15 ms for 300
    samples.
    """
    d, y, w = _recent(window, query_w, t_s, max_age_s, bandwidth_m)
    frame = _spanned(d, w, min_extent_m)
    if frame is None:
        return _unknown(int(y.shape[0]))
    E, unspanned = frame
    k = E.shape[1]
    if k == 3:
        E = np.eye(3)  # world axes, so that _QUAD_PAIRS can single out the vertical
    u = (d @ E) / bandwidth_m  # scaled so that c, g and H coefficients are alike in size
    theta, cov, Vt_null = _weighted_fit(_quadratic_design(u), y, w, np.ones_like(y), rcond)
    g = slice(1, 1 + k)
    return _estimate(
        theta[g] / bandwidth_m, cov[g, g] / bandwidth_m**2, E, unspanned, Vt_null[:, g],
        int(y.shape[0]), float(theta[0]),
    )


def estimate_gradient_patch(
    window: SampleWindow,
    query_w: np.ndarray,
    t_s: float,
    sigma_m: float,
    *,
    max_age_s: float = DEFAULT_LONE_WINDOW_S,
    bandwidth_m: float = DEFAULT_BANDWIDTH_M,
    min_extent_m: float = DEFAULT_MIN_EXTENT_M,
    rcond: float = DEFAULT_RCOND,
) -> GradientEstimate:
    """The lone UAV's observer near a patch of known width sigma_m (Eq. 23, e.g. patch_estimate).

    A Gaussian's log is exactly quadratic with curvature -2/sigma^2 in every direction, so
    log P + |d|^2 / sigma^2 = c + (grad log P) . d is a plane: fitted over the samples (weights
    P^2 for the sensor noise carried into the log), it gives grad P = P grad log P at the
    query. Unlike the free quadratic this sees the gradient from samples along a level set of
    the field (one UAV on its holding circle), where only the known curvature can tell how
    steep the field is across the path. On a straight path the cross-track part stays unknown.
    Only positive samples no older than max_age_s enter.
    """
    if not sigma_m > 0.0:
        raise ValueError(f"sigma_m must be > 0, got {sigma_m!r}")
    d, y, w = _recent(window, query_w, t_s, max_age_s, bandwidth_m)
    pos = y > 0.0
    d, y, w = d[pos], y[pos], w[pos] * y[pos] ** 2
    frame = _spanned(d, w, min_extent_m)
    if frame is None:
        return _unknown(int(y.shape[0]))
    E, unspanned = frame
    k = E.shape[1]
    u = (d @ E) / bandwidth_m
    z = np.log(y) + np.einsum("ij,ij->i", d, d) / sigma_m**2
    Phi = np.hstack([np.ones((u.shape[0], 1)), u])
    theta, cov, Vt_null = _weighted_fit(Phi, z, w, 1.0 / y**2, rcond)
    P = float(np.exp(theta[0]))
    g = slice(1, 1 + k)
    return _estimate(
        P * theta[g] / bandwidth_m, P**2 * cov[g, g] / bandwidth_m**2, E, unspanned,
        Vt_null[:, g], int(y.shape[0]), P,
    )
