"""The MPC-based observer of stuck faults (eqs. 19-21).

The model predicts each output from the state one sample earlier and the input
the actuators were asked for; a stuck fault shows as a persistent error between
that prediction and the measurement.  Over the last ``horizon`` samples the observer finds the
delivered input ``u_obs = u_d + Delta_u`` that explains the measurements best,

    min_{Delta_u}  sum_i || y(i+1) - y_hat(i+1 | x(i), u_d(i) + Delta_u) ||^2_S      (eqs. 19-20)

(the paper's J_obs is the newest sample alone, the default ``horizon = 1``; a longer
window assumes the offset constant over it)
with sigma = 1 (loss of effectiveness ignored, as the paper says) and C = I, and
reads the stuck offset as ``Delta_u_raw = u_obs - u_d`` (eq. 21).  The prediction
is the LQR-MPC's own step model (``xi(i+1) = Phi xi(i) + B_xi w + g``,
``y = xi + S w``), which is affine in the delivered input, so this is a small
linear least-squares problem, solved in closed form on scaled variables with a
tiny Tikhonov term.  Because xi(i) is taken from the measured state (the slip
angles less the steer in force, read kinematically), the steer offset shows at
once in the slip angles and the torque offset in the slip ratios.  A first-order
filter, ``Delta_u_hat <- Delta_u_hat + a (Delta_u_raw - Delta_u_hat)``, keeps
measurement noise out of the command.

State is explicit and immutable: the filtered estimate, the completed
equations of the window, and the sample waiting for its next measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mmftc._jit import njit, use_compiled
from mmftc.control.lqr_mpc import StepModel
from mmftc.control.scaling import Scaling
from mmftc.vehicle.model import S_STEER


STRUCTURES = ("joint", "decoupled")
_KAPPA = slice(4, 8)
"""The slip-ratio rows of the outputs."""
_MOTORS = slice(2, 6)
"""The motors' columns of the offsets."""


@dataclass(frozen=True)
class ObserverConfig:
    horizon: int = 1
    """Samples in the least-squares window; 1 is the paper's J_obs = ||y_hat(k) - y(k)||_S exactly."""
    S: float = 10.0
    """Output weight (S = 10 I8 in Section 4.1), on scaled outputs."""
    filter_gain: float = 0.5
    """a of the first-order filter, in (0, 1]; 1 is no filtering."""
    regularisation: float = 1e-6
    """Tikhonov weight on the scaled estimate (keeps the problem well posed)."""
    structure: str = "joint"
    """How the offsets are solved for: ``"joint"`` (the paper's eqs. 19-20: one least squares over
    all eight outputs and six offsets) or ``"decoupled"``: the motors' offsets from the four
    slip-ratio equations alone (each wheel's spin is where its torque acts), then the steers'
    from every equation with those offsets' effect taken out.  Jointly, a yaw-rate error the steer
    column cannot explain (a steer that changes within the sample: a fault's onset or clearing)
    is pushed onto a left-right torque difference the slip ratios do not show (docs/estimation.md)."""
    slip_disturbance: bool = True
    """Predict with the offset-free tracking's slip-ratio disturbance (``disturbance.py``) in the
    step model, as the LQR-MPCs do.  False: without it, so that a wheel-spin disturbance learned
    near the friction limit, where the model is wrong, is not read as motor offsets once the car is
    back in the linear range (a torque offset and a slip-ratio disturbance are the same term of the
    wheel's spin equation; docs/recognizer.md, "At the limit")."""

    def __post_init__(self) -> None:
        if self.structure not in STRUCTURES:
            raise ValueError(f"ObserverConfig.structure = {self.structure!r} is not allowed: must be one of "
                             f"{', '.join(STRUCTURES)}")
        if not (isinstance(self.horizon, int) and self.horizon >= 1):
            raise ValueError(f"ObserverConfig.horizon = {self.horizon!r} is not allowed: must be an integer >= 1")
        if not (0.0 < self.filter_gain <= 1.0):
            raise ValueError(f"ObserverConfig.filter_gain = {self.filter_gain!r} is not allowed: must be in (0, 1]")
        for n in ("S", "regularisation"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"ObserverConfig.{n} = {v!r} is not allowed: must be > 0")


@dataclass(frozen=True)
class ObserverState:
    delta_hat: np.ndarray
    """The filtered estimate of the stuck offsets, per actuator (SI units)."""
    delta_raw: np.ndarray
    """The last unfiltered estimate (eq. 21)."""
    equations: tuple = ()
    """Completed window equations: (M_scaled, residual_scaled) pairs, newest last."""
    pending: tuple | None = None
    """(xi, step model, command) of the last sample, waiting for the next measurement."""


