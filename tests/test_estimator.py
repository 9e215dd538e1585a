"""The per-actuator fault estimator against known answers, on residual sequences made exactly."""

import numpy as np
import pytest

from mmftc.faults import ESTIMATE_KINDS, fault_kinds, kind_matches
from mmftc.recognizer.estimator import LOE, NORMAL, OFFSET, STUCK, FaultEstimator

Ts = 0.05
NOMINAL = np.array([0.02, 0.002, 200.0, 220.0, 180.0, 210.0])
SWING = np.array([0.02, 0.002, 150.0, 150.0, 150.0, 150.0])


def command(k):
    """A sine-steer-like command: every actuator swings at 0.5 Hz about its nominal value."""
    return NOMINAL + SWING * np.sin(2 * np.pi * 0.5 * k * Ts)


def run(deliver, n, noise=0.0, seed=0):
    """The estimates after each of n samples; ``deliver(k, u)`` is what the actuators deliver."""
    rng = np.random.default_rng(seed)
    est = FaultEstimator()
    sums = est.initial_state()
    out = []
    scale = est.config.scales()
    for k in range(n):
        u = command(k)
        r = deliver(k, u) - u + noise * scale * rng.standard_normal(6)
        sums = est.update(sums, r, u)
        out.append(est.estimate(sums))
    return out


def test_a_constant_loss_of_effectiveness_on_one_motor_is_recovered_within_half_a_second():
    sigma = np.ones(6)
    sigma[3] = 0.3
    ests = run(lambda k, u: sigma * u, 10)          # 10 samples = 0.5 s
    e = ests[-1]
    assert ESTIMATE_KINDS[e.kind[3]] == "loss_of_effectiveness"
    assert abs(e.sigma[3] - 0.3) <= 0.02 * 0.3
    assert e.faulty == (3,)
    assert all(s == 1.0 for i, s in enumerate(e.sigma) if i != 3)


def test_a_stuck_actuator_is_flagged_within_0_3_s():
    held = 260.0
    onset = 20

    def deliver(k, u):
        w = u.copy()
        if k >= onset:
            w[4] = held
        return w
    ests = run(deliver, onset + 6)                  # 6 samples = 0.3 s
    assert not any(any(e.stuck) for e in ests[:onset])
    e = ests[-1]
    assert e.stuck[4] and ESTIMATE_KINDS[e.kind[4]] == "stuck"
    assert abs(e.delta[4] - held) < 0.01 * held and e.sigma[4] == 0.0
    assert e.faulty == (4,)


def test_an_offset_is_read_as_an_offset_and_ends_when_it_ends():
    def deliver(k, u):
        w = u.copy()
        if 10 <= k < 40:
            w[0] += np.radians(0.6)
        return w
    ests = run(deliver, 60)
    assert ESTIMATE_KINDS[ests[39].kind[0]] == "offset"
    assert abs(ests[39].delta[0] - np.radians(0.6)) < 0.02 * np.radians(0.6)
    assert ests[59].faulty == ()                    # forgotten within 20 samples of its end


def test_a_compensated_offset_stays_an_offset_once_the_command_stops_moving():
    """A 0.5 deg offset on the front steer, read under the sine; then the controller compensates it
    (the command holds -Delta, the steer delivers 0) for 2 s.  A window of a steady command cannot
    tell the offset from a dead steer (sigma = 0): without the slope memory the estimate says
    "loss of effectiveness, sigma 0" at confidence 0.5; with it, the offset it was."""
    from mmftc.recognizer.estimator import EstimatorConfig
    D = np.radians(0.5)
    got = {}
    for memory in (EstimatorConfig().memory, 0.0):
        est = FaultEstimator(EstimatorConfig(memory=memory))
        s = est.initial_state()
        for k in range(80):
            u = command(k)
            if k >= 40:
                u[0] = -D
            w = u.copy()
            w[0] += D
            s = est.update(s, w - u, u)
        got[memory] = est.estimate(s)
    e = got[EstimatorConfig().memory]
    assert ESTIMATE_KINDS[e.kind[0]] == "offset" and e.confidence[0] > 0.9
    assert abs(e.delta[0] - D) < 0.01 * D and e.sigma[0] == 1.0
    assert ESTIMATE_KINDS[got[0.0].kind[0]] != "offset" and got[0.0].confidence[0] < 0.6


