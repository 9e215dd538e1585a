"""The bank's LQR-MPCs solved on their stage structure: a Riccati recursion whose cost grows
linearly with the horizon, and a dual active-set method on the same factorisation.

``lqr_mpc.LQRMPC.solve`` (the readable reference) and ``fastqp.assemble_all`` condense each
mode's problem into a dense QP over the 6 rho inputs: building its Hessian costs O(rho^3)
and so does its Cholesky factor.  The same problem written stage by stage is a linear-
quadratic optimal-control problem, and a backward Riccati recursion solves it in O(rho).

**The stage form** (scaled variables; ``lqr_mpc``'s module docstring has the model).  With
``d = sigma * u_scale`` (per actuator) the scaled input ``u_j`` (6) delivers
``w_j = d u_j + Delta``; the scaled steer-free state ``z_j = xi_j / x_scale`` obeys::

    z_{j+1} = A z_j + B u_j + b,       A = Sx^-1 Phi Sx,  B = Sx^-1 B_xi diag(d),
                                       b = Sx^-1 (B_xi Delta + g)
    y_{j+1} = z_{j+1} + M u_j + s_d     (the predicted state x(k+j+1), scaled;
                                       M = Sx^-1 S diag(d), s_d = Sx^-1 S Delta)

and the cost of ``lqr_mpc`` (eq. 17 with its terminal weight) is::

    J = sum_{j=0}^{rho-1} ( |A z_j + G u_j + c_j|^2_q + |u_j|^2_F ) + |z_rho - r|^2_P,
        G = B + M,   c_j = b + s_d - R_r(k+j+1) / x_scale,   r = xi_r / x_scale.

The stage cost holds ``z_j`` and ``u_j`` together (the output is ``y_{j+1}``, which the steer
moves at once): a cross term ``z' A'qG u``, the stage matrices ``Q = A'qA``, ``S = G'qA``,
``R = G'qG + F``, and the linear terms ``q_j = A'q c_j``, ``r_j = G'q c_j``, one per stage
(the reference may differ from stage to stage: preview).

**The recursion.**  With the cost-to-go ``V_j(z) = z'P_j z + 2 p_j'z + const`` and
``P_rho = P``, ``p_rho = -P r``, for j = rho-1 .. 0::

    Rb = R + B'P_{j+1}B = L_j L_j'   (Cholesky; 6 x 6)
    Y_j = L_j^-1 (S + B'P_{j+1}A)
    P_j = Q + A'P_{j+1}A - Y_j'Y_j
    v = P_{j+1} b + p_{j+1},   l_j = L_j^-1 (r_j + B'v),   p_j = q_j + A'v - Y_j' l_j

and forward from ``z_0`` (the measured state): ``u_j = -L_j^-T (Y_j z_j + l_j)``,
``z_{j+1} = A z_j + B u_j + b``.  The matrix part depends on the mode's sigma and terminal
weight only (not on the state, the reference or the offsets), so modes with the same sigma and
P (the stuck-fault modes share the normal mode's) share one factorisation; each mode then pays
only for its own linear terms.  About 2,100 multiply-adds per stage for the matrices and 500
for a mode's vectors: O(rho), where the condensed path is O(rho^3).

The optimum is the unconstrained QP's (the same problem, to round-off); it is checked against
every constraint (command and delivered limits, the steer rate at the first step and between
steps, the soft limits at zero slack) exactly as ``fastqp`` checks its optimum.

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

import numpy as np

from mmftc._jit import njit
from mmftc.control.fastqp import RATE_MIN_SIGMA

# constraint kinds of the active-set method, each written n'z >= b
K_BOX_LO, K_BOX_HI, K_RATE_LO, K_RATE_HI, K_SLACK, K_SOFT_HI, K_SOFT_LO = 0, 1, 2, 3, 4, 5, 6
N_KINDS = 7
CONDENSED_MAX_HORIZON = 1
"""The rule of ``BankConfig.qp_method = 'auto'``: the condensed QP up to this horizon, the stage
structure beyond (docs/performance.md has the measurements it rests on)."""
ACTIVE_SET_TOL = 1e-10
"""Largest violation of a constraint the active-set method leaves (scaled units)."""


@njit(cache=True)
def body_violations(YO, lim_beta, lim_gamma, out):
    """out[m]: whether mode m's predicted beta or gamma (the scaled outputs YO (M, rho, 8)) leaves
    its limit: the envelope's rows the active set does not hold (``ControllerBank`` hands such a
    mode to the condensed QP)."""
    for m in range(YO.shape[0]):
        v = False
        for j in range(YO.shape[1]):
            if abs(YO[m, j, 0]) > lim_beta or abs(YO[m, j, 1]) > lim_gamma:
                v = True
        out[m] = v


def resolve_method(method: str, horizon: int) -> str:
    """'condensed' or 'riccati' for ``BankConfig.qp_method`` at this horizon ('auto': the rule)."""
    if method == "auto":
        return "condensed" if horizon <= CONDENSED_MAX_HORIZON else "riccati"
    if method not in ("condensed", "riccati"):
        raise ValueError(f"qp_method = {method!r} is not allowed: must be 'auto', 'condensed' or 'riccati'")
    return method


@njit(cache=True, inline="always")
def _chol6(R, L):
    """Cholesky of a 6 x 6 symmetric matrix into L (lower); False if not positive definite.

    The factorisation of ``fastqp._cholesky_solve`` at the one size the recursion needs, kept
    apart on purpose: fixed at 6 and inlined, numba unrolls it for every stage's input block, where
    the general one (any n, with its solve) is the condensed path's."""
    for i in range(6):
        for j in range(i + 1):
            s = R[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s <= 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
        for j in range(i + 1, 6):
            L[i, j] = 0.0
    return True


@njit(cache=True, inline="always")
def _fwd6(L, v):
    """v <- L^-1 v (L lower triangular 6 x 6)."""
    for i in range(6):
        s = v[i]
        for k in range(i):
            s -= L[i, k] * v[k]
        v[i] = s / L[i, i]


@njit(cache=True, inline="always")
def _bwd6(L, v):
    """v <- L^-T v."""
    for i in range(5, -1, -1):
        s = v[i]
        for k in range(i + 1, 6):
            s -= L[k, i] * v[k]
        v[i] = s / L[i, i]


@njit(cache=True, inline="always")
def _same_design(SIG, PP, a, b):
    for i in range(6):
        if SIG[a, i] != SIG[b, i]:
            return False
    for i in range(8):
        for k in range(8):
            if PP[a, i, k] != PP[b, i, k]:
                return False
    return True


@njit(cache=True)
def unconstrained_all(Phi, Bxi, g, xi0, REF, xi_ref, steer_now,
                      sx, su, QW, Fd, umax, step, lims, soft, s_rear,
                      SIG, DH, PP,
                      A, AqA, Bm, Gm, bv, Cv, sd, LEAD, Lst, Yst, Pst,
                      ZU, ZX, YO, BLOu, BHIu, RATE, LO, HI, FEAS):
    """Every mode's unconstrained optimum by the Riccati recursion (module docstring), and
    whether it satisfies every constraint.

    In: Phi (8, 8), Bxi (8, 6), g (8): the step model; xi0 (8); REF (rho, 8): R_r at
    k+1..k+rho; xi_ref (8): the terminal reference in xi coordinates; steer_now (2); the
    scales, weights and limits (umax (12): the commands', then the delivered inputs'); soft: whether the
    soft limits are on; s_rear: S's delta_r ->
    alpha_r entry (0 in the front-steer-only layout); SIG, DH (M, 6), PP
    (M, 8, 8), QW (M, 8): each mode's sigma, offsets, terminal weight and tracking weights (the
    diagonal of Qy, ``MPCConfig.weights``: a function of sigma, so modes of the same sigma and P
    share a factorisation).
    Out (per mode, kept for :func:`active_set`): A, AqA (8, 8); Bm, Gm (M, 8, 6); bv (M, 8);
    Cv (M, rho, 8) the c_j; sd (M, 8); LEAD (M) the mode whose factorisation a mode uses;
    Lst (M, rho, 6, 6), Yst (M, rho, 6, 8), Pst (M, rho + 1, 8, 8) the factors (filled for
    leaders); ZU (M, rho, 6) the scaled inputs, ZX (M, rho + 1, 8) the scaled states z_j,
    YO (M, rho, 8) the scaled outputs y_{j+1}; BLOu, BHIu (M, rho, 6) the scaled command bounds,
    RATE (M, 2) the scaled steer-rate bound between steps; LO, HI (M, 6) the first step's
    command bounds (SI); FEAS (M).
    """
    rho = REF.shape[0]
    n_modes = SIG.shape[0]
    for i in range(8):
        for k in range(8):
            A[i, k] = Phi[i, k] * sx[k] / sx[i]
    GqG = np.empty((6, 6))
    GqA = np.empty((6, 8))
    PA = np.empty((8, 8))
    PB = np.empty((8, 6))
    Rb = np.empty((6, 6))
    L = np.empty((6, 6))
    Sh = np.empty((6, 8))
    v = np.empty(8)
    p = np.empty(8)
    qc = np.empty(8)
    h = np.empty(6)
    z = np.empty(8)
    zn = np.empty(8)
    t = np.empty(6)
    lv = np.empty((rho, 6))
    d = np.empty(6)
    for mo in range(n_modes):
        for a in range(6):
            d[a] = SIG[mo, a] * su[a]
        for i in range(8):
            s = g[i]
            for a in range(6):
                Bm[mo, i, a] = Bxi[i, a] * d[a] / sx[i]
                Gm[mo, i, a] = Bm[mo, i, a]
                s += Bxi[i, a] * DH[mo, a]
            bv[mo, i] = s / sx[i]
            sd[mo, i] = 0.0
        Gm[mo, 2, 0] += d[0] / sx[2]           # S: delta_f -> alpha_f, delta_r -> alpha_r
        Gm[mo, 3, 1] += s_rear * d[1] / sx[3]
        sd[mo, 2] = DH[mo, 0] / sx[2]
        sd[mo, 3] = s_rear * DH[mo, 1] / sx[3]
        for j in range(rho):
            for i in range(8):
                Cv[mo, j, i] = bv[mo, i] + sd[mo, i] - REF[j, i] / sx[i]

        # the matrix recursion, once per distinct (sigma, P)
        lead = mo
        for m2 in range(mo):
            if LEAD[m2] == m2 and _same_design(SIG, PP, mo, m2):
                lead = m2
                break
        LEAD[mo] = lead
        ok = True
        if lead == mo:
            for i in range(8):
                for k in range(8):
                    s = 0.0
                    for ll in range(8):
                        s += A[ll, i] * QW[mo, ll] * A[ll, k]
                    AqA[i, k] = s
            for a in range(6):
                for b in range(6):
                    s = 0.0
                    for i in range(8):
                        s += Gm[mo, i, a] * QW[mo, i] * Gm[mo, i, b]
                    GqG[a, b] = s
                GqG[a, a] += Fd[a]
                for k in range(8):
                    s = 0.0
                    for i in range(8):
                        s += Gm[mo, i, a] * QW[mo, i] * A[i, k]
                    GqA[a, k] = s
            for i in range(8):
                for k in range(8):
                    Pst[mo, rho, i, k] = PP[mo, i, k]
            for j in range(rho - 1, -1, -1):
                for i in range(8):
                    for k in range(8):
                        s = 0.0
                        for ll in range(8):
                            s += Pst[mo, j + 1, i, ll] * A[ll, k]
                        PA[i, k] = s
                    for a in range(6):
                        s = 0.0
                        for ll in range(8):
                            s += Pst[mo, j + 1, i, ll] * Bm[mo, ll, a]
                        PB[i, a] = s
                for a in range(6):
                    for b in range(a, 6):
                        s = GqG[a, b]
                        for i in range(8):
                            s += Bm[mo, i, a] * PB[i, b]
                        Rb[a, b] = s
                        Rb[b, a] = s
                    for k in range(8):
                        s = GqA[a, k]
                        for i in range(8):
                            s += Bm[mo, i, a] * PA[i, k]
                        Sh[a, k] = s
                if not _chol6(Rb, L):
                    ok = False
                    break
                for a in range(6):
                    for b in range(6):
                        Lst[mo, j, a, b] = L[a, b]
                for k in range(8):             # Y = L^-1 Sh, column by column
                    for a in range(6):
                        s = Sh[a, k]
                        for b in range(a):
                            s -= L[a, b] * Yst[mo, j, b, k]
                        Yst[mo, j, a, k] = s / L[a, a]
                for i in range(8):
                    for k in range(i, 8):
                        s = AqA[i, k]
                        for ll in range(8):
                            s += A[ll, i] * PA[ll, k]
                        for a in range(6):
                            s -= Yst[mo, j, a, i] * Yst[mo, j, a, k]
                        Pst[mo, j, i, k] = s
                        Pst[mo, j, k, i] = s

        # the linear terms of this mode, backward, then the forward pass
        if ok:
            for i in range(8):
                s = 0.0
                for k in range(8):
                    s -= PP[mo, i, k] * xi_ref[k] / sx[k]
                p[i] = s
            for j in range(rho - 1, -1, -1):
                for i in range(8):
                    s = p[i]
                    for k in range(8):
                        s += Pst[lead, j + 1, i, k] * bv[mo, k]
                    v[i] = s
                    qc[i] = QW[mo, i] * Cv[mo, j, i]
                for a in range(6):
                    s = 0.0
                    for i in range(8):
                        s += Gm[mo, i, a] * qc[i] + Bm[mo, i, a] * v[i]
                    h[a] = s
                _fwd6(Lst[lead, j], h)
                for a in range(6):
                    lv[j, a] = h[a]
                for k in range(8):
                    s = 0.0
                    for i in range(8):
                        s += A[i, k] * (qc[i] + v[i])
                    for a in range(6):
                        s -= Yst[lead, j, a, k] * h[a]
                    p[k] = s
            for i in range(8):
                z[i] = xi0[i] / sx[i]
                ZX[mo, 0, i] = z[i]
            for j in range(rho):
                for a in range(6):
                    s = lv[j, a]
                    for k in range(8):
                        s += Yst[lead, j, a, k] * z[k]
                    t[a] = s
                _bwd6(Lst[lead, j], t)
                for a in range(6):
                    ZU[mo, j, a] = -t[a]
                for i in range(8):
                    s = bv[mo, i]
                    for k in range(8):
                        s += A[i, k] * z[k]
                    for a in range(6):
                        s += Bm[mo, i, a] * ZU[mo, j, a]
                    zn[i] = s
                for i in range(8):
                    z[i] = zn[i]
                    ZX[mo, j + 1, i] = zn[i]
                    YO[mo, j, i] = zn[i] + sd[mo, i]
                YO[mo, j, 2] += (Gm[mo, 2, 0] - Bm[mo, 2, 0]) * ZU[mo, j, 0]
                YO[mo, j, 3] += (Gm[mo, 3, 1] - Bm[mo, 3, 1]) * ZU[mo, j, 1]

        # the bounds (as fastqp.assemble_all), and whether the optimum satisfies them
        for j in range(rho):
            for a in range(6):
                sg = SIG[mo, a]
                l_ = max(-umax[a], (-umax[6 + a] - DH[mo, a]) / sg)     # the command's, then the delivered's
                h_ = min(umax[a], (umax[6 + a] - DH[mo, a]) / sg)
                if j == 0 and a < 2 and sg >= RATE_MIN_SIGMA:
                    l_ = max(l_, (steer_now[a] - step[a] - DH[mo, a]) / sg)
                    h_ = min(h_, (steer_now[a] + step[a] - DH[mo, a]) / sg)
                if h_ < l_:
                    h_ = l_
                if j == 0:
                    LO[mo, a] = l_
                    HI[mo, a] = h_
                BLOu[mo, j, a] = l_ / su[a]
                BHIu[mo, j, a] = h_ / su[a]
        for a in range(2):
            RATE[mo, a] = step[a] / SIG[mo, a]
        feas = ok
        if feas:
            for j in range(rho):
                for a in range(6):
                    if ZU[mo, j, a] < BLOu[mo, j, a] or ZU[mo, j, a] > BHIu[mo, j, a]:
                        feas = False
                if j > 0:
                    for a in range(2):
                        r = su[a] * ZU[mo, j, a] - su[a] * ZU[mo, j - 1, a]
                        if r > RATE[mo, a] or r < -RATE[mo, a]:
                            feas = False
                if soft:
                    for i in range(6):
                        y = YO[mo, j, 2 + i]
                        if y > lims[i] or y < -lims[i]:
                            feas = False
        FEAS[mo] = feas
        if not ok:
            LEAD[mo] = -1                     # no factorisation: the condensed QP decides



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
        _fwd6(Lf[jj], h)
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
        _bwd6(Lf[jj], h)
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
def _polish(k, rho, soft, su, lims, slack_l, c2, ZU0, YO0, blo, bhi, rate, act, lam, free, lam_s, slot,
            Lm, Vu, Vo, vs, U, S, YP, w, r):
    """U, S, YP and the multipliers from scratch: the unconstrained optimum (every held slack at 0,
    a freed one at its own optimum -slack_linear / (2 slack_q)) plus H^-1 N lam, with
    Mm lam = b - N'x_u solved by the kept factor Lm."""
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
def _warm(n0, w0, rho, soft, su, lims, slack_q, slack_l, A, Bf, m20, m31, Lf, Yf, blo, bhi, rate,
          U, S, YP, act, lam, inA, free, lam_s, slot, used, Mm, Lm, Vu, Vo, vs, yu, ys, yo,
          p, h, z, zn, lv, w, r):
    """The warm start of :func:`active_set`: from the unconstrained optimum (in U, S, YP, every
    slack held), the equality-constrained optimum on the constraints w0[:n0] that are linearly
    independent, dropping the most negative multiplier until none is negative (a held slack
    whose multiplier would be negative is freed instead).  Leaves U, S, YP, the active set and its
    factors as :func:`active_set` keeps them; returns its size, or -1 if a factor failed."""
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
def active_set(mo, soft, su, lims, slack_q, slack_l, tol, max_iter,
               A, Bm, Gm, LEAD, Lst, Yst, ZU, YO, BLOu, BHIu, RATE,
               U, S, YP, act, lam, nact, inA, free, lam_s, slot, Mm, Lm, Vu, Vo, vs, yu, ys, yo, du, ds, do_,
               w0, n0):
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
        k = _warm(n0, w0, rho, soft, su, lims, slack_q, slack_l, A, Bf, m20, m31, Lf, Yf, blo, bhi, rate,
                  U, S, YP, act, lam, inA, free, lam_s, slot, used, Mm, Lm, Vu, Vo, vs, yu, ys, yo,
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
            _polish(k, rho, soft, su, lims, slack_l, c2, ZU[mo], YO[mo], blo, bhi, rate, act, lam, free, lam_s,
                    slot, Lm, Vu, Vo, vs, U, S, YP, w, r)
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


class RiccatiWorkspace:
    """Preallocated arrays of :func:`unconstrained_all` and :func:`active_set` for one bank."""

    def __init__(self, n_modes: int, rho: int):
        M = n_modes
        self.rho = rho
        self.A = np.zeros((8, 8))
        self.AqA = np.zeros((8, 8))
        self.Bm = np.zeros((M, 8, 6))
        self.Gm = np.zeros((M, 8, 6))
        self.bv = np.zeros((M, 8))
        self.Cv = np.zeros((M, rho, 8))
        self.sd = np.zeros((M, 8))
        self.LEAD = np.zeros(M, dtype=np.int64)
        self.Lst = np.zeros((M, rho, 6, 6))
        self.Yst = np.zeros((M, rho, 6, 8))
        self.Pst = np.zeros((M, rho + 1, 8, 8))
        self.ZU = np.zeros((M, rho, 6))
        self.ZX = np.zeros((M, rho + 1, 8))
        self.YO = np.zeros((M, rho, 8))
        self.BLOu = np.zeros((M, rho, 6))
        self.BHIu = np.zeros((M, rho, 6))
        self.RATE = np.zeros((M, 2))
        self.LO = np.zeros((M, 6))
        self.HI = np.zeros((M, 6))
        self.FEAS = np.zeros(M, dtype=np.bool_)
        kmax = 8 * rho + 1
        self.U = np.zeros((rho, 6))
        self.S = np.zeros((rho, 2))
        self.YP = np.zeros((rho, 6))
        self.act = np.zeros(kmax, dtype=np.int64)
        self.lam = np.zeros(kmax)
        self.nact = np.zeros(1, dtype=np.int64)
        self.inA = np.zeros(N_KINDS * rho * 6, dtype=np.bool_)
        self.free = np.zeros(2 * rho, dtype=np.bool_)
        self.lam_s = np.zeros(2 * rho)
        self.slot = np.zeros(kmax, dtype=np.int64)
        self.Mm = np.zeros((kmax, kmax))
        self.Lm = np.zeros((kmax, kmax))
        self.Vu = np.zeros((kmax, rho, 6))
        self.Vo = np.zeros((kmax, rho, 6))
        self.vs = np.zeros(kmax)
        self._w0 = np.zeros(0, dtype=np.int64)
        self._y = [np.zeros((rho, 6)), np.zeros((rho, 2)), np.zeros((rho, 6))]
        self._d = [np.zeros((rho, 6)), np.zeros((rho, 2)), np.zeros((rho, 6))]

    def unconstrained(self, model, ctx, k, Fd, soft, SIG, DH, PP, QW, s_rear: float = 1.0, lims=None,
                      umax=None) -> None:
        """:func:`unconstrained_all` for one sample (``k``: the bank's scales and limits; ``QW``
        (M, 8): each mode's tracking weights; ``s_rear``: the steer map's delta_r -> alpha_r entry,
        0 without a rear steer; ``lims``: the soft limits on the six slips, scaled, None the bank's
        static ones; ``umax``: this sample's limits on the commands and on what the actuators deliver
        (12, SI), None the actuators' on both)."""
        self._lims = np.ascontiguousarray(k["lims6"] if lims is None else lims, dtype=float)
        umax = np.ascontiguousarray(np.r_[k["umax"], k["umax"]] if umax is None else umax, dtype=float)
        unconstrained_all(model.Phi, model.B_xi, model.g, ctx.xi0, ctx.ref, ctx.xi_ref, ctx.steer_now,
                          k["sx"], k["su"], QW, Fd, umax, k["step"], self._lims, soft, float(s_rear),
                          SIG, DH, PP,
                          self.A, self.AqA, self.Bm, self.Gm, self.bv, self.Cv, self.sd, self.LEAD,
                          self.Lst, self.Yst, self.Pst, self.ZU, self.ZX, self.YO, self.BLOu, self.BHIu,
                          self.RATE, self.LO, self.HI, self.FEAS)

    def active_set(self, i: int, k, soft: bool, warm=None, tol: float = ACTIVE_SET_TOL,
                   max_iter: int | None = None):
        """:func:`active_set` for mode index ``i`` after :meth:`unconstrained`: (status, iterations);
        the scaled inputs in ``self.U``, the slacks in ``self.S``, the active set in
        ``self.active()``; ``warm``: an active set to start from (the same mode's, earlier)."""
        if max_iter is None:
            max_iter = 20 * 8 * self.rho
        yu, ys, yo = self._y
        du, ds, do_ = self._d
        return active_set(i, soft, k["su"], self._lims, k["slack_q"], k["slack_l"], tol, max_iter,
                          self.A, self.Bm, self.Gm, self.LEAD, self.Lst, self.Yst, self.ZU, self.YO,
                          self.BLOu, self.BHIu, self.RATE,
                          self.U, self.S, self.YP, self.act, self.lam, self.nact, self.inA, self.free,
                          self.lam_s, self.slot, self.Mm, self.Lm, self.Vu, self.Vo, self.vs,
                          yu, ys, yo, du, ds, do_, self._w0 if warm is None else warm,
                          0 if warm is None else len(warm))

    def body_outputs(self, i: int) -> np.ndarray:
        """(rho, 2) the scaled predicted beta and gamma of mode index ``i`` at the active-set inputs
        ``self.U`` (the steer does not move them at once: they are the states z_{j+1}), for the
        envelope's limits on them, which the active set does not hold (the bank hands a mode whose
        beta or gamma leaves them to the condensed QP)."""
        A, B, b = self.A, self.Bm[i], self.bv[i]
        z = self.ZX[i, 0].copy()
        out = np.empty((self.rho, 2))
        for j in range(self.rho):
            z = A @ z + B @ self.U[j] + b
            out[j] = z[:2]
        return out

    def active(self) -> np.ndarray:
        """The active set :func:`active_set` ended with (constraint ids, a copy)."""
        return self.act[:self.nact[0]].copy()
