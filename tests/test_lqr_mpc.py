"""The LQR-MPC of one mode, the bank, and the Riccati design."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from mmftc.control.bank import ControllerBank
from mmftc.control.lqr_mpc import (LQRMPC, STATUS_FALLBACK, MPCConfig, design_lqr, invariant_rows,
                                   step_model)
from mmftc.control.robustness import robustness_report
from mmftc.control.scaling import Scaling
from mmftc.faults import TYPICAL_MODES
from mmftc.params import ActuatorLimits, vehicle_preset
from mmftc.vehicle.model import ModelParams


@pytest.fixture(scope="module")
def free_vehicle():
    """Limits so wide that nothing is active: the MPC is then unconstrained."""
    v = vehicle_preset()
    return replace(v, limits=ActuatorLimits(steer_front_max=1.5, steer_rear_max=1.5, steer_front_rate=1e6,
                                            steer_rear_rate=1e6, torque_max=1e7))


def _linear_setup(vehicle, v=20.0):
    mp = ModelParams.from_vehicle(vehicle, rolling_resistance=False)   # g = 0 at x = 0: a linear problem
    m = step_model(np.zeros(8), v, mp, 0.05)
    assert np.abs(m.g).max() < 1e-15
    return mp, m


def _consistent_states(mp, v, n, seed=0):
    """Random xi on the subspace where the model's two invariants vanish (every real state)."""
    rng = np.random.default_rng(seed)
    from scipy.linalg import null_space
    V = null_space(invariant_rows(v, mp))
    scale = np.array([0.01, 0.05, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01])
    return [V @ (V.T @ (rng.normal(size=8) * scale)) for _ in range(n)]


@pytest.mark.parametrize("mode", [8, 1, 3, 6])
@pytest.mark.parametrize("horizon", [2, 5, 20])
def test_unconstrained_mpc_equals_the_lqr_gain(free_vehicle, mode, horizon):
    """With no active constraint the MPC's first move is the LQR law u = -K x, to 1e-6,
    the gain computed here with scipy.linalg.solve_discrete_are from the mode's (A, B sigma)."""
    v = 20.0
    mp, m = _linear_setup(free_vehicle, v)
    sigma = np.array(TYPICAL_MODES[mode].fault().sigma)
    cfg = MPCConfig(horizon=horizon, soft_constraints=False)
    sc = Scaling.for_vehicle(vehicle_preset())
    design = design_lqr(m, sigma, sc, mp, cfg)
    # the gain, independently: reduced DARE with the cross term, in scaled coordinates
    sx, su = np.asarray(sc.x_scale), np.asarray(sc.u_scale)
    from scipy.linalg import null_space
    from mmftc.vehicle.model import S_STEER
    Phi = m.Phi / sx[:, None] * sx
    B = m.B_xi / sx[:, None] * (sigma * su)
    M = B + S_STEER / sx[:, None] * (sigma * su)
    V = null_space(invariant_rows(v, mp) * sx)
    Qy, F = cfg.Qy, cfg.Fm
    a, b = V.T @ Phi @ V, V.T @ B
    q, r, s = V.T @ Phi.T @ Qy @ Phi @ V, F + M.T @ Qy @ M, V.T @ Phi.T @ Qy @ M
    P = solve_discrete_are(a, b, q, r, s=s)
    K = np.linalg.solve(r + b.T @ P @ b, b.T @ P @ a + s.T) @ V.T
    ctrl = LQRMPC(free_vehicle, 0.05, sigma=tuple(sigma), config=cfg, scaling=sc)
    for xi in _consistent_states(mp, v, 5, seed=mode * 10 + horizon):
        res = ctrl.solve(m, design, xi, np.zeros(8), np.zeros(8), np.zeros(2), np.zeros(6))
        assert res.status == 0
        u_lqr = -(K @ (xi / sx)) * su
        np.testing.assert_allclose(res.u / su, u_lqr / su, atol=1e-6)


