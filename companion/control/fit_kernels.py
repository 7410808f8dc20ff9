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

MAX_COLUMNS = 8
"""The widest design: 1 + 3 + 4 columns of the 3-D quadratic (estimation._QUAD_PAIRS)."""

_EPS = 2.220446049250313e-16


@njit("void(f8[:, ::1], f8[:, ::1])")
def _svd_upper(A, V):  # pragma: no cover (compiled)
    """One-sided Jacobi on the columns of A (p x p) in place: A V = U S, A's columns become
    U S (mutually orthogonal), V (p x p) the accumulated rotations."""
    p = A.shape[0]
    for i in range(p):
        for j in range(p):
            V[i, j] = 1.0 if i == j else 0.0
    for _ in range(80):
        rotated = False
        for i in range(p - 1):
            for j in range(i + 1, p):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for r in range(p):
                    alpha += A[r, i] * A[r, i]
                    beta += A[r, j] * A[r, j]
                    gamma += A[r, i] * A[r, j]
                if gamma == 0.0 or abs(gamma) <= _EPS * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for r in range(p):
                    ai, aj = A[r, i], A[r, j]
                    A[r, i] = c * ai - s * aj
                    A[r, j] = s * ai + c * aj
                    vi, vj = V[r, i], V[r, j]
                    V[r, i] = c * vi - s * vj
                    V[r, j] = s * vi + c * vj
        if not rotated:
            return


@njit("i8(f8[:, :], f8[:], f8[:], f8[:], f8, b1, f8[::1], f8[:, ::1], f8[:, ::1])")
def wls(Phi, y, w, var_scale, rcond, known_variance, theta, cov, null):  # pragma: no cover
    """estimation's weighted fit: theta (p,), cov (p, p) (inf where s^2 cannot be told) and the
    null rows of V^T (the coefficient combinations the data cannot separate) into null's first
    rows; returns their number. Var(y_i) = s^2 var_scale_i, s^2 = max(1, chi^2 / dof) when
    known_variance (var_scale the samples' variance), else chi^2 / dof."""
    K, p = Phi.shape
    M = np.empty((p, K))  # M^T: the weighted design's columns as rows
    for i in range(K):
        sw = math.sqrt(w[i])
        for j in range(p):
            M[j, i] = Phi[i, j] * sw
    A = M.copy()  # Householder QR of M (as A^T): R into R's upper triangle
    R = np.zeros((p, p))
    for j in range(min(p, K)):
        norm = 0.0
        for i in range(j, K):
            norm += A[j, i] * A[j, i]
        norm = math.sqrt(norm)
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
            dot = 0.0
            for i in range(j, K):
                dot += A[j, i] * A[c, i]
            f = 2.0 * dot / vv
            for i in range(j, K):
                A[c, i] -= f * A[j, i]
            R[j, c] = A[c, j]
    V = np.empty((p, p))
    _svd_upper(R, V)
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
    # U's kept columns row by row: U_ij = (M V_j)_i / s_j
    U = np.empty((K, r_ok))
    for i in range(K):
        for jj in range(r_ok):
            j = ok[jj]
            acc = 0.0
            for c in range(p):
                acc += M[c, i] * V[c, j]
            U[i, jj] = acc / s[j]
    Uty = np.zeros(r_ok)
    for i in range(K):
        swy = math.sqrt(w[i]) * y[i]
        for jj in range(r_ok):
            Uty[jj] += U[i, jj] * swy
    for c in range(p):
        acc = 0.0
        for jj in range(r_ok):
            j = ok[jj]
            acc += V[c, j] * (Uty[jj] / s[j])
        theta[c] = acc
    dof = 0.0
    chi2 = 0.0
    UDU = np.zeros((r_ok, r_ok))
    for i in range(K):
        fit = 0.0
        for c in range(p):
            fit += Phi[i, c] * theta[c]
        r = y[i] - fit
        chi2 += w[i] * (r * r)
        d = w[i] * var_scale[i]
        lev = 0.0
        for a in range(r_ok):
            lev += U[i, a] * U[i, a]
            for b in range(a, r_ok):
                UDU[a, b] += U[i, a] * d * U[i, b]
        dof += d * (1.0 - lev)
    if known_variance:
        s2 = max(1.0, chi2 / dof) if dof > 1e-9 else 1.0
    else:
        s2 = chi2 / dof if dof > 1e-9 else math.inf
    for a in range(r_ok):
        for b in range(a):
            UDU[a, b] = UDU[b, a]
    for c1 in range(p):
        for c2 in range(p):
            acc = 0.0
            for a in range(r_ok):
                va = V[c1, ok[a]] / s[ok[a]]
                for b in range(r_ok):
                    acc += va * UDU[a, b] * (V[c2, ok[b]] / s[ok[b]])
            cov[c1, c2] = acc * s2 if math.isfinite(s2) else math.inf
    return n_null


