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

    J = sum_{j=1..rho} ||x(j) - R_r(j)||^2_{Q + R}  +  sum_{j=0..rho-1} ||u(j)||^2_F
        + (xi(rho) - xi_r(rho))' P (xi(rho) - xi_r(rho))

R_r(j) is the reference predicted for sample k+j (the paper holds R_r(k) over the horizon;
``BankController``'s ``preview`` parameter chooses, docs/controllers.md).

The terminal weight P is the discrete Riccati solution of the mode (eq. 25) for the
stage cost above, with ``B_xi sigma``: the infinite-horizon LQR cost-to-go, so an
unconstrained LQR-MPC of any horizon gives the LQR law exactly (tested).  The
paper's R (8 x 8) weighs the output y = C x, so the Riccati input weight is F
(6 x 6) and its state weight Q + C'RC; eq. (25)'s "R" can only be F dimensionally.

The model's two redundant slip-angle directions (docs/model.md) are invariants no
input can move, so the Riccati equation is solved on the 6-dimensional subspace
where they vanish (every plant state lies on it) and P is zero across them.

Constraints: hard limits on the commands (steer angle and rate, motor torque,
also on what the faulty actuator then delivers); soft limits, with slack, on every
predicted state: the stable handling envelope of ``envelope.py`` (|beta| <= beta_lim,
|gamma| <= mu g / v, the slip angles and slip ratios within their limits at the road's
friction), so the QP is never infeasible.  Three slacks per predicted sample: one for the
slip angles, one for the slip ratios, one for beta and gamma.  The QP is
solved with DAQP; a failed solve falls back to the unconstrained optimum (the LQR
law) clipped to the hard limits, and is reported in the status.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import daqp
import numpy as np
from scipy.linalg import null_space, solve_discrete_are

from mmftc.control.base import Status
from mmftc.control.envelope import EnvelopeConfig
from mmftc.control.fastqp import RATE_MIN_SIGMA
from mmftc.control.problem import INF, SOFT_GROUP, ModeQP  # noqa: F401 - SOFT_GROUP re-exported
from mmftc.control.scaling import Scaling
from mmftc.params import MAX_DELAY_STEPS, Vehicle
from mmftc.vehicle.model import S_STEER, ModelParams, linearise_discretise, steer_map

STATUS_OK, STATUS_FALLBACK = Status.OK, Status.FALLBACK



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
    """Keep the predicted state inside its limits (soft): the envelope's, or with ``envelope``
    disabled the stable ranges of |kappa| and |alpha|."""
    envelope: EnvelopeConfig = field(default_factory=EnvelopeConfig)
    """The stable handling envelope the soft limits keep (``envelope.py``)."""
    speed_step: float = 0.5
    """Speed grid of the Riccati schedule, m/s: terminal costs are solved once per mode and grid speed."""
    stuck_steer_yaw: float = 5.0
    """Factor on the yaw-rate entry of the tracking weights (Q and R) of a design in which a steer
    the car has delivers less than ``stuck_steer_sigma`` of its command (stuck at a value, or
    dead): with one steer lost, following the reference slip angles of that axle and the
    sideslip with equal weight costs the yaw rate the driver asked for, and the rear steer and
    the wheel torques can give most of it back at more sideslip (docs/estimation.md, "A design
    for a lost steer").  1: the paper's weights for every design.  Table 2's typical modes keep
    theirs (none has a steer below 0.5)."""
    stuck_steer_sigma: float = 0.1
    """Effectiveness of a steer below which a design counts it as lost (``stuck_steer_yaw``)."""
    slip_weight_mu_power: float = 2.0
    """The tracking weights of beta, alpha_f and alpha_r times min(1, mu)^p at road friction mu (the
    told one).  The reference's sideslip and slip angles are those of a steady turn; in mmftc's tyre
    a given force takes 1/mu times the slip angle, so on a slippery road they are large, and
    following them in a transient with the paper's weights rotates the car past the yaw rate asked
    for (docs/safety.md, "The slip targets on a slippery road").  0: the paper's weights on every
    road; at mu = 1 the paper's weights either way."""
    sideslip_target_weight: float = 1.0
    """Factor on the tracking weight of the sideslip beta (after ``slip_weight_mu_power``).  The
    reference's beta_r is the design car's steady-state sideslip; on a car that is not the model
    (a foreign plant, another preset) it is not consistent with the yaw rate asked for, and
    following both shares the error out (docs/controllers.md, "A plant that is not the model").
    1: the paper's weights."""
    slip_target_weight: float = 1.0
    """The same factor on the slip angles alpha_f, alpha_r and the slip ratios kappa (their targets
    are the design car's too).  1: the paper's weights."""
    delay_steps: tuple[int, ...] = (0, 0, 0, 0, 0, 0)
    """The actuation delay each actuator's command meets, control periods (``[actuators]
    delay_steps`` of a scenario; docs/controllers.md, "Actuation delay").  The commands already
    sent but not yet delivered are part of the prediction: the state is predicted over the
    delay with them (:func:`predict_over_delay`), and the QP starts there.  All zero: the paper's
    problem, unchanged."""
    min_sigma: float = 1e-6
    """Smallest sigma used in a design (a zero-effectiveness actuator is designed as nearly zero).
    Small enough that the QP gains nothing from commanding a dead actuator: at 1e-3, with the input
    weight small against the tracking weights, it drove a stuck front steer's command to -30 deg for
    the 0.1 % of effect it believed left, and the command pinned at its limit then read as an offset
    of 30 deg (docs/estimation.md)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon, int) and 1 <= self.horizon <= 100):
            raise ValueError(f"MPCConfig.horizon = {self.horizon!r} is not allowed: must be an integer in 1..100")
        _diag(self.Q, 8, "Q")
        _diag(self.R, 8, "R")
        f = _diag(self.F, 6, "F")
        if np.any(f <= 0):
            raise ValueError(f"MPCConfig.F = {self.F!r} is not allowed: must be > 0")
        if not (math.isfinite(self.stuck_steer_yaw) and self.stuck_steer_yaw >= 1.0):
            raise ValueError(f"MPCConfig.stuck_steer_yaw = {self.stuck_steer_yaw!r} is not allowed: must be >= 1 "
                             "(1: the paper's weights for every design)")
        if not isinstance(self.envelope, EnvelopeConfig):
            raise ValueError(f"MPCConfig.envelope = {self.envelope!r} is not allowed: must be an EnvelopeConfig")
        if not (0.0 <= self.stuck_steer_sigma <= 1.0):
            raise ValueError(f"MPCConfig.stuck_steer_sigma = {self.stuck_steer_sigma!r} is not allowed: "
                             "must be in [0, 1]")
        if not (math.isfinite(self.slip_weight_mu_power) and 0.0 <= self.slip_weight_mu_power <= 10.0):
            raise ValueError(f"MPCConfig.slip_weight_mu_power = {self.slip_weight_mu_power!r} is not allowed: "
                             "must be in [0, 10]")
        d = self.delay_steps
        if (not isinstance(d, tuple) or len(d) != 6
                or not all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x <= MAX_DELAY_STEPS for x in d)):
            raise ValueError(f"MPCConfig.delay_steps = {d!r} is not allowed: must be 6 integers in "
                             f"0..{MAX_DELAY_STEPS} (control periods, one per actuator)")
        for n in ("sideslip_target_weight", "slip_target_weight"):
            v = getattr(self, n)
            if not (math.isfinite(v) and 0.0 <= v <= 1e3):
                raise ValueError(f"MPCConfig.{n} = {v!r} is not allowed: must be in [0, 1000] (1: the paper's weights)")
        for n in ("slack_quadratic", "slack_linear", "speed_step", "min_sigma"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"MPCConfig.{n} = {v!r} is not allowed: must be > 0")

    @property
    def delay(self) -> int:
        """The longest actuation delay, control periods (the prediction's shift)."""
        return max(self.delay_steps)

    @property
    def Qy(self) -> np.ndarray:
        """The state weight of the tracking cost, Q + C'RC with C = I."""
        return np.diag(_diag(self.Q, 8, "Q") + _diag(self.R, 8, "R"))

    def weights(self, sigma, rear_steer: bool = True, mu: float = 1.0) -> np.ndarray:
        """(8,) the diagonal of the tracking weight ``Qy`` of a design for the effectivenesses
        ``sigma`` (6) at road friction ``mu``: the yaw-rate entry times ``stuck_steer_yaw`` where a
        steer the car has (the rear one only if ``rear_steer``) is below ``stuck_steer_sigma``; the
        sideslip and slip-angle entries times min(1, mu)^``slip_weight_mu_power``."""
        return self.weights_all(np.asarray(sigma, dtype=float)[None, :], rear_steer, mu)[0]

    def weights_all(self, SIG: np.ndarray, rear_steer: bool = True, mu: float = 1.0) -> np.ndarray:
        """(M, 8) :meth:`weights` for each row of ``SIG`` (M, 6) (the one home of the rule)."""
        W = np.repeat(np.diag(self.Qy)[None, :], SIG.shape[0], axis=0)
        steer = SIG[:, :2] if rear_steer else SIG[:, :1]
        lost = steer.min(axis=1) < self.stuck_steer_sigma
        W[lost, 1] *= self.stuck_steer_yaw
        if self.slip_weight_mu_power > 0.0 and mu < 1.0:
            W[:, [0, 2, 3]] *= max(float(mu), 1e-3) ** self.slip_weight_mu_power
        if self.sideslip_target_weight != 1.0:
            W[:, 0] *= self.sideslip_target_weight
        if self.slip_target_weight != 1.0:
            W[:, 2:] *= self.slip_target_weight
        return W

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


def step_model(x, v: float, mp: ModelParams, Ts: float, compiled: bool | None = None) -> StepModel:
    """Linearise the control-oriented model at state x (it is affine in u) and discretise (ZOH):
    ``model.linearise_discretise`` at u = 0 (``compiled``: its ZOH, None the global switch)."""
    Phi, B_xi, g = linearise_discretise(x, np.zeros(6), v, mp, Ts, compiled)
    return StepModel(Phi=Phi, B_xi=B_xi, g=g, v=float(v))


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


def design_lqr(model: StepModel, sigma, scaling: Scaling, mp: ModelParams, cfg: MPCConfig,
               rear_steer: bool = True, mu: float = 1.0) -> LQRDesign:
    """Solve the discrete Riccati equation of one mode (eq. 25) with ``B sigma``, on the tracking
    weights of a design for ``sigma`` at road friction ``mu`` (:meth:`MPCConfig.weights`)."""
    sigma = np.maximum(np.asarray(sigma, dtype=float), cfg.min_sigma)
    sx, su = np.asarray(scaling.x_scale), np.asarray(scaling.u_scale)
    Phi = model.Phi / sx[:, None] * sx[None, :]
    Bxi = model.B_xi / sx[:, None] * (sigma * su)[None, :]
    M = Bxi + (mp.S / sx[:, None]) * (sigma * su)[None, :]
    Qy, F = np.diag(cfg.weights(sigma, rear_steer, mu)), cfg.Fm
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


@dataclass(frozen=True)
class Prediction:
    """The free response and input maps over the horizon, in unscaled units (shared by modes).

    x(j+1) = Ew[j] W + e0[j] and xi(rho) = Tw W + t0, with W = [w(0); ...; w(rho-1)] the
    delivered inputs.
    """

    Ew: np.ndarray
    e0: np.ndarray
    Tw: np.ndarray
    t0: np.ndarray


def in_flight_commands(sent, delays) -> np.ndarray:
    """(D, 6) the commands that reach the actuators over the next D = max(delays) periods, k..k+D-1,
    from ``sent`` (the last D + 1 commands sent, oldest first: u(k-D-1)..u(k-1)).  Actuator a,
    delayed d_a periods, gets u(k+j-d_a) at k+j: sent for j < d_a; for j >= d_a it gets a command
    not made yet (only where the delays differ), taken as u(k-1) held."""
    D = max(delays)
    out = np.empty((D, 6))
    for j in range(D):
        for a, d in enumerate(delays):
            out[j, a] = sent[len(sent) - d + j][a] if j < d else sent[-1][a]
    return out


def applied_commands(sent, delays, u=None) -> np.ndarray:
    """(6) the command each actuator applies over one period: with ``u`` None, the period that
    just ended, k-1..k (u(k-1-d_a) of ``sent``, the last D + 1 commands sent, oldest first); with
    ``u`` the command being sent at k, the period k..k+1 (u(k-d_a), u itself where d_a = 0)."""
    if u is None:
        return np.array([sent[len(sent) - 1 - d][a] for a, d in enumerate(delays)])
    return np.array([u[a] if d == 0 else sent[len(sent) - d][a] for a, d in enumerate(delays)])


def predict_over_delay(model: StepModel, xi0, steer0, commands, sigma=None, delta=None, u_max=None,
                       steer_step=None) -> tuple[np.ndarray, np.ndarray]:
    """The state the QP starts from under an actuation delay: xi (8) at k+D and the steer in force
    (2) then, predicted with the step model from xi(k) = ``xi0`` and the steer in force now
    ``steer0`` over the ``commands`` in flight ((D, 6), :func:`in_flight_commands`).  Each command
    is delivered as ``sigma u + delta`` (the controller's belief; None: as commanded), within
    ``u_max`` and the steers' rate ``steer_step`` per period (None: unlimited), as the actuators
    would.  ``xi(j+1) = Phi xi(j) + B_xi w(j) + g``: the prediction of the QP itself, so that a
    delayed command meets the state it was planned for."""
    xi = np.asarray(xi0, dtype=float).copy()
    steer = np.asarray(steer0, dtype=float)[:2].copy()
    for c in np.asarray(commands, dtype=float):
        w = c if sigma is None else np.asarray(sigma, dtype=float) * c + np.asarray(delta, dtype=float)
        if steer_step is not None:
            w = w.copy()
            w[:2] = np.clip(w[:2], steer - steer_step, steer + steer_step)
        if u_max is not None:
            w = np.clip(w, -u_max, u_max)
        xi = model.Phi @ xi + model.B_xi @ w + model.g
        steer = w[:2].copy()
    return xi, steer


def predict_free(model: StepModel, xi0, rho: int, S=S_STEER) -> Prediction:
    """The free response and the input maps over the horizon; ``S`` the steer map of the model's
    layout (``vehicle.model.steer_map``)."""
    n_u = 6 * rho
    Ew = np.zeros((rho, 8, n_u))
    e0 = np.zeros((rho, 8))
    xiw = np.zeros((8, n_u))
    xi = np.asarray(xi0, dtype=float).copy()
    for j in range(rho):
        xiw = model.Phi @ xiw
        xiw[:, 6 * j:6 * j + 6] += model.B_xi
        xi = model.Phi @ xi + model.g
        Ew[j] = xiw
        Ew[j][:, 6 * j:6 * j + 6] += S
        e0[j] = xi
    return Prediction(Ew=Ew, e0=e0, Tw=xiw, t0=xi)


@dataclass
class _Workspace:
    """Solver memory of one controller (DAQP model); not part of the control law's state."""

    model: daqp.Model | None = None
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
        self.problem = ModeQP.build(self.vehicle, self.Ts, self.sigma, self.offset_mask, self.config,
                                    self.scaling, self.name)
        """The mode's QP, the part fixed when it is built (``control/problem.py``): every solver reads it."""

    def offset(self, delta_hat) -> np.ndarray:
        """The part of the observer's estimate this mode uses."""
        return self.problem.offset(delta_hat)

    def solve(self, model: StepModel, design: LQRDesign, xi0, ref, xi_ref, steer_now, delta_hat,
              prediction: Prediction | None = None, magnitudes=None, lims=None, mu: float = 1.0,
              umax=None) -> MPCResult:
        """One QP.  ``xi0``: the measured state in steer-free coordinates; ``ref``: R_r, one (8)
        for the whole horizon or one per predicted sample k+1..k+rho (rho, 8); ``xi_ref``: the
        last in xi coordinates (the terminal cost's); ``steer_now``: the steer in force (delta_f, delta_r),
        from which the rate limit counts; ``delta_hat``: the observer's offsets.
        ``prediction`` (the same for every mode at one sample) is built if not given.
        ``magnitudes``: (sigma, Delta_u) of the six actuators to use at this sample instead of
        the mode's own sigma and its share of ``delta_hat``.  ``lims``: the soft limits on the
        eight predicted states (SI, ``EnvelopeConfig.limits``); None: the envelope at the tyre set's
        own friction and the model's speed.  ``mu``: the road friction of the tracking weights.
        ``umax``: this sample's limits on the commands and on what is delivered (12, SI: the second six
        the tyres' torque bound); None: the actuators' on both."""
        qp = self.problem
        rho, n_u, n_slack = qp.horizon, qp.n_u, qp.n_slack
        sx, su = qp.x_scale, qp.u_scale
        if magnitudes is None:
            sig, dhat = qp.sigma, qp.offset(delta_hat)
            q = qp.weights if mu >= 1.0 else self.config.weights(sig, self.vehicle.limits.rear_steer, mu)
        else:
            sig = np.maximum(np.asarray(magnitudes[0], dtype=float), self.config.min_sigma)
            dhat = np.asarray(magnitudes[1], dtype=float)
            q = self.config.weights(sig, self.vehicle.limits.rear_steer, mu)
        dbig = np.tile(sig * su, rho)
        pr = prediction if prediction is not None else predict_free(model, xi0, rho,
                                                                    steer_map(self.vehicle.limits.rear_steer))
        # w = dbig * u_scaled + wconst
        wconst = np.tile(dhat, rho)
        ref = np.broadcast_to(np.asarray(ref, dtype=float), (rho, 8))

        # scaled tracking errors e_j = Eu[j] u_s + c[j], terminal error Tu u_s + tc
        Eu = pr.Ew * (dbig / sx[:, None])[None]        # (rho, 8, n_u)
        c = (pr.Ew @ wconst + pr.e0 - ref) / sx
        Tu = pr.Tw * (dbig / sx[:, None])
        tc = (pr.Tw @ wconst + pr.t0 - np.asarray(xi_ref, dtype=float)) / sx
        QE = Eu * q[None, :, None]
        PT = design.P @ Tu
        H = 2.0 * (np.einsum("jkn,jkm->nm", Eu, QE) + Tu.T @ PT + qp.input_weight)
        f = 2.0 * (np.einsum("jkn,jk->n", QE, c) + PT.T @ tc)

        # hard bounds on the scaled commands: command limits, delivered limits, steer rate
        umax, wmax = (qp.u_max, qp.u_max) if umax is None else (np.asarray(umax[:6], dtype=float),
                                                                   np.asarray(umax[6:], dtype=float))
        lo = np.tile(np.maximum(-umax, (-wmax - dhat) / sig), rho)
        hi = np.tile(np.minimum(umax, (wmax - dhat) / sig), rho)
        steer_now = np.asarray(steer_now, dtype=float)[:2]
        rated = sig[:2] >= RATE_MIN_SIGMA
        step = qp.steer_step
        lo[:2] = np.where(rated, np.maximum(lo[:2], (steer_now - step - dhat[:2]) / sig[:2]), lo[:2])
        hi[:2] = np.where(rated, np.minimum(hi[:2], (steer_now + step - dhat[:2]) / sig[:2]), hi[:2])
        hi = np.maximum(hi, lo)                     # an offset beyond the limits: pin to the edge
        usc = np.tile(su, rho)
        lo_s, hi_s = lo / usc, hi / usc

        rate = step / sig[:2]
        blocks, bu, bl = [qp.rate_rows], [np.tile(rate, rho - 1)], [-np.tile(rate, rho - 1)]
        if n_slack:
            if lims is None:
                lims = self.config.envelope.limits(self.vehicle, self.vehicle.tyre.mu, model.v)
            lim_s = np.tile(np.minimum(np.asarray(lims, dtype=float) / sx, INF), rho)
            Xs2 = Eu.reshape(8 * rho, n_u)                      # every predicted state
            x0f = (c + ref / sx).reshape(-1)                    # its scaled value at u = 0
            inf_rows = np.full(8 * rho, INF)
            blocks.append(np.hstack([Xs2, -qp.slack_map]))      # x - s <= lim
            blocks.append(np.hstack([Xs2, qp.slack_map]))       # x + s >= -lim
            bu += [lim_s - x0f, inf_rows]
            bl += [-inf_rows, -lim_s - x0f]
            Hs = np.zeros((n_u + n_slack, n_u + n_slack))
            Hs[:n_u, :n_u] = H
            Hs[n_u:, n_u:] = np.eye(n_slack) * 2.0 * qp.slack_quadratic
            H = Hs
            f = np.concatenate([f, np.full(n_slack, qp.slack_linear)])
        Acon = np.vstack(blocks)
        b_hi = np.concatenate([hi_s, np.full(n_slack, INF), *bu])
        b_lo = np.concatenate([lo_s, np.zeros(n_slack), *bl])

        z, status, iters = self.solve_qp(H, f, Acon, b_hi, b_lo)
        if status != STATUS_OK:
            z_u = np.linalg.solve(H[:n_u, :n_u], -f[:n_u])
            z = np.concatenate([np.clip(z_u, lo_s, hi_s), np.zeros(n_slack)])
        u = z[:6] * su
        slack = float(np.max(z[n_u:])) if n_slack else 0.0
        return MPCResult(u=np.clip(u, lo[:6], hi[:6]), status=status, slack=max(slack, 0.0), iterations=iters)

    def solve_qp(self, H, f, A, bu, bl) -> tuple[np.ndarray, int, int]:
        """The condensed QP min z'Hz/2 + f'z subject to bl <= [z; A z] <= bu (the first len(z) rows
        are bounds on z) by this controller's DAQP workspace, warm from its last working set:
        (z, status, iterations); a failed solve is (zeros, ``STATUS_FALLBACK``, iterations)."""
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