def test_long_horizon_without_terminal_cost_converges_to_the_lqr(free_vehicle):
    """The Riccati solution is the limit of the finite-horizon problem: horizon 60 with no
    terminal weight gives the same first move as the terminal-weighted MPC of horizon 2."""
    v = 20.0
    mp, m = _linear_setup(free_vehicle, v)
    sigma = np.ones(6)
    sc = Scaling.for_vehicle(vehicle_preset())
    cfg2 = MPCConfig(horizon=2, soft_constraints=False)
    d = design_lqr(m, sigma, sc, mp, cfg2)
    zero = replace(d, P=np.zeros((8, 8)))
    short = LQRMPC(free_vehicle, 0.05, sigma=tuple(sigma), config=cfg2, scaling=sc)
    long = LQRMPC(free_vehicle, 0.05, sigma=tuple(sigma), config=MPCConfig(horizon=60, soft_constraints=False),
                  scaling=sc)
    su = np.asarray(sc.u_scale)
    for xi in _consistent_states(mp, v, 3, seed=7):
        a = short.solve(m, d, xi, np.zeros(8), np.zeros(8), np.zeros(2), np.zeros(6)).u
        b = long.solve(m, zero, xi, np.zeros(8), np.zeros(8), np.zeros(2), np.zeros(6)).u
        np.testing.assert_allclose(a / su, b / su, atol=1e-6)


def test_riccati_solution_satisfies_eq25_and_the_closed_loop_is_stable():
    veh = vehicle_preset()
    rows = robustness_report(veh, speeds=(10.0, 20.0, 30.0))
    assert len(rows) == 24
    for r in rows:
        assert r.spectral_radius < 0.9, r
        assert r.robust, r
    # and phi really solves eq. (25) in its discrete form (the Riccati equation with the cross term)
    bank = ControllerBank(veh, 0.05)
    for mode in (1, 5, 8):
        d = bank.design(mode, 20.0, 1.0)
        P, q, r_, s = d.P_reduced, d.q_reduced, d.r, d.s_reduced
        m = step_model(np.zeros(8), 20.0, ModelParams.from_vehicle(veh), 0.05)
        sc = bank.scaling
        sx, su = np.asarray(sc.x_scale), np.asarray(sc.u_scale)
        sig = np.asarray(bank.controllers[mode].sigma)
        A = d.V.T @ (m.Phi / sx[:, None] * sx) @ d.V
        B = d.V.T @ (m.B_xi / sx[:, None] * (sig * su))
        resid = A.T @ P @ A - P + q - (A.T @ P @ B + s) @ np.linalg.solve(r_ + B.T @ P @ B, B.T @ P @ A + s.T)
        assert np.abs(resid).max() < 1e-8 * np.abs(P).max()


def test_hard_limits_hold_and_slack_is_used_when_needed():
    veh = vehicle_preset()
    bank = ControllerBank(veh, 0.05)
    mp = ModelParams.from_vehicle(veh)
    x = np.array([0.0, 0.3, 0.25, 0.2, 0.15, -0.12, 0.2, 0.0])      # far outside the stable ranges
    m = step_model(x, 20.0, mp, 0.05)
    ref = np.array([0, 0.4, 0.05, 0.04, 0, 0, 0, 0])
    for mode in range(1, 9):
        ctrl = bank.controllers[mode]
        d = bank.design(mode, 20.0, 1.0)
        res = ctrl.solve(m, d, x, ref, ref, np.array([0.02, 0.0]), np.array([0.01, 0.01, 300, 300, 300, 300]))
        assert res.status == 0
        assert np.all(np.abs(res.u) <= np.asarray(veh.limits.u_max) * (1 + 1e-9))
        # steer rate from the steer in force
        steer = res.u[0] * ctrl.sigma[0] + ctrl.offset(np.full(6, 0.01))[0]
        assert abs(steer - 0.02) <= veh.limits.steer_front_rate * 0.05 + 1e-9
        assert res.slack > 0


def test_failed_qp_falls_back_to_the_clipped_lqr_law(monkeypatch):
    veh = vehicle_preset()
    bank = ControllerBank(veh, 0.05)
    mp = ModelParams.from_vehicle(veh)
    x = np.array([0.0, 0.1, 0.02, 0.015, 0.001, 0.001, 0.001, 0.001])
    m = step_model(x, 20.0, mp, 0.05)
    ctrl = bank.controllers[8]
    d = bank.design(8, 20.0, 1.0)
    ok = ctrl.solve(m, d, x, x, x, np.zeros(2), np.zeros(6))
    monkeypatch.setattr(type(ctrl), "solve_qp", lambda self, *a: (np.zeros(len(a[1])), STATUS_FALLBACK, 0))
    bad = ctrl.solve(m, d, x, x, x, np.zeros(2), np.zeros(6))
    assert bad.status == STATUS_FALLBACK and np.all(np.isfinite(bad.u))
    assert np.all(np.abs(bad.u) <= np.asarray(veh.limits.u_max))
    # nothing is active here, so the clipped unconstrained optimum is the QP's answer
    np.testing.assert_allclose(bad.u, ok.u, rtol=1e-6, atol=1e-9)


