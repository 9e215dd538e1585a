"""The derived quantities of a vehicle (``mmftc.vehicle.summary``, what ``mmftc vehicle`` prints),
against known answers: the linear bicycle model's steady state, the characteristic speed, the
static loads, and the 8DOF plant in a steady turn."""

import math

import numpy as np
import pytest

from mmftc.params import G, PRESETS, vehicle_preset
from mmftc.vehicle.model import ModelParams
from mmftc.vehicle.plant import IGAMMA, IPHI, IVX, Plant
from mmftc.vehicle.reference import speed_hold_torques
from mmftc.vehicle.summary import VehicleSummary, vehicle_summary, yaw_rate_gain


@pytest.fixture(scope="module")
def veh():
    return vehicle_preset("ddev-midsize")


def test_the_summary_is_a_frozen_dataclass(veh):
    d = vehicle_summary(veh)
    assert isinstance(d, VehicleSummary)
    with pytest.raises(AttributeError):
        d.understeer_gradient = 0.0     # frozen


@pytest.mark.parametrize("preset", PRESETS)
def test_static_loads_carry_the_weight_in_the_ratio_of_the_lever_arms(preset):
    b = vehicle_preset(preset).body
    d = vehicle_summary(vehicle_preset(preset))
    assert sum(d.static_loads) == pytest.approx(b.m * G, rel=1e-12)
    assert (d.static_loads[0] + d.static_loads[1]) == pytest.approx(b.m * G * b.lr / (b.lf + b.lr), rel=1e-12)
    assert d.front_weight_share == pytest.approx(b.lr / (b.lf + b.lr), rel=1e-12)
    assert d.static_loads[0] == d.static_loads[1] and d.static_loads[2] == d.static_loads[3]


def test_understeer_gradient_is_the_bicycle_models(veh):
    d = vehicle_summary(veh)
    b = veh.body
    L = b.lf + b.lr
    assert d.wheelbase == pytest.approx(L, rel=1e-15)
    assert d.understeer_gradient == pytest.approx(b.m / L ** 2 * (b.lr / d.C_af - b.lf / d.C_ar), rel=1e-12)
    mp = ModelParams.from_vehicle(veh)
    assert (d.C_af, d.C_ar, d.C_k) == (mp.C_af, mp.C_ar, mp.C_k)
    assert d.understeer_deg_per_g == pytest.approx(math.degrees(d.understeer_gradient * L) * G, rel=1e-12)


@pytest.mark.parametrize("v", [5.0, 10.0, 20.0, 30.0, 45.0])
def test_yaw_rate_gain_is_the_steady_state_of_the_linear_bicycle_model(veh, v):
    """Solve eqs. (1), (2) with F_y = C alpha at steady state for (beta, gamma) per unit delta_f:
    gamma / delta_f must be v / (L (1 + K v^2))."""
    d = vehicle_summary(veh, speeds=(v,))
    b = veh.body
    Cf, Cr, lf, lr, m = d.C_af, d.C_ar, b.lf, b.lr, b.m
    # alpha_f = delta - beta - lf gamma / v, alpha_r = -beta + lr gamma / v
    # 0 = (Cf alpha_f + Cr alpha_r) / (m v) - gamma;  0 = lf Cf alpha_f - lr Cr alpha_r
    A = np.array([[-(Cf + Cr) / (m * v), (-Cf * lf + Cr * lr) / (m * v * v) - 1.0],
                  [-(lf * Cf - lr * Cr), -(lf * lf * Cf + lr * lr * Cr) / v]])
    rhs = -np.array([Cf / (m * v), lf * Cf])
    beta, gamma = np.linalg.solve(A, rhs)
    assert d.yaw_rate_gains == ((v, pytest.approx(gamma, rel=1e-10)),)
    assert d.yaw_rate_gain(v) == pytest.approx(gamma, rel=1e-10)
    assert yaw_rate_gain(v, d.wheelbase, d.understeer_gradient) == pytest.approx(gamma, rel=1e-10)


def test_characteristic_speed_is_where_the_yaw_gain_peaks(veh):
    d = vehicle_summary(veh)
    K, L = d.understeer_gradient, d.wheelbase
    assert K > 0
    vc = d.characteristic_speed
    assert vc == pytest.approx(1 / math.sqrt(K), rel=1e-15)
    assert K * vc * vc == pytest.approx(1.0, rel=1e-12)
    assert d.yaw_rate_gain(vc) == pytest.approx(vc / (2 * L), rel=1e-12)      # half the kinematic gain there
    assert d.yaw_rate_gain(vc) > max(d.yaw_rate_gain(0.95 * vc), d.yaw_rate_gain(1.05 * vc))


def test_neutral_steer_has_the_kinematic_gain_and_no_characteristic_speed():
    assert yaw_rate_gain(20.0, 2.5, 0.0) == pytest.approx(20.0 / 2.5, rel=1e-15)
    assert yaw_rate_gain(20.0, 2.5, -1e-3) > 20.0 / 2.5     # oversteer: above the kinematic gain


def test_default_yaw_gain_speeds_are_10_20_30(veh):
    d = vehicle_summary(veh)
    assert [v for v, _ in d.yaw_rate_gains] == [10.0, 20.0, 30.0]
    for v, g in d.yaw_rate_gains:
        assert g == v / (d.wheelbase * (1 + d.understeer_gradient * v * v))


def test_roll_gradient_and_frequency_of_the_roll_model(veh):
    b = veh.body
    d = vehicle_summary(veh)
    msh = b.m_sprung * b.h_s
    k = b.K_roll - msh * G
    assert d.roll_gradient == pytest.approx(msh / k, rel=1e-12)
    assert d.roll_gradient_deg_per_g == pytest.approx(math.degrees(msh / k) * G, rel=1e-12)
    # undamped roll: Ix phi'' = -(K_phi - m_s g h_s) phi, eigenvalues +-i omega
    ev = np.linalg.eigvals(np.array([[0.0, 1.0], [-k / b.Ix, 0.0]]))
    assert d.roll_frequency == pytest.approx(abs(ev[0].imag) / (2 * math.pi), rel=1e-12)


@pytest.mark.parametrize("preset", ["ddev-midsize", "ddev-compact"])
def test_the_8dof_plant_in_a_gentle_steady_turn_agrees(preset):
    """A 0.1 deg front steer held for 5 s at 10 and 20 m/s: the plant's steady roll per lateral
    acceleration is the roll gradient, and its yaw rate per steer the linear yaw-rate gain to within
    3 % (the plant's tyres are the Magic Formula at the transferred loads, under combined slip)."""
    veh = vehicle_preset(preset)
    d = vehicle_summary(veh)
    plant = Plant(veh)
    delta = 0.002
    for v0 in (10.0, 20.0):
        s = plant.initial_state(v0)
        for _ in range(100):
            s = plant.step(s, np.r_[delta, 0.0, speed_hold_torques(s[IVX], v0, veh)], 1.0, 0.05)
        v, gamma = float(s[IVX]), float(s[IGAMMA])
        assert s[IPHI] / (v * gamma) == pytest.approx(d.roll_gradient, rel=1e-6)
        assert gamma / delta == pytest.approx(d.yaw_rate_gain(v), rel=0.03)
        assert gamma / delta < d.yaw_rate_gain(v)      # load transfer and drive slip: a little more understeer
