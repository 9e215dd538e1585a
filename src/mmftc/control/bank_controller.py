"""The base of every controller built on the fault-tolerant controller set (``bank.py``).

One step, in order (:meth:`BankController._step`)::

    observation -> reference_path (the preview of R_r over the horizon)
                -> observer.update (eqs. 19-21: the pending sample completed)
                -> recognise (hook: lambda, and the recognizer's new memory)
                -> disturbance.update (offset-free tracking, where it is on)
                -> bank.prepare (linearise once; under an actuation delay, the state predicted
                   over the commands in flight)
                -> bank.solve (the QPs of the modes ``select`` names)
                -> combine (hook: the command from the modes' commands and lambda)
                -> supervisor (where the controller has one: the envelope kept, ``supervisor.py``)
                -> observer.record, disturbance.record (this sample, for the next update)

The run state is one immutable :class:`BankControllerState` of nine fields: the observer's
state, the recognizer's memory, the filtered weights, the healthy steers' model, the last
reference, the disturbance estimate, the last good command, the supervisor's share and, under
a delay, the commands sent.  lambda flows as a value from ``recognise`` to ``select`` and
``combine``.  The bank's designs and solver workspaces are caches.

The bank's settings are parameters of every such controller (:data:`BANK_PARAMS`, their
defaults those of :class:`MPCConfig`, :class:`ObserverConfig` and :class:`BankConfig`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from itertools import chain
from typing import Any

import numpy as np

from mmftc.control.bank import QP_METHODS, BankConfig, ControllerBank
from mmftc.control.base import CONTROL_ERRORS, Command, Observation, StatefulController, Status, safe_hold
from mmftc.control.disturbance import DisturbanceState
from mmftc.control.envelope import BETA_LIM_MAX_DEG
from mmftc.control.lqr_mpc import StepModel, applied_commands, in_flight_commands
from mmftc.control.observer import STRUCTURES, ObserverState
from mmftc.control.registry import Param
from mmftc.control.supervisor import SupervisorConfig, held_excess, held_prediction, supervise
from mmftc.faults import MODES, NORMAL_MODE, FaultEstimate
from mmftc.params import ACTUATORS, MAX_DELAY_STEPS, STATE_NAMES, Vehicle

_BANK = BankConfig()
PREVIEWS = ("hold", "yaw", "extrapolate")


def _default(path: str):
    """The default of the BankConfig field at the dotted ``path`` (e.g. ``mpc.envelope.beta_lim_deg``)."""
    v = _BANK
    for part in path.split("."):
        v = getattr(v, part)
    return v


def _setting(name: str, path: str, help: str, *args, **kw) -> Param:
    """The parameter ``name`` that sets the BankConfig field at ``path``, its default that field's:
    each bank setting is spelled here once (:func:`bank_config` applies it by ``BANK_FIELDS``)."""
    BANK_FIELDS[name] = path
    return Param(name, _default(path), help, *args, **kw)


BANK_FIELDS: dict[str, str] = {}
"""The BankConfig field (dotted path) each bank parameter sets."""

BANK_PARAMS: tuple[Param, ...] = (
    _setting("horizon", "mpc.horizon", "prediction horizon rho = xi, samples", int, 1, 100),
    _setting("Q", "mpc.Q", "state tracking weight (scaled states, times I8)", float, 0.0),
    _setting("R", "mpc.R", "output tracking weight (scaled outputs, times I8)", float, 0.0),
    _setting("F", "mpc.F", "input weight (scaled inputs, times I6)", float, 0.0, lo_open=True),
    _setting("stuck_steer_yaw", "mpc.stuck_steer_yaw", "factor on the yaw-rate tracking weight of a design in which a "
          "steer is lost (effectiveness below 0.1: stuck or dead); 1: the paper's weights everywhere", float, 1.0, 1e6),
    _setting("soft_constraints", "mpc.soft_constraints",
             "soft limits on the predicted states (the envelope's; off: none)", bool),
    _setting("envelope", "mpc.envelope.enabled",
             "keep the stable handling envelope in every LQR-MPC: |beta|, |gamma| <= mu g / v, "
             "the slips at the tyre's peak at mu (soft; false: the stable slip ranges only; docs/safety.md)", bool),
    _setting("beta_lim_deg", "mpc.envelope.beta_lim_deg", "envelope: |beta| limit, deg", float, 0.0,
             BETA_LIM_MAX_DEG, lo_open=True),
    _setting("yaw_rate_margin", "mpc.envelope.yaw_rate_margin",
             "envelope: |gamma| <= yaw_rate_margin * mu g / v", float, 0.0, 2.0, lo_open=True),
    _setting("alpha_fraction", "mpc.envelope.alpha_fraction",
             "envelope: |alpha| <= this share of the peak slip angle at mu (at most the stable range)",
             float, 0.0, 1.0, lo_open=True),
    _setting("kappa_fraction", "mpc.envelope.kappa_fraction",
             "envelope: |kappa| <= this share of the peak slip ratio at mu", float, 0.0, 1.0, lo_open=True),
    _setting("kappa_margin", "mpc.envelope.kappa_margin",
             "envelope: |kappa| <= this share of the stable slip ratio", float, 0.0, 1.0, lo_open=True),
    _setting("torque_friction", "mpc.envelope.torque_friction",
             "envelope: each wheel's delivered torque at most this share of "
             "what its tyre passes on at the friction (the friction ellipse less the cornering force)", float, 0.0, 2.0,
             lo_open=True),
    _setting("slip_weight_mu_power", "mpc.slip_weight_mu_power", "tracking weights of beta and the slip angles times "
          "min(1, mu)^p (0: the paper's on every road)", float, 0.0, 10.0),
    _setting("sideslip_target_weight", "mpc.sideslip_target_weight", "factor on the sideslip's tracking weight "
             "(its target is the design car's; below 1 on a car that is not the model; 1: the paper's)", float, 0.0,
             1e3),
    _setting("slip_target_weight", "mpc.slip_target_weight", "factor on the slip angles' and slip ratios' tracking "
             "weights (their targets are the design car's; 1: the paper's)", float, 0.0, 1e3),
    _setting("slack_quadratic", "mpc.slack_quadratic", "quadratic weight of the soft-limit slack", float, 0.0,
             lo_open=True),
    _setting("slack_linear", "mpc.slack_linear", "linear weight of the soft-limit slack", float, 0.0, lo_open=True),
    _setting("speed_step", "mpc.speed_step", "speed grid of the Riccati schedule, m/s", float, 0.0, 10.0, lo_open=True),
    _setting("observer_horizon", "observer.horizon", "samples in the stuck-fault observer's window", int, 1, 50),
    _setting("observer_filter_gain", "observer.filter_gain", "first-order filter gain of the offset estimate", float,
             0.0, 1.0, lo_open=True),
    _setting("observer_S", "observer.S", "observer output weight (scaled)", float, 0.0, lo_open=True),
    _setting("observer_structure", "observer.structure", "the observer's least squares: joint (the paper's) or "
             "decoupled (the motors from the slip ratios, then the steers)", str, choices=STRUCTURES),
    _setting("observer_slip_disturbance", "observer.slip_disturbance", "the observer predicts with the offset-free "
             "tracking's slip-ratio disturbance (false: without; docs/recognizer.md, 'At the limit')", bool),
    _setting("loads_from_imu", "loads_from_imu", "linearise the tyres at the loads the measured accelerations imply",
          bool),
    _setting("stiffness", "stiffness", "tyre linearisation: secant F(x)/x or slope at the origin", str,
          choices=("secant", "origin")),
    _setting("qp_method", "qp_method", "QP solve: condensed (dense, O(rho^3)), riccati (stage structure, O(rho)), "
          "or auto (condensed at horizon 1, riccati beyond)", str, choices=QP_METHODS),
    _setting("offset_free", "disturbance.enabled", "estimate a state disturbance and correct the prediction with it "
          "(offset-free tracking when the model is not the car)", bool),
    _setting("disturbance_gain", "disturbance.gain", "gain of the disturbance observer, per sample", float, 0.0, 1.0,
          lo_open=True),
    _setting("disturbance_fault_gate", "disturbance.fault_gate", "least gate of the disturbance observer: 0 holds "
             "the estimate under a believed fault; from 0.5 it keeps learning (from the believed delivery)",
             float, 0.0, 1.0),
    Param("delay_steps", 0, "actuation delay the LQR-MPCs compensate, control periods: the commands in flight "
          "are part of the prediction (built for a scenario: its [actuators] delay_steps unless given)", int,
          0, MAX_DELAY_STEPS),
    Param("steer_delay_steps", -1, "the steers' delay, control periods (-1: delay_steps)", int, -1,
          MAX_DELAY_STEPS),
    Param("motor_delay_steps", -1, "the motors' delay, control periods (-1: delay_steps)", int, -1,
          MAX_DELAY_STEPS),
    Param("preview", "yaw", "the reference over the horizon: 'hold' R_r(k) (the paper's), 'yaw' gamma_r "
          "extrapolated from its last change, 'extrapolate' all of R_r so",
          str, choices=PREVIEWS),
)


def _set(obj, path: str, value):
    """``obj`` (a frozen dataclass) with the field at the dotted ``path`` set to ``value``."""
    head, _, rest = path.partition(".")
    return replace(obj, **{head: _set(getattr(obj, head), rest, value) if rest else value})


def bank_config(**params) -> BankConfig:
    """The :class:`BankConfig` of the bank parameters (:data:`BANK_PARAMS`; any not given: its
    default).  ``delay_steps`` and the per-group ``steer_delay_steps`` / ``motor_delay_steps`` (-1:
    ``delay_steps``) make ``MPCConfig.delay_steps``."""
    cfg = _BANK
    for name, value in params.items():
        if name in BANK_FIELDS:
            cfg = _set(cfg, BANK_FIELDS[name], value)
        elif name not in _DELAY_NAMES:
            raise TypeError(f"bank_config got an unknown parameter {name!r}")
    d = int(params.get("delay_steps", 0))
    s_d, m_d = (int(params.get(f"{g}_delay_steps", -1)) for g in ("steer", "motor"))
    s_d, m_d = (d if x < 0 else x for x in (s_d, m_d))
    return _set(cfg, "mpc.delay_steps", (s_d,) * 2 + (m_d,) * 4)


_DELAY_NAMES = frozenset({"delay_steps", "steer_delay_steps", "motor_delay_steps"})


_BANK_NAMES = frozenset(p.name for p in BANK_PARAMS) - {"preview"}


_ESTIMATE_COLUMNS = tuple(f"est_{c}_{a}" for a in ACTUATORS for c in ("kind", "sigma", "delta", "stuck", "conf"))
"""The record's columns of a fault estimate: per actuator, its kind, sigma, delta, stuck, confidence."""
_DHAT_COLUMNS = tuple(f"dhat_{a}" for a in ACTUATORS)
_TORQUE_ROWS = np.eye(6)[2:]
"""The supervisor's rows of the four wheel torques in a command."""
_DIST_COLUMNS = tuple(f"dist_{n}" for n in STATE_NAMES)
_DIST_Y_COLUMNS = _DIST_COLUMNS + ("dist_y_alpha_f", "dist_y_alpha_r")
"""The disturbance estimate's columns, then its output disturbance on the slip angles."""