def test_design_cache_is_scheduled_on_speed():
    bank = ControllerBank(vehicle_preset(), 0.05)
    a = bank.design(4, 20.1, 1.0)
    assert bank.design(4, 19.9, 1.0) is a          # same grid speed: the same solution, not re-solved
    assert bank.design(4, 21.0, 1.0) is not a


def test_config_validation():
    with pytest.raises(ValueError, match="MPCConfig.horizon"):
        MPCConfig(horizon=0)
    with pytest.raises(ValueError, match="MPCConfig.F"):
        MPCConfig(F=0.0)
    with pytest.raises(ValueError, match="MPCConfig.Q"):
        MPCConfig(Q=(1.0, 2.0))


def test_a_design_with_a_lost_steer_weighs_the_yaw_rate_more():
    """MPCConfig.weights: the paper's Qy diagonal, but the yaw-rate entry times stuck_steer_yaw
    where a steer the car has delivers less than stuck_steer_sigma; a front-steer-only car has
    no rear steer to lose; the Riccati design follows the weights."""
    cfg = MPCConfig()
    base = np.diag(cfg.Qy)
    np.testing.assert_array_equal(cfg.weights(np.ones(6)), base)
    for m in TYPICAL_MODES.values():      # Table 2's modes keep the paper's weights
        np.testing.assert_array_equal(cfg.weights(np.array(m.fault().sigma)), base)
    for sig in ([0.0, 1, 1, 1, 1, 1], [1, 0.05, 1, 1, 1, 1], [0.0, 0.0, 0.3, 1, 1, 1]):
        w = cfg.weights(np.array(sig, dtype=float))
        assert w[1] == pytest.approx(cfg.stuck_steer_yaw * base[1])
        np.testing.assert_array_equal(np.delete(w, 1), np.delete(base, 1))
    np.testing.assert_array_equal(cfg.weights(np.array([1, 0.0, 1, 1, 1, 1.0]), rear_steer=False), base)
    SIG = np.array([[0.0, 1, 1, 1, 1, 1], [1, 1, 1, 1, 1, 1], [1, 0.0, 1, 1, 1, 1]])
    W = cfg.weights_all(SIG)
    for i in range(3):
        np.testing.assert_array_equal(W[i], cfg.weights(SIG[i]))
    np.testing.assert_array_equal(cfg.weights_all(SIG, rear_steer=False)[2], base)
    np.testing.assert_array_equal(replace(cfg, stuck_steer_yaw=1.0).weights(np.zeros(6)), base)
    with pytest.raises(ValueError, match="stuck_steer_yaw"):
        MPCConfig(stuck_steer_yaw=0.5)
    with pytest.raises(ValueError, match="stuck_steer_sigma"):
        MPCConfig(stuck_steer_sigma=1.5)


def test_a_dead_front_steer_costs_less_yaw_rate_with_the_lost_steer_design():
    """The front steer dead from 1 s in the step steer at 15 m/s (the rear steer and the wheel
    torques must do its work): with the default stuck_steer_yaw (5) the fault-oracle's yaw-rate
    RMS above its own fault-free run is less than half of what the paper's weights give."""
    import mmftc
    from mmftc.sim.scenario import parse_scenario, read_toml, shipped_dir

    d = read_toml(shipped_dir() / "step-steer-20.toml")
    d.update(duration=4.0, speed={"initial": 15.0, "target": 15.0})
    clean = parse_scenario(d)
    d["faults"] = [{"actuators": ["delta_f"], "kind": "loss_of_effectiveness", "sigma": 0.0, "start": 1.0}]
    faulty = parse_scenario(d)
    cost = {}
    for yaw in (1.0, None):
        rms = []
        for sc in (faulty, clean):
            kw = {} if yaw is None else {"stuck_steer_yaw": yaw}
            tr = mmftc.simulate(sc, mmftc.make_controller("fault-oracle", sc.vehicle, sc.Ts, **kw))
            rms.append(float(np.sqrt(np.mean((tr["gamma"] - tr["gamma_r"]) ** 2))))
        cost[yaw] = rms[0] - rms[1]
    assert cost[1.0] > 0.01
    assert cost[None] < 0.5 * cost[1.0]
