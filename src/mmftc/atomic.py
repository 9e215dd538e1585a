"""Atomic result files: a reader sees the old file or the new one, never half of one.

Every result the package writes (trajectories, metrics, summaries, mode sets, figures' data)
goes through these.  NaN and infinities are written to JSON as null.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Literal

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


# ---- output folders ---------------------------------------------------------------------------

def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False where unsupported."""
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0


class StagedFolder:
    """An output folder that never mixes two runs.

    Made before any work (``--out`` checked: not empty, not a file, writable; a folder that
    already holds files is refused unless ``force``); the command writes into a temporary
    folder beside it (``.NAME.tmp-PID-*``); :meth:`commit` moves that into place, replacing a
    used folder whole, and an error or an interrupt removes it, leaving the old results as they
    were.  Use as ``with StagedFolder(out, force) as tmp: ...write into tmp...``.
    """

    def __init__(self, out, force: bool = False, option: str = "--out"):
        from mmftc.errors import UserInputError
        if out is None or str(out).strip() == "":
            raise UserInputError(f"{option} is empty: give the output folder")
        self.final = Path(out)
        self.force = force
        self.option = option
        self.replaced = False
        if self.final.exists() or self.final.is_symlink():
            if not self.final.is_dir():
                raise UserInputError(f"{option} {self.final} is a file, not a folder: give a folder")
            used = next(iter(self.final.iterdir()), None) is not None
            if used and not force:
                raise UserInputError(f"{option} {self.final} already holds results: give --force to replace "
                                     "that folder whole, or choose another folder")
            self.replaced = used
        parent = self.final.absolute().parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self._clean_stale(parent)
            self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.final.name}.tmp-{os.getpid()}-", dir=parent))
            os.chmod(self.tmp, 0o777 & ~_umask())
        except OSError as e:
            raise UserInputError(f"{option} {self.final}: cannot write there "
                                 f"({e.strerror or type(e).__name__})") from None

    def _clean_stale(self, parent: Path) -> None:
        """Remove temporary folders of earlier commands on this folder whose process is gone."""
        import shutil
        for p in parent.glob(f".{self.final.name}.tmp-*"):
            try:
                pid = int(p.name[len(self.final.name) + 6:].split("-")[0])
            except ValueError:
                continue
            if not _alive(pid):
                shutil.rmtree(p, ignore_errors=True)

    def commit(self) -> Path:
        """Move the temporary folder into place (a used folder is replaced whole)."""
        import shutil
        final = self.final
        if final.is_dir() and not final.is_symlink() and next(iter(final.iterdir()), None) is not None:
            if not self.force:    # filled while we worked
                from mmftc.errors import UserInputError
                self.abort()
                raise UserInputError(f"{self.option} {final} was filled by something else while this ran: "
                                     "nothing written")
            if _exchange(self.tmp, final):
                shutil.rmtree(self.tmp, ignore_errors=True)     # now holds the old results
                return final
            old = final.with_name(f".{final.name}.old-{os.getpid()}")
            os.rename(final, old)
            os.rename(self.tmp, final)
            shutil.rmtree(old, ignore_errors=True)
            return final
        if final.is_dir() and not final.is_symlink():
            os.rmdir(final)
        os.rename(self.tmp, final)
        return final

    def abort(self) -> None:
        import shutil
        shutil.rmtree(self.tmp, ignore_errors=True)

    def __enter__(self) -> Path:
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> Literal[False]:
        if exc_type is None:
            self.commit()
        else:
            self.abort()
        return False


def check_output_file(path, option: str = "--out") -> Path:
    """An output file's path checked before any work: not empty, not a folder, its folder writable."""
    from mmftc.errors import UserInputError
    if path is None or str(path).strip() == "":
        raise UserInputError(f"{option} is empty: give the output file")
    p = Path(path)
    if p.is_dir():
        raise UserInputError(f"{option} {p} is a folder: give a file name")
    parent = p.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".check", dir=parent)
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise UserInputError(f"{option} {p}: cannot write there ({e.strerror or type(e).__name__})") from None
    return p
