"""The bank's eight QPs assembled in one compiled call, and the ones that need no solver skipped.

``LQRMPC.solve`` (``lqr_mpc.py``) is the readable reference: it builds one mode's condensed QP
with numpy and solves it with DAQP.  At horizon 2 that QP has 12 inputs and 6 slacks, so
numpy's per-call overhead (about 40 small array operations, ~80 µs a mode) and the DAQP call
(~25 µs) dominate the MMFTCS step.  :func:`assemble_all` builds exactly the same QP data for
every mode in one numba-compiled loop, and also returns each mode's *unconstrained* optimum
``z_u = -H_uu^{-1} f_u`` (slacks at zero) and whether it satisfies every constraint.  When it
does, it is the QP's solution (the problem is convex; at zero slack the slack bounds are
active with multiplier ``slack_linear > 0`` and every other constraint is inactive, so the
KKT conditions hold), and the solver is not called; otherwise the bank hands the assembled
data to the mode's DAQP workspace, as the reference does.  A test checks that the bank gives
the reference's commands to round-off, in every mode, on random states with and without
active constraints.
"""

from __future__ import annotations

import numpy as np

from mmftc._jit import njit

from mmftc.control.problem import INF, N_GROUPS, RATE_MIN_SIGMA, CondensedQPs, QPPrediction  # noqa: F401


