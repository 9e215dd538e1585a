"""The compiled paths give what the readable numpy references give, to round-off; one switch
selects them."""

import itertools
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from mmftc import _jit
from mmftc._jit import set_compiled, use_compiled
from mmftc.control.bank import BankConfig, ControllerBank
from mmftc.control.base import Observation
from mmftc.control.lqr_mpc import MPCConfig
from mmftc.params import vehicle_preset
from mmftc.vehicle import kernels as K
from mmftc.vehicle import tyre
from mmftc.vehicle.model import ModelParams, discrete_linear, jacobians, linearise_discretise, zoh_integral
from mmftc.vehicle.plant import Plant, PlantConfig, quasi_static_loads, wheel_loads
from mmftc.vehicle.reference import axle_slip_angle, reference

pytestmark = pytest.mark.skipif(not _jit.AVAILABLE, reason="numba not installed")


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
    assert fast._lin is K and ref._lin is None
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


@pytest.mark.parametrize("horizon,method", list(itertools.product([2, 5], ["condensed", "riccati"])))
def test_compiled_bank_gives_the_reference_commands_active_constraints_or_not(horizon, method):
    """Random states, small and far outside the stable ranges (then the steer rate, the command
    limits and the soft limits are active and the active-set solve is used): every mode's command
    equals the numpy reference's LQRMPC.solve, on both compiled QP methods."""
    veh = vehicle_preset()
    cfg = MPCConfig(horizon=horizon)
    ref = ControllerBank(veh, 0.05, BankConfig(mpc=cfg, compiled=False))
    fast = ControllerBank(veh, 0.05, BankConfig(mpc=cfg, compiled=True, qp_method=method))
    assert fast.qp_method == method and (fast._ric is not None) == (method == "riccati")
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
        used_solver += int(fast.binding.sum())
        feasible += int((~fast.binding).sum())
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
            P1, G1 = zoh_integral(A, Ts, compiled=True)
            P2, G2 = zoh_integral(A, Ts, compiled=False)
            np.testing.assert_array_equal(P1, K.zoh(A, Ts)[0])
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


# --- the kernels against the numpy functions they stand for ----------------------------------
def test_kernel_layout_names_the_vehicle():
    veh = vehicle_preset()
    p = K.pack(veh, 3.0)
    b, t = veh.body, veh.tyre
    assert p.shape == (K.N_PARAMS,)
    assert (p[K.P_M], p[K.P_IZ], p[K.P_TRACK], p[K.P_EPS], p[K.P_L], p[K.P_VMIN]) == \
        (b.m, b.Iz, b.track, b.roll_front_share, b.L, 3.0)
    assert tuple(p[K.P_FZ:K.P_FZ + 4]) == b.static_loads() and p[K.P_TYRE_MU] == t.mu
    for o, mf in ((K.O_LON, t.longitudinal), (K.O_LAT, t.lateral)):
        assert (p[o + K.MF_B], p[o + K.MF_E], p[o + K.MF_FZ0], p[o + K.MF_PEAK]) == (mf.B, mf.E, mf.Fz0, mf.peak_slip)
        np.testing.assert_array_equal(K.mf_block(mf), p[o:o + K.N_MF])


@pytest.mark.parametrize("which", ["lon", "lat"])
def test_magic_formula_kernels_equal_tyre_py(which):
    veh = vehicle_preset()
    p = K.pack(veh)
    o, mf = (K.O_LON, veh.tyre.longitudinal) if which == "lon" else (K.O_LAT, veh.tyre.lateral)
    rng = np.random.default_rng(4)
    for x, fz, mu in zip(rng.normal(0, 0.15, 200), rng.uniform(-500, 9000, 200), rng.uniform(0.1, 1.2, 200)):
        x = 0.0 if abs(x) < 0.003 else x       # the secant's origin branch too
        assert K.mf_stiffness_factor(p, o, fz) == pytest.approx(float(tyre.stiffness_factor(mf, fz)), rel=1e-14)
        assert K.mf_force(p, o, x, fz, mu) == pytest.approx(float(tyre.magic_formula(x, mf, fz, mu)),
                                                            rel=1e-13, abs=1e-9)
        f, df = K.mf_force_slope(p, o, x, fz, mu)
        assert f == pytest.approx(float(tyre.magic_formula(x, mf, fz, mu)), rel=1e-13, abs=1e-9)
        assert df == pytest.approx(float(tyre.magic_formula_slope(x, mf, fz, mu)), rel=1e-13, abs=1e-9)
        assert K.mf_origin_stiffness(p, o, fz, mu) == pytest.approx(float(tyre.slip_stiffness(mf, fz, mu)), rel=1e-14)
        assert K.mf_secant_stiffness(p, o, x, fz, mu) == pytest.approx(
            float(tyre.secant_stiffness(x, mf, fz, mu)), rel=1e-13, abs=1e-9)
        assert K.mf_peak_slip(p, o, fz) == pytest.approx(float(tyre.peak_slip(mf, fz)), rel=1e-14)


