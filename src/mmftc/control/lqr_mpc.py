"""One LQR-MPC (Section 3.2.2 of the paper): the controller of one typical operating mode.

At each sample the control-oriented model is linearised at the measured state and
discretised exactly over Ts (:func:`step_model`).  The steer commands move the slip
angles at once, so the prediction is written in the coordinates
``xi = x - S w_prev`` (the slip angles less the steer in force), where it is an
ordinary linear system::

    xi(j+1) = Phi xi(j) + B_xi w(j) + g,     x(j+1) = xi(j+1) + S w(j)

with ``w = sigma * u + Delta_u_hat`` the input the mode's actuators deliver (eq. 9:
the mode's sigma enters as ``B sigma``; the stuck offset is the observer's estimate).

Objective (eq. 17, with C = I so y = x), on scaled variables (`control/scaling.py`)::

    J = sum_{j=1..rho} ||x(j) - R_r||^2_{Q + R}  +  sum_{j=0..rho-1} ||u(j)||^2_F
        + (xi(rho) - xi_r)' P (xi(rho) - xi_r)

The terminal weight P is the discrete Riccati solution of the mode (eq. 25) for the
stage cost above, with ``B_xi sigma``: the infinite-horizon LQR cost-to-go, so an
unconstrained LQR-MPC of any horizon gives the LQR law exactly (tested).  The
paper's R (8 x 8) weighs the output y = C x, so the Riccati input weight is F
(6 x 6) and its state weight Q + C'RC; eq. (25)'s "R" can only be F dimensionally.

The model's two redundant slip-angle directions (docs/model.md) are invariants no
input can move, so the Riccati equation is solved on the 6-dimensional subspace
where they vanish (every plant state lies on it) and P is zero across them.

Constraints: hard limits on the commands (steer angle and rate, motor torque,
also on what the faulty actuator then delivers); soft limits, with slack, on the
predicted slip ratios and slip angles, so the QP is never infeasible.  The QP is
solved with DAQP; a failed solve falls back to the unconstrained optimum (the LQR
law) clipped to the hard limits, and is reported in the status.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import daqp
import numpy as np
from scipy.linalg import null_space, solve_discrete_are

from mmftc.control.scaling import Scaling
from mmftc.params import Vehicle
from mmftc.vehicle.model import S_STEER, ModelParams, derivatives, jacobians, zoh_integral

STATUS_OK = 0
STATUS_FALLBACK = 1
STATUS_INVALID_INPUT = 2

_KAPPA = slice(4, 8)
_ALPHA = slice(2, 4)
_INF = 1e30


def _diag(value, n: int, name: str) -> np.ndarray:
    try:
        v = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    except (ValueError, TypeError):
        raise ValueError(f"MPCConfig.{name} = {value!r} is not allowed: must be a number or {n} values") from None
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ValueError(f"MPCConfig.{name} = {value!r} is not allowed: must be {n} finite values >= 0")
    return v


@dataclass(frozen=True)
class MPCConfig:
    """Settings of an LQR-MPC.  Weights are diagonals (a number or one value per entry)."""

    horizon: int = 2
    """Prediction horizon rho (= control horizon xi), steps (Section 4.1: 2)."""
    Q: float | tuple[float, ...] = 1e4
    """State tracking weight, on scaled x (8)."""
    R: float | tuple[float, ...] = 10.0
    """Output tracking weight, on scaled y = C x with C = I (8)."""
    F: float | tuple[float, ...] = 10.0
    """Input weight, on scaled u (6)."""
    slack_quadratic: float = 1e6
    """Quadratic weight of the soft-constraint slack (scaled units)."""
    slack_linear: float = 1e4
    """Linear weight of the slack (makes the soft constraint exact when it can hold)."""
    soft_constraints: bool = True
    """Keep predicted |kappa| and |alpha| inside the stable ranges (soft)."""
    speed_step: float = 0.5
    """Speed grid of the Riccati schedule, m/s: terminal costs are solved once per mode and grid speed."""
    min_sigma: float = 1e-3
    """Smallest sigma used in a design (a zero-effectiveness actuator is designed as nearly zero)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon, int) and 1 <= self.horizon <= 100):
            raise ValueError(f"MPCConfig.horizon = {self.horizon!r} is not allowed: must be an integer in 1..100")
        _diag(self.Q, 8, "Q")
        _diag(self.R, 8, "R")
        f = _diag(self.F, 6, "F")
        if np.any(f <= 0):
            raise ValueError(f"MPCConfig.F = {self.F!r} is not allowed: must be > 0")
        for n in ("slack_quadratic", "slack_linear", "speed_step", "min_sigma"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"MPCConfig.{n} = {v!r} is not allowed: must be > 0")

    @property
    def Qy(self) -> np.ndarray:
        """The state weight of the tracking cost, Q + C'RC with C = I."""
        return np.diag(_diag(self.Q, 8, "Q") + _diag(self.R, 8, "R"))

    @property
    def Fm(self) -> np.ndarray:
        return np.diag(_diag(self.F, 6, "F"))


