#!/usr/bin/env python3
"""The test suite: python3 scripts/test.py [pytest arguments]

Creates .venv with the package and its test extras on first use, then runs pytest.

Without arguments (what CI runs, .ci/run) it is the whole check, in this order:

1. the linters, ``ruff check .`` and ``mypy`` (their settings are in pyproject.toml);
2. pytest, the whole suite;
3. pytest again on a fast subset (``NUMPY_SUBSET``) with ``MMFTC_COMPILED=0``: the numpy
   reference paths, which the main run reaches only where a test pins them (skipped when
   ``MMFTC_COMPILED=0`` is set already: then step 2 ran on them).

Every step runs even when one before it failed; the exit code is non-zero when any did
(pytest's own where the main run failed).  With pytest arguments only pytest runs, with those
arguments.
"""

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bootstrap import run_in_venv  # noqa: E402

LINTERS = (("ruff", ["-m", "ruff", "check", "."]), ("mypy", ["-m", "mypy"]))
"""The lint steps: a name and the arguments of the venv's python."""
NUMPY_SUBSET = ("tests/test_plant.py", "tests/test_lqr_mpc.py", "tests/test_tyre.py")
"""Run once more with ``MMFTC_COMPILED=0``: the plant, the LQR-MPC and the tyre on the numpy
reference (under a minute on the 2-core machine)."""


def _compiled_off() -> bool:
    """``MMFTC_COMPILED`` already selects the numpy reference (read as mmftc._jit reads it)."""
    return os.environ.get("MMFTC_COMPILED", "1").strip().lower() in ("0", "false", "no", "off")


def main(args: list[str]) -> int:
    if args:
        return run_in_venv(["-m", "pytest", *args])
    failed: list[str] = []
    for name, cmd in LINTERS:
        print(f"[test] {name}", flush=True)
        if run_in_venv(cmd) != 0:
            failed.append(name)
    print("[test] pytest", flush=True)
    rc = run_in_venv(["-m", "pytest"])
    if rc != 0:
        failed.append("pytest")
    if not _compiled_off():
        print("[test] pytest with MMFTC_COMPILED=0 on " + " ".join(NUMPY_SUBSET), flush=True)
        if run_in_venv(["-m", "pytest", "-q", *NUMPY_SUBSET], env={"MMFTC_COMPILED": "0"}) != 0:
            failed.append("pytest with MMFTC_COMPILED=0")
    if failed:
        print(f"[test] failed: {', '.join(failed)}", flush=True)
        return rc or 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
