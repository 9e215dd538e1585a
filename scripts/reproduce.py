#!/usr/bin/env python3
"""The main job: python3 scripts/reproduce.py [--out DIR]

Reproduces the paper's Tests 1 and 2 with every controller (`mmftc paper`) and writes
summary.json, report.md, the figures and one trajectory per run to results/paper (or DIR).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bootstrap import run_in_venv  # noqa: E402

if __name__ == "__main__":
    args = sys.argv[1:]
    out = "results/paper"
    if "--out" in args:
        out = args[args.index("--out") + 1]
    sys.exit(run_in_venv(["-m", "mmftc.cli", "paper", "--out", out]))