def test_combined_forces_and_load_transfer_kernels_equal_the_numpy_reference():
    veh = vehicle_preset()
    p = K.pack(veh)
    rng = np.random.default_rng(5)
    for _ in range(100):
        kap, alp, fz, mu = rng.normal(0, 0.1), rng.normal(0, 0.1), rng.uniform(0, 8000), rng.uniform(0.1, 1.2)
        np.testing.assert_allclose(K.combined_forces(p, kap, alp, fz, mu),
                                   tyre.combined_forces(kap, alp, fz, mu, veh.tyre), rtol=1e-13, atol=1e-9)
        ax, ay, rm = rng.normal(0, 4), rng.normal(0, 8), rng.normal(0, 8000)
        np.testing.assert_allclose([K.wheel_load(p, i, ax, ay, rm) for i in range(4)],
                                   wheel_loads(ax, ay, rm, veh.body), rtol=1e-14, atol=1e-9)
        rq = K.quasi_static_roll_moment(p, ay)
        np.testing.assert_allclose([K.wheel_load(p, i, ax, ay, rq) for i in range(4)],
                                   quasi_static_loads(ax, ay, veh.body), rtol=1e-14, atol=1e-9)


@pytest.mark.parametrize("secant,imu", list(itertools.product([True, False], [True, False])))
def test_linearise_kernel_equals_linearise_discretise(secant, imu):
    veh = vehicle_preset()
    p = K.pack(veh)
    rng = np.random.default_rng(6)
    for _ in range(20):
        o = _obs(rng)
        fz = quasi_static_loads(o.ax, o.ay, veh.body) if imu else None
        mp = ModelParams.from_vehicle(veh, mu=o.mu, Fz=fz, x_operating=o.x if secant else None)
        Phi, Bxi, g = linearise_discretise(o.x, np.zeros(6), o.v, mp, 0.05, compiled=False)
        out = np.empty((8, 8)), np.empty((8, 6)), np.empty(8), np.empty(8), np.empty(8), np.empty(2)
        K.linearise(p, o.x, o.v, o.ax, o.ay, np.full(4, o.mu), 0.05, imu, secant, o.ref, *out)
        for a, b in ((Phi, out[0]), (Bxi, out[1]), (g, out[2])):
            np.testing.assert_allclose(b, a, rtol=1e-11, atol=1e-13 * np.abs(a).max())


def test_discrete_linear_is_linearise_discretise_with_the_steer_jump():
    veh = vehicle_preset()
    mp = ModelParams.from_vehicle(veh)
    rng = np.random.default_rng(8)
    x, u, up = rng.normal(0, 0.02, 8), rng.normal(0, 0.02, 6), rng.normal(0, 0.02, 6)
    Ad, Bd, dd = discrete_linear(x, u, up, 20.0, mp, 0.05)
    Phi, Bxi, g = linearise_discretise(x + (u - up)[[0, 1]] @ np.eye(2, 8, 2), u, 20.0, mp, 0.05)
    np.testing.assert_array_equal(Ad, Phi)
    np.testing.assert_allclose(Bd[:, :2], Bxi[:, :2] + np.eye(8, 2, -2), atol=1e-15)


# --- the bank at the paper's horizon with the soft limits active and inactive ----------------
def _soft_obs(rng):
    """A front slip angle far beyond the stable range (5 deg) that the rate-limited steer cannot
    bring back within one step: the soft limits bind with positive slack.  The rear steer in
    force stays inside its limit."""
    v = float(rng.uniform(15, 30))
    x = np.zeros(8)
    x[0], x[1] = rng.normal(0, 0.05), rng.normal(0, 0.3)
    x[2] = rng.uniform(0.15, 0.3) * rng.choice([-1, 1])
    lr = vehicle_preset().body.lr
    x[3] = rng.uniform(-0.04, 0.04) - x[0] + lr * x[1] / v      # delta_r = beta + alpha_r - l_r gamma/v
    x[4:8] = rng.normal(0, 0.05, 4)
    ref = np.zeros(8)
    ref[1] = 0.5 * x[1]
    return Observation(k=5, t=0.25, x=x, ref=ref, v=v, v_ref=20.0, delta_driver=0.0,
                       mu=float(rng.choice([1.0, 0.6])), u_prev=np.zeros(6), ax=0.0, ay=float(rng.normal(0, 3)),
                       mode_signal=8)


