"""Other cars (presets), the front-steer-only layout, the controllers' own model of the car
([controller]) and offset-free tracking (issue 15): known answers and the behaviour asked for."""

import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from mmftc import _jit
from mmftc.campaign.spec import expand, parse_campaign
from mmftc.control.bank import BankConfig, ControllerBank
from mmftc.control.base import Observation
from mmftc.control.disturbance import DisturbanceConfig, DisturbanceObserver
from mmftc.control.lqr_mpc import StepModel
from mmftc.control.registry import make_controller
from mmftc.control.scaling import Scaling
from mmftc.errors import UserInputError
from mmftc.faults import classify, resolve_actuators, typical_modes
from mmftc.params import G, PRESETS, TYRE_SETS, vehicle_preset
from mmftc.recognizer.residual import EstimatingRecognizer, ResidualRecognizer
from mmftc.recognizer.recognizer import Residual
from mmftc.sim.loop import simulate
from mmftc.sim.metrics import steady_yaw_rate_error
from mmftc.sim.scenario import parse_scenario, shipped_dir
from mmftc.vehicle import kernels as K
from mmftc.vehicle.model import ModelParams, linearise_discretise
from mmftc.vehicle.plant import Plant
from mmftc.vehicle.tyre import slip_stiffness


def _scenario(name="step-steer-20", **tables):
    d = tomllib.loads((shipped_dir() / f"{name}.toml").read_text())
    for k, v in tables.items():
        d[k] = dict(d.get(k, {}), **v)
    return parse_scenario(d)


# --- presets and their tyres ----------------------------------------------------------------
def test_the_presets_span_the_asked_mass_classes():
    assert PRESETS == ("ddev-compact", "ddev-midsize", "ddev-suv")
    m = {p: vehicle_preset(p).body.m for p in PRESETS}
    assert 1100 < m["ddev-compact"] < 1300 and m["ddev-midsize"] == 1610.0 and 2200 < m["ddev-suv"] < 2400


@pytest.mark.parametrize("tyre", ["205/60R15", "265/70R18"])
def test_published_tyre_laws_are_kept(tyre):
    """Longitudinally eq. (4) is MF 5.2's K_x law itself; laterally the MF cornering stiffness
    law exactly at Fz0 and within 1.1 % from 0.4 to 1.6 Fz0."""
    pj = TYRE_SETS[tyre]
    t = pj.dry()
    for fz in (2000.0, pj.Fz0, 7000.0):
        dfz = (fz - pj.Fz0) / pj.Fz0
        kx = fz * (pj.pKx1 + pj.pKx2 * dfz) * math.exp(pj.pKx3 * dfz)
        assert float(slip_stiffness(t.longitudinal, fz, t.longitudinal.D)) == pytest.approx(kx, rel=1e-12)
    ky = lambda fz: slip_stiffness(t.lateral, fz, t.lateral.D)   # noqa: E731
    assert float(ky(pj.Fz0)) == pytest.approx(float(pj.cornering_stiffness(pj.Fz0)), rel=1e-12)
    fz = np.linspace(0.4, 1.6, 25) * pj.Fz0
    assert np.max(np.abs(ky(fz) / pj.cornering_stiffness(fz) - 1.0)) < 0.011
    assert (pj.pCy1, pj.pDy1, pj.pEy1) == (t.lateral.C, t.lateral.D, t.lateral.E)


def test_compact_understeer_gradient_by_hand():
    """K = m/L^2 (l_r/C_f - l_f/C_r) with the axle stiffnesses from the 205/60R15's MF 6.1 law at
    the static loads, worked out here from the published numbers: the model's within 1 %
    (its stiffness law is a fit of the MF law, docs/interpretations.md)."""
    m, lf, lr = 1225.9, 0.884, 1.509
    L = lf + lr
    fz_f, fz_r = m * G * lr / (2 * L), m * G * lf / (2 * L)
    cy = lambda fz: 15.324 * 4000.0 * math.sin(2.0005 * math.atan(fz / (1.715 * 4000.0)))  # noqa: E731
    K_hand = m / L ** 2 * (lr / (2 * cy(fz_f)) - lf / (2 * cy(fz_r)))
    mp = ModelParams.from_vehicle(vehicle_preset("ddev-compact"))
    assert 4.7e-4 < K_hand < 4.9e-4
    assert mp.understeer_gradient() == pytest.approx(K_hand, rel=0.01)


