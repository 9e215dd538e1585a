"""The control-oriented model: Jacobians, discretisation, one-step prediction against the plant."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import run_open_loop
from mmftc.vehicle.reference import speed_hold_torques
from mmftc.vehicle.plant import quasi_static_loads
from mmftc.vehicle.model import (S_STEER, ModelParams, derivatives, discrete_linear, jacobians,
                                 predict, zoh_integral)


@pytest.fixture(scope="module")
def mp(vehicle):
    return ModelParams.from_vehicle(vehicle)


def _fd(f, z, h):
    cols = []
    for i in range(len(z)):
        e = np.zeros(len(z))
        e[i] = h[i]
        cols.append((f(z + e) - f(z - e)) / (2 * h[i]))
    return np.stack(cols, axis=1)


@settings(max_examples=60, deadline=None)
@given(x=st.lists(st.floats(-0.2, 0.2), min_size=8, max_size=8),
       d=st.lists(st.floats(-0.1, 0.1), min_size=2, max_size=2),
       T=st.lists(st.floats(-1000, 1000), min_size=4, max_size=4),
       v=st.floats(3.0, 40.0))
def test_jacobians_match_finite_differences(mp, x, d, T, v):
    x, u = np.array(x), np.array(d + T)
    A, B = jacobians(x, u, v, mp)
    A_fd = _fd(lambda z: derivatives(z, u, v, mp), x, np.full(8, 1e-6))
    B_fd = _fd(lambda z: derivatives(x, z, v, mp), u, np.r_[1e-6, 1e-6, np.full(4, 1e-2)])
    scale_a = np.abs(A).max(axis=1, keepdims=True)
    scale_b = np.abs(B).max(axis=1, keepdims=True) + 1e-300
    np.testing.assert_allclose(A, A_fd, rtol=1e-5, atol=0)
    assert np.all(np.abs(A - A_fd) <= 1e-5 * scale_a)
    assert np.all(np.abs(B - B_fd) <= 1e-5 * scale_b + 1e-12)


def test_model_structure(mp):
    """Signs a vehicle engineer checks: torque raises slip, steer raises front slip angle,
    right-side torque gives a positive (left) yaw moment."""
    x = np.zeros(8)
    A, B = jacobians(x, np.zeros(6), 20.0, mp)
    assert np.all(B[4:, 2:].diagonal() > 0)
    # steer reaches the slip angles through the jump S at once (and, through the kinematic
    # identity of eqs. 7-8, with +-v/L in B); over one period the net effect is positive
    np.testing.assert_allclose(B[2, :2], [20.0 / mp.L, -20.0 / mp.L])
    np.testing.assert_allclose(B[3, :2], [20.0 / mp.L, -20.0 / mp.L])
    _, Bd, _ = discrete_linear(x, np.zeros(6), np.zeros(6), 20.0, mp, 0.05)
    assert Bd[2, 0] > 0.3 and Bd[3, 1] > 0.3
    assert A[1, 5] > 0 and A[1, 7] > 0 and A[1, 4] < 0 and A[1, 6] < 0
    assert np.all(np.linalg.eigvals(A).real <= 1e-9)   # no unstable mode (eq. 5 corrected)
    # the paper's consistency invariant alpha_f - alpha_r - delta_f + delta_r + L gamma / v
    c = np.r_[0, mp.L / 20.0, 1, -1, 0, 0, 0, 0]
    np.testing.assert_allclose(c @ A, 0, atol=1e-9)
    np.testing.assert_allclose(c @ B, [0, 0, 0, 0, 0, 0], atol=1e-12)


def test_zoh_integral_against_series():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(4, 4)) * 0.3
    Phi, G0 = zoh_integral(A, 0.1)
    # compare with a fine Riemann sum of e^{At}
    from scipy.linalg import expm
    ts = np.linspace(0, 0.1, 2001)
    ints = np.trapezoid([expm(A * t) for t in ts], ts, axis=0)
    np.testing.assert_allclose(Phi, expm(A * 0.1), rtol=1e-12)
    np.testing.assert_allclose(G0, ints, rtol=1e-6)


def test_euler_discretisation_is_unstable_for_wheel_slip_and_zoh_is_not(mp):
    x, u = np.zeros(8), np.zeros(6)
    Ad_e, _, _ = discrete_linear(x, u, u, 20.0, mp, 0.05, "euler")
    Ad_z, _, _ = discrete_linear(x, u, u, 20.0, mp, 0.05, "zoh")
    assert np.abs(np.linalg.eigvals(Ad_e)).max() > 5
    assert np.abs(np.linalg.eigvals(Ad_z)).max() <= 1 + 1e-9


def test_linear_discrete_model_is_exact_for_the_affine_part(mp):
    """discrete_linear reproduces predict at its own linearisation point."""
    x = np.array([0.001, 0.1, 0.02, 0.015, 0.003, 0.002, 0.001, 0.004])
    u = np.array([0.02, 0.0, 100, 120, 90, 110])
    up = np.array([0.019, 0.001, 90, 110, 80, 100])
    for method in ("zoh", "euler"):
        Ad, Bd, dd = discrete_linear(x, u, up, 20.0, mp, 0.05, method)
        np.testing.assert_allclose(Ad @ x + Bd @ u + dd, predict(x, u, up, 20.0, mp, 0.05, method))
    xe = x + 0.05 * derivatives(x, u, 20.0, mp) + S_STEER @ (u - up)
    np.testing.assert_allclose(predict(x, u, up, 20.0, mp, 0.05, "euler"), xe, rtol=1e-12)


@pytest.mark.parametrize("du", [
    np.zeros(6),
    np.r_[math.radians(0.5), 0, 0, 0, 0, 0],
    np.r_[0, math.radians(0.3), 0, 0, 0, 0],
    np.r_[0, 0, -100, 100, -100, 100],
    np.r_[0, 0, 80, 80, 80, 80],
], ids=["hold", "front-steer", "rear-steer", "yaw-torque", "drive"])
def test_one_step_prediction_matches_the_plant_at_small_slip(plant, mp, du):
    """From steady cornering (0.2 g), one control period, for every state:
    |error| <= 10 % of the state's size + 25 % of its change + 2e-4.

    What remains is what the model leaves out by design: roll, the nonlinearity of the
    tyres (eq. 6 is linear), the steer's rotation of the front tyre forces.  The forward-Euler
    model of the paper's eq. (16) misses the slip ratios by more than that whenever the
    torques change; the ZOH model does not.
    """
    veh = plant.vehicle
    s = run_open_loop(plant, math.radians(1.0), 4.0)[-1]
    u = np.r_[math.radians(1.0), 0.0, speed_hold_torques(s[3], 20.0, veh)]
    x = plant.measure(s, u)
    u2 = u + du
    s2 = plant.step(s, u2, 1.0, 0.05)
    x2 = plant.measure(s2, u2)
    # eq. (4)'s stiffnesses at the loads an IMU implies (not the static ones)
    ax, ay = plant.accelerations(s, u, 1.0)
    mp = ModelParams.from_vehicle(veh, Fz=quasi_static_loads(ax, ay, veh.body))
    xp = predict(x, u2, u, s[3], mp, 0.05, "zoh")
    tol = 0.1 * np.maximum(np.abs(x), np.abs(x2)) + 0.25 * np.abs(x2 - x) + 2e-4
    assert np.all(np.abs(xp - x2) <= tol), (xp - x2, x2 - x)
    if np.any(du[2:] != 0):
        xe = predict(x, u2, u, s[3], mp, 0.05, "euler")
        assert np.any(np.abs(xe - x2) > tol)