@pytest.mark.parametrize("active,method", list(itertools.product([True, False], ["condensed", "riccati"])))
def test_compiled_bank_equals_the_reference_at_horizon_2_soft_limits(active, method):
    """Horizon 2 (the paper's): with the slip-angle soft limits binding (slack > 0 asserted, so a
    change to the soft-limit bound in either path fails here) and with every limit inactive."""
    veh = vehicle_preset()
    cfg = MPCConfig(horizon=2)
    ref = ControllerBank(veh, 0.05, BankConfig(mpc=cfg, compiled=False))
    fast = ControllerBank(veh, 0.05, BankConfig(mpc=cfg, compiled=True, qp_method=method))
    rng = np.random.default_rng(11)
    scale = np.asarray(veh.limits.u_max)
    n_slack = 0
    for _ in range(12):
        if active:
            o = _soft_obs(rng)
            dh = rng.normal(0, [0.01, 0.005, 150, 150, 150, 150])
        else:
            o = replace(_obs(rng), x=_obs(rng).x * 0.1, ref=np.zeros(8))
            dh = np.zeros(6)
        ctx = ref.prepare(o)
        a = ref.solve(ctx, range(1, 9), dh)
        b = fast.solve(ctx, range(1, 9), dh)
        if not active:
            assert not fast.binding.any()
        for m in range(1, 9):
            assert a[m].status == b[m].status == 0
            np.testing.assert_allclose(b[m].u / scale, a[m].u / scale, atol=1e-9)
            assert b[m].slack == pytest.approx(a[m].slack, abs=1e-9)
            if active:
                n_slack += a[m].slack > 1e-3
            else:
                assert a[m].slack == b[m].slack == 0.0
    if active:
        assert n_slack >= 40                       # the soft limits bound, in most modes and states


@pytest.mark.parametrize("method", ["condensed", "riccati"])
def test_compiled_bank_equals_the_reference_with_estimated_magnitudes_and_lost_steers(method):
    """Magnitudes given per mode (the fault estimate's), some with a steer lost (sigma 0: its own
    tracking weights, ``MPCConfig.weights``): the compiled bank gives the reference's commands,
    and a lost steer's design differs from the paper's weights."""
    veh = vehicle_preset()
    cfg = MPCConfig(horizon=2)
    ref = ControllerBank(veh, 0.05, BankConfig(mpc=cfg, compiled=False))
    fast = ControllerBank(veh, 0.05, BankConfig(mpc=cfg, compiled=True, qp_method=method))
    paper = ControllerBank(veh, 0.05, BankConfig(mpc=replace(cfg, stuck_steer_yaw=1.0), compiled=True,
                                                 qp_method=method))
    rng = np.random.default_rng(13)
    scale = np.asarray(veh.limits.u_max)
    modes = list(range(1, 9))
    differs = solved = 0
    for trial in range(12):
        o = _obs(rng)
        if trial % 3 == 0:
            o = replace(o, x=o.x * 4.0, ref=o.ref * 3.0)
        sig = rng.choice([0.0, 0.3, 1.0], size=(8, 6))
        sig[0, :2] = (0.0, 1.0)             # a stuck front steer
        sig[1, :2] = (1.0, 0.0)             # a stuck rear steer
        sig[2, :2] = (1.0, 1.0)
        dh = rng.normal(0, [0.01, 0.005, 150, 150, 150, 150], size=(8, 6)) * (sig == 0.0)
        ctx = ref.prepare(o)
        a = ref.solve(ctx, modes, None, (sig, dh))
        b = fast.solve(ctx, modes, None, (sig, dh))
        c = paper.solve(ctx, modes, None, (sig, dh))
        for i, m in enumerate(modes):
            if a[m].status != 0:        # random magnitudes can make a QP the solver gives up on
                continue
            solved += 1
            assert b[m].status == 0
            np.testing.assert_allclose(b[m].u / scale, a[m].u / scale, atol=1e-8)
            lost = sig[i, :2].min() < cfg.stuck_steer_sigma
            if not lost:
                np.testing.assert_allclose(c[m].u / scale, b[m].u / scale, atol=1e-12)
            differs += lost and np.abs((c[m].u - b[m].u) / scale).max() > 1e-4
    assert solved >= 80 and differs >= 12