class StuckFaultObserver:
    """Estimates Delta_u from prediction errors; see the module docstring."""

    def __init__(self, scaling: Scaling, u_max, config: ObserverConfig | None = None, S=S_STEER,
                 compiled: bool | None = None):
        self.config = config or ObserverConfig()
        self.compiled = use_compiled(compiled) and self.config.horizon == 1 and self.config.structure == "joint"
        """The paper's observer (one equation, the joint least squares) in one compiled call
        (:func:`update_one`); the numpy below otherwise, and as the reference."""
        self.scaling = scaling
        self.u_max = np.asarray(u_max, dtype=float)
        self.S = np.asarray(S, dtype=float)
        """The steer map of the model's layout: an absent rear steer has a zero column, so no
        offset is read on it."""
        self._L, self._h = np.empty((6, 6)), np.empty(6)
        """The compiled update's scratch: the normal equations' factor and right-hand side."""
        self._sx = np.asarray(scaling.x_scale)
        self._su = np.asarray(scaling.u_scale)
        self._reg = self.config.regularisation * np.eye(6)
        """The Tikhonov term of the normal equations (copied at each update, which adds to it)."""

    def initial_state(self) -> ObserverState:
        return ObserverState(delta_hat=np.zeros(6), delta_raw=np.zeros(6))

    def update(self, state: ObserverState, x) -> ObserverState:
        """Take the new measurement x(k): complete the pending equation and re-estimate."""
        if state.pending is None:
            return state
        cfg = self.config
        sx, su = self._sx, self._su
        xi, m, u_d = state.pending
        if self.compiled:
            Ms, rs, raw, new = np.empty((8, 6)), np.empty(8), np.empty(6), np.empty(6)
            if update_one(np.asarray(x, dtype=float), xi, m.Phi, m.B_xi, m.g, u_d, self.S, su, sx,
                          float(cfg.regularisation), float(cfg.S), self.u_max, state.delta_hat, float(cfg.filter_gain),
                          Ms, rs, raw, new, self._L, self._h):
                return ObserverState(delta_hat=new, delta_raw=raw, equations=((Ms, rs),), pending=None)
        # y(k) = Phi xi + B_xi w + g + S w,  w = u_d + Delta
        Mw = m.B_xi + self.S
        resid = np.asarray(x, dtype=float) - (m.Phi @ xi + m.g + Mw @ u_d)
        eq = (Mw * su[None, :] / sx[:, None], resid / sx)
        eqs = (state.equations + (eq,))[-cfg.horizon:]
        raw = (self._solve(eqs) * su).clip(-self.u_max, self.u_max)
        new = state.delta_hat + cfg.filter_gain * (raw - state.delta_hat)
        return ObserverState(delta_hat=new, delta_raw=raw, equations=eqs, pending=None)

    def _solve(self, eqs) -> np.ndarray:
        """The scaled offsets that explain the window's equations best (``ObserverConfig.structure``)."""
        cfg = self.config
        if cfg.structure == "joint":
            lhs = self._reg.copy()
            rhs = np.zeros(6)
            for Ms, rs in eqs:
                lhs += cfg.S * Ms.T @ Ms
                rhs += cfg.S * Ms.T @ rs
            return np.linalg.solve(lhs, rhs)
        # decoupled: the motors from the slip ratios, then the steers from all rows less the motors' part
        lt = self._reg[_MOTORS, _MOTORS].copy()
        rt = np.zeros(4)
        for Ms, rs in eqs:
            Mk = Ms[_KAPPA, _MOTORS]
            lt += cfg.S * Mk.T @ Mk
            rt += cfg.S * Mk.T @ rs[_KAPPA]
        dt = np.linalg.solve(lt, rt)
        ls = self._reg[:2, :2].copy()
        rsum = np.zeros(2)
        for Ms, rs in eqs:
            Mst = Ms[:, :2]
            ls += cfg.S * Mst.T @ Mst
            rsum += cfg.S * Mst.T @ (rs - Ms[:, _MOTORS] @ dt)
        return np.concatenate([np.linalg.solve(ls, rsum), dt])

    def _gain(self, Ms: np.ndarray) -> np.ndarray:
        """(6, 8) the linear map from one equation's scaled residual to the scaled offsets, where the
        window holds ``horizon`` equations like it (their sum passes each residual through this)."""
        cfg = self.config
        h = cfg.horizon
        if cfg.structure == "joint":
            return np.linalg.solve(self._reg + cfg.S * h * Ms.T @ Ms, cfg.S * Ms.T)
        Mk = Ms[_KAPPA, _MOTORS]
        Kt = np.zeros((4, 8))
        Kt[:, _KAPPA] = np.linalg.solve(self._reg[_MOTORS, _MOTORS] + cfg.S * h * Mk.T @ Mk, cfg.S * Mk.T)
        Mst = Ms[:, :2]
        Ks = np.linalg.solve(self._reg[:2, :2] + cfg.S * h * Mst.T @ Mst, cfg.S * Mst.T)
        return np.vstack([Ks - h * Ks @ Ms[:, _MOTORS] @ Kt, Kt])

    def offset_noise_std(self, model: StepModel, x_std) -> np.ndarray:
        """(6) the standard deviation of the raw offset estimate (eq. 21, SI) that Gaussian noise of
        standard deviations ``x_std`` (8) on every measured state gives: each equation's residual
        carries the noise of x(k) and, through Phi, of x(k-1); the window's least squares passes it
        on as ``horizon K C K'`` with K the map from one equation's residual to the offsets
        (``joint``: ``lhs^-1 S M'``; equations taken as independent)."""
        cfg = self.config
        sx, su = self._sx, self._su
        Ms = (model.B_xi + self.S) * su[None, :] / sx[:, None]
        Ps = model.Phi / sx[:, None] * sx[None, :]
        n = np.diag((np.asarray(x_std, dtype=float) / sx) ** 2)
        C = n + Ps @ n @ Ps.T
        K = self._gain(Ms)
        cov = cfg.horizon * K @ C @ K.T
        return np.sqrt(np.maximum(np.diag(cov), 0.0)) * su

    def record(self, state: ObserverState, xi, model: StepModel, u_cmd) -> ObserverState:
        """Remember this sample (its xi, step model and the command sent) for the next update."""
        return ObserverState(delta_hat=state.delta_hat, delta_raw=state.delta_raw, equations=state.equations,
                             pending=(np.array(xi, dtype=float), model, np.array(u_cmd, dtype=float)))