@dataclass(frozen=True)
class StepModel:
    """The linearised, discretised model at one sample; shared by every mode's controller."""

    Phi: np.ndarray
    """e^{A Ts}."""
    B_xi: np.ndarray
    """Effect of the delivered input w on xi(k+1): Phi S - S + Gamma0 B."""
    g: np.ndarray
    """Affine term Gamma0 c (c = f(x, 0) - A x)."""
    v: float


def step_model(x, v: float, mp: ModelParams, Ts: float) -> StepModel:
    """Linearise the control-oriented model at state x (it is affine in u) and discretise (ZOH)."""
    x = np.asarray(x, dtype=float)
    A, B = jacobians(x, np.zeros(6), v, mp)
    c = derivatives(x, np.zeros(6), v, mp) - A @ x
    Phi, G0 = zoh_integral(A, Ts)
    B_xi = Phi @ S_STEER - S_STEER + G0 @ B
    return StepModel(Phi=Phi, B_xi=B_xi, g=G0 @ c, v=float(v))


def invariant_rows(v: float, mp: ModelParams) -> np.ndarray:
    """The two redundant directions of the model in xi coordinates (rows of a 2 x 8 matrix).

    ``L gamma/v + xi_af - xi_ar`` and ``beta + xi_af + l_f gamma/v`` (both zero for a real
    vehicle, where xi_af = -beta - l_f gamma/v and xi_ar = -beta + l_r gamma/v); no input
    moves them.
    """
    v = max(float(v), mp.v_min)
    return np.array([[0.0, mp.L / v, 1.0, -1.0, 0, 0, 0, 0],
                     [1.0, mp.lf / v, 1.0, 0.0, 0, 0, 0, 0]])


@dataclass(frozen=True)
class LQRDesign:
    """The LQR of one mode at one design point (scaled coordinates)."""

    P: np.ndarray
    """Terminal weight on scaled xi (8 x 8), zero across the invariant directions."""
    K: np.ndarray
    """LQR gain: u_scaled = -K xi_scaled (6 x 8)."""
    P_reduced: np.ndarray
    """The Riccati solution phi on the controllable subspace (6 x 6)."""
    A_cl_reduced: np.ndarray
    """Closed-loop matrix on that subspace."""
    V: np.ndarray
    """Orthonormal basis of the subspace (8 x 6), scaled coordinates."""
    q_reduced: np.ndarray
    r: np.ndarray
    s_reduced: np.ndarray


def design_lqr(model: StepModel, sigma, scaling: Scaling, mp: ModelParams, cfg: MPCConfig) -> LQRDesign:
    """Solve the discrete Riccati equation of one mode (eq. 25) with ``B sigma``."""
    sigma = np.maximum(np.asarray(sigma, dtype=float), cfg.min_sigma)
    sx, su = np.asarray(scaling.x_scale), np.asarray(scaling.u_scale)
    Phi = model.Phi / sx[:, None] * sx[None, :]
    Bxi = model.B_xi / sx[:, None] * (sigma * su)[None, :]
    M = Bxi + (S_STEER / sx[:, None]) * (sigma * su)[None, :]
    Qy, F = cfg.Qy, cfg.Fm
    V = null_space(invariant_rows(model.v, mp) * sx[None, :])
    a = V.T @ Phi @ V
    b = V.T @ Bxi
    q = V.T @ Phi.T @ Qy @ Phi @ V
    r = F + M.T @ Qy @ M
    s = V.T @ Phi.T @ Qy @ M
    q = 0.5 * (q + q.T)
    r = 0.5 * (r + r.T)
    Pr = solve_discrete_are(a, b, q, r, s=s)
    Pr = 0.5 * (Pr + Pr.T)
    Kr = np.linalg.solve(r + b.T @ Pr @ b, b.T @ Pr @ a + s.T)
    return LQRDesign(P=V @ Pr @ V.T, K=Kr @ V.T, P_reduced=Pr, A_cl_reduced=a - b @ Kr, V=V,
                     q_reduced=q, r=r, s_reduced=s)