def test_a_change_restarts_the_window_and_is_read_at_once():
    """sigma = 0.3 on one motor from sample 20 under the sine: with the window restarted at the
    change, the estimate reads it exactly 3 samples (0.15 s) after the onset; without the restart
    the mixed window reads an offset for 6 samples."""
    from mmftc.recognizer.estimator import EstimatorConfig
    first = {}
    for change in (EstimatorConfig().change, 0.0):
        est = FaultEstimator(EstimatorConfig(change=change))
        s = est.initial_state()
        for k in range(30):
            u = command(k)
            sig = np.ones(6)
            if k >= 20:
                sig[3] = 0.3
            s = est.update(s, sig * u - u, u)
            e = est.estimate(s)
            if k >= 20 and ESTIMATE_KINDS[e.kind[3]] == "loss_of_effectiveness" and abs(e.sigma[3] - 0.3) < 0.003:
                first.setdefault(change, k - 20)
    assert first[EstimatorConfig().change] <= 3 and first[0.0] >= 5


def test_no_fault_is_flagged_in_20_s_of_fault_free_driving():
    """Healthy actuators with residual noise of half the scale (the no-fault model mismatch)."""
    ests = run(lambda k, u: u, 400, noise=0.5)
    assert all(e.faulty == () for e in ests)


def test_a_command_near_zero_cannot_tell_loss_of_effectiveness_and_says_so():
    """An actuator asked for (almost) nothing delivers (almost) nothing either way."""
    est = FaultEstimator()
    sums = est.initial_state()
    for _ in range(40):
        u = np.array([1e-5, 0, 0.5, 0, 0, 0])
        sums = est.update(sums, 0.5 * u - u, u)     # sigma = 0.5 on every actuator
    e = est.estimate(sums)
    assert e.faulty == () and e.sigma == (1.0,) * 6
    fits = est.fits(est.sums(sums))
    assert np.all(est.distinct(fits.D[LOE]) < 0.01)


def test_degrees_and_kinds_are_consistent():
    est = FaultEstimator()
    sums = est.initial_state()
    rng = np.random.default_rng(3)
    for _ in range(30):
        u = rng.uniform(-300, 300, 6)
        sums = est.update(sums, rng.normal(0, 50, 6), u)
    deg = est.degrees(est.fits(est.sums(sums)))
    assert deg.shape == (4, 6) and np.allclose(deg.max(axis=0), 1.0) and np.all(deg >= 0)
    assert (NORMAL, LOE, OFFSET, STUCK) == (0, 1, 2, 3)


@pytest.mark.parametrize("sigma,delta,kinds", [
    ((1, 1, 1, 1, 1, 1), (0,) * 6, (0,) * 6),
    ((1, 1, 0.3, 1, 1, 1), (0,) * 6, (0, 0, 1, 0, 0, 0)),
    ((1, 1, 1, 1, 1, 1), (0.01, 0, 0, 0, 0, 0), (2, 0, 0, 0, 0, 0)),
    ((1, 1, 1, 0, 1, 1), (0, 0, 0, 250.0, 0, 0), (0, 0, 0, 3, 0, 0)),
    ((0, 1, 1, 1, 1, 1), (0,) * 6, (1, 0, 0, 0, 0, 0)),
])
def test_true_fault_kinds(sigma, delta, kinds):
    assert fault_kinds(sigma, delta) == kinds


def test_a_dead_actuator_is_both_loss_of_effectiveness_and_stuck_at_zero():
    assert kind_matches(1, 0.0, 0.0, 3) and kind_matches(1, 0.0, 0.0, 1)
    assert not kind_matches(1, 0.3, 0.0, 3)


