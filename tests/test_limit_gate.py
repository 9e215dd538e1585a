"""The residuals' gate near the friction limit (``recognizer.LimitGate``, ``Residual.trust``) and the
observer's step model without the slip-ratio disturbance (``ObserverConfig.slip_disturbance``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mmftc.params import G
from mmftc.recognizer.recognizer import LimitGate, Residual
from mmftc.recognizer.residual import EstimatingRecognizer, ResidualRecognizer


def test_the_gate_widens_linearly_between_start_and_full():
    g = LimitGate(start=0.4, full=0.7, widen=5.0)
    assert g.factor(0.0, 0.3 * G, 1.0) == 1.0                       # below start: trusted fully
    assert g.factor(0.0, 0.7 * G, 1.0) == pytest.approx(5.0)         # at full
    assert g.factor(0.0, 0.95 * G, 1.0) == pytest.approx(5.0)        # beyond: held at widen
    assert g.factor(0.0, 0.55 * G, 1.0) == pytest.approx(3.0)        # half way: (1 + widen) / 2
    # the grip use is the accelerations' magnitude over mu g: (3, 4) m/s^2 on mu 0.5 is 5 / 4.905
    assert g.factor(3.0, 4.0, 0.5) == pytest.approx(5.0)
    assert g.trust(0.0, 0.55 * G, 1.0) == pytest.approx(1.0 / 9.0)
    assert LimitGate().trust(0.0, 2 * G, 1.0) == 1.0                 # the default: off


@pytest.mark.parametrize("kw", [dict(start=0.7, full=0.4), dict(widen=0.5), dict(full=math.nan)])
def test_a_gate_out_of_range_is_refused_naming_the_field(kw):
    with pytest.raises(ValueError, match="LimitGate"):
        LimitGate(**kw)


def _samples(n=120, seed=3):
    rng = np.random.default_rng(seed)
    unit = np.r_[1e-3, 1e-3, 1, 1, 1, 1]
    for k in range(n):
        u = rng.uniform(-300, 300, 6) * unit
        sig = np.where((k > 40) & (np.arange(6) % 3 == 0), 0.4, 1.0)
        off = np.where((k > 80) & (np.arange(6) == 4), 60.0, 0.0)
        r = (sig - 1) * u + off + rng.normal(0, 3, 6) * unit
        yield r, u, rng.normal(0, 5, 6)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_trust_on_every_sample_is_the_residual_scales_widened_by_its_inverse_root(compiled):
    """Weighing every sample by t is the same recognition as residual scales 1 / sqrt(t) wider:
    weights, magnitudes and the estimate, compiled and numpy."""
    t = 0.16
    a = EstimatingRecognizer(compiled=compiled)
    b = EstimatingRecognizer(compiled=compiled).with_noise_scale((1 / math.sqrt(t), 1 / math.sqrt(t)))
    sa, sb = a.initial_state(), b.initial_state()
    for r, u, dh in _samples():
        ra, sa = a.recognize(sa, None, Residual(r, u, dh, t))
        rb, sb = b.recognize(sb, None, Residual(r, u, dh))
        np.testing.assert_allclose(ra.lambdas, rb.lambdas, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ra.magnitudes[0], rb.magnitudes[0], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(ra.magnitudes[1], rb.magnitudes[1], rtol=1e-9, atol=1e-9)
        assert ra.estimate.kind == rb.estimate.kind
        np.testing.assert_allclose(ra.estimate.delta, rb.estimate.delta, rtol=1e-9, atol=1e-9)


def test_the_residual_recognizer_weighs_a_sample_by_its_trust_too():
    t = 0.25
    a, b = ResidualRecognizer(), ResidualRecognizer().with_noise_scale((2.0, 2.0))
    sa, sb = a.initial_state(), b.initial_state()
    for r, u, dh in _samples(60):
        ra, sa = a.recognize(sa, None, Residual(r, u, dh, t))
        rb, sb = b.recognize(sb, None, Residual(r, u, dh))
        np.testing.assert_allclose(ra.lambdas, rb.lambdas, rtol=1e-9, atol=1e-12)


def test_the_compiled_recognition_equals_the_reference_under_a_varying_trust():
    rng = np.random.default_rng(5)
    a, b = EstimatingRecognizer(compiled=True), EstimatingRecognizer(compiled=False)
    sa, sb = a.initial_state(), b.initial_state()
    for r, u, dh in _samples(200, seed=9):
        res = Residual(r, u, dh, float(rng.uniform(0.02, 1.0)))
        ra, sa = a.recognize(sa, None, res)
        rb, sb = b.recognize(sb, None, res)
        np.testing.assert_allclose(ra.lambdas, rb.lambdas, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(ra.estimate.delta, rb.estimate.delta, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(sa.window, sb.window, rtol=0, atol=0)


def test_a_distrusted_sample_does_not_restart_the_window_it_would_restart_trusted():
    """The restart at a change weighs the newest sample's misfit by its trust."""
    from mmftc.recognizer.estimator import FaultEstimator
    est = FaultEstimator()
    w = est.initial_state().window
    for _ in range(5):
        w = est.push(w, np.zeros(6), np.full(6, 100.0))
    jump = np.r_[0, 0, 80.0, 0, 0, 0]          # 8 residual scales on one motor: 64 > change = 4
    trusted = est.restart(est.push(w, jump, np.full(6, 100.0)))
    gated = est.restart(est.push(w, jump, np.full(6, 100.0), 1 / 25))
    assert trusted[1:, 0, 2].sum() == 0.0 and gated[1:, 0, 2].sum() > 0.0


