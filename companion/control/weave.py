"""The vertical gradient of a flat formation: an altitude weave of the virtual leader and a
lock-in of the density against it (issue 10).

A formation whose slots lie on a line across the track (the paper's triangle, level or with
slots above and below, a group of one or two; `weaves`) samples, along its track, a plane that
contains the track: the fit (estimation.py) sees the
horizontal gradient only, and Eq. (26) keeps the leader at its altitude, so a maximum 50 m
above or below is circled 50 m off. Over time it can see more: the leader weaves its altitude
at omega (`VerticalWeave.gamma_rad`) and the density at every sample carries g_z times the
altitude deviation.

Who weaves (companion.control.group_gradient): the holder, alone on its circle, from its hand-off on;
the lock-in takes its samples since then and replaces its own fit's g_z. A searching or
tracking group follows its own fit (the horizontal gradient; g_z only where its followers'
altitude errors let the fit see it) and hands off on it, the found centre at about its
altitude: the holder then climbs or descends to the maximum on its circle. (A tracking group
that wove had nothing hold its altitude while g_z was unknown, and its lock-in's first windows,
over the approach and the turn onto the circle, read 9-20 standard errors off.)

The lock-in (`lockin`) fits, over the group's samples of the last `window_s`, by weighted least
squares with each sample's sensor variance, the density on nuisance columns (1, the horizontal
quadratic in dx, dy about the leader, a slow trend in time: tau, tau^2) and the weave's
reference sin(omega t), cos(omega t); the samples' altitudes on the same design. The two
reference coefficients of each are the density's and the altitude's responses at the weave
(a lock-in amplifier's demodulation, after the horizontal fit), and g_z = a.b / |b|^2 their
in-phase ratio. The samples' own altitudes enter, not the commanded weave, so the followers'
lag costs only amplitude; what is not at omega (a turn's altitude sag, a climb) does not enter
at all. Its standard error comes from the variances, inflated by chi^2 / dof where the model
misfits: for N samples of noise sigma_n over whole periods, se(g_z) = sigma_n sqrt(2 / N) / A.

Where it holds. On the holding circle the field at the samples varies with the circle's phase,
at omega_c = V / r_d and its harmonics; the horizontal quadratic removes harmonics 0-2 (linear and
quadratic in x, y on a circle), the misfit (cubic terms, of relative size (r_d / sigma)^3) is at
3 and above. A weave at omega = 3/2 omega_c over a window of two laps, 4 pi r_d / V (three weave
periods), is orthogonal to every harmonic of the circle. Off the circle (the straight approach,
the turn onto the circle) the misfit is smooth, not white, and on the paper's approach it passed
as slopes of 2-3 at 0.06 standard errors: so the lock-in reports g_z unobserved until the
window's samples all lie within reach of the leader (2 (r_d + R) + converge_tol, R the slots'
farthest offset: the group has circled a whole window, each UAV within the mission's tolerance
of its slot). The paper's world: weave period 20.9 s, window
62.8 s, so a holder knows g_z about a minute after its hand-off.

Delay. g_z is the slope at the samples' mean altitude z_bar, half a window back. A climb loop
closed on it through Eq. (26) (altitude time constant r_d / V = 5 s on the paper's circle)
would oscillate on a 30 s delay. So the estimate is carried to the leader's altitude now with
the vertical curvature of a Gaussian patch at its maximum's altitude, d^2 P / dz^2 = -2 P / sigma^2
(Eq. 23), sigma the group's patch width prior: g_z(z_q) = g_z + H_zz (z_q - z_bar). Taking the
narrowest sigma expected overstates |H_zz| and so only slows the climb.

Noise. g_z below one standard error is shrunk to 0, above it by (1 - se^2 / g_z^2) (the
positive-part James-Stein factor): noise alone then climbs the leader by less than one
standard error of the maximum's altitude, and a clear slope passes almost unchanged.

The weave's amplitude and command (`VerticalWeave.derive`):
- Amplitude. The maximum's altitude from the slope, z_m = z_bar + g_z sigma^2 / 2 P, has the
  standard error e = (sigma^2 / 2 P) sigma_n sqrt(2 / N) / A. The weave is the smallest A for
  which e = converge_tol / z (the mission's tolerance at its significance z: the altitude
  known as well as the maximum's position must be), N = fitted UAVs x rate x window, sigma_n
  and P at the leader's measured density, and no more than converge_tol (where P is small or
  the noise large, the altitude stays known to less than e rather than the holder weaving
  wide). A holder on the paper's 80 m circle (P = 32, sigma_n = 0.5): 3.2 m; on wide-fast's
  190 m circle at 5 % noise the cap, 5 m, where e is 6 m or more.
- Command. The leader flies the flight-path angle gamma_d of Eq. (26) plus gamma_w(t) = Gamma
  cos(omega t); Eq. (14) and (16)/(17) turn it into gamma through G(s) = k / (T_gamma s^2 + s + k),
  k = 2 V / L2, and Eq. (26) on the circle pulls the altitude back at V / r_d: h / gamma_w =
  V G / (s + V G / r_d) (`altitude_per_gamma_m`). Gamma = A / |that| at omega.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from companion.control.estimation import GradientEstimate
from companion.control.fit_settings import sweeps_plane
from companion.control.sample_window import SampleWindow

WEAVE_OVER_CIRCLE = 1.5
"""omega / omega_c: the weave's angular frequency over the holding circle's V / r_d (module doc)."""
WINDOW_LAPS = 2.0
"""The lock-in window in laps of the holding circle: three weave periods."""
_RCOND = 1e-12
"""Relative eigenvalue of the (column-normalised) normal matrix below which a combination of
coefficients counts as unobservable: a singular value 1e-6 of the largest."""


@dataclass(frozen=True)
class VerticalWeave:
    """The weave and lock-in of a group (module doc: `derive`)."""

    omega_rps: float
    """Angular frequency of the altitude weave."""
    window_s: float
    """The lock-in takes the samples no older than this."""
    altitude_per_gamma_m: float
    """|h / gamma_w| at omega: metres of altitude weave per radian of commanded weave."""
    target_se_m: float
    """The standard error of the maximum's altitude the amplitude aims at."""
    max_amplitude_m: float
    sigma_m: float
    """The patch width prior for the curvature (the narrowest expected)."""
    samples_per_uav_s: float
    """Samples per UAV and second (the control rate)."""
    reach_m: float
    """The lock-in counts once its window's samples all lie within this of the leader
    horizontally: 2 (r_d + R) + converge_tol, R the slots' farthest offset (module doc). Slots
    circling with the leader lie within 2 r_d + R of where it is (the diameter of its circle
    and a slot's offset); a UAV of a formed group flies within converge_tol of its slot (the
    mission's own test). Without that tolerance a lone holder (R = 0) had no margin at all: an
    ArduPlane SITL holder flew its r_d = 100 m circle at 102.7 m, its samples across the circle
    up to 203 m from its leader, and its lock-in stayed unobserved for the whole hold (it circled
    at its hand-off altitude, 4 m below the maximum; replayed on that flight's track with
    205 m, g_z came out at 1.1-2.7 standard errors, the true slope within them)."""

    @classmethod
    def derive(cls, speed_mps: float, holding_radius_m: float, L2_m: float, T_gamma_s: float,
               sigma_m: float, rate_hz: float, converge_tol_m: float, significance: float,
               slot_reach_m: float) -> "VerticalWeave":
        if not all(x > 0 for x in (speed_mps, holding_radius_m, L2_m, T_gamma_s, sigma_m,
                                   rate_hz, converge_tol_m, significance)):
            raise ValueError("V, r_d, L2, T_gamma, sigma, rate, converge_tol and z must be > 0")
        omega = WEAVE_OVER_CIRCLE * speed_mps / holding_radius_m
        window = WINDOW_LAPS * 2.0 * math.pi * holding_radius_m / speed_mps
        return cls(omega, window,
                   altitude_per_gamma_m(omega, speed_mps, holding_radius_m, L2_m, T_gamma_s),
                   converge_tol_m / significance, converge_tol_m, sigma_m, rate_hz,
                   2.0 * (holding_radius_m + slot_reach_m) + converge_tol_m)

    def amplitude_m(self, density: float, noise_var: float, n_uav: int) -> float:
        """A for a group of n_uav fitted UAVs at this measured density (module doc)."""
        if not (density > 0.0 and math.isfinite(density)):
            return self.max_amplitude_m
        n = n_uav * self.samples_per_uav_s * self.window_s
        a = (self.sigma_m**2 / (2.0 * density)) * math.sqrt(max(noise_var, 0.0) * 2.0 / n) \
            / self.target_se_m
        return min(a, self.max_amplitude_m)

    def gamma_rad(self, t_s: float, amplitude_m: float) -> float:
        """gamma_w(t): the flight-path angle added to Eq. (26)'s for an altitude weave of
        amplitude_m."""
        return amplitude_m / self.altitude_per_gamma_m * math.cos(self.omega_rps * t_s)


