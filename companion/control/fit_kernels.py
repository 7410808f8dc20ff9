"""The measured gradient's weighted least squares, compiled (cloudtrack.jit): one kernel call per
fit where estimation.py made some thirty numpy calls (their overhead was most of a fit's cost).

- `wls`: min sum w (y - Phi theta)^2 with the rank cut of an SVD, theta, its covariance and the
  null directions, as estimation's weighted fit defines them. The SVD is taken as M = Q R
  (Householder) and R = U_R S V^T (one-sided Jacobi), U = M V S^-1 never formed beyond the
  rows the leverage and the covariance sum over; LAPACK's divide and conquer is not available
  in a kernel (numba's np.linalg needs SciPy), so the result equals numpy's to rounding (about
  1e-13 relative on the fits' matrices, tests/control/test_fit_kernels.py), not bit for bit.
- `quadratic_fit`: estimate_gradient's front half in one call: the recent samples, their
  locality weights, the principal axes of their weighted scatter (3 x 3 Jacobi eigensolver),
  the quadratic design in those axes and `wls`.

No I/O, no clock.
"""

from __future__ import annotations

import math

import numpy as np

from cloudtrack.jit import njit
from companion.control.linalg_kernels import dot, eigh, svd_columns

MAX_COLUMNS = 8
"""The widest design: 1 + 3 + 4 columns of the 3-D quadratic (estimation._QUAD_PAIRS)."""



@njit("i8(f8[:, :], f8[:], f8[:], f8[:], f8, b1, f8[::1], f8[:, ::1], f8[:, ::1])")
def wls(Phi, y, w, var_scale, rcond, known_variance, theta, cov, null):  # pragma: no cover
    """estimation's weighted fit: theta (p,), cov (p, p) (inf where s^2 cannot be told) and the
    null rows of V^T (the coefficient combinations the data cannot separate) into null's first
    rows; returns their number. Var(y_i) = s^2 var_scale_i, s^2 = max(1, chi^2 / dof) when
    known_variance (var_scale the samples' variance), else chi^2 / dof."""
    K, p = Phi.shape
    A = np.empty((p, K))  # Householder QR of M = sqrt(w) Phi, as A = M^T: R into R's upper
    for i in range(K):  # triangle
        sw = math.sqrt(w[i])
        for c in range(p):
            A[c, i] = Phi[i, c] * sw
    R = np.zeros((p, p))
    for j in range(min(p, K)):
        norm = math.sqrt(dot(A[j], A[j], j, K))
        if norm == 0.0:
            for c in range(j + 1, p):
                R[j, c] = A[c, j]
            continue
        x0 = A[j, j]
        alpha = -norm if x0 >= 0.0 else norm
        A[j, j] = x0 - alpha  # v = x - alpha e_1, |v|^2 = 2 norm (norm + |x_0|)
        vv = 2.0 * norm * (norm + abs(x0))
        R[j, j] = alpha
        for c in range(j + 1, p):
            f = 2.0 * dot(A[j], A[c], j, K) / vv
            for i in range(j, K):
                A[c, i] -= f * A[j, i]
            R[j, c] = A[c, j]
    V = np.empty((p, p))
    svd_columns(R, V)
    s = np.empty(p)
    for j in range(p):
        acc = 0.0
        for r in range(p):
            acc += R[r, j] * R[r, j]
        s[j] = math.sqrt(acc)
    order = np.argsort(-s, kind="mergesort")  # largest first, as numpy's SVD
    s0 = s[order[0]]
    ok = np.empty(p, dtype=np.int64)
    r_ok = 0
    n_null = 0
    for jj in range(min(K, p)):  # numpy's thin SVD has min(K, p) singular values: with fewer
        j = order[jj]  # samples than columns, the p - K directions past them are not reported
        if s[j] > rcond * s0:
            ok[r_ok] = j
            r_ok += 1
        else:
            for c in range(p):
                null[n_null, c] = V[c, j]
            n_null += 1
    Vs = np.empty((p, r_ok))  # the kept columns of V / s
    for jj in range(r_ok):
        for c in range(p):
            Vs[c, jj] = V[c, ok[jj]] / s[ok[jj]]
    # U = M V / s row by row (not kept): U^T sqrt(w) y, the leverages' sum and U^T D U
    Uty = np.zeros(r_ok)
    UDU = np.zeros((r_ok, r_ok))
    Ui = np.empty(r_ok)
    dof = 0.0
    for i in range(K):
        sw = math.sqrt(w[i])
        for a in range(r_ok):  # the row's r_ok sums side by side (each alone waits on its adds)
            Ui[a] = 0.0
        for c in range(p):
            m = Phi[i, c] * sw
            for a in range(r_ok):
                Ui[a] += m * Vs[c, a]
        swy = sw * y[i]
        d = w[i] * var_scale[i]
        lev = 0.0
        for a in range(r_ok):
            ua = Ui[a]
            Uty[a] += ua * swy
            lev += ua * ua
            dua = d * ua
            for b in range(a, r_ok):
                UDU[a, b] += dua * Ui[b]
        dof += d * (1.0 - lev)
    for c in range(p):
        acc = 0.0
        for a in range(r_ok):
            acc += Vs[c, a] * Uty[a]
        theta[c] = acc
    chi2 = 0.0
    for i in range(K):
        fit = 0.0
        for c in range(p):
            fit += Phi[i, c] * theta[c]
        r = y[i] - fit
        chi2 += w[i] * (r * r)
    if known_variance:
        s2 = max(1.0, chi2 / dof) if dof > 1e-9 else 1.0
    else:
        s2 = chi2 / dof if dof > 1e-9 else math.inf
    for a in range(r_ok):
        for b in range(a):
            UDU[a, b] = UDU[b, a]
    finite = math.isfinite(s2)
    for c1 in range(p):
        for c2 in range(p):
            acc = 0.0
            for a in range(r_ok):
                va = Vs[c1, a]
                for b in range(r_ok):
                    acc += va * UDU[a, b] * Vs[c2, b]
            cov[c1, c2] = acc * s2 if finite else math.inf
    return n_null


