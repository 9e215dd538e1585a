"""`mmftc bench`: the speed figures, each a median over many repetitions, with the machine.

* ``mmftcs_step_us``: one whole MMFTCS step (observer, recognizer, linearisation, eight
  LQR-MPCs, blend) on a representative state of Test 2;
* ``bank_step_us``: the bank alone (linearise, eight QPs);
* ``bank_vs_cvxpy_ratio``: the same eight MPC problems written in cvxpy (parametrised, DPP,
  re-solved with DAQP) over ours, side by side, commands checked equal;
* ``recognizer_vs_skfuzzy_ratio``: the fuzzy recognizer against scikit-fuzzy's
  ``ControlSystemSimulation`` on the same system, outputs checked equal to 1e-6;
* ``plant_realtime_factor``: simulated seconds per wall second of the 8DOF plant alone (compiled);
* ``plant_vs_commonroad_ratio``: CommonRoad's multi-body model with scipy's LSODA over our plant,
  wall time per simulated second on the same step steer;
* ``closed_loop_realtime_factor``: Test 2 with ``mmftcs``;
* ``mmftcs_step_us_by_horizon``: the MMFTCS step at horizons 2, 5, 10, 20 (QP method ``auto``),
  beside it ``..._condensed`` (every horizon condensed, as before the stage-structured solve), the
  ratios to horizon 2, the step at horizon 1 with either method (where ``auto`` condenses), the
  step's parts per horizon (``mmftcs_step_breakdown_us_by_horizon``),
  and ``binding_steps_by_horizon``: the bank's solve in the sine-with-dwell closed loop, where the
  limits bind, for both methods (docs/performance.md);
* ``plant_us_per_vehicle_by_batch``: one control period of the plant per vehicle when 1, 10,
  100, 1000 vehicles are integrated together (from two, on numba's threads: ``fastplant.rk4_batch``);
* ``mmftcs_step_kernel_floor_us``: the compiled kernels one MMFTCS step calls (linearise, the
  unconstrained QPs of all modes, the recognizer, the envelope's and supervisor's checks, and the
  observer's linear solve), each called alone with the arguments it had in that step, summed
  (``kernel_floor``; the parts in ``..._parts_us``): what the step would cost with no Python
  around its kernels;
* ``campaign_speedup_2_workers``: a fixed campaign subset (:data:`CAMPAIGN_SUBSET`) on 1 and on 2
  local workers, each in a fresh process, the ratio of the wall times (``campaign_speedup``; not
  with ``quick``, where it is None);
* ``cold_start_cpu_s`` / ``warm_start_cpu_s``: the CPU time (user + system) of a child process
  ``mmftc run step-steer-20 --controller mmftcs`` with an empty numba cache, then again with the
  cache it filled (``start_cpu``).

The peers (cvxpy, scikit-fuzzy, commonroad-vehicle-models) are optional: a figure whose peer
is not installed is None.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import statistics
import sys
import time

import numpy as np

from mmftc.bench_scaling import (  # noqa: F401  (re-exported: mmftc.bench's keys)
    CAMPAIGN_SUBSET, START_COMMAND, campaign_speedup, start_cpu)
from mmftc.faults import MODES


def _median_us(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e6)
    return float(statistics.median(times))


def _representative(controller_name: str = "mmftcs", sample: int = 260):
    """A controller that has run Test 2 up to ``sample``, and the observation there."""
    from mmftc.control.base import Observation
    from mmftc.control.registry import make_controller
    from mmftc.sim.loop import simulate
    from mmftc.sim.scenario import load_scenario

    sc = load_scenario("test2")
    sc = dataclasses.replace(sc, spec=sc.spec.model_copy(update={"steps": sample + 1}))
    ctrl = make_controller(controller_name, sc.design_vehicle, sc.Ts)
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
    saved = controller.snapshot()

    def one():
        controller.restore(saved)
        controller.step(obs)

    one()
    return _median_us(one, repeat)


def step_breakdown(repeat: int = 500, ctrl=None, obs=None) -> dict:
    """What one MMFTCS step spends its time on (medians of each part alone, µs), on the same
    state: ``ctrl`` (an MMFTCS that has stepped) at ``obs``, by default the representative state.
    ``eight_qps`` is the bank's solve of the eight modes (the compiled QP method's kernel, and the
    active-set solves of the modes whose unconstrained optimum violates a constraint, counted in
    ``modes_needing_the_solver``); ``rest`` is the step less its parts (the Python around them)."""
    if ctrl is None:
        sc, obs, ctrl = _representative()
    bank = ctrl.bank
    state = ctrl.state
    _, path = ctrl.reference_path(state, obs)
    ost = state.observer
    dhat = ost.delta_hat
    ost2 = bank.observer.update(ost, obs.x)
    _, rec = ctrl.recognise(state, obs, ost2)
    dst = state.disturbance
    dist = None if dst is None else (dst.d, dst.y)
    ctx = bank.prepare(obs, path, dist)
    mags = ctrl.magnitudes(obs, rec, MODES)
    results = bank.solve(ctx, MODES, dhat, mags)
    binding = bank.binding

    out: dict = {
        "reference_path": _median_us(lambda: ctrl.reference_path(state, obs), repeat),
        "observer_update": _median_us(lambda: bank.observer.update(ost, obs.x), repeat),
        "recognizer": _median_us(lambda: ctrl.recognise(state, obs, ost2), repeat),
    }
    if dst is not None:
        hb, bd = ctrl.healthy_belief(obs, rec), ctrl.believed_delivery(obs, rec, dhat)
        out["disturbance_update"] = _median_us(lambda: bank.disturbance.update(dst, obs.x, hb, bd), repeat)
    out.update({
        "linearise": _median_us(lambda: bank.prepare(obs, path, dist), repeat),
        "eight_qps": _median_us(lambda: bank.solve(ctx, MODES, dhat, mags), repeat),
        "blend": _median_us(lambda: ctrl.combine(obs, results, rec), repeat),
        "observer_record": _median_us(lambda: bank.observer.record(ost2, ctx.xi0, ctx.model, results[8].u), repeat),
    })
    if dst is not None:
        out["disturbance_record"] = _median_us(lambda: bank.disturbance.record(dst, ctx.xi0, ctx.model,
                                                                                results[8].u), repeat)
    out["rest"] = max(_step_time(ctrl, obs, repeat) - sum(out.values()), 0.0)
    out["modes_needing_the_solver"] = int(binding.sum()) if binding is not None else None
    out["qp_method"] = bank.qp_method
    return out


def binding_steps(horizon: int, method: str = "auto", scenario: str = "sine-with-dwell-80kmh",
                  warm_start: bool = False) -> dict:
    """Where the limits bind: the closed loop of ``scenario`` with ``mmftcs`` at ``horizon`` and QP
    method ``method``; every sample's bank solve (eight QPs) is timed in the running loop (the
    condensed path's DAQP warm from its last working set, as in use), in a second run after a
    first that filled the caches of Riccati designs (one per mode, grid speed and sigma, ~1 ms
    each).  Returns the share of QPs whose unconstrained optimum violated a constraint, the
    samples with any, the median and largest bank solve over those samples and over the others
    (µs), the active-set iterations, and how many QPs went to DAQP.  ``warm_start``: the riccati
    path's active set from the mode's last (``BankConfig.active_set_warm_start``; default: from
    the unconstrained optimum)."""
    from mmftc.control.registry import make_controller
    from mmftc.sim.loop import simulate
    from mmftc.sim.scenario import load_scenario

    sc = load_scenario(scenario)
    ctrl = make_controller("mmftcs", sc.vehicle, sc.Ts, horizon=horizon, qp_method=method)
    bank = ctrl.bank
    bank.warm_start = warm_start
    solve = bank.solve
    times: dict[bool, list[float]] = {True: [], False: []}
    iters, n_qps, n_binding = [], [0], [0]
    condensed = bank.qp_method == "condensed"

    def timed(ctx, modes, delta_hat, magnitudes=None):
        t0 = time.perf_counter()
        r = solve(ctx, modes, delta_hat, magnitudes)
        dt = (time.perf_counter() - t0) * 1e6
        b = bank.binding
        n_qps[0] += len(r)
        n_binding[0] += int(b.sum())
        times[bool(b.any())].append(dt)
        iters.extend(res.iterations for res, bi in zip(r.values(), b) if bi)
        return r

    simulate(sc, ctrl)                   # fills the design caches
    ctrl.reset()
    bank.solve = timed
    try:
        simulate(sc, ctrl)
    finally:
        del bank.solve
    bind, free = times[True], times[False]
    return {"qp_method": bank.qp_method,
            "binding_qp_share": n_binding[0] / max(n_qps[0], 1),
            "samples_with_binding": len(bind),
            "bank_solve_us_median_binding": float(statistics.median(bind)) if bind else None,
            "bank_solve_us_p90_binding": float(np.percentile(bind, 90)) if bind else None,
            "bank_solve_us_median_free": float(statistics.median(free)) if free else None,
            "iterations_median": float(statistics.median(iters)) if iters else None,
            "daqp_qps": n_binding[0] if condensed else None}


def _copied(a):
    """A deep copy of a kernel's argument: arrays copied, tuples (named tuples too) rebuilt."""
    if isinstance(a, np.ndarray):
        return a.copy()
    if isinstance(a, tuple):
        items = [_copied(x) for x in a]
        return type(a)(*items) if hasattr(a, "_fields") else tuple(items)
    return a


