"""`mmftc bench`: the speed figures, each a median over many repetitions, with the machine.

Measured here (the peers of the performance issue -- cvxpy, commonroad-vehicle-models -- are
not yet part of it; scikit-fuzzy is, when installed):

* ``mmftcs_step_us``: one whole MMFTCS step (observer, recognizer, eight LQR-MPCs, blend) on a
  representative state of Test 2;
* ``bank_step_us``: the bank alone (linearise, eight QPs);
* ``recognizer_vs_skfuzzy_ratio``: the fuzzy recognizer against scikit-fuzzy on the same system;
* ``plant_realtime_factor``: simulated seconds per wall second of the 8DOF plant alone (compiled);
* ``closed_loop_realtime_factor``: Test 2 with ``mmftcs``;
* ``mmftcs_step_us_by_horizon``: the MMFTCS step at horizons 2, 5, 10, 20;
* ``plant_us_per_vehicle_by_batch``: one control period of the plant per vehicle when 1, 10,
  100, 1000 vehicles are integrated together.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from dataclasses import replace

import numpy as np


def _median_us(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e6)
    return float(statistics.median(times))


def _representative(controller_name: str = "mmftcs", sample: int = 260):
    """A controller that has run Test 2 up to ``sample``, and the observation there."""
    from mmftc.control.base import Observation, make_controller
    from mmftc.sim.loop import simulate
    from mmftc.sim.scenario import load_scenario

    sc = load_scenario("test2")
    sc = type(sc)(spec=sc.spec.model_copy(update={"steps": sample + 1}), vehicle=sc.vehicle,
                  steer=sc.steer, faults=sc.faults, source=sc.source)
    ctrl = make_controller(controller_name, sc.vehicle, sc.Ts)
    traj = simulate(sc, ctrl)
    k = sample
    names = ("beta", "gamma", "alpha_f", "alpha_r", "kappa_fl", "kappa_fr", "kappa_rl", "kappa_rr")
    refs = ("beta_r", "gamma_r", "alpha_fr", "alpha_rr", "kappa_r_fl", "kappa_r_fr", "kappa_r_rl", "kappa_r_rr")
    acts = ("delta_f", "delta_r", "T_fl", "T_fr", "T_rl", "T_rr")
    obs = Observation(k=k, t=k * sc.Ts, x=np.array([traj[n][k] for n in names]),
                      ref=np.array([traj[n][k] for n in refs]), v=float(traj["v"][k]), v_ref=20.0,
                      delta_driver=float(traj["delta_driver"][k]), mu=1.0,
                      u_prev=np.array([traj[f"u_{a}"][k - 1] for a in acts]),
                      ax=float(traj["ax"][k]), ay=float(traj["ay"][k]), mode_signal=int(traj["true_mode"][k]))
    return sc, obs, ctrl


def _step_time(controller, obs, repeat: int) -> float:
    """Median of one step from the same state (the controller's state is restored each time)."""
    saved = controller.state
    saved_rec = getattr(controller, "recognizer", None)
    saved_rec_state = getattr(saved_rec, "state", None)
    saved_lam = getattr(controller, "_lam_f", None)

    def one():
        controller.state = saved
        if saved_rec is not None and saved_rec_state is not None:
            saved_rec.state = saved_rec_state
        if saved_lam is not None:
            controller._lam_f = saved_lam
        controller.step(obs)

    one()
    return _median_us(one, repeat)


def machine() -> dict:
    return {"processor": platform.processor() or platform.machine(), "cores": os.cpu_count(),
            "python": platform.python_version(), "platform": platform.platform()}


def recognizer_vs_skfuzzy(n: int = 100) -> dict:
    """The fuzzy recognizer against scikit-fuzzy's ControlSystemSimulation on the same system and
    the same n random inputs, side by side; raises ImportError without scikit-fuzzy."""
    import warnings

    from mmftc.recognizer.compare import skfuzzy_eval, to_skfuzzy
    from mmftc.recognizer.recognizer import FuzzyRecognizer

    warnings.filterwarnings("ignore", category=DeprecationWarning)
    rec = FuzzyRecognizer()
    sim, ins, outs = to_skfuzzy(rec.fis)
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(*v.range, n) for v in rec.fis.inputs])
    ours, theirs, err = [], [], 0.0
    for x in X:
        t0 = time.perf_counter()
        lam = rec.weights(x)[0]
        ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        th = skfuzzy_eval(sim, ins, outs, x)
        theirs.append(time.perf_counter() - t0)
        err = max(err, float(np.abs(lam - th / th.sum()).max()))
    if err > 1e-6:
        raise AssertionError(f"recognizer and scikit-fuzzy differ by {err:g}")
    t0 = time.perf_counter()
    rec.weights(X)
    batched = (time.perf_counter() - t0) / n * 1e6
    return {"recognizer_call_us": statistics.median(ours) * 1e6,
            "skfuzzy_call_us": statistics.median(theirs) * 1e6,
            "recognizer_vs_skfuzzy_ratio": statistics.median(theirs) / statistics.median(ours),
            "recognizer_batched_us_per_input": batched,
            "recognizer_vs_skfuzzy_max_difference": err}