@njit("i8(f8[:, :], f8[:], f8, f8[:, ::1])")
def local_frame(d, w, min_extent_m, E):  # pragma: no cover (compiled)
    """The principal axes of the weighted scatter of d (n, 3) spread by min_extent_m or more
    into E's first k columns (ascending spread, as numpy's eigh orders them); returns k."""
    n = d.shape[0]
    wsum = 0.0
    for i in range(n):
        wsum += w[i]
    mean = np.zeros(3)
    for i in range(n):
        for a in range(3):
            mean[a] += (w[i] / wsum) * d[i, a]
    C = np.zeros((3, 3))
    for i in range(n):
        wn = w[i] / wsum
        for a in range(3):
            ca = d[i, a] - mean[a]
            for b in range(a, 3):
                C[a, b] += ca * wn * (d[i, b] - mean[b])
    C[1, 0], C[2, 0], C[2, 1] = C[0, 1], C[0, 2], C[1, 2]
    evals = np.empty(3)
    evecs = np.empty((3, 3))
    eigh(C, evals, evecs)
    k = 0
    for a in range(3):
        if math.sqrt(max(evals[a], 0.0)) >= min_extent_m:
            for r in range(3):
                E[r, k] = evecs[r, a]
            k += 1
    return k



@njit("i8(f8[::1], f8, f8)")
def recent_count(t, t_s, max_age_s):  # pragma: no cover (compiled)
    """How many of the samples taken at times t (non-decreasing) are no older than max_age_s at
    t_s: its last ones (t_s - t is non-increasing along t, rounding included), counted from
    the newest until the first older one."""
    n = 0
    for i in range(t.shape[0] - 1, -1, -1):
        if not (t_s - t[i]) <= max_age_s:
            break
        n += 1
    return n


@njit("Tuple((f8[::1], f8[:, ::1], f8[::1], i8[::1]))(f8[::1], f8[:, ::1], f8[::1], i8[::1], "
      "i8, i8[::1])")