def test_other_surfaces_scale_a_published_tyre():
    """Wet, snow, ice: the MathWorks surface's shape, friction and stiffness relative to its dry set."""
    dry, snow = vehicle_preset("ddev-suv"), vehicle_preset("ddev-suv", "snow")
    assert snow.tyre.mu == pytest.approx(dry.tyre.mu * 0.3)
    assert snow.tyre.lateral.pK1 == pytest.approx(dry.tyre.lateral.pK1 * (5 * 2 * 0.3) / (10 * 1.9 * 1.0))
    assert vehicle_preset("ddev-midsize", "wet").tyre.longitudinal.B == 12.0


# --- the front-steer-only layout --------------------------------------------------------------
def test_front_steer_only_yaw_gain_is_the_bicycle_models_and_rear_commands_do_nothing():
    """Steady-state yaw rate of a 0.5 deg front steer: v/(L(1 + K v^2)) delta within 5 %; a
    rear-steer command of 1 deg changes nothing in the front-steer-only car (and much in the other)."""
    veh = vehicle_preset("ddev-compact", layout="front-steer-only")
    both = vehicle_preset("ddev-compact")
    mp = ModelParams.from_vehicle(veh)
    Kg = mp.understeer_gradient()
    d = math.radians(0.5)
    for v in (15.0, 25.0):
        out = {}
        for name, car, rear in (("fso", veh, 0.0), ("fso-rear", veh, math.radians(1.0)), ("both-rear", both,
                                                                                           math.radians(1.0))):
            p = Plant(car)
            s = p.initial_state(v)
            u = np.array([d, rear, 0, 0, 0, 0])
            u[2:] = car.body.r * (car.body.rolling_resistance * np.asarray(car.body.static_loads())
                                  + 0.5 * car.body.air_density * car.body.drag_area * v * v / 4)
            for _ in range(100):
                s = p.step(s, u, np.ones(4), 0.05)
            out[name] = s
        gamma = out["fso"][5]
        assert gamma == pytest.approx(v * d / (mp.L * (1 + Kg * v * v)), rel=0.05)
        np.testing.assert_array_equal(out["fso-rear"], out["fso"])
        assert abs(out["both-rear"][5] - gamma) > 0.5 * abs(gamma)


def test_front_steer_only_model_has_no_rear_steer_on_either_path():
    veh = vehicle_preset("ddev-midsize", layout="front-steer-only")
    mp = ModelParams.from_vehicle(veh)
    x = np.array([0.004, 0.12, 0.01, 0.008, 0.01, 0.012, 0.008, 0.009])
    Phi, Bxi, g = linearise_discretise(x, np.zeros(6), 20.0, mp, 0.05, compiled=False)
    assert np.all(Bxi[:, 1] == 0.0) and np.any(Bxi[:, 0] != 0.0)
    if _jit.AVAILABLE:
        out = np.empty((8, 8)), np.empty((8, 6)), np.empty(8), np.empty(8), np.empty(8), np.empty(2)
        K.linearise(K.pack(veh), x, 20.0, 0.0, 0.0, np.ones(4), 0.05, False, False, np.zeros(8), *out)
        mp0 = ModelParams.from_vehicle(veh, mu=1.0)
        Phi0, Bxi0, g0 = linearise_discretise(x, np.zeros(6), 20.0, mp0, 0.05, compiled=False)
        for a, b in ((Phi0, out[0]), (Bxi0, out[1]), (g0, out[2])):
            np.testing.assert_allclose(b, a, rtol=1e-11, atol=1e-13 * np.abs(a).max())
        assert out[5][1] == 0.0 and np.all(out[1][:, 1] == 0.0)


