import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmftc.params import surface
from mmftc.vehicle.tyre import (combined_forces, magic_formula, magic_formula_slope, peak_slip,
                                slip_stiffness)

SURFACES = ["dry", "wet", "snow", "ice"]


@pytest.mark.parametrize("name", SURFACES)
@pytest.mark.parametrize("Fz", [2500.0, 4000.0, 6500.0])
def test_force_peaks_at_peak_slip_with_mu_fz(name, Fz):
    tyre = surface(name)
    for mf in (tyre.longitudinal, tyre.lateral):
        x = np.linspace(0, 1.0, 200001)
        F = magic_formula(x, mf, Fz, mu=0.8)
        i = np.argmax(F)
        assert abs(x[i] - peak_slip(mf, Fz)) <= 1e-5 + 1e-4 * peak_slip(mf, Fz)
        np.testing.assert_allclose(F[i], 0.8 * Fz, rtol=1e-9)


@pytest.mark.parametrize("name", SURFACES)
def test_slope_at_origin_is_eq4_stiffness(name):
    tyre = surface(name)
    for mf in (tyre.longitudinal, tyre.lateral):
        for Fz in (3000.0, 4000.0, 5000.0):
            dfz = (Fz - mf.Fz0) / mf.Fz0
            eq4 = Fz * (mf.pK1 + mf.pK2 * dfz) * np.exp(mf.pK3 * dfz)
            np.testing.assert_allclose(slip_stiffness(mf, Fz), eq4, rtol=1e-12)
            h = 1e-7
            fd = (magic_formula(h, mf, Fz) - magic_formula(-h, mf, Fz)) / (2 * h)
            np.testing.assert_allclose(fd, eq4, rtol=1e-6)


def test_tangent_slope_matches_finite_difference():
    mf = surface("dry").lateral
    x = np.linspace(-0.5, 0.5, 41)
    h = 1e-6
    fd = (magic_formula(x + h, mf, 4500.0) - magic_formula(x - h, mf, 4500.0)) / (2 * h)
    np.testing.assert_allclose(magic_formula_slope(x, mf, 4500.0), fd, rtol=1e-6, atol=1e-3)


def test_combined_reduces_to_pure_slip():
    tyre = surface("dry")
    k = np.linspace(-0.6, 0.6, 121)
    fx, fy = combined_forces(k, 0.0, 4000.0, 1.0, tyre)
    np.testing.assert_allclose(fx, magic_formula(k, tyre.longitudinal, 4000.0), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(fy, 0.0, atol=1e-9)
    a = np.linspace(-0.4, 0.4, 81)
    fx, fy = combined_forces(0.0, a, 4000.0, 1.0, tyre)
    np.testing.assert_allclose(fy, magic_formula(a, tyre.lateral, 4000.0), rtol=1e-12, atol=1e-9)


def test_combined_slip_reduces_lateral_force():
    tyre = surface("dry")
    _, fy0 = combined_forces(0.0, 0.05, 4000.0, 1.0, tyre)
    _, fy1 = combined_forces(0.1, 0.05, 4000.0, 1.0, tyre)
    assert fy1 < 0.8 * fy0


@settings(max_examples=300, deadline=None)
@given(k=st.floats(-1, 1), a=st.floats(-1.2, 1.2), fz=st.floats(0, 12000),
       mu=st.floats(0.05, 1.5), name=st.sampled_from(SURFACES))
def test_friction_ellipse_bound_and_odd_symmetry(k, a, fz, mu, name):
    tyre = surface(name)
    fx, fy = combined_forces(k, a, fz, mu, tyre)
    assert np.isfinite(fx) and np.isfinite(fy)
    assert (fx / (mu * fz + 1e-9)) ** 2 + (fy / (mu * fz + 1e-9)) ** 2 <= 1 + 1e-9
    fx2, fy2 = combined_forces(-k, -a, fz, mu, tyre)
    np.testing.assert_allclose([fx2, fy2], [-fx, -fy], atol=1e-9)
    assert fx * k >= -1e-9 and fy * a >= -1e-9  # force opposes... follows the slip's sign
