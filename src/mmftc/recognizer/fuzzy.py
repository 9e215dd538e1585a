"""A Mamdani fuzzy inference engine (Section 3.1.2), vectorised over a batch of inputs.

MATLAB Fuzzy Logic Toolbox defaults: AND = min, OR = max, implication = min,
aggregation = max, centroid defuzzification.  Membership functions: ``trimf``,
``trapmf``, ``gaussmf`` (MATLAB's parameter conventions).  Reads and writes MATLAB
``.fis`` files.

Defuzzification.  The output universe is sampled on ``num_points`` points; then

* ``centroid="polyline"`` (default): the aggregate is the piecewise-linear function
  through the sample points *and* the points where each output term crosses its
  activation level, integrated exactly -- what scikit-fuzzy's
  ``ControlSystemSimulation`` does, so the two agree to round-off;
* ``centroid="discrete"``: ``sum(x mu) / sum(mu)`` on the sample points, MATLAB's
  ``evalfis`` (which uses 101 points).

When no rule fires for an output (its aggregate is zero), the output is the
midpoint of its range -- MATLAB's convention -- and the result says so
(``FISResult.fired``); it is never NaN.  Inputs are clipped to their ranges.
NaN or infinite inputs raise ``ValueError`` naming the input.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mmftc._jit import use_compiled

MF_KINDS = ("trimf", "trapmf", "gaussmf")
_NPARAMS = {"trimf": 3, "trapmf": 4, "gaussmf": 2}


@dataclass(frozen=True)
class MF:
    """One membership function with MATLAB's parameters.

    trimf [a b c]; trapmf [a b c d]; gaussmf [sigma c].
    """

    kind: str
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.kind not in MF_KINDS:
            raise ValueError(f"MF.kind = {self.kind!r} is not allowed: must be one of {', '.join(MF_KINDS)}")
        p = tuple(float(v) for v in self.params)
        object.__setattr__(self, "params", p)
        if len(p) != _NPARAMS[self.kind] or not all(math.isfinite(v) for v in p):
            raise ValueError(f"MF {self.kind} needs {_NPARAMS[self.kind]} finite parameters, got {self.params!r}")
        if self.kind in ("trimf", "trapmf") and any(b < a for a, b in zip(p, p[1:])):
            raise ValueError(f"MF {self.kind} parameters must be non-decreasing, got {p!r}")
        if self.kind == "gaussmf" and not p[0] > 0:
            raise ValueError(f"MF gaussmf sigma must be > 0, got {p[0]!r}")

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        p = self.params
        if self.kind == "gaussmf":
            s, c = p
            return np.exp(-0.5 * ((x - c) / s) ** 2)
        if self.kind == "trimf":
            a, b, c = p
            p = (a, b, b, c)
        a, b, c, d = p
        up = np.where(b > a, (x - a) / (b - a if b > a else 1.0), (x >= a).astype(float))
        down = np.where(d > c, (d - x) / (d - c if d > c else 1.0), (x <= d).astype(float))
        return np.clip(np.minimum(up, down), 0.0, 1.0)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return () if self.kind == "gaussmf" else self.params


@dataclass(frozen=True)
class Variable:
    name: str
    range: tuple[float, float]
    terms: tuple[tuple[str, MF], ...]

    def __post_init__(self) -> None:
        lo, hi = (float(v) for v in self.range)
        if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
            raise ValueError(f"variable {self.name!r}: range {self.range!r} must be finite with high > low")
        object.__setattr__(self, "range", (lo, hi))
        if not self.terms:
            raise ValueError(f"variable {self.name!r} has no membership functions")

    def memberships(self, x) -> np.ndarray:
        """Membership of x (batch,) in every term: (batch, n_terms)."""
        return np.stack([mf(x) for _, mf in self.terms], axis=-1)


@dataclass(frozen=True)
class Rule:
    """MATLAB rule: 1-based term index per input (0: not used, negative: NOT) and per output."""

    antecedent: tuple[int, ...]
    consequent: tuple[int, ...]
    weight: float = 1.0
    connection: int = 1
    """1: AND, 2: OR."""


@dataclass(frozen=True)
class FISResult:
    outputs: np.ndarray
    """(batch, n_outputs) crisp outputs."""
    fired: np.ndarray
    """(batch, n_outputs) False where no rule fired and the midpoint was returned."""
    firing: np.ndarray
    """(batch, n_rules) firing strengths (after the rule weights)."""


@dataclass(frozen=True)
class FIS:
    name: str
    inputs: tuple[Variable, ...]
    outputs: tuple[Variable, ...]
    rules: tuple[Rule, ...]
    num_points: int = 1001
    centroid: str = "polyline"
    and_method: str = "min"
    or_method: str = "max"
    imp_method: str = "min"
    agg_method: str = "max"
    defuzz_method: str = "centroid"
    compiled: bool | None = field(default=None, compare=False)
    """Evaluate with the numba-compiled loops of ``fastfis.py`` (the same arithmetic, tested
    equal); False: the vectorised numpy code below, the reference; None: the package's one
    switch (``mmftc._jit.use_compiled``)."""
    _cache: dict = field(default_factory=dict, compare=False, repr=False, init=False)

    def __post_init__(self) -> None:
        for attr, want in (("and_method", "min"), ("or_method", "max"), ("imp_method", "min"),
                           ("agg_method", "max"), ("defuzz_method", "centroid")):
            if getattr(self, attr) != want:
                raise ValueError(f"FIS.{attr} = {getattr(self, attr)!r} is not supported: only {want!r}")
        if self.centroid not in ("polyline", "discrete"):
            raise ValueError(f"FIS.centroid = {self.centroid!r} is not allowed: must be 'polyline' or 'discrete'")
        if not (isinstance(self.num_points, int) and self.num_points >= 3):
            raise ValueError(f"FIS.num_points = {self.num_points!r} is not allowed: must be an integer >= 3")
        for i, r in enumerate(self.rules):
            if len(r.antecedent) != len(self.inputs) or len(r.consequent) != len(self.outputs):
                raise ValueError(f"rule {i + 1} has {len(r.antecedent)} inputs and {len(r.consequent)} outputs; "
                                 f"the system has {len(self.inputs)} and {len(self.outputs)}")
            for v, idx in zip(self.inputs + self.outputs, r.antecedent + r.consequent):
                if abs(idx) > len(v.terms):
                    raise ValueError(f"rule {i + 1} names term {idx} of {v.name!r}, which has {len(v.terms)}")
            if r.connection not in (1, 2):
                raise ValueError(f"rule {i + 1}: connection {r.connection!r} must be 1 (AND) or 2 (OR)")
            if not (0.0 <= r.weight <= 1.0):
                raise ValueError(f"rule {i + 1}: weight {r.weight!r} must be in [0, 1]")

    # ------------------------------------------------------------------
    def _universe(self, o: int):
        key = ("u", o)
        if key not in self._cache:
            var = self.outputs[o]
            lo, hi = var.range
            u = np.linspace(lo, hi, self.num_points)
            mfs = var.memberships(u).T                      # (T, N)
            self._cache[key] = (u, mfs)
        return self._cache[key]

    def _output_groups(self) -> list:
        """Outputs that share a range and membership functions, evaluated together."""
        if "groups" not in self._cache:
            _, cons, _, _ = self._tables()
            if (cons < 0).any():
                raise ValueError("negated consequents are not supported")
            sig: dict = {}
            for o, v in enumerate(self.outputs):
                sig.setdefault((v.range, v.terms), []).append(o)
            groups = []
            for (_rng, terms), outs in sig.items():
                u, mfs = self._universe(outs[0])
                T = len(terms)
                sel = np.zeros((len(self.rules), len(outs), T))
                for k, o in enumerate(outs):
                    for r in range(len(self.rules)):
                        if cons[r, o] > 0:
                            sel[r, k, cons[r, o] - 1] = 1.0
                used = sel.max(axis=0) > 0                                   # (O_g, T)
                groups.append((outs, (u, mfs, sel, used)))
            self._cache["groups"] = groups
        return self._cache["groups"]

    def _tables(self):
        if "rules" not in self._cache:
            ante = np.array([r.antecedent for r in self.rules], dtype=int).reshape(len(self.rules), len(self.inputs))
            cons = np.array([r.consequent for r in self.rules], dtype=int).reshape(len(self.rules), len(self.outputs))
            w = np.array([r.weight for r in self.rules], dtype=float)
            conn = np.array([r.connection for r in self.rules], dtype=int)
            self._cache["rules"] = (ante, cons, w, conn)
        return self._cache["rules"]

    def evaluate(self, X) -> FISResult:
        """Evaluate a batch: X of shape (batch, n_inputs) or (n_inputs,)."""
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        X = np.atleast_2d(X)
        if X.shape[1] != len(self.inputs):
            raise ValueError(f"expected {len(self.inputs)} inputs, got {X.shape[1]}")
        for j, var in enumerate(self.inputs):
            bad = ~np.isfinite(X[:, j])
            if bad.any():
                raise ValueError(f"input {var.name!r} is not finite ({X[bad, j][0]!r}): "
                                 "a fuzzy system needs finite inputs")
        B = X.shape[0]
        if use_compiled(self.compiled):
            from mmftc.recognizer import fastfis
            return self._evaluate_compiled(fastfis, X, single)
        ante, cons, w, conn = self._tables()
        # antecedent degrees (B, R)
        n_r = len(self.rules)
        and_deg = np.ones((B, n_r))
        or_deg = np.zeros((B, n_r))
        for j, var in enumerate(self.inputs):
            x = np.clip(X[:, j], *var.range)
            mu = var.memberships(x)                          # (B, T)
            idx = ante[:, j]
            used = idx != 0
            if not used.any():
                continue
            vals = mu[:, np.abs(idx[used]) - 1]
            vals = np.where(idx[used] < 0, 1.0 - vals, vals)
            and_deg[:, used] = np.minimum(and_deg[:, used], vals)
            or_deg[:, used] = np.maximum(or_deg[:, used], vals)
        firing = np.where(conn == 1, and_deg, or_deg) * w    # (B, R)

        out = np.empty((B, len(self.outputs)))
        fired = np.zeros((B, len(self.outputs)), dtype=bool)
        for group, (u, mfs, sel, used) in self._output_groups():
            # cuts[b, o, t]: max firing of the rules that give output o term t (0 if none)
            c = (firing[:, :, None, None] * sel[None]).max(axis=1)          # (B, O_g, T)
            O_g, T = c.shape[1], c.shape[2]
            flat = c.reshape(B * O_g, T)
            used_rows = np.broadcast_to(used[None], (B, O_g, T)).reshape(B * O_g, T)
            area, moment = (_polyline(u, mfs, flat, used_rows) if self.centroid == "polyline"
                            else _discrete(u, mfs, flat))
            area, moment = area.reshape(B, O_g), moment.reshape(B, O_g)
            ok = area > 1e-300
            lo, hi = self.outputs[group[0]].range
            val = np.where(ok, moment / np.where(ok, area, 1.0), 0.5 * (lo + hi))
            out[:, group] = val
            fired[:, group] = ok
        if single:
            return FISResult(out[0], fired[0], firing[0])
        return FISResult(out, fired, firing)

    def _packed(self):
        if "packed" not in self._cache:
            ante, cons, w, conn = self._tables()
            n_in = len(self.inputs)
            tmax = max(len(v.terms) for v in self.inputs)
            kind = np.zeros((n_in, tmax), dtype=np.int64)
            par = np.zeros((n_in, tmax, 4))
            for j, var in enumerate(self.inputs):
                for t, (_, mf) in enumerate(var.terms):
                    p = mf.params
                    if mf.kind == "gaussmf":
                        kind[j, t], par[j, t, :2] = 1, p
                    else:
                        par[j, t] = (p[0], p[1], p[1], p[2]) if mf.kind == "trimf" else p
            lo = np.array([v.range[0] for v in self.inputs])
            hi = np.array([v.range[1] for v in self.inputs])
            nterm = np.array([len(v.terms) for v in self.inputs], dtype=np.int64)
            groups = [(np.array(outs, dtype=np.int64), u, np.ascontiguousarray(mfs), sel, used,
                       0.5 * sum(self.outputs[outs[0]].range))
                      for outs, (u, mfs, sel, used) in self._output_groups()]
            self._cache["packed"] = (lo, hi, nterm, kind, par, np.ascontiguousarray(ante, dtype=np.int64),
                                     conn.astype(np.int64), w, groups)
        return self._cache["packed"]

    def _evaluate_compiled(self, fastfis, X, single: bool) -> FISResult:
        lo, hi, nterm, kind, par, ante, conn, w, groups = self._packed()
        B = X.shape[0]
        out = np.empty((B, len(self.outputs)))
        fired = np.zeros((B, len(self.outputs)), dtype=bool)
        firing = np.empty((B, len(self.rules)))
        X = np.ascontiguousarray(X)
        for cols, u, mfs, sel, used, mid in groups:
            fastfis.evaluate(X, lo, hi, nterm, kind, par, ante, conn, w, u, mfs, sel, used,
                             self.centroid == "polyline", cols, mid, out, fired, firing)
        if single:
            return FISResult(out[0], fired[0], firing[0])
        return FISResult(out, fired, firing)

    # ------------------------------------------------------------------
    def to_fis(self) -> str:
        """The system as a MATLAB .fis file."""
        lines = ["[System]", f"Name='{self.name}'", "Type='mamdani'", "Version=2.0",
                 f"NumInputs={len(self.inputs)}", f"NumOutputs={len(self.outputs)}",
                 f"NumRules={len(self.rules)}", f"AndMethod='{self.and_method}'",
                 f"OrMethod='{self.or_method}'", f"ImpMethod='{self.imp_method}'",
                 f"AggMethod='{self.agg_method}'", f"DefuzzMethod='{self.defuzz_method}'", ""]
        for kind, vars_ in (("Input", self.inputs), ("Output", self.outputs)):
            for i, v in enumerate(vars_, 1):
                lines += [f"[{kind}{i}]", f"Name='{v.name}'", f"Range=[{_num(v.range[0])} {_num(v.range[1])}]",
                          f"NumMFs={len(v.terms)}"]
                for k, (tn, mf) in enumerate(v.terms, 1):
                    lines.append(f"MF{k}='{tn}':'{mf.kind}',[{' '.join(_num(p) for p in mf.params)}]")
                lines.append("")
        lines.append("[Rules]")
        for r in self.rules:
            lines.append(f"{' '.join(str(a) for a in r.antecedent)}, {' '.join(str(c) for c in r.consequent)} "
                         f"({_num(r.weight)}) : {r.connection}")
        return "\n".join(lines) + "\n"

    @classmethod
    def from_fis(cls, text: str, **kw) -> FIS:
        """Parse a MATLAB .fis file (Mamdani, the default methods)."""
        sections: dict[str, dict[str, str]] = {}      # every section but [Rules]: its key = value lines
        rule_lines: list[str] = []                     # [Rules]: its lines
        current = None
        for raw in text.splitlines():
            line = raw.strip()
            if not line or line.startswith("%") or line.startswith("#"):
                continue
            m = re.fullmatch(r"\[(\w+)\]", line)
            if m:
                current = m.group(1)
                if current == "Rules":
                    rule_lines = []
                else:
                    sections[current] = {}
                continue
            if current is None:
                raise ValueError(f".fis: text before the first section: {line!r}")
            if current == "Rules":
                rule_lines.append(line)
            else:
                k, _, v = line.partition("=")
                sections[current][k.strip()] = v.strip()
        if "System" not in sections:
            raise ValueError(".fis: no [System] section")
        sysd = sections["System"]
        typ = sysd.get("Type", "'mamdani'").strip("'")
        if typ != "mamdani":
            raise ValueError(f".fis: Type={typ!r} is not supported: only 'mamdani'")

        def var(sec: str) -> Variable:
            d = sections[sec]
            rng = [float(v) for v in d["Range"].strip("[]").split()]
            terms = []
            for k in range(1, int(d["NumMFs"]) + 1):
                m = re.fullmatch(r"'([^']*)'\s*:\s*'(\w+)'\s*,\s*\[([^\]]*)\]", d[f"MF{k}"])
                if not m:
                    raise ValueError(f".fis: cannot read {sec} MF{k} = {d[f'MF{k}']!r}")
                params = tuple(float(p) for p in m.group(3).replace(",", " ").split())
                terms.append((m.group(1), MF(m.group(2), params)))
            return Variable(d["Name"].strip("'"), (rng[0], rng[1]), tuple(terms))

        n_in, n_out = int(sysd["NumInputs"]), int(sysd["NumOutputs"])
        inputs = tuple(var(f"Input{i}") for i in range(1, n_in + 1))
        outputs = tuple(var(f"Output{i}") for i in range(1, n_out + 1))
        rules = []
        for line in rule_lines:
            m = re.fullmatch(r"([-\d\s]+),([-\d\s]+)\(([\d.eE+-]+)\)\s*:\s*(\d)", line)
            if not m:
                raise ValueError(f".fis: cannot read rule {line!r}")
            rules.append(Rule(tuple(int(v) for v in m.group(1).split()), tuple(int(v) for v in m.group(2).split()),
                              float(m.group(3)), int(m.group(4))))
        def method(key: str, default: str) -> str:
            return sysd.get(key, f"'{default}'").strip("'")

        return cls(name=sysd.get("Name", "'fis'").strip("'"), inputs=inputs, outputs=outputs,
                   rules=tuple(rules), and_method=method("AndMethod", "min"), or_method=method("OrMethod", "max"),
                   imp_method=method("ImpMethod", "min"), agg_method=method("AggMethod", "max"),
                   defuzz_method=method("DefuzzMethod", "centroid"), **kw)

    def save(self, path) -> None:
        from mmftc.atomic import atomic_write_text
        atomic_write_text(path, self.to_fis())

    @classmethod
    def load(cls, path, **kw) -> FIS:
        return cls.from_fis(Path(path).read_text(), **kw)


def _num(v: float) -> str:
    return repr(float(v))


def _seg(x1, x2, y1, y2):
    dx = x2 - x1
    return 0.5 * dx * (y1 + y2), dx * (x1 * (2 * y1 + y2) + x2 * (y1 + 2 * y2)) / 6.0


def _discrete(u, mfs, cuts):
    agg = np.max(np.minimum(cuts[:, :, None], mfs[None]), axis=1)
    return agg.sum(axis=1), (agg * u).sum(axis=1)


def _polyline(u, mfs, cuts, used):
    """Exact integral of the piecewise-linear aggregate through the grid and the cut points.

    ``cuts`` (B, T) activation levels, ``used`` (B, T) which terms some rule gives (scikit-fuzzy
    inserts cut points only for those)."""
    agg = np.max(np.minimum(cuts[:, :, None], mfs[None]), axis=1)          # (B, N)
    a_seg, m_seg = _seg(u[:-1], u[1:], agg[:, :-1], agg[:, 1:])           # (B, N-1)
    area, moment = a_seg.sum(axis=1), m_seg.sum(axis=1)
    # cut crossings: where a used term's sampled MF passes its activation level inside a cell
    y = cuts[:, :, None]                                                 # (B, T, 1)
    mu = mfs[None]                                                       # (1, T, N)
    above = np.where(y == 0.0, mu > y, mu >= y)
    cross = (above[:, :, 1:] != above[:, :, :-1]) & used[:, :, None]     # (B, T, N-1)
    if not cross.any():
        return area, moment
    b, t, i = np.nonzero(cross)
    m1, m2 = mfs[t, i], mfs[t, i + 1]
    xs = u[i] + (cuts[b, t] - m1) * (u[i + 1] - u[i]) / (m2 - m1)
    # group the crossings by cell (b, i); refine each such cell once
    key = b * (len(u) - 1) + i
    order = np.argsort(key, kind="stable")
    key, xs, b, i = key[order], xs[order], b[order], i[order]
    uniq, start, counts = np.unique(key, return_index=True, return_counts=True)
    K = counts.max()
    nc = len(uniq)
    cb, ci = b[start], i[start]
    pts = np.empty((nc, K + 2))
    pts[:, 0] = u[ci]
    pts[:, -1] = u[ci + 1]
    rank = np.arange(len(key)) - np.repeat(start, counts)
    inner = np.repeat(u[ci + 1][:, None], K, axis=1)                     # pad with the right end
    inner[np.repeat(np.arange(nc), counts), rank] = xs
    pts[:, 1:-1] = np.sort(inner, axis=1)
    # aggregate at the refined points: max over terms of min(cut, linear MF in the cell)
    frac = (pts - u[ci][:, None]) / (u[ci + 1] - u[ci])[:, None]          # (nc, K+2)
    mlo, mhi = mfs[:, ci].T, mfs[:, ci + 1].T                             # (nc, T)
    vals = mlo[:, :, None] + frac[:, None, :] * (mhi - mlo)[:, :, None]   # (nc, T, K+2)
    vals = np.minimum(cuts[cb][:, :, None], vals).max(axis=1)             # (nc, K+2)
    ra, rm = _seg(pts[:, :-1], pts[:, 1:], vals[:, :-1], vals[:, 1:])
    np.add.at(area, cb, ra.sum(axis=1) - a_seg[cb, ci])
    np.add.at(moment, cb, rm.sum(axis=1) - m_seg[cb, ci])
    return area, moment
