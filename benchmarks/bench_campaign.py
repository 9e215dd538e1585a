#!/usr/bin/env python3
"""The smoke campaign (campaigns/smoke.toml, 18 runs) with local processes: wall time.

    .venv/bin/python benchmarks/bench_campaign.py [--workers 2] [--bound 60] [--json FILE]

What the test suite checks about this campaign (rows, summary, resume) stays in
tests/test_campaign.py; how long it takes is measured here (DESIGN.md §5).  Exit status 1
if it takes longer than ``--bound`` seconds (60 on a 2-core machine, as the suite once asserted).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from mmftc.bench import machine, print_results  # noqa: E402
from mmftc.cli import main  # noqa: E402

SMOKE = Path(__file__).resolve().parent.parent / "campaigns" / "smoke.toml"

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--bound", type=float, default=60.0)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        rc = main(["campaign", str(SMOKE), "--out", str(Path(tmp) / "smoke"), "--csv", "-q",
                   "--workers", str(a.workers)])
        wall = time.perf_counter() - t0
    m = machine()
    print_results({"smoke_campaign_wall_s": wall, "workers": a.workers, "bound_s": a.bound,
                   "machine": f"{m['processor']}, {m['cores']} cores, Python {m['python']}"}, a.json)
    sys.exit(0 if rc == 0 and wall < a.bound else 1)