# --- one switch ------------------------------------------------------------------------------
def test_one_switch_selects_the_path_of_the_whole_stack():
    veh = vehicle_preset()
    default = _jit._env_default()                          # compiled unless MMFTC_COMPILED=0
    assert use_compiled() == default
    with set_compiled(False):
        assert not use_compiled() and use_compiled(True)
        assert Plant(veh)._fast is None and ControllerBank(veh, 0.05)._fast is None
        with set_compiled(True):
            assert Plant(veh)._fast is not None
        assert not use_compiled()
    assert use_compiled() == default
    with set_compiled(None):
        assert use_compiled() == default
    with set_compiled(True):
        assert Plant(veh)._fast is not None and ControllerBank(veh, 0.05)._lin is K
    assert Plant(veh, PlantConfig(compiled=False))._fast is None      # a config may pin one path
    env = dict(os.environ, MMFTC_COMPILED="0")
    out = subprocess.run([sys.executable, "-c", "from mmftc._jit import use_compiled; print(use_compiled())"],
                         env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_nothing_compiled_runs_on_the_reference_path(monkeypatch):
    from mmftc.control import activeset, chol6, fastqp, riccati
    from mmftc.vehicle import fastplant

    def boom(*a, **k):
        raise AssertionError("a compiled kernel ran on the reference path")

    veh = vehicle_preset()
    with set_compiled(False):
        plant = Plant(veh)
        bank = ControllerBank(veh, 0.05)
        for mod in (K, fastplant, fastqp, riccati, activeset, chol6):
            for name in dir(mod):
                if hasattr(getattr(mod, name), "py_func"):          # a numba dispatcher
                    monkeypatch.setattr(mod, name, boom)
        s = plant.step(plant.initial_state(20.0), [0.02, 0, 50, 50, 50, 50], 1.0, 0.05)
        plant.accelerations(s, np.zeros(6), 1.0)
        rng = np.random.default_rng(0)
        o = _soft_obs(rng)
        bank.solve(bank.prepare(o), range(1, 9), np.zeros(6))
        mp = ModelParams.from_vehicle(veh)
        reference(0.05, 20.0, 20.0, 1.0, mp, veh.body, tyre=veh.tyre)
        zoh_integral(jacobians(np.zeros(8), np.zeros(6), 20.0, mp)[0], 0.05)
    with pytest.raises(AssertionError, match="compiled kernel"):
        zoh_integral(np.eye(8), 0.05, compiled=True)           # the compiled path would


def test_the_numba_cache_is_the_users_not_the_packages(tmp_path):
    """mmftc._jit points numba at the user's cache folder (or NUMBA_CACHE_DIR), so that nothing is
    written into the installed package's folders."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    import mmftc
    from mmftc._jit import cache_dir
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    out = subprocess.run([sys.executable, "-c", "import mmftc._jit as j, numba; print(j.cache_dir()); "
                          "print(numba.config.CACHE_DIR)"], env={**env, "XDG_CACHE_HOME": str(tmp_path)},
                         capture_output=True, text=True, check=True).stdout.split()
    assert out == [str(tmp_path / "mmftc" / "numba")] * 2
    mine = subprocess.run([sys.executable, "-c", "import mmftc._jit as j; print(j.cache_dir())"],
                          env={**env, "NUMBA_CACHE_DIR": str(tmp_path / "x")}, capture_output=True, text=True,
                          check=True).stdout.strip()
    assert mine == str(tmp_path / "x")
    package = Path(mmftc.__file__).resolve().parent
    assert not list(package.rglob("*.nbi")) and not list(package.rglob("*.nbc")), \
        "compiled functions were cached inside the package"
    assert cache_dir() != package


def test_warmup_runs_every_part():
    from mmftc.warmup import PARTS, warmup
    seen = []
    times = warmup(lambda name, done, total: seen.append((name, done, total)))
    assert [n for n, _, _ in seen[:-1]] == [n for n, _ in PARTS] and seen[-1] == ("done", len(PARTS), len(PARTS))
    assert set(times) == {n for n, _ in PARTS} | {"total"} and times["total"] >= 0
