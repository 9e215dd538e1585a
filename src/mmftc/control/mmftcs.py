"""The MMFTCS (Fig. 2 of the paper): operating status recognizer + the bank of eight LQR-MPCs
+ the weighted output u = sum_t lambda_t u_t (eq. 23), saturated to the actuator limits.

Every sample (the order of ``bank_controller.py``): the observer updates; the recognizer gives
lambda_1..8 (sharpened and first-order filtered, ``weight_power``, ``weight_filter``); the bank
linearises once; all eight LQR-MPCs solve (each with its own sigma and, for the stuck modes, the
observer's offset estimate, or the magnitudes the recognizer estimates); the command is their
weighted sum, which the supervisor then checks against the envelope.  Blending all eight is exact;
nothing is skipped.

Four recognizers can sit in it (``recognizer=``): ``"estimating"`` (the default), matching
what the actuators deliver with the magnitudes estimated per actuator, which also sets each
mode's magnitudes (``recognizer/residual.py: EstimatingRecognizer``, ``recognizer/estimator.py``);
``"residual"``, the same with Table 2's typical magnitudes only; ``"fuzzy"``, the paper's Mamdani
system of the measured mode set on the actuator residuals' fault-type coordinates
(``recognizer/features.py``, ``ResidualFuzzyRecognizer``); and ``"fuzzy-tracking"``, the same
system on the paper's three tracking-error features.
The recognizer's memory and the filtered weights are part of the controller's state.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from mmftc.control.bank import Solutions
from mmftc.control.bank_controller import (
    BANK_PARAMS,
    COMPENSATION_SHARE,
    BankController,
    BankControllerState,
    check_compensation_share,
)
from mmftc.control.registry import Param
from mmftc.control.supervisor import SupervisorConfig
from mmftc.errors import UserInputError
from mmftc.faults import MODES, NORMAL_MODE
from mmftc.params import Vehicle
from mmftc.recognizer import make_recognizer
from mmftc.recognizer.recognizer import LimitGate, Recognition, Recognizer, Residual
from mmftc.recognizer.estimator import EstimatorConfig
from mmftc.recognizer.features import ResidualFeatureConfig
from mmftc.recognizer.recognizer import MAGNITUDES, WEIGHTINGS
from mmftc.recognizer.residual import EstimatingConfig, ResidualConfig

_RES, _EST, _ESTG, _FZ = ResidualConfig(), EstimatorConfig(), EstimatingConfig(), ResidualFeatureConfig()
_GATE = LimitGate()
_SETTINGS: dict[str, dict[str, str]] = {"residual": {}, "estimating": {}, "fuzzy": {}}
_RE, _E, _F = ("residual", "estimating"), ("estimating",), ("fuzzy",)
"""Per recognizer: each of its parameters and the field of its config it sets (filled by
:func:`_setting`, where each recognizer setting is spelled once)."""


def _setting(name: str, attr: str, recognizers: tuple[str, ...], default, help: str, *args, **kw) -> Param:
    """The parameter ``name`` that sets the field ``attr`` of the given recognizers' settings;
    ``default``: its value, or a config whose ``attr`` is the default."""
    for r in recognizers:
        _SETTINGS[r][name] = attr
    if hasattr(default, "__dataclass_fields__"):
        default = getattr(default, attr)
    return Param(name, default, help, *args, **kw)


RESIDUAL_PARAMS: tuple[Param, ...] = (
    _setting("residual_steer_scale", "steer_scale", _RE, _RES,
             "residual recognizer: one standard deviation of a steer residual, rad",
             float, 0.0, lo_open=True),
    _setting("residual_torque_scale", "torque_scale", _RE, _RES,
             "residual recognizer: the same for a motor, N·m", float, 0.0,
             lo_open=True),
    _setting("residual_smoothing", "smoothing", _RE, _RES,
             "residual recognizer: weight of the newest sample in the misfits",
             float, 0.0, 1.0, lo_open=True),
    _setting("fault_prior", "fault_prior", _RE, _RES,
             "residual recognizer: prior of a typical faulty hypothesis against normal",
             float, 0.0, 1.0, lo_open=True),
)
ESTIMATE_PARAMS: tuple[Param, ...] = (
    _setting("estimate_distinct", "distinct", _E, _EST,
             "fault estimate: D0, how distinct from normal a hypothesis must be",
             float, 0.0, lo_open=True),
    _setting("estimate_prior", "prior", _E, _EST, "fault estimate: prior of a fitted faulty hypothesis against normal",
             float, 0.0, 1.0, lo_open=True),
    _setting("estimate_stuck_prior", "stuck_prior", _E, _EST, "fault estimate: prior of 'stuck at a value'",
             float, 0.0, 1.0, lo_open=True),
    _setting("estimate_window", "window", _E, _EST, "fault estimate: samples the fits look back over", int, 2, 100),
    _setting("estimate_evidence", "evidence", _E, _EST,
             "fault estimate: samples' worth of evidence a window's misfits count as",
             float, 0.0, 100.0, lo_open=True),
    _setting("estimate_change", "change", _E, _EST,
             "fault estimate: squared scaled residual no hypothesis explains that "
             "restarts an actuator's window (0: never)", float, 0.0, 1e6),
    _setting("estimate_memory", "memory", _E, _EST,
             "fault estimate: most information the slope memory lends a window whose "
             "command did not move (0: no memory)", float, 0.0, 1e6),
    _setting("estimate_persistence", "persistence", _E, _EST,
             "fault estimate: m0 of the persistence factor 1 - exp(-(m - 1)/m0) on a loss of effectiveness or "
             "stuck reading from m excited samples (0: off)", float, 0.0, 100.0),
    _setting("estimate_clearing", "clearing", _E, _EST,
             "fault estimate: samples in a row that normal explains and the faulty reading before them "
             "does not, after which the window restarts (a fault that clears; 0: off)", int, 0, 3),
    _setting("estimate_quality_power", "quality_power", _E, _ESTG,
             "fault estimate: power of the fit quality on a fitted variant's degree (0: quality ignored)",
             float, 0.0, 100.0),
    _setting("estimate_variant_blend", "variant_blend", _E, _ESTG,
             "fault estimate: a loss-of-effectiveness design weighs the typical and fitted variants' sigmas "
             "by their degrees (false: the likelier one's)", bool),
    _setting("estimate_held_min", "held_min", _E, _ESTG,
             "fault estimate: evidence above which a stuck actuator is designed as stuck (sigma = 0); above 1: never",
             float, 0.0, 2.0),
)
FUZZY_PARAMS: tuple[Param, ...] = (
    _setting("fuzzy_weighting", "weighting", _F, "floor",
             "fuzzy recognizer: theta -> lambda (eq10: theta / sum theta; floor: theta of "
             "'VS alone' weighs 0; threshold; power)", str, choices=WEIGHTINGS),
    _setting("fuzzy_threshold", "threshold", _F, 0.5,
             "fuzzy recognizer, weighting threshold: thetas below it weigh 0", float, 0.0, 1.0),
    _setting("fuzzy_power", "power", _F, 4.0,
             "fuzzy recognizer, weighting power: lambda ~ theta ** power", float, 0.0, 100.0,
             lo_open=True),
    _setting("fuzzy_magnitudes", "magnitudes", _F, "residual",
             "fuzzy recognizer: the stuck modes' offsets, the features' smoothed "
             "residual or the observer's filtered estimate", str, choices=MAGNITUDES),
    _setting("fuzzy_steer_scale", "steer_scale", _F, _FZ,
             "fuzzy recognizer: least standard deviation of a steer residual, rad",
             float, 0.0, lo_open=True),
    _setting("fuzzy_torque_scale", "torque_scale", _F, _FZ, "fuzzy recognizer: the same for a motor, N·m", float, 0.0,
             lo_open=True),
    _setting("fuzzy_smoothing", "smoothing", _F, _FZ, "fuzzy recognizer: weight of the newest sample in the misfits",
             float, 0.0, 1.0, lo_open=True),
    _setting("fuzzy_fault_prior", "fault_prior", _F, _FZ, "fuzzy recognizer: prior of a faulty reading against normal",
             float, 0.0, 1.0, lo_open=True),
    _setting("fuzzy_distinct", "distinct", _F, _FZ,
             "fuzzy recognizer: D0 of the excitation gate on loss of effectiveness",
             float, 0.0, lo_open=True),
    _setting("fuzzy_change", "change", _F, _FZ,
             "fuzzy recognizer: misfit per actuator (scaled squared) that restarts the "
             "misfits' memory", float, 0.0, lo_open=True),
    _setting("fuzzy_noise_gain", "noise_gain", _F, _FZ,
             "fuzzy recognizer: weight of the newest sample in the noise estimate "
             "(0: fixed scales)", float, 0.0, 0.99),
)
_ALL_SETTINGS = {k for m in _SETTINGS.values() for k in m}
WEIGHT_FILTER = 0.6
"""The blend weights' filter gain a of an MMFTCS (the typical and fuzzy recognizers')."""
WEIGHT_FILTER_ESTIMATING = 0.8
"""The same with the estimating recognizer (``mmftcs``), chosen by measurement: with the
per-actuator estimate most of what the MMFTCS loses to the fault-oracle at the median of
``faults-offnominal`` is the hand-over after a fault is read, and 0.8 brings that median within
1.5x of the fault-oracle's at a largest torque step 15 % below the hard switch's
(docs/estimation.md, "How fast the blend hands over")."""
_OWN_DEFAULTS = {"estimating": {"residual_steer_scale": _EST.steer_scale, "weight_filter": WEIGHT_FILTER_ESTIMATING}}
"""Where a recognizer's default differs from the shared parameter's (the residual recognizer's)."""


def _recognizer(recognizer, params: dict, vehicle: Vehicle) -> Recognizer:
    """The recognizer (by name, or given), taking its settings out of params; a residual one over
    the actuators the vehicle has."""
    given = {k: params.pop(k) for k in list(params) if k in _ALL_SETTINGS}
    if not isinstance(recognizer, str):
        return recognizer
    names = _SETTINGS.get(recognizer, {})
    actuated = vehicle.limits.actuated if recognizer in ("residual", "estimating") else None
    return make_recognizer(recognizer, actuated=actuated, **{names[k]: v for k, v in given.items() if k in names})


_LAMBDA_COLUMNS = tuple(f"lambda_{m}" for m in MODES)
_MODE_LIST = list(MODES)
_FAULTY = np.array([i for i, m in enumerate(MODES) if m != NORMAL_MODE])
"""The indices of the faulty modes in MODES."""


def lambda_info(lam) -> dict:
    return dict(zip(_LAMBDA_COLUMNS, np.asarray(lam, dtype=float).tolist()))


class _Recognising(BankController):
    """A bank controller that runs a recognizer every sample (after the observer update)."""

    PARAMS = BANK_PARAMS + (
        Param("supervisor", True, "the simplex supervisor: the command goes out only where its prediction keeps "
              "the stable envelope, or the nominal LQR-MPC's would not (docs/safety.md)", bool),
        Param("supervisor_tolerance", SupervisorConfig().tolerance, "supervisor: relative excess over a limit "
              "still counted as inside", float, 0.0, 1.0),
        Param("supervisor_healthy_check", SupervisorConfig().healthy_check, "supervisor: judge a command also by "
              "what healthy actuators would make of it, not only by the fault estimate", bool),
        Param("supervisor_torque_share", SupervisorConfig().torque_share, "supervisor: a wheel's commanded torque "
              "at most this share of what its tyre passes on", float, 0.0, 2.0, lo_open=True),
        Param("supervisor_torque_step", SupervisorConfig().torque_step, "supervisor: a wheel torque command moves "
              "by at most this share of what its tyre passes on per sample (0: no limit)", float, 0.0, 10.0),
        Param("supervisor_recovery_s", SupervisorConfig().recovery_s, "supervisor: after it stepped in, the "
              "controller's share of the command rises back to 1 over this time, s (0: at once)", float, 0.0, 60.0),
        Param("recognizer_holdoff_s", 0.0, "commissioning: for the first this many seconds of a run the "
              "residuals weigh nothing (the car is taken healthy while the offset-free tracking learns what "
              "the model gets wrong about it; implied on a car that is not the model, docs/interop.md)",
              float, 0.0, 60.0),
        Param("limit_gate_start", _GATE.start, "residuals near the limit: grip use sqrt(ax^2+ay^2)/(mu g) below "
              "which they are trusted fully", float, 0.0, 2.0),
        Param("limit_gate_full", _GATE.full, "residuals near the limit: grip use from which their scales are "
              "widened by limit_gate_widen", float, 0.0, 2.0, lo_open=True),
        Param("limit_gate_widen", _GATE.widen, "residuals near the limit: the factor their scales are widened by "
              "(1: no gate; docs/recognizer.md)", float, 1.0, 100.0),
    ) + RESIDUAL_PARAMS + ESTIMATE_PARAMS + FUZZY_PARAMS

    @classmethod
    def params_for(cls, fixed) -> tuple[Param, ...]:
        """A recognizer's settings only where it is the recognizer (with its own defaults)."""
        rec = fixed.get("recognizer", "estimating")
        own = _SETTINGS.get(rec, {})
        defaults = _OWN_DEFAULTS.get(rec, {})
        return tuple(replace(p, default=defaults[p.name]) if p.name in defaults else p
                     for p in cls.PARAMS if p.name not in _ALL_SETTINGS or p.name in own)

    def __init__(self, vehicle: Vehicle, Ts: float, recognizer: str | Recognizer = "estimating",
                 supervisor: bool = True, supervisor_tolerance: float = SupervisorConfig().tolerance,
                 supervisor_recovery_s: float = SupervisorConfig().recovery_s,
                 supervisor_healthy_check: bool = SupervisorConfig().healthy_check,
                 supervisor_torque_step: float = SupervisorConfig().torque_step,
                 supervisor_torque_share: float = SupervisorConfig().torque_share,
                 limit_gate_start: float = _GATE.start, limit_gate_full: float = _GATE.full,
                 limit_gate_widen: float = _GATE.widen, recognizer_holdoff_s: float = 0.0, **params):
        self.supervisor = SupervisorConfig(enabled=bool(supervisor), tolerance=float(supervisor_tolerance),
                                           recovery_s=float(supervisor_recovery_s),
                                           healthy_check=bool(supervisor_healthy_check),
                                           torque_step=float(supervisor_torque_step),
                                           torque_share=float(supervisor_torque_share))
        if not float(limit_gate_start) < float(limit_gate_full):
            raise UserInputError(f"limit_gate_start = {limit_gate_start!r} and limit_gate_full = {limit_gate_full!r} "
                                 "are not allowed: limit_gate_start must be below limit_gate_full")
        self.limit_gate = LimitGate(float(limit_gate_start), float(limit_gate_full), float(limit_gate_widen))
        self.holdoff_s = float(recognizer_holdoff_s)
        self.recognizer = _recognizer(recognizer, params, vehicle)
        self._scaled: dict[tuple[float, float], Recognizer] = {}
        self._noise_factors: dict[tuple, tuple[float, float]] = {}
        """Cache: the residual-scale factors for Gaussian state noise, per noise, speed and friction."""
        """Cache: the recognizer with its residual scales widened, per ``Observation.noise_scale``."""
        super().__init__(vehicle, Ts, **params)

    def initial_state(self):
        return replace(super().initial_state(), recognizer=self.recognizer.initial_state())

    def trust(self, state, obs) -> float:
        """The weight of this sample's residuals: 0 in the first ``recognizer_holdoff_s`` of a run;
        then near the friction limit ``LimitGate.trust`` at the operating point their step model
        was linearised at, the previous sample's measured accelerations (a fault's own jerk at
        this sample does not hide it); 1 elsewhere."""
        if float(obs.t) < self.holdoff_s:      # commissioning: the car is taken healthy
            return 0.0
        if self.limit_gate.widen == 1.0:      # the gate is off
            return 1.0
        ax, ay = state.accel_prev if state.accel_prev is not None else (obs.ax, obs.ay)
        return self.limit_gate.trust(float(ax), float(ay), float(obs.mu))

    def recognise(self, state, obs, ost):
        residual = None
        steer_prev = state.steer_prev
        if ost is not None:
            u_prev = self.applied_prev(state, obs)     # what the actuators applied over the last period
            trust = self.trust(state, obs)
            if getattr(self.recognizer, "reads_deliverable", False):
                # the residual against what healthy actuators could have delivered of the command
                u_ok = self.deliverable(state, u_prev)
                residual = Residual(ost.delta_raw + u_prev - u_ok, u_ok, ost.delta_hat, trust)
                steer_prev = u_ok[:2]
            else:
                residual = Residual(ost.delta_raw, u_prev, ost.delta_hat, trust)
        rec, memory = self._recognizer_for(self._noise_scale(obs)).recognize(state.recognizer, obs, residual)
        weights, rec = self.blend_weights(state.weights, rec)
        # the new state from the old one's fields (the step's hot path: no dataclasses.replace)
        new = BankControllerState(observer=state.observer, recognizer=memory, weights=weights,
                                  steer_prev=steer_prev, ref_prev=state.ref_prev, disturbance=state.disturbance,
                                  u_last=state.u_last, theta=state.theta, sent=state.sent,
                                  accel_prev=state.accel_prev)
        return new, rec

    def blend_weights(self, prev, rec):
        """Hook: the filtered mode weights to keep in the state (``prev``: the last ones, None
        before) and the recognition to blend with; default: none kept, the recognition as it is."""
        return prev, rec

    def _noise_scale(self, obs):
        """The factors the recognizer's residual scales are widened by: the sensor set's
        (``obs.noise_scale``), or for Gaussian noise on the state (``obs.x_noise_std``) what it puts
        on the observer's raw offsets (``StuckFaultObserver.offset_noise_std`` at the grid speed,
        ``recognizer.noise_factors``; cached per noise and speed); None: exact measurements."""
        if obs.noise_scale is not None or obs.x_noise_std is None or not hasattr(self.recognizer, "noise_factors"):
            return obs.noise_scale
        v = self.bank.grid_speed(float(obs.v))
        key = (tuple(float(x) for x in obs.x_noise_std), v, round(float(obs.mu), 3))
        f = self._noise_factors.get(key)
        if f is None:
            from mmftc.control.lqr_mpc import step_model
            m = step_model(np.zeros(8), v, self.bank.static_params(key[2]), self.Ts)
            sd = self.bank.observer.offset_noise_std(m, obs.x_noise_std)
            f = self._noise_factors[key] = self.recognizer.noise_factors(sd)
        return f

    def _recognizer_for(self, noise_scale):
        """The recognizer with its residual scales widened for the sensors' noise (cached per factor
        pair; the factors come from the sensor set and stay the same over a run)."""
        if noise_scale is None or not hasattr(self.recognizer, "with_noise_scale"):
            return self.recognizer
        key = (float(noise_scale[0]), float(noise_scale[1]))
        r = self._scaled.get(key)
        if r is None:
            r = self._scaled[key] = self.recognizer.with_noise_scale(key)
        return r

    def healthy_belief(self, obs, rec):
        """1 less the largest degree of a faulty mode, eq. (10)'s weights as the recognizer gives them
        (for the MMFTCS: before its sharpening and filter, ``info["degrees"]``)."""
        if rec is None:
            return 1.0
        lam = np.asarray(rec.info.get("degrees", rec.lambdas), dtype=float)
        return 1.0 - float(lam[_FAULTY].max())

    def believed_delivery(self, obs, rec, dhat):
        """The modes' (sigma, Delta) weighted by lambda: the recognizer's magnitudes, or the typical
        modes' sigma and their share of the observer's offsets."""
        if rec is None:
            return None
        lam = np.asarray(rec.lambdas, dtype=float)
        if rec.magnitudes is not None:
            sig, dl = (np.asarray(a, dtype=float) for a in rec.magnitudes)
        else:
            ctl = [self.bank.controllers[m] for m in MODES]
            sig = np.array([c.sigma for c in ctl], dtype=float)
            dl = np.array([c.offset(dhat) for c in ctl])
        return lam @ sig, lam @ dl


def sharpen(lambdas, power: float) -> np.ndarray:
    """lambda_t^p / sum lambda^p: the same most likely mode, the less likely ones' share cut (p > 1)."""
    lam = np.asarray(lambdas, dtype=float)
    if power == 1.0:
        return lam
    w = lam ** power
    total = float(w.sum())
    return w / total if total > 0.0 and math.isfinite(total) else lam


class MMFTCSController(_Recognising):
    """The MMFTCS.  ``weight_power`` p: the recognizer's degrees are sharpened to lambda^p (normalised),
    so that hypotheses the data fit less well do not pull their modes' commands into the blend
    (docs/recognizer.md; p = 1: eq. 10's weights as they are).  ``weight_filter`` a in (0, 1]: the
    blend weights follow them by lambda <- (1 - a) lambda + a lambda_recognized (still summing to 1),
    so that when the recognizer's degrees switch sharply the blended command moves over a few samples
    instead of jumping (a = 1: no filter; None: 0.8 with the estimating recognizer, 0.6 with the
    others, ``WEIGHT_FILTER_ESTIMATING`` and ``WEIGHT_FILTER``).  ``compensation_share`` s < 1: only s
    of the way from the normal design's command to the blend goes out, before the supervisor
    (``BankController.compensation_share``; measured in docs/estimation.md, not the default)."""

    name = "mmftcs"
    PARAMS = (Param("weight_filter", WEIGHT_FILTER, "first-order filter gain a of the blend weights (1: no filter)",
                    float, 0.0, 1.0, lo_open=True),
              Param("weight_power", 2.0, "power p of the recognizer's degrees in the blend weights (1: as they are)",
                    float, 1.0, 20.0)) + _Recognising.PARAMS + (COMPENSATION_SHARE,)

    def __init__(self, vehicle: Vehicle, Ts: float, recognizer: str | Recognizer = "estimating",
                 weight_filter: float | None = None, weight_power: float = 2.0, compensation_share: float = 1.0,
                 **params):
        if weight_filter is None:       # the recognizer's own default (params_for shows it)
            weight_filter = WEIGHT_FILTER_ESTIMATING if recognizer == "estimating" else WEIGHT_FILTER
        if not (0.0 < weight_filter <= 1.0):
            raise ValueError(f"weight_filter = {weight_filter!r} is not allowed: must be in (0, 1]")
        if not (1.0 <= weight_power <= 20.0):
            raise ValueError(f"weight_power = {weight_power!r} is not allowed: must be in [1, 20]")
        self.weight_filter = weight_filter
        self.weight_power = float(weight_power)
        self.compensation_share = check_compensation_share(compensation_share)
        super().__init__(vehicle, Ts, recognizer, **params)

    def blend_weights(self, prev, rec):
        """The recognizer's degrees sharpened (``weight_power``) and filtered (``weight_filter``):
        the new weights, and the recognition with them as its lambdas."""
        raw = sharpen(rec.lambdas, self.weight_power)
        lam = raw if prev is None else (1.0 - self.weight_filter) * prev + self.weight_filter * raw
        # the recognizer's own degrees stay in the recognition for the disturbance observer's gate;
        # built from rec's fields with the constructor (the step's hot path: no dataclasses.replace)
        return lam, Recognition(lambdas=lam, features=rec.features, info={**rec.info, "degrees": rec.lambdas},
                                magnitudes=rec.magnitudes, estimate=rec.estimate)

    def select(self, obs, rec):
        return list(MODES)

    def combine(self, obs, results, rec):
        lam = rec.lambdas
        if isinstance(results, Solutions) and results.modes == _MODE_LIST:     # the compiled solve's arrays
            umax = self._lim[0]
            info = lambda_info(lam)
            info["mode_used"] = float(MODES[int(lam.argmax())])
            info["slack"] = float(lam @ results.slack)
            return (lam @ results.U).clip(-umax, umax), results.worst, info
        u = np.zeros(6)
        for m, w in zip(MODES, lam):
            u += w * results[m].u
        umax = self._lim[0]
        u = u.clip(-umax, umax)
        status = max(r.status for r in results.values())
        info = lambda_info(lam)
        info["mode_used"] = float(MODES[int(lam.argmax())])
        info["slack"] = float(sum([w * results[m].slack for m, w in zip(MODES, lam.tolist())]))
        return u, status, info


class RecognisingHardSwitch(_Recognising):
    """The bank with the recognizer's single most likely mode, switched hard (no blend)."""

    name = "hard-switch"

    def select(self, obs, rec):
        return [rec.mode]

    def believed_delivery(self, obs, rec, dhat):
        """The selected mode's (sigma, Delta) alone."""
        if rec is None:
            return None
        one = np.zeros(len(MODES))
        one[MODES.index(rec.mode)] = 1.0
        return super().believed_delivery(obs, replace(rec, lambdas=one), dhat)

    def combine(self, obs, results, rec):
        u, status, info = super().combine(obs, results, rec)
        info.update(lambda_info(rec.lambdas))
        return u, status, info


class RecognisingOracle(_Recognising):
    """The oracle's command (the true mode's LQR-MPC, with the observer) with a recognizer reading
    every sample; it does not steer.  The record holds lambda and the recognizer's ``info``: what
    a recognizer sees where the compensation is right (the calibration of the residual features,
    ``mmftc modeset``)."""

    name = "recognising-oracle"

    def __init__(self, vehicle: Vehicle, Ts: float, recognizer: str | Recognizer = "estimating",
                 supervisor: bool = False, **params):
        """As every recognising controller, but unsupervised by default: it is the truth's command that
        the recognizer's calibration reads (``mmftc modeset``)."""
        super().__init__(vehicle, Ts, recognizer, supervisor=supervisor, **params)

    def select(self, obs, rec):
        m = obs.mode_signal
        return [m if m in self.bank.controllers else NORMAL_MODE]

    def combine(self, obs, results, rec):
        u, status, info = super().combine(obs, results, rec)
        info.update(lambda_info(rec.lambdas))
        info.update(rec.info)
        return u, status, info