def estimate_info(est: FaultEstimate) -> dict[str, float]:
    """The record's columns of a fault estimate, per actuator: est_kind_* (an index into
    ``faults.ESTIMATE_KINDS``), est_sigma_*, est_delta_*, est_stuck_*, est_conf_*."""
    per_actuator = zip(est.kind, est.sigma, est.delta, est.stuck, est.confidence)
    return dict(zip(_ESTIMATE_COLUMNS, map(float, chain.from_iterable(per_actuator))))


@dataclass(frozen=True)
class BankControllerState:
    observer: ObserverState | None
    """The stuck-fault observer's state (None where the controller runs no observer)."""
    recognizer: Any = None
    """The recognizer's memory (None where there is no recognizer, or it has none)."""
    weights: np.ndarray | None = None
    """The filtered mode weights lambda (None before the first sample, or without a blend)."""
    steer_prev: np.ndarray | None = None
    """What healthy steer actuators would deliver now: a model of them, rate- and angle-limited,
    driven by the commands (:meth:`BankController.deliverable`); None before the first sample."""
    ref_prev: np.ndarray | None = None
    """The previous sample's reference R_r(k-1) (for the ``preview``); None before."""
    disturbance: DisturbanceState | None = None
    """The offset-free state disturbance estimate (None where ``offset_free`` is off)."""
    u_last: np.ndarray | None = None
    """The last good command, held when an observation cannot be used (None before the first)."""
    theta: float = 1.0
    """The supervisor's last share of the controller's own command (1 without a supervisor)."""
    sent: tuple | None = None
    """Under an actuation delay D (``MPCConfig.delay_steps``): the last D + 1 commands sent, oldest
    first (the ones in flight and the one applied over the last period); None without a delay, or
    before the first sample."""
    accel_prev: tuple[float, float] | None = None
    """The measured accelerations (ax, ay) of the previous sample, the operating point the step
    model of this sample's residuals was linearised at (``trust``); None before the first."""


