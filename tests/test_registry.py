"""The controller registry (names, parameters, variants) and every controller's explicit state."""

import dataclasses
import json
import re

import numpy as np
import pytest

from mmftc.cli import main
from mmftc.control.base import Controller
from mmftc.control.registry import (controller_names, controller_params, entry, make_controller,
                                    parse_settings, resolve_params)
from mmftc.errors import UserInputError
from mmftc.sim.loop import simulate
from mmftc.sim.scenario import load_scenario


@pytest.fixture(scope="module")
def test1():
    return load_scenario("test1")


def test_the_registry_module_imports_no_controller():
    import subprocess
    import sys
    code = ("import sys, mmftc.control.registry as r; r.controller_names(); r.entry('mmftcs');"
            "print(any(m in sys.modules for m in ('mmftc.control.mmftcs', 'mmftc.control.baselines',"
            " 'mmftc.control.bank')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_variants_are_entries_with_fixed_settings(test1):
    fuzzy = make_controller("mmftcs-fuzzy", test1.vehicle, test1.Ts)
    plain = make_controller("mmftcs", test1.vehicle, test1.Ts)
    assert type(fuzzy) is type(plain)
    assert (fuzzy.name, plain.name) == ("mmftcs-fuzzy", "mmftcs")
    assert fuzzy.recognizer.name == "fuzzy" and plain.recognizer.name == "estimating"
    assert entry("mmftcs-fuzzy").fixed == {"recognizer": "fuzzy"}
    tracking = make_controller("mmftcs-fuzzy-tracking", test1.vehicle, test1.Ts)
    assert type(tracking) is type(plain) and tracking.recognizer.name == "fuzzy-tracking"
    # each recognizer's settings where it is the recognizer, and only there
    assert "fuzzy_weighting" in {p.name for p in controller_params("mmftcs-fuzzy")}
    assert "fuzzy_weighting" not in {p.name for p in controller_params("mmftcs")}
    assert "fuzzy_weighting" not in {p.name for p in controller_params("mmftcs-fuzzy-tracking")}
    c = make_controller("mmftcs-fuzzy", test1.vehicle, test1.Ts, fuzzy_weighting="power", fuzzy_power=3.0,
                        fuzzy_torque_scale=20.0)
    assert (c.recognizer.weighting, c.recognizer.power) == ("power", 3.0)
    assert c.recognizer.features.config.torque_scale == 20.0
    # the residual recognizer's settings are not offered where it is not the recognizer
    assert "fault_prior" in {p.name for p in controller_params("mmftcs")}
    assert "fault_prior" not in {p.name for p in controller_params("mmftcs-fuzzy")}
    with pytest.raises(UserInputError, match="'recognizer' is fixed"):
        make_controller("mmftcs-fuzzy", test1.vehicle, test1.Ts, recognizer="residual")


def test_parameters_reach_the_controller(test1):
    c = make_controller("mmftcs", test1.vehicle, test1.Ts, weight_filter=1.0, horizon=5, observer_filter_gain=0.3)
    assert c.weight_filter == 1.0
    assert c.bank.config.mpc.horizon == 5 and c.bank.config.observer.filter_gain == 0.3
    p = make_controller("passive", test1.vehicle, test1.Ts, speed_gain=2.0)
    assert p.speed_gain == 2.0
    # a recognizer's own default: the estimating MMFTCS hands over faster than the others
    defaults = {n: {q.name: q.default for q in controller_params(n)} for n in ("mmftcs", "mmftcs-typical",
                                                                               "mmftcs-fuzzy")}
    assert defaults["mmftcs"]["weight_filter"] == 0.8
    assert defaults["mmftcs-typical"]["weight_filter"] == defaults["mmftcs-fuzzy"]["weight_filter"] == 0.6
    for n in defaults:
        assert make_controller(n, test1.vehicle, test1.Ts).weight_filter == defaults[n]["weight_filter"]
        assert defaults[n]["stuck_steer_yaw"] == 5.0
    # the defaults are the config dataclasses' own
    d = resolve_params("mpc", {})
    assert d["horizon"] == 2 and d["Q"] == 1e4 and d["F"] == 10.0 and d["stiffness"] == "secant"


@pytest.mark.parametrize("params,match", [
    ({"no_such_param": 1}, "has no parameter 'no_such_param'; its parameters: weight_filter, weight_power, horizon"),
    ({"weight_filter": 0.0}, r"weight_filter = 0.0 is not allowed: must be a finite number > 0 and <= 1"),
    ({"weight_filter": float("nan")}, "weight_filter = nan is not allowed"),
    ({"weight_power": 0.5}, "weight_power = 0.5 is not allowed: must be a finite number >= 1 and <= 20"),
    ({"horizon": 2.5}, "horizon = 2.5 is not allowed: must be an integer >= 1 and <= 100"),
    ({"horizon": True}, "horizon = True is not allowed"),
    ({"soft_constraints": "yes"}, "soft_constraints = 'yes' is not allowed: must be true or false"),
    ({"stiffness": "tangent"}, "stiffness = 'tangent' is not allowed: must be one of 'secant', 'origin'"),
])
def test_bad_parameters_are_named(test1, params, match):
    with pytest.raises(UserInputError, match=match):
        make_controller("mmftcs", test1.vehicle, test1.Ts, **params)


@pytest.mark.parametrize("Ts", [0.0, -0.05, float("nan"), float("inf"), True])
def test_bad_sampling_period(test1, Ts):
    with pytest.raises(UserInputError, match="Ts = .* is not allowed"):
        make_controller("mpc", test1.vehicle, Ts)


def test_settings_from_the_command_line_are_typed():
    assert parse_settings("mmftcs", ["weight_filter=1", "horizon=5", "soft_constraints=false"]) == {
        "weight_filter": 1.0, "horizon": 5, "soft_constraints": False}
    with pytest.raises(UserInputError, match="must be PARAM=VALUE"):
        parse_settings("mmftcs", ["weight_filter"])
    with pytest.raises(UserInputError, match="horizon = 'five' is not allowed"):
        parse_settings("mmftcs", ["horizon=five"])


def _observations(sc, name, n):
    """The observations of the first n samples of a run of ``name`` (the closed loop's own)."""
    seen = []

    class Spy:
        def __init__(self, inner):
            self.inner, self.name, self.Ts = inner, inner.name, inner.Ts

        def reset(self):
            self.inner.reset()

        def step(self, obs):
            seen.append(obs)
            return self.inner.step(obs)

    short = type(sc)(spec=sc.spec.model_copy(update={"steps": n}), vehicle=sc.vehicle, steer=sc.steer,
                     faults=sc.faults, source=sc.source)
    simulate(short, Spy(make_controller(name, sc.vehicle, sc.Ts)))
    return seen


@pytest.mark.parametrize("name", controller_names())
def test_snapshot_and_restore_give_the_same_commands(test1, name):
    """A controller restored mid-run (at sample 70, after the first fault switch at 60) gives the
    same commands as the original; a fresh controller restored from that snapshot does too; the
    snapshot is not changed by the steps after it."""
    if name.startswith("test-"):
        pytest.skip("registered by another test")
    obs = _observations(test1, name, 110)
    a = make_controller(name, test1.vehicle, test1.Ts)
    assert isinstance(a, Controller)
    a.reset()
    for o in obs[:70]:
        a.step(o)
    snap = a.snapshot()
    snap_repr = repr(snap)
    first = [a.step(o).u for o in obs[70:]]
    assert repr(snap) == snap_repr                       # immutable: the steps made new state values
    a.restore(snap)
    again = [a.step(o).u for o in obs[70:]]
    b = make_controller(name, test1.vehicle, test1.Ts)
    b.restore(snap)
    other = [b.step(o).u for o in obs[70:]]
    np.testing.assert_allclose(again, first, rtol=0, atol=1e-9)
    np.testing.assert_allclose(other, first, rtol=0, atol=1e-9)
    # and the state really is the run state: where it holds anything, a fresh controller does not
    # give those commands
    c = make_controller(name, test1.vehicle, test1.Ts)
    if repr(snap) != repr(c.snapshot()):
        fresh = [c.step(o).u for o in obs[70:72]]
        # (a state may matter only where an observation cannot be used: the command it holds)
        bad = dataclasses.replace(obs[70], u_prev=np.full(6, np.nan))
        a.restore(snap)
        held = make_controller(name, test1.vehicle, test1.Ts).step(bad).u
        assert not (np.allclose(fresh, first[:2], rtol=0, atol=1e-9)
                    and np.allclose(held, a.step(bad).u, rtol=0, atol=1e-9))


def test_run_with_set_and_controllers_params(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "step-steer-20", "--controller", "mmftcs", "--set", "weight_filter=1.0",
                 "--out", str(out), "--no-figure", "-q"]) == 0
    rec = json.loads((out / "metrics.json").read_text())
    assert rec["params"] == {"weight_filter": 1.0} and rec["metrics"]["stable"]
    capsys.readouterr()
    assert main(["run", "step-steer-20", "--controller", "mmftcs", "--set", "no_such_param=1",
                 "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "no parameter 'no_such_param'; its parameters: weight_filter, weight_power, horizon" in err[0]
    assert not (tmp_path / "x").exists()
    assert main(["controllers", "--params", "mmftcs"]) == 0
    text = capsys.readouterr().out
    assert re.search(r"weight_filter +default 0.8; a finite number > 0 and <= 1", text)
    assert "fixed: recognizer = 'estimating'" in text
    assert main(["controllers", "--params", "nope"]) == 2


def test_paper_set_applies_to_the_controllers_that_have_it(tmp_path, capsys):
    from mmftc.cli import _settings_for
    got = _settings_for(["mmftcs", "mpc", "passive"], ["horizon=3", "mmftcs:weight_filter=1.0"])
    assert got == {"mmftcs": {"horizon": 3, "weight_filter": 1.0}, "mpc": {"horizon": 3}}
    with pytest.raises(UserInputError, match="no controller of this run has a parameter 'weight_filter'"):
        _settings_for(["mpc", "passive"], ["weight_filter=1.0"])
    with pytest.raises(UserInputError, match="controller 'oracle' is not in this run"):
        _settings_for(["mpc"], ["oracle:horizon=3"])