def plant_realtime_factor(compiled: bool = True, seconds: float = 10.0) -> float:
    """Simulated seconds per wall second of the plant alone (a 3 deg step steer at 20 m/s)."""
    from mmftc.params import vehicle_preset
    from mmftc.vehicle.plant import Plant, PlantConfig

    plant = Plant(vehicle_preset(), PlantConfig(compiled=compiled))
    s = plant.initial_state(20.0)
    u = np.array([np.radians(3.0), 0.0, 60.0, 60.0, 60.0, 60.0])
    mu = np.ones(4)
    plant.step(s, u, mu, 0.05)                      # compile / warm up
    n = int(round(seconds / 0.05))
    t0 = time.perf_counter()
    for _ in range(n):
        s = plant.step(s, u, mu, 0.05)
    return seconds / (time.perf_counter() - t0)


def print_results(res: dict, json_path=None) -> None:
    import json
    for k, v in res.items():
        if isinstance(v, dict):
            print(f"{k:<38} " + ", ".join(f"{a}: {b:.4g}" if isinstance(b, float) else f"{a}: {b}"
                                          for a, b in v.items()))
        elif isinstance(v, float):
            print(f"{k:<38} {v:.4g}")
        else:
            print(f"{k:<38} {v}")
    if json_path:
        from mmftc.sim.trajectory import atomic_write_text
        atomic_write_text(json_path, json.dumps(res, indent=2) + "\n")


def run_bench(repeat: int = 200, quick: bool = False) -> dict:
    from mmftc.control.bank import BankConfig
    from mmftc.control.lqr_mpc import MPCConfig
    from mmftc.control.mmftcs import MMFTCSController
    from mmftc.control.base import make_controller
    from mmftc.params import vehicle_preset
    from mmftc.sim.loop import simulate
    from mmftc.sim.scenario import load_scenario
    from mmftc.vehicle.plant import Plant

    res: dict = {}
    sc, obs, ctrl = _representative()
    res["mmftcs_step_us"] = _step_time(ctrl, obs, repeat)
    bank = ctrl.bank
    dhat = ctrl.state.observer.delta_hat
    res["bank_step_us"] = _median_us(lambda: bank.solve(bank.prepare(obs), range(1, 9), dhat), repeat)

    by_h = {}
    for h in ((2, 5) if quick else (2, 5, 10, 20)):
        c = MMFTCSController(sc.vehicle, sc.Ts, "residual",
                             BankConfig(mpc=replace(MPCConfig(), horizon=h)))
        c.reset()
        c.step(obs)
        by_h[str(h)] = _step_time(c, obs, max(repeat // 4, 10))
    res["mmftcs_step_us_by_horizon"] = by_h

    try:
        res.update(recognizer_vs_skfuzzy(30 if quick else 100))
    except ImportError:
        res["recognizer_vs_skfuzzy_ratio"] = None

    veh = vehicle_preset()
    plant = Plant(veh)
    s = plant.initial_state(20.0)
    u = np.array([np.radians(3.0), 0.0, 60.0, 60.0, 60.0, 60.0])
    mu = np.ones(4)
    plant.step(s, u, mu, 0.05)
    res["plant_realtime_factor"] = 0.05e6 / _median_us(lambda: plant.step(s, u, mu, 0.05), repeat)
    batch = {}
    for n in ((1, 10, 100) if quick else (1, 10, 100, 1000)):
        S = np.tile(s, (n, 1))
        U = np.tile(u, (n, 1))
        plant.step(S, U, mu, 0.05)
        batch[str(n)] = _median_us(lambda: plant.step(S, U, mu, 0.05), max(repeat // 10, 5)) / n
    res["plant_us_per_vehicle_by_batch"] = batch

    t2 = load_scenario("test2")
    c = make_controller("mmftcs", t2.vehicle, t2.Ts)
    t0 = time.perf_counter()
    simulate(t2, c)
    res["closed_loop_realtime_factor"] = t2.n_steps * t2.Ts / (time.perf_counter() - t0)
    res["machine"] = machine()
    res["repeat"] = repeat
    return res