@njit("void(f8[:, ::1], f8[::1], f8[:, ::1])")
def _eigh3(C, evals, evecs):  # pragma: no cover (compiled)
    """Eigenvalues (ascending) and eigenvectors (columns) of a symmetric 3 x 3, cyclic Jacobi."""
    A = C.copy()
    Q = np.eye(3)
    for _ in range(50):
        off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
        scale = A[0, 0] * A[0, 0] + A[1, 1] * A[1, 1] + A[2, 2] * A[2, 2]
        if off == 0.0 or off <= _EPS * _EPS * scale * 1e-4:
            break
        for pq in range(3):
            p_, q_ = (0, 1) if pq == 0 else ((0, 2) if pq == 1 else (1, 2))
            apq = A[p_, q_]
            if apq == 0.0:
                continue
            tau = (A[q_, q_] - A[p_, p_]) / (2.0 * apq)
            t = (1.0 if tau >= 0.0 else -1.0) / (abs(tau) + math.sqrt(1.0 + tau * tau))
            c = 1.0 / math.sqrt(1.0 + t * t)
            s = t * c
            for r in range(3):  # A <- A J
                arp, arq = A[r, p_], A[r, q_]
                A[r, p_] = c * arp - s * arq
                A[r, q_] = s * arp + c * arq
            for r in range(3):  # A <- J^T A
                apr, aqr = A[p_, r], A[q_, r]
                A[p_, r] = c * apr - s * aqr
                A[q_, r] = s * apr + c * aqr
            for r in range(3):
                qrp, qrq = Q[r, p_], Q[r, q_]
                Q[r, p_] = c * qrp - s * qrq
                Q[r, q_] = s * qrp + c * qrq
    diag = np.array([A[0, 0], A[1, 1], A[2, 2]])
    order = np.argsort(diag, kind="mergesort")
    for jj in range(3):
        evals[jj] = diag[order[jj]]
        for r in range(3):
            evecs[r, jj] = Q[r, order[jj]]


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
    _eigh3(C, evals, evecs)
    k = 0
    for a in range(3):
        if math.sqrt(max(evals[a], 0.0)) >= min_extent_m:
            for r in range(3):
                E[r, k] = evecs[r, a]
            k += 1
    return k



@njit("void(f8[::1], f8[:, ::1], f8[::1], f8[::1], b1, f8, f8, f8[::1], f8, f8, f8, "
      "f8[:, ::1], f8[::1], f8[:, ::1], f8[:, ::1], i8[::1])")
def quadratic_fit(t, pos, value, var, known, t_s, max_age_s, q, bandwidth_m, min_extent_m,
                  rcond, E, theta, cov, null, info):  # pragma: no cover (compiled)
    """estimate_gradient's fit of the window's samples no older than max_age_s at t_s (the
    last ones: the window is oldest first): E (3, k) the spanned axes (world axes when all
    three are), theta, cov and the null rows of the design's coefficients; info = (k, null
    rows, samples), k = 0 where the samples carry no direction."""
    K = t.shape[0]
    n = 0
    for i in range(K):
        if (t_s - t[i]) <= max_age_s:
            n += 1
    start = K - n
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
    if k == 3:
        for r in range(3):
            for c in range(3):
                E[r, c] = 1.0 if r == c else 0.0
    n_pairs = 1 if k == 1 else (3 if k == 2 else 4)
    p = 1 + k + n_pairs
    Phi = np.empty((n, p))
    y = np.empty(n)
    wf = np.empty(n)
    vs = np.empty(n)
    for i in range(n):
        Phi[i, 0] = 1.0
        for c in range(k):
            Phi[i, 1 + c] = (d[i, 0] * E[0, c] + d[i, 1] * E[1, c] + d[i, 2] * E[2, c]) / bandwidth_m
        # _QUAD_PAIRS: (0, 0); (0, 0), (0, 1), (1, 1); (0, 0), (0, 1), (1, 1), (2, 2)
        u0 = Phi[i, 1]
        Phi[i, 1 + k] = u0 * u0 * 0.5
        if k >= 2:
            u1 = Phi[i, 2]
            Phi[i, 2 + k] = u0 * u1
            Phi[i, 3 + k] = u1 * u1 * 0.5
        if k == 3:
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