COMPENSATION_SHARE = Param("compensation_share", 1.0, "share of the fault compensation that goes out: "
                           "u_nominal + s (u - u_nominal) (1: all of it; 0: the normal design's command)",
                           float, 0.0, 1.0)
"""The parameter of the controllers that take :attr:`BankController.compensation_share`."""


def check_compensation_share(value) -> float:
    """``value`` as a compensation share, or a ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
        raise ValueError(f"compensation_share = {value!r} is not allowed: must be a number in [0, 1]")
    return float(value)


class BankController(StatefulController):
    """Shared step of the controllers that use the bank (see the module docstring)."""

    PARAMS = BANK_PARAMS
    uses_observer = True
    supervisor = SupervisorConfig(enabled=False)
    """The simplex supervisor (``supervisor.py``); off for the controllers it would compare against
    (the nominal law is the single MPC's), on for the MMFTCS family."""
    compensation_share = 1.0
    """The share s of the fault compensation that goes out: u_nominal + s (u - u_nominal), u_nominal
    the normal design's command on the same sample (:meth:`_share_of`; 1: the command as it is;
    ``fault-oracle``'s parameter of that name sets it)."""

    def __init__(self, vehicle: Vehicle, Ts: float, *, name: str | None = None, config: BankConfig | None = None,
                 modes=None, preview: str = "yaw", **params):
        if preview not in PREVIEWS:
            raise ValueError(f"preview = {preview!r} is not allowed: must be one of {', '.join(PREVIEWS)}")
        self.preview = preview
        bank_params = {k: v for k, v in params.items() if k in _BANK_NAMES}
        unknown = set(params) - _BANK_NAMES
        if unknown:
            raise TypeError(f"{type(self).__name__} got unknown parameters {sorted(unknown)}")
        if config is not None and bank_params:
            raise TypeError("give either config or bank parameters, not both")
        self.vehicle = vehicle
        self.Ts = Ts
        if name is not None:
            self.name = name
        self.bank = ControllerBank(vehicle, Ts, config if config is not None else bank_config(**bank_params), modes)
        self._lim = (np.asarray(vehicle.limits.u_max, dtype=float), np.asarray(vehicle.limits.rate_max[:2]) * Ts)
        self._steer_lim = tuple((float(self._lim[0][i]), float(self._lim[1][i])) for i in (0, 1))
        """Per steer (front, rear): its angle limit and its rate limit per sample, as floats."""
        self._umax_list = self._lim[0].tolist()
        """The actuators' magnitude limits as floats (``deliverable``)."""
        self._x_scale = np.asarray(self.bank.scaling.x_scale, dtype=float)
        self._s_rear = float(self.bank.S[3, 1])
        mpc = self.bank.config.mpc
        self._delays = mpc.delay_steps
        self._D = mpc.delay
        """The longest actuation delay compensated (0: none, the step is the paper's)."""
        self._preview_steps = np.arange(1.0 + self._D, mpc.horizon + 1.0 + self._D)[:, None]
        """j = 1..rho as a column, shifted by the delay: the reference preview's steps (:meth:`reference_path`;
        under a delay D the QP's sample j is k + D + j)."""
        self.reset()

    @property
    def delay_steps(self):
        """The actuation delay this controller compensates, control periods: one number, or the six
        actuators' where they differ."""
        d = self._delays
        return d[0] if len(set(d)) == 1 else d

    def _history(self, state: BankControllerState, obs: Observation) -> tuple:
        """The last D + 1 commands sent, oldest first; before the first sample, the observation's
        ``u_prev`` (what the controller is told was sent last) in every place."""
        if state.sent is not None:
            return state.sent
        u = np.asarray(obs.u_prev, dtype=float)
        return tuple(u for _ in range(self._D + 1))

    def applied_prev(self, state: BankControllerState, obs: Observation) -> np.ndarray:
        """The command each actuator applied over the last period: ``obs.u_prev`` without a delay,
        the one sent d_a periods before it under one (``lqr_mpc.applied_commands``)."""
        if not self._D:
            return np.asarray(obs.u_prev, dtype=float)
        return applied_commands(self._history(state, obs), self._delays)

    def initial_state(self) -> BankControllerState:
        dist = self.bank.disturbance.initial_state() if self.bank.config.disturbance.enabled else None
        return BankControllerState(observer=self.bank.observer.initial_state() if self.uses_observer else None,
                                   disturbance=dist)

    def healthy_belief(self, obs: Observation, rec) -> float:
        """How much this controller believes its actuators healthy now, in [0, 1]: the gate of the
        disturbance observer (a fault believed is compensated by its mode, not learned as a
        disturbance).  Default 1: a controller that knows no faults learns everything."""
        return 1.0

    def believed_delivery(self, obs: Observation, rec, dhat):
        """(sigma, Delta) per actuator: what this controller believes its actuators deliver of a
        command (w = sigma u + Delta), for the disturbance observer's innovation; None: the command
        itself (a controller that knows no faults)."""
        return None

    def reset(self) -> None:
        self.bank.reset()
        super().reset()

    def deliverable(self, state: BankControllerState, u_prev) -> np.ndarray:
        """What healthy actuators would have delivered of the previous command: its steers rate
        limited from what healthy steers would have delivered before (``state.steer_prev``, a model
        of them driven by the commands, not the measured steer: a steer stuck where it is must not
        make the model's steer stay there too), every entry to its magnitude limit."""
        u = np.asarray(u_prev, dtype=float).tolist()
        prev = u if state.steer_prev is None else state.steer_prev.tolist()
        out = [min(max(x, -m), m) for x, m in zip(u, self._umax_list)]
        for i, (angle, step) in enumerate(self._steer_lim):
            # the steer rate, then the angle (ActuatorLimits.saturate, in floats)
            p = prev[i]
            x = min(max(u[i], p - step), p + step)
            out[i] = min(max(x, -angle), angle)
        return np.array(out)

    def reference_path(self, state: BankControllerState, obs: Observation):
        """The reference at k+1..k+rho, (rho, 8), that the LQR-MPCs track (``preview``), and the new
        state; None: ``obs.ref`` held over the horizon (the paper's).  Causal: only the reference now
        and one sample back.

        'yaw': gamma_r(k+j) = gamma_r(k) + j (gamma_r(k) - gamma_r(k-1)), the other references
        held; 'extrapolate': every entry of R_r so (docs/controllers.md compares them)."""
        if self.preview == "hold":
            return state, None
        r = np.asarray(obs.ref, dtype=float)
        prev = r if state.ref_prev is None else state.ref_prev
        d = r - prev
        if self.preview == "yaw":
            d[0] = 0.0
            d[2:] = 0.0
        new = BankControllerState(observer=state.observer, recognizer=state.recognizer, weights=state.weights,
                                  steer_prev=state.steer_prev, ref_prev=r, disturbance=state.disturbance,
                                  u_last=state.u_last, theta=state.theta, sent=state.sent,
                                  accel_prev=state.accel_prev)
        return new, r[None, :] + self._preview_steps * d[None, :]

    def recognise(self, state: BankControllerState, obs: Observation, ost: ObserverState | None):
        """Hook run after the observer update and before the QPs: the new state and the
        :class:`Recognition` (lambda, and where the recognizer estimates them the magnitudes per
        mode and the fault estimate), or None without a recognizer."""
        return state, None

    def select(self, obs: Observation, rec) -> list[int]:
        raise NotImplementedError

    def magnitudes(self, obs: Observation, rec, modes):
        """(sigma, Delta_u), arrays (len(modes), 6) in the order of ``modes``, to design and solve
        for at this sample (None: the modes' own, with the observer's offsets): the recognizer's
        estimate where it makes one."""
        if rec is None or rec.magnitudes is None:
            return None
        sig, dl = rec.magnitudes
        if list(modes) == list(MODES):
            return sig, dl
        rows = [MODES.index(m) for m in modes]
        return sig[rows], dl[rows]

    def combine(self, obs: Observation, results, rec) -> tuple[np.ndarray, int, dict]:
        """Default: the one selected controller's command."""
        (mode, r), = results.items()
        return r.u, r.status, {"mode_used": float(mode), "slack": r.slack, "qp_iterations": float(r.iterations)}

    def hold(self, obs: Observation) -> Command:
        """An observation the controller cannot use (not ``valid``, or the law failed on it): the
        last good command, held; the state is left as it was except that the observer (its pending
        sample) and the reference preview forget their last sample (the next one is not one period
        after it), so the next good sample is used as after a start."""
        state = self._state
        if state.observer is not None and state.observer.pending is not None:
            state = replace(state, observer=replace(state.observer, pending=None))
        if state.disturbance is not None and state.disturbance.pending is not None:
            state = replace(state, disturbance=replace(state.disturbance, pending=None))
        if state.ref_prev is not None:       # nor is the reference's last sample one period back
            state = replace(state, ref_prev=None)
        u = safe_hold(state.u_last, obs)
        if self._D:          # the held command is sent like any other
            state = replace(state, sent=self._history(state, obs)[1:] + (np.array(u, dtype=float),))
        self._state = state
        return Command(u=u, status=Status.INVALID_INPUT)

    def usable(self, obs: Observation) -> bool:
        """Whether this controller can use the observation (``obs.valid``; a controller that
        reads the truth signals also checks them)."""
        return obs.valid

    def step(self, obs: Observation) -> Command:
        if not self.usable(obs):
            return self.hold(obs)
        try:
            u, status, info, new_state = self._step(obs)
        except CONTROL_ERRORS:
            u = None
        if u is None or not np.isfinite(u).all():
            self.bank.reset()          # drop the solver workspaces the failed step touched (caches)
            return self.hold(obs)
        self._state = new_state
        return Command(u=u, status=status, info=info)

    def _supervise(self, ctx, obs: Observation, rec, dhat, u, info: dict, belief) -> np.ndarray:
        """The supervisor's command for ``u`` (``supervisor.supervise``), its decision in ``info``:
        supervisor_active (1 where the command was replaced), supervisor_theta (the share of the
        controller's own command in what went out), supervisor_fallback, supervisor_excess (the
        prediction's relative excess over the envelope, <= 0 inside).  ``belief``: this sample's
        ``believed_delivery``."""
        sig, dl = (np.ones(6), np.zeros(6)) if belief is None else (np.asarray(belief[0], dtype=float),
                                                                     np.asarray(belief[1], dtype=float))
        m = ctx.model
        rho = self.bank.config.mpc.horizon
        sx = self._x_scale
        rec_s = self.supervisor.recovery_s
        theta_max = 1.0 if rec_s <= 0.0 else min(1.0, self._state.theta + self.Ts / rec_s)
        if (self.bank._compiled and theta_max >= 1.0 and not self.supervisor.healthy_check
                and ctx.umax is not None):
            # the usual sample: the command keeps the envelope, in one compiled check
            e = held_excess(m.Phi, m.B_xi, m.g, ctx.xi0, self._s_rear, sig, dl, rho, np.asarray(u, dtype=float),
                            ctx.lims * sx, self._supervisor_torques(obs, ctx))
            if e <= self.supervisor.tolerance:
                self._theta_next = 1.0
                info["supervisor_active"] = 0.0
                info["supervisor_theta"] = 1.0
                info["supervisor_fallback"] = 0.0
                info["supervisor_excess"] = float(e)
                return self._torque_step(u, obs, ctx, info)
        a1, M1 = held_prediction(m.Phi, m.B_xi, m.g, ctx.xi0, self.bank.S, sig, dl, rho)
        lims = np.tile(ctx.lims * sx, rho)
        rows_a, rows_M, rows_l = [a1.reshape(-1)], [M1.reshape(-1, 6)], [lims]
        if self.supervisor.healthy_check:
            a0, M0 = held_prediction(m.Phi, m.B_xi, m.g, ctx.xi0, self.bank.S, np.ones(6), np.zeros(6), rho)
            rows_a.append(a0.reshape(-1))
            rows_M.append(M0.reshape(-1, 6))
            rows_l.append(lims)
        if ctx.umax is not None:             # the wheel torques as commanded, within the tyres' grip
            rows_a.append(np.zeros(4))
            rows_M.append(_TORQUE_ROWS)
            rows_l.append(self._supervisor_torques(obs, ctx))
        a, M, lims = np.concatenate(rows_a), np.concatenate(rows_M), np.concatenate(rows_l)

        d = supervise(u, lambda: self._nominal(ctx, dhat), a, M, lims, self.supervisor, theta_max)
        self._theta_next = d.theta
        info["supervisor_active"] = 1.0 if d.active else 0.0
        info["supervisor_theta"] = d.theta
        info["supervisor_fallback"] = 1.0 if d.fallback else 0.0
        info["supervisor_excess"] = d.excess
        return self._torque_step(d.u, obs, ctx, info)

    def _nominal(self, ctx, dhat) -> np.ndarray:
        """The normal design's command on this sample: the bank's normal mode solved for healthy
        actuators (the supervisor's safety law, and what ``compensation_share`` is counted from)."""
        r = self.bank.solve(ctx, [NORMAL_MODE], dhat, (np.ones((1, 6)), np.zeros((1, 6))))
        return r[NORMAL_MODE].u

    def _share_of(self, ctx, dhat, u) -> np.ndarray:
        """``compensation_share`` s of the way from :meth:`_nominal` to ``u``."""
        un = np.asarray(self._nominal(ctx, dhat), dtype=float)
        return un + self.compensation_share * (np.asarray(u, dtype=float) - un)

    def _supervisor_torques(self, obs: Observation, ctx) -> np.ndarray:
        """(4) the wheel torques the supervisor lets a command have: ``SupervisorConfig.torque_share``
        of what each tyre passes on at the measured accelerations and the wheels' friction."""
        return self.bank.tyre_torques(obs.ax, obs.ay, ctx.mu4, float(self.supervisor.torque_share))

    def _torque_step(self, u, obs: Observation, ctx, info: dict) -> np.ndarray:
        """The supervisor's last stage: a wheel torque moves by at most ``torque_step`` x what its
        tyre passes on within a sample (a reversal beyond the grip spins the wheel before the
        prediction sees it), divided by 1 + D under an actuation delay of D periods;
        ``supervisor_torque_step_limited`` in ``info``."""
        # under an actuation delay of D periods a wheel's slip answers a torque step D periods later
        # than the prediction made for it: the same change spread over D + 1 samples
        step = self.supervisor.torque_step / (1 + self._D)
        limited = False
        if step > 0.0 and ctx.umax is not None:
            grip = ctx.umax[8:12].tolist()
            prev = np.asarray(obs.u_prev, dtype=float)[2:6].tolist()
            now = np.asarray(u, dtype=float)[2:6].tolist()
            out = None
            for i in range(4):
                room = step * grip[i]
                p, t = prev[i], now[i]
                c = min(max(t, p - room), p + room)
                if c != t:
                    if out is None:
                        out = np.array(u, dtype=float)
                    out[2 + i] = c
            if out is not None:
                u, limited = out, True
        info["supervisor_torque_step_limited"] = 1.0 if limited else 0.0
        return u

    def _observer_model(self, model: StepModel, dst: DisturbanceState | None) -> StepModel:
        """The step model the observer predicts with: the LQR-MPCs' (with the disturbance estimate),
        or without its slip-ratio entries (``ObserverConfig.slip_disturbance`` false)."""
        if dst is None or self.bank.config.observer.slip_disturbance:
            return model
        g = np.array(model.g, dtype=float)
        g[4:8] -= dst.d[4:8]
        return StepModel(Phi=model.Phi, B_xi=model.B_xi, g=g, v=model.v)

    def _step(self, obs: Observation):
        """The step of the module docstring; returns the command, its status, the info and the new
        state, its ``u_last`` the command (set by :meth:`step` only when the command is finite).

        The hot path builds each new state with the constructor from the old one's fields, not
        ``dataclasses.replace`` (the same value, without replace's introspection per call)."""
        state, path = self.reference_path(self._state, obs)
        ost = state.observer
        if ost is not None:
            ost = self.bank.observer.update(ost, obs.x)
        dhat = ost.delta_hat if ost is not None else np.zeros(6)
        state, rec = self.recognise(state, obs, ost)
        dst = state.disturbance
        needs_belief = dst is not None or self._D or self.supervisor.enabled
        belief = self.believed_delivery(obs, rec, dhat) if needs_belief else None
        if dst is not None:
            dst = self.bank.disturbance.update(dst, obs.x, self.healthy_belief(obs, rec), belief)
        sent = in_flight = None
        if self._D:
            sent = self._history(state, obs)
            in_flight = in_flight_commands(sent, self._delays)
        ctx = self.bank.prepare(obs, path, disturbance=None if dst is None else (dst.d, dst.y),
                                in_flight=in_flight, belief=belief)
        modes = self.select(obs, rec)
        results = self.bank.solve(ctx, modes, dhat, self.magnitudes(obs, rec, modes))
        u, status, info = self.combine(obs, results, rec)
        if self.compensation_share != 1.0:
            u = self._share_of(ctx, dhat, u)
        if self.supervisor.enabled:
            u = self._supervise(ctx, obs, rec, dhat, u, info, belief)
        est = getattr(rec, "estimate", None)
        if est is not None:
            info.update(estimate_info(est))
        # what the actuators apply over the coming period: this command, or under a delay one in flight
        u_in = u if sent is None else applied_commands(sent, self._delays, u)
        if ost is not None:
            ost = self.bank.observer.record(ost, ctx.xi_measured, self._observer_model(ctx.model, dst), u_in)
            info.update(zip(_DHAT_COLUMNS, np.asarray(dhat, dtype=float).tolist()))
        if dst is not None:
            dst = self.bank.disturbance.record(dst, ctx.xi_measured, ctx.model, u_in)
            info.update(zip(_DIST_Y_COLUMNS, dst.d.tolist() + dst.y[2:4].tolist()))
        new = BankControllerState(observer=ost, recognizer=state.recognizer, weights=state.weights,
                                  steer_prev=state.steer_prev, ref_prev=state.ref_prev, disturbance=dst,
                                  u_last=np.array(u, dtype=float),
                                  theta=self._theta_next if self.supervisor.enabled else 1.0,
                                  sent=None if sent is None else sent[1:] + (np.array(u, dtype=float),),
                                  accel_prev=(float(obs.ax), float(obs.ay)))
        return u, status, info, new