def members_samples(t, pos, value, uav_id, start, ids):  # pragma: no cover (compiled)
    """The samples from start on taken by the UAVs ids (ids >= 0), in order: their times,
    positions, values and UAV ids (one pass, where indexing by a mask copied each array twice)."""
    K = t.shape[0]
    top = 0
    for u in ids:
        top = max(top, u)
    member = np.zeros(top + 1, dtype=np.bool_)
    for u in ids:
        member[u] = True
    room = K - start
    t_o, pos_o, val_o, id_o = (np.empty(room), np.empty((room, 3)), np.empty(room),
                               np.empty(room, np.int64))
    n = 0
    for i in range(start, K):
        u = uav_id[i]
        if 0 <= u <= top and member[u]:
            t_o[n] = t[i]
            pos_o[n, 0], pos_o[n, 1], pos_o[n, 2] = pos[i, 0], pos[i, 1], pos[i, 2]
            val_o[n] = value[i]
            id_o[n] = u
            n += 1
    return t_o[:n], pos_o[:n], val_o[:n], id_o[:n]


@njit("void(f8[::1], f8[:, ::1], f8, f8, f8[::1])")
def _plane_coordinates(d, E, det, bandwidth_m, row):  # pragma: no cover (compiled)
    """row[1:3] = u / bandwidth_m, u the coordinates along E's two columns of the point of
    their plane straight above or below the offset d: E_h u = d_h (E_h = E's horizontal rows,
    det its determinant), so that u . (E_h^T g_h) = g_h . d_h (estimation.py: a tilted
    formation)."""
    row[1] = (E[1, 1] * d[0] - E[0, 1] * d[1]) / (det * bandwidth_m)
    row[2] = (E[0, 0] * d[1] - E[1, 0] * d[0]) / (det * bandwidth_m)


@njit("void(f8[::1], f8[:, ::1], f8[::1], f8[::1], b1, f8, f8, f8[::1], f8, f8, f8, f8[::1], "
      "f8, f8[:, ::1], f8[::1], f8[:, ::1], f8[:, ::1], i8[::1])")
