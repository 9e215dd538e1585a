#!/usr/bin/env python3
"""One recognizer call against scikit-fuzzy's ControlSystemSimulation on the same fuzzy system.

    .venv/bin/python benchmarks/bench_recognizer.py [--repeat 200] [--json FILE]

Both evaluate the shipped recognizer (3 inputs, 30 rules, 8 outputs of 8 levels) on the
same random feature vectors, side by side in one run; the outputs are checked equal to
1e-6 first.  Medians over the repetitions; one BLAS thread.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from mmftc.modeset import load_modeset, modeset_fis  # noqa: E402
from mmftc.recognizer.compare import skfuzzy_eval, to_skfuzzy  # noqa: E402
from mmftc.recognizer.recognizer import FuzzyRecognizer  # noqa: E402

warnings.filterwarnings("ignore", category=DeprecationWarning)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=200)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    fis = modeset_fis(load_modeset())
    rec = FuzzyRecognizer(fis)
    sim, ins, outs = to_skfuzzy(fis)
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(*v.range, a.repeat) for v in fis.inputs])
    ours_t, theirs_t, err = [], [], 0.0
    for x in X:
        t0 = time.perf_counter()
        lam = rec.weights(x)[0]
        ours_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        theta = skfuzzy_eval(sim, ins, outs, x)
        theirs_t.append(time.perf_counter() - t0)
        err = max(err, float(np.abs(lam - theta / theta.sum()).max()))
    assert err < 1e-6, err
    t0 = time.perf_counter()
    rec.weights(X)
    batch_us = (time.perf_counter() - t0) / len(X) * 1e6
    res = {
        "recognizer_call_us": statistics.median(ours_t) * 1e6,
        "skfuzzy_call_us": statistics.median(theirs_t) * 1e6,
        "recognizer_vs_skfuzzy_ratio": statistics.median(theirs_t) / statistics.median(ours_t),
        "recognizer_batched_us_per_input": batch_us,
        "max_abs_lambda_difference": err,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
    }
    for k, v in res.items():
        print(f"{k:<34} {v:.4g}" if isinstance(v, float) else f"{k:<34} {v}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
