#!/usr/bin/env python3
"""The design options of the per-actuator fault estimate, side by side (docs/estimation.md).

    python3 scripts/estimation_options.py [--out FILE.md]

Runs Tests 1 and 2 (the typical modes) and a small set of faults the typical set does not name
with each option — every one a setting of a registered controller — and prints the yaw-rate
RMS, the mode accuracy and, for the off-nominal faults, the fault cost (yaw-rate RMS above the
same controller's fault-free run) as a table.  About a minute on two cores.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bootstrap import table_script  # noqa: E402

OPTIONS = [
    ("Table 2's magnitudes only (mmftcs-typical)", "mmftcs-typical", {}),
    ("estimated, fit quality ignored", "mmftcs", {"estimate_quality_power": 0.0}),
    ("estimated, stuck never designed as stuck", "mmftcs", {"estimate_held_min": 2.0}),
    ("estimated, every stuck reading designed as stuck", "mmftcs", {"estimate_held_min": 0.0}),
    ("estimated, window 12 samples", "mmftcs", {"estimate_window": 12}),
    ("estimated, no slope memory", "mmftcs", {"estimate_memory": 0.0}),
    ("estimated, no restart at a change", "mmftcs", {"estimate_change": 0.0}),
    ("estimated, steer scale 0.1 deg (the residual recognizer's)", "mmftcs",
     {"residual_steer_scale": 0.0017453292519943296}),
    ("estimated, evidence 2", "mmftcs", {"estimate_evidence": 2.0}),
    ("estimated, the paper's weights for a lost steer (stuck_steer_yaw 1)", "mmftcs", {"stuck_steer_yaw": 1.0}),
    ("estimated, blend filter 0.6 (the other MMFTCS's)", "mmftcs", {"weight_filter": 0.6}),
    ("estimated (mmftcs, the default)", "mmftcs", {}),
    ("the true fault (fault-oracle)", "fault-oracle", {}),
    ("the true fault, the paper's weights for a lost steer (fault-oracle, stuck_steer_yaw 1)", "fault-oracle",
     {"stuck_steer_yaw": 1.0}),
    ("no fault tolerance (mpc)", "mpc", {}),
]

OFF_NOMINAL = [   # (label, scenario, faults[, speed m/s])
    ("front steer stuck at onset (sine)", "sine-steer-20",
     [{"actuators": ["delta_f"], "kind": "stuck", "start": 1.0}]),
    ("front steer sigma 0.2 (step)", "step-steer-20",
     [{"actuators": ["delta_f"], "kind": "loss_of_effectiveness", "sigma": 0.2, "start": 1.0}]),
    ("rear steer offset -1 deg (step)", "step-steer-20",
     [{"actuators": ["delta_r"], "kind": "offset", "delta": -0.01745, "start": 1.0}]),
    ("T_fr stuck at 298 N·m (lane change)", "iso3888-2-40kmh",
     [{"actuators": ["T_fr"], "kind": "stuck", "value": 298.0, "start": 2.0}]),
    ("T_rl sigma 0.3 (sine with dwell, mu 0.5)", "sine-with-dwell-80kmh",
     [{"actuators": ["T_rl"], "kind": "loss_of_effectiveness", "sigma": 0.3, "start": 0.5}]),
    ("front steer offset +0.5 deg (lane change, 50 km/h)", "iso3888-2-40kmh",
     [{"actuators": ["delta_f"], "kind": "offset", "delta": 0.008727, "start": 2.0}], 13.89),
    ("rear steer sigma 0.2 (sine, 15 m/s)", "sine-steer-20",
     [{"actuators": ["delta_r"], "kind": "loss_of_effectiveness", "sigma": 0.2, "start": 1.0}], 15.0),
]


def main() -> str:
    import copy
    import tomllib

    from mmftc.control.registry import make_controller
    from mmftc.sim.loop import simulate
    from mmftc.sim.metrics import compute_metrics
    from mmftc.sim.scenario import load_scenario, parse_scenario, shipped_dir

    tests = {t: load_scenario(t) for t in ("test1", "test2")}
    cases = []
    for label, name, faults, *speed in OFF_NOMINAL:
        d = tomllib.loads((shipped_dir() / f"{name}.toml").read_text())
        if speed:
            d["speed"] = {"initial": speed[0], "target": speed[0]}     # as a campaign sets it
        d.pop("faults", None)
        d.pop("modes", None)
        if "with-dwell" in name:
            d["road"] = {"mu": 0.5}
        free = parse_scenario(copy.deepcopy(d))
        d["faults"] = faults
        cases.append((label, free, parse_scenario(d)))

    head = (["option", "T1 RMS", "T1 acc", "T1 RMS before the first fault", "T2 RMS", "T2 acc",
             "T2 RMS before the first fault"] + [c[0] for c in cases])
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for label, name, params in OPTIONS:
        cells = [label]
        for sc in tests.values():
            traj = simulate(sc, make_controller(name, sc.vehicle, sc.Ts, **params))
            m = compute_metrics(traj)
            acc = m["mode_accuracy"]
            first = traj["t"] < sc.faults.modes.switch_times[0] - 1e-9
            e = (traj["gamma"] - traj["gamma_r"])[first]
            cells += [f"{m['yaw_rate_error_rms']:.5f}", "–" if acc is None else f"{acc:.3f}",
                      f"{float((e ** 2).mean() ** 0.5):.5f}"]
        for _, free, faulty in cases:
            f0 = compute_metrics(simulate(free, make_controller(name, free.vehicle, free.Ts, **params)))
            f1 = compute_metrics(simulate(faulty, make_controller(name, faulty.vehicle, faulty.Ts, **params)))
            cells.append(f"{f1['yaw_rate_error_rms'] - f0['yaw_rate_error_rms']:+.4f}"
                         + ("" if f1["stable"] else " (diverged)"))
        lines.append("| " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    table_script(__file__, main)
