"""numba's ``njit`` for the compiled paths, or a no-op where numba is missing.

numba is a dependency, but every compiled function has a numpy reference and the package must
import (and run, slowly) without it; ``AVAILABLE`` says which one runs.
"""

from __future__ import annotations

try:
    from numba import njit
    AVAILABLE = True
except ImportError:  # pragma: no cover
    AVAILABLE = False

    def njit(*a, **k):
        """Without numba: return the function unchanged (with or without decorator arguments)."""
        if a and callable(a[0]):
            return a[0]
        return lambda f: f

__all__ = ["AVAILABLE", "njit"]