class _KernelRecorder:
    """While active, every numba dispatcher that mmftc's modules hold as an attribute (the
    compiled kernels the Python code calls) and numpy's ``linalg.solve`` called from the observer
    are replaced by wrappers that record each call: ``(label, function, copied arguments)``.  The
    kernels must have been compiled already (a kernel compiled while the wrappers are in place
    would see a wrapper where it calls another kernel)."""

    def __init__(self):
        self.calls: list[tuple[str, object, tuple]] = []
        self._patched: list[tuple[object, str, object]] = []

    def __enter__(self):
        from numba.core.dispatcher import Dispatcher
        seen = {}
        for name, mod in list(sys.modules.items()):
            if not (name == "mmftc" or name.startswith("mmftc.")) or mod is None:
                continue
            for attr, val in list(vars(mod).items()):
                if isinstance(val, Dispatcher):
                    label = f"{val.py_func.__module__.removeprefix('mmftc.')}.{val.py_func.__name__}"
                    wrapper = seen.get(id(val))
                    if wrapper is None:
                        wrapper = seen[id(val)] = self._wrap(label, val)
                    self._patched.append((mod, attr, val))
                    setattr(mod, attr, wrapper)
        solve = np.linalg.solve

        def observed_solve(*args):
            if sys._getframe(1).f_globals.get("__name__") == "mmftc.control.observer":
                self.calls.append(("control.observer: np.linalg.solve", solve, _copied(args)))
            return solve(*args)

        self._patched.append((np.linalg, "solve", solve))
        np.linalg.solve = observed_solve
        return self

    def _wrap(self, label, fn):
        def recorded(*args):
            self.calls.append((label, fn, _copied(args)))
            return fn(*args)
        return recorded

    def __exit__(self, *exc):
        for mod, attr, val in reversed(self._patched):
            setattr(mod, attr, val)
        self._patched.clear()