@njit(cache=True)
def update_one(x, xi, Phi, Bxi, g, u_d, S, su, sx, reg, weight, u_max, dhat, gain, Ms, rs, raw, new, L, h):
    """:meth:`StuckFaultObserver.update` with one equation and the joint least squares (the paper's
    eqs. 19-21 and the filter), into ``Ms`` (8, 6) and ``rs`` (8), the scaled equation, ``raw`` and
    ``new`` (6), the raw and the filtered offsets: the normal equations ``(reg I + weight Ms'Ms)
    Delta = weight Ms' rs`` solved by their Cholesky factor (the numpy path's LU solve, to
    round-off).  ``L`` (6, 6) and ``h`` (6) are scratch.  False, with nothing solved, where the
    normal matrix is not positive definite (with reg > 0: a NaN or an infinity in the data): the
    numpy path then decides (NaN offsets, the step holds its command).  The factor and its two
    triangular solves are written here again rather than taken from ``chol6`` (``chol6``, ``fwd6``,
    ``bwd6``, the Riccati recursion's): with those, whose fixed bounds numba unrolls, this kernel
    compiled in 0.81 s against 0.44–0.65 s (three fresh processes each), and the first run's compile
    is what the cold start's 15 s is spent on.  Nor from ``fastqp._cholesky_solve``: it takes a
    normal matrix built beforehand (here each entry is summed where the factor needs it) and goes on
    through a NaN pivot, where this one must stop."""
    ny, nu = Ms.shape[0], Ms.shape[1]
    for i in range(ny):
        p = 0.0
        for k in range(ny):
            p += Phi[i, k] * xi[k]
        q = 0.0
        for a in range(nu):
            mw = Bxi[i, a] + S[i, a]
            q += mw * u_d[a]
            Ms[i, a] = mw * su[a] / sx[i]
        rs[i] = (x[i] - ((p + g[i]) + q)) / sx[i]
    for a in range(nu):
        s = 0.0
        for i in range(ny):
            s += weight * Ms[i, a] * rs[i]
        h[a] = s
        for b in range(a + 1):      # the Cholesky factor, row by row, of reg I + weight Ms'Ms
            s = 0.0
            for i in range(ny):
                s += weight * Ms[i, a] * Ms[i, b]
            if a == b:
                s += reg
            for k in range(b):
                s -= L[a, k] * L[b, k]
            if a == b:
                if not s > 0.0:
                    return False
                L[a, a] = math.sqrt(s)
            else:
                L[a, b] = s / L[b, b]
    for a in range(nu):             # L y = h, then L' Delta = y
        s = h[a]
        for k in range(a):
            s -= L[a, k] * h[k]
        h[a] = s / L[a, a]
    for a in range(nu - 1, -1, -1):
        s = h[a]
        for k in range(a + 1, nu):
            s -= L[k, a] * h[k]
        h[a] = s / L[a, a]
    for a in range(nu):
        r = h[a] * su[a]
        if r < -u_max[a]:
            r = -u_max[a]
        elif r > u_max[a]:
            r = u_max[a]
        raw[a] = r
        new[a] = dhat[a] + gain * (r - dhat[a])
    return True
