"""The stage-structured solve (control/riccati.py): the Riccati recursion against the LQR (a known
answer) and against the condensed QP; the dual active set against DAQP, constraints active and
inactive, horizons 1 to 20, with a reference that differs from stage to stage."""

import itertools
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import null_space, solve_discrete_are

from mmftc import _jit
from mmftc.control import riccati
from mmftc.control.problem import QPModes, QPSample, QPShared
from mmftc.control.bank import BankConfig, ControllerBank
from mmftc.control.base import Observation
from mmftc.control.lqr_mpc import STATUS_FALLBACK, MPCConfig, design_lqr, invariant_rows, step_model
from mmftc.control.registry import make_controller
from mmftc.control.scaling import Scaling
from mmftc.faults import TYPICAL_MODES
from mmftc.params import ActuatorLimits, vehicle_preset
from mmftc.vehicle.model import S_STEER, ModelParams

pytestmark = pytest.mark.skipif(not _jit.AVAILABLE, reason="numba not installed")

VEH = vehicle_preset()
SCALE = np.asarray(VEH.limits.u_max)


def _small_obs(rng, k=5):
    """A state well inside every limit, with a reference that moves over the horizon."""
    x = rng.normal(0, [0.0005, 0.005, 0.001, 0.001, 0.001, 0.001, 0.001, 0.001])
    ref = rng.normal(0, [0.0005, 0.005, 0.001, 0.001, 0.0002, 0.0002, 0.0002, 0.0002])
    return Observation(k=k, t=k * 0.05, x=x, ref=ref, v=float(rng.uniform(8, 30)), v_ref=20.0,
                       delta_driver=0.0, mu=float(rng.choice([1.0, 0.6])), u_prev=np.zeros(6),
                       ax=0.0, ay=float(rng.normal(0, 1)), mode_signal=8)


def _binding_obs(rng):
    """A front slip angle far beyond its stable range that the rate-limited steer cannot bring back
    at once: the soft limits bind with positive slack, the steer rate and angle limits bind too."""
    v = float(rng.uniform(15, 30))
    x = np.zeros(8)
    x[0], x[1] = rng.normal(0, 0.05), rng.normal(0, 0.3)
    x[2] = rng.uniform(0.2, 0.3) * rng.choice([-1, 1])
    x[3] = rng.uniform(-0.04, 0.04) - x[0] + VEH.body.lr * x[1] / v
    x[4:8] = rng.normal(0, 0.06, 4)
    ref = np.zeros(8)
    ref[1] = 0.5 * x[1]
    return Observation(k=5, t=0.25, x=x, ref=ref, v=v, v_ref=20.0, delta_driver=0.0,
                       mu=float(rng.choice([1.0, 0.6])), u_prev=np.zeros(6), ax=0.0, ay=float(rng.normal(0, 3)),
                       mode_signal=8)


def _preview(obs, rho, rng):
    """A reference path over the horizon whose rows differ (what a preview gives)."""
    ramp = 1.0 + 0.4 * np.arange(1, rho + 1)[:, None] / rho
    return ramp * np.asarray(obs.ref)[None, :] + rng.normal(0, 2e-4, (rho, 8))


def _banks(rho, **cfg):
    """A condensed and a riccati bank; the second reads the first's designs (a cache of immutable
    values: the tests then solve half as many Riccati designs)."""
    mpc = MPCConfig(horizon=rho, **cfg)
    cond = ControllerBank(VEH, 0.05, BankConfig(mpc=mpc, compiled=True, qp_method="condensed"))
    ric = ControllerBank(VEH, 0.05, BankConfig(mpc=mpc, compiled=True, qp_method="riccati"))
    ric._designs = cond._designs
    return cond, ric


def _count_daqp(monkeypatch, bank):
    calls = []
    orig = bank._daqp

    def counted(ws, i, n):
        calls.append(n)
        return orig(ws, i, n)

    monkeypatch.setattr(bank, "_daqp", counted)
    return calls


def _assert_same(a, b, tol):
    for m in a:
        assert a[m].status == b[m].status
        np.testing.assert_allclose(b[m].u / SCALE, a[m].u / SCALE, rtol=0, atol=tol,
                                   err_msg=f"mode {m}: largest difference "
                                           f"{np.abs((b[m].u - a[m].u) / SCALE).max():.3g} of the limits")
        assert b[m].slack == pytest.approx(a[m].slack, abs=tol)


