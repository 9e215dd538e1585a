"""Three options of the fault estimate and the observer, each off by default and measured in
docs/estimation.md ("Options measured on transients"): the loss-of-effectiveness variants blended
(``estimate_variant_blend``), the persistence of "stuck at a value" (``estimate_persistence``) and
the decoupled observer (``observer_structure = "decoupled"``)."""

from __future__ import annotations

import numpy as np
import pytest

from mmftc.recognizer.estimator import STUCK, EstimatorConfig, FaultEstimator
from mmftc.recognizer.recognizer import Residual
from mmftc.recognizer.residual import EstimatingConfig, EstimatingRecognizer


def _config(**kw):
    est = {k: kw.pop(k) for k in ("persistence", "clearing") if k in kw}
    return EstimatingConfig(estimator=EstimatorConfig(**est), **kw)


def test_the_compiled_recognition_equals_the_reference_with_every_option_on():
    rng = np.random.default_rng(11)
    cfg = _config(persistence=0.5, variant_blend=True, clearing=2)
    a, b = EstimatingRecognizer(cfg, compiled=True), EstimatingRecognizer(cfg, compiled=False)
    sa, sb = a.initial_state(), b.initial_state()
    unit = np.r_[1e-3, 1e-3, 1, 1, 1, 1]
    kinds = set()
    for k in range(300):
        u = rng.uniform(-300, 300, 6) * unit
        sig = np.where((k // 40) % 3 == 1, np.r_[0.3, 1, 0.5, 1, 1, 0.2], 1.0)
        stuck = (k // 50) % 2 == 1
        r = (sig - 1) * u + rng.normal(0, 3, 6) * unit
        if (k // 30) % 2 == 1:                 # offsets that come and clear
            r[1] += 8e-3
            r[4] -= 60.0
        if stuck:
            r[3] = 150.0 - u[3]
        res = Residual(r, u, rng.normal(0, 5, 6), float(rng.uniform(0.1, 1.0)))
        ra, sa = a.recognize(sa, None, res)
        rb, sb = b.recognize(sb, None, res)
        np.testing.assert_allclose(ra.lambdas, rb.lambdas, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(ra.magnitudes[0], rb.magnitudes[0], rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(ra.magnitudes[1], rb.magnitudes[1], rtol=1e-10, atol=1e-10)
        assert ra.estimate.kind == rb.estimate.kind
        kinds |= set(ra.estimate.kind)
    assert {0, 1, 3} <= kinds


def test_a_blended_design_is_one_mix_of_the_typical_and_the_fitted_variant():
    """With the variants blended, the motors' LoE design (mode 1) is w sigma_typical + (1 - w)
    sigma_fitted with one w for the whole group, strictly between 0 and 1 where both variants
    explain the data (all four motors at Table 2's sigma, with noise)."""
    from mmftc.faults import MOTOR_LOE_SIGMA
    from mmftc.recognizer.estimator import LOE
    rng = np.random.default_rng(2)
    soft = EstimatingRecognizer(_config(variant_blend=True), compiled=False)
    est = soft.estimator
    st = soft.initial_state()
    unit = np.r_[1e-3, 1e-3, 1, 1, 1, 1]
    mixed = 0
    for _ in range(60):
        u = rng.uniform(100, 300, 6) * unit
        r = np.r_[0, 0, (MOTOR_LOE_SIGMA - 1) * u[2:]] + rng.normal(0, 4, 6) * unit
        rec, st = soft.recognize(st, None, Residual(r, u))
        fits = est.fits(est.sums(st), st)
        fitted = 1.0 + est.shrink(fits)[LOE, 2:] * fits.a[2:]
        got = rec.magnitudes[0][0, 2:]                  # mode 1: the motors in loss of effectiveness
        w = (got - fitted) / (MOTOR_LOE_SIGMA - fitted)
        np.testing.assert_allclose(w, w[0], atol=1e-9)
        assert -1e-12 <= w[0] <= 1 + 1e-12
        mixed += 0.01 < w[0] < 0.99
    assert mixed > 0


def test_stuck_read_from_one_sample_gets_no_weight_with_persistence():
    """A window restarted at a change holds one sample; 'stuck at a value' read from it alone is
    not believed with persistence on, and is from the second sample on."""
    est = FaultEstimator(EstimatorConfig(persistence=0.5))
    plain = FaultEstimator()
    s_p, s_0 = est.initial_state(), plain.initial_state()
    u = np.r_[0, 0, 200.0, 200, 200, 200]
    for k in range(8):                       # healthy, command moving
        uk = u * (1 + 0.3 * np.sin(k))
        s_p = est.update(s_p, np.zeros(6), uk)
        s_0 = plain.update(s_0, np.zeros(6), uk)
    uk = u * 1.4
    r = np.r_[0, 0, 50.0 - uk[2], 0, 0, 0]      # the front-left motor now delivers 50 N·m
    s_p, s_0 = est.update(s_p, r, uk), plain.update(s_0, r, uk)
    assert (s_p.window[1:, 0, 2] == 0).all()   # the change restarted its window
    assert est.persist(s_p)[2] == 0.0
    assert est.estimate(s_p).kind[2] != STUCK and est.shrink(est.fits(est.sums(s_p), s_p))[STUCK, 2] == 0.0
    uk = u * 0.8
    r = np.r_[0, 0, 50.0 - uk[2], 0, 0, 0]
    s_p = est.update(s_p, r, uk)
    assert est.persist(s_p)[2] == pytest.approx(1 - np.exp(-2.0))


def _observer(structure):
    from mmftc.control.lqr_mpc import step_model
    from mmftc.sim.build import controller_for
    from mmftc.sim.scenario import load_scenario
    sc = load_scenario("step-steer-20")
    bank = controller_for("mmftcs", sc, observer_structure=structure).bank
    return bank.observer, step_model(np.zeros(8), 20.0, bank.static_params(1.0), sc.Ts)


def _raw(obs, m, dx):
    xi, u = np.zeros(8), np.zeros(6)
    st = obs.record(obs.initial_state(), xi, m, u)
    return obs.update(st, m.Phi @ xi + m.g + dx).delta_raw


def test_the_decoupled_observer_reads_a_yaw_rate_error_as_no_motor_offset():
    """A yaw-rate error alone (no slip ratio moved): jointly it becomes a left-right torque
    difference, decoupled the motors read nothing; a slip-ratio error of one wheel is that wheel's
    torque in both."""
    joint, m = _observer("joint")
    dec, _ = _observer("decoupled")
    dg = np.zeros(8)
    dg[1] = 0.01                               # 0.01 rad/s of yaw rate the step model did not predict
    assert np.abs(_raw(joint, m, dg)[2:]).max() > 5.0
    assert np.abs(_raw(dec, m, dg)[2:]).max() < 1e-6
    # the front-left wheel's slip ratio as a 100 N·m offset would move it
    w = np.r_[0, 0, 100.0, 0, 0, 0]
    dk = (m.B_xi + dec.S) @ w
    np.testing.assert_allclose(_raw(dec, m, dk), w, atol=1e-3)
    np.testing.assert_allclose(_raw(joint, m, dk), w, atol=1e-3)


def test_an_unknown_observer_structure_is_refused():
    from mmftc.control.observer import ObserverConfig
    with pytest.raises(ValueError, match="ObserverConfig.structure = 'both'"):
        ObserverConfig(structure="both")


def test_persistence_counts_the_excited_samples_and_holds_back_loss_of_effectiveness():
    """The turn-in case: the command rests at zero, then moves once, and the actuator delivers
    nothing of it.  From that one excited sample a loss of effectiveness to sigma 0 is not believed
    with persistence on (the estimate's sigma stays 1), and it is without."""
    from mmftc.recognizer.estimator import LOE
    est = FaultEstimator(EstimatorConfig(persistence=0.5))
    plain = FaultEstimator()
    sp, s0 = est.initial_state(), plain.initial_state()
    for _ in range(4):                                   # at rest: present, not excited
        sp, s0 = est.update(sp, np.zeros(6), np.zeros(6)), plain.update(s0, np.zeros(6), np.zeros(6))
    u = np.r_[np.radians(0.5), 0, 0, 0, 0, 0]            # 10 residual scales of front steer
    r = -u                                               # delivered: nothing
    sp, s0 = est.update(sp, r, u), plain.update(s0, r, u)
    assert (sp.window[:, 0, 0] > 0).sum() == 5 and est.persist(sp)[0] == 0.0
    assert est.shrink(est.fits(est.sums(sp), sp))[LOE, 0] == 0.0
    assert est.estimate(sp).sigma[0] == 1.0
    assert plain.estimate(s0).kind[0] == LOE and plain.estimate(s0).sigma[0] < 0.1
    sp = est.update(sp, 1.5 * r, 1.5 * u)                # a second excited sample
    assert est.persist(sp)[0] == pytest.approx(1 - np.exp(-2.0))


def _feed(est, samples):
    state = est.initial_state()
    for u, r in samples:
        state = est.update(state, np.r_[r, 0, 0, 0, 0, 0], np.r_[u, 0, 0, 0, 0, 0])
    return state


def test_a_cleared_offset_restarts_the_window_instead_of_reading_stuck():
    """A front-steer offset of +0.6 deg (0.0106 rad) on a steady command of 0.0158 rad clears; the
    next two samples deliver what is asked (0.0158, then 0.0226: residuals 0.001 and -0.0005, what
    the observer read in the transients campaign's clearing step).  Without the clearing rule the
    window mixes the two and reads the steer stuck at 0.022 rad (the sigma = 0 design then stops
    it); with ``clearing = 2`` the window restarts from those two samples and reads normal; one
    such sample alone, or a fault that goes on, restarts nothing."""
    off = [(0.0158, 0.01063)] * 6
    clear = [(0.01581, 0.00101), (0.02258, -0.00049)]
    old = FaultEstimator(EstimatorConfig())
    new = FaultEstimator(EstimatorConfig(clearing=2))
    e_old = old.estimate(_feed(old, off + clear))
    assert e_old.kind[0] == STUCK and abs(e_old.delta[0] - 0.0221) < 1e-3
    st = _feed(new, off + clear)
    assert st.window[:2, 0, 0].tolist() == [1.0, 1.0] and not st.window[2:, 0, 0].any()
    assert new.estimate(st).kind[0] == 0
    one = _feed(new, off + clear[:1])                        # one normal sample: not yet a clearing
    assert one.window[:, 0, 0].all()
    going_on = _feed(new, off + [(0.0226, 0.0107), (0.0230, 0.0105)])
    assert going_on.window[:, 0, 0].all() and new.estimate(going_on).kind[0] == 2
    with pytest.raises(ValueError, match="clearing"):
        EstimatorConfig(clearing=5)
