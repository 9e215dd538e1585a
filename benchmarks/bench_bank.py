#!/usr/bin/env python3
"""Time one step of the 8-controller bank (linearise, observe, eight LQR-MPC QPs).

    .venv/bin/python benchmarks/bench_bank.py [--repeat 300] [--json FILE]

The state is a representative one: sample 130 of a 20 m/s left turn with mode 7 in
force (the Test-1 style scenario `left-turn-modes-20`, run with the oracle).  Each
figure is the median of many repetitions of the same step on warm solver
workspaces, on this machine, with one BLAS thread.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from mmftc.control.base import Observation  # noqa: E402
from mmftc.control.registry import make_controller
from mmftc.control.bank import ControllerBank  # noqa: E402
from mmftc.control.lqr_mpc import design_lqr, step_model  # noqa: E402
from mmftc.sim.loop import simulate  # noqa: E402
from mmftc.sim.scenario import load_scenario  # noqa: E402
from mmftc.vehicle.model import ModelParams  # noqa: E402


def _median_us(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e6)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=300)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()

    sc = load_scenario("left-turn-modes-20")
    traj = simulate(sc, make_controller("oracle", sc.vehicle, sc.Ts))
    k = 130
    x = np.array([traj[n][k] for n in ("beta", "gamma", "alpha_f", "alpha_r", "kappa_fl", "kappa_fr",
                                       "kappa_rl", "kappa_rr")])
    ref = np.array([traj[n][k] for n in ("beta_r", "gamma_r", "alpha_fr", "alpha_rr", "kappa_r_fl",
                                         "kappa_r_fr", "kappa_r_rl", "kappa_r_rr")])
    u_prev = np.array([traj[f"u_{n}"][k - 1] for n in ("delta_f", "delta_r", "T_fl", "T_fr", "T_rl", "T_rr")])
    obs = Observation(k=k, t=k * sc.Ts, x=x, ref=ref, v=float(traj["v"][k]), v_ref=20.0,
                      delta_driver=float(traj["delta_driver"][k]), mu=1.0, u_prev=u_prev,
                      ax=float(traj["ax"][k]), ay=float(traj["ay"][k]), mode_signal=7)
    bank = ControllerBank(sc.vehicle, sc.Ts)
    ost = bank.observer.initial_state()
    ctx = bank.prepare(obs)
    ost = bank.observer.record(ost, ctx.xi0, ctx.model, u_prev)
    modes = list(range(1, 9))
    dhat = np.array([traj[f"dhat_{n}"][k] for n in ("delta_f", "delta_r", "T_fl", "T_fr", "T_rl", "T_rr")])

    def whole():
        c = bank.prepare(obs)
        bank.observer.update(ost, obs.x)
        bank.solve(c, modes, dhat)

    bank.solve(ctx, modes, dhat)                       # warm the Riccati schedule and the workspaces
    res = {
        "bank_step_us": _median_us(whole, a.repeat),
        "prepare_us": _median_us(lambda: bank.prepare(obs), a.repeat),
        "observer_update_us": _median_us(lambda: bank.observer.update(ost, obs.x), a.repeat),
        "eight_qps_us": _median_us(lambda: bank.solve(ctx, modes, dhat), a.repeat),
        "one_qp_us": _median_us(lambda: bank.solve(ctx, [7], dhat), a.repeat),
    }
    mp = ModelParams.from_vehicle(sc.vehicle)
    m = step_model(np.zeros(8), 20.0, mp, sc.Ts)
    res["riccati_design_us"] = _median_us(
        lambda: design_lqr(m, np.ones(6), bank.scaling, mp, bank.config.mpc), max(a.repeat // 5, 20))
    res["machine"] = (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
                      f"Python {platform.python_version()}")
    for k_, v in res.items():
        print(f"{k_:<22} {v:.1f}" if isinstance(v, float) else f"{k_:<22} {v}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