# --- a known answer: the LQR ------------------------------------------------------------------
@pytest.fixture(scope="module")
def free_vehicle():
    """Limits so wide that nothing is active: the MPC is then unconstrained."""
    return replace(VEH, limits=ActuatorLimits(steer_front_max=1.5, steer_rear_max=1.5, steer_front_rate=1e6,
                                              steer_rear_rate=1e6, torque_max=1e7))


@pytest.mark.parametrize("mode,horizon", list(itertools.product([8, 3, 6], [1, 4, 20])))
def test_recursion_holds_the_dare_solution_and_gives_the_lqr_law(free_vehicle, mode, horizon):
    """With the terminal weight the mode's Riccati solution (scipy's solve_discrete_are, reduced to
    the subspace the model's invariants leave), the recursion stays at it on that subspace at every
    stage, and the first move is the LQR law u = -K xi: both to round-off, any horizon."""
    v = 20.0
    mp = ModelParams.from_vehicle(free_vehicle, rolling_resistance=False)
    m = step_model(np.zeros(8), v, mp, 0.05)
    sigma = np.array(TYPICAL_MODES[mode].fault().sigma)
    cfg = MPCConfig(horizon=horizon, soft_constraints=False)
    sc = Scaling.for_vehicle(VEH)
    sx, su = np.asarray(sc.x_scale), np.asarray(sc.u_scale)
    Phi = m.Phi / sx[:, None] * sx
    B = m.B_xi / sx[:, None] * (sigma * su)
    M = B + S_STEER / sx[:, None] * (sigma * su)
    V = null_space(invariant_rows(v, mp) * sx)
    Qy, F = cfg.Qy, cfg.Fm
    a, b = V.T @ Phi @ V, V.T @ B
    q, r, s = V.T @ Phi.T @ Qy @ Phi @ V, F + M.T @ Qy @ M, V.T @ Phi.T @ Qy @ M
    Pr = solve_discrete_are(a, b, q, r, s=s)
    K = np.linalg.solve(r + b.T @ Pr @ b, b.T @ Pr @ a + s.T) @ V.T
    P = design_lqr(m, sigma, sc, mp, cfg).P

    ws = riccati.RiccatiWorkspace(1, horizon)
    lim = free_vehicle.limits
    shared = QPShared(sx, su, np.diag(F).copy(), np.asarray(lim.rate_max[:2]) * 0.05, 1e6, 1e4, False, 1.0)
    umax = np.r_[lim.u_max, lim.u_max].astype(float)
    rng = np.random.default_rng(mode + 10 * horizon)
    for _ in range(4):
        xi = V @ (V.T @ (rng.normal(size=8) * 0.01)) * sx
        sample = QPSample(m.Phi, m.B_xi, m.g, xi, np.zeros((horizon, 8)), np.zeros(8), np.zeros(2), umax,
                          np.full(8, 1e3))
        ws.unconstrained(sample, shared, QPModes(sigma[None, :].copy(), np.zeros((1, 6)), P[None],
                                                 np.diag(Qy)[None, :].copy()))
        assert ws.FEAS[0]
        for j in range(horizon + 1):
            np.testing.assert_allclose(V.T @ ws.Pst[0, j] @ V, Pr, rtol=1e-9, atol=1e-9 * np.abs(Pr).max())
        np.testing.assert_allclose(ws.ZU[0, 0], -(K @ (xi / sx)), rtol=0, atol=1e-9)


