"""The measured gradient's small problems in plain floats (compiled: fit_kernels) give what the vectorised numpy code
they replaced gave (issue 9: the same results, to 1e-12 where the order of the arithmetic changed).

The reference is that numpy code, kept here as the specification it was."""

import math

import numpy as np
import pytest

from companion.control.estimation import HORIZONTAL_MIN_GAIN
from companion.control.fit_kernels import horizontal


def horizontal_by_svd(b: np.ndarray, C: np.ndarray, Bh: np.ndarray, min_gain: float):
    """The g_z = 0 solve as estimation._estimate computed it before (numpy's SVD of B_h^T)."""
    U, sh, Vh_t = np.linalg.svd(Bh.T, full_matrices=True)
    r = int(np.sum(sh >= min_gain))
    P = (Vh_t[:r].T / sh[:r]) @ U[:, :r].T
    g_h = P @ b
    se_h = np.sqrt(np.maximum(np.diag(P @ C @ P.T), 0.0))
    blind = Vh_t[r:]
    if blind.size:
        se_h = np.where(np.abs(blind).max(axis=0) > 1e-6, math.inf, se_h)
    return g_h, se_h, r


def horizontal_rows(rng: np.random.Generator, q: int, tilt_rad: float) -> np.ndarray:
    """B_h (2, q): the horizontal rows of q orthonormal directions of 3-space (as the fit's
    are), the first tilted out of the horizontal by tilt_rad, the second (q = 2) rotated about
    the first at random; the test also scales some, to reach every rank."""
    heading = rng.uniform(-math.pi, math.pi)
    e1 = np.array([math.cos(heading) * math.cos(tilt_rad), math.sin(heading) * math.cos(tilt_rad),
                   math.sin(tilt_rad)])
    other = np.cross(e1, [0.0, 0.0, 1.0])
    other /= np.linalg.norm(other)
    roll = rng.uniform(-math.pi, math.pi)
    e2 = math.cos(roll) * other + math.sin(roll) * np.cross(e1, other)
    return np.column_stack([e1, e2][:q])[:2]


# the solve's own gain, and one that the test's rows fall below in both directions (every rank)
@pytest.mark.parametrize("min_gain, ranks", [(HORIZONTAL_MIN_GAIN, ({0, 1}, {1, 2})),
                                             (math.cos(math.radians(45.0)), ({0, 1}, {0, 1, 2}))])
@pytest.mark.parametrize("q", [1, 2])
def test_horizontal_solve_as_numpy_svd(q, min_gain, ranks):
    rng = np.random.default_rng(9 + q)
    seen_ranks = set()
    for tilt in np.concatenate([np.zeros(20), rng.uniform(0.0, 1.5, 400), [math.pi / 2]]):
        Bh = horizontal_rows(rng, q, float(tilt)) * rng.choice([1.0, rng.uniform(0.2, 1.2)])
        b = rng.normal(size=q) * 10.0 ** rng.uniform(-4, 1)
        A = rng.normal(size=(q, q))
        C = A @ A.T * 10.0 ** rng.uniform(-8, 0)
        g_ref, se_ref, r = horizontal_by_svd(b, C, Bh, min_gain)
        seen_ranks.add(r)
        g, se = np.empty(2), np.empty(2)
        horizontal(b, np.ascontiguousarray(C), np.ascontiguousarray(Bh), min_gain, g, se)
        scale = max(np.max(np.abs(g_ref)), 1e-300)
        np.testing.assert_allclose(g, g_ref, rtol=0.0, atol=1e-12 * scale)
        np.testing.assert_array_equal(np.isinf(se), np.isinf(se_ref))
        fin = np.isfinite(se_ref)
        np.testing.assert_allclose(np.asarray(se)[fin], se_ref[fin], rtol=1e-12, atol=0.0)
    assert seen_ranks == ranks[q - 1]
