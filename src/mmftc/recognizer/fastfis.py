"""The Mamdani engine's evaluation compiled with numba: the same arithmetic as ``fuzzy.py``.

``FIS.evaluate`` in ``fuzzy.py`` is the readable, vectorised numpy reference.  For one input
at a time (what a recognizer does every control step) numpy's per-call overhead -- about 60
small array operations, and the sorting and grouping of the cut crossings -- is most of the
~0.5 ms.  :func:`evaluate` does the same steps (fuzzify, fire, cut, aggregate, and the exact
integral of the piecewise-linear aggregate through the grid and the crossing points, or the
discrete sum) in loops, for a batch.  A test checks it equals the reference (and
scikit-fuzzy) to round-off.  Membership function kinds travel as codes: 0 trapmf (trimf is
a trapmf with b = c), 1 gaussmf.
"""

from __future__ import annotations

import numpy as np

from mmftc._jit import AVAILABLE, njit


@njit(cache=True)
def _mf(kind, p, x):
    if kind == 1:
        z = (x - p[1]) / p[0]
        return np.exp(-0.5 * z * z)
    a, b, c, d = p[0], p[1], p[2], p[3]
    up = (x - a) / (b - a) if b > a else (1.0 if x >= a else 0.0)
    down = (d - x) / (d - c) if d > c else (1.0 if x <= d else 0.0)
    return min(max(min(up, down), 0.0), 1.0)


@njit(cache=True)
def _seg(x1, x2, y1, y2):
    dx = x2 - x1
    return 0.5 * dx * (y1 + y2), dx * (x1 * (2 * y1 + y2) + x2 * (y1 + 2 * y2)) / 6.0


@njit(cache=True)
def evaluate(X, in_lo, in_hi, in_nterm, in_kind, in_par, ante, conn, w, u, mfs, sel, used, polyline,
             out_cols, mid, OUT, FIRED, FIRING):
    """One output group (outputs sharing a universe and terms) for a batch X (B, n_in).

    in_kind (n_in, Tmax), in_par (n_in, Tmax, 4): input MFs; ante (R, n_in), conn, w (R);
    u (N,), mfs (T, N): the output universe and terms; sel (R, O_g, T), used (O_g, T);
    out_cols (O_g,): the group's output columns; writes OUT, FIRED (B, n_out) and FIRING (B, R)."""
    B, n_in = X.shape
    R = ante.shape[0]
    O_g, T = used.shape
    N = u.shape[0]
    Tmax = in_kind.shape[1]
    mu_in = np.empty((n_in, Tmax))
    cuts = np.empty(T)
    agg = np.empty(N)
    xs = np.empty(T)
    pts = np.empty(T + 2)
    for b in range(B):
        for j in range(n_in):
            x = min(max(X[b, j], in_lo[j]), in_hi[j])
            for t in range(in_nterm[j]):
                mu_in[j, t] = _mf(in_kind[j, t], in_par[j, t], x)
        for r in range(R):
            a_d, o_d = 1.0, 0.0
            for j in range(n_in):
                idx = ante[r, j]
                if idx == 0:
                    continue
                v = mu_in[j, abs(idx) - 1]
                if idx < 0:
                    v = 1.0 - v
                a_d = min(a_d, v)
                o_d = max(o_d, v)
            FIRING[b, r] = (a_d if conn[r] == 1 else o_d) * w[r]
        for og in range(O_g):
            for t in range(T):
                c = 0.0
                for r in range(R):
                    c = max(c, FIRING[b, r] * sel[r, og, t])
                cuts[t] = c
            for i in range(N):
                m = 0.0
                for t in range(T):
                    m = max(m, min(cuts[t], mfs[t, i]))
                agg[i] = m
            area, moment = 0.0, 0.0
            if not polyline:
                for i in range(N):
                    area += agg[i]
                    moment += agg[i] * u[i]
            else:
                for i in range(N - 1):
                    a_s, m_s = _seg(u[i], u[i + 1], agg[i], agg[i + 1])
                    # crossings of the used terms' activation levels inside this cell
                    k = 0
                    for t in range(T):
                        if not used[og, t]:
                            continue
                        y = cuts[t]
                        m1, m2 = mfs[t, i], mfs[t, i + 1]
                        ab1 = (m1 > y) if y == 0.0 else (m1 >= y)
                        ab2 = (m2 > y) if y == 0.0 else (m2 >= y)
                        if ab1 != ab2:
                            xs[k] = u[i] + (y - m1) * (u[i + 1] - u[i]) / (m2 - m1)
                            k += 1
                    if k == 0:
                        area += a_s
                        moment += m_s
                        continue
                    for q in range(1, k):            # insertion sort of the few crossings
                        v = xs[q]
                        p = q - 1
                        while p >= 0 and xs[p] > v:
                            xs[p + 1] = xs[p]
                            p -= 1
                        xs[p + 1] = v
                    pts[0] = u[i]
                    for q in range(k):
                        pts[q + 1] = xs[q]
                    pts[k + 1] = u[i + 1]
                    prev_x, prev_v = 0.0, 0.0
                    for q in range(k + 2):
                        frac = (pts[q] - u[i]) / (u[i + 1] - u[i])
                        val = 0.0
                        for t in range(T):
                            val = max(val, min(cuts[t], mfs[t, i] + frac * (mfs[t, i + 1] - mfs[t, i])))
                        if q > 0:
                            ra, rm = _seg(prev_x, pts[q], prev_v, val)
                            area += ra
                            moment += rm
                        prev_x, prev_v = pts[q], val
            col = out_cols[og]
            if area > 1e-300:
                OUT[b, col] = moment / area
                FIRED[b, col] = True
            else:
                OUT[b, col] = mid
                FIRED[b, col] = False


__all__ = ["AVAILABLE", "evaluate"]