# --- against the condensed QP: horizons 1 to 20 ---------------------------------------------
@pytest.mark.parametrize("horizon", range(1, 21))
def test_riccati_gives_the_condensed_commands_at_every_horizon(horizon, monkeypatch):
    """Every mode, constraints inactive (the unconstrained optimum, nothing else runs) and active
    (soft limits with positive slack, steer rate and angle limits: the dual active set solves it,
    DAQP is not called except where the hard limits contradict each other and both paths fall
    back), a reference that differs from stage to stage, the offset-free disturbance on half of
    them: the same commands and slacks to 1e-8."""
    cond, ric = _banks(horizon)
    daqp_calls = _count_daqp(monkeypatch, ric)
    rng = np.random.default_rng(100 + horizon)
    slack_seen = binding = fallback = handed = 0
    for trial in range(4):
        active = trial % 2 == 1
        o = _binding_obs(rng) if active else _small_obs(rng)
        dh = rng.normal(0, [0.005, 0.003, 100, 100, 100, 100]) if active else np.zeros(6)
        dist = None if trial < 2 else (rng.normal(0, 1e-4, 8), rng.normal(0, 1e-4, 8))
        ctx = cond.prepare(o, _preview(o, horizon, rng), dist)
        a = cond.solve(ctx, range(1, 9), dh)
        b = ric.solve(ctx, range(1, 9), dh)
        np.testing.assert_array_equal(ric.binding, cond.binding)
        if not active:
            assert not ric.binding.any()
            assert all(b[m].iterations == 0 and b[m].slack == 0.0 for m in b)
        _assert_same(a, b, 1e-8)
        binding += int(ric.binding.sum())
        slack_seen += sum(b[m].slack > 1e-3 for m in b)
        fallback += sum(b[m].status == STATUS_FALLBACK for m in b)
        handed += ric.envelope_handovers
    assert binding >= 8 and slack_seen >= 4              # the active branch really ran, slack used
    # DAQP only where both fall back, or where beta or gamma leaves the envelope (the active set
    # holds the slip limits; the condensed QP every row)
    assert handed <= len(daqp_calls) <= fallback + handed


@pytest.mark.parametrize("horizon", [2, 5])
def test_riccati_solves_the_slip_limits_without_daqp_when_the_envelope_is_off(horizon, monkeypatch):
    """With the envelope's beta and gamma rows off (the stable slip ranges only), every binding
    mode is solved by the dual active set: DAQP runs only where both paths fall back."""
    from mmftc.control.envelope import EnvelopeConfig
    cond, ric = _banks(horizon, envelope=EnvelopeConfig(enabled=False))
    daqp_calls = _count_daqp(monkeypatch, ric)
    rng = np.random.default_rng(200 + horizon)
    fallback = binding = 0
    for _ in range(3):
        o = _binding_obs(rng)
        dh = rng.normal(0, [0.005, 0.003, 100, 100, 100, 100])
        ctx = cond.prepare(o, _preview(o, horizon, rng), None)
        a, b = cond.solve(ctx, range(1, 9), dh), ric.solve(ctx, range(1, 9), dh)
        _assert_same(a, b, 1e-8)
        assert ric.envelope_handovers == 0
        binding += int(ric.binding.sum())
        fallback += sum(b[m].status == STATUS_FALLBACK for m in b)
    assert binding >= 8
    assert len(daqp_calls) == fallback


@pytest.mark.parametrize("horizon", [2, 9])
def test_riccati_equals_the_numpy_reference_with_estimated_magnitudes(horizon):
    """Magnitudes per mode (the estimating recognizer's: sigma that differ mode by mode, so no two
    modes share a factorisation, dead actuators among them (sigma 0, designed at min_sigma), and
    offsets): the riccati bank equals the numpy reference LQRMPC.solve; modes given the same sigma
    share one factorisation."""
    mpc = MPCConfig(horizon=horizon)
    ref = ControllerBank(VEH, 0.05, BankConfig(mpc=mpc, compiled=False))
    ric = ControllerBank(VEH, 0.05, BankConfig(mpc=mpc, compiled=True, qp_method="riccati"))
    rng = np.random.default_rng(horizon)
    for trial in range(4):
        o = _binding_obs(rng) if trial % 2 else _small_obs(rng)
        sig = rng.uniform(0.05, 1.0, (8, 6))
        if trial == 3:
            sig[rng.random((8, 6)) < 0.3] = 0.0          # dead actuators
        if trial == 2:
            sig[3:] = 1.0                                # five modes with the same sigma
        dl = rng.normal(0, [0.003, 0.002, 80, 80, 80, 80], (8, 6))
        ctx = ref.prepare(o, _preview(o, horizon, rng))
        a = ref.solve(ctx, range(1, 9), np.zeros(6), (sig, dl))
        b = ric.solve(ctx, range(1, 9), np.zeros(6), (sig, dl))
        _assert_same(a, b, 1e-8)
        lead = ric._ric_ws[8].LEAD
        if trial == 2:
            assert list(lead[3:]) == [3] * 5
        else:
            assert list(lead) == list(range(8))