def _controller(**kw):
    from mmftc.sim.build import controller_for
    from mmftc.sim.scenario import load_scenario
    sc = load_scenario("sine-with-dwell-80kmh")
    return sc, controller_for("mmftcs", sc, **kw)


def test_the_trust_is_read_at_the_previous_samples_accelerations():
    from dataclasses import replace as dc_replace
    from mmftc.control.base import Observation
    _, c = _controller(limit_gate_widen=5.0)
    st = c.initial_state()
    obs = Observation(k=1, t=0.05, x=np.zeros(8), ref=np.zeros(8), v=22.2, v_ref=22.2, delta_driver=0.0, mu=1.0,
                      u_prev=np.zeros(6), ax=0.0, ay=0.9 * G)
    assert c.trust(st, obs) == pytest.approx(1 / 25)                    # first sample: its own
    assert c.trust(dc_replace(st, accel_prev=(0.0, 0.1 * G)), obs) == 1.0   # then the previous one's


def test_the_observer_predicts_without_the_slip_disturbance_only_where_asked():
    from mmftc.control.disturbance import DisturbanceState
    from mmftc.control.lqr_mpc import StepModel
    m = StepModel(Phi=np.eye(8), B_xi=np.zeros((8, 6)), g=np.arange(8.0), v=20.0)
    d = np.r_[0.1, 0.2, 0.3, 0.4, 1.0, 2.0, 3.0, 4.0]
    dst = DisturbanceState(d=d, y=np.zeros(8), waiting=())
    _, on = _controller()
    assert on._observer_model(m, dst) is m
    _, off = _controller(observer_slip_disturbance=False)
    np.testing.assert_array_equal(off._observer_model(m, dst).g, np.r_[0, 1, 2, 3, 3.0, 3.0, 3.0, 3.0])
    assert off._observer_model(m, None) is m


def test_the_gate_cuts_the_false_alarms_of_the_fault_free_sine_with_dwell():
    """The measured answer (docs/recognizer.md, "At the limit"): on the fault-free sine with dwell at
    80 km/h the most likely mode is a fault in 35 % of the samples by default, and in at most 10 %
    with the gate."""
    from mmftc.sim.loop import simulate
    from mmftc.sim.metrics import false_detection_share
    shares = {}
    for name, kw in (("default", {}), ("gated", dict(limit_gate_widen=5.0, observer_slip_disturbance=False))):
        sc, c = _controller(**kw)
        shares[name] = false_detection_share(simulate(sc, c))
    assert shares["default"] >= 0.3 and shares["gated"] <= 0.1, shares


def test_a_gate_whose_start_is_not_below_its_full_is_exit_2_naming_both(tmp_path, capsys):
    from mmftc.cli import main
    rc = main(["run", "step-steer-20", "--controller", "mmftcs", "--set", "limit_gate_start=0.8",
               "--set", "limit_gate_full=0.5", "--out", str(tmp_path / "o"), "-q", "--no-figure"])
    err = capsys.readouterr().err
    assert rc == 2 and "limit_gate_start = 0.8 and limit_gate_full = 0.5" in err and "Traceback" not in err
