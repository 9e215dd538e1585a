"""The trajectory record: one row per control step, named columns, saved as CSV and read back.

The CSV's first line is ``# mmftc-trajectory 1 <json metadata>``; the second the
column names; then one row per step, every number written with 17 significant
digits so that reading it back gives the same floats.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from mmftc.atomic import atomic_write_json, atomic_write_text, json_default  # noqa: F401 (re-exported)

_MAGIC = "# mmftc-trajectory 1 "


class Trajectory:
    """Named columns of equal length, and metadata."""

    def __init__(self, columns: Mapping[str, np.ndarray], meta: Mapping | None = None):
        cols = {k: np.asarray(v, dtype=float) for k, v in columns.items()}
        lengths = {len(v) for v in cols.values()}
        if len(lengths) > 1:
            raise ValueError(f"trajectory columns differ in length: {sorted(lengths)}")
        self.columns = cols
        self.meta = dict(meta or {})

    @classmethod
    def from_rows(cls, rows: Iterable[Mapping[str, float]], meta: Mapping | None = None) -> Trajectory:
        rows = list(rows)
        names: list[str] = []
        seen = set()
        for r in rows:
            for k in r:
                if k not in seen:
                    seen.add(k)
                    names.append(k)
        cols = {n: np.array([float(r.get(n, np.nan)) for r in rows]) for n in names}
        return cls(cols, meta)

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"no column {name!r} in the trajectory") from None

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    @property
    def names(self) -> list[str]:
        return list(self.columns)

    def where(self, mask) -> Trajectory:
        """The rows where ``mask`` is true (same metadata)."""
        mask = np.asarray(mask, dtype=bool)
        return Trajectory({k: v[mask] for k, v in self.columns.items()}, self.meta)

    def matrix(self, names: Iterable[str]) -> np.ndarray:
        return np.stack([self[n] for n in names], axis=-1)

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write atomically (temporary file in the same folder, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        buf = io.StringIO()
        buf.write(_MAGIC + json.dumps(self.meta, sort_keys=True, default=json_default) + "\n")
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.names)
        data = self.matrix(self.names) if self.columns else np.zeros((0, 0))
        for row in data:
            w.writerow([repr(float(v)) for v in row])
        atomic_write_text(path, buf.getvalue())
        return path

    @classmethod
    def from_csv(cls, path: str | os.PathLike) -> Trajectory:
        """Read a file written by :meth:`to_csv`; a file that is not one, or whose rows do not
        agree with its metadata (a truncated file, a row of the wrong length, a header only),
        is a UserInputError naming the file and the line."""
        from mmftc.errors import UserInputError
        from mmftc.userfiles import read_user_text
        text = read_user_text(path, "trajectory", max_bytes=1_000_000_000)
        lines = text.split("\n")
        first = lines[0]
        if not first.startswith(_MAGIC):
            raise UserInputError(f"{path} is not an mmftc trajectory file (first line must start with "
                                 f"{_MAGIC.strip()!r})")
        try:
            meta = json.loads(first[len(_MAGIC):])
        except ValueError as e:
            raise UserInputError(f"{path}: line 1: the metadata is not JSON ({e})") from None
        if not isinstance(meta, dict):
            raise UserInputError(f"{path}: line 1: the metadata is not a JSON object")
        reader = csv.reader(io.StringIO("\n".join(lines[1:])))
        names = next(reader, None)
        if not names:
            raise UserInputError(f"{path}: line 2: no column names (the file ends after its first line)")
        rows = []
        for i, r in enumerate(reader, start=3):
            if not r:
                continue
            if len(r) != len(names):
                raise UserInputError(f"{path}: line {i} has {len(r)} values, the header {len(names)} "
                                     "(a truncated or damaged file)")
            try:
                rows.append([float(v) for v in r])
            except ValueError:
                raise UserInputError(f"{path}: line {i} holds a value that is not a number") from None
        expect = meta.get("steps_run")
        if isinstance(expect, int) and not isinstance(expect, bool) and expect != len(rows):
            raise UserInputError(f"{path}: {len(rows)} rows, but its metadata says steps_run = {expect} "
                                 "(a truncated or damaged file)")
        data = np.array(rows, dtype=float).reshape(len(rows), len(names))
        return cls({n: data[:, i] for i, n in enumerate(names)}, meta)
