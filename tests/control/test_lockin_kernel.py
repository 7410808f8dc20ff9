"""The lock-in's compiled fit (weave._lockin) computes what its numpy code computed before it
(the code of 5a24c31, kept below as the reference): the same samples and, to 1e-9 of their size
(the slope to 1e-9 of its standard error), the same slope, standard error, altitude, density
and chi^2 per degree of freedom. Not bit for bit: the normal matrix's sums run in another order
than OpenBLAS's and its eigensolver is Jacobi's, not LAPACK's."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control import weave
from tests.control.test_weave import NOISE, R_D, WEAVE, circling_triangle, quadratic, window_of

# --------------------------------------------------------------------------- the reference


def _old_lockin(window, query_w: np.ndarray, t_s: float, weave_,
           sample_var: np.ndarray, since_s: float = -math.inf):
    q = np.asarray(query_w, dtype=float).reshape(3)
    window_s = weave_.window_s
    age = t_s - window.t_s
    keep = slice(window.n_samples - int(np.count_nonzero((age <= window_s)
                                                         & (window.t_s >= since_s))), None)
    d = window.pos_w_m[keep] - q
    r2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
    y = window.value[keep]
    n = int(y.shape[0])
    if n < 2 * weave._COLUMNS or float(np.max(r2)) > weave_.reach_m**2 \
            or t_s - float(window.t_s[keep][0]) < (1.0 - weave._WINDOW_SLACK) * window_s:
        return weave.VerticalSlope(0.0, math.inf, float(q[2]), math.nan, n)
    t = window.t_s[keep]
    w = 1.0 / np.asarray(sample_var, dtype=float)[keep]
    dx, dy = d[:, 0], d[:, 1]
    z_bar = float(np.sum(w * d[:, 2]) / np.sum(w))
    scale = max(math.sqrt(float(np.max(r2))), 1.0)
    X = np.empty((weave._COLUMNS, n))  # the design's columns as rows: each written and read contiguously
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
    phase = weave_.omega_rps * t
    np.sin(phase, out=X[8])
    np.cos(phase, out=X[9])
    fit = _old_fit(X, w, y, d[:, 2])
    if fit is None:
        return weave.VerticalSlope(0.0, math.inf, z_bar + float(q[2]), math.nan, n)
    (a, cov_a, c, ratio), b = fit
    bb = float(b @ b)
    if not bb > 0.0:
        return weave.VerticalSlope(0.0, math.inf, z_bar + float(q[2]), c, n, ratio)
    g_z = float(a @ b) / bb
    se = math.sqrt(max(float(b @ cov_a @ b), 0.0)) / bb
    return weave.VerticalSlope(g_z, se, z_bar + float(q[2]), c, n, ratio)


def _old_fit(X: np.ndarray, w: np.ndarray, y: np.ndarray, z: np.ndarray):
    Xw = X * w
    A = Xw @ X.T
    norm = np.sqrt(np.diag(A))
    if not np.all(norm > 0.0):
        return None
    evals, evecs = np.linalg.eigh(A / np.outer(norm, norm))
    ok = evals > weave._RCOND * evals[-1]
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


# --------------------------------------------------------------------------- the test


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), amplitude_m=st.floats(0.3, 5.0),
       laps=st.floats(0.5, 1.5), since_s=st.one_of(st.just(-math.inf), st.floats(0.0, 30.0)),
       offset_m=st.floats(0.0, 20.0))
def test_the_compiled_lockin_is_the_numpy_lockin(seed, amplitude_m, laps, since_s, offset_m):
    # Given the circling, weaving triangle's samples of a quadratic field with noise and
    # varying variances, over a window shorter or longer than the lock-in's, some since a time
    # (a weave of some amplitude: without one the altitude's reference coefficients are
    # rounding and both slopes noise over noise, 1e13 standard errors wide)
    rng = np.random.default_rng(seed)
    t, pos, _ = circling_triangle(amplitude_m, WEAVE.omega_rps, WEAVE.window_s * laps)
    centre = np.array([R_D, 0.0, -100.0]) + rng.normal(size=3) * offset_m
    value = quadratic(pos, centre) + rng.normal(0.0, NOISE, t.size)
    var = rng.uniform(0.5, 2.0, t.size) * NOISE**2
    window = window_of(t, pos, value)
    # When both take the slope at the centre
    got = weave.lockin(window, centre, float(t[-1]), WEAVE, var, since_s)
    old = _old_lockin(window, centre, float(t[-1]), WEAVE, var, since_s)
    # Then the same samples, and the same slope and statistics to 1e-9 of their size
    assert got.n_samples == old.n_samples
    assert math.isinf(got.stderr) == math.isinf(old.stderr)
    if math.isfinite(old.stderr):
        assert abs(got.g_z - old.g_z) <= 1e-9 * old.stderr
        assert math.isclose(got.stderr, old.stderr, rel_tol=1e-9)
    else:
        assert got.g_z == old.g_z == 0.0
    for a, b in ((got.z_mean_m, old.z_mean_m), (got.density, old.density),
                 (got.chi2_per_dof, old.chi2_per_dof)):
        assert math.isnan(a) == math.isnan(b)
        if not math.isnan(b):
            assert math.isclose(a, b, rel_tol=1e-9)
