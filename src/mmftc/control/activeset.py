"""The dual active-set method of Goldfarb and Idnani on the Riccati factors of ``riccati.py``:
the bank's LQR-MPC of a mode where its unconstrained optimum violates a constraint.

**When a constraint binds** (:func:`active_set`), the mode's QP is solved by the dual active-set
method of Goldfarb and Idnani on the same factorisation, in its range-space form: it starts
from the unconstrained optimum with every slack at its bound zero (dual feasible: the slack
bound's multiplier is ``slack_linear`` > 0) and adds the most violated constraint at a time,
dropping constraints whose multiplier would go negative.  A slack at its bound is a fixed
variable, not a row of the active set, freed when its multiplier would go negative (a soft
limit that cannot hold), so the active set holds only the limits that bind.  Every product with the inverse
Hessian, ``H^-1 n`` for a constraint's normal n, is one pass of the recursion's linear terms
with the stored factors (a constraint touches one or two stages): O(rho) per iteration, plus
O(k^2) for the k active constraints.  It stops when no constraint is violated by more than
``tol`` (scaled units), so the answer is the QP's optimum to round-off, as DAQP's is to its own
tolerances.  If it does not converge in ``max_iter`` iterations, or loses a positive definite
factor, it says so and the bank hands that mode to the condensed QP and DAQP instead.  It can
start from an earlier active set (``BankConfig.active_set_warm_start``): fewer iterations, but
not less time, since each active constraint costs one such O(rho) product either way.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mmftc._jit import njit
from mmftc.control.chol6 import bwd6, fwd6

# constraint kinds of the active-set method, each written n'z >= b
K_BOX_LO, K_BOX_HI, K_RATE_LO, K_RATE_HI, K_SLACK, K_SOFT_HI, K_SOFT_LO = 0, 1, 2, 3, 4, 5, 6
N_KINDS = 7
ACTIVE_SET_TOL = 1e-10
"""Largest violation of a constraint the active-set method leaves (scaled units)."""


class ActiveSetMemory(NamedTuple):
    """The arrays :func:`active_set` works in (rho stages, kmax = 8 rho + 1 active constraints at
    most); ``riccati.RiccatiWorkspace`` allocates them once."""

    U: np.ndarray
    """(rho, 6) the scaled inputs (the answer)."""
    S: np.ndarray
    """(rho, 2) the slacks (the answer)."""
    YP: np.ndarray
    """(rho, 6) the predicted slips."""
    act: np.ndarray
    """(kmax) the active constraints' ids, ``(kind rho + j) 6 + idx``."""
    lam: np.ndarray
    """(kmax) their multipliers."""
    nact: np.ndarray
    """(1) how many are active."""
    inA: np.ndarray
    free: np.ndarray
    lam_s: np.ndarray
    slot: np.ndarray
    Mm: np.ndarray
    Lm: np.ndarray
    Vu: np.ndarray
    Vo: np.ndarray
    vs: np.ndarray
    yu: np.ndarray
    ys: np.ndarray
    yo: np.ndarray
    du: np.ndarray
    ds: np.ndarray
    do_: np.ndarray


@njit(cache=True, inline="always")
def _cid(kind, j, idx, rho):
    return (kind * rho + j) * 6 + idx


@njit(cache=True, inline="always")
def _slack_of(kind, j, idx):
    """The slack (2 j + group) in the normal of constraint (kind, j, idx) (its coefficient is +1), or -1."""
    if kind == K_SLACK:
        return 2 * j + idx
    if kind == K_SOFT_HI or kind == K_SOFT_LO:
        return 2 * j + (0 if idx < 2 else 1)
    return -1


@njit(cache=True, inline="always")
def _value(kind, j, idx, U, S, YP, su):
    """n'z of constraint (kind, j, idx) at inputs U (rho, 6), slacks S (rho, 2) and predicted
    outputs YP (rho, 6: alpha_f, alpha_r, kappa x4, scaled); affine or homogeneous as the arrays are."""
    if kind == K_BOX_LO:
        return U[j, idx]
    if kind == K_BOX_HI:
        return -U[j, idx]
    if kind == K_RATE_LO:
        return su[idx] * U[j, idx] - su[idx] * U[j - 1, idx]
    if kind == K_RATE_HI:
        return su[idx] * U[j - 1, idx] - su[idx] * U[j, idx]
    if kind == K_SLACK:
        return S[j, idx]
    gs = 0 if idx < 2 else 1
    if kind == K_SOFT_HI:
        return S[j, gs] - YP[j, idx]
    return S[j, gs] + YP[j, idx]


