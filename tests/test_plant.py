"""The 8DOF plant against known answers."""

import math

import numpy as np
import pytest

from conftest import run_open_loop
from mmftc.params import G, vehicle_preset
from mmftc.vehicle.model import ModelParams
from mmftc.vehicle.plant import IGAMMA, IVX, N_PLANT, Plant, PlantConfig


def test_steady_state_cornering_matches_linear_bicycle_gain(plant):
    """Small steer: the yaw-rate gain is the linear bicycle model's v/(L(1+K v^2)) within 5 %."""
    mp = ModelParams.from_vehicle(plant.vehicle)
    K = mp.understeer_gradient()
    for v0 in (15.0, 20.0, 25.0):
        delta = math.radians(0.5)
        states = run_open_loop(plant, delta, 5.0, v0=v0)
        s = states[-1]
        v = s[IVX]
        gain_plant = s[IGAMMA] / delta
        gain_bicycle = v / (mp.L * (1 + K * v * v))
        assert abs(gain_plant / gain_bicycle - 1) < 0.05, (v0, gain_plant, gain_bicycle)
        # steady: the yaw rate settled
        assert abs(states[-1][IGAMMA] - states[-11][IGAMMA]) < 1e-3 * abs(s[IGAMMA])


def test_understeer_gradient_is_positive(plant):
    assert ModelParams.from_vehicle(plant.vehicle).understeer_gradient() > 0


def test_left_and_right_turns_are_mirror_images(plant):
    left = run_open_loop(plant, math.radians(2.0), 3.0)
    right = run_open_loop(plant, -math.radians(2.0), 3.0)
    odd = [1, 2, 4, 5, 6, 7, 13]    # Y, psi, vy, gamma, phi, phi_dot, ay_f
    even = [0, 3, 12]                # X, vx, ax_f
    np.testing.assert_allclose(right[:, odd], -left[:, odd], atol=1e-9)
    np.testing.assert_allclose(right[:, even], left[:, even], atol=1e-9)
    # wheel spins swap left <-> right
    np.testing.assert_allclose(right[:, [8, 9, 10, 11]], left[:, [9, 8, 11, 10]], atol=1e-9)


def test_straight_coast_loses_speed_only_to_resistances(plant):
    """Zero torque, straight: (m + 4J/r^2) v' = -(f_r m g + rho CdA v^2 / 2), solved in closed form."""
    b = plant.vehicle.body
    v0, T = 25.0, 10.0
    states = run_open_loop(plant, 0.0, T, v0=v0, torque=np.zeros(4))
    m_eff = b.m + 4 * b.J / b.r ** 2
    a = b.rolling_resistance * b.m * G / m_eff
    c = 0.5 * b.air_density * b.drag_area / m_eff
    t = np.arange(len(states)) * 0.05
    v_exact = math.sqrt(a / c) * np.tan(math.atan(v0 * math.sqrt(c / a)) - math.sqrt(a * c) * t)
    np.testing.assert_allclose(states[:, IVX], v_exact, rtol=2e-3)
    assert np.all(np.diff(states[:, IVX]) < 0)
    np.testing.assert_allclose(states[:, [1, 2, 4, 5, 6]], 0.0, atol=1e-12)  # no lateral motion


def test_halving_the_step_changes_yaw_rate_by_less_than_half_a_percent(vehicle):
    coarse = Plant(vehicle, PlantConfig(substeps=20))
    fine = Plant(vehicle, PlantConfig(substeps=40))
    a = run_open_loop(coarse, math.radians(3.0), 3.0)
    b = run_open_loop(fine, math.radians(3.0), 3.0)
    err = np.abs(a[:, IGAMMA] - b[:, IGAMMA]).max() / np.abs(b[:, IGAMMA]).max()
    assert err < 0.005, err


