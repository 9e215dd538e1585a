"""What ``mmftc bench`` measures of a whole process: a campaign on 1 and on 2 local workers
(``campaign_speedup_2_workers``) and the CPU time of a first and a second ``mmftc run`` with an
empty numba cache (``cold_start_cpu_s``, ``warm_start_cpu_s``).  Each runs mmftc in child
processes, so it is apart from ``bench.py``'s in-process timings (docs/performance.md,
"Campaign scaling" and "Compiling")."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CAMPAIGN_SUBSET = """\
name = "bench-subset"
description = "Three of faults-1000's five families, for mmftcs, mpc and passive (498 runs)"
controllers = ["mmftcs", "mpc", "passive"]

[[families]]
name = "modes-step-sine"
scenarios = ["step-steer-20", "sine-steer-20"]
speed = [15.0, 20.0, 25.0]
duration = 4.0

[[families.faults]]
kind = "mode"
mode = [1, 2, 3, 4, 5, 6, 7]
onset = [1.0, 2.0]

[[families]]
name = "dlc"
scenarios = ["iso3888-2-40kmh"]

[[families.faults]]
kind = "none"

[[families.faults]]
kind = "mode"
mode = [1, 2, 3, 4, 5, 6, 7]
onset = [2.0]

[[families.faults]]
kind = "loss_of_effectiveness"
actuators = ["T_fl", "T_fr", "T_rl", "T_rr", "delta_f", "delta_r"]
magnitude = [0.0, 0.25, 0.5, 0.75]
onset = [2.0]

[[families.faults]]
kind = "stuck"
actuators = ["T_fl", "T_fr", "T_rl", "T_rr", "delta_f", "delta_r"]
magnitude = ["held"]
onset = [2.0]

[[families]]
name = "circle"
scenarios = ["circle-40m"]
duration = 8.0

[[families.faults]]
kind = "none"

[[families.faults]]
kind = "mode"
mode = [1, 2, 3, 4, 5, 6, 7]
onset = [4.0]

[[families.faults]]
kind = "loss_of_effectiveness"
actuators = ["T_fl", "T_fr", "T_rl", "T_rr", "delta_f", "delta_r"]
magnitude = [0.0, 0.25, 0.5, 0.75]
onset = [4.0]

[[families.faults]]
kind = "stuck"
actuators = ["T_fl", "T_fr", "T_rl", "T_rr", "delta_f", "delta_r"]
magnitude = ["held"]
onset = [4.0]
"""
"""The campaign ``campaign_speedup`` runs: three families of campaigns/faults-1000.toml as they are
there (``modes-step-sine``, ``dlc``, ``circle``), large enough that the workers' start-up (about
2 s: each imports mmftc and loads the compiled kernels) is small beside it, about 40 s on one
worker on a quiet 2-core machine (docs/performance.md, "Campaign scaling")."""

_CAMPAIGN_CHILD = """\
import json, sys
from mmftc.campaign import Campaign, load_campaign_file
spec, folder = load_campaign_file(sys.argv[1])
counts = Campaign(spec, sys.argv[2], folder).run(workers=int(sys.argv[3]))
print(json.dumps(counts))
"""


def _child_env(**more) -> dict:
    """The environment of a child process: this one's, with this mmftc first on the path."""
    src = str(Path(__file__).resolve().parent.parent)     # the src folder holding this mmftc
    path = os.environ.get("PYTHONPATH", "")
    return {**os.environ, "PYTHONPATH": src + (os.pathsep + path if path else ""), **more}


def campaign_speedup(workers: int = 2, spec_text: str = CAMPAIGN_SUBSET) -> dict:
    """``spec_text`` (a campaign TOML; by default :data:`CAMPAIGN_SUBSET`) run on 1 and on ``workers``
    local workers, each in a fresh process (``Campaign.run``: one worker runs in that process, more
    in a process pool, as ``mmftc campaign --workers N`` does), into fresh folders; the wall times of
    the runs (``Campaign.run``'s ``wall_s``: the pool's start included, the import of mmftc not)
    and their ratio.  Every run must succeed (raises RuntimeError otherwise)."""
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "bench-subset.toml"
        spec.write_text(spec_text)
        env = _child_env()
        for w in (1, workers):
            p = subprocess.run([sys.executable, "-c", _CAMPAIGN_CHILD, str(spec), str(Path(tmp) / f"out-{w}"), str(w)],
                               env=env, capture_output=True, text=True)
            if p.returncode != 0:
                raise RuntimeError(f"the bench campaign on {w} worker(s) failed: {p.stderr[-2000:]}")
            counts = json.loads(p.stdout.strip().splitlines()[-1])
            if counts["failed"] or counts["ran"] != counts["total"]:
                raise RuntimeError(f"the bench campaign on {w} worker(s): {counts}")
            out[w] = counts
    return {f"campaign_speedup_{workers}_workers": out[1]["wall_s"] / out[workers]["wall_s"],
            "campaign_subset_runs": out[1]["total"],
            "campaign_wall_s_by_workers": {str(w): c["wall_s"] for w, c in out.items()}}


START_COMMAND = ("run", "step-steer-20", "--controller", "mmftcs", "--out", "{out}", "--quiet")
"""The command ``start_cpu`` times (``{out}``: a fresh folder; the figure is drawn, as by default)."""


def start_cpu(command: tuple[str, ...] = START_COMMAND) -> dict:
    """CPU seconds (user + system, ``resource.getrusage(RUSAGE_CHILDREN)``) of ``mmftc COMMAND`` in a
    child process (``python -m mmftc.cli``) whose numba cache (``NUMBA_CACHE_DIR``) is an empty
    temporary folder (``cold_start_cpu_s``), then of the same command again with that cache now
    filled (``warm_start_cpu_s``); their wall times, and the functions compiled into the cache
    (``.nbi`` index files, one per compiled function).  ``{out}`` in the command is a fresh folder
    each time.  Raises RuntimeError if the command fails; None on a platform without
    ``resource`` (Windows)."""
    try:
        import resource
    except ImportError:          # pragma: no cover - Windows
        return {"cold_start_cpu_s": None, "warm_start_cpu_s": None}
    res: dict = {}
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        env = _child_env(NUMBA_CACHE_DIR=cache)
        for label in ("cold", "warm"):
            args = [a.replace("{out}", str(Path(out) / label)) for a in command]
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            p = subprocess.run([sys.executable, "-m", "mmftc.cli", *args], env=env, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            if p.returncode != 0:
                raise RuntimeError(f"`mmftc {' '.join(args)}` failed ({label} cache): {p.stderr[-2000:]}")
            res[f"{label}_start_cpu_s"] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
            res[f"{label}_start_wall_s"] = wall
            if label == "cold":
                res["cold_start_compiled_functions"] = sum(1 for _ in Path(cache).rglob("*.nbi"))
    res["start_command"] = "mmftc " + " ".join(command)
    return res
