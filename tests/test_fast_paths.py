"""The step's short cuts (issue 28) against what they replace: the plain observation's vectorised
check against ``Observation.problems``, the MMFTCS's blend of the solve's arrays against its
blend of per-mode results, the recognizer's normalisation inside its kernel against
``normalise``, the compiled observer update against the numpy one, and the cached stacks of
estimated-sigma designs against ``ControllerBank.design``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmftc.control.base import OBSERVATION_LIMITS, Observation, Status
from mmftc.faults import MODES

_SPECIAL = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e6, -1e6, 1.5, -1.5, 60.0])


def _entry(scale: float):
    return st.one_of(st.floats(-2 * scale, 2 * scale, allow_nan=False), _SPECIAL)


def _obs(x, ref, u, scalars) -> Observation:
    v, v_ref, dd, mu, ax, ay, t = scalars
    return Observation(k=0, t=t, x=x, ref=ref, v=v, v_ref=v_ref, delta_driver=dd, mu=mu, u_prev=u, ax=ax, ay=ay)


@settings(max_examples=300, deadline=None)
@given(x=st.lists(_entry(1.6), min_size=8, max_size=8), ref=st.lists(_entry(1.6), min_size=8, max_size=8),
       u=st.lists(_entry(1.6), min_size=6, max_size=6),
       scalars=st.tuples(_entry(60.0), _entry(60.0), _entry(1.6), _entry(1.0), _entry(40.0), _entry(40.0),
                         _entry(10.0)))
def test_the_compiled_check_of_a_plain_observation_is_problems(x, ref, u, scalars):
    """``valid`` (the vectorised check where every array is a float array and no optional field is
    given) says what ``problems`` says, on entries in range, out of range, infinite and NaN."""
    obs = _obs(np.array(x), np.array(ref), np.array(u), scalars)
    assert obs.valid == (not obs.problems())


@pytest.mark.parametrize("change", [
    dict(x=np.zeros((8, 1))), dict(x=np.zeros(7)), dict(u_prev=np.zeros(6, dtype=np.float32) + 2.0),
    dict(u_prev=np.zeros(6, dtype=np.int64)), dict(x=[0.0] * 8), dict(ref=np.array(["a"] * 8, dtype=object)),
    dict(mu=0.0), dict(mu=True), dict(v=np.float32(101.0)), dict(t=-1.0), dict(ax=None),
    dict(mu_wheels=(0.5, 0.5, 0.5, 0.0)), dict(noise_scale=(1.0, 1.0)), dict(x_noise_std=np.zeros(8)),
])
def test_an_observation_the_vectorised_check_does_not_take_is_still_judged(change):
    """Other shapes, dtypes, layouts and the optional fields: the same answer as ``problems``."""
    base = dict(k=0, t=0.0, x=np.zeros(8), ref=np.zeros(8), v=20.0, v_ref=20.0, delta_driver=0.0, mu=1.0,
                u_prev=np.zeros(6))
    obs = Observation(**{**base, **change})
    assert obs.valid == (not obs.problems())


def test_the_limits_the_vectorised_check_reads_are_the_observations():
    from mmftc.control import base
    assert base._ARRAY_LIMITS.tolist() == [v for n in base._ARRAY_FIELDS for v in OBSERVATION_LIMITS[n].tolist()]
    ranges = base._SCALAR_RANGES
    assert ranges == tuple(OBSERVATION_LIMITS[n] for n in base._SCALAR_FIELDS)


def test_the_solutions_read_as_the_per_mode_results():
    from mmftc.control.bank import Solutions
    U = np.arange(48.0).reshape(8, 6)
    sol = Solutions(list(MODES), U, np.array([0, 1, 0, 0, 0, 0, 0, 0]), np.arange(8.0), np.arange(8))
    assert list(sol) == list(MODES) and len(sol) == 8 and set(sol.keys()) == set(MODES)
    r = sol[MODES[1]]
    assert r.status is Status.FALLBACK and r.slack == 1.0 and r.iterations == 1
    np.testing.assert_array_equal(r.u, U[1])
    assert max(x.status for x in sol.values()) == Status.FALLBACK == sol.worst
    with pytest.raises(KeyError):
        sol[99]


def test_the_mmftcs_blend_of_arrays_is_its_blend_of_results():
    """``combine`` on the compiled solve's arrays gives what it gives on the same results as a dict."""
    from mmftc.bench import _representative
    from mmftc.control.bank import Solutions
    from mmftc.control.mmftcs import MMFTCSController
    sc, obs, ctrl = _representative()
    assert isinstance(ctrl, MMFTCSController)
    state = ctrl.state
    bank = ctrl.bank
    _, path = ctrl.reference_path(state, obs)
    ost = bank.observer.update(state.observer, obs.x)
    _, rec = ctrl.recognise(state, obs, ost)
    ctx = bank.prepare(obs, path, (state.disturbance.d, state.disturbance.y))
    sol = bank.solve(ctx, MODES, ost.delta_hat, ctrl.magnitudes(obs, rec, MODES))
    assert isinstance(sol, Solutions)
    u1, s1, i1 = ctrl.combine(obs, sol, rec)
    u2, s2, i2 = ctrl.combine(obs, dict(sol.items()), rec)
    np.testing.assert_allclose(u1, u2, rtol=1e-14, atol=1e-12)     # a dot product, not the loop's order
    assert s1 == s2 and i1.keys() == i2.keys()
    assert all(i1[k] == pytest.approx(i2[k], rel=1e-14, abs=1e-14) for k in i1)