def quadratic_fit(t, pos, value, var, known, t_s, max_age_s, q, bandwidth_m, min_extent_m,
                  rcond, tie, vertical_min_gain, E, theta, cov, null,
                  info):  # pragma: no cover (compiled)
    """estimate_gradient's fit of the window's samples no older than max_age_s at t_s (the
    last ones: the window is oldest first): E (3, k) the spanned axes (world axes when all
    three are, or with `tie` a horizontal unit vector v: E = [v x z, v, z], and the vertical
    curvature the same as v's: estimation._QUAD_PAIRS's tied model, on all three axes), theta,
    cov and the null rows of the design's coefficients; info = (k, null rows, samples), k = 0
    where the samples carry no direction. tie = 0: no tie. vertical_min_gain: in two axes, a
    sample's coordinates are those of its offset carried along the vertical onto their plane
    (`_plane_coordinates`) where the plane's normal is within acos(vertical_min_gain) of the
    vertical, else of its orthogonal projection (inf: always the latter)."""
    n = recent_count(t, t_s, max_age_s)
    start = t.shape[0] - n
    info[0], info[1], info[2] = 0, 0, n
    if n == 0:
        return
    d = np.empty((n, 3))
    w = np.empty(n)
    inv_b2 = 1.0 / (bandwidth_m * bandwidth_m)
    wsum = 0.0
    for i in range(n):
        r2 = 0.0
        for a in range(3):
            d[i, a] = pos[start + i, a] - q[a]
            r2 += d[i, a] * d[i, a]
        w[i] = math.exp(-0.5 * r2 * inv_b2)
        wsum += w[i]
    if not wsum > 0.0:
        return
    k = local_frame(d, w, min_extent_m, E)
    if k == 0:
        return
    if k == 2 and tie[0] * tie[0] + tie[1] * tie[1] > 0.0:
        k = 3  # slots that span three dimensions (estimation's tied model): all three axes
    tied = k == 3 and tie[0] * tie[0] + tie[1] * tie[1] > 0.0
    if k == 3:
        for r in range(3):
            for c in range(3):
                E[r, c] = 1.0 if r == c else 0.0
        if tied:
            E[0, 0], E[1, 0], E[0, 1], E[1, 1] = tie[1], -tie[0], tie[0], tie[1]
    n_pairs = 1 if k == 1 else (3 if k == 2 or tied else 4)
    p = 1 + k + n_pairs
    Phi = np.empty((n, p))
    y = np.empty(n)
    wf = np.empty(n)
    vs = np.empty(n)
    det = E[0, 0] * E[1, 1] - E[0, 1] * E[1, 0]  # the plane normal's z (E's columns orthonormal)
    vertical = k == 2 and abs(det) >= vertical_min_gain
    for i in range(n):
        Phi[i, 0] = 1.0
        if vertical:
            _plane_coordinates(d[i], E, det, bandwidth_m, Phi[i])
        else:
            for c in range(k):
                Phi[i, 1 + c] = ((d[i, 0] * E[0, c] + d[i, 1] * E[1, c] + d[i, 2] * E[2, c])
                                 / bandwidth_m)
        # _QUAD_PAIRS: (0, 0); (0, 0), (0, 1), (1, 1); (0, 0), (0, 1), (1, 1), (2, 2);
        # tied: (0, 0), (0, 1), (1, 1) + (2, 2)
        u0 = Phi[i, 1]
        Phi[i, 1 + k] = u0 * u0 * 0.5
        if k >= 2:
            u1 = Phi[i, 2]
            Phi[i, 2 + k] = u0 * u1
            Phi[i, 3 + k] = u1 * u1 * 0.5
        if tied:
            Phi[i, 3 + k] += Phi[i, 3] * Phi[i, 3] * 0.5
        elif k == 3:
            u2 = Phi[i, 3]
            Phi[i, 4 + k] = u2 * u2 * 0.5
        y[i] = value[start + i]
        if known:
            wf[i] = w[i] / var[start + i]
            vs[i] = var[start + i]
        else:
            wf[i] = w[i]
            vs[i] = 1.0
    n_null = wls(Phi, y, wf, vs, rcond, known, theta, cov, null)
    info[0], info[1] = k, n_null


@njit("void(f8[::1], f8[:, ::1], f8[:, ::1], f8, f8[::1], f8[::1])")
def horizontal(b, C, Bh, min_gain, g_h, se_h):  # pragma: no cover (compiled)
    """estimation's g_z = 0 solve: g_h from B_h^T g_h = b and its standard errors se_h, q <= 2
    observed directions. B_h (2, q) = V diag(sh) U^T, V's columns and sh^2 the eigenvectors and
    eigenvalues of the 2 x 2 G = B_h B_h^T (closed form); g_h = P b with P = V_r diag(1 / sh_r^2)
    V_r^T B_h over the r directions of gain sh >= min_gain (G^-1 B_h when both are), the
    others' components unknown (inf)."""
    q = b.shape[0]
    g00 = 0.0
    g01 = 0.0
    g11 = 0.0
    for m in range(q):
        g00 += Bh[0, m] * Bh[0, m]
        g01 += Bh[0, m] * Bh[1, m]
        g11 += Bh[1, m] * Bh[1, m]
    mid, half = 0.5 * (g00 + g11), math.hypot(0.5 * (g00 - g11), g01)
    theta = 0.5 * math.atan2(2.0 * g01, g00 - g11)
    c, s = math.cos(theta), math.sin(theta)
    lam = (mid + half, mid - half)  # largest first
    vec = ((c, s), (-s, c))
    fixed0 = math.sqrt(max(lam[0], 0.0)) >= min_gain
    fixed1 = math.sqrt(max(lam[1], 0.0)) >= min_gain
    n_fixed = (1 if fixed0 else 0) + (1 if fixed1 else 0)
    inv = np.zeros((2, 2))
    if fixed0 and fixed1:
        det = g00 * g11 - g01 * g01
        inv[0, 0], inv[0, 1], inv[1, 0], inv[1, 1] = g11 / det, -g01 / det, -g01 / det, g00 / det
    else:
        for e in range(2):
            if (fixed0 if e == 0 else fixed1):
                for i in range(2):
                    for j in range(2):
                        inv[i, j] += vec[e][i] * vec[e][j] / lam[e]
    P = np.empty((2, q))
    for i in range(2):
        for m in range(q):
            P[i, m] = inv[i, 0] * Bh[0, m] + inv[i, 1] * Bh[1, m]
    for i in range(2):
        acc = 0.0
        for m in range(q):
            acc += P[i, m] * b[m]
        g_h[i] = acc
        var = 0.0
        for m in range(q):
            for l in range(q):
                var += P[i, m] * C[m, l] * P[i, l]
        se_h[i] = math.sqrt(max(var, 0.0))
    for e in range(2):  # a direction the solve does not reach (largest first: the fixed lead)
        if e >= n_fixed:
            for i in range(2):
                if abs(vec[e][i]) > 1e-6:
                    se_h[i] = math.inf


