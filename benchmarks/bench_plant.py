#!/usr/bin/env python3
"""The 8DOF plant alone: simulated seconds per wall second, compiled (numba) and numpy reference.

    .venv/bin/python benchmarks/bench_plant.py [--json FILE]

A 3 deg step steer at 20 m/s with constant torques, 10 s simulated for the compiled plant and
1 s for the numpy reference (it is ~200x slower); the compile happens before the timing.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402

from mmftc.bench import machine, plant_realtime_factor, print_results  # noqa: E402

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    fast = plant_realtime_factor(True, 10.0)
    ref = plant_realtime_factor(False, 1.0)
    m = machine()
    print_results({"plant_realtime_factor_compiled": fast, "plant_realtime_factor_numpy": ref,
                   "compiled_vs_numpy_ratio": fast / ref,
                   "machine": f"{m['processor']}, {m['cores']} cores, Python {m['python']}"}, a.json)