def test_front_steer_only_modes_faults_and_messages():
    modes = typical_modes("front-steer-only")
    assert sorted(modes) == list(range(1, 9))
    f5, f2 = modes[5].fault(), modes[2].fault()
    assert f5.delta[:2] == (modes[5].delta_steer, 0.0) and f2.sigma[:2] == (0.5, 1.0)
    assert classify(f5, layout="front-steer-only") == 5 and classify(f5) == 0
    assert resolve_actuators("steer", "front-steer-only") == (0,)
    assert resolve_actuators("all", "front-steer-only") == (0, 2, 3, 4, 5)
    with pytest.raises(UserInputError, match="no rear steer"):
        resolve_actuators("delta_r", "front-steer-only")
    with pytest.raises(UserInputError, match=r"faults\[0\].*'delta_r'.*no rear steer"):
        parse_scenario({**tomllib.loads((shipped_dir() / "step-steer-20.toml").read_text()),
                        "vehicle": {"layout": "front-steer-only"},
                        "faults": [{"actuators": "delta_r", "kind": "offset", "delta": 0.01, "start": 1.0}]})
    with pytest.raises(UserInputError, match=r"vehicle.layout = 'rear-only' is not allowed: must be one of "
                                             r"'front-and-rear-steer', 'front-steer-only'"):
        _scenario(vehicle={"layout": "rear-only"})
    sc = _scenario("test1", vehicle={"layout": "front-steer-only"})
    f = sc.faults.schedule.fault_at(6.5)           # mode 7: steer and motors stuck
    assert f.delta[1] == 0.0 and f.delta[0] > 0 and sc.faults.true_mode(6.5, f) == 7


def test_front_steer_only_stuck_front_steer_is_read_whole_and_recognised():
    """A +1 deg offset of the front steer (the issue's case): the observer reads it on delta_f
    alone, the estimate names an offset there, and the steer-stuck modes (5, 7) take the weight."""
    sc = _scenario(vehicle={"layout": "front-steer-only"}, steer={"angle_deg": 1.0})
    sc = parse_scenario({**sc.spec.model_dump(exclude_none=True), "duration": 4.0,
                         "faults": [{"actuators": "delta_f", "kind": "offset", "delta": math.radians(1.0),
                                     "start": 2.0}]})
    tr = simulate(sc, make_controller("mmftcs", sc.design_vehicle, sc.Ts))
    end = tr["t"] >= 3.5
    assert np.all(tr["dhat_delta_r"] == 0.0) and np.all(tr["u_delta_r"] == 0.0)
    assert np.mean(tr["dhat_delta_f"][end]) == pytest.approx(math.radians(1.0), rel=0.1)
    assert np.all(tr["est_kind_delta_f"][end] == 2) and np.all(tr["est_kind_delta_r"][end] == 0)
    assert np.mean((tr["lambda_5"] + tr["lambda_7"])[end]) > 0.8


FSO = (True, False, True, True, True, True)


def _feed(rec, n=8):
    st = rec.initial_state()
    d = typical_modes()[5].delta_steer
    for k in range(n):
        u = np.array([0.02 + 0.001 * k, 0.0, 50, 50, 50, 50])
        r = np.array([d, 0.0, 0, 0, 0, 0])          # the front steer offset as in mode 5, no rear residual
        res, st = rec.recognize(st, None, Residual(r, u, r))
    return res


def test_residual_recognizer_groups_have_the_cars_actuators():
    """The issue's case: the typical steer-stuck hypothesis expected both steers offset, so a front
    steer offset with the rear residual zero (there is no rear steer) never made mode 5; with the
    front-steer-only group it does."""
    assert _feed(ResidualRecognizer(actuated=FSO)).mode == 5
    assert _feed(ResidualRecognizer()).mode != 5


@pytest.mark.parametrize("compiled", [False, True] if _jit.AVAILABLE else [False])
def test_estimating_recognizer_leaves_the_absent_actuator_alone(compiled):
    res = _feed(EstimatingRecognizer(compiled=compiled, actuated=FSO))
    assert res.mode == 5 and res.estimate.kind[1] == 0
    assert np.all(res.magnitudes[0][:, 1] == 1.0) and np.all(res.magnitudes[1][:, 1] == 0.0)
    if compiled:
        ref = _feed(EstimatingRecognizer(compiled=False, actuated=FSO))
        np.testing.assert_allclose(res.lambdas, ref.lambdas, atol=1e-12)
        for a, b in zip(res.magnitudes, ref.magnitudes):
            np.testing.assert_allclose(a, b, atol=1e-12)


