"""The particle cloud of Section 3.1: Eq. (23) and its gradient Eq. (24)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cloudtrack.scenario import Maximum, WindConfig
from companion.control.field import GaussianField
from companion.control.frames import WindFrame

FIELD = GaussianField(
    centers_w_m=np.array([[0.0, -200.0, -100.0], [200.0, 100.0, -100.0], [-50.0, 80.0, -60.0]]),
    amplitudes=np.array([100.0, 80.0, -60.0]),  # a negative hand-off patch too
    sigmas_m=np.array([120.0, 90.0, 70.0]),
)
point = arrays(float, 3, elements=st.floats(-400, 400))


def _fd(f, p, h):
    """Central differences of f at p along each axis, stacked on the last axis."""
    cols = [(f(p + h * e) - f(p - h * e)) / (2 * h) for e in np.eye(3)]
    return np.stack(cols, -1)


def test_eq23_peak_is_half_the_amplitude_and_falls_by_e_at_sigma():
    f = GaussianField(np.array([[10.0, 20.0, -30.0]]), np.array([100.0]), np.array([50.0]))
    assert f.density(np.array([10.0, 20.0, -30.0])) == pytest.approx(50.0)
    assert f.density(np.array([60.0, 20.0, -30.0])) == pytest.approx(50.0 / np.e)
    np.testing.assert_allclose(f.gradient(np.array([10.0, 20.0, -30.0])), 0.0)


@given(point)
def test_eq24_gradient_matches_finite_differences(p):
    scale = np.abs(FIELD.amplitudes).max() / FIELD.sigmas_m.min()
    np.testing.assert_allclose(FIELD.gradient(p), _fd(FIELD.density, p, 1e-3), atol=1e-7 * scale)


@given(point)
def test_hessian_matches_finite_differences_of_the_gradient(p):
    H = FIELD.hessian(p)
    np.testing.assert_allclose(H, H.T, atol=1e-15)
    fd = _fd(FIELD.gradient, p, 1e-3)  # column j = d grad / d x_j
    scale = np.abs(FIELD.amplitudes).max() / FIELD.sigmas_m.min() ** 2
    np.testing.assert_allclose(H, fd, atol=1e-7 * scale)


def test_gradient_points_uphill_towards_the_nearest_patch():
    p = np.array([30.0, -180.0, -90.0])
    g = FIELD.gradient(p)
    to_centre = FIELD.centers_w_m[0] - p
    assert g @ to_centre / (np.linalg.norm(g) * np.linalg.norm(to_centre)) > 0.99


def test_evaluation_broadcasts_over_any_leading_shape():
    pts = np.random.default_rng(2).uniform(-300, 300, size=(4, 5, 3))
    assert FIELD.density(pts).shape == (4, 5)
    assert FIELD.gradient(pts).shape == (4, 5, 3)
    assert FIELD.hessian(pts).shape == (4, 5, 3, 3)
    np.testing.assert_allclose(FIELD.gradient(pts)[3, 1], FIELD.gradient(pts[3, 1]))


def test_cancelling_a_patch_removes_it_everywhere():
    one = GaussianField(FIELD.centers_w_m[:1], FIELD.amplitudes[:1], FIELD.sigmas_m[:1])
    cancelled = one.with_patches(one.centers_w_m, -one.amplitudes, one.sigmas_m)
    assert cancelled.n_patches == 2
    pts = np.random.default_rng(3).uniform(-400, 400, size=(50, 3))
    np.testing.assert_allclose(cancelled.density(pts), 0.0, atol=1e-12)
    np.testing.assert_allclose(cancelled.gradient(pts), 0.0, atol=1e-12)


def test_empty_field_is_zero():
    e = GaussianField.empty()
    pts = np.ones((7, 3))
    np.testing.assert_array_equal(e.density(pts), np.zeros(7))
    np.testing.assert_array_equal(e.gradient(pts), np.zeros((7, 3)))
    assert e.with_patches([1.0, 2.0, 3.0], [10.0], [5.0]).density(np.array([1.0, 2.0, 3.0])) == 5.0


def test_from_maxima_puts_ned_maxima_into_a_yawed_wind_frame():
    wind = WindFrame.from_config(WindConfig(velocity_ned_mps=np.array([1.0, 0.5, 0.0]), frame_yaw_deg=90.0))
    m = Maximum(position_ned_m=np.array([0.0, -200.0, -100.0]), amplitude=100.0, sigma_m=120.0)
    f = GaussianField.from_maxima([m], wind)
    # north of the NED frame is -y of a wind frame yawed by +90 deg; east is +x
    np.testing.assert_allclose(f.centers_w_m, [[-200.0, 0.0, -100.0]], atol=1e-12)
    assert f.density(wind.pos_from_ned(m.position_ned_m, 0.0)) == pytest.approx(50.0)
    assert GaussianField.from_maxima([], wind).n_patches == 0


def test_mismatched_or_invalid_patches_are_refused():
    with pytest.raises(ValueError, match="one amplitude and sigma per centre"):
        GaussianField(np.zeros((2, 3)), np.ones(3), np.ones(2))
    with pytest.raises(ValueError, match="sigmas must be > 0"):
        GaussianField(np.zeros((1, 3)), np.ones(1), np.zeros(1))
