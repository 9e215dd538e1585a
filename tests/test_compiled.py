"""The compiled paths give what the readable numpy references give, to round-off."""

import itertools
from dataclasses import replace

import numpy as np
import pytest

from mmftc.control.bank import BankConfig, ControllerBank
from mmftc.control.base import Observation
from mmftc.control.lqr_mpc import MPCConfig
from mmftc.params import vehicle_preset
from mmftc.vehicle.model import ModelParams, jacobians, zoh_integral
from mmftc.vehicle.plant import Plant, PlantConfig
from mmftc.vehicle.reference import axle_slip_angle


def _obs(rng, k=5):
    x = rng.normal(0, [0.01, 0.08, 0.02, 0.015, 0.02, 0.02, 0.02, 0.02])
    ref = rng.normal(0, [0.01, 0.1, 0.02, 0.015, 0.005, 0.005, 0.005, 0.005])
    return Observation(k=k, t=k * 0.05, x=x, ref=ref, v=float(rng.uniform(5, 35)), v_ref=20.0,
                       delta_driver=0.02, mu=float(rng.choice([1.0, 0.6])), u_prev=np.zeros(6),
                       ax=float(rng.normal(0, 2)), ay=float(rng.normal(0, 4)), mode_signal=8)


@pytest.mark.parametrize("stiffness,imu", list(itertools.product(["secant", "origin"], [True, False])))
def test_compiled_linearisation_equals_the_reference(stiffness, imu):
    veh = vehicle_preset()
    ref = ControllerBank(veh, 0.05, BankConfig(compiled=False, stiffness=stiffness, loads_from_imu=imu))
    fast = ControllerBank(veh, 0.05, BankConfig(compiled=True, stiffness=stiffness, loads_from_imu=imu))
    assert fast._lin is not None and ref._lin is None
    rng = np.random.default_rng(3)
    for _ in range(40):
        o = _obs(rng)
        a, b = ref.prepare(o), fast.prepare(o)
        for n in ("Phi", "B_xi", "g"):
            A_, B_ = getattr(a.model, n), getattr(b.model, n)
            np.testing.assert_allclose(B_, A_, rtol=1e-11, atol=1e-13 * np.abs(A_).max())
        np.testing.assert_allclose(b.xi0, a.xi0, atol=1e-15)
        np.testing.assert_allclose(b.xi_ref, a.xi_ref, atol=1e-15)
        np.testing.assert_allclose(b.steer_now, a.steer_now[:2], atol=1e-15)


@pytest.mark.parametrize("horizon", [2, 5])
def test_compiled_bank_gives_the_reference_commands_active_constraints_or_not(horizon):
    """Random states, small and far outside the stable ranges (then the steer rate, the command
    limits and the soft limits are active and DAQP is used): every mode's command equals the
    numpy reference's LQRMPC.solve."""
    veh = vehicle_preset()
    cfg = MPCConfig(horizon=horizon)
    ref = ControllerBank(veh, 0.05, BankConfig(mpc=cfg, compiled=False))
    fast = ControllerBank(veh, 0.05, BankConfig(mpc=cfg, compiled=True))
    rng = np.random.default_rng(7)
    used_solver = feasible = 0
    for trial in range(30):
        o = _obs(rng)
        if trial % 3 == 0:      # far outside: constraints active
            o = replace(o, x=o.x * 4.0, ref=o.ref * 3.0)
        dh = rng.normal(0, [0.01, 0.005, 150, 150, 150, 150])
        ctx = ref.prepare(o)
        a = ref.solve(ctx, range(1, 9), dh)
        b = fast.solve(ctx, range(1, 9), dh)
        ws = fast._fast_ws[8]
        used_solver += int((~ws.FEAS).sum())
        feasible += int(ws.FEAS.sum())
        for m in range(1, 9):
            assert a[m].status == b[m].status == 0
            scale = np.asarray(veh.limits.u_max)
            np.testing.assert_allclose(b[m].u / scale, a[m].u / scale, atol=1e-8)
            assert b[m].slack == pytest.approx(a[m].slack, abs=1e-8)
    assert used_solver > 20 and feasible > 20      # both branches were exercised


def test_compiled_zoh_equals_scipy_expm():
    veh = vehicle_preset()
    rng = np.random.default_rng(1)
    for v in (2.0, 5.0, 20.0, 40.0):
        mp = ModelParams.from_vehicle(veh, mu=1.0)
        x = rng.normal(0, 0.02, 8)
        A, _ = jacobians(x, np.zeros(6), v, mp)
        for Ts in (0.01, 0.05, 0.2):
            P1, G1 = zoh_integral(A, Ts)
            P2, G2 = zoh_integral(A, Ts, compiled=False)
            np.testing.assert_allclose(P1, P2, rtol=1e-12, atol=1e-13)
            np.testing.assert_allclose(G1, G2, rtol=1e-12, atol=1e-13 * Ts)


def test_compiled_slip_angle_inversion_equals_numpy():
    veh = vehicle_preset()
    rng = np.random.default_rng(0)
    F = rng.uniform(-12000, 12000, 400)
    FZ = rng.uniform(500, 7000, (400, 2))
    MU = rng.uniform(0.2, 1.2, 400)
    np.testing.assert_allclose(axle_slip_angle(F, veh.tyre, FZ, MU),
                               axle_slip_angle(F, veh.tyre, FZ, MU, compiled=False), atol=1e-14)
    assert axle_slip_angle(0.0, veh.tyre, np.array([3000.0, 3000.0]), 1.0) == 0.0


def test_compiled_imu_accelerations_equal_numpy():
    veh = vehicle_preset()
    fast, ref = Plant(veh), Plant(veh, PlantConfig(compiled=False))
    rng = np.random.default_rng(2)
    for _ in range(20):
        s = fast.initial_state(rng.uniform(5, 30))
        s[4], s[5], s[6], s[7] = rng.normal(0, [0.5, 0.3, 0.02, 0.1])
        s[8:12] *= rng.uniform(0.97, 1.03, 4)
        s[12], s[13] = rng.normal(0, [1.0, 3.0])
        u = np.r_[rng.normal(0, 0.03, 2), rng.uniform(-300, 300, 4)]
        mu = rng.uniform(0.3, 1.0, 4)
        np.testing.assert_allclose(fast.accelerations(s, u, mu), ref.accelerations(s, u, mu),
                                   rtol=1e-10, atol=1e-10)