# --- the controllers' model apart from the car ------------------------------------------------
def test_controller_table_builds_the_design_vehicle():
    sc = _scenario(vehicle={"preset": "ddev-compact", "layout": "front-steer-only"},
                   controller={"vehicle": "ddev-midsize", "body": {"m": 1700.0}})
    assert sc.vehicle.name == "ddev-compact" and sc.design_vehicle.name == "ddev-midsize"
    assert sc.design_vehicle.body.m == 1700.0 and sc.design_vehicle.body.Iz == 2059.2
    assert sc.design_vehicle.limits == sc.vehicle.limits and sc.design_vehicle.layout == "front-steer-only"
    assert _scenario().design_vehicle is _scenario().vehicle or _scenario().controller_vehicle is None
    own = _scenario(vehicle={"preset": "ddev-suv"}, controller={"body": {"Iz": 4000.0}})
    assert own.design_vehicle.body.m == own.vehicle.body.m and own.design_vehicle.body.Iz == 4000.0
    with pytest.raises(UserInputError, match="controller.vehicle: unknown vehicle preset 'ddev-sub'.*ddev-suv"):
        _scenario(controller={"vehicle": "ddev-sub"})
    with pytest.raises(UserInputError, match="controller.body.mass is not a field"):
        _scenario(controller={"body": {"mass": 1.0}})
    with pytest.raises(UserInputError, match="controller.tyre = '195/65R15' is not allowed: must be one of "
                                             "'mathworks', '205/60R15', '265/70R18'"):
        _scenario(controller={"tyre": "195/65R15"})


@pytest.mark.parametrize("plant", ["ddev-compact", "ddev-suv"])
def test_offset_free_tracking_on_another_car(plant):
    """Designed on the midsize, driving the compact or the SUV: the steady yaw-rate error of a
    1.5 deg step steer at 20 m/s is below 2 % of the reference for mmftcs and mpc (and without
    the disturbance estimate the mpc's is not, on the compact)."""
    sc = _scenario(vehicle={"preset": plant}, controller={"vehicle": "ddev-midsize"})
    for name in ("mmftcs", "mpc"):
        e = steady_yaw_rate_error(simulate(sc, make_controller(name, sc.design_vehicle, sc.Ts)))
        assert e < 0.02, (name, e)
    if plant == "ddev-compact":
        e = steady_yaw_rate_error(simulate(sc, make_controller("mpc", sc.design_vehicle, sc.Ts, offset_free=False)))
        assert e > 0.03


def _step(rng):
    return StepModel(Phi=np.eye(8) + rng.normal(0, 0.01, (8, 8)), B_xi=rng.normal(0, 0.01, (8, 6)),
                     g=rng.normal(0, 1e-3, 8), v=20.0)


def test_disturbance_observer_learns_a_constant_disturbance_late_and_not_under_a_fault():
    """The plant is the model plus a constant disturbance (kinematically consistent): the estimate
    converges to it; it starts ``delay`` samples late; and an innovation made while a fault was
    believed (gate < 1/2) is never learned."""
    veh = vehicle_preset()
    sc = Scaling.for_vehicle(veh)
    cfg = DisturbanceConfig(gain=0.3, delay=3)
    obs = DisturbanceObserver(sc, veh.body.lf, veh.body.lr, np.eye(8, 6, -2) * [1, 1, 0, 0, 0, 0], cfg)
    rng = np.random.default_rng(2)
    d_true = np.array([1e-4, -2e-3, 0, 0, 3e-4, -1e-4, 2e-4, 0.0])
    d_true[2], d_true[3] = -d_true[0] - veh.body.lf * d_true[1] / 20.0, -d_true[0] + veh.body.lr * d_true[1] / 20.0
    st, xi, w = obs.initial_state(), np.zeros(8), np.zeros(6)
    history = []
    for k in range(80):
        m = _step(rng)
        m_corr = replace(m, g=m.g + st.d + st.y - m.Phi @ st.y)
        x_next = m.Phi @ xi + m.B_xi @ w + m.g + d_true + obs.S @ w
        st = obs.record(st, xi, m_corr, w)
        st = obs.update(st, x_next, gate=0.0 if 30 <= k < 32 else 1.0)
        history.append(st.d.copy())
        xi = x_next - obs.S @ w
    np.testing.assert_array_equal(history[2], np.zeros(8))            # nothing before `delay` samples
    assert np.any(history[3] != 0.0)
    np.testing.assert_array_equal(history[31], history[30])          # held while a fault is believed
    np.testing.assert_allclose(history[-1], d_true, rtol=1e-6, atol=1e-9)


