"""Create the project's virtual environment (.venv) on first use and keep it in step with pyproject.toml.

Only the Python standard library is used here, so this works on a fresh machine
with nothing but Python (3.11+) and pip.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / ".venv"
STAMP = VENV / ".mmftc-install-stamp"


def _venv_python() -> Path:
    return VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def ensure_venv(extras: str = "test") -> Path:
    """Return the venv's python, creating the venv and installing the package (editable) if needed."""
    if sys.version_info < (3, 11):   # noqa: UP036 -- this runs under whichever python3 is on the machine
        sys.exit(f"mmftc needs Python 3.11 or newer; this is {sys.version.split()[0]}")
    py = _venv_python()
    want = hashlib.sha256((ROOT / "pyproject.toml").read_bytes() + extras.encode()).hexdigest()
    if py.exists() and STAMP.exists() and STAMP.read_text().strip() == want:
        return py
    if not py.exists():
        print(f"[bootstrap] creating virtual environment in {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True, clear=False).create(VENV)
    print("[bootstrap] installing mmftc and its dependencies (first run only)", flush=True)
    pip = [str(py), "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.check_call(pip + ["install", "--upgrade", "pip"])
    target = f".[{extras}]" if extras else "."
    subprocess.check_call(pip + ["install", "-e", target], cwd=ROOT)
    STAMP.write_text(want + "\n")
    return py


def run_in_venv(args: list[str], extras: str = "test", env: dict[str, str] | None = None) -> int:
    """Run the venv's python with ``args`` in the project folder; ``env``: variables to set on top
    of this process's environment."""
    py = ensure_venv(extras)
    env = {**os.environ, **(env or {})}
    env.setdefault("MPLBACKEND", "Agg")
    # one BLAS thread: these problems are small, and two cores are shared (DESIGN.md §6)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("OMP_NUM_THREADS", "1")
    return subprocess.call([str(py)] + args, cwd=ROOT, env=env)


def table_script(file: str, main) -> None:
    """The body of a script that prints a markdown table: run ``main()`` inside the project's venv
    (re-running ``file`` there if this is not it) and write its table to ``--out FILE`` if given."""
    if os.environ.get("MMFTC_IN_VENV") != "1":
        py = ensure_venv()
        env = dict(os.environ, MMFTC_IN_VENV="1", OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
        sys.exit(subprocess.call([str(py), file, *sys.argv[1:]], env=env))
    table = main()
    if "--out" in sys.argv:
        Path(sys.argv[sys.argv.index("--out") + 1]).write_text(table)
