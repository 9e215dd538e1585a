import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmftc.params import G
from mmftc.vehicle.model import ModelParams
from mmftc.vehicle.reference import ReferenceConfig, aero_drag, reference


@pytest.fixture(scope="module")
def mp(vehicle):
    return ModelParams.from_vehicle(vehicle)


def test_small_steer_is_the_linear_bicycle(vehicle, mp):
    d, v = math.radians(1.0), 20.0
    R = reference(d, v, v, 1.0, mp, vehicle.body)
    K = mp.understeer_gradient()
    np.testing.assert_allclose(R[1], v * d / (mp.L * (1 + K * v * v)), rtol=1e-12)
    # steady-state force balance of the bicycle: F_yf = m v gamma l_r / L etc.
    np.testing.assert_allclose(mp.C_af * R[2], mp.m * v * R[1] * mp.lr / mp.L, rtol=1e-12)
    np.testing.assert_allclose(mp.C_ar * R[3], mp.m * v * R[1] * mp.lf / mp.L, rtol=1e-12)
    # kinematics: alpha_f - alpha_r = delta_f - L gamma / v with the driver's steer
    np.testing.assert_allclose(R[2] - R[3], d - mp.L * R[1] / v, rtol=1e-9)
    # beta_r is the textbook steady-state sideslip
    beta_ss = d * (mp.lr - mp.lf * mp.m * v * v / (mp.C_ar * mp.L)) / (mp.L * (1 + K * v * v))
    np.testing.assert_allclose(R[0], beta_ss, rtol=1e-9)


@settings(max_examples=200, deadline=None)
@given(d=st.floats(-0.3, 0.3), v=st.floats(3, 45), mu=st.floats(0.05, 1.5))
def test_yaw_rate_reference_respects_the_friction_bound(vehicle, mp, d, v, mu):
    R = reference(d, v, v, mu, mp, vehicle.body)
    assert abs(R[1]) <= 0.85 * mu * G / v * (1 + 1e-12)
    assert np.all(np.isfinite(R))
    R2 = reference(-d, v, v, mu, mp, vehicle.body)
    np.testing.assert_allclose(R2[:4], -R[:4], atol=1e-15)


def test_slip_ratio_reference_holds_speed(vehicle, mp):
    R = reference(0.0, 20.0, 20.0, 1.0, mp, vehicle.body)
    np.testing.assert_allclose(np.sum(np.asarray(mp.C_k) * R[4:]), aero_drag(20.0, vehicle.body))
    faster = reference(0.0, 20.0, 22.0, 1.0, mp, vehicle.body)
    assert np.all(faster[4:] > R[4:])


def test_zero_sideslip_option(vehicle, mp):
    R = reference(0.02, 20.0, 20.0, 1.0, mp, vehicle.body, ReferenceConfig(sideslip="zero"))
    assert R[0] == 0.0
    with pytest.raises(ValueError, match="ReferenceConfig.sideslip"):
        ReferenceConfig(sideslip="small")


def test_tyre_slip_angles_give_the_turn_force(vehicle, mp):
    """slip_angles='tyre': the two front (rear) tyres at the slip angle give the axle force of the turn."""
    from mmftc.vehicle.plant import quasi_static_loads
    from mmftc.vehicle.tyre import magic_formula
    v, d = 20.0, math.radians(1.5)
    R = reference(d, v, v, 1.0, mp, vehicle.body, tyre=vehicle.tyre)
    fz = quasi_static_loads(0.0, v * R[1], vehicle.body)
    lat = vehicle.tyre.lateral
    ff = magic_formula(R[2], lat, fz[0]) + magic_formula(R[2], lat, fz[1])
    fr = magic_formula(R[3], lat, fz[2]) + magic_formula(R[3], lat, fz[3])
    np.testing.assert_allclose(ff, mp.m * v * R[1] * mp.lr / mp.L, rtol=1e-9)
    np.testing.assert_allclose(fr, mp.m * v * R[1] * mp.lf / mp.L, rtol=1e-9)
    lin = reference(d, v, v, 1.0, mp, vehicle.body)
    assert R[2] > lin[2] and R[1] == lin[1]          # real tyres need more slip than eq. (6) says
    tiny = reference(math.radians(0.05), v, v, 1.0, mp, vehicle.body, tyre=vehicle.tyre)
    tiny_lin = reference(math.radians(0.05), v, v, 1.0, mp, vehicle.body)
    np.testing.assert_allclose(tiny[2:4], tiny_lin[2:4], rtol=0.05)