def kernel_floor(ctrl=None, obs=None, repeat: int = 200) -> dict:
    """The compiled kernels of one MMFTCS step, alone: the step at ``obs`` from ``ctrl``'s state
    (by default the representative state) is run once with every kernel call recorded
    (:class:`_KernelRecorder`), then each recorded call is timed alone, ``repeat`` times on fresh
    copies of the arguments it had (medians, µs).  Returns the sum (``mmftcs_step_kernel_floor_us``),
    the time per kernel (``..._parts_us``, summed over its calls in the step) and the calls per
    kernel (``..._calls``)."""
    from mmftc._jit import use_compiled
    if not use_compiled():               # no numba (or the numpy reference): no kernels
        return {"mmftcs_step_kernel_floor_us": None, "mmftcs_step_kernel_floor_parts_us": {},
                "mmftcs_step_kernel_floor_calls": {}}
    if ctrl is None:
        _, obs, ctrl = _representative()
    saved = ctrl.snapshot()
    ctrl.restore(saved)
    ctrl.step(obs)                       # every kernel compiled for this step's arguments
    ctrl.restore(saved)
    with _KernelRecorder() as rec:
        ctrl.step(obs)
    ctrl.restore(saved)
    parts: dict[str, float] = {}
    calls: dict[str, int] = {}
    for label, fn, args in rec.calls:
        fn(*_copied(args))
        times = []
        for _ in range(repeat):
            a = _copied(args)
            t0 = time.perf_counter()
            fn(*a)
            times.append((time.perf_counter() - t0) * 1e6)
        parts[label] = parts.get(label, 0.0) + float(statistics.median(times))
        calls[label] = calls.get(label, 0) + 1
    return {"mmftcs_step_kernel_floor_us": sum(parts.values()),
            "mmftcs_step_kernel_floor_parts_us": parts,
            "mmftcs_step_kernel_floor_calls": calls}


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
    err = 0.0
    for x in X:                        # the same answers first
        err = max(err, float(np.abs(rec.weights(x)[0] - (lambda th: th / th.sum())(
            skfuzzy_eval(sim, ins, outs, x))).max()))
    if err > 1e-6:
        raise AssertionError(f"recognizer and scikit-fuzzy differ by {err:g}")
    # then each timed in its own loop over the same fresh inputs (scikit-fuzzy caches the
    # outputs of inputs it has seen, so the inputs of the check above are not reused)
    X2 = np.column_stack([rng.uniform(*v.range, n) for v in rec.fis.inputs])
    ours, theirs = [], []
    for x in X2:
        t0 = time.perf_counter()
        rec.weights(x)
        ours.append(time.perf_counter() - t0)
    for x in X2:
        t0 = time.perf_counter()
        skfuzzy_eval(sim, ins, outs, x)
        theirs.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    rec.weights(X)
    batched = (time.perf_counter() - t0) / n * 1e6
    return {"recognizer_call_us": statistics.median(ours) * 1e6,
            "skfuzzy_call_us": statistics.median(theirs) * 1e6,
            "recognizer_vs_skfuzzy_ratio": statistics.median(theirs) / statistics.median(ours),
            "recognizer_batched_us_per_input": batched,
            "recognizer_vs_skfuzzy_max_difference": err}