@njit(cache=True, inline="always")
def _drop_row_col(Mm, k, kd):
    """Take row and column kd out of the leading k x k block of Mm (the rest move up and left)."""
    for i in range(kd, k - 1):
        for ll in range(k):
            Mm[i, ll] = Mm[i + 1, ll]
    for i in range(k - 1):
        for ll in range(kd, k - 1):
            Mm[i, ll] = Mm[i, ll + 1]


@njit(cache=True, inline="always")
def _free_slack(sl, act, k, rho, c2, vs, Mm):
    """A held slack sl is freed: the active soft rows on it get its curvature c2 (in vs and, pairwise,
    in Mm); returns the first row of Mm that changed (k if none), where its factor must be redone."""
    first = k
    for i in range(k):
        ki = act[i] // (6 * rho)
        ri = act[i] - ki * 6 * rho
        if _slack_of(ki, ri // 6, ri % 6) == sl:
            vs[i] = c2
            if i < first:
                first = i
            for ll in range(k):
                kl = act[ll] // (6 * rho)
                rl = act[ll] - kl * 6 * rho
                if _slack_of(kl, rl // 6, rl % 6) == sl:
                    Mm[i, ll] += c2
    return first


@njit(cache=True, inline="always")
def _multipliers(act, k, rho, blo, bhi, rate, lims, U, S, YP, su, Lm, w, r):
    """r: the multipliers of the k active constraints, Mm r = b - N'x (x the point U, S, YP), by the
    kept Cholesky factor Lm of Mm; w is workspace."""
    for i in range(k):
        ki = act[i] // (6 * rho)
        ri = act[i] - ki * 6 * rho
        j, idx = ri // 6, ri % 6
        if ki == K_BOX_LO:
            b = blo[j, idx]
        elif ki == K_BOX_HI:
            b = -bhi[j, idx]
        elif ki == K_RATE_LO or ki == K_RATE_HI:
            b = -rate[idx]
        elif ki == K_SLACK:
            b = 0.0
        else:
            b = -lims[idx]
        w[i] = b - _value(ki, j, idx, U, S, YP, su)
    for i in range(k):
        s = w[i]
        for ll in range(i):
            s -= Lm[i, ll] * r[ll]
        r[i] = s / Lm[i, i]
    for i in range(k - 1, -1, -1):
        s = r[i]
        for ll in range(i + 1, k):
            s -= Lm[ll, i] * r[ll]
        r[i] = s / Lm[i, i]


@njit(cache=True)
def _hinv(kind, j, idx, rho, A, Bm, m20, m31, Lf, Yf, su, slack_q, free, yu, ys, yo, p, h, z, zn, lv):
    """y = H^-1 n for the normal n of constraint (kind, j, idx), H the Hessian on the free variables
    (the inputs and the slacks not held at their bound): the slack part directly, the input part as
    the minimiser of the homogeneous LQ cost less n'z (the recursion's linear terms with the
    stored factors Lf, Yf, then the forward pass).  Writes the inputs yu (rho, 6), slacks ys
    (rho, 2) and outputs yo (rho, 6) of y."""
    for jj in range(rho):
        ys[jj, 0] = 0.0
        ys[jj, 1] = 0.0
    sl = _slack_of(kind, j, idx)
    if sl >= 0 and free[sl]:
        ys[sl // 2, sl % 2] = 1.0 / (2.0 * slack_q)
    if kind == K_SLACK:
        for jj in range(rho):
            for a in range(6):
                yu[jj, a] = 0.0
                yo[jj, a] = 0.0
        return
    # the functional n_u'u on the stages: r_j = -n_u,j / 2 on inputs, q_j = -n_x,j / 2 on states
    for i in range(8):
        p[i] = 0.0
    sgn = 1.0
    if kind == K_BOX_HI or kind == K_RATE_HI or kind == K_SOFT_HI:
        sgn = -1.0
    if kind == K_SOFT_HI or kind == K_SOFT_LO:
        p[2 + idx] = -0.5 * sgn                     # on z_{j+1}: the output's state part
    for jj in range(rho - 1, j, -1):
        for a in range(6):
            lv[jj, a] = 0.0
    for jj in range(j, -1, -1):
        for a in range(6):
            h[a] = 0.0
        if jj == j:
            if kind == K_BOX_LO or kind == K_BOX_HI:
                h[idx] = -0.5 * sgn
            elif kind == K_RATE_LO or kind == K_RATE_HI:
                h[idx] = -0.5 * sgn * su[idx]
            elif idx == 0:                          # the output's input part M u_j
                h[0] = -0.5 * sgn * m20
            elif idx == 1:
                h[1] = -0.5 * sgn * m31
        elif jj == j - 1 and (kind == K_RATE_LO or kind == K_RATE_HI):
            h[idx] = 0.5 * sgn * su[idx]
        for a in range(6):
            s = h[a]
            for i in range(8):
                s += Bm[i, a] * p[i]
            h[a] = s
        fwd6(Lf[jj], h)
        for a in range(6):
            lv[jj, a] = h[a]
        for k in range(8):
            s = 0.0
            for i in range(8):
                s += A[i, k] * p[i]
            for a in range(6):
                s -= Yf[jj, a, k] * h[a]
            zn[k] = s
        for k in range(8):
            p[k] = zn[k]
    for i in range(8):
        z[i] = 0.0
    for jj in range(rho):
        for a in range(6):
            s = lv[jj, a]
            for k in range(8):
                s += Yf[jj, a, k] * z[k]
            h[a] = s
        bwd6(Lf[jj], h)
        for a in range(6):
            yu[jj, a] = -h[a]
        for i in range(8):
            s = 0.0
            for k in range(8):
                s += A[i, k] * z[k]
            for a in range(6):
                s += Bm[i, a] * yu[jj, a]
            zn[i] = s
        for i in range(8):
            z[i] = zn[i]
        for i in range(6):
            yo[jj, i] = z[2 + i]
        yo[jj, 0] += m20 * yu[jj, 0]
        yo[jj, 1] += m31 * yu[jj, 1]


@njit(cache=True)
def _chol_from(Mm, Lm, k, start):
    """Rows start..k-1 of the lower Cholesky factor of Mm[:k, :k] (the rows above are kept);
    False if not positive definite."""
    for i in range(start, k):
        for j in range(i + 1):
            s = Mm[i, j]
            for ll in range(j):
                s -= Lm[i, ll] * Lm[j, ll]
            if i == j:
                if s <= 0.0:
                    return False
                Lm[i, i] = np.sqrt(s)
            else:
                Lm[i, j] = s / Lm[j, j]
    return True

@njit(cache=True)
def _polish(k, rho, shared, lims, c2, ZU0, YO0, blo, bhi, rate, mem, w, r):
    """U, S, YP and the multipliers from scratch: the unconstrained optimum (every held slack at 0,
    a freed one at its own optimum -slack_linear / (2 slack_q)) plus H^-1 N lam, with
    Mm lam = b - N'x_u solved by the kept factor Lm (``mem``: the :class:`ActiveSetMemory`)."""
    soft, su, slack_l = shared.soft, shared.u_scale, shared.slack_linear
    U, S, YP, act, lam = mem.U, mem.S, mem.YP, mem.act, mem.lam
    free, lam_s, slot, Lm, Vu, Vo, vs = mem.free, mem.lam_s, mem.slot, mem.Lm, mem.Vu, mem.Vo, mem.vs
    for j in range(rho):
        for a in range(6):
            U[j, a] = ZU0[j, a]
            YP[j, a] = YO0[j, 2 + a]
        for gs in range(2):
            S[j, gs] = -slack_l * c2 if (soft and free[2 * j + gs]) else 0.0
    _multipliers(act, k, rho, blo, bhi, rate, lims, U, S, YP, su, Lm, w, r)
    for sl in range(2 * rho):
        lam_s[sl] = slack_l
    for i in range(k):
        lam[i] = max(r[i], 0.0)               # (>= 0 but for round-off)
        ki = act[i] // (6 * rho)
        ri = act[i] - ki * 6 * rho
        sl = _slack_of(ki, ri // 6, ri % 6)
        if sl >= 0:
            S[sl // 2, sl % 2] += r[i] * vs[i]
            lam_s[sl] -= r[i]
        if ki != K_SLACK:
            q_ = slot[i]
            for jj in range(rho):
                for a in range(6):
                    U[jj, a] += r[i] * Vu[q_, jj, a]
                    YP[jj, a] += r[i] * Vo[q_, jj, a]


@njit(cache=True)
def _warm(n0, w0, rho, shared, lims, A, Bf, m20, m31, Lf, Yf, blo, bhi, rate, mem, used,
          p, h, z, zn, lv, w, r):
    """The warm start of :func:`active_set`: from the unconstrained optimum (in U, S, YP, every
    slack held), the equality-constrained optimum on the constraints w0[:n0] that are linearly
    independent, dropping the most negative multiplier until none is negative (a held slack
    whose multiplier would be negative is freed instead).  Leaves U, S, YP, the active set and its
    factors as :func:`active_set` keeps them; returns its size, or -1 if a factor failed."""
    soft, su = shared.soft, shared.u_scale
    slack_q, slack_l = shared.slack_quadratic, shared.slack_linear
    U, S, YP, act, lam, _nact, inA, free, lam_s, slot, Mm, Lm, Vu, Vo, vs, yu, ys, yo, _du, _ds, _do = mem
    c2 = 1.0 / (2.0 * slack_q)
    kmax = act.shape[0]
    k = 0
    for e in range(n0):
        cid = w0[e]
        kind = cid // (6 * rho)
        rest = cid - kind * 6 * rho
        j, idx = rest // 6, rest % 6
        if inA[cid] or k >= kmax or (kind == K_SLACK and not free[2 * j + idx]):
            continue
        _hinv(kind, j, idx, rho, A, Bf, m20, m31, Lf, Yf, su, slack_q, free, yu, ys, yo, p, h, z, zn, lv)
        npy = _value(kind, j, idx, yu, ys, yo, su)
        for i in range(k):
            ki = act[i] // (6 * rho)
            ri = act[i] - ki * 6 * rho
            w[i] = _value(ki, ri // 6, ri % 6, yu, ys, yo, su)
        for i in range(k):
            s = w[i]
            for ll in range(i):
                s -= Lm[i, ll] * Lm[k, ll]
            Lm[k, i] = s / Lm[i, i]
        s = npy
        for ll in range(k):
            s -= Lm[k, ll] * Lm[k, ll]
        if s <= 1e-12 * npy:                  # dependent on those already taken: leave it out
            continue
        Lm[k, k] = np.sqrt(s)
        for i in range(k):
            Mm[k, i] = w[i]
            Mm[i, k] = w[i]
        Mm[k, k] = npy
        q_ = 0
        while used[q_]:
            q_ += 1
        used[q_] = True
        slot[k] = q_
        for jj in range(rho):
            for a in range(6):
                Vu[q_, jj, a] = yu[jj, a]
                Vo[q_, jj, a] = yo[jj, a]
        sl = _slack_of(kind, j, idx)
        vs[k] = ys[sl // 2, sl % 2] if sl >= 0 else 0.0
        act[k] = cid
        inA[cid] = True
        k += 1
    U0 = U.copy()
    YP0 = YP.copy()
    S0 = np.zeros((rho, 2))                   # a freed slack's own optimum is -slack_linear / (2 slack_q)
    while True:
        for sl in range(2 * rho):
            S0[sl // 2, sl % 2] = -slack_l * c2 if (soft and free[sl]) else 0.0
        # multipliers of the equalities: Mm lam = b - N'x_u (x_u: the unconstrained optimum)
        _multipliers(act, k, rho, blo, bhi, rate, lims, U0, S0, YP0, su, Lm, w, r)
        # the held slacks' multipliers: slack_linear less the soft rows' on them
        for sl in range(2 * rho):
            lam_s[sl] = slack_l
        for i in range(k):
            ki = act[i] // (6 * rho)
            ri = act[i] - ki * 6 * rho
            sl = _slack_of(ki, ri // 6, ri % 6)
            if sl >= 0:
                lam_s[sl] -= r[i]
        worst = 0.0
        kd = -1
        for i in range(k):
            if r[i] < worst:
                worst = r[i]
                kd = i
        for sl in range(2 * rho):
            if not free[sl] and lam_s[sl] < worst:
                worst = lam_s[sl]
                kd = k + sl
        if kd < 0:
            break
        if kd < k:                            # drop the constraint
            inA[act[kd]] = False
            used[slot[kd]] = False
            for i in range(kd, k - 1):
                act[i] = act[i + 1]
                vs[i] = vs[i + 1]
                slot[i] = slot[i + 1]
            _drop_row_col(Mm, k, kd)
            k -= 1
            if not _chol_from(Mm, Lm, k, kd):
                return -1
        else:                                 # free the slack
            sl = kd - k
            free[sl] = True
            first = _free_slack(sl, act, k, rho, c2, vs, Mm)
            if not _chol_from(Mm, Lm, k, first):
                return -1
    # the primal point x_u + H^-1 N lam
    for jj in range(rho):
        S[jj, 0] = S0[jj, 0]
        S[jj, 1] = S0[jj, 1]
    for i in range(k):
        lam[i] = r[i]
        q_ = slot[i]
        ki = act[i] // (6 * rho)
        ri = act[i] - ki * 6 * rho
        sl = _slack_of(ki, ri // 6, ri % 6)
        if sl >= 0:
            S[sl // 2, sl % 2] += r[i] * vs[i]
        if ki != K_SLACK:
            for jj in range(rho):
                for a in range(6):
                    U[jj, a] += r[i] * Vu[q_, jj, a]
                    YP[jj, a] += r[i] * Vo[q_, jj, a]
    return k


@njit(cache=True)
def active_set(mo, shared, lims, tol, max_iter, fac, opt, mem, w0, n0):
    """The QP of mode ``mo`` by the dual active-set method of Goldfarb and Idnani on the Riccati
    factors of :func:`unconstrained_all` (module docstring).

    A slack at its bound zero is a fixed variable (its multiplier ``lam_s`` kept apart, from
    ``slack_linear`` at the start), not a row of the active set: the active set holds the other
    constraints only, ``Mm`` = N'H^-1 N on the free variables and ``Lm`` its Cholesky factor.
    When a fixed slack's multiplier would go negative the slack is freed.

    Warm start: ``w0[:n0]``, an active set (typically the mode's at the previous sample), is
    taken as equalities first: the equality-constrained optimum on it, less every constraint
    whose multiplier comes out negative (the most negative first, then again), is optimal on what
    remains with multipliers >= 0, which is where the method may start; it then adds and drops
    as from the unconstrained optimum.  The answer is the QP's optimum either way.  Out: U (rho, 6) the
    scaled inputs, S (rho, 2) the slacks, act[:nact[0]] the active constraints (ids ``(kind rho
    + j) 6 + idx``); returns (status, iterations): status 0 solved, 1 not converged in
    ``max_iter``, 2 numerically singular, 3 infeasible (the hard limits contradict each other:
    a steer in force beyond what the rate bound lets the horizon reach); the caller then uses
    the condensed QP."""
    soft, su = shared.soft, shared.u_scale
    slack_q, slack_l = shared.slack_quadratic, shared.slack_linear
    A, Bm, Gm, LEAD, Lst, Yst = fac.A, fac.Bm, fac.Gm, fac.LEAD, fac.Lst, fac.Yst
    ZU, YO, BLOu, BHIu, RATE = opt.ZU, opt.YO, opt.BLOu, opt.BHIu, opt.RATE
    U, S, YP, act, lam, nact, inA, free, lam_s, slot, Mm, Lm, Vu, Vo, vs, yu, ys, yo, du, ds, do_ = mem
    rho = U.shape[0]
    nact[0] = 0
    lead = LEAD[mo]
    if lead < 0:
        return 2, 0
    Lf = Lst[lead]
    Yf = Yst[lead]
    Bf = Bm[mo]
    blo = BLOu[mo]
    bhi = BHIu[mo]
    rate = RATE[mo]
    m20 = Gm[mo, 2, 0] - Bm[mo, 2, 0]
    m31 = Gm[mo, 3, 1] - Bm[mo, 3, 1]
    c2 = 1.0 / (2.0 * slack_q)
    p = np.empty(8)
    h = np.empty(6)
    z = np.empty(8)
    zn = np.empty(8)
    lv = np.empty((rho, 6))
    kmax = act.shape[0]
    w = np.empty(kmax)
    r = np.empty(kmax)
    rs = np.empty(2 * rho)
    used = np.zeros(kmax, dtype=np.bool_)
    for j in range(rho):
        for a in range(6):
            U[j, a] = ZU[mo, j, a]
            YP[j, a] = YO[mo, j, 2 + a]
        S[j, 0] = 0.0
        S[j, 1] = 0.0
    for i in range(inA.shape[0]):
        inA[i] = False
    for sl in range(2 * rho):
        free[sl] = not soft              # without soft limits there are no slacks to hold
        lam_s[sl] = slack_l
    k = 0
    it = 0
    polished = False
    if n0 > 0:
        k = _warm(n0, w0, rho, shared, lims, A, Bf, m20, m31, Lf, Yf, blo, bhi, rate, mem, used,
                  p, h, z, zn, lv, w, r)
        if k < 0:
            return 2, 0
        nact[0] = k
    while True:
        # the most violated constraint
        worst = -tol
        pk, pj, pi = -1, -1, -1
        for j in range(rho):
            for a in range(6):
                v = U[j, a] - blo[j, a]
                if v < worst and not inA[_cid(K_BOX_LO, j, a, rho)]:
                    worst, pk, pj, pi = v, K_BOX_LO, j, a
                v = bhi[j, a] - U[j, a]
                if v < worst and not inA[_cid(K_BOX_HI, j, a, rho)]:
                    worst, pk, pj, pi = v, K_BOX_HI, j, a
            if j > 0:
                for a in range(2):
                    d = su[a] * U[j, a] - su[a] * U[j - 1, a]
                    v = d + rate[a]
                    if v < worst and not inA[_cid(K_RATE_LO, j, a, rho)]:
                        worst, pk, pj, pi = v, K_RATE_LO, j, a
                    v = rate[a] - d
                    if v < worst and not inA[_cid(K_RATE_HI, j, a, rho)]:
                        worst, pk, pj, pi = v, K_RATE_HI, j, a
            if soft:
                for gs in range(2):
                    if free[2 * j + gs]:
                        v = S[j, gs]
                        if v < worst and not inA[_cid(K_SLACK, j, gs, rho)]:
                            worst, pk, pj, pi = v, K_SLACK, j, gs
                for i in range(6):
                    sv = S[j, 0 if i < 2 else 1] + lims[i]
                    v = sv - YP[j, i]
                    if v < worst and not inA[_cid(K_SOFT_HI, j, i, rho)]:
                        worst, pk, pj, pi = v, K_SOFT_HI, j, i
                    v = sv + YP[j, i]
                    if v < worst and not inA[_cid(K_SOFT_LO, j, i, rho)]:
                        worst, pk, pj, pi = v, K_SOFT_LO, j, i
        if pk < 0:
            if polished or k == 0:
                return 0, it
            # polish: the steps' round-off gathers in the iterate (it matters where the problem
            # is ill-conditioned, e.g. a dead actuator's sigma of 1e-6); recompute it from the
            # unconstrained optimum as the equality-constrained optimum on the final active set
            _polish(k, rho, shared, lims, c2, ZU[mo], YO[mo], blo, bhi, rate, mem, w, r)
            polished = True
            continue
        polished = False
        sp = worst
        _hinv(pk, pj, pi, rho, A, Bf, m20, m31, Lf, Yf, su, slack_q, free, yu, ys, yo, p, h, z, zn, lv)
        npy = _value(pk, pj, pi, yu, ys, yo, su)       # n_p' H^-1 n_p
        sl_p = _slack_of(pk, pj, pi)
        lam_p = 0.0
        while True:
            it += 1
            if it > max_iter:
                return 1, it
            for i in range(k):
                kind = act[i] // (6 * rho)
                rest = act[i] - kind * 6 * rho
                w[i] = _value(kind, rest // 6, rest % 6, yu, ys, yo, su)
            for i in range(k):                       # r = Mm^-1 w
                s = w[i]
                for ll in range(i):
                    s -= Lm[i, ll] * r[ll]
                r[i] = s / Lm[i, i]
            for i in range(k - 1, -1, -1):
                s = r[i]
                for ll in range(i + 1, k):
                    s -= Lm[ll, i] * r[ll]
                r[i] = s / Lm[i, i]
            # the primal direction H^-1 n_p - H^-1 N r, and the fixed slacks' multiplier directions
            for j in range(rho):
                for a in range(6):
                    du[j, a] = yu[j, a]
                    do_[j, a] = yo[j, a]
                ds[j, 0] = ys[j, 0]
                ds[j, 1] = ys[j, 1]
            for sl in range(2 * rho):
                rs[sl] = 0.0
            if sl_p >= 0:
                rs[sl_p] = 1.0
            for i in range(k):
                ri = r[i]
                kind = act[i] // (6 * rho)
                rest = act[i] - kind * 6 * rho
                sl = _slack_of(kind, rest // 6, rest % 6)
                if sl >= 0:
                    rs[sl] -= ri
                    ds[sl // 2, sl % 2] -= ri * vs[i]
                if kind != K_SLACK and ri != 0.0:
                    q_ = slot[i]
                    for j in range(rho):
                        for a in range(6):
                            du[j, a] -= ri * Vu[q_, j, a]
                            do_[j, a] -= ri * Vo[q_, j, a]
            nz = _value(pk, pj, pi, du, ds, do_, su)
            t2 = np.inf
            if nz > 1e-12 * npy:
                t2 = -sp / nz
            t1 = np.inf
            kd = -1
            for i in range(k):
                if r[i] > 0.0:
                    ti = lam[i] / r[i]
                    if ti < t1:
                        t1 = ti
                        kd = i
            for sl in range(2 * rho):
                if not free[sl] and rs[sl] > 0.0:
                    ti = lam_s[sl] / rs[sl]
                    if ti < t1:
                        t1 = ti
                        kd = k + sl                   # a held slack to free
            if t1 == np.inf and t2 == np.inf:
                return 3, it                          # the hard limits contradict each other
            t = t1 if t1 < t2 else t2
            if t2 < np.inf:                           # a primal step
                for j in range(rho):
                    for a in range(6):
                        U[j, a] += t * du[j, a]
                        YP[j, a] += t * do_[j, a]
                    S[j, 0] += t * ds[j, 0]
                    S[j, 1] += t * ds[j, 1]
                sp += t * nz
            for i in range(k):
                lam[i] -= t * r[i]
            for sl in range(2 * rho):
                if not free[sl]:
                    lam_s[sl] -= t * rs[sl]
            lam_p += t
            if t2 <= t1:                              # full step: p joins the active set
                if k >= kmax:
                    return 2, it
                for i in range(k):
                    Mm[k, i] = w[i]
                    Mm[i, k] = w[i]
                Mm[k, k] = npy
                for i in range(k):
                    s = w[i]
                    for ll in range(i):
                        s -= Lm[i, ll] * Lm[k, ll]
                    Lm[k, i] = s / Lm[i, i]
                s = npy
                for ll in range(k):
                    s -= Lm[k, ll] * Lm[k, ll]
                if s <= 0.0:
                    return 2, it
                Lm[k, k] = np.sqrt(s)
                q_ = 0
                while used[q_]:
                    q_ += 1
                used[q_] = True
                slot[k] = q_
                for j in range(rho):
                    for a in range(6):
                        Vu[q_, j, a] = yu[j, a]
                        Vo[q_, j, a] = yo[j, a]
                vs[k] = ys[sl_p // 2, sl_p % 2] if sl_p >= 0 else 0.0
                act[k] = _cid(pk, pj, pi, rho)
                inA[act[k]] = True
                lam[k] = lam_p
                k += 1
                nact[0] = k
                break
            if kd < k:                                # constraint kd leaves the active set
                inA[act[kd]] = False
                used[slot[kd]] = False
                for i in range(kd, k - 1):
                    act[i] = act[i + 1]
                    lam[i] = lam[i + 1]
                    vs[i] = vs[i + 1]
                    slot[i] = slot[i + 1]
                _drop_row_col(Mm, k, kd)
                k -= 1
                nact[0] = k
                if not _chol_from(Mm, Lm, k, kd):
                    return 2, it
            else:                                     # a held slack is freed
                sl = kd - k
                free[sl] = True
                first = _free_slack(sl, act, k, rho, c2, vs, Mm)
                if not _chol_from(Mm, Lm, k, first):
                    return 2, it
                if sl_p == sl:
                    ys[sl // 2, sl % 2] = c2
                    npy += c2
