#!/usr/bin/env python3
"""The paper's fuzzy recognizer on the actuator residuals, and its options, side by side (docs/recognizer.md).

    python3 scripts/fuzzy_recognizer.py [--out FILE.md]

Runs the shipped scenarios test1, test2, test1-25-wet (Test 1's sequence at 25 m/s on a wet
road) and test2-noise (Test 2 with sensor noise) with each option -- every one a registered
controller with its settings, or the MMFTCS built with another recognizer object -- and prints
per scenario the mode accuracy, the weight the blend gives the wrong modes (the mean over the
samples of 1 - lambda_true), the yaw-rate RMS and the settled yaw-rate maximum (the samples
from 1.25 s not within 0.5 s after a switch, as extra.json's ``settled``).  About two minutes
on two cores.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bootstrap import table_script  # noqa: E402

SCENARIOS = ("test1", "test2", "test1-25-wet", "test2-noise")

OPTIONS = [  # (label, controller name or builder, settings)
    ("mmftcs (the residual recognizer with estimated magnitudes; reference)", "mmftcs", {}),
    ("mmftcs-fuzzy-tracking (the paper's features)", "mmftcs-fuzzy-tracking", {}),
    # the recognizer's theta -> lambda alone: the MMFTCS's own sharpening off (weight_power 1)
    ("mmftcs-fuzzy, eq. (10) as written, weight_power 1", "mmftcs-fuzzy",
     {"fuzzy_weighting": "eq10", "weight_power": 1.0}),
    ("mmftcs-fuzzy, threshold 0.5, weight_power 1", "mmftcs-fuzzy",
     {"fuzzy_weighting": "threshold", "weight_power": 1.0}),
    ("mmftcs-fuzzy, power 4, weight_power 1", "mmftcs-fuzzy", {"fuzzy_weighting": "power", "weight_power": 1.0}),
    ("mmftcs-fuzzy, floor, weight_power 1", "mmftcs-fuzzy", {"weight_power": 1.0}),
    # with the MMFTCS's sharpening (weight_power 2, its default)
    ("mmftcs-fuzzy, eq. (10) as written, weight_power 2", "mmftcs-fuzzy", {"fuzzy_weighting": "eq10"}),
    ("mmftcs-fuzzy, floor, weight_power 2 (the defaults)", "mmftcs-fuzzy", {}),
    ("mmftcs-fuzzy, the defaults, rules with decay 0.3", "decay", {}),
    ("the fuzzy recognizer's argmax, switched hard (no blend)", "hard", {}),
    ("mmftcs-fuzzy, no restart on a change", "mmftcs-fuzzy", {"fuzzy_change": 1e6}),
    ("mmftcs-fuzzy, no excitation gate", "mmftcs-fuzzy", {"fuzzy_distinct": 1e-9}),
    ("mmftcs-fuzzy, fixed scales (no noise estimate)", "mmftcs-fuzzy", {"fuzzy_noise_gain": 0.0}),
    ("mmftcs-fuzzy, blend weights not filtered (weight_filter 1)", "mmftcs-fuzzy", {"weight_filter": 1.0}),
    ("mmftcs-fuzzy, stuck offsets from the observer's filtered estimate", "mmftcs-fuzzy",
     {"fuzzy_magnitudes": "observer"}),
]


def _controller(name, params, sc, fis_decay):
    from mmftc.control.mmftcs import MMFTCSController, RecognisingHardSwitch
    from mmftc.control.registry import make_controller
    from mmftc.recognizer.recognizer import ResidualFuzzyRecognizer
    if name == "decay":
        return MMFTCSController(sc.vehicle, sc.Ts, recognizer=ResidualFuzzyRecognizer(fis_decay()), name="decay")
    if name == "hard":
        return RecognisingHardSwitch(sc.vehicle, sc.Ts, recognizer=ResidualFuzzyRecognizer(), name="hard")
    return make_controller(name, sc.vehicle, sc.Ts, **params)


def main() -> str:
    import functools

    import numpy as np

    from mmftc.calibration import Calibration, build_modeset
    from mmftc.faults import MODES
    from mmftc.paper import settled_mask
    from mmftc.recognizer.modeset import modeset_fis
    from mmftc.sim.loop import simulate
    from mmftc.sim.metrics import LAMBDA_COLUMNS, compute_metrics
    from mmftc.sim.scenario import load_scenario

    fis_decay = functools.cache(lambda: modeset_fis(build_modeset(Calibration(decay=0.3))))
    scs = {s: load_scenario(s) for s in SCENARIOS}
    head = ["option"] + [f"{s}: {k}" for s in SCENARIOS for k in ("accuracy", "wrong weight", "yaw RMS",
                                                                   "settled yaw max")]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for label, name, params in OPTIONS:
        cells = [label]
        for sc in scs.values():
            traj = simulate(sc, _controller(name, params, sc, fis_decay))
            m = compute_metrics(traj)
            st = compute_metrics(traj.where(settled_mask(traj, sc.faults.modes.switch_times)))
            wrong = "–"
            if all(c in traj for c in LAMBDA_COLUMNS):
                lam = traj.matrix(LAMBDA_COLUMNS)
                true = np.asarray(traj["true_mode"]).astype(int)
                col = np.searchsorted(np.asarray(MODES), true)
                wrong = f"{float(np.mean(1.0 - lam[np.arange(len(true)), col])):.3f}"
            cells += [f"{m['mode_accuracy']:.3f}", wrong, f"{m['yaw_rate_error_rms']:.4f}",
                      f"{st['yaw_rate_error_max']:.4f}"]
        lines.append("| " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    lines += ["", "mmftcs-fuzzy (default): mean lambda over the samples of each true mode", "",
              "| scenario | true mode | samples | " + " | ".join(f"lambda_{m}" for m in MODES) + " |",
              "|" + " --- |" * (3 + len(MODES))]
    for s, sc in scs.items():
        traj = simulate(sc, _controller("mmftcs-fuzzy", {}, sc, fis_decay))
        lam = traj.matrix(LAMBDA_COLUMNS)
        true = np.asarray(traj["true_mode"]).astype(int)
        for m in np.unique(true):
            k = true == m
            lines.append(f"| {s} | {m} | {int(k.sum())} | "
                         + " | ".join(f"{v:.3f}" for v in lam[k].mean(axis=0)) + " |")
            print(lines[-1], flush=True)
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    table_script(__file__, main)