@njit(cache=True)
def _cholesky_solve(Hm, b, n, L, y):
    """Solve Hm[:n, :n] x = b (symmetric positive definite) by Cholesky; False if not SPD."""
    for i in range(n):
        for j in range(i + 1):
            s = Hm[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s <= 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * y[k]
        y[i] = s / L[i, i]
    return True


@njit(cache=True)
def assemble_all(pred, sample, shared, modes, out):
    """Fill the QP data of every mode (see the module docstring).  In (``control/problem.py``):
    ``pred`` a ``QPPrediction``, the shared prediction (unscaled); ``sample`` a ``QPSample`` (its
    reference, terminal reference, steer in force, limits ``umax`` (12: the commands', then what
    the actuators deliver, the wheel torques at what the tyres pass on) and soft limits ``lims``
    (8, scaled); its model is not read: the prediction holds it); ``shared`` a ``QPShared``;
    ``modes`` a ``QPModes`` (each mode's sigma, offsets, terminal weight and tracking weights).
    Out: ``out`` a ``CondensedQPs`` (n = n_u + n_slack, m = 2 (rho - 1) + 2 * 8 rho rows with soft
    limits, 2 (rho - 1) without; three slacks per sample, ``problem.SOFT_GROUP``).
    """
    Ew, e0, Tw, t0 = pred
    REF, xi_ref, steer_now, umax, lims = sample.ref, sample.xi_ref, sample.steer_now, sample.umax, sample.lims
    sx, su, Fd, step = shared.x_scale, shared.u_scale, shared.F, shared.steer_step
    slack_q, slack_l = shared.slack_quadratic, shared.slack_linear
    SIG, DH, PP, QW = modes
    H, F, A, BHI, BLO, ZU, LO, HI, FEAS, L, y = out
    rho = e0.shape[0]
    n_u = 6 * rho
    M = SIG.shape[0]
    n = H.shape[1]
    n_slack = n - n_u
    m_rate = 2 * (rho - 1)
    Eu = np.empty((rho, 8, n_u))
    c = np.empty((rho, 8))
    Tu = np.empty((8, n_u))
    tc = np.empty(8)
    PT = np.empty((8, n_u))
    dbig = np.empty(n_u)
    dh = np.empty(6)
    lo = np.empty(n_u)
    hi = np.empty(n_u)
    for mo in range(M):
        for a in range(6):
            dh[a] = DH[mo, a]
        for j in range(rho):
            for a in range(6):
                dbig[6 * j + a] = SIG[mo, a] * su[a]
        # tracking errors e_j = Eu[j] u_s + c[j]; terminal Tu u_s + tc (scaled)
        for j in range(rho):
            for i in range(8):
                s = e0[j, i] - REF[j, i]
                for nn in range(n_u):
                    s += Ew[j, i, nn] * dh[nn % 6]
                    Eu[j, i, nn] = Ew[j, i, nn] * dbig[nn] / sx[i]
                c[j, i] = s / sx[i]
        for i in range(8):
            s = t0[i] - xi_ref[i]
            for nn in range(n_u):
                s += Tw[i, nn] * dh[nn % 6]
                Tu[i, nn] = Tw[i, nn] * dbig[nn] / sx[i]
            tc[i] = s / sx[i]
        for i in range(8):
            for nn in range(n_u):
                s = 0.0
                for k in range(8):
                    s += PP[mo, i, k] * Tu[k, nn]
                PT[i, nn] = s
        for r in range(n):
            F[mo, r] = 0.0
            for cc in range(n):
                H[mo, r, cc] = 0.0
        for r in range(n_u):
            for cc in range(r, n_u):
                s = 0.0
                for j in range(rho):
                    for i in range(8):
                        s += Eu[j, i, r] * QW[mo, i] * Eu[j, i, cc]
                for i in range(8):
                    s += Tu[i, r] * PT[i, cc]
                if r == cc:
                    s += Fd[r % 6]
                H[mo, r, cc] = 2.0 * s
                H[mo, cc, r] = 2.0 * s
            s = 0.0
            for j in range(rho):
                for i in range(8):
                    s += Eu[j, i, r] * QW[mo, i] * c[j, i]
            for i in range(8):
                s += PT[i, r] * tc[i]
            F[mo, r] = 2.0 * s
        for r in range(n_u, n):
            H[mo, r, r] = 2.0 * slack_q
            F[mo, r] = slack_l
        # hard bounds on the scaled commands: command limits, delivered limits, steer rate
        for j in range(rho):
            for a in range(6):
                sg = SIG[mo, a]
                l_ = max(-umax[a], (-umax[6 + a] - dh[a]) / sg)     # the command's, then the delivered's
                h_ = min(umax[a], (umax[6 + a] - dh[a]) / sg)
                if j == 0 and a < 2 and sg >= RATE_MIN_SIGMA:
                    l_ = max(l_, (steer_now[a] - step[a] - dh[a]) / sg)
                    h_ = min(h_, (steer_now[a] + step[a] - dh[a]) / sg)
                if h_ < l_:
                    h_ = l_
                lo[6 * j + a] = l_
                hi[6 * j + a] = h_
        for a in range(6):
            LO[mo, a] = lo[a]
            HI[mo, a] = hi[a]
        for r in range(n_u):
            BLO[mo, r] = lo[r] / su[r % 6]
            BHI[mo, r] = hi[r] / su[r % 6]
        for r in range(n_u, n):
            BLO[mo, r] = 0.0
            BHI[mo, r] = INF
        # general rows: steer rate between steps, then the soft limits
        for r in range(A.shape[1]):
            for cc in range(n):
                A[mo, r, cc] = 0.0
        for j in range(1, rho):
            for a in range(2):
                r = 2 * (j - 1) + a
                A[mo, r, 6 * j + a] = su[a]
                A[mo, r, 6 * (j - 1) + a] = -su[a]
                BHI[mo, n + r] = step[a] / SIG[mo, a]
                BLO[mo, n + r] = -step[a] / SIG[mo, a]
        if n_slack > 0:
            for j in range(rho):
                for i in range(8):
                    r1 = m_rate + 8 * j + i
                    r2 = m_rate + 8 * rho + 8 * j + i
                    for nn in range(n_u):
                        A[mo, r1, nn] = Eu[j, i, nn]
                        A[mo, r2, nn] = Eu[j, i, nn]
                    sl = n_u + N_GROUPS * j + (2 if i < 2 else (0 if i < 4 else 1))   # lqr_mpc.SOFT_GROUP
                    A[mo, r1, sl] = -1.0
                    A[mo, r2, sl] = 1.0
                    x0f = c[j, i] + REF[j, i] / sx[i]
                    BHI[mo, n + r1] = lims[i] - x0f
                    BLO[mo, n + r1] = -INF
                    BHI[mo, n + r2] = INF
                    BLO[mo, n + r2] = -lims[i] - x0f
        # the unconstrained optimum, and whether it is feasible (slacks at zero)
        for r in range(n_u):
            y[r] = -F[mo, r]
        ok = _cholesky_solve(H[mo], y.copy(), n_u, L, y)
        for r in range(n_u):
            ZU[mo, r] = y[r]
        feas = ok
        if feas:
            for r in range(n_u):
                if y[r] < BLO[mo, r] or y[r] > BHI[mo, r]:
                    feas = False
                    break
        if feas:
            for r in range(A.shape[1]):
                s = 0.0
                for nn in range(n_u):
                    s += A[mo, r, nn] * y[nn]
                if s > BHI[mo, n + r] or s < BLO[mo, n + r]:
                    feas = False
                    break
        FEAS[mo] = feas


@njit(cache=True)
def predict_into(Phi, Bxi, g, xi0, Ew, e0, Tw, t0, s_rear=1.0):
    """``lqr_mpc.predict_free`` into preallocated arrays: x(j+1) = Ew[j] W + e0[j] and
    xi(rho) = Tw W + t0 for the delivered inputs W over the horizon (``s_rear``: S's delta_r ->
    alpha_r entry, 0 in the front-steer-only layout)."""
    rho = e0.shape[0]
    n_u = 6 * rho
    xiw = np.zeros((8, n_u))
    xi = xi0.copy()
    for j in range(rho):
        xiw = Phi @ xiw
        for i in range(8):
            for a in range(6):
                xiw[i, 6 * j + a] += Bxi[i, a]
        xi = Phi @ xi + g
        for i in range(8):
            for nn in range(n_u):
                Ew[j, i, nn] = xiw[i, nn]
            e0[j, i] = xi[i]
        Ew[j, 2, 6 * j] += 1.0          # S: delta_f -> alpha_f, delta_r -> alpha_r
        Ew[j, 3, 6 * j + 1] += s_rear
    for i in range(8):
        for nn in range(n_u):
            Tw[i, nn] = xiw[i, nn]
        t0[i] = xi[i]


class BankWorkspace:
    """Preallocated outputs of :func:`assemble_all` for one bank (no allocation per step)."""

    def __init__(self, n_modes: int, rho: int, soft: bool):
        n_u = 6 * rho
        n = n_u + (N_GROUPS * rho if soft else 0)
        m = 2 * (rho - 1) + (16 * rho if soft else 0)
        self.H = np.zeros((n_modes, n, n))
        self.F = np.zeros((n_modes, n))
        self.A = np.zeros((n_modes, m, n))
        self.BHI = np.zeros((n_modes, n + m))
        self.BLO = np.zeros((n_modes, n + m))
        self.ZU = np.zeros((n_modes, n_u))
        self.LO = np.zeros((n_modes, 6))
        self.HI = np.zeros((n_modes, 6))
        self.FEAS = np.zeros(n_modes, dtype=np.bool_)
        self.L = np.zeros((n_u, n_u))
        self.y = np.zeros(n_u)
        self.Ew = np.zeros((rho, 8, n_u))
        self.e0 = np.zeros((rho, 8))
        self.Tw = np.zeros((8, n_u))
        self.t0 = np.zeros(8)
        self.n_u, self.n = n_u, n
        self.pred = QPPrediction(self.Ew, self.e0, self.Tw, self.t0)
        """The prediction :func:`predict_into` fills, as :func:`assemble_all` takes it."""
        self.out = CondensedQPs(self.H, self.F, self.A, self.BHI, self.BLO, self.ZU, self.LO, self.HI,
                                self.FEAS, self.L, self.y)
        """:func:`assemble_all`'s outputs (the arrays above)."""
