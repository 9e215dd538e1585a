"""The MMFTCS, the residual recognizer, and a short version of the paper reproduction."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmftc.cli import main
from mmftc.control.registry import make_controller
from mmftc.faults import MOTOR_STUCK_DELTA, STEER_STUCK_DELTA
from mmftc.recognizer.recognizer import Recognizer, Residual
from mmftc.recognizer.residual import ResidualRecognizer
from mmftc.sim.loop import simulate
from mmftc.sim.metrics import METRIC_KEYS, compute_metrics
from mmftc.sim.scenario import load_scenario

U = np.array([0.03, 0.004, 300.0, 320.0, 280.0, 310.0])


def _steady(rec, residual, n=10):
    state = rec.initial_state()
    for _ in range(n):
        r, state = rec.recognize(state, None, Residual(residual, U))
    return r


@pytest.mark.parametrize("mode,residual", [
    (8, np.zeros(6)),
    (1, np.r_[0, 0, -0.9 * U[2:]]),
    (2, np.r_[-0.5 * U[:2], 0, 0, 0, 0]),
    (3, np.r_[-0.5 * U[:2], -0.9 * U[2:]]),
    (4, np.r_[0, 0, np.full(4, MOTOR_STUCK_DELTA)]),
    (5, np.r_[np.full(2, STEER_STUCK_DELTA), 0, 0, 0, 0]),
    (6, np.r_[-0.5 * U[:2], np.full(4, MOTOR_STUCK_DELTA)]),
    (7, np.r_[np.full(2, STEER_STUCK_DELTA), np.full(4, MOTOR_STUCK_DELTA)]),
])
def test_residual_recognizer_reads_each_mode_from_its_residual(mode, residual):
    r = _steady(ResidualRecognizer(), residual)
    assert r.mode == mode and r.lambdas[mode - 1] > 0.9


def test_zero_command_is_taken_as_healthy():
    rec = ResidualRecognizer()
    assert isinstance(rec, Recognizer)
    r, _ = rec.recognize(rec.initial_state(), None, Residual(np.zeros(6), np.zeros(6)))
    assert r.mode == 8


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1e4, 1e4), min_size=12, max_size=12))
def test_residual_weights_sum_to_one(v):
    rec = ResidualRecognizer()
    lam = rec.recognize(rec.initial_state(), None, Residual(np.array(v[:6]), np.array(v[6:])))[0].lambdas
    assert abs(lam.sum() - 1) < 1e-12 and np.all((lam >= 0) & (lam <= 1))


@pytest.fixture(scope="module")
def short_test1():
    sc = load_scenario("test1")
    sc = type(sc)(spec=sc.spec.model_copy(update={"steps": 100}), vehicle=sc.vehicle, steer=sc.steer,
                  faults=sc.faults, source=sc.source)
    return {c: simulate(sc, make_controller(c, sc.vehicle, sc.Ts)) for c in ("mmftcs", "mpc")}


def test_mmftcs_short_test1_regression(short_test1):
    """The first 100 samples of Test 1 (normal, mode 1, mode 4): bounds with some margin on
    what `mmftc paper` gives (docs/paper.md)."""
    m = compute_metrics(short_test1["mmftcs"])
    mpc = compute_metrics(short_test1["mpc"])
    assert m["stable"] and m["torque_limit_violation_s"] == 0 and m["slip_ratio_violation_s"] == 0
    assert m["mode_accuracy"] >= 0.9
    assert m["mode_detection_delay_s"] <= 0.2
    assert m["yaw_rate_error_rms"] < mpc["yaw_rate_error_rms"]
    # the largest error is at the fault-free turn-in, where both are (nearly: the estimate's first
    # samples give the other modes a little weight) the normal mode's LQR-MPC
    assert m["yaw_rate_error_max"] <= mpc["yaw_rate_error_max"] * (1 + 5e-3)
    lam = short_test1["mmftcs"].matrix([f"lambda_{i}" for i in range(1, 9)])
    np.testing.assert_allclose(lam.sum(axis=1), 1.0, atol=1e-12)


def test_blending_switches_more_smoothly_than_the_hard_switch():
    """Over Test 2's switches (samples 135, 245, 300) the blend's largest torque step at a switch is
    well below the hard switch's (docs/paper.md: about 330 against 510 N·m).  The blend itself, so
    both without the supervisor, whose torque-step limit bounds the hard switch's steps too."""
    from mmftc.sim.metrics import switching_jumps
    sc = load_scenario("test2")
    sc = type(sc)(spec=sc.spec.model_copy(update={"steps": 320}), vehicle=sc.vehicle, steer=sc.steer,
                  faults=sc.faults, source=sc.source)
    soft, hard = (switching_jumps(simulate(sc, make_controller(c, sc.vehicle, sc.Ts, supervisor=False)))
                  ["torque_jump_at_switch_max"] for c in ("mmftcs", "hard-switch"))
    assert soft < 0.85 * hard


