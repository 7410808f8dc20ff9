"""The compiled fits (companion/control/fit_kernels.py) compute what estimation.py's numpy fits
computed before them (the code of 5a24c31, kept below as the reference): the weighted least
squares, the local frame, the 3-D estimate from the fit and the whole free quadratic fit agree to 1e-9 relative (they agree to
rounding: the SVD is Householder + Jacobi in the kernel, LAPACK's in numpy), with the same
rank, the same spanned axes and the same samples."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.control import estimation, sample_window

REL = 1e-9

# --------------------------------------------------------------------------- the reference
# estimation.py's numpy code before the kernels (5a24c31), unchanged


def _old_quadratic_design(u):
    k = u.shape[1]
    iu = np.array([i for i, _ in estimation._QUAD_PAIRS[k]])
    ju = np.array([j for _, j in estimation._QUAD_PAIRS[k]])
    Phi = np.empty((u.shape[0], 1 + k + iu.shape[0]))
    Phi[:, 0] = 1.0
    Phi[:, 1:1 + k] = u
    np.multiply(u[:, iu] * u[:, ju], np.where(iu == ju, 0.5, 1.0), out=Phi[:, 1 + k:])
    return Phi


def _old_weighted_fit(Phi, y, w, var_scale, rcond, known_variance):
    sw = np.sqrt(w)
    M = Phi * sw[:, None]
    U, s, Vt = np.linalg.svd(M, full_matrices=False)
    ok = s > rcond * s[0]
    U, s, Vt, Vt_null = U[:, ok], s[ok], Vt[ok], Vt[~ok]
    theta = Vt.T @ ((U.T @ (sw * y)) / s)
    resid = y - Phi @ theta
    d = w * var_scale
    leverage = np.einsum("ij,ij->i", U, U)
    dof = float(np.sum(d * (1.0 - leverage)))
    chi2 = float(np.sum(w * resid**2))
    if known_variance:
        s2 = max(1.0, chi2 / dof) if dof > 1e-9 else 1.0
    else:
        s2 = chi2 / dof if dof > 1e-9 else math.inf
    Minv = Vt.T / s
    cov = Minv @ ((U * d[:, None]).T @ U) @ Minv.T
    return theta, (cov * s2 if math.isfinite(s2) else np.full_like(cov, math.inf)), Vt_null


def _old_local_frame(d, w, min_extent_m):
    wn = w / w.sum()
    centred = d - wn @ d
    evals, evecs = np.linalg.eigh((centred * wn[:, None]).T @ centred)
    return evecs[:, np.sqrt(np.maximum(evals, 0.0)) >= min_extent_m]


def _old_estimate(grad_k, cov_k, E, g_null, n, density) -> estimation.GradientEstimate:
    if not np.isfinite(cov_k).all():
        return estimation._unknown(n, density)
    if g_null.size:
        _, sn, Vn = np.linalg.svd(g_null, full_matrices=True)
        Q = Vn[int(np.sum(sn > 1e-6)):]
        if Q.shape[0] == 0:
            return estimation._unknown(n, density)
        b, C, B = Q @ grad_k, Q @ cov_k @ Q.T, E @ Q.T
    else:  # Q = I: every direction of k-space observed
        b, C, B = grad_k, cov_k, E
    if B.shape[1] == 3:
        g, cov = B @ b, B @ C @ B.T
        return estimation.GradientEstimate(g, np.sqrt(np.maximum(np.diag(cov), 0.0)), n, True, density)
    g_h, se_h = _old_horizontal(b.tolist(), C.tolist(), B[:2].tolist())
    return estimation.GradientEstimate(np.array([g_h[0], g_h[1], 0.0]),
                            np.array([se_h[0], se_h[1], math.inf]), n, False, density)


def _old_horizontal(b: list[float], C: list[list[float]], Bh: list[list[float]]):
    q = len(b)
    g00 = sum(x * x for x in Bh[0])
    g01 = sum(x * y for x, y in zip(Bh[0], Bh[1]))
    g11 = sum(y * y for y in Bh[1])
    mid, half = 0.5 * (g00 + g11), math.hypot(0.5 * (g00 - g11), g01)
    theta = 0.5 * math.atan2(2.0 * g01, g00 - g11)
    c, s = math.cos(theta), math.sin(theta)
    eig = ((mid + half, (c, s)), (mid - half, (-s, c)))  # largest first
    fixed = [(lam, v) for lam, v in eig if math.sqrt(max(lam, 0.0)) >= estimation.HORIZONTAL_MIN_GAIN]
    if len(fixed) == 2:
        det = g00 * g11 - g01 * g01
        inv = ((g11 / det, -g01 / det), (-g01 / det, g00 / det))
    else:
        inv = tuple(tuple(sum(v[i] * v[j] / lam for lam, v in fixed) for j in range(2))
                    for i in range(2))
    P = [[inv[i][0] * Bh[0][m] + inv[i][1] * Bh[1][m] for m in range(q)] for i in range(2)]
    g_h = [sum(P[i][m] * b[m] for m in range(q)) for i in range(2)]
    var_h = [sum(P[i][m] * C[m][l] * P[i][l] for m in range(q) for l in range(q))
             for i in range(2)]
    se_h = [math.sqrt(max(v, 0.0)) for v in var_h]
    for _, v in eig[len(fixed):]:  # a direction the solve does not reach: its components unknown
        se_h = [math.inf if abs(v[i]) > 1e-6 else se_h[i] for i in range(2)]
    return g_h, se_h


def _old_estimate_gradient(window, query_w, t_s, max_age_s, bandwidth_m, min_extent_m, rcond,
                           sample_var):
    q = np.asarray(query_w, dtype=float).reshape(3)
    keep = window.recent(t_s, max_age_s)
    d = window.pos_w_m[keep] - q
    w = np.exp(-0.5 * np.einsum("ij,ij->i", d, d) / bandwidth_m**2)
    var = None if sample_var is None else np.asarray(sample_var, dtype=float)[keep]
    y = window.value[keep]
    if d.shape[0] == 0 or not np.sum(w) > 0.0:
        return estimation._unknown(int(y.shape[0]))
    E = _old_local_frame(d, w, min_extent_m)
    if E.shape[1] == 0:
        return estimation._unknown(int(y.shape[0]))
    k = E.shape[1]
    if k == 3:
        E = np.eye(3)
    u = (d @ E) / bandwidth_m
    known = var is not None
    theta, cov, Vt_null = _old_weighted_fit(_old_quadratic_design(u), y,
                                            w / var if known else w,
                                            var if known else np.ones_like(y), rcond, known)
    g = slice(1, 1 + k)
    return _old_estimate(theta[g] / bandwidth_m, cov[g, g] / bandwidth_m**2, E,
                         Vt_null[:, g], int(y.shape[0]), float(theta[0]))


# --------------------------------------------------------------------------- the worlds


def _samples(seed: int, n_uav: int, n_ticks: int, spread: str):
    """A window of a formation's samples at 25 Hz over a Gaussian patch with noise: level
    (flat), a few metres of altitude (thin) or tens (stacked)."""
    rng = np.random.default_rng(seed)
    t = np.repeat(np.arange(n_ticks) * 0.04, n_uav)
    centre = rng.normal(size=3) * 100.0
    heading = rng.uniform(0, 2 * np.pi)
    track = np.outer(np.repeat(np.arange(n_ticks) * 0.04, n_uav), 22.0 * np.array(
        [np.cos(heading), np.sin(heading), 0.0]))
    slots = rng.normal(size=(n_uav, 3)) * np.array([25.0, 25.0, {"flat": 0.0, "thin": 2.0,
                                                                  "stacked": 20.0}[spread]])
    pos = centre + track + np.tile(slots, (n_ticks, 1)) + rng.normal(size=(t.size, 3)) * 0.3
    peak = centre + rng.normal(size=3) * 150.0
    value = 100.0 * np.exp(-np.sum((pos - peak) ** 2, axis=1) / (2 * 160.0**2))
    value = value + rng.normal(size=t.size) * rng.uniform(0.1, 3.0)
    var = rng.uniform(0.5, 3.0, t.size)
    query = pos[-n_uav:].mean(axis=0) + rng.normal(size=3) * 5.0
    return sample_window.SampleWindow(t, pos, value, np.tile(np.arange(n_uav), n_ticks), 20.0,
                                   10**6), var, query


def _close(a: np.ndarray, b: np.ndarray) -> None:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    assert (np.isfinite(a) == np.isfinite(b)).all()
    f = np.isfinite(a)
    scale = np.max(np.abs(a[f])) if f.any() else 0.0
    np.testing.assert_allclose(a[f], b[f], rtol=REL, atol=REL * scale)


# --------------------------------------------------------------------------- the tests


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_uav=st.integers(3, 10), n_ticks=st.integers(3, 250),
       spread=st.sampled_from(["flat", "thin", "stacked"]), known=st.booleans(),
       age_s=st.floats(0.5, 12.0), bandwidth_m=st.floats(20.0, 200.0))
def test_the_compiled_quadratic_fit_is_the_numpy_fit(seed, n_uav, n_ticks, spread, known, age_s,
                                                     bandwidth_m):
    # Given a formation's window of noisy samples over a patch, with or without their variances
    window, var, query = _samples(seed, n_uav, n_ticks, spread)
    sample_var = var if known else None
    # When the gradient at the leader is fitted by the kernel and by the numpy code it replaced
    got = estimation.estimate_gradient(window, query, float(window.t_s[-1]), max_age_s=age_s,
                                       bandwidth_m=bandwidth_m, sample_var=sample_var)
    old = _old_estimate_gradient(window, query, float(window.t_s[-1]), age_s, bandwidth_m,
                                 estimation.DEFAULT_MIN_EXTENT_M, estimation.DEFAULT_RCOND,
                                 sample_var)
    # Then the same samples, the same observability and the same gradient, standard errors and
    # density to 1e-9 of their size
    assert (got.n_samples, got.vertical_observable) == (old.n_samples, old.vertical_observable)
    _close(got.grad_w, old.grad_w)
    _close(got.stderr_w, old.stderr_w)
    _close([got.density], [old.density])


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 400), p=st.integers(1, 8),
       rank_cut=st.booleans(), known=st.booleans())
def test_the_compiled_weighted_fit_is_the_numpy_fit(seed, n, p, rank_cut, known):
    # Given a design of p columns (one made a combination of two others where rank_cut: the fit
    # must find the combination it cannot separate), weights and variances
    rng = np.random.default_rng(seed)
    Phi = rng.normal(size=(n, p))
    if rank_cut and p >= 3:
        Phi[:, -1] = 0.5 * Phi[:, 0] - 2.0 * Phi[:, 1]
    y, w, var = rng.normal(size=n), rng.uniform(0.01, 1.0, n), rng.uniform(0.5, 2.0, n)
    # When both fit it
    theta, cov, null = estimation._weighted_fit(Phi, y, w, var, estimation.DEFAULT_RCOND, known)
    theta0, cov0, null0 = _old_weighted_fit(Phi, y, w, var, estimation.DEFAULT_RCOND, known)
    # Then the same coefficients and covariance to 1e-9 of their size, and the same
    # unobservable combinations (the same subspace: singular vectors have no fixed sign)
    _close(theta, theta0)
    _close(cov, cov0)
    assert null.shape == null0.shape
    if null.size:
        np.testing.assert_allclose(null.T @ null, null0.T @ null0, rtol=0.0, atol=1e-9)


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 300),
       extent=st.tuples(st.floats(0.0, 50.0), st.floats(0.0, 50.0), st.floats(0.0, 50.0)))
def test_the_compiled_local_frame_spans_the_numpy_frame(seed, n, extent):
    # Given samples spread by up to 50 m along three random axes
    rng = np.random.default_rng(seed)
    axes = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    d = (rng.normal(size=(n, 3)) * np.array(extent)) @ axes.T
    w = rng.uniform(0.01, 1.0, n)
    # When their principal axes spread by min_extent_m or more are found by both
    got = estimation._local_frame(d, w, estimation.DEFAULT_MIN_EXTENT_M)
    old = _old_local_frame(d, w, estimation.DEFAULT_MIN_EXTENT_M)
    # Then the same number of axes spanning the same directions
    assert got.shape == old.shape
    np.testing.assert_allclose(got @ got.T, old @ old.T, rtol=0.0, atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 3), m=st.integers(0, 3),
       world_axes=st.booleans(), flat=st.booleans())
def test_the_compiled_3d_estimate_is_the_numpy_one(seed, k, m, world_axes, flat):
    # Given a fit's gradient along k spanned axes (world axes, or random ones, level where flat),
    # its covariance and m combinations the fit cannot separate
    rng = np.random.default_rng(seed)
    if world_axes:
        E = np.eye(3)[:, :k]
    else:
        a = rng.uniform(-np.pi, np.pi)
        axes = (np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])
                if flat else np.linalg.qr(rng.normal(size=(3, 3)))[0])
        E = axes[:, :k]
    grad_k = rng.normal(size=k) * 10.0 ** rng.uniform(-3, 1)
    L = rng.normal(size=(k, k))
    cov_k = L @ L.T * 10.0 ** rng.uniform(-6, 0)
    g_null = rng.normal(size=(m, k))
    # When the 3-D estimate is taken by both
    got = estimation._estimate(grad_k, cov_k, E, g_null, 100, 1.5)
    old = _old_estimate(grad_k, cov_k, E, g_null, 100, 1.5)
    # Then the same observability, gradient and standard errors
    assert got.vertical_observable == old.vertical_observable
    _close(got.grad_w, old.grad_w)
    _close(got.stderr_w, old.stderr_w)


def _old_add_samples(window, t_s, pos, val, ids):
    t = np.concatenate([window.t_s, np.full(pos.shape[0], float(t_s))])
    first = max(int(np.searchsorted(t, t_s - window.max_age_s)), t.shape[0] - window.capacity)
    return sample_window.SampleWindow(t[first:], np.concatenate([window.pos_w_m, pos])[first:],
                                   np.concatenate([window.value, val])[first:],
                                   np.concatenate([window.uav_id, ids])[first:],
                                   window.max_age_s, window.capacity)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), capacity=st.integers(1, 400),
       max_age_s=st.floats(0.05, 5.0), branch_every=st.integers(2, 40))
def test_windows_in_a_shared_store_hold_what_copied_windows_held(seed, capacity, max_age_s,
                                                                  branch_every):
    # Given a window fed a few samples a tick at 25 Hz, and now and then fed again from an older
    # window than its newest (a branch: the store must not change what any window holds)
    rng = np.random.default_rng(seed)
    window = old = sample_window.empty_window(max_age_s, capacity)
    kept = []
    for tick in range(300):
        n = int(rng.integers(0, 6))
        pos, val = rng.normal(size=(n, 3)), rng.normal(size=n)
        ids = rng.integers(1, 10, n)
        if tick % branch_every == 0 and kept:
            window, old = kept[int(rng.integers(len(kept)))]
        # When both the store's add and the copying add append the same samples
        window = sample_window.add_samples(window, tick * 0.04, pos, val, ids)
        old = _old_add_samples(old, tick * 0.04, pos, val, ids)
        kept.append((window, old))
    # Then every window ever made holds, bit for bit, what the copying add made
    for w, o in kept:
        for a, b in ((w.t_s, o.t_s), (w.pos_w_m, o.pos_w_m), (w.value, o.value),
                     (w.uav_id, o.uav_id)):
            assert a.shape == b.shape and np.array_equal(a, b)
