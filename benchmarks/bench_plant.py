#!/usr/bin/env python3
"""The 8DOF plant alone: simulated seconds per wall second, compiled (numba) and numpy reference.

    .venv/bin/python benchmarks/bench_plant.py [--json FILE]

A 3 deg step steer at 20 m/s with constant torques, 10 s simulated for the compiled plant and
1 s for the numpy reference (it is ~200x slower); the compile happens before the timing.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from mmftc.params import vehicle_preset  # noqa: E402
from mmftc.vehicle.plant import Plant, PlantConfig  # noqa: E402


def realtime_factor(plant, seconds):
    s = plant.initial_state(20.0)
    u = np.array([np.radians(3.0), 0.0, 60.0, 60.0, 60.0, 60.0])
    mu = np.ones(4)
    plant.step(s, u, mu, 0.05)                      # compile / warm up
    n = int(round(seconds / 0.05))
    t0 = time.perf_counter()
    for _ in range(n):
        s = plant.step(s, u, mu, 0.05)
    return seconds / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    veh = vehicle_preset()
    fast = realtime_factor(Plant(veh, PlantConfig(compiled=True)), 10.0)
    ref = realtime_factor(Plant(veh, PlantConfig(compiled=False)), 1.0)
    res = {"plant_realtime_factor_compiled": fast, "plant_realtime_factor_numpy": ref,
           "compiled_vs_numpy_ratio": fast / ref,
           "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"}
    for k, v in res.items():
        print(f"{k:<34} {v:.4g}" if isinstance(v, float) else f"{k:<34} {v}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
