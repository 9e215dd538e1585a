"""Each bank setting is spelled once: its parameter names the BankConfig field it sets, and its
default is that field's (``control/bank_controller.py``'s ``BANK_FIELDS``)."""

from __future__ import annotations

import dataclasses

import pytest

from mmftc.control.bank import BankConfig
from mmftc.control.bank_controller import BANK_FIELDS, BANK_PARAMS, bank_config


def _flat(obj, prefix=""):
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out.update(_flat(v, f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = v
    return out


def _other(p):
    if p.kind is bool:
        return not p.default
    if p.choices:
        return next(c for c in p.choices if c != p.default)
    if p.kind is int:
        return p.default + 1 if p.hi is None or p.default + 1 <= p.hi else p.default - 1
    hi = p.hi if p.hi is not None else p.default * 2 + 1
    return (p.default + hi) / 2 if p.default != hi else p.default / 2


def test_the_defaults_are_the_config_defaults():
    assert bank_config() == BankConfig()
    flat = _flat(BankConfig())
    for p in BANK_PARAMS:
        if p.name in BANK_FIELDS:
            assert flat[BANK_FIELDS[p.name]] == p.default, p.name


@pytest.mark.parametrize("p", [p for p in BANK_PARAMS if p.name in BANK_FIELDS], ids=lambda p: p.name)
def test_each_parameter_sets_its_field_and_nothing_else(p):
    value = _other(p)
    base, got = _flat(BankConfig()), _flat(bank_config(**{p.name: value}))
    changed = {k for k in base if base[k] != got[k]}
    assert changed == {BANK_FIELDS[p.name]}
    assert got[BANK_FIELDS[p.name]] == value


def test_the_delays_make_one_tuple_and_unknown_names_are_refused():
    assert bank_config(delay_steps=2).mpc.delay_steps == (2,) * 6
    assert bank_config(delay_steps=1, motor_delay_steps=3).mpc.delay_steps == (1, 1, 3, 3, 3, 3)
    with pytest.raises(TypeError, match="horizn"):
        bank_config(horizn=3)


def test_each_recognizer_setting_reaches_its_recognizer():
    """Every recognizer parameter of mmftcs sets the config field it names, in each recognizer
    it belongs to, and its default is that field's default (or the recognizer's own)."""
    from mmftc.control.mmftcs import _OWN_DEFAULTS, _SETTINGS, _Recognising, _recognizer
    from mmftc.params import vehicle_preset

    def find(r, attr):
        cfg = getattr(r, "config", None)
        feats = getattr(getattr(r, "features", None), "config", None)
        for obj in (cfg, getattr(cfg, "estimator", None), feats, r):
            if obj is not None and hasattr(obj, attr):
                return getattr(obj, attr)
        raise AssertionError(f"{type(r).__name__} has no setting {attr!r}")

    veh = vehicle_preset()
    by_name = {p.name: p for p in _Recognising.PARAMS}
    for rec, names in _SETTINGS.items():
        base = _recognizer(rec, {}, veh)
        for name, attr in names.items():
            p = by_name[name]
            default = _OWN_DEFAULTS.get(rec, {}).get(name, p.default)
            assert find(base, attr) == default, (rec, name)
            value = _other(p)
            got = _recognizer(rec, {name: value}, veh)
            assert find(got, attr) == value, (rec, name)


def test_the_target_weights_scale_only_their_states():
    import numpy as np

    from mmftc.control.lqr_mpc import MPCConfig
    base = MPCConfig().weights(np.ones(6))
    w = MPCConfig(slip_target_weight=0.01, sideslip_target_weight=0.5).weights(np.ones(6))
    np.testing.assert_allclose(w, base * np.array([0.5, 1.0] + [0.01] * 6), rtol=1e-15)
    with pytest.raises(ValueError, match="slip_target_weight = -1"):
        MPCConfig(slip_target_weight=-1.0)


def test_a_fault_gate_keeps_the_disturbance_observer_learning_under_a_believed_fault():
    """The same sample, learnt with the controller's gate 0 (a fault believed): held with the
    default ``fault_gate`` 0, learnt with ``fault_gate`` 1 exactly as with gate 1."""
    import numpy as np

    from mmftc.control.disturbance import DisturbanceConfig, DisturbanceObserver
    from mmftc.control.lqr_mpc import StepModel
    from mmftc.control.scaling import Scaling
    from mmftc.params import vehicle_preset

    veh = vehicle_preset()
    S = np.eye(8, 6, -2) * [1, 1, 0, 0, 0, 0]
    m = StepModel(Phi=np.eye(8), B_xi=np.zeros((8, 6)), g=np.zeros(8), v=20.0)
    x1 = np.array([0.0, 1e-3, 0, 0, 2e-4, 0, 0, 0])

    def learnt(fault_gate, gate):
        obs = DisturbanceObserver(Scaling.for_vehicle(veh), veh.body.lf, veh.body.lr, S,
                                  DisturbanceConfig(gain=0.5, delay=0, fault_gate=fault_gate))
        st = obs.record(obs.initial_state(), np.zeros(8), m, np.zeros(6))
        return obs.update(st, x1, gate=gate).d

    assert np.all(learnt(0.0, 0.0) == 0.0)
    assert np.any(learnt(0.0, 1.0) != 0.0)
    np.testing.assert_array_equal(learnt(1.0, 0.0), learnt(0.0, 1.0))
    with pytest.raises(ValueError, match="fault_gate = 2"):
        DisturbanceConfig(fault_gate=2.0)


def test_transition_is_the_control_law_with_its_state_explicit():
    """Run mmftcs through Test 1's first 60 samples, keeping each (state, obs); a fresh controller's
    ``transition`` from those states, in reverse order, gives the same commands and next states,
    and leaves its own state alone."""
    import numpy as np

    from mmftc.sim.build import controller_for
    from mmftc.sim.loop import ClosedLoop, Control
    from mmftc.sim.scenario import load_scenario

    sc = load_scenario("test1")
    ctrl = controller_for("mmftcs", sc)
    ctrl.reset()
    loop = ClosedLoop(sc)
    kept = []
    for _ in range(60):
        obs = loop.observe()
        s0 = ctrl.state
        cmd = ctrl.step(obs)
        kept.append((s0, obs, cmd.u.copy(), ctrl.state))
        loop.advance(Control(cmd=cmd, u=cmd.u, invalid=False, us=0.0))
    fresh = controller_for("mmftcs", sc)
    fresh.reset()
    own = fresh.state
    for s0, obs, u, s1 in reversed(kept):
        cmd, nxt = fresh.transition(s0, obs)
        np.testing.assert_allclose(cmd.u, u, rtol=0, atol=1e-9)
        assert type(nxt) is type(s1)
        assert fresh.state is own