def altitude_per_gamma_m(omega_rps: float, speed_mps: float, holding_radius_m: float,
                         L2_m: float, T_gamma_s: float) -> float:
    """|h / gamma_w| at omega: V G / (s + V G / r_d), G = k / (T_gamma s^2 + s + k), k = 2 V / L2
    (module doc)."""
    s = complex(0.0, omega_rps)
    k = 2.0 * speed_mps / L2_m
    G = k / (T_gamma_s * s * s + s + k)
    return abs(speed_mps * G / (s + speed_mps * G / holding_radius_m))


def weaves(offsets_l_m: np.ndarray, min_extent_m: float) -> bool:
    """True when slots (K, 3) cannot see g_z in their own fit, so their leader weaves: flying
    along x they sweep a plane (`fit_settings.sweeps_plane`: a flat formation, a group of one
    or two, the triangle with slots 10 m above and below)."""
    return sweeps_plane(offsets_l_m, min_extent_m)


@dataclass(frozen=True)
class VerticalSlope:
    """The lock-in's dP/dz (wind axes, z down) at the samples' mean altitude."""

    g_z: float
    """Density units per m; 0 when not observed."""
    stderr: float
    """Its standard error; inf when the samples do not separate it."""
    z_mean_m: float
    """z_bar: the samples' weighted mean z, wind frame."""
    density: float
    """The fitted density at the query's horizontal position and z_bar."""
    n_samples: int
    chi2_per_dof: float = math.nan
    """chi^2 / dof of the fit under the samples' variances: 1 where the model explains them to
    the noise."""