def cvxpy_bank(bank, ctx, modes=MODES):
    """The same MPC problems formulated in cvxpy, the way a user would write them: one
    parametrised problem per mode (states as variables, the dynamics as equality constraints,
    DPP parameters for everything that changes per sample), solved with the same solver (DAQP).
    Returns ``solve(ctx, delta_hat) -> {mode: u}``; raises ImportError without cvxpy."""
    import cvxpy as cp

    from mmftc.control.problem import SOFT_GROUP
    from mmftc.vehicle.model import S_STEER

    cfg = bank.config.mpc
    rho = cfg.horizon
    qp0 = bank.controllers[1].problem
    sx, su, q, Fd = qp0.x_scale, qp0.u_scale, qp0.weights, np.diag(cfg.Fm)
    step = qp0.steer_step
    problems = {}
    for mode in modes:
        sig = bank.controllers[mode].problem.sigma
        P = {n: cp.Parameter(shape, name=n) for n, shape in (
            ("Phi", (8, 8)), ("Bw", (8, 6)), ("Sw", (8, 6)), ("c", 8), ("sd", 8), ("xi0", 8), ("ref", (rho, 8)),
            ("LT", (6, 8)), ("LTr", 6), ("lo", (rho, 6)), ("hi", (rho, 6)), ("lims", 8))}
        U = cp.Variable((rho, 6))
        Xi = cp.Variable((rho + 1, 8))
        S = cp.Variable((rho, 3), nonneg=True)
        cost, cons = 0, [Xi[0] == P["xi0"], P["lo"] <= U, P["hi"] >= U]
        for j in range(rho):
            cons.append(Xi[j + 1] == P["Phi"] @ Xi[j] + P["Bw"] @ U[j] + P["c"])
            Y = Xi[j + 1] + P["Sw"] @ U[j] + P["sd"]
            cost += (cp.sum_squares(cp.multiply(np.sqrt(q), Y - P["ref"][j]))
                     + cp.sum_squares(cp.multiply(np.sqrt(Fd), U[j])))
            for i in range(8):          # soft limits on every predicted state (the envelope, scaled)
                s_ = S[j, SOFT_GROUP[i]]
                cons += [Y[i] <= P["lims"][i] + s_, Y[i] >= -P["lims"][i] - s_]
            if j > 0:
                for a in (0, 1):
                    cons.append(cp.abs(su[a] * (U[j, a] - U[j - 1, a])) <= step[a] / sig[a])
        cost += cp.sum_squares(P["LT"] @ Xi[rho] - P["LTr"])
        cost += cfg.slack_quadratic * cp.sum_squares(S) + cfg.slack_linear * cp.sum(S)
        problems[mode] = (cp.Problem(cp.Minimize(cost), cons), P, U, sig, bank.controllers[mode].problem.offset_mask)

    def solve(ctx, delta_hat):
        out = {}
        m = ctx.model
        for mode, (prob, P, U, sig, mask) in problems.items():
            dh = np.where(mask, delta_hat, 0.0)
            d = bank.design(mode, ctx.v, ctx.mu)
            w, V = np.linalg.eigh(d.P)
            keep = w > 1e-12 * w.max()
            LT = (V[:, keep] * np.sqrt(w[keep])).T
            LT = np.vstack([LT, np.zeros((6 - LT.shape[0], 8))]) if LT.shape[0] < 6 else LT[:6]
            P["Phi"].value = m.Phi / sx[:, None] * sx[None, :]
            P["Bw"].value = m.B_xi / sx[:, None] * (sig * su)[None, :]
            P["Sw"].value = S_STEER / sx[:, None] * (sig * su)[None, :]
            P["c"].value = (m.B_xi @ dh + m.g) / sx
            P["sd"].value = (S_STEER @ dh) / sx
            P["xi0"].value = ctx.xi0 / sx
            P["ref"].value = ctx.ref / sx
            P["LT"].value = LT
            P["LTr"].value = LT @ (ctx.xi_ref / sx)
            P["lims"].value = np.minimum(ctx.lims, 1e6)
            umax, wmax = ctx.umax[:6], ctx.umax[6:]
            lo = np.maximum(-umax, (-wmax - dh) / sig)
            hi = np.minimum(umax, (wmax - dh) / sig)
            lo0, hi0 = lo.copy(), hi.copy()
            lo0[:2] = np.maximum(lo0[:2], (ctx.steer_now[:2] - step - dh[:2]) / sig[:2])
            hi0[:2] = np.minimum(hi0[:2], (ctx.steer_now[:2] + step - dh[:2]) / sig[:2])
            hi0 = np.maximum(hi0, lo0)
            P["lo"].value = np.vstack([lo0] + [lo] * (rho - 1)) / su
            P["hi"].value = np.vstack([hi0] + [np.maximum(hi, lo)] * (rho - 1)) / su
            prob.solve(solver="DAQP")
            out[mode] = U.value[0] * su
        return out

    return solve