@njit("i8(f8[:], f8[:, :], f8[:, :], f8[:, :], f8, f8[::1], f8[::1])")
def estimate(grad_k, cov_k, E, g_null, min_gain, g, se):  # pragma: no cover (compiled)
    """estimation._estimate's arithmetic: the 3-D gradient g and its standard errors se from the
    gradient along the spanned axes E (3, k), its covariance and g_null (m, k); returns 0 where
    nothing is observed (g, se untouched), 1 where all three components are, 2 where g_z is not
    (g_z = 0, se_z = inf, the horizontal solve)."""
    k = grad_k.shape[0]
    for a in range(k):
        for c in range(k):
            if not math.isfinite(cov_k[a, c]):
                return 0
    m = g_null.shape[0]
    if m > 0:
        A = g_null.copy()
        V = np.empty((k, k))
        svd_columns(A, V)
        q = 0
        for j in range(k):
            acc = 0.0
            for r in range(m):
                acc += A[r, j] * A[r, j]
            if not math.sqrt(acc) > 1e-6:
                q += 1
        if q == 0:
            return 0
        Q = np.empty((q, k))  # the directions of k-space clear of g_null
        row = 0
        for j in range(k):
            acc = 0.0
            for r in range(m):
                acc += A[r, j] * A[r, j]
            if not math.sqrt(acc) > 1e-6:
                for c in range(k):
                    Q[row, c] = V[c, j]
                row += 1
    else:
        q = k
        Q = np.eye(k)
    b = np.empty(q)
    for i in range(q):
        acc = 0.0
        for c in range(k):
            acc += Q[i, c] * grad_k[c]
        b[i] = acc
    C = np.empty((q, q))
    for i in range(q):
        for j in range(q):
            acc = 0.0
            for a in range(k):
                for c in range(k):
                    acc += Q[i, a] * cov_k[a, c] * Q[j, c]
            C[i, j] = acc
    B = np.empty((3, q))
    for r in range(3):
        for i in range(q):
            acc = 0.0
            for c in range(k):
                acc += E[r, c] * Q[i, c]
            B[r, i] = acc
    if q == 3:
        for r in range(3):
            acc = 0.0
            for i in range(3):
                acc += B[r, i] * b[i]
            g[r] = acc
            var = 0.0
            for i in range(3):
                for j in range(3):
                    var += B[r, i] * C[i, j] * B[r, j]
            se[r] = math.sqrt(max(var, 0.0))
        return 1
    g_h = np.empty(2)
    se_h = np.empty(2)
    horizontal(b, C, B[:2].copy(), min_gain, g_h, se_h)
    g[0], g[1], g[2] = g_h[0], g_h[1], 0.0
    se[0], se[1], se[2] = se_h[0], se_h[1], math.inf
    return 2