def lockin(window: SampleWindow, query_w: np.ndarray, t_s: float, weave: VerticalWeave,
           sample_var: np.ndarray, since_s: float = -math.inf) -> VerticalSlope:
    """dP/dz from the window's samples no older than weave.window_s at t_s and taken no
    earlier than since_s (module doc); sample_var: each sample's variance (the sensor's model).
    Unobserved (stderr inf) until the samples fill the whole window within weave.reach_m of the
    query horizontally: the group has circled for a window, where the horizontal quadratic holds
    and the weave is orthogonal to what it leaves (on a straight approach, the turn onto the
    circle, the misfit is smooth and not white: over the paper's approach it passed as slopes
    of 2-3 at 0.06 standard errors)."""
    q = np.asarray(query_w, dtype=float).reshape(3)
    window_s = weave.window_s
    age = t_s - window.t_s
    keep = slice(window.n_samples - int(np.count_nonzero((age <= window_s)
                                                         & (window.t_s >= since_s))), None)
    d = window.pos_w_m[keep] - q
    r2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
    y = window.value[keep]
    n = int(y.shape[0])
    if n < 2 * _COLUMNS or float(np.max(r2)) > weave.reach_m**2 \
            or t_s - float(window.t_s[keep][0]) < (1.0 - _WINDOW_SLACK) * window_s:
        return VerticalSlope(0.0, math.inf, float(q[2]), math.nan, n)
    t = window.t_s[keep]
    w = 1.0 / np.asarray(sample_var, dtype=float)[keep]
    dx, dy = d[:, 0], d[:, 1]
    z_bar = float(np.sum(w * d[:, 2]) / np.sum(w))
    scale = max(math.sqrt(float(np.max(r2))), 1.0)
    X = np.empty((_COLUMNS, n))  # the design's columns as rows: each written and read contiguously
    X[0] = 1.0
    np.multiply(dx, 1.0 / scale, out=X[1])
    np.multiply(dy, 1.0 / scale, out=X[2])
    np.multiply(X[1], X[1], out=X[3])
    X[3] *= 0.5
    np.multiply(X[1], X[2], out=X[4])
    np.multiply(X[2], X[2], out=X[5])
    X[5] *= 0.5
    np.subtract(t, t_s - 0.5 * window_s, out=X[6])
    X[6] *= 2.0 / window_s
    np.multiply(X[6], X[6], out=X[7])
    phase = weave.omega_rps * t
    np.sin(phase, out=X[8])
    np.cos(phase, out=X[9])
    fit = _fit(X, w, y, d[:, 2])
    if fit is None:
        return VerticalSlope(0.0, math.inf, z_bar + float(q[2]), math.nan, n)
    (a, cov_a, c, ratio), b = fit
    bb = float(b @ b)
    if not bb > 0.0:
        return VerticalSlope(0.0, math.inf, z_bar + float(q[2]), c, n, ratio)
    g_z = float(a @ b) / bb
    se = math.sqrt(max(float(b @ cov_a @ b), 0.0)) / bb
    return VerticalSlope(g_z, se, z_bar + float(q[2]), c, n, ratio)


_WINDOW_SLACK = 0.02
"""The lock-in waits for a window this close to whole (the last control step's samples may
fall just short of window_s)."""
_COLUMNS = 10
"""The lock-in's design: 1, the horizontal quadratic (5), the slow trend in time (2), and the
weave's reference sin, cos (omega t)."""