@pytest.mark.skipif(not _jit.AVAILABLE, reason="numba not installed")
def test_compiled_bank_equals_reference_front_steer_only_with_a_disturbance():
    veh = vehicle_preset("ddev-suv", layout="front-steer-only")
    ref = ControllerBank(veh, 0.05, BankConfig(compiled=False))
    fast = ControllerBank(veh, 0.05, BankConfig(compiled=True))
    rng = np.random.default_rng(4)
    for _ in range(10):
        x = rng.normal(0, [0.01, 0.08, 0.02, 0.015, 0.02, 0.02, 0.02, 0.02])
        o = Observation(k=5, t=0.25, x=x, ref=rng.normal(0, 0.02, 8), v=20.0, v_ref=20.0, delta_driver=0.02,
                        mu=1.0, u_prev=np.zeros(6), ax=0.3, ay=2.0)
        dist = (rng.normal(0, 1e-3, 8), np.r_[0, 0, rng.normal(0, 1e-3, 2), 0, 0, 0, 0])
        a, b = ref.prepare(o, disturbance=dist), fast.prepare(o, disturbance=dist)
        np.testing.assert_allclose(b.model.g, a.model.g, rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(b.xi0, a.xi0, atol=1e-15)
        ra, rb = ref.solve(a, range(1, 9), np.zeros(6)), fast.solve(a, range(1, 9), np.zeros(6))
        for mo in range(1, 9):
            assert ra[mo].u[1] == 0.0 and rb[mo].u[1] == 0.0
            np.testing.assert_allclose(rb[mo].u / [0.5, 1, 1e3, 1e3, 1e3, 1e3], ra[mo].u / [0.5, 1, 1e3, 1e3, 1e3, 1e3],
                                       atol=1e-8)


# --- the campaign axes -------------------------------------------------------------------------
def test_campaign_car_axes_expand_and_skip_the_own_car_twice():
    spec = parse_campaign({"name": "c", "controllers": ["mpc"], "fault_free_twins": False,
                           "families": [{"name": "f", "scenarios": ["step-steer-20"],
                                         "vehicle": ["ddev-compact", "ddev-midsize"],
                                         "layout": ["front-steer-only"],
                                         "controller_vehicle": ["own", "ddev-midsize"]}]})
    runs = expand(spec)
    got = sorted((r.params["vehicle"], r.params["layout"], r.params["controller_vehicle"]) for r in runs)
    assert got == [("ddev-compact", "front-steer-only", "ddev-midsize"), ("ddev-compact", "front-steer-only", "own"),
                   ("ddev-midsize", "front-steer-only", "own")]
    with pytest.raises(UserInputError, match="controller_vehicle 'midsize' is not allowed: must be one of"):
        parse_campaign({"name": "c", "controllers": ["mpc"],
                        "families": [{"name": "f", "scenarios": ["step-steer-20"], "controller_vehicle": ["midsize"]}]})


def test_without_the_disturbance_estimate_the_paper_metrics_are_the_earlier_ones(tmp_path):
    """offset_free = false is the paper's LQR-MPC: the first 80 samples of Tests 1 and 2 give the
    metrics of tests/golden/paper_80_steps_offset_free_off.json (made by `mmftc paper --controllers
    mmftcs,mpc,hard-switch,oracle,passive --steps 80 --set offset_free=false`; before the
    disturbance estimate and the layouts, the golden file itself; regenerated for the estimator's
    slope memory and restart, and for the safety floor's supervisor, which change the MMFTCS) to 1e-9."""
    import json
    from pathlib import Path
    from mmftc.paper import run_paper
    golden = json.loads((Path(__file__).parent / "golden" / "paper_80_steps_offset_free_off.json").read_text())
    off = {"offset_free": False}
    got = run_paper(tmp_path, ["mmftcs", "mpc"], steps=80, figures=False, params={"mmftcs": off, "mpc": off})
    for test, by in got["tests"].items():
        for ctrl, m in by.items():
            for k, v in golden["tests"][test][ctrl].items():
                if k != "controller_step_us_median" and isinstance(v, float):
                    assert m[k] == pytest.approx(v, rel=1e-9, abs=1e-12), (test, ctrl, k, m[k], v)
