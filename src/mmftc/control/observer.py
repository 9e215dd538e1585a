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

from mmftc.control.lqr_mpc import StepModel
from mmftc.control.scaling import Scaling
from mmftc.vehicle.model import S_STEER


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
    slip_disturbance: bool = True
    """Predict with the offset-free tracking's slip-ratio disturbance (``disturbance.py``) in the
    step model, as the LQR-MPCs do.  False: without it, so that a wheel-spin disturbance learned
    near the friction limit, where the model is wrong, is not read as motor offsets once the car is
    back in the linear range (a torque offset and a slip-ratio disturbance are the same term of the
    wheel's spin equation; docs/recognizer.md, "At the limit")."""

    def __post_init__(self) -> None:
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

    def __init__(self, scaling: Scaling, u_max, config: ObserverConfig | None = None, S=S_STEER):
        self.config = config or ObserverConfig()
        self.scaling = scaling
        self.u_max = np.asarray(u_max, dtype=float)
        self.S = np.asarray(S, dtype=float)
        """The steer map of the model's layout: an absent rear steer has a zero column, so no
        offset is read on it."""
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
        # y(k) = Phi xi + B_xi w + g + S w,  w = u_d + Delta
        Mw = m.B_xi + self.S
        resid = np.asarray(x, dtype=float) - (m.Phi @ xi + m.g + Mw @ u_d)
        eq = (Mw * su[None, :] / sx[:, None], resid / sx)
        eqs = (state.equations + (eq,))[-cfg.horizon:]
        lhs = self._reg.copy()
        rhs = np.zeros(6)
        for Ms, rs in eqs:
            lhs += cfg.S * Ms.T @ Ms
            rhs += cfg.S * Ms.T @ rs
        raw = (np.linalg.solve(lhs, rhs) * su).clip(-self.u_max, self.u_max)
        new = state.delta_hat + cfg.filter_gain * (raw - state.delta_hat)
        return ObserverState(delta_hat=new, delta_raw=raw, equations=eqs, pending=None)

    def offset_noise_std(self, model: StepModel, x_std) -> np.ndarray:
        """(6) the standard deviation of the raw offset estimate (eq. 21, SI) that Gaussian noise of
        standard deviations ``x_std`` (8) on every measured state gives: each equation's residual
        carries the noise of x(k) and, through Phi, of x(k-1); the window's least squares passes it
        on as ``lhs^-1 (S^2 sum M' C M) lhs^-1`` (equations taken as independent)."""
        cfg = self.config
        sx, su = self._sx, self._su
        Ms = (model.B_xi + self.S) * su[None, :] / sx[:, None]
        Ps = model.Phi / sx[:, None] * sx[None, :]
        n = np.diag((np.asarray(x_std, dtype=float) / sx) ** 2)
        C = n + Ps @ n @ Ps.T
        lhs_inv = np.linalg.inv(self._reg + cfg.S * cfg.horizon * Ms.T @ Ms)
        cov = lhs_inv @ (cfg.S ** 2 * cfg.horizon * Ms.T @ C @ Ms) @ lhs_inv
        return np.sqrt(np.maximum(np.diag(cov), 0.0)) * su

    def record(self, state: ObserverState, xi, model: StepModel, u_cmd) -> ObserverState:
        """Remember this sample (its xi, step model and the command sent) for the next update."""
        return ObserverState(delta_hat=state.delta_hat, delta_raw=state.delta_raw, equations=state.equations,
                             pending=(np.array(xi, dtype=float), model, np.array(u_cmd, dtype=float)))