def bank_vs_cvxpy(repeat: int = 30) -> dict:
    """Our bank's eight QPs against the same problems in cvxpy (DAQP), on the representative
    state of Test 2, side by side; the commands must agree (raises AssertionError otherwise)."""
    import cvxpy  # noqa: F401  (ImportError: skipped by run_bench)

    sc, obs, ctrl = _representative()
    bank = ctrl.bank
    dhat = ctrl.state.observer.delta_hat
    ctx = bank.prepare(obs)
    peer = cvxpy_bank(bank, ctx)
    theirs_u = peer(ctx, dhat)                       # also compiles the problems (canonicalisation)
    ours_u = bank.solve(ctx, MODES, dhat)
    umax = np.asarray(sc.vehicle.limits.u_max)
    diff = max(float(np.max(np.abs(theirs_u[m] - ours_u[m].u) / umax)) for m in MODES)
    if diff > 1e-4:
        raise AssertionError(f"cvxpy and the bank disagree by {diff:g} of the limits")
    ours = _median_us(lambda: bank.solve(ctx, MODES, dhat), repeat * 10)
    theirs = _median_us(lambda: peer(ctx, dhat), repeat)
    return {"bank_qps_us": ours, "cvxpy_qps_us": theirs, "bank_vs_cvxpy_ratio": theirs / ours,
            "bank_vs_cvxpy_max_difference": diff}


