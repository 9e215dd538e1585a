"""The wheel positions and the kinematic slip-angle relation (``mmftc.vehicle.geometry``): known
answers, the inverse, and the compiled twins equal to the plain functions."""

import numpy as np
import pytest

from mmftc.params import vehicle_preset
from mmftc.vehicle import geometry as g


def test_wheel_positions_fl_fr_rl_rr():
    b = vehicle_preset("ddev-midsize").body
    xw, yw = g.wheel_positions(b)
    np.testing.assert_array_equal(xw, [b.lf, b.lf, -b.lr, -b.lr])
    np.testing.assert_array_equal(yw, np.array([0.5, -0.5, 0.5, -0.5]) * b.track)    # left wheels at +t_w/2
    for i in range(4):
        assert g.wheel_position_jit(i, b.lf, b.lr, b.track) == (xw[i], yw[i])


def test_slip_angles_known_answer_and_inverse():
    beta, gamma, v, lf, lr, df, dr = 0.01, 0.3, 20.0, 1.2, 1.6, 0.05, -0.01
    af, ar = g.slip_angles(beta, gamma, v, lf, lr, df, dr)
    assert af == pytest.approx(df - beta - lf * gamma / v, abs=1e-16)
    assert ar == pytest.approx(dr - beta + lr * gamma / v, abs=1e-16)
    assert g.kinematic_steer(beta, gamma, af, ar, v, lf, lr) == (pytest.approx(df, abs=1e-15),
                                                                 pytest.approx(dr, abs=1e-15))
    # straight ahead, no yaw: the slip angles are the steer less the sideslip
    assert g.slip_angles(0.02, 0.0, 10.0, lf, lr, 0.03, 0.0) == pytest.approx((0.01, -0.02), abs=1e-16)


def test_the_compiled_twins_are_the_plain_functions():
    rng = np.random.default_rng(3)
    for _ in range(20):
        beta, gamma, af, ar = rng.normal(0, 0.1, 4)
        v = rng.uniform(2, 40)
        assert g.slip_angles_jit(beta, gamma, v, 1.2, 1.6, af, ar) == g.slip_angles(beta, gamma, v, 1.2, 1.6, af, ar)
        assert g.slip_angles_jit(beta, gamma, v, 1.2, 1.6, 0.0, 0.0) == g.slip_angles(beta, gamma, v, 1.2, 1.6)
        assert g.kinematic_steer_jit(beta, gamma, af, ar, v, 1.2, 1.6) == g.kinematic_steer(beta, gamma, af, ar, v,
                                                                                             1.2, 1.6)


def test_arrays_pass_through_the_plain_functions():
    beta = np.array([0.0, 0.01, -0.02])
    gamma = np.array([0.1, 0.2, 0.3])
    af, ar = g.slip_angles(beta, gamma, 15.0, 1.2, 1.6)
    np.testing.assert_allclose(af, -beta - 1.2 * gamma / 15.0, rtol=0, atol=1e-16)
    np.testing.assert_allclose(ar, -beta + 1.6 * gamma / 15.0, rtol=0, atol=1e-16)