def test_paper_command_writes_the_contract(tmp_path):
    assert main(["paper", "--out", str(tmp_path), "--controllers", "mmftcs,passive", "--steps", "40", "-q"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert set(s) == {"tests"} and set(s["tests"]) == {"test1", "test2"}
    for test in s["tests"].values():
        assert set(test) == {"mmftcs", "passive"}
        for m in test.values():
            assert tuple(m) == METRIC_KEYS
    assert test["passive"]["mode_accuracy"] is None and test["mmftcs"]["mode_accuracy"] is not None
    assert (tmp_path / "report.md").read_text().startswith("# The paper's Tests 1 and 2")
    assert (tmp_path / "figures" / "test2_mmftcs.png").stat().st_size > 10_000
    assert (tmp_path / "trajectories" / "test1_passive.csv").exists()


@pytest.mark.parametrize("name", ["mmftcs", "mmftcs-fuzzy", "mpc", "oracle", "hard-switch", "passive"])
def test_a_non_finite_measurement_holds_the_last_command(name):
    from mmftc.control.base import Observation
    from mmftc.params import vehicle_preset
    veh = vehicle_preset()
    c = make_controller(name, veh, 0.05)
    c.reset()
    x = np.array([0.0, 0.1, 0.02, 0.015, 0.001, 0.001, 0.001, 0.001])
    ok = Observation(k=0, t=0.0, x=x, ref=x, v=20.0, v_ref=20.0, delta_driver=0.02, mu=1.0, u_prev=np.zeros(6))
    u0 = c.step(ok).u
    bad = Observation(k=1, t=0.05, x=np.r_[np.nan, x[1:]], ref=x, v=20.0, v_ref=20.0, delta_driver=0.02,
                      mu=1.0, u_prev=u0)
    cmd = c.step(bad)
    assert cmd.status == 2 and np.array_equal(cmd.u, u0)


def test_paper_metrics_are_unchanged(tmp_path):
    """A guard for speed work: the first 80 samples of both tests give the metrics recorded in
    tests/golden/paper_80_steps.json (made by `mmftc paper --controllers
    mmftcs,mpc,hard-switch,oracle,passive --steps 80`; regenerated for the safety floor's
    supervisor, docs/safety.md) to 1e-9, timings aside."""
    from pathlib import Path
    from mmftc.paper import run_paper
    golden = json.loads((Path(__file__).parent / "golden" / "paper_80_steps.json").read_text())
    got = run_paper(tmp_path, ["mmftcs", "mpc", "hard-switch", "oracle", "passive"], steps=80, figures=False)
    for test, by in golden["tests"].items():
        for ctrl, m in by.items():
            for k, v in m.items():
                if k == "controller_step_us_median":
                    continue
                g = got["tests"][test][ctrl][k]
                if isinstance(v, float):
                    assert g == pytest.approx(v, rel=1e-9, abs=1e-12), (test, ctrl, k, g, v)
                else:
                    assert g == v, (test, ctrl, k, g, v)
    # extra.json: settled is the 0.5 s window's; a longer window leaves out more, so its maxima
    # are no larger; late (1 s) is the longest
    extra = json.loads((tmp_path / "extra.json").read_text())
    for test, by in extra["tests"].items():
        for ctrl, e in by.items():
            w = e["settled_by_window_s"]
            assert list(w) == ["0.25", "0.4", "0.5", "0.6", "0.75", "1"] and e["settled"] == w["0.5"]
            assert e["late"] == w["1"]
            for key in ("yaw_rate_error_max", "alpha_f_error_max"):
                vals = [w[k][key] for k in w]
                assert all(a >= b for a, b in zip(vals, vals[1:])), (test, ctrl, key, vals)


def test_the_bench_step_measurements_run():
    """Not a timing test: the step and its breakdown that `mmftc bench` measures run on the
    current interfaces (each part a positive time; the breakdown names every part)."""
    from mmftc.bench import _representative, _step_time, step_breakdown
    sc, obs, ctrl = _representative()
    assert _step_time(ctrl, obs, 3) > 0
    parts = step_breakdown(3)
    assert {"linearise", "observer_update", "recognizer", "eight_qps", "blend", "observer_record"} <= set(parts)
    assert all(v > 0 for k, v in parts.items() if k not in ("modes_needing_the_solver", "qp_method", "rest"))
    assert parts["rest"] >= 0 and parts["qp_method"] in ("condensed", "riccati")


def test_the_bench_kernel_floor_records_the_steps_kernels():
    """Not a timing test: `mmftc bench`'s kernel floor records the compiled calls of one MMFTCS step
    (linearise, the QPs of all modes, the recognizer, the observer's solve), times each alone,
    leaves every module's kernels in place and the controller's state as it was."""
    import numpy as np

    from mmftc.bench import _representative, kernel_floor
    from mmftc.vehicle import kernels
    sc, obs, ctrl = _representative()
    before = ctrl.snapshot()
    u0 = ctrl.step(obs).u
    ctrl.restore(before)
    lin = kernels.linearise
    res = kernel_floor(ctrl, obs, 3)
    parts, calls = res["mmftcs_step_kernel_floor_parts_us"], res["mmftcs_step_kernel_floor_calls"]
    assert {"vehicle.kernels.linearise", "recognizer.fastestimate.recognize",
            "control.observer.update_one"} <= set(parts)
    assert "control.riccati.unconstrained_all" in parts or ctrl.bank.qp_method == "condensed"
    assert all(v > 0 for v in parts.values()) and set(calls) == set(parts)
    assert res["mmftcs_step_kernel_floor_us"] == pytest.approx(sum(parts.values()))
    assert kernels.linearise is lin and np.linalg.solve.__module__.startswith("numpy")
    np.testing.assert_array_equal(ctrl.step(obs).u, u0)       # the same step from the same state


def test_sharpened_weights_keep_the_order_and_cut_the_unlikely():
    from mmftc.control.mmftcs import sharpen
    lam = np.array([0.8, 0.1, 0.1, 0.0])
    np.testing.assert_allclose(sharpen(lam, 2.0), np.array([0.64, 0.01, 0.01, 0.0]) / 0.66, rtol=1e-14)
    np.testing.assert_array_equal(sharpen(lam, 1.0), lam)
    assert np.argmax(sharpen(lam, 5.0)) == 0 and sharpen(lam, 5.0).sum() == pytest.approx(1.0)


def test_the_step_carries_every_field_of_its_state_values():
    """The step builds its new immutable values with their constructors, not ``dataclasses.replace``
    (speed, docs/performance.md): whatever a part does not change must be carried over, field by
    field.  Each part is given a value whose other fields are markers and must hand them on; a field
    added to one of these classes must be added where the step builds it (the lists below)."""
    import dataclasses

    from mmftc.control.bank_controller import BankControllerState
    from mmftc.control.disturbance import DisturbanceState
    from mmftc.control.observer import ObserverState
    from mmftc.recognizer.recognizer import Recognition
    from mmftc.bench import _representative

    # BankController._step, reference_path and _Recognising.recognise name these
    assert [f.name for f in dataclasses.fields(BankControllerState)] == [
        "observer", "recognizer", "weights", "steer_prev", "ref_prev", "disturbance", "u_last", "theta", "sent",
        "accel_prev"]
    # StuckFaultObserver.record, DisturbanceObserver.record
    assert [f.name for f in dataclasses.fields(ObserverState)] == ["delta_hat", "delta_raw", "equations", "pending"]
    assert [f.name for f in dataclasses.fields(DisturbanceState)] == ["d", "y", "pending", "waiting"]

    sc, obs, ctrl = _representative(sample=80)
    real = ctrl.state
    marks = {f.name: object() for f in dataclasses.fields(BankControllerState)}

    def marked(**keep):
        return BankControllerState(**{**marks, **keep})

    def carried(new, changed):
        for f in dataclasses.fields(new):
            if f.name not in changed:
                assert getattr(new, f.name) is marks[f.name], f.name

    new, _ = ctrl.reference_path(marked(ref_prev=real.ref_prev), obs)
    carried(new, {"ref_prev"})
    ost = ctrl.bank.observer.update(real.observer, obs.x)
    new, rec = ctrl.recognise(marked(recognizer=real.recognizer, weights=real.weights, steer_prev=real.steer_prev),
                              obs, ost)
    carried(new, {"recognizer", "weights", "steer_prev"})
    # the MMFTCS's recognition: its own weights as lambdas, every other field the recognizer's
    given = Recognition(**{f.name: object() for f in dataclasses.fields(Recognition)}
                        | {"lambdas": np.full(8, 0.125), "info": {"a": 1.0}})
    _, out = ctrl.blend_weights(None, given)
    for f in dataclasses.fields(Recognition):
        if f.name not in ("lambdas", "info"):
            assert getattr(out, f.name) is getattr(given, f.name), f.name
    assert out.info == {"a": 1.0, "degrees": given.lambdas}
    # the observers' records change only the pending sample
    u = np.zeros(6)
    o = ObserverState(**{f.name: object() for f in dataclasses.fields(ObserverState)})
    r = ctrl.bank.observer.record(o, np.zeros(8), "model", u)
    assert all(getattr(r, n) is getattr(o, n) for n in ("delta_hat", "delta_raw", "equations"))
    d = DisturbanceState(**{f.name: object() for f in dataclasses.fields(DisturbanceState)})
    r = ctrl.bank.disturbance.record(d, np.zeros(8), "model", u)
    assert all(getattr(r, n) is getattr(d, n) for n in ("d", "y", "waiting"))
    assert r.pending[1] == "model" and np.array_equal(r.pending[0], np.zeros(8))