@pytest.mark.parametrize("horizon", [6, 15])
def test_dead_actuators_and_binding_limits(horizon):
    """Dead actuators (sigma 0, designed at min_sigma = 1e-6) with binding limits make the
    active-set system ill-conditioned (the KKT matrix's condition number reaches 1e14 here): the
    active set's answer is polished on its final active set, and equals DAQP's to 1e-8 (without
    the polish it was 1e-5 off at horizon 15)."""
    cond, ric = _banks(horizon)
    rng = np.random.default_rng(horizon)
    binding = 0
    for trial in range(8):
        o = _binding_obs(rng) if trial % 2 else _small_obs(rng)
        sig = rng.uniform(0.0, 1.0, (8, 6))
        sig[rng.random((8, 6)) < 0.3] = 0.0
        dl = rng.normal(0, [0.003, 0.002, 80, 80, 80, 80], (8, 6))
        ctx = cond.prepare(o, _preview(o, horizon, rng))
        a = cond.solve(ctx, range(1, 9), np.zeros(6), (sig, dl))
        b = ric.solve(ctx, range(1, 9), np.zeros(6), (sig, dl))
        _assert_same(a, b, 1e-8)
        binding += int(ric.binding.sum())
    assert binding >= 16


def test_warm_start_gives_the_cold_answer_in_fewer_iterations():
    """Along a slowly moving sequence of states with binding limits, starting each mode's active
    set from its last one gives the cold start's commands, in fewer active-set iterations."""
    warm, cold = (ControllerBank(VEH, 0.05, BankConfig(mpc=MPCConfig(horizon=10), compiled=True,
                                                       qp_method="riccati", active_set_warm_start=w))
                  for w in (True, False))
    assert warm.warm_start and not cold.warm_start
    rng = np.random.default_rng(5)
    o = _binding_obs(rng)
    dh = np.array([0.004, 0.0, 60, 60, 60, 60])
    it_w = it_c = 0
    for k in range(12):
        ok = replace(o, x=o.x * (1.0 - 0.02 * k), ref=o.ref * (1.0 + 0.03 * k))
        ctx = warm.prepare(ok)
        a, b = cold.solve(ctx, range(1, 9), dh), warm.solve(ctx, range(1, 9), dh)
        _assert_same(a, b, 1e-10)
        it_c += sum(r.iterations for r in a.values())
        it_w += sum(r.iterations for r in b.values())
        assert warm.binding.any()
    assert it_w < 0.8 * it_c


@pytest.mark.parametrize("horizon", [3, 10])
def test_front_steer_only_layout(horizon):
    """Without a rear steer (its column of B and of S zero, its command pinned at zero): the riccati
    bank equals the condensed one, limits inactive and binding."""
    veh = vehicle_preset(layout="front-steer-only")
    mpc = MPCConfig(horizon=horizon)
    cond = ControllerBank(veh, 0.05, BankConfig(mpc=mpc, compiled=True, qp_method="condensed"))
    ric = ControllerBank(veh, 0.05, BankConfig(mpc=mpc, compiled=True, qp_method="riccati"))
    assert ric.S[3, 1] == 0.0
    rng = np.random.default_rng(horizon)
    binding = 0
    for trial in range(6):
        o = _binding_obs(rng) if trial % 2 else _small_obs(rng)
        ctx = cond.prepare(o, _preview(o, horizon, rng))
        dh = rng.normal(0, [0.005, 0.0, 100, 100, 100, 100])
        a, b = cond.solve(ctx, range(1, 9), dh), ric.solve(ctx, range(1, 9), dh)
        np.testing.assert_array_equal(ric.binding, cond.binding)    # the same limits bind
        _assert_same(a, b, 1e-8)
        assert all(r.u[1] == 0.0 for r in b.values())
        binding += int(ric.binding.sum())
    assert binding >= 8


def test_soft_limits_off():
    cond, ric = _banks(6, soft_constraints=False)
    rng = np.random.default_rng(9)
    binding = 0
    for trial in range(6):
        o = _binding_obs(rng) if trial % 2 else _small_obs(rng)
        ctx = cond.prepare(o)
        dh = rng.normal(0, [0.005, 0.003, 100, 100, 100, 100])
        a, b = cond.solve(ctx, range(1, 9), dh), ric.solve(ctx, range(1, 9), dh)
        _assert_same(a, b, 1e-8)
        assert all(r.slack == 0.0 for r in b.values())
        binding += int(ric.binding.sum())
    assert binding > 0