def test_the_kernel_normalises_theta_as_normalise_does():
    """The estimating recognizer's kernel gives lambda = ``normalise(theta)`` bit for bit, on the
    samples of a run with faults, and uniform weights where every theta is zero."""
    from mmftc.recognizer import fastestimate
    from mmftc.recognizer.estimator import EstimateOut, SlopeMemory
    from mmftc.recognizer.recognizer import Residual, normalise
    from mmftc.recognizer.residual import EstimatingRecognizer
    rec = EstimatingRecognizer(compiled=True)
    state = rec.initial_state()
    rng = np.random.default_rng(1)
    unit = np.r_[1e-4, 1e-4, 1, 1, 1, 1]
    for _ in range(100):
        u = rng.uniform(-300, 300, 6) * unit
        r = np.where(rng.random(6) < 0.3, -0.5 * u, 0.0) + rng.normal(0, 2, 6) * unit
        out, state = rec.recognize(state, None, Residual(r, u, np.zeros(6)))
        theta = np.empty(8)
        args = [np.empty(6) for _ in range(5)]
        lam = np.empty(8)
        # the kernel's named tuples, passed as the recognizer passes them: plain tuples, by position
        fastestimate.recognize(state.window, r, u, 1.0, rec.estimator.scale, np.empty_like(state.window),
                               tuple(SlopeMemory(state.slope, state.info)), tuple(SlopeMemory(args[0], args[1])),
                               tuple(rec.design), np.zeros(6),
                               tuple(EstimateOut(theta, np.empty((8, 6)), np.empty((8, 6)),
                                                 np.empty(6, dtype=np.int64), *args[2:])), lam)
        np.testing.assert_array_equal(lam, normalise(theta))
    # every degree zero (a window that weighs nothing): uniform, as normalise gives
    zero = np.zeros(8)
    assert normalise(zero).tolist() == [1 / 8] * 8


def test_a_stack_of_estimated_designs_is_the_designs():
    """The cached stack for estimated sigmas holds, per row, ``design``'s Riccati solution for that
    row's sigma (rounded to SIGMA_STEP), and a repeated sample takes it from the cache."""
    from mmftc.bench import _representative
    sc, obs, ctrl = _representative()
    bank = ctrl.bank
    ctx = bank.prepare(obs)
    sig = np.ones((8, 6))
    sig[2, 2:] = 0.63                       # a fitted loss of effectiveness on the motors
    sig[5, 0] = 0.27
    dl = np.zeros((8, 6))
    bank._pp_cache.clear()
    bank._raw_cache.clear()
    a = bank.solve(ctx, MODES, np.zeros(6), (sig, dl))
    assert len(bank._pp_cache) == 1 and len(bank._raw_cache) == 1
    b = bank.solve(ctx, MODES, np.zeros(6), (sig, dl))         # the same sigmas: the stack by them
    assert len(bank._pp_cache) == 1 and len(bank._raw_cache) == 1
    bank._raw_cache.clear()
    c = bank.solve(ctx, MODES, np.zeros(6), (sig, dl))         # made again from the rounded designs
    for m in MODES:
        np.testing.assert_array_equal(a[m].u, b[m].u)
        np.testing.assert_array_equal(a[m].u, c[m].u)
    sig2 = sig.copy()
    sig2[2, 2:] = 0.6300001                 # other sigmas, the same rounded designs
    bank.solve(ctx, MODES, np.zeros(6), (sig2, dl))
    assert len(bank._pp_cache) == 1 and len(bank._raw_cache) == 2
    (stack,) = bank._pp_cache.values()
    for i, m in enumerate(MODES):
        if (np.maximum(sig[i], bank.config.mpc.min_sigma) != bank.controllers[m].problem.sigma).any():
            np.testing.assert_array_equal(stack[i], bank.design(m, ctx.v, ctx.mu, sig[i].tolist()).P)