def _fit(X: np.ndarray, w: np.ndarray, y: np.ndarray, z: np.ndarray):
    """Weighted least squares (w = 1 / Var(y)) of the density y and of the samples' altitude z
    on the design X (p, n; the columns as rows, each written and read contiguously), through
    the normal equations (X W X^T is p x p: an SVD of the thousands of rows cost 12 ms a tick).
    Returns ((the density's two reference coefficients, their 2 x 2 covariance, its first
    coefficient, chi^2 / dof), the altitude's two reference coefficients), or None when the
    reference columns are not separable from the others. Cov = (X W X^T)^-1 s^2,
    s^2 = max(1, chi^2 / (n - rank)): the residuals only inflate the known variances, where the
    model misfits."""
    Xw = X * w
    A = Xw @ X.T
    norm = np.sqrt(np.diag(A))
    if not np.all(norm > 0.0):
        return None
    evals, evecs = np.linalg.eigh(A / np.outer(norm, norm))
    ok = evals > _RCOND * evals[-1]
    if np.any(np.abs(evecs[-2:, ~ok]) > 1e-6):
        return None
    inv = (evecs[:, ok] / evals[ok]) @ evecs[:, ok].T / np.outer(norm, norm)
    theta = inv @ (Xw @ y)
    resid = y - theta @ X
    dof = y.shape[0] - int(np.count_nonzero(ok))
    if dof < 1:
        return None
    ratio = float(np.sum(w * resid * resid)) / dof
    b = (inv @ (Xw @ z))[-2:]
    return (theta[-2:], inv[-2:, -2:] * max(1.0, ratio), float(theta[0]), ratio), b


def shrunk(g_z: float, stderr: float) -> float:
    """g_z (1 - se^2 / g_z^2), 0 below one standard error (module doc)."""
    if not (math.isfinite(stderr) and g_z * g_z > stderr * stderr):
        return 0.0
    return g_z * (1.0 - stderr * stderr / (g_z * g_z))


def with_vertical(est: GradientEstimate, slope: VerticalSlope, query_z_m: float,
                  sigma_m: float, found_z_m: float = math.nan,
                  found_se_m: float = math.inf) -> GradientEstimate:
    """The horizontal estimate with the lock-in's g_z carried to the query's altitude (module
    doc) and its standard error; unchanged when the slope is not observed or the horizontal
    gradient is unknown.

    found_z_m, found_se_m: the held patch's centre altitude and its standard error, where the
    group that found it observed g_z (mission.FoundPatch.altitude_se_m; inf: not observed, and
    then the lock-in alone, as above). A stacked formation measures that altitude, but its
    holder is the last slot, which flies its slot's altitude offset below or above it (28.6 m
    on a six-UAV stacked world of the sweep: the holder circled 15.7 m below its maximum on
    average over the rest of the run, its lock-in unobserved for the first window and its
    first windows' slopes at 2 standard errors). That altitude is a second estimate of g_z at
    the query, independent of the lock-in's: the Gaussian patch's slope (Eq. 23) at the query,
    g_p = -(2 P / sigma^2) (z_q - z_c), standard error (2 P / sigma^2) se(z_c), P the fitted
    density at the query. The two are combined by their variances (the lock-in's carried to z_q
    as above), and the sum shrunk as the lock-in's alone (`shrunk`): before the lock-in has a
    window the holder climbs or descends to the found altitude on Eq. (26), and after it the
    lock-in takes over as its standard error falls below that of the found altitude."""
    if not np.all(np.isfinite(est.stderr_w[:2])):
        return est
    density = est.density if math.isfinite(est.density) and est.density > 0.0 else 0.0
    curvature = 2.0 * density / sigma_m**2
    prior = math.isfinite(found_se_m) and math.isfinite(found_z_m) and curvature * found_se_m > 0.0
    if not math.isfinite(slope.stderr):
        if not prior:
            return est
        g_z, se = -curvature * (query_z_m - found_z_m), curvature * found_se_m
        return replace(est, grad_w=np.array([est.grad_w[0], est.grad_w[1], shrunk(g_z, se)]),
                       stderr_w=np.array([est.stderr_w[0], est.stderr_w[1], se]))
    density = slope.density if slope.density > 0.0 else 0.0
    if not prior:
        g_z = shrunk(slope.g_z, slope.stderr) - 2.0 * density / sigma_m**2 * (query_z_m - slope.z_mean_m)
        stderr_z = slope.stderr
    else:
        g_l = slope.g_z - 2.0 * density / sigma_m**2 * (query_z_m - slope.z_mean_m)
        w_l, w_p = slope.stderr**-2, (curvature * found_se_m) ** -2
        stderr_z = (w_l + w_p) ** -0.5
        g_z = shrunk((w_l * g_l - w_p * curvature * (query_z_m - found_z_m)) / (w_l + w_p), stderr_z)
    grad = np.array([est.grad_w[0], est.grad_w[1], g_z])
    stderr = np.array([est.stderr_w[0], est.stderr_w[1], stderr_z])
    return replace(est, grad_w=grad, stderr_w=stderr)
