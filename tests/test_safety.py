"""The safety floor: the envelope's limits, the envelope in the QPs, the supervisor, and the floor
on a slippery road (docs/safety.md)."""

import math

import numpy as np
import pytest

import mmftc
from mmftc.cli import main
from mmftc.control.bank import BankConfig, ControllerBank
from mmftc.control.base import Observation
from mmftc.control.envelope import EnvelopeConfig, peak_slips, violation
from mmftc.control.lqr_mpc import MPCConfig
from mmftc.control.supervisor import SupervisorConfig, held_prediction, supervise
from mmftc.params import G, vehicle_preset
from mmftc.vehicle.tyre import peak_slip

VEH = vehicle_preset()


# --- the limits --------------------------------------------------------------------------------
def test_limits_are_the_envelope_of_the_docs():
    """gamma_lim = mu g / v exactly; beta_lim as set; the slip limits at most the stable ranges."""
    env = EnvelopeConfig()
    for mu, v in [(1.0, 20.0), (0.3, 15.0), (0.6, 25.0)]:
        lim = env.limits(VEH, mu, v)
        assert lim[1] == pytest.approx(mu * G / v, rel=1e-12)
        assert lim[0] == pytest.approx(math.radians(4.0))
        assert lim[2] <= VEH.stability.slip_angle_front and lim[3] <= VEH.stability.slip_angle_rear
        assert np.all(lim[4:] == pytest.approx(min(0.9 * VEH.stability.slip_ratio, 0.5 * peak_slips(VEH, mu)[1])))
    off = EnvelopeConfig(enabled=False).limits(VEH, 0.3, 20.0)
    assert np.isinf(off[:2]).all() and off[4] == VEH.stability.slip_ratio
    assert EnvelopeConfig(yaw_rate_margin=0.8).limits(VEH, 0.5, 10.0)[1] == pytest.approx(0.8 * 0.5 * G / 10.0)


def test_peak_slips_are_the_magic_formulas_peak():
    """The numerical peak equals the tyre's analytic peak slip at the same load (to the grid)."""
    fz = float(np.mean(VEH.body.static_loads()))
    a, k = peak_slips(VEH, 1.0)
    assert a == pytest.approx(float(peak_slip(VEH.tyre.lateral, fz)), rel=2e-3)
    assert k == pytest.approx(float(peak_slip(VEH.tyre.longitudinal, fz)), rel=2e-3)
    # in mmftc's tyre the road's mu scales peak and stiffness alike: the peak slip does not move
    assert peak_slips(VEH, 0.3)[0] == pytest.approx(a, rel=2e-3)


@pytest.mark.parametrize("field,value", [("beta_lim_deg", -1.0), ("beta_lim_deg", float("nan")),
                                         ("beta_lim_deg", 31.0), ("yaw_rate_margin", 0.0),
                                         ("kappa_fraction", 1.5), ("alpha_fraction", float("inf"))])
def test_bad_envelope_values_name_the_field(field, value):
    with pytest.raises(ValueError, match=f"EnvelopeConfig.{field} = .* is not allowed"):
        EnvelopeConfig(**{field: value})


@pytest.mark.parametrize("setting", ["beta_lim_deg=-1", "beta_lim_deg=nan", "beta_lim_deg=45",
                                     "yaw_rate_margin=0", "supervisor_tolerance=-0.1"])
