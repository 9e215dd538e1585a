"""The LQR-MPC's problem, described apart from its solvers.

:class:`ModeQP` is one mode's QP as far as it is fixed once the controller is built: horizon,
scales, weights, limits, effectiveness and the constant blocks of its condensed form.  It is
built once (:meth:`ModeQP.build`), frozen, and read by every solver: ``LQRMPC.solve`` (numpy
and DAQP, the readable reference), ``fastqp.assemble_all`` (the condensed QPs of every mode in
one compiled call) and ``riccati`` / ``activeset`` (the stage structure).  The way acados keeps
``ocp_qp`` apart from ``ocp_qp_solver``.

What changes per sample (the linearised model, the measured state, the reference, this
sample's limits) and per mode stack (the effectiveness, offsets and terminal weights used at
this sample) reaches the compiled kernels as the small named tuples below: :class:`QPShared`
(what every mode and sample shares), :class:`QPSample` and :class:`QPModes`.  numba compiles
them as typed tuples; each kernel unpacks them by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

INF = 1e30
N_GROUPS = 3
"""Slacks per predicted sample (``SOFT_GROUP``: slip angles, slip ratios, beta and gamma)."""
RATE_MIN_SIGMA = 0.05
"""Below this effectiveness the steer-rate bound on what is delivered is not put on the command
(an actuator that delivers almost none of its command is not rate-limited by it)."""
SOFT_GROUP = (2, 2, 0, 0, 1, 1, 1, 1)
"""The slack each predicted state's soft limit shares, per sample: 0 the slip angles, 1 the slip
ratios, 2 beta and gamma (the envelope's body motion)."""


class QPShared(NamedTuple):
    """What every mode's QP shares at every sample (a compiled kernel's input)."""

    x_scale: np.ndarray
    """(8) the state scales (``control/scaling.py``)."""
    u_scale: np.ndarray
    """(6) the input scales."""
    F: np.ndarray
    """(6) the diagonal of the input weight, on scaled u."""
    steer_step: np.ndarray
    """(2) the steers' largest move per period (rate limit times Ts), rad."""
    slack_quadratic: float
    slack_linear: float
    soft: bool
    """Whether the predicted states have soft limits (and the QP slacks)."""
    s_rear: float
    """The steer map's delta_r -> alpha_r entry: 1, or 0 in the front-steer-only layout."""


class QPSample(NamedTuple):
    """One sample's data, the same for every mode (a compiled kernel's input)."""

    Phi: np.ndarray
    """(8, 8) the step model: xi(j+1) = Phi xi(j) + B_xi w(j) + g."""
    B_xi: np.ndarray
    """(8, 6)."""
    g: np.ndarray
    """(8)."""
    xi0: np.ndarray
    """(8) the state the prediction starts from, steer-free coordinates."""
    ref: np.ndarray
    """(rho, 8) the reference R_r at k+1..k+rho."""
    xi_ref: np.ndarray
    """(8) the terminal reference in xi coordinates."""
    steer_now: np.ndarray
    """(2) the steer in force, from which the rate limit counts."""
    umax: np.ndarray
    """(12) the limits on the commands, then on what the actuators deliver, SI."""
    lims: np.ndarray
    """(8) the soft limits on the predicted states, scaled."""


class QPModes(NamedTuple):
    """The modes solved at one sample, stacked (a compiled kernel's input)."""

    sigma: np.ndarray
    """(M, 6) each mode's effectiveness at this sample (its design's, or the estimate's)."""
    delta: np.ndarray
    """(M, 6) each mode's offsets Delta_u (its share of the observer's estimate)."""
    P: np.ndarray
    """(M, 8, 8) each mode's terminal weight (scaled xi)."""
    weights: np.ndarray
    """(M, 8) each mode's tracking weights, the diagonal of Qy (``MPCConfig.weights``)."""


class QPPrediction(NamedTuple):
    """The free response and input maps over the horizon, unscaled (``lqr_mpc.Prediction``):
    x(j+1) = Ew[j] W + e0[j], xi(rho) = Tw W + t0 for the delivered inputs W."""

    Ew: np.ndarray
    """(rho, 8, 6 rho)."""
    e0: np.ndarray
    """(rho, 8)."""
    Tw: np.ndarray
    """(8, 6 rho)."""
    t0: np.ndarray
    """(8)."""


class CondensedQPs(NamedTuple):
    """Every mode's condensed QP, filled by ``fastqp.assemble_all`` (M modes; n = n_u + n_slack
    variables, m rows)."""

    H: np.ndarray
    """(M, n, n)."""
    F: np.ndarray
    """(M, n) the linear terms."""
    A: np.ndarray
    """(M, m, n) the rows."""
    BHI: np.ndarray
    """(M, n + m) the upper bounds (on the variables, then the rows)."""
    BLO: np.ndarray
    """(M, n + m) the lower bounds."""
    ZU: np.ndarray
    """(M, n_u) the unconstrained optimum, scaled inputs."""
    LO: np.ndarray
    """(M, 6) the first step's command bounds, SI."""
    HI: np.ndarray
    """(M, 6)."""
    FEAS: np.ndarray
    """(M) bool: whether the unconstrained optimum satisfies every constraint."""
    L: np.ndarray
    """(n_u, n_u) scratch: a Cholesky factor."""
    y: np.ndarray
    """(n_u) scratch."""


@dataclass(frozen=True, eq=False)
class ModeQP:
    """One mode's LQR-MPC problem, the part fixed when the controller is built (module docstring).
    Its arrays are not to be changed after :meth:`build`."""

    name: str
    horizon: int
    """rho, the prediction (= control) horizon."""
    sigma: np.ndarray
    """(6) the mode's effectiveness, at least ``MPCConfig.min_sigma``."""
    offset_mask: np.ndarray
    """(6) bool: where the mode has a stuck fault, i.e. uses the observer's offset."""
    x_scale: np.ndarray
    u_scale: np.ndarray
    weights: np.ndarray
    """(8) the tracking weights of the mode's design at mu >= 1 (``MPCConfig.weights``)."""
    F: np.ndarray
    """(6) the input weight's diagonal."""
    u_max: np.ndarray
    """(6) the actuators' limits, SI."""
    steer_step: np.ndarray
    """(2) the steers' largest move per period, rad."""
    slack_quadratic: float
    slack_linear: float
    soft: bool
    s_rear: float
    n_u: int
    """6 rho inputs."""
    n_slack: int
    """``N_GROUPS`` rho slacks with soft limits, else 0."""
    input_weight: np.ndarray
    """(n_u, n_u) the input weight over the horizon, kron(I, F)."""
    rate_rows: np.ndarray
    """(2 (rho - 1), n_u + n_slack) the steer-rate rows between steps, on scaled u."""
    slack_map: np.ndarray
    """(8 rho, n_slack) which slack each predicted state's soft limit uses (``SOFT_GROUP``)."""

    @classmethod
    def build(cls, vehicle, Ts: float, sigma, offset_mask, config, scaling, name: str = "lqr-mpc") -> ModeQP:
        """The description of the mode with effectiveness ``sigma`` and stuck faults on
        ``offset_mask`` for ``vehicle`` at sampling time ``Ts`` (``config``: an ``MPCConfig``)."""
        lim = vehicle.limits
        rho = config.horizon
        sx = np.asarray(scaling.x_scale, dtype=float)
        su = np.asarray(scaling.u_scale, dtype=float)
        sig = np.maximum(np.asarray(sigma, dtype=float), config.min_sigma)
        n_u = 6 * rho
        n_slack = N_GROUPS * rho if config.soft_constraints else 0
        n = n_u + n_slack
        R_ = np.zeros((2 * (rho - 1), n))
        for j in range(1, rho):
            for a in (0, 1):
                R_[2 * (j - 1) + a, 6 * j + a] = su[a]
                R_[2 * (j - 1) + a, 6 * (j - 1) + a] = -su[a]
        S_ = np.zeros((rho, 8, N_GROUPS * rho))
        for j in range(rho):
            for i, grp in enumerate(SOFT_GROUP):
                S_[j, i, N_GROUPS * j + grp] = 1.0
        Fd = np.ascontiguousarray(np.diag(config.Fm))
        return cls(name=name, horizon=rho, sigma=sig, offset_mask=np.asarray(offset_mask, dtype=bool),
                   x_scale=sx, u_scale=su, weights=config.weights(sig, lim.rear_steer), F=Fd,
                   u_max=np.asarray(lim.u_max, dtype=float),
                   steer_step=np.asarray(lim.rate_max[:2], dtype=float) * Ts,
                   slack_quadratic=float(config.slack_quadratic), slack_linear=float(config.slack_linear),
                   soft=bool(config.soft_constraints), s_rear=1.0 if lim.rear_steer else 0.0,
                   n_u=n_u, n_slack=n_slack, input_weight=np.kron(np.eye(rho), config.Fm),
                   rate_rows=R_, slack_map=S_.reshape(8 * rho, N_GROUPS * rho))

    @property
    def shared(self) -> QPShared:
        """The part every mode shares, as the compiled kernels take it."""
        return QPShared(self.x_scale, self.u_scale, self.F, self.steer_step, self.slack_quadratic,
                        self.slack_linear, self.soft, self.s_rear)

    def offset(self, delta_hat) -> np.ndarray:
        """The part of the observer's estimate this mode uses."""
        return np.where(self.offset_mask, np.asarray(delta_hat, dtype=float), 0.0)
