"""Small dense linear algebra compiled (cloudtrack.jit) for the measured gradient's fits
(fit_kernels, lockin_kernel): LAPACK is not available inside a kernel (numba's np.linalg needs
SciPy), so the SVD and the symmetric eigensolver are Jacobi's, accurate to rounding; the
results equal numpy's to rounding, not bit for bit (tests/control/test_fit_kernels.py).

No I/O, no clock.
"""

from __future__ import annotations

import math

import numpy as np

from cloudtrack.jit import njit

EPS = 2.220446049250313e-16
"""The double's machine epsilon: the rotations stop where they change nothing beyond it."""


@njit
def _rotation(zeta):  # pragma: no cover (compiled)
    """Jacobi's rotation (c, s) that zeroes the off-diagonal term of a symmetric 2 x 2
    [[a, g], [g, b]], zeta = (b - a) / (2 g): t = tan(theta), the smaller root of
    t^2 + 2 zeta t - 1 = 0 (the rotation of at most 45 deg), c = cos, s = sin."""
    t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
    c = 1.0 / math.sqrt(1.0 + t * t)
    return c, c * t


@njit
def _rotate_columns(M, i, j, c, s):  # pragma: no cover (compiled)
    """M <- M J, J the rotation (c, s) in the plane of columns i and j (of M.T: M <- J^T M, in
    the plane of rows i and j)."""
    for r in range(M.shape[0]):
        mi, mj = M[r, i], M[r, j]
        M[r, i] = c * mi - s * mj
        M[r, j] = s * mi + c * mj


@njit("void(f8[:, ::1], f8[:, ::1])")
def svd_columns(A, V):  # pragma: no cover (compiled)
    """One-sided Jacobi on the k columns of A (m x k) in place: A V = U S (A's columns become
    U S, mutually orthogonal; their norms the singular values), V (k x k) the rotations."""
    m, k = A.shape
    for i in range(k):
        for j in range(k):
            V[i, j] = 1.0 if i == j else 0.0
    for _ in range(80):
        rotated = False
        for i in range(k - 1):
            for j in range(i + 1, k):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for r in range(m):
                    alpha += A[r, i] * A[r, i]
                    beta += A[r, j] * A[r, j]
                    gamma += A[r, i] * A[r, j]
                if gamma == 0.0 or abs(gamma) <= EPS * math.sqrt(alpha * beta):
                    continue
                rotated = True
                c, s = _rotation((beta - alpha) / (2.0 * gamma))
                _rotate_columns(A, i, j, c, s)
                _rotate_columns(V, i, j, c, s)
        if not rotated:
            return


@njit("f8(f8[::1], f8[::1], i8, i8)")
def dot(a, b, start, stop):  # pragma: no cover (compiled)
    """sum a_i b_i over [start, stop) in four interleaved partial sums (the additions' latency,
    not their count, bounds a single sum)."""
    s0 = s1 = s2 = s3 = 0.0
    i = start
    while i + 4 <= stop:
        s0 += a[i] * b[i]
        s1 += a[i + 1] * b[i + 1]
        s2 += a[i + 2] * b[i + 2]
        s3 += a[i + 3] * b[i + 3]
        i += 4
    while i < stop:
        s0 += a[i] * b[i]
        i += 1
    return (s0 + s1) + (s2 + s3)


@njit("void(f8[:, ::1], f8[::1], f8[:, ::1])")
def eigh(C, evals, evecs):  # pragma: no cover (compiled)
    """Eigenvalues (ascending, as numpy's eigh) and eigenvectors (columns) of a symmetric C
    (n x n), cyclic Jacobi until the off-diagonal part is below rounding."""
    n = C.shape[0]
    A = C.copy()
    Q = np.eye(n)
    for _ in range(100):
        off = 0.0
        scale = 0.0
        for p in range(n):
            scale += A[p, p] * A[p, p]
            for q in range(p + 1, n):
                off += A[p, q] * A[p, q]
        if off == 0.0 or off <= EPS * EPS * 1e-4 * scale:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                c, s = _rotation((A[q, q] - A[p, p]) / (2.0 * apq))
                _rotate_columns(A, p, q, c, s)  # A <- A J
                _rotate_columns(A.T, p, q, c, s)  # A <- J^T A
                _rotate_columns(Q, p, q, c, s)
    diag = np.empty(n)
    for p in range(n):
        diag[p] = A[p, p]
    order = np.argsort(diag, kind="mergesort")
    for jj in range(n):
        evals[jj] = diag[order[jj]]
        for r in range(n):
            evecs[r, jj] = Q[r, order[jj]]
