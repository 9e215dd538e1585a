"""Atomic result files: a reader sees the old file or the new one, never half of one.

Every result the package writes (trajectories, metrics, summaries, mode sets, figures' data)
goes through these.  NaN and infinities are written to JSON as null.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np


def json_default(o):
    """JSON for numpy scalars and arrays."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` so that readers see the old file or the new one, never half."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())            # mkstemp makes 0600; a result file is the user's usual
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _finite_or_none(o):
    """NaN and infinities are not JSON: write them as null."""
    if isinstance(o, float) and not np.isfinite(o):
        return None
    if isinstance(o, dict):
        return {k: _finite_or_none(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite_or_none(v) for v in o]
    return o


def atomic_write_json(path: str | os.PathLike, obj) -> None:
    text = json.dumps(_finite_or_none(obj), indent=2, sort_keys=False, default=json_default, allow_nan=False)
    atomic_write_text(path, text + "\n")