def test_low_speed_slip_does_not_blow_up(plant):
    for v0, torque in ((0.0, 600.0), (0.5, -200.0), (1.0, 1000.0)):
        s = plant.initial_state(v0)
        for _ in range(40):
            s = plant.step(s, np.r_[0.05, 0.0, np.full(4, torque)], 1.0, 0.05)
            assert np.all(np.isfinite(s))
            kappa, alpha, _, _ = plant.wheel_kinematics(s, np.r_[0.05, 0.0])
            # wheel spin is allowed, a slip that grows without bound is not
            assert np.all(np.abs(kappa) < 5.0) and np.all(np.abs(alpha) < math.pi / 2)
        if torque > 0:
            assert s[IVX] > v0 + 1.0


def test_more_substeps_at_low_speed(plant):
    s_fast, s_slow = plant.initial_state(20.0), plant.initial_state(1.0)
    assert plant.substeps_for(s_fast, np.ones(4), 0.05) == plant.config.substeps
    assert plant.substeps_for(s_slow, np.ones(4), 0.05) > plant.config.substeps


def test_batch_equals_single(plant):
    single = []
    batch = np.stack([plant.initial_state(20.0)] * 3)
    us = np.array([[0.01, 0, 50, 50, 50, 50], [-0.02, 0.01, 0, 100, 0, 100], [0, 0, -50, -50, 0, 0.0]])
    for s, u in zip(batch, us):
        single.append(plant.step(s, u, 1.0, 0.05))
    np.testing.assert_allclose(plant.step(batch, us, 1.0, 0.05), np.array(single), rtol=1e-13, atol=1e-13)
    assert plant.derivatives(batch, us, np.ones((3, 4))).shape == (3, N_PLANT)


def test_lateral_load_transfer_loads_outer_wheels(plant):
    s = run_open_loop(plant, math.radians(2.0), 3.0)[-1]
    fz = plant.vertical_loads(s)
    assert fz[1] > fz[0] and fz[3] > fz[2]                     # right (outer) wheels in a left turn
    np.testing.assert_allclose(fz.sum(), plant.vehicle.body.m * G, rtol=1e-3)
    assert s[6] > 0                                           # rolls right side down


def test_lower_friction_lowers_the_lateral_limit(vehicle):
    """A large steer on ice: the tyres' total lateral force never exceeds mu times the total load."""
    ice = Plant(vehicle_preset(surface_name="ice"))
    states = run_open_loop(ice, math.radians(4.0), 4.0, mu=0.1)
    assert np.all(np.isfinite(states))
    for s in states[1:]:
        f = ice.forces(s, np.r_[math.radians(4.0), 0.0], np.full(4, 0.1))
        assert np.hypot(f["Fx"].sum(), f["Fy"].sum()) <= 0.1 * f["Fz"].sum() * (1 + 1e-9)
    _, ay = ice.accelerations(states[-1], np.r_[math.radians(4.0), 0, 0, 0, 0, 0], 0.1)
    assert abs(ay) < 0.1 * G * 1.05


def test_compiled_plant_is_the_numpy_reference(vehicle):
    """fastplant.py evaluates the same equations as the numpy reference: same trajectory to round-off."""
    from mmftc._jit import AVAILABLE
    if not AVAILABLE:
        pytest.skip("numba not installed")
    fast = Plant(vehicle, PlantConfig(compiled=True))
    ref = Plant(vehicle, PlantConfig(compiled=False))
    assert fast._fast is not None and ref._fast is None
    rng = np.random.default_rng(3)
    a = b = fast.initial_state(18.0)
    for _ in range(40):
        u = np.r_[rng.normal(0, 0.03), rng.normal(0, 0.01), rng.normal(0, 300, 4)]
        mu = rng.uniform(0.3, 1.2, 4)
        a, b = fast.step(a, u, mu, 0.05), ref.step(b, u, mu, 0.05)
    np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-11)
    S = np.stack([fast.initial_state(v) for v in (5.0, 15.0, 25.0)])
    U = rng.normal(0, 1, (3, 6)) * np.r_[0.02, 0.01, 200, 200, 200, 200]
    np.testing.assert_allclose(fast.step(S, U, 0.9, 0.05), ref.step(S, U, 0.9, 0.05), rtol=1e-11, atol=1e-11)