def test_an_active_set_that_does_not_finish_hands_the_mode_to_daqp(monkeypatch):
    """The dual active set reports a solve it did not finish (here: one iteration allowed), and the
    bank then solves that mode's condensed QP with DAQP: the same commands."""
    cond, ric = _banks(5)
    rng = np.random.default_rng(2)
    o = _binding_obs(rng)
    dh = np.zeros(6)
    ctx = cond.prepare(o)
    ric.solve(ctx, range(1, 9), dh)
    ws = ric._ric_ws[8]
    i = int(np.flatnonzero(ric.binding)[0])
    assert ws.active_set(i, ric.shared, max_iter=1)[0] == 1      # not converged
    assert ws.active_set(i, ric.shared)[0] == 0

    orig = riccati.RiccatiWorkspace.active_set
    monkeypatch.setattr(riccati.RiccatiWorkspace, "active_set",
                        lambda self, *a, **kw: orig(self, *a, **{**kw, "max_iter": 1}))
    calls = _count_daqp(monkeypatch, ric)
    assert not ric.warm_start               # (warm, this very problem would be solved at the start)
    a, b = cond.solve(ctx, range(1, 9), dh), ric.solve(ctx, range(1, 9), dh)
    _assert_same(a, b, 1e-8)
    assert len(calls) == int(ric.binding.sum()) > 0



@pytest.mark.parametrize("rear", [True, False])
def test_the_control_models_input_map_has_the_zeros_the_recursion_skips(rear):
    """The recursion's products skip B_xi's structural zeros (a wheel's slip ratio moved by its own
    torque only): every linearisation the bank makes (states up to the tyre limit, both
    frictions, both layouts, disturbance and preview) has them, so every mode is factorised."""
    veh = VEH if rear else vehicle_preset(layout="front-steer-only")
    ric = ControllerBank(veh, 0.05, BankConfig(mpc=MPCConfig(horizon=3), compiled=True, qp_method="riccati"))
    rng = np.random.default_rng(7)
    for trial in range(20):
        o = _binding_obs(rng) if trial % 2 else _small_obs(rng)
        dist = (rng.normal(0, 1e-3, 8), rng.normal(0, 1e-3, 8)) if trial % 3 == 0 else None
        ctx = ric.prepare(o, _preview(o, 3, rng), dist)
        B = ctx.model.B_xi
        assert all(B[i, a] == 0.0 for i in range(4, 8) for a in range(6) if a != i - 2)
        ric.solve(ctx, range(1, 9), np.zeros(6))
        assert (ric._ric_ws[8].LEAD >= 0).all()


def test_a_model_off_the_pattern_goes_whole_to_the_condensed_qp():
    """A step model whose B_xi is nonzero where the recursion's products skip (not the control
    model's; a user's, say): no mode is factorised, and the bank gives the condensed QP's commands."""
    cond, ric = _banks(4)
    rng = np.random.default_rng(11)
    for active in (False, True):
        o = _binding_obs(rng) if active else _small_obs(rng)
        ctx = cond.prepare(o)
        B = ctx.model.B_xi.copy()
        B[5, 2] = 1e-3 * B[4, 2]               # wheel fr's slip ratio moved by wheel fl's torque
        ctx = replace(ctx, model=replace(ctx.model, B_xi=B))
        dh = rng.normal(0, [0.005, 0.003, 100, 100, 100, 100])
        a, b = cond.solve(ctx, range(1, 9), dh), ric.solve(ctx, range(1, 9), dh)
        assert (ric._ric_ws[8].LEAD == -1).all() and ric.binding.all()
        _assert_same(a, b, 1e-8)


def test_the_rule_and_the_parameter():
    assert riccati.resolve_method("auto", 1) == "condensed"
    assert [riccati.resolve_method("auto", h) for h in (2, 5, 20)] == ["riccati"] * 3
    assert riccati.resolve_method("condensed", 20) == "condensed"
    assert ControllerBank(VEH, 0.05, BankConfig(mpc=MPCConfig(horizon=10))).qp_method == "riccati"
    with pytest.raises(ValueError, match="qp_method = 'dense' is not allowed"):
        BankConfig(qp_method="dense")
    c = make_controller("mmftcs", VEH, 0.05, horizon=2, qp_method="condensed")
    assert c.bank.qp_method == "condensed"
    with pytest.raises(ValueError, match="qp_method"):
        make_controller("mmftcs", VEH, 0.05, qp_method="dense")