def test_bad_envelope_parameter_on_the_command_line_is_exit_2(setting, tmp_path, capsys):
    assert main(["run", "step-steer-20", "--controller", "mmftcs", "--set", setting,
                 "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    name = setting.split("=")[0]
    assert name in err and "allowed" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_violation_is_the_relative_excess():
    lims = np.array([1.0, 2.0, 1, 1, 1, 1, 1, 1])
    X = np.zeros((2, 8))
    X[1, 1] = -3.0
    assert violation(X, lims) == pytest.approx(0.5)
    assert violation(np.zeros((2, 8)), lims) == pytest.approx(-1.0)


# --- the envelope in the QPs -------------------------------------------------------------------
def _spinning_obs(v=20.0, mu=0.3):
    """A yaw rate far above mu g / v asked for by the reference: without the envelope the LQR-MPC
    would follow it."""
    x = np.zeros(8)
    x[1] = 0.9 * mu * G / v
    ref = np.zeros(8)
    ref[1] = 3.0 * mu * G / v
    return Observation(k=5, t=0.25, x=x, ref=ref, v=v, v_ref=v, delta_driver=0.0, mu=mu, u_prev=np.zeros(6),
                       ax=0.0, ay=0.0, mode_signal=8)


def _predicted_gamma(bank, ctx, u):
    a, M = held_prediction(ctx.model.Phi, ctx.model.B_xi, ctx.model.g, ctx.xi0, bank.S, np.ones(6), np.zeros(6), 1)
    return float((a + M @ u)[0, 1])


@pytest.mark.parametrize("method", ["reference", "condensed", "riccati"])
def test_every_solve_path_holds_the_yaw_rate_limit(method):
    """One step of the nominal mode at a reference three times mu g / v: with the envelope the first
    predicted yaw rate stays at the limit (soft, so to a small slack), without it the QP follows
    the reference past it; the three solve paths agree."""
    obs = _spinning_obs()
    out = {}
    for on in (True, False):
        mpc = MPCConfig(horizon=2, envelope=EnvelopeConfig(enabled=on))
        cfg = BankConfig(mpc=mpc, compiled=method != "reference",
                         qp_method="condensed" if method == "reference" else method)
        bank = ControllerBank(VEH, 0.05, cfg)
        ctx = bank.prepare(obs)
        u = bank.solve(ctx, [8], np.zeros(6))[8].u
        out[on] = _predicted_gamma(bank, ctx, u)
    lim = 0.3 * G / 20.0
    assert out[True] <= lim * 1.01
    assert out[False] > lim * 1.05


def test_the_three_paths_give_one_command_when_the_envelope_binds():
    obs = _spinning_obs(v=15.0, mu=0.5)
    us = []
    for compiled, method in [(False, "condensed"), (True, "condensed"), (True, "riccati")]:
        bank = ControllerBank(VEH, 0.05, BankConfig(mpc=MPCConfig(horizon=3), compiled=compiled, qp_method=method))
        ctx = bank.prepare(obs)
        res = bank.solve(ctx, range(1, 9), np.zeros(6))
        us.append(np.array([res[m].u for m in range(1, 9)]))
    np.testing.assert_allclose(us[1], us[0], atol=1e-7 * np.abs(us[0]).max())
    np.testing.assert_allclose(us[2], us[0], atol=1e-7 * np.abs(us[0]).max())


# --- the supervisor ----------------------------------------------------------------------------
def _toy(a_val=0.0):
    """x(k+1) = a + u (one sample, the first state only; the other states have wide limits)."""
    a = np.zeros((1, 1, 8))
    a[0, 0, 0] = a_val
    M = np.zeros((1, 1, 8, 6))
    M[0, 0, 0, 0] = 1.0
    lims = np.full(8, 100.0)
    lims[0] = 1.0
    return a, M, lims


def test_supervisor_passes_a_command_inside_without_solving_the_nominal():
    a, M, lims = _toy()
    called = []
    d = supervise(np.r_[0.5, np.zeros(5)], lambda: called.append(1) or np.zeros(6), a, M, lims, SupervisorConfig())
    assert not d.active and d.theta == 1.0 and not called


def test_supervisor_takes_the_nearest_safe_command_on_the_segment():
    """u_m predicts 3, u_n 0, the limit 1 (tolerance 0): theta = 1/3 exactly."""
    a, M, lims = _toy()
    d = supervise(np.r_[3.0, np.zeros(5)], lambda: np.zeros(6), a, M, lims, SupervisorConfig(tolerance=0.0))
    assert d.active and not d.fallback
    assert d.theta == pytest.approx(1.0 / 3.0) and d.u[0] == pytest.approx(1.0)


def test_supervisor_keeps_the_less_violating_when_neither_is_safe():
    a, M, lims = _toy(a_val=2.0)              # the state is already beyond the limit
    # u_m brings it back more than u_n: u_m goes out, no intervention
    d = supervise(np.r_[-0.8, np.zeros(5)], lambda: np.r_[-0.2, np.zeros(5)], a, M, lims,
                  SupervisorConfig(tolerance=0.0))
    assert not d.active and d.u[0] == -0.8
    # u_m pushes further: the least violating point of the segment (here u_n itself), a fallback
    d = supervise(np.r_[1.0, np.zeros(5)], lambda: np.r_[-0.5, np.zeros(5)], a, M, lims,
                  SupervisorConfig(tolerance=0.0))
    assert d.active and d.fallback and d.theta == 0.0 and d.u[0] == -0.5


def test_supervisor_judges_a_command_by_its_worst_belief():
    """Under the controller's belief (sigma 0.1 on the first input) the command is inside; delivered
    whole by healthy actuators it is not: the supervisor steps in."""
    a, M, lims = _toy()
    M2 = np.concatenate([M * 0.1, M])
    a2 = np.concatenate([a, a])
    d = supervise(np.r_[5.0, np.zeros(5)], lambda: np.zeros(6), a2, M2, lims, SupervisorConfig(tolerance=0.0))
    assert d.active and d.u[0] == pytest.approx(1.0)


def test_held_prediction_is_the_model_stepped():
    rng = np.random.default_rng(1)
    Phi, B, g = rng.normal(0, 0.3, (8, 8)), rng.normal(0, 0.1, (8, 6)), rng.normal(0, 0.01, 8)
    S = np.zeros((8, 6))
    S[2, 0] = S[3, 1] = 1.0
    sig, dl, xi0, u = rng.uniform(0, 1, 6), rng.normal(0, 0.1, 6), rng.normal(0, 0.1, 8), rng.normal(0, 1, 6)
    a, M = held_prediction(Phi, B, g, xi0, S, sig, dl, 3)
    w = sig * u + dl
    xi = xi0
    for j in range(3):
        xi = Phi @ xi + B @ w + g
        np.testing.assert_allclose(a[j] + M[j] @ u, xi + S @ w, atol=1e-12)


def test_supervisor_parameter_switches_it_off(tmp_path):
    sc = mmftc.load_scenario("step-steer-20")
    on = mmftc.make_controller("mmftcs", sc.vehicle, sc.Ts)
    off = mmftc.make_controller("mmftcs", sc.vehicle, sc.Ts, supervisor=False)
    assert on.supervisor.enabled and not off.supervisor.enabled
    assert not mmftc.make_controller("mpc", sc.vehicle, sc.Ts).supervisor.enabled


# --- the floor, end to end (a short version of faults-lowmu's fault-free sine) ------------------
def test_on_snow_the_lqr_mpcs_are_no_worse_than_no_control():
    """A 1.14 deg sine at 20 m/s on snow (mu 0.3), 4 s: before the envelope and the friction-scaled
    slip targets the MPC's yaw-rate RMS was 1.6x the passive car's; now every LQR-MPC tracks better
    than no control, and keeps |gamma| within 1.02 mu g / v."""
    sc = mmftc.sim.scenario.parse_scenario({
        "name": "snow-sine", "Ts": 0.05, "duration": 4.0, "vehicle": {"surface": "snow"},
        "speed": {"initial": 20.0}, "road": {"mu": 0.3},
        "steer": {"kind": "sine", "angle_deg": 1.14, "frequency": 0.5, "start": 0.5}})
    rms = {}
    for name in ("passive", "mpc", "mmftcs"):
        t = mmftc.simulate(sc, mmftc.make_controller(name, sc.vehicle, sc.Ts))
        rms[name] = mmftc.compute_metrics(t)["yaw_rate_error_rms"]
        if name != "passive":
            assert np.abs(t["gamma"]).max() <= 1.02 * 0.3 * G / 20.0
    assert rms["mpc"] < rms["passive"] and rms["mmftcs"] < rms["passive"]


def test_supervisor_hands_back_over_its_recovery_time():
    """Both commands inside, the recovery allowing a share of 0.3: 0.3 of the MMFTCS's goes out."""
    a, M, lims = _toy()
    d = supervise(np.r_[0.5, np.zeros(5)], lambda: np.r_[0.1, np.zeros(5)], a, M, lims, SupervisorConfig(), 0.3)
    assert d.active and d.theta == pytest.approx(0.3) and d.u[0] == pytest.approx(0.1 + 0.3 * 0.4)
    with pytest.raises(ValueError, match="recovery_s"):
        SupervisorConfig(recovery_s=-1.0)


def test_recovery_rises_by_one_sample_over_the_recovery_time():
    """In a closed loop the share never rises faster than Ts / recovery_s a sample."""
    sc = mmftc.sim.scenario.parse_scenario({
        "name": "split", "Ts": 0.05, "duration": 3.0, "speed": {"initial": 20.0},
        "road": {"mu": 0.3}, "steer": {"kind": "sine", "angle_deg": 2.5, "frequency": 0.7, "start": 0.2},
        "faults": [{"actuators": ["delta_f"], "kind": "stuck", "start": 1.0}]})
    t = mmftc.simulate(sc, mmftc.make_controller("mmftcs", sc.vehicle, sc.Ts, supervisor_recovery_s=0.5))
    th = t["supervisor_theta"]
    assert np.all(np.diff(th) <= 0.05 / 0.5 + 1e-9)


# --- a split-mu road: the control model's tyres per wheel ---------------------------------------
def _split_obs(compiled_mu=(0.3, 0.9, 0.3, 0.9)):
    rng = np.random.default_rng(3)
    x = rng.normal(0, [0.005, 0.05, 0.01, 0.01, 0.02, 0.02, 0.02, 0.02])
    return Observation(k=5, t=0.25, x=x, ref=np.zeros(8), v=15.0, v_ref=15.0, delta_driver=0.0,
                       mu=float(np.mean(compiled_mu)), u_prev=np.zeros(6), ax=0.5, ay=2.0, mode_signal=8,
                       mu_wheels=np.array(compiled_mu))


def test_split_mu_linearisation_is_per_wheel_on_both_paths():
    """The compiled linearisation and the numpy reference agree with per-wheel friction, and the
    model differs from the mean-friction one (the low side's slip stiffness is the low road's)."""
    from dataclasses import replace
    obs = _split_obs()
    ctx = {}
    for compiled in (True, False):
        bank = ControllerBank(VEH, 0.05, BankConfig(compiled=compiled))
        ctx[compiled] = bank.prepare(obs)
    np.testing.assert_allclose(ctx[True].model.Phi, ctx[False].model.Phi, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ctx[True].model.B_xi, ctx[False].model.B_xi, rtol=1e-9, atol=1e-12)
    mean = ControllerBank(VEH, 0.05, BankConfig(compiled=True)).prepare(replace(obs, mu_wheels=None))
    assert not np.allclose(mean.model.Phi, ctx[True].model.Phi)
    # the envelope keeps the mean friction: the grip a split-mu car turns on
    np.testing.assert_allclose(ctx[True].lims, mean.lims)


@pytest.mark.parametrize("bad", [(0.3, 0.9, 0.3), (0.3, 0.9, 0.0, 0.9), (0.3, float("nan"), 0.3, 0.9)])
def test_bad_wheel_friction_makes_the_observation_unusable(bad):
    obs = _split_obs()
    from dataclasses import replace
    o = replace(obs, mu_wheels=np.array(bad))
    assert not o.valid and "mu_wheels" in o.problems()


def test_split_mu_lane_change_fault_free_keeps_the_wheels_in_the_stable_range():
    """faults-lowmu's fault-free split-mu ISO 3888-2 lane change at 40 km/h: with the mean friction in
    the model the MMFTCS's motors oscillated to a slip ratio of 0.54 (mpc 0.026); with the tyres per
    wheel every LQR-MPC keeps every wheel inside the stable range."""
    from pathlib import Path
    sc = mmftc.load_scenario(str(Path(__file__).resolve().parent.parent / "campaigns" / "lowmu"
                                 / "iso3888-2-40kmh-split-mu.toml"))
    for name in ("mpc", "mmftcs"):
        m = mmftc.compute_metrics(mmftc.simulate(sc, mmftc.make_controller(name, sc.vehicle, sc.Ts)))
        assert m["slip_ratio_max"] < 0.05 and m["slip_ratio_violation_s"] == 0.0


def test_reference_sideslip_falls_with_friction_squared():
    """'friction' (the default): the bicycle's steady-state sideslip times min(1, mu)^2; at mu >= 1
    the bicycle's exactly."""
    from mmftc.vehicle.model import ModelParams
    from mmftc.vehicle.reference import ReferenceConfig, reference
    for mu in (1.0, 0.6, 0.3):
        mp = ModelParams.from_vehicle(VEH, mu=mu)
        bic = reference(0.01, 20.0, 20.0, mu, mp, VEH.body, ReferenceConfig(sideslip="bicycle"), VEH.tyre)
        fr = reference(0.01, 20.0, 20.0, mu, mp, VEH.body, ReferenceConfig(), VEH.tyre)
        assert fr[0] == pytest.approx(min(mu, 1.0) ** 2 * bic[0], rel=1e-12)
        np.testing.assert_array_equal(fr[1:], bic[1:])
    with pytest.raises(ValueError, match="sideslip"):
        ReferenceConfig(sideslip="half")


# --- the tyres' torque bound ---------------------------------------------------------------------
def test_torque_limits_are_the_friction_ellipse_left_by_the_cornering_force():
    env = EnvelopeConfig()
    b = VEH.body
    fz = np.asarray(b.static_loads())
    t0 = env.torque_limits(VEH, 0.0, 0.0, np.full(4, 0.3))
    c = env.torque_friction
    np.testing.assert_allclose(t0, c * b.r * 0.3 * fz + b.r * b.rolling_resistance * fz)
    assert np.all(env.torque_limits(VEH, 0.0, 0.0, np.ones(4)) <= VEH.limits.torque_max)
    # cornering uses grip: the torque the tyres pass on falls; on a split road the grippy side
    # carries the axle's lateral force by its share of the grip
    ay = 2.0
    t1 = env.torque_limits(VEH, 0.0, ay, np.full(4, 0.3))
    assert np.all(t1 < env.torque_limits(VEH, 0.0, 0.0, np.full(4, 0.3)) + 1e-9)
    from mmftc.vehicle.plant import quasi_static_loads
    fzc = quasi_static_loads(0.0, ay, b)
    fy_front = b.m * ay * b.lr / (b.lf + b.lr) * fzc[0] / (fzc[0] + fzc[1])
    expect = c * b.r * np.sqrt((0.3 * fzc[0]) ** 2 - fy_front ** 2) + b.r * b.rolling_resistance * fzc[0]
    assert t1[0] == pytest.approx(expect, rel=1e-12)
    assert np.all(EnvelopeConfig(enabled=False).torque_limits(VEH, 0.0, ay, np.full(4, 0.3)) == VEH.limits.torque_max)


@pytest.mark.parametrize("compiled,method", [(False, "condensed"), (True, "condensed"), (True, "riccati")])
def test_a_stuck_offset_beyond_the_tyres_grip_is_cancelled_not_refused(compiled, method):
    """A rear motor stuck at +298 N·m on mu 0.3, where the tyre passes on about 250 N·m: the stuck
    mode may command -298 N·m (the motor's command range is its own), and what it delivers stays
    within what the tyre passes on."""
    obs = Observation(k=5, t=0.25, x=np.zeros(8), ref=np.zeros(8), v=15.0, v_ref=15.0, delta_driver=0.0,
                      mu=0.3, u_prev=np.zeros(6), ax=0.0, ay=0.0, mode_signal=4)
    bank = ControllerBank(VEH, 0.05, BankConfig(compiled=compiled, qp_method=method))
    ctx = bank.prepare(obs)
    lim = ctx.umax[8:]
    assert lim[2] < 298.36
    dh = np.r_[0.0, 0.0, 0.0, 0.0, 298.36, 0.0]
    sig, delta = np.ones((1, 6)), dh[None, :]
    u = bank.solve(ctx, [4], dh, (sig, delta))[4].u
    delivered = u + dh
    assert np.all(np.abs(delivered[2:]) <= lim + 1e-6)
    assert u[4] < -298.36 + lim[2] + 1e-6 and u[4] > -VEH.limits.torque_max


def test_supervisor_without_a_usable_nominal_command_counts_and_does_not_raise():
    a, M, lims = _toy()
    d = supervise(np.r_[3.0, np.zeros(5)], lambda: np.full(6, np.nan), a, M, lims, SupervisorConfig())
    assert d.fallback and d.u[0] == 3.0


def test_wheel_torque_steps_are_bounded_by_the_tyres_grip():
    """In a closed loop with the MMFTCS no wheel torque command moves by more than what its tyre
    passes on from one sample to the next (supervisor_torque_step = 1), and without the limit a
    larger step is possible: the front steer dead in the 40 km/h lane change on dry asphalt, where a
    wrong belief of stuck motors swung the inner wheels' torques by 1,800 N·m a sample."""
    from pathlib import Path
    from mmftc.campaign.spec import _base_scenario
    d, _ = _base_scenario("iso3888-2-40kmh", Path("."))
    d["faults"] = [{"actuators": ["delta_f"], "kind": "loss_of_effectiveness", "sigma": 0.0, "start": 2.0}]
    sc = mmftc.sim.scenario.parse_scenario(d)
    from mmftc.control.envelope import EnvelopeConfig as E
    for step in (1.0, 0.0):
        t = mmftc.simulate(sc, mmftc.make_controller("mmftcs", sc.vehicle, sc.Ts, supervisor_torque_step=step))
        T = t.matrix([f"u_T_{w}" for w in ("fl", "fr", "rl", "rr")])
        lim = np.array([E().torque_limits(sc.vehicle, ax, ay, np.ones(4)) for ax, ay in zip(t["ax"], t["ay"])])
        jump = np.abs(np.diff(T, axis=0)) / lim[1:]
        if step:
            assert jump.max() <= 1.0 + 1e-9
            assert mmftc.compute_metrics(t)["slip_ratio_violation_s"] == 0.0
        else:
            assert jump.max() > 1.2


def test_the_compiled_check_is_the_supervisors_first_excess():
    """held_excess (the compiled path's first check) equals supervise's excess of the command held,
    states and wheel torques, to round-off."""
    from mmftc.control.supervisor import held_excess
    rng = np.random.default_rng(7)
    for s_rear in (1.0, 0.0):
        Phi, B, g = rng.normal(0, 0.3, (8, 8)), rng.normal(0, 0.1, (8, 6)), rng.normal(0, 0.01, 8)
        S = np.zeros((8, 6))
        S[2, 0], S[3, 1] = 1.0, s_rear
        sig, dl, xi0, u = rng.uniform(0, 1, 6), rng.normal(0, 0.1, 6), rng.normal(0, 0.1, 8), rng.normal(0, 1, 6)
        lims, tl = rng.uniform(0.05, 0.5, 8), rng.uniform(0.5, 2.0, 4)
        a, M = held_prediction(Phi, B, g, xi0, S, sig, dl, 3)
        A = np.concatenate([a.reshape(-1), np.zeros(4)])
        MM = np.concatenate([M.reshape(-1, 6), np.eye(6)[2:]])
        L = np.concatenate([np.tile(lims, 3), tl])
        expect = float(((np.abs(A + MM @ u) - L) / L).max())      # supervise's first excess
        assert held_excess(Phi, B, g, xi0, s_rear, sig, dl, 3, u, lims, tl) == pytest.approx(expect, abs=1e-12)
        d = supervise(u, lambda u=u: u, A, MM, L, SupervisorConfig(tolerance=1.0))
        if expect <= 1.0:
            assert d.excess == pytest.approx(expect, abs=1e-12)


def test_the_compiled_torque_bound_is_the_reference():
    from mmftc.vehicle import kernels
    env = EnvelopeConfig()
    out = np.empty(4)
    for ax, ay, mu in [(0.0, 0.0, (1, 1, 1, 1)), (1.5, -3.0, (0.3, 0.9, 0.3, 0.9)), (-2.0, 6.0, (0.5,) * 4)]:
        mu = np.asarray(mu, dtype=float)
        kernels.torque_limits(kernels.pack(VEH), ax, ay, mu, env.torque_friction, VEH.limits.torque_max, out)
        np.testing.assert_allclose(out, env.torque_limits(VEH, ax, ay, mu), rtol=1e-12)