def plant_vs_commonroad(seconds: float = 6.0, Ts: float = 0.05) -> dict:
    """Wall time per simulated second of CommonRoad's multi-body model (commonroad-vehicle-models,
    BMW 320i parameters) integrated with scipy's LSODA, against our 8DOF plant, on the same step
    steer (1.5 deg road wheel over 0.15 s at 0.5 s, 20 m/s), each advanced period by period at
    Ts as in a closed loop.  Raises ImportError without commonroad-vehicle-models."""
    import warnings

    from scipy.integrate import solve_ivp
    from vehiclemodels.init_mb import init_mb
    from vehiclemodels.parameters_vehicle2 import parameters_vehicle2
    from vehiclemodels.vehicle_dynamics_mb import vehicle_dynamics_mb

    from mmftc.vehicle.reference import speed_hold_torques
    from mmftc.params import vehicle_preset
    from mmftc.sim.manoeuvres import Step
    from mmftc.vehicle.plant import Plant

    steer = Step(np.radians(1.5), 0.5, 0.15)
    n = int(round(seconds / Ts))
    p = parameters_vehicle2()
    x = np.array(init_mb([0.0, 0.0, 0.0, 20.0, 0.0, 0.0, 0.0], p), dtype=float)
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    t0 = time.perf_counter()
    for k in range(n):
        rate = (steer((k + 1) * Ts) - steer(k * Ts)) / Ts        # their input is the steer rate
        sol = solve_ivp(lambda t, z, rate=rate: vehicle_dynamics_mb(z, [rate, 0.0], p), (k * Ts, (k + 1) * Ts), x,
                        method="LSODA")
        x = sol.y[:, -1]
    theirs = (time.perf_counter() - t0) / seconds
    their_yaw = float(x[5])

    veh = vehicle_preset()
    plant = Plant(veh)
    s = plant.initial_state(20.0)
    plant.step(s, np.zeros(6), 1.0, Ts)               # compile / warm up
    mu = np.ones(4)
    t0 = time.perf_counter()
    for k in range(n):
        u = np.r_[steer(k * Ts), 0.0, speed_hold_torques(s[3], 20.0, veh)]
        s = plant.step(s, u, mu, Ts)
    ours = (time.perf_counter() - t0) / seconds
    return {"plant_wall_s_per_simulated_s": ours, "commonroad_mb_wall_s_per_simulated_s": theirs,
            "plant_vs_commonroad_ratio": theirs / ours, "commonroad_mb_yaw_rate_end": their_yaw,
            "plant_yaw_rate_end": float(s[5])}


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


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}/"))
        else:
            out[f"{prefix}{k}"] = v
    return out


