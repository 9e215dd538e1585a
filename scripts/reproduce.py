#!/usr/bin/env python3
"""The main job: python3 scripts/reproduce.py [--out DIR]

Until the paper's Tests 1 and 2 exist (issue "MMFTCS end to end"), this runs the
shipped scenario 'left-turn-modes-20' (a left turn through the Test-1 mode
timeline) with the passive controller and writes its trajectory, metrics and a
figure to results/quickstart (or DIR).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bootstrap import run_in_venv  # noqa: E402

if __name__ == "__main__":
    args = sys.argv[1:]
    out = "results/quickstart"
    if "--out" in args:
        i = args.index("--out")
        out = args[i + 1]
    sys.exit(run_in_venv(["-m", "mmftc.cli", "run", "left-turn-modes-20", "--controller", "passive",
                          "--out", out]))