@dataclass
class _Workspace:
    """Solver memory of one controller (DAQP model); not part of the control law's state."""

    model: object = None
    shape: tuple = ()


@dataclass(frozen=True)
class MPCResult:
    u: np.ndarray
    status: int
    slack: float
    iterations: int


@dataclass
class LQRMPC:
    """The LQR-MPC of one typical operating mode.

    ``sigma`` is the mode's effectiveness per actuator; ``offset_mask`` says on which
    actuators the mode has a stuck fault, i.e. where the observer's estimate is used.
    """

    vehicle: Vehicle
    Ts: float
    sigma: tuple[float, ...]
    offset_mask: tuple[bool, ...] = (False,) * 6
    config: MPCConfig = field(default_factory=MPCConfig)
    scaling: Scaling | None = None
    name: str = "lqr-mpc"

    def __post_init__(self) -> None:
        if self.scaling is None:
            self.scaling = Scaling.for_vehicle(self.vehicle)
        self._ws = _Workspace()
        self._sig = np.maximum(np.asarray(self.sigma, dtype=float), self.config.min_sigma)
        self._mask = np.asarray(self.offset_mask, dtype=bool)

    def offset(self, delta_hat) -> np.ndarray:
        """The part of the observer's estimate this mode uses."""
        return np.where(self._mask, np.asarray(delta_hat, dtype=float), 0.0)

    def solve(self, model: StepModel, design: LQRDesign, xi0, ref, xi_ref, steer_now, delta_hat) -> MPCResult:
        """One QP.  ``xi0``: the measured state in steer-free coordinates; ``ref``: R_r;
        ``xi_ref``: R_r in xi coordinates; ``steer_now``: the steer in force (delta_f, delta_r),
        from which the rate limit counts; ``delta_hat``: the observer's offsets."""
        cfg, lim = self.config, self.vehicle.limits
        rho = cfg.horizon
        sx = np.asarray(self.scaling.x_scale)
        su = np.asarray(self.scaling.u_scale)
        sig = self._sig
        dhat = self.offset(delta_hat)
        d = sig * su                                  # w = d * u_scaled + dhat
        xi0 = np.asarray(xi0, dtype=float)

        # prediction: xi_j = Axi[j] xi0 + sum_i Bw[j][i] w_i + h[j]
        n_u = 6 * rho
        Phi, Bxi, g = model.Phi, model.B_xi, model.g
        pow_ = [np.eye(8)]
        for _ in range(rho):
            pow_.append(Phi @ pow_[-1])
        Ew = np.zeros((rho, 8, n_u))        # x_{j+1} as a function of W (j = 0..rho-1)
        e0 = np.zeros((rho, 8))
        xiw = np.zeros((8, n_u))
        xi = xi0.copy()
        for j in range(rho):
            xiw = Phi @ xiw
            xiw[:, 6 * j:6 * j + 6] += Bxi
            xi = Phi @ xi + g
            Ew[j] = xiw
            Ew[j][:, 6 * j:6 * j + 6] += S_STEER
            e0[j] = xi
        xi_terminal_w, xi_terminal_0 = xiw, xi
        dbig = np.tile(d, rho)
        wconst = np.tile(dhat, rho)

        # scaled tracking errors e_j = Eu[j] u_s + c_j
        Eu = Ew / sx[None, :, None] * dbig[None, None, :]
        c = (np.einsum("jkn,n->jk", Ew, wconst) + e0 - np.asarray(ref)[None, :]) / sx[None, :]
        Tu = xi_terminal_w / sx[:, None] * dbig[None, :]
        tc = (xi_terminal_w @ wconst + xi_terminal_0 - np.asarray(xi_ref)) / sx

        Qy, F, P = cfg.Qy, cfg.Fm, design.P
        H = np.kron(np.eye(rho), F)
        f = np.zeros(n_u)
        for j in range(rho):
            QE = Qy @ Eu[j]
            H += Eu[j].T @ QE
            f += QE.T @ c[j]
        PT = P @ Tu
        H += Tu.T @ PT
        f += PT.T @ tc
        H = 2.0 * H
        f = 2.0 * f

        # hard bounds on the scaled commands: command limits, delivered limits, steer rate
        umax = np.asarray(lim.u_max)
        lo = np.tile(-umax, rho)
        hi = np.tile(umax, rho)
        dl_lo = np.tile((-umax - dhat) / sig, rho)
        dl_hi = np.tile((umax - dhat) / sig, rho)
        lo, hi = np.maximum(lo, dl_lo), np.minimum(hi, dl_hi)
        step = np.asarray(lim.rate_max[:2]) * self.Ts          # delivered steer change per sample
        steer_now = np.asarray(steer_now, dtype=float)[:2]
        lo[:2] = np.maximum(lo[:2], (steer_now - step - dhat[:2]) / sig[:2])
        hi[:2] = np.minimum(hi[:2], (steer_now + step - dhat[:2]) / sig[:2])
        rate = step / sig[:2]                                   # in command units
        hi = np.maximum(hi, lo)                     # an offset beyond the limits: pin to the edge
        lo_s, hi_s = lo / np.tile(su, rho), hi / np.tile(su, rho)

        rows, up, low = [], [], []
        # steer rate between predicted moves
        for j in range(1, rho):
            for a in (0, 1):
                r_ = np.zeros(n_u)
                r_[6 * j + a] = su[a]
                r_[6 * (j - 1) + a] = -su[a]
                rows.append(r_)
                up.append(rate[a])
                low.append(-rate[a])
        n_slack = 2 * rho if cfg.soft_constraints else 0
        n = n_u + n_slack
        A_rows = np.zeros((len(rows), n))
        if rows:
            A_rows[:, :n_u] = np.array(rows)
        blocks = [A_rows]
        bu, bl = list(up), list(low)
        if cfg.soft_constraints:
            st = self.vehicle.stability
            limits = np.r_[st.slip_angle_front, st.slip_angle_rear, np.full(4, st.slip_ratio)] / sx[2:]
            for j in range(rho):
                Xs = Eu[j][2:]                       # scaled alpha_f, alpha_r, kappa x4 of x_{j+1}
                xs0 = c[j][2:] + (np.asarray(ref)[2:] / sx[2:])
                for i in range(6):
                    k_slack = n_u + 2 * j + (0 if i < 2 else 1)
                    row = np.zeros(n)
                    row[:n_u] = Xs[i]
                    r_hi = row.copy()
                    r_hi[k_slack] = -1.0             # x - s <= lim
                    r_lo = row.copy()
                    r_lo[k_slack] = 1.0              # x + s >= -lim
                    blocks.append(np.vstack([r_hi, r_lo]))
                    bu += [limits[i] - xs0[i], _INF]
                    bl += [-_INF, -limits[i] - xs0[i]]
            Hs = np.zeros((n, n))
            Hs[:n_u, :n_u] = H
            Hs[n_u:, n_u:] = np.eye(n_slack) * 2.0 * cfg.slack_quadratic
            H = Hs
            f = np.r_[f, np.full(n_slack, cfg.slack_linear)]
        Acon = np.vstack(blocks) if blocks else np.zeros((0, n))
        b_hi = np.r_[hi_s, np.full(n_slack, _INF), np.asarray(bu, dtype=float)]
        b_lo = np.r_[lo_s, np.zeros(n_slack), np.asarray(bl, dtype=float)]

        z, status, iters = self._qp(H, f, Acon, b_hi, b_lo)
        if status != STATUS_OK:
            z_u = np.linalg.solve(H[:n_u, :n_u], -f[:n_u])
            z = np.r_[np.clip(z_u, lo_s, hi_s), np.zeros(n_slack)]
        u = z[:6] * su
        slack = float(np.max(z[n_u:])) if n_slack else 0.0
        return MPCResult(u=np.clip(u, lo[:6], hi[:6]), status=status, slack=max(slack, 0.0), iterations=iters)

    def _qp(self, H, f, A, bu, bl):
        ws = self._ws
        H = np.ascontiguousarray(H)
        A = np.ascontiguousarray(A)
        try:
            if ws.model is None or ws.shape != A.shape:
                ws.model = daqp.Model()
                ws.model.setup(H, f, A, bu, bl, np.zeros(len(bu), dtype=np.int32))
                ws.shape = A.shape
            else:
                ws.model.update(H=H, f=f, A=A, bupper=bu, blower=bl)
            x, _, flag, info = ws.model.solve()
        except Exception:  # noqa: BLE001 - a solver failure is data, not a crash
            ws.model = None
            return np.zeros(len(f)), STATUS_FALLBACK, 0
        if flag != 1 or not np.all(np.isfinite(x)):
            ws.model = None
            return np.zeros(len(f)), STATUS_FALLBACK, int(info.get("iterations", 0)) if isinstance(info, dict) else 0
        return np.asarray(x, dtype=float), STATUS_OK, int(info.get("iterations", 0))

    def reset(self) -> None:
        self._ws = _Workspace()
