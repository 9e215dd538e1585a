#!/usr/bin/env python3
"""How often the modes' QPs bind, and what the bank's solve costs, over whole closed-loop runs at
horizons 2, 5, 10 and 20, for both QP methods (docs/performance.md, "Long horizons").

    .venv/bin/python benchmarks/bench_horizons.py [--json FILE] [--horizons 2,5,10,20]
                                                  [--scenarios test1,test2,sine-with-dwell-80kmh]

First the bank's solve of the eight modes alone, each method, at horizons 1, 2, 3, 5, 10 and 20
on the state ``mmftc bench`` times (no limit binds there), with the modes' own sigma (the modes
with sigma 1 share one Riccati factorisation: four in all) and with eight different sigma (the
estimating recognizer's magnitudes differ mode by mode: eight factorisations): the measurements
behind ``qp_method = 'auto'``'s rule.

Then, for each scenario, horizon and method (``riccati``: the stage-structured solve; ``condensed``: the
dense QP and DAQP), ``mmftc.bench.binding_steps``: the share of QPs whose unconstrained optimum
violates a constraint, the samples with any, the bank's solve (all eight modes) on those samples
and on the others, in the running loop.  Then, where the limits bind, each method's active-set
solve warm (the riccati path from the mode's last active set, ``active_set_warm_start``; DAQP
from its persistent workspace's last working set, as used) against cold (the riccati path from
the unconstrained optimum, as used; DAQP a new ``daqp.Model`` each call).  One BLAS thread;
medians over the run's samples; each configuration is run ``--repeat`` times, interleaved with
the others, and the smallest of its medians is kept (on a shared machine a run can be disturbed
as a whole).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402

import numpy as np  # noqa: E402

from mmftc.bench import _median_us, _representative, binding_steps, machine  # noqa: E402
from mmftc.control import lqr_mpc  # noqa: E402
from mmftc.control.bank import BankConfig, ControllerBank  # noqa: E402
from mmftc.control.lqr_mpc import MPCConfig  # noqa: E402
from mmftc.faults import MODES  # noqa: E402


def qp_kernels(horizons=(1, 2, 3, 5, 10, 20), repeat=200):
    """The bank's solve (eight modes, nothing binding) per horizon and method, with the modes' own
    sigma and with eight different ones; medians of three interleaved batches, µs."""
    sc, obs, ctrl = _representative()
    dh = ctrl.state.observer.delta_hat
    own = np.array([ctrl.bank.controllers[m].sigma for m in MODES])
    distinct = (np.maximum(own, 1e-3) * (1.0 - 0.01 * np.arange(8))[:, None], np.zeros((8, 6)))
    out = {}
    for h in horizons:
        banks = {m: ControllerBank(sc.vehicle, sc.Ts, BankConfig(mpc=MPCConfig(horizon=h), qp_method=m))
                 for m in ("condensed", "riccati")}
        row = {m: {"own_sigma": [], "distinct_sigma": []} for m in banks}
        ctx = banks["condensed"].prepare(obs)
        for _ in range(3):
            for m, b in banks.items():
                for name, mags in (("own_sigma", None), ("distinct_sigma", distinct)):
                    b.solve(ctx, MODES, dh, mags)
                    if b.binding.any():
                        raise AssertionError("a limit binds on the benchmark state")
                    row[m][name].append(_median_us(lambda b=b, ctx=ctx, mags=mags: b.solve(ctx, MODES, dh, mags),
                                                   max(repeat // (h + 1), 10)))
        out[str(h)] = {m: {k: float(np.median(v)) for k, v in d.items()} for m, d in row.items()}
        print(f"bank solve, nothing binding, N={h:<3d} " + "; ".join(
            f"{m}: {d['own_sigma']:.1f} us (own sigma), {d['distinct_sigma']:.1f} us (8 sigma)"
            for m, d in out[str(h)].items()), flush=True)
    return out


def _cold_daqp(h, scenario):
    orig = lqr_mpc.LQRMPC.solve_qp

    def cold(self, *a):
        self._ws.model = None                 # a new daqp.Model for every solve
        return orig(self, *a)

    lqr_mpc.LQRMPC.solve_qp = cold
    try:
        return binding_steps(h, "condensed", scenario)
    finally:
        lqr_mpc.LQRMPC.solve_qp = orig


def _least_disturbed(runs):
    """The runs' counts (equal) with the smallest of each timing."""
    out = dict(runs[0])
    for k, v in out.items():
        if k.startswith("bank_solve_us") and v is not None:
            out[k] = min(r[k] for r in runs)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default=None)
    ap.add_argument("--horizons", default="2,5,10,20")
    ap.add_argument("--scenarios", default="test1,test2,sine-with-dwell-80kmh")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--warm-cold", default="sine-with-dwell-80kmh",
                    help="scenario of the warm-against-cold comparison ('' to skip)")
    a = ap.parse_args()
    horizons = [int(h) for h in a.horizons.split(",")]
    out = {"qp_kernels": qp_kernels(), "runs": {}, "warm_vs_cold": {}, "machine": machine()}
    for sc in a.scenarios.split(","):
        for h in horizons:
            runs = {"riccati": [], "condensed": []}
            for _ in range(a.repeat):
                for m in runs:
                    runs[m].append(binding_steps(h, m, sc))
            for m in runs:
                r = out["runs"][f"{sc}/{h}/{m}"] = _least_disturbed(runs[m])
                print(f"{sc:24s} N={h:<3d} {m:9s} binding {r['binding_qp_share']:.3f} of the QPs in "
                      f"{r['samples_with_binding']} samples; bank solve median {r['bank_solve_us_median_free']:.0f} us "
                      f"(none binding), {r['bank_solve_us_median_binding'] or 0:.0f} us (binding)", flush=True)
    if a.warm_cold:
        for h in horizons:
            runs = {"riccati_warm": [], "riccati_cold": [], "condensed_warm": [], "condensed_cold": []}
            for _ in range(a.repeat):
                runs["riccati_warm"].append(binding_steps(h, "riccati", a.warm_cold, warm_start=True))
                runs["riccati_cold"].append(binding_steps(h, "riccati", a.warm_cold))
                runs["condensed_warm"].append(binding_steps(h, "condensed", a.warm_cold))
                runs["condensed_cold"].append(_cold_daqp(h, a.warm_cold))
            row = {k: _least_disturbed(v) for k, v in runs.items()}
            out["warm_vs_cold"][str(h)] = row
            print(f"{a.warm_cold} N={h}: " + "; ".join(
                f"{k} {v['bank_solve_us_median_binding']:.0f} us, {v['iterations_median']:g} iterations"
                for k, v in row.items()), flush=True)
    if a.json:
        from mmftc.atomic import atomic_write_text
        atomic_write_text(a.json, json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
