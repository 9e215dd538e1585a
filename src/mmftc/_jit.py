"""numba's ``njit`` for the compiled paths, or a no-op where numba is missing; and the one switch
that selects the compiled paths or the numpy reference for the whole stack.

numba is a dependency, but every compiled function has a numpy reference and the package must
import (and run, slowly) without it; ``AVAILABLE`` says whether numba is there.

The switch (the one place that decides, :func:`use_compiled`):

* default: compiled when numba is available; the environment variable ``MMFTC_COMPILED=0``
  (read at import) makes the numpy reference the default;
* ``set_compiled(False)`` sets it for the process (``set_compiled(None)``: back to the
  default); used as ``with set_compiled(False): ...`` it is restored on exit;
* objects (``Plant``, ``ControllerBank``) read it when they are built and keep their choice;
  functions (``zoh_integral``, ``axle_slip_angle``) read it at each call.  Their old
  ``compiled=`` arguments and config fields remain for callers that pin one path (equivalence
  tests, the benchmark's numpy figure): ``None`` (the default) means the switch.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def cache_dir() -> Path:
    """Where numba keeps mmftc's compiled functions: ``NUMBA_CACHE_DIR`` where it is set, else the
    user's cache folder (``$XDG_CACHE_HOME/mmftc/numba``, ``~/.cache/mmftc/numba``; on Windows
    ``%LOCALAPPDATA%\\mmftc\\numba``), not the installed package's folders: compiled once per machine
    and user, and a read-only install does not recompile at every run (docs/performance.md,
    "Compiling")."""
    env = os.environ.get("NUMBA_CACHE_DIR", "").strip()
    if env:
        return Path(env)
    if sys.platform.startswith("win"):
        base = Path(os.environ.get("LOCALAPPDATA") or Path.home() / "AppData" / "Local")
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "mmftc" / "numba"


def _use_cache_dir() -> None:
    """Point numba's cache at :func:`cache_dir` unless the user did (``NUMBA_CACHE_DIR``); where the
    folder cannot be made, numba keeps its own choice."""
    if os.environ.get("NUMBA_CACHE_DIR", "").strip():
        return
    d = cache_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    if not os.access(d, os.W_OK):
        return
    if "numba" in sys.modules:      # imported before mmftc: its config has read the environment already
        sys.modules["numba"].config.CACHE_DIR = str(d)
    else:
        os.environ["NUMBA_CACHE_DIR"] = str(d)


_use_cache_dir()

try:
    from numba import njit, prange
    AVAILABLE = True
except ImportError:  # pragma: no cover
    AVAILABLE = False
    prange = range  # type: ignore[misc]

    def njit(*a, **k):  # type: ignore[no-redef]  # the stand-in for numba's, only without numba
        """Without numba: return the function unchanged (with or without decorator arguments)."""
        if a and callable(a[0]):
            return a[0]
        return lambda f: f


def num_threads() -> int:
    """The threads numba's parallel functions (``parallel=True``, ``prange``) use in this thread:
    ``numba.get_num_threads()`` (``NUMBA_NUM_THREADS``, by default the usable cores); 1 without
    numba."""
    if not AVAILABLE:
        return 1
    import numba
    return int(numba.get_num_threads())


def _env_default() -> bool:
    return os.environ.get("MMFTC_COMPILED", "1").strip().lower() not in ("0", "false", "no", "off")


_DEFAULT = _env_default()
_state = [_DEFAULT]


def use_compiled(choice: bool | None = None) -> bool:
    """True when the compiled path runs: numba is available and ``choice`` (None: the switch) is on."""
    return AVAILABLE and bool(_state[0] if choice is None else choice)


class set_compiled:
    """Set the switch (``None``: the default, i.e. numba available and ``MMFTC_COMPILED`` not 0).

    Takes effect at once; as a context manager the previous value comes back on exit.
    """

    def __init__(self, flag: bool | None):
        self.previous = _state[0]
        _state[0] = _DEFAULT if flag is None else bool(flag)

    def __enter__(self) -> set_compiled:
        return self

    def __exit__(self, *exc) -> None:
        _state[0] = self.previous


__all__ = ["AVAILABLE", "cache_dir", "njit", "num_threads", "prange", "set_compiled", "use_compiled"]