def test_the_compiled_recognition_equals_the_numpy_reference():
    """EstimatingRecognizer with fastestimate.recognize against its numpy path, on 400 samples
    of random commands with loss of effectiveness, offsets and noise on random actuators."""
    from mmftc.recognizer.recognizer import Residual
    from mmftc.recognizer.residual import EstimatingRecognizer
    rng = np.random.default_rng(0)
    a, b = EstimatingRecognizer(compiled=True), EstimatingRecognizer(compiled=False)
    sa, sb = a.initial_state(), b.initial_state()
    unit = np.r_[1e-4, 1e-4, 1, 1, 1, 1]
    kinds = set()
    for _ in range(400):
        u = rng.uniform(-300, 300, 6) * unit
        sig = np.where(rng.random(6) < 0.3, rng.uniform(0, 1, 6), 1.0)
        r = (sig - 1) * u + np.where(rng.random(6) < 0.2, rng.normal(0, 50, 6) * unit, 0) + rng.normal(0, 2, 6) * unit
        res = Residual(r, u, rng.normal(0, 10, 6))
        ra, sa = a.recognize(sa, None, res)
        rb, sb = b.recognize(sb, None, res)
        np.testing.assert_allclose(ra.lambdas, rb.lambdas, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(ra.magnitudes[0], rb.magnitudes[0], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(ra.magnitudes[1], rb.magnitudes[1], rtol=1e-12, atol=1e-12)
        assert ra.estimate.kind == rb.estimate.kind and ra.estimate.stuck == rb.estimate.stuck
        np.testing.assert_allclose(ra.estimate.sigma, rb.estimate.sigma, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(ra.estimate.delta, rb.estimate.delta, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ra.estimate.confidence, rb.estimate.confidence, rtol=1e-12)
        kinds |= set(ra.estimate.kind)
    assert kinds == {0, 1, 2, 3}          # every hypothesis was the estimate somewhere


def test_a_single_stuck_wheel_in_the_lane_change():
    """The front-right motor stuck at 298 N·m from 2 s in the ISO 3888-2 lane change at 40 km/h:
    the MMFTCS names it within 0.5 s, and commands the other motors no more than the fault-oracle
    (told the true fault) does, plus 20 %."""
    import mmftc
    from mmftc.sim.metrics import fault_identification
    from mmftc.sim.scenario import parse_scenario, read_toml, shipped_dir

    d = read_toml(shipped_dir() / "iso3888-2-40kmh.toml")
    d["faults"] = [{"actuators": ["T_fr"], "kind": "stuck", "value": 298.0, "start": 2.0}]
    sc = parse_scenario(d)
    peak = {}
    for name in ("mmftcs", "fault-oracle"):
        tr = mmftc.simulate(sc, mmftc.make_controller(name, sc.vehicle, sc.Ts))
        after = tr["t"] >= 2.0
        peak[name] = max(np.abs(tr[f"u_{a}"][after]).max() for a in ("T_fl", "T_rl", "T_rr"))
        if name == "mmftcs":
            fi = fault_identification(tr)
            assert fi["fault_identified"] and fi["fault_identification_delay_s"] <= 0.5
            win = after & (tr["t"] <= 2.5 + 1e-9)
            named = (tr["est_stuck_T_fr"][win] == 1.0) & (np.abs(tr["est_delta_T_fr"][win] - 298.0) < 15.0)
            assert named.any()                 # stuck, at its value, within 0.5 s
    assert peak["mmftcs"] <= 1.2 * peak["fault-oracle"]


def test_the_deliverable_command_is_the_actuator_limits():
    """BankController.deliverable (plain floats, for speed) equals ActuatorLimits.saturate."""
    import mmftc
    from mmftc.control.bank_controller import BankControllerState
    veh = mmftc.vehicle_preset()
    c = mmftc.make_controller("mmftcs", veh, 0.05)
    rng = np.random.default_rng(5)
    for _ in range(200):
        u = rng.uniform(-1.5, 1.5, 6) * np.r_[0.6, 0.1, 900, 900, 900, 900]
        steer = rng.uniform(-0.6, 0.6, 2) * np.r_[1, 0.1]
        st = BankControllerState(observer=None, steer_prev=steer)
        np.testing.assert_array_equal(c.deliverable(st, u), veh.limits.saturate(u, np.r_[steer, 0, 0, 0, 0], 0.05))


def test_the_causal_fault_oracle_is_told_one_sample_late():
    """fault-oracle-causal (delay 1): up to and including the onset sample it has been told no
    fault, so it commands what the single MPC commands; the fault-oracle, told at once, already
    compensates at the onset sample; from the next sample on the causal one is told too."""
    import mmftc
    from mmftc.sim.scenario import parse_scenario, read_toml, shipped_dir

    d = read_toml(shipped_dir() / "step-steer-20.toml")
    d["duration"] = 1.5
    d.pop("steps", None)
    d["faults"] = [{"actuators": ["T_fl", "T_rl"], "kind": "loss_of_effectiveness", "sigma": 0.3, "start": 1.0}]
    sc = parse_scenario(d)
    u = {}
    for name in ("mpc", "fault-oracle", "fault-oracle-causal"):
        tr = mmftc.simulate(sc, mmftc.make_controller(name, sc.vehicle, sc.Ts))
        u[name] = tr.matrix([f"u_{a}" for a in ("delta_f", "delta_r", "T_fl", "T_fr", "T_rl", "T_rr")])
        t = tr["t"]
    k_on = int(np.flatnonzero(t >= 1.0 - 1e-9)[0])
    np.testing.assert_array_equal(u["fault-oracle-causal"][:k_on + 1], u["mpc"][:k_on + 1])
    assert np.abs(u["fault-oracle"][k_on, 2:] - u["mpc"][k_on, 2:]).max() > 10.0     # N·m
    # told at k_on + 1: it designs for the fault from then on, as the fault-oracle does
    assert np.abs(u["fault-oracle-causal"][k_on + 1, 2:] - u["mpc"][k_on + 1, 2:]).max() > 10.0
    assert mmftc.make_controller("fault-oracle-causal", sc.vehicle, sc.Ts).delay == 1


def test_the_fault_oracles_compensation_share_is_that_share_of_the_way_from_the_nominal_command():
    """``compensation_share`` s: every command the oracle sends is u_n + s (u - u_n), u the design
    for the fault it is told and u_n the normal design's on the same sample; without a fault the
    two are the same QP, so the run is the full oracle's to the bit; out of [0, 1] it is refused."""
    import mmftc
    from mmftc.sim.scenario import parse_scenario, read_toml, shipped_dir

    d = read_toml(shipped_dir() / "step-steer-20.toml")
    d["duration"] = 1.5
    d.pop("steps", None)
    free = parse_scenario(d)
    d["faults"] = [{"actuators": ["delta_f"], "kind": "loss_of_effectiveness", "sigma": 0.3, "start": 0.7}]
    sc = parse_scenario(d)
    cols = [f"u_{a}" for a in ("delta_f", "delta_r", "T_fl", "T_fr", "T_rl", "T_rr")]

    full = mmftc.simulate(free, mmftc.make_controller("fault-oracle-causal", free.vehicle, free.Ts))
    half = mmftc.simulate(free, mmftc.make_controller("fault-oracle-causal", free.vehicle, free.Ts,
                                                      compensation_share=0.5))
    np.testing.assert_array_equal(half.matrix(cols), full.matrix(cols))

    c = mmftc.make_controller("fault-oracle-causal", sc.vehicle, sc.Ts, compensation_share=0.25)
    seen = []
    nominal, combine = c._nominal, c.combine
    c._nominal = lambda ctx, dhat: seen.append(("n", np.array(nominal(ctx, dhat)))) or seen[-1][1]
    c.combine = lambda obs, res, rec: (lambda out: seen.append(("u", np.array(out[0]))) or out)(combine(obs, res, rec))
    tr = mmftc.simulate(sc, c)
    sent = tr.matrix(cols)
    us = [v for k, v in seen if k == "u"]
    ns = [v for k, v in seen if k == "n"]
    assert len(us) == len(ns) == len(sent)
    expect = np.array([n + 0.25 * (u - n) for u, n in zip(us, ns)])
    np.testing.assert_allclose(sent, expect, rtol=0, atol=1e-12)
    k_on = int(np.flatnonzero(tr["t"] >= 0.7 - 1e-9)[0])
    gap = np.abs(np.array(us) - np.array(ns))[k_on + 2:, 0]
    assert gap.max() > 0.005                            # the fault's steer compensation (rad) is there
    for bad in (-0.1, 1.5, True, "x"):
        with pytest.raises(ValueError, match="compensation_share"):
            mmftc.make_controller("fault-oracle", sc.vehicle, sc.Ts, compensation_share=bad)