def test_banks_of_the_same_design_share_their_lqr_designs_and_a_run_is_the_same_either_way(monkeypatch):
    """``bank.shared_design``: a second bank of the same car, period and MPC settings takes the first
    one's designs (the same read-only objects), one of other settings designs its own; a run with the
    process's designs shared is a run without them, to the bit; the cache holds at most
    SHARED_DESIGNS_MAX designs, the least recently used dropped first."""
    import mmftc
    from mmftc.control import bank as bankmod
    from mmftc.sim.scenario import load_scenario

    veh = mmftc.vehicle_preset()
    a = mmftc.make_controller("mmftcs", veh, 0.05).bank
    b = mmftc.make_controller("mmftcs", veh, 0.05).bank
    c = mmftc.make_controller("mmftcs", veh, 0.05, horizon=5).bank
    assert a._design_id == b._design_id != c._design_id
    assert mmftc.make_controller("mmftcs", veh, 0.04).bank._design_id != a._design_id
    da = a.design(2, 20.0, 1.0, [0.35, 1, 1, 1, 1, 1])
    assert b.design(2, 20.0, 1.0, [0.36, 1, 1, 1, 1, 1]) is da          # the same rounded sigma
    assert not da.P.flags.writeable
    assert c.design(2, 20.0, 1.0, [0.35, 1, 1, 1, 1, 1]) is not da

    sc = load_scenario("test1")
    cols = ["u_delta_f", "u_delta_r", "u_T_fl", "u_T_fr", "u_T_rl", "u_T_rr"]
    shared = mmftc.simulate(sc, mmftc.make_controller("mmftcs", sc.vehicle, sc.Ts)).matrix(cols)
    monkeypatch.setattr(bankmod, "_SHARED_DESIGNS", bankmod.OrderedDict())
    monkeypatch.setattr(bankmod, "SHARED_DESIGNS_MAX", 3)
    alone = mmftc.simulate(sc, mmftc.make_controller("mmftcs", sc.vehicle, sc.Ts)).matrix(cols)
    np.testing.assert_array_equal(alone, shared)
    assert len(bankmod._SHARED_DESIGNS) == 3
    d = mmftc.make_controller("mmftcs", veh, 0.05).bank
    first = next(iter(bankmod._SHARED_DESIGNS))
    d.design(1, 7.0, 0.5)
    assert first not in bankmod._SHARED_DESIGNS and len(bankmod._SHARED_DESIGNS) == 3


def test_the_compiled_observer_update_is_the_numpy_one():
    """``observer.update_one`` (one equation, the joint least squares) against the numpy update, on
    the observer states of a run with a stuck steer and motor offsets."""
    import dataclasses

    from mmftc.bench import _representative
    from mmftc.control.observer import StuckFaultObserver
    sc, obs, ctrl = _representative()
    fast = ctrl.bank.observer
    assert fast.compiled
    slow = StuckFaultObserver(fast.scaling, fast.u_max, fast.config, fast.S, compiled=False)
    st = ctrl.state.observer
    rng = np.random.default_rng(5)
    for _ in range(50):
        x = obs.x + rng.normal(0, 1e-3, 8)
        dh = rng.normal(0, 1, 6) * np.r_[1e-3, 1e-3, 50, 50, 50, 50]
        s0 = dataclasses.replace(st, delta_hat=dh)
        a, b = fast.update(s0, x), slow.update(s0, x)
        np.testing.assert_allclose(a.delta_raw, b.delta_raw, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.delta_hat, b.delta_hat, rtol=1e-9, atol=1e-12)
        (Ma, ra), = a.equations
        (Mb, rb), = b.equations
        np.testing.assert_allclose(Ma, Mb, rtol=1e-15, atol=0)
        np.testing.assert_allclose(ra, rb, rtol=1e-12, atol=1e-15)
    bad = obs.x.copy()
    bad[1] = np.nan                          # the kernel's factor fails: the numpy path's NaN offsets
    assert np.isnan(fast.update(st, bad).delta_raw).all() and np.isnan(slow.update(st, bad).delta_raw).all()
    for cfg in (dict(horizon=3), dict(structure="decoupled")):        # the numpy path, not the kernel
        other = dataclasses.replace(fast.config, **cfg)
        assert not StuckFaultObserver(fast.scaling, fast.u_max, other, fast.S).compiled


def test_the_compiled_observer_update_is_the_numpy_one_without_a_rear_steer():
    """The same on the front-steer-only layout (the rear steer's column of S zero, its offset held
    at zero by the Tikhonov term), on Test 2's manoeuvre and faults to 16 s."""
    import tomllib

    from mmftc.control.observer import StuckFaultObserver
    from mmftc.control.registry import make_controller
    from mmftc.sim.loop import simulate
    from mmftc.sim.scenario import parse_scenario, shipped_dir
    d = tomllib.loads((shipped_dir() / "test2.toml").read_text())
    d["vehicle"] = {**d.get("vehicle", {}), "layout": "front-steer-only"}
    d["steps"] = 320                        # to 16 s: the three faults (from 6.75, 12.25 and 15 s)
    sc = parse_scenario(d)
    ctrl = make_controller("mmftcs", sc.design_vehicle, sc.Ts)
    fast = ctrl.bank.observer
    assert fast.compiled and fast.S[3, 1] == 0.0
    slow = StuckFaultObserver(fast.scaling, fast.u_max, fast.config, fast.S, compiled=False)
    seen = []
    update = fast.update

    def both(state, x):
        a, b = update(state, x), slow.update(state, x)
        if state.pending is not None:
            np.testing.assert_allclose(a.delta_raw, b.delta_raw, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(a.delta_hat, b.delta_hat, rtol=1e-9, atol=1e-12)
            assert a.delta_raw[1] == 0.0 or abs(a.delta_raw[1]) < 1e-12
            seen.append(1)
        return a

    fast.update = both
    simulate(sc, ctrl)
    assert len(seen) >= 300
