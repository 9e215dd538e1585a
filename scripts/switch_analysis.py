#!/usr/bin/env python3
"""What the mode switches of Tests 1 and 2 cost, and what compensation buys (docs/paper.md).

    python3 scripts/switch_analysis.py [--out FILE.md]

Two tables, from simulations run here:

1. Test 1 around its mode 2 -> mode 7 switch (k = 120: the steers from half effectiveness to
   fully effective and stuck +1 deg): the front slip-angle error |alpha_f - alpha_fr| at
   k = 119..123 and over the whole run, and the yaw-rate RMS, for the shipped controllers and
   for a causal hard switch whose steer loss-of-effectiveness modes are designed for sigma = 1
   (it does not compensate a halved steer).
2. That hard switch with the steer loss-of-effectiveness modes designed for sigma from 0.5 (full
   compensation, Table 2's) to 1.0 (none), on both tests: the alpha_f maximum against the
   yaw-rate RMS and the settled maximum -- the trade a causal controller makes.

About a minute on two cores.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bootstrap import table_script  # noqa: E402

SHIPPED = ("passive", "mpc", "mmftcs", "hard-switch", "oracle", "fault-oracle")
SIGMAS = (0.5, 0.6, 0.7, 0.8, 1.0)


def _hard_switch(sc, sigma_steer: float):
    """The residual recognizer's most likely typical mode, its steer-LoE modes designed for sigma."""
    from dataclasses import replace

    from mmftc.control.mmftcs import RecognisingHardSwitch
    from mmftc.faults import TYPICAL_MODES
    modes = {n: (replace(m, sigma_steer=sigma_steer) if m.steering == "loss of effectiveness" else m)
             for n, m in TYPICAL_MODES.items()}
    return RecognisingHardSwitch(sc.vehicle, sc.Ts, recognizer="residual", modes=modes,
                                 name=f"hard-switch, steer LoE designed for sigma {sigma_steer:g}")


def main() -> str:
    import numpy as np

    from mmftc.control.registry import make_controller
    from mmftc.paper import settled_mask
    from mmftc.sim.loop import simulate
    from mmftc.sim.metrics import compute_metrics
    from mmftc.sim.scenario import load_scenario

    tests = {t: load_scenario(t) for t in ("test1", "test2")}
    sc = tests["test1"]
    k_switch = int(round(sc.faults.modes.switch_times[-1] / sc.Ts))
    ks = range(k_switch - 1, k_switch + 4)
    lines = [f"Test 1, the switch at k = {k_switch} (mode 2 -> mode 7): |alpha_f - alpha_fr| (rad)", "",
             "| controller | " + " | ".join(f"k = {k}" for k in ks) + " | whole run max | yaw-rate RMS (rad/s) |",
             "|" + " --- |" * (len(ks) + 3)]
    ctrls = [(n, make_controller(n, sc.vehicle, sc.Ts)) for n in SHIPPED] + [
        ("hard-switch, steer LoE designed for sigma 1 (no compensation)", _hard_switch(sc, 1.0))]
    for name, c in ctrls:
        tr = simulate(sc, c)
        e = np.abs(np.asarray(tr["alpha_f"]) - np.asarray(tr["alpha_fr"]))
        m = compute_metrics(tr)
        lines.append(f"| {name} | " + " | ".join(f"{e[k]:.4f}" for k in ks)
                     + f" | {m['alpha_f_error_max']:.4f} | {m['yaw_rate_error_rms']:.4f} |")
        print(lines[-1], flush=True)
    lines += ["", "The hard switch with its steer loss-of-effectiveness modes designed for sigma (0.5: Table 2's, "
              "full compensation; 1: none); settled: from 1.25 s, not within 0.5 s of a switch", "",
              "| sigma designed | T1 alpha_f max (rad) | T1 yaw-rate RMS | T1 settled yaw-rate max "
              "| T2 alpha_f max (rad) | T2 yaw-rate RMS | T2 settled yaw-rate max |",
              "|" + " --- |" * 7]
    for s in SIGMAS:
        cells = [f"{s:g}"]
        for sc in tests.values():
            tr = simulate(sc, _hard_switch(sc, s))
            m = compute_metrics(tr)
            st = compute_metrics(tr.where(settled_mask(tr, sc.faults.modes.switch_times)))
            cells += [f"{m['alpha_f_error_max']:.4f}", f"{m['yaw_rate_error_rms']:.4f}",
                      f"{st['yaw_rate_error_max']:.4f}"]
        lines.append("| " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    table_script(__file__, main)
