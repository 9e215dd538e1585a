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
only for its own linear terms.  About 1,700 multiply-adds per stage for the matrices and 500
for a mode's vectors: O(rho), where the condensed path is O(rho^3).

The products with B skip its structural zeros: a wheel's slip ratio is moved by its own torque
only (``vehicle/model.py``, eq. 5), so rows 4..7 of B_xi hold one entry each, and a sum over
B's rows runs over rows 0..3 and, for a torque a, row a + 2, in the dense loop's order.  A
skipped term is an exact zero times a finite number: every sum is the dense one bit for bit
(docs/performance.md).  The kernel checks the zeros on each sample; a step model without them
(not the control model's) factorises no mode, and the bank solves every mode's condensed QP.
The command bounds are the same at every step after the first and are made once per mode.

The optimum is the unconstrained QP's (the same problem, to round-off); it is checked against
every constraint (command and delivered limits, the steer rate at the first step and between
steps, the soft limits at zero slack) exactly as ``fastqp`` checks its optimum.

When the optimum violates a constraint, the dual active-set method of ``activeset.py`` solves
the mode's QP on the same factors.  :class:`RiccatiWorkspace` holds both methods' arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mmftc._jit import njit
from mmftc.control import activeset
from mmftc.control.activeset import ACTIVE_SET_TOL, N_KINDS, ActiveSetMemory
from mmftc.control.chol6 import bwd6, chol6, fwd6
from mmftc.control.problem import RATE_MIN_SIGMA, QPModes, QPSample, QPShared

CONDENSED_MAX_HORIZON = 1
"""The rule of ``BankConfig.qp_method = 'auto'``: the condensed QP up to this horizon, the stage
structure beyond (docs/performance.md has the measurements it rests on)."""


class RiccatiFactors(NamedTuple):
    """The recursion's factors, per mode (M modes, rho stages; :func:`unconstrained_all`)."""

    A: np.ndarray
    AqA: np.ndarray
    Bm: np.ndarray
    Gm: np.ndarray
    bv: np.ndarray
    Cv: np.ndarray
    sd: np.ndarray
    LEAD: np.ndarray
    Lst: np.ndarray
    Yst: np.ndarray
    Pst: np.ndarray


class RiccatiOptimum(NamedTuple):
    """Each mode's unconstrained optimum, its bounds and feasibility (:func:`unconstrained_all`)."""

    ZU: np.ndarray
    ZX: np.ndarray
    YO: np.ndarray
    BLOu: np.ndarray
    BHIu: np.ndarray
    RATE: np.ndarray
    LO: np.ndarray
    HI: np.ndarray
    FEAS: np.ndarray
    BODY: np.ndarray
    U0: np.ndarray


def resolve_method(method: str, horizon: int) -> str:
    """'condensed' or 'riccati' for ``BankConfig.qp_method`` at this horizon ('auto': the rule)."""
    if method == "auto":
        return "condensed" if horizon <= CONDENSED_MAX_HORIZON else "riccati"
    if method not in ("condensed", "riccati"):
        raise ValueError(f"qp_method = {method!r} is not allowed: must be 'auto', 'condensed' or 'riccati'")
    return method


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
def unconstrained_all(sample, shared, modes, fac, opt):
    """Every mode's unconstrained optimum by the Riccati recursion (module docstring), and
    whether it satisfies every constraint.

    In (``control/problem.py``): ``sample`` a ``QPSample`` (the step model, the start xi0, the
    reference at k+1..k+rho and the terminal one, the steer in force, ``umax`` (12: the commands',
    then the delivered inputs'), the soft limits ``lims`` (8, scaled; the six slips' are held
    here)); ``shared`` a ``QPShared``; ``modes`` a ``QPModes`` (each mode's sigma, offsets,
    terminal weight and tracking weights: a function of sigma, so modes of the same sigma and P
    share a factorisation).
    Out, kept for ``activeset.active_set``: ``fac`` a :class:`RiccatiFactors` (A, AqA (8, 8); Bm,
    Gm (M, 8, 6); bv (M, 8); Cv (M, rho, 8) the c_j; sd (M, 8); LEAD (M) the mode whose
    factorisation a mode uses, -1 where there is none; Lst (M, rho, 6, 6), Yst (M, rho, 6, 8),
    Pst (M, rho + 1, 8, 8) the factors, filled for leaders) and ``opt`` a
    :class:`RiccatiOptimum` (ZU (M, rho, 6) the scaled inputs, ZX (M, rho + 1, 8) the scaled
    states z_j, YO (M, rho, 8) the scaled outputs y_{j+1};
    BLOu, BHIu (M, rho, 6) the scaled command bounds, RATE (M, 2) the scaled steer-rate bound
    between steps; LO, HI (M, 6) the first step's command bounds (SI); FEAS (M); BODY (M) whether
    the predicted beta or gamma leaves its soft limit (``lims8[:2]``; with soft limits only), the
    envelope's rows the active set does not hold, so that ``ControllerBank`` hands such a mode to
    the condensed QP; U0 (M, 6) the first step's command, SI, within [LO, HI]).
    """
    Phi, Bxi, g, xi0, REF, xi_ref, steer_now, umax, lims8 = sample
    lims = lims8[2:]
    sx, su, Fd, step, _slack_q, _slack_l, soft, s_rear = shared      # by position: a QPShared or its tuple
    SIG, DH, PP, QW = modes
    A, AqA, Bm, Gm, bv, Cv, sd, LEAD, Lst, Yst, Pst = fac
    ZU, ZX, YO, BLOu, BHIu, RATE, LO, HI, FEAS, BODY, U0 = opt
    rho = REF.shape[0]
    n_modes = SIG.shape[0]
    off = False                               # B_xi nonzero where the products skip
    for i in range(4, Bxi.shape[0]):
        for a in range(Bxi.shape[1]):
            off |= Bxi[i, a] != 0.0 and a != i - 2
    if off:                                   # not the control model's pattern: no mode factorised
        for mo in range(n_modes):
            LEAD[mo] = -1
            FEAS[mo] = False
            BODY[mo] = False
            for a in range(6):
                U0[mo, a] = 0.0
        return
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
                        for ll in range(4):
                            s += Pst[mo, j + 1, i, ll] * Bm[mo, ll, a]
                        if a >= 2:
                            s += Pst[mo, j + 1, i, a + 2] * Bm[mo, a + 2, a]
                        PB[i, a] = s
                for a in range(6):
                    for b in range(a, 6):
                        s = GqG[a, b]
                        for i in range(4):
                            s += Bm[mo, i, a] * PB[i, b]
                        if a >= 2:
                            s += Bm[mo, a + 2, a] * PB[a + 2, b]
                        Rb[a, b] = s
                        Rb[b, a] = s
                    for k in range(8):
                        s = GqA[a, k]
                        for i in range(4):
                            s += Bm[mo, i, a] * PA[i, k]
                        if a >= 2:
                            s += Bm[mo, a + 2, a] * PA[a + 2, k]
                        Sh[a, k] = s
                if not chol6(Rb, L):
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
                fwd6(Lst[lead, j], h)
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
                bwd6(Lst[lead, j], t)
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
        for a in range(6):                    # the same at every step after the first
            sg = SIG[mo, a]
            l_ = max(-umax[a], (-umax[6 + a] - DH[mo, a]) / sg)     # the command's, then the delivered's
            h_ = min(umax[a], (umax[6 + a] - DH[mo, a]) / sg)
            l0, h0 = l_, h_
            if a < 2 and sg >= RATE_MIN_SIGMA:
                l0 = max(l0, (steer_now[a] - step[a] - DH[mo, a]) / sg)
                h0 = min(h0, (steer_now[a] + step[a] - DH[mo, a]) / sg)
            if h0 < l0:
                h0 = l0
            if h_ < l_:
                h_ = l_
            LO[mo, a] = l0
            HI[mo, a] = h0
            BLOu[mo, 0, a] = l0 / su[a]
            BHIu[mo, 0, a] = h0 / su[a]
            lu = l_ / su[a]
            hu = h_ / su[a]
            for j in range(1, rho):
                BLOu[mo, j, a] = lu
                BHIu[mo, j, a] = hu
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
        leaves = False
        if soft:
            for j in range(rho):
                if abs(YO[mo, j, 0]) > lims8[0] or abs(YO[mo, j, 1]) > lims8[1]:
                    leaves = True
        BODY[mo] = leaves
        for a in range(6):                    # (ZU[:, 0] * su).clip(LO, HI), NaN kept
            u = ZU[mo, 0, a] * su[a]
            if u < LO[mo, a]:
                u = LO[mo, a]
            elif u > HI[mo, a]:
                u = HI[mo, a]
            U0[mo, a] = u


class RiccatiWorkspace:
    """Preallocated arrays of :func:`unconstrained_all` and ``activeset.active_set`` for one bank."""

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
        self.BODY = np.zeros(M, dtype=np.bool_)
        self.U0 = np.zeros((M, 6))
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
        self._lims = np.zeros(6)
        self.fac = RiccatiFactors(self.A, self.AqA, self.Bm, self.Gm, self.bv, self.Cv, self.sd, self.LEAD,
                                  self.Lst, self.Yst, self.Pst)
        """The recursion's factors (the arrays above), as the kernels take them."""
        self.opt = RiccatiOptimum(self.ZU, self.ZX, self.YO, self.BLOu, self.BHIu, self.RATE, self.LO,
                                  self.HI, self.FEAS, self.BODY, self.U0)
        """The unconstrained optima (the arrays above)."""
        self._fac_t, self._opt_t = tuple(self.fac), tuple(self.opt)
        self.mem = ActiveSetMemory(self.U, self.S, self.YP, self.act, self.lam, self.nact, self.inA, self.free,
                                   self.lam_s, self.slot, self.Mm, self.Lm, self.Vu, self.Vo, self.vs,
                                   np.zeros((rho, 6)), np.zeros((rho, 2)), np.zeros((rho, 6)),
                                   np.zeros((rho, 6)), np.zeros((rho, 2)), np.zeros((rho, 6)))
        """The active set's memory (``activeset.ActiveSetMemory``)."""

    def unconstrained(self, sample: QPSample, shared: QPShared, modes: QPModes) -> None:
        """:func:`unconstrained_all` for one sample (``control/problem.py``'s descriptions), its
        named tuples passed as plain ones: the kernel reads them by position, and numba's
        dispatcher types a plain tuple of arrays in C but a named tuple in Python, about 1 µs per
        8 fields a call (``activeset`` reads them by name and takes the named ones)."""
        self._lims = np.ascontiguousarray(sample.lims[2:])
        unconstrained_all(tuple(sample), tuple(shared), tuple(modes), self._fac_t, self._opt_t)

    def active_set(self, i: int, shared: QPShared, warm=None, tol: float = ACTIVE_SET_TOL,
                   max_iter: int | None = None):
        """``activeset.active_set`` for mode index ``i`` after :meth:`unconstrained`: (status,
        iterations); the scaled inputs in ``self.U``, the slacks in ``self.S``, the active set in
        ``self.active()``; ``warm``: an active set to start from (the same mode's, earlier)."""
        if max_iter is None:
            max_iter = 20 * 8 * self.rho
        return activeset.active_set(i, shared, self._lims, tol, max_iter, self.fac, self.opt, self.mem,
                                    self._w0 if warm is None else warm, 0 if warm is None else len(warm))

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