def print_results(res: dict, json_path=None) -> None:
    for k, v in res.items():
        if isinstance(v, dict) and any(isinstance(b, dict) for b in v.values()):
            print(f"{k}")
            for a, b in v.items():
                b = _flat(b) if isinstance(b, dict) else {"": b}
                print(f"  {a:<36} " + ", ".join(f"{x}: {y:.4g}" if isinstance(y, float) else f"{x}: {y}"
                                                for x, y in b.items()))
        elif isinstance(v, dict):
            print(f"{k:<38} " + ", ".join(f"{a}: {b:.4g}" if isinstance(b, float) else f"{a}: {b}"
                                          for a, b in v.items()))
        elif isinstance(v, float):
            print(f"{k:<38} {v:.4g}")
        else:
            print(f"{k:<38} {v}")
    if json_path:
        from mmftc.sim.trajectory import atomic_write_text
        atomic_write_text(json_path, json.dumps(res, indent=2) + "\n")


def run_bench(repeat: int = 200, quick: bool = False, campaign: bool | None = None,
              cold_start: bool = True) -> dict:
    """Every figure of the module's docstring.  ``quick``: fewer sizes (a smoke run);
    ``campaign`` (default: not ``quick``): measure ``campaign_speedup_2_workers`` (about a minute);
    ``cold_start``: measure ``cold_start_cpu_s`` and ``warm_start_cpu_s`` (half a minute)."""
    from mmftc._jit import set_compiled
    from mmftc.control.registry import make_controller
    from mmftc.params import vehicle_preset
    from mmftc.sim.loop import simulate
    from mmftc.sim.scenario import load_scenario
    from mmftc.vehicle.plant import Plant

    res: dict = {}
    sc, obs, ctrl = _representative()
    res["mmftcs_step_us"] = _step_time(ctrl, obs, repeat)
    typical = make_controller("mmftcs-typical", sc.vehicle, sc.Ts)   # side by side: the estimate's cost
    typical.step(obs)
    res["mmftcs_typical_step_us"] = _step_time(typical, obs, repeat)
    bank = ctrl.bank
    dhat = ctrl.state.observer.delta_hat
    res["bank_step_us"] = _median_us(lambda: bank.solve(bank.prepare(obs), MODES, dhat), repeat)

    horizons = (2, 5) if quick else (2, 5, 10, 20)
    ctrls = {}
    for h in horizons:
        for method in ("auto", "condensed"):
            c = ctrls[h, method] = make_controller("mmftcs", sc.vehicle, sc.Ts, horizon=h, qp_method=method)
            c.step(obs)
    for method in ("condensed", "riccati"):          # the rule's edge: auto condenses at horizon 1
        c = ctrls[1, method] = make_controller("mmftcs", sc.vehicle, sc.Ts, horizon=1, qp_method=method)
        c.step(obs)
    by: dict = {key: [] for key in ctrls}
    for _ in range(3):                   # side by side, interleaved: the machine's load moves
        for key, c in ctrls.items():
            by[key].append(_step_time(c, obs, max(repeat // 12, 5)))
    by_h = {str(h): float(statistics.median(by[h, "auto"])) for h in horizons}
    res["mmftcs_step_us_by_horizon"] = by_h
    res["mmftcs_step_us_by_horizon_condensed"] = {str(h): float(statistics.median(by[h, "condensed"]))
                                                  for h in horizons}
    res["mmftcs_step_ratio_to_horizon_2"] = {str(h): by_h[str(h)] / by_h["2"] for h in horizons[1:]}
    res["mmftcs_step_horizon_2_vs_condensed"] = by_h["2"] / res["mmftcs_step_us_by_horizon_condensed"]["2"]
    res["mmftcs_qp_method_by_horizon"] = {str(h): ctrls[h, "auto"].bank.qp_method for h in horizons}
    res["mmftcs_step_us_horizon_1_by_method"] = {m: float(statistics.median(by[1, m]))
                                                 for m in ("condensed", "riccati")}
    res.update(kernel_floor(ctrl, obs, repeat))
    floor = res["mmftcs_step_kernel_floor_us"]
    res["mmftcs_step_over_kernel_floor"] = res["mmftcs_step_us"] / floor if floor else None
    res["mmftcs_step_breakdown_us"] = step_breakdown(repeat)
    res["mmftcs_step_breakdown_us_by_horizon"] = {
        str(h): step_breakdown(max(repeat // 4, 10), ctrls[h, "auto"], obs) for h in horizons}
    res["binding_steps_by_horizon"] = {
        str(h): {m: binding_steps(h, m) for m in ("auto", "condensed")} for h in horizons}
    with set_compiled(False):                      # the whole stack's numpy reference
        ref_ctrl = make_controller("mmftcs", sc.vehicle, sc.Ts)
        ref_ctrl.step(obs)
        ref_ctrl.restore(ctrl.snapshot())
        res["mmftcs_step_us_numpy_reference"] = _step_time(ref_ctrl, obs, max(repeat // 4, 10))

    try:
        res.update(recognizer_vs_skfuzzy(30 if quick else 100))
    except ImportError:
        res["recognizer_vs_skfuzzy_ratio"] = None
    try:
        res.update(bank_vs_cvxpy(10 if quick else 30))
    except ImportError:
        res["bank_vs_cvxpy_ratio"] = None
    try:
        res.update(plant_vs_commonroad(2.0 if quick else 6.0))
    except ImportError:
        res["plant_vs_commonroad_ratio"] = None

    veh = vehicle_preset()
    plant = Plant(veh)
    s = plant.initial_state(20.0)
    u = np.array([np.radians(3.0), 0.0, 60.0, 60.0, 60.0, 60.0])
    mu = np.ones(4)
    plant.step(s, u, mu, 0.05)
    res["plant_realtime_factor"] = 0.05e6 / _median_us(lambda: plant.step(s, u, mu, 0.05), repeat)
    sizes = (1, 10, 100) if quick else (1, 10, 100, 1000)
    states = {n: (np.tile(s, (n, 1)), np.tile(u, (n, 1))) for n in sizes}
    for S, U in states.values():
        plant.step(S, U, mu, 0.05)                   # compiled (the parallel path from 8 rows)
    by_n: dict[int, list[float]] = {n: [] for n in sizes}
    for _ in range(3):                   # interleaved, as by horizon: the machine's load moves
        for n, (S, U) in states.items():
            reps = max(repeat // 10, 5) if n <= 100 else max(repeat // 40, 5)
            by_n[n].append(_median_us(lambda S=S, U=U: plant.step(S, U, mu, 0.05), reps) / n)
    batch = {str(n): float(statistics.median(v)) for n, v in by_n.items()}
    res["plant_us_per_vehicle_by_batch"] = batch
    res["plant_batch_ratio_to_1"] = {k: v / batch["1"] for k, v in batch.items() if k != "1"}
    res["plant_batch_threads"] = _threads()

    t2 = load_scenario("test2")
    c = make_controller("mmftcs", t2.vehicle, t2.Ts)
    t0 = time.perf_counter()
    simulate(t2, c)
    res["closed_loop_realtime_factor"] = t2.n_steps * t2.Ts / (time.perf_counter() - t0)
    if campaign if campaign is not None else not quick:
        res.update(campaign_speedup())
    else:
        res["campaign_speedup_2_workers"] = None
    if cold_start:
        res.update(start_cpu())
    else:
        res["cold_start_cpu_s"] = res["warm_start_cpu_s"] = None
    res["machine"] = machine()
    res["repeat"] = repeat
    return res


def _threads() -> dict:
    """numba's threads for the batched plant: how many, and the threading layer (after a launch)."""
    from mmftc._jit import AVAILABLE, num_threads
    if not AVAILABLE:
        return {"threads": 1, "layer": None}
    import numba
    try:
        layer = numba.threading_layer()
    except ValueError:               # no parallel launch yet
        layer = None
    return {"threads": num_threads(), "layer": layer}
