#!/usr/bin/env python3
"""One recognizer call against scikit-fuzzy's ControlSystemSimulation on the same fuzzy system.

    .venv/bin/python benchmarks/bench_recognizer.py [--n 300] [--json FILE]

Both evaluate the shipped recognizer (3 inputs, 30 rules, 8 outputs of 8 levels) on the same
random feature vectors, side by side in one run; the outputs are checked equal to 1e-6 first.
Medians over the calls; one BLAS thread.  (`mmftc bench` reports the same figures.)
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402

from mmftc.bench import machine, print_results, recognizer_vs_skfuzzy  # noqa: E402

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    m = machine()
    print_results({**recognizer_vs_skfuzzy(a.n),
                   "machine": f"{m['processor']}, {m['cores']} cores, Python {m['python']}"},
                  a.json)
