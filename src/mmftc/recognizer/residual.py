"""A recognizer based on model residuals: it matches what the actuators deliver, not the tracking.

The stuck-fault observer (eqs. 19-21, sigma = 1) reads, every sample, the raw offset
``r = u_delivered - u_d`` between what the actuators delivered and what they were asked
for.  Each actuator group (steering: delta_f, delta_r; motors: the four torques) has
three hypotheses, with the residual each predicts for the command u_d:

    normal                 r = 0
    loss of effectiveness  r = (sigma_g - 1) u_d        (sigma_g of the typical modes)
    stuck                  r = Delta_g

The squared, scaled misfit of each hypothesis is smoothed over time
(``E <- (1 - b) E + b e``) and turned into a matching degree ``exp(-E/2)``; mode t's
degree theta_t is the product of its steering and motor hypotheses' degrees, and
lambda_t = theta_t / sum theta (eq. 10), as the paper's recognizer does with its fuzzy
matching degrees.  Steering stuck with motors normal or in loss of effectiveness is
one mode (5), as the paper merges them: its motor degree is the larger of the two.

Where a group's command is near zero, loss of effectiveness and normal predict the
same residual and cannot be told apart (physically: a motor asked for nothing
delivers nothing either way).

A group is the actuators the car has (``actuated``): in the front-steer-only layout the steering
group is delta_f alone, so the absent rear steer (whose residual is always zero) does not count
against the steering hypotheses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mmftc._jit import use_compiled
from mmftc.faults import MODES, FaultEstimate, MOTOR_LOE_SIGMA, MOTOR_STUCK_DELTA, STEER_LOE_SIGMA, STEER_STUCK_DELTA
from mmftc.recognizer import fastestimate
from mmftc.recognizer.estimator import (LOE, NORMAL, OFFSET, STUCK, EstimateDesign, EstimatorConfig,
                                        EstimatorState, FaultEstimator)
from mmftc.recognizer.recognizer import Recognition, Residual, normalise, uniform_weights

# hypothesis index per group: 0 normal, 1 loss of effectiveness, 2 stuck
_MODE_HYP = {1: (0, 1), 2: (1, 0), 3: (1, 1), 4: (0, 2), 5: (2, None), 6: (1, 2), 7: (2, 2), 8: (0, 0)}


@dataclass(frozen=True)
class ResidualConfig:
    steer_scale: float = math.radians(0.1)
    """Residual that counts as one standard deviation for a steer actuator, rad."""
    torque_scale: float = 10.0
    """The same for a motor, N·m (the no-fault model mismatch is below 5 N·m)."""
    smoothing: float = 0.4
    """b of the misfit filter, in (0, 1]."""
    fault_prior: float = 0.8
    """Prior weight of a faulty hypothesis against the normal one (1): where the residuals cannot
    tell them apart (a command near zero), the actuator is taken to be healthy."""

    def __post_init__(self) -> None:
        for n in ("steer_scale", "torque_scale"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"ResidualConfig.{n} = {v!r} is not allowed: must be > 0")
        if not (0.0 < self.fault_prior <= 1.0):
            raise ValueError(f"ResidualConfig.fault_prior = {self.fault_prior!r} is not allowed: must be in (0, 1]")
        if not (0.0 < self.smoothing <= 1.0):
            raise ValueError(f"ResidualConfig.smoothing = {self.smoothing!r} is not allowed: must be in (0, 1]")


def _actuated(actuated) -> tuple[bool, ...]:
    out = (True,) * 6 if actuated is None else tuple(bool(a) for a in actuated)
    if len(out) != 6 or not any(out[:2]) or not all(out[2:]):
        raise ValueError(f"actuated = {actuated!r} is not allowed: six flags, a steer and all four motors present")
    return out


def noise_factors(offset_std, steer_scale: float, torque_scale: float, actuated) -> tuple[float, float]:
    """(steer, motors): the factors that widen a recognizer's residual scales to the noise its
    residuals carry, ``offset_std`` (6, SI: the raw offset estimate's standard deviation,
    ``StuckFaultObserver.offset_noise_std``): each scale is a residual of one standard deviation,
    so it becomes at least the noise's, over the group's actuators the car has; 1 where it already is."""
    sd = np.asarray(offset_std, dtype=float)
    steer = [float(sd[i]) for i in (0, 1) if actuated[i]]
    return (max(1.0, max(steer) / steer_scale) if steer else 1.0, max(1.0, float(sd[2:].max()) / torque_scale))


class ResidualRecognizer:
    """Its state is the smoothed misfits of the three hypotheses, per group (steering, motors).
    ``actuated``: which of the six actuators the car has (default all)."""

    name = "residual"

    def __init__(self, config: ResidualConfig | None = None, actuated=None):
        self.config = config or ResidualConfig()
        self.actuated = _actuated(actuated)

    def noise_factors(self, offset_std) -> tuple[float, float]:
        """:func:`noise_factors` with this recognizer's scales."""
        return noise_factors(offset_std, self.config.steer_scale, self.config.torque_scale, self.actuated)

    def with_noise_scale(self, factors) -> ResidualRecognizer:
        """The same recognizer with its residual scales widened by ``factors`` (steer, motors), for
        sensors that make the residuals noisier (``Observation.noise_scale``); itself for None."""
        if factors is None or tuple(factors) == (1.0, 1.0):
            return self
        fs, ft = (float(f) for f in factors)
        c = self.config
        return ResidualRecognizer(replace(c, steer_scale=c.steer_scale * fs, torque_scale=c.torque_scale * ft),
                                  actuated=self.actuated)

    def initial_state(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        return ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

    def degrees(self, state, residual, u_cmd, trust: float = 1.0):
        """Matching degrees of the three hypotheses of each group, and the new smoothed misfits
        (this sample's misfits weighed by ``trust``, ``Residual.trust``).

        Plain float arithmetic: six numbers a sample, where numpy's per-call overhead would be
        most of the cost."""
        cfg = self.config
        r = [float(v) for v in np.asarray(residual, dtype=float)]
        u = [float(v) for v in np.asarray(u_cmd, dtype=float)]
        groups = ((0, 2, STEER_LOE_SIGMA, STEER_STUCK_DELTA, cfg.steer_scale),
                  (2, 6, MOTOR_LOE_SIGMA, MOTOR_STUCK_DELTA, cfg.torque_scale))
        b = cfg.smoothing
        prior = (1.0, cfg.fault_prior, cfg.fault_prior)
        new, deg = [], []
        act = self.actuated
        for (i0, i1, sig, dl, sc), E in zip(groups, state):
            e = [0.0, 0.0, 0.0]
            for i in range(i0, i1):
                if not act[i]:
                    continue
                e[0] += (r[i] / sc) ** 2
                e[1] += ((r[i] - (sig - 1.0) * u[i]) / sc) ** 2
                e[2] += ((r[i] - dl) / sc) ** 2
            En = tuple((1.0 - b) * E[h] + b * trust * e[h] for h in range(3))
            lo = min(En)
            new.append(En)
            deg.append([prior[h] * math.exp(-0.5 * (En[h] - lo)) for h in range(3)])
        return deg, tuple(new)

    def recognize(self, state, obs, residual: Residual | None) -> tuple[Recognition, tuple]:
        if residual is None:
            return Recognition(lambdas=uniform_weights(), features=np.zeros(0), info={"residual": 0.0}), state
        (ds, dm), state = self.degrees(state, residual.delta_raw, residual.u_cmd, residual.trust)
        theta = np.array([ds[s] * (max(dm[0], dm[1]) if m is None else dm[m])
                          for s, m in (_MODE_HYP[t] for t in MODES)])
        return Recognition(lambdas=normalise(theta), features=np.concatenate([residual.delta_raw, residual.u_cmd]),
                           info={"residual": 1.0}), state


# ---------------------------------------------------------------------------
# The same hypotheses with magnitudes estimated per actuator

_GROUPS = ((0, 2), (2, 6))


def _q(d: float, e: float) -> float:
    """The share of a fitted variant's distinctness that it explains (see ``Fits.quality``)."""
    return d / max(d + e, 1e-12)
_TYPICAL = ((STEER_LOE_SIGMA, STEER_STUCK_DELTA), (MOTOR_LOE_SIGMA, MOTOR_STUCK_DELTA))


@dataclass(frozen=True)
class EstimatingConfig:
    estimator: EstimatorConfig = EstimatorConfig()
    """The per-actuator estimator (its scales and smoothing are the misfits' too)."""
    fault_prior: float = 0.8
    """Prior weight of a typical-magnitude faulty hypothesis against the normal one (1)."""
    quality_power: float = 10.0
    """A fitted variant's degree is multiplied by its quality D/(D + E) to this power: while the
    window still mixes samples from before and after a change (quality well below 1), the fitted
    magnitudes are not believed and the typical ones (or normal) take the weight."""

    held_min: float = 0.0
    """An actuator estimated stuck at c is designed for as stuck (sigma = 0, Delta = c) where its
    evidence g(D) q g(X) reaches this; below, as an offset c - u.  0 (the default): every stuck
    reading is designed as stuck.  It was 0.9 before the estimator's restart at a change and its
    slope memory: without them a sigma = 0 design, which stops moving the actuator, confirmed
    itself in closed loop (docs/estimation.md measures both)."""

    variant_blend: bool = False
    """A group's loss-of-effectiveness design: the typical (Table 2's sigma on every actuator) and
    the fitted (per actuator) variants' sigmas weighted by their degrees (True), or the likelier
    variant's alone (False).  Where the two are about equally likely the hard choice flips between
    designs sample to sample (a motor stuck in a lane change: sigma 0.1 on all four motors, then
    0 on the stuck one and 1 on the others), and the torque command with it (docs/estimation.md)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.held_min) and self.held_min >= 0.0):
            raise ValueError(f"EstimatingConfig.held_min = {self.held_min!r} is not allowed: must be >= 0 "
                             "(above 1: never designed as stuck)")
        if not (0.0 < self.fault_prior <= 1.0):
            raise ValueError(f"EstimatingConfig.fault_prior = {self.fault_prior!r} is not allowed: must be in (0, 1]")
        if not (math.isfinite(self.quality_power) and self.quality_power >= 0):
            raise ValueError(f"EstimatingConfig.quality_power = {self.quality_power!r} is not allowed: must be >= 0")


class EstimatingRecognizer:
    """The residual recognizer with the per-actuator fault estimate (``estimator.py``).

    Each group's loss-of-effectiveness and stuck hypotheses come in two variants: the typical
    magnitudes of Table 2 on every actuator of the group (as :class:`ResidualRecognizer`), and
    the magnitudes estimated per actuator (sigma_i; offset Delta_i or stuck at c_i), so a single
    wheel, half a steer or a motor stuck at whatever torque it had is one of the hypotheses too.
    A variant's degree is ``prior g(D) exp(-(E - E_min)/2)``: E its misfit, D its distinctness
    from normal (g(D) = 0 where the data cannot tell it from normal, so it gets no weight), the
    prior ``fault_prior`` for the typical magnitudes and the estimator's (lower) for the fitted
    ones, so that where both explain the data the paper's typical modes come out.  A hypothesis
    takes the degree, and the magnitudes, of its better variant.

    A fitted variant's degree is also multiplied by its quality ``(D / (D + E))^quality_power``:
    right after a change the window mixes samples from before and after it, every fit is poor,
    and the fitted magnitudes are not believed until the window holds the new behaviour.

    Besides lambda, the recognition carries ``magnitudes``: per typical mode the (sigma, Delta)
    of all six actuators that its LQR-MPC is to be designed for (Table 2's structure, this
    sample's magnitudes), and ``estimate``: the per-actuator :class:`FaultEstimate`.  An actuator
    estimated stuck at c is designed in the stuck modes as stuck (sigma = 0, Delta = c) where
    its stuck evidence reaches ``held_min`` (default 0: always), otherwise compensated as an
    offset ``c - u`` with sigma = 1 (the paper's form of "stuck").  A sigma = 0 design stops
    moving the actuator, and in closed loop "stuck at c" and "a controller that keeps delivering
    c" then look alike; the estimator's slope memory keeps what the windows whose command moved
    showed (docs/estimation.md), so the reading no longer confirms itself.
    """

    name = "estimating"
    reads_deliverable = True
    """Its Residual's command is what healthy actuators could have delivered of the previous
    command (rate and magnitude limited), and delta_raw the residual against that."""

    def __init__(self, config: EstimatingConfig | None = None, compiled: bool | None = None, actuated=None):
        self.config = config or EstimatingConfig()
        self.actuated = _actuated(actuated)
        """Which of the six actuators the car has: a group's hypotheses are over these only."""
        self._active = np.array(self.actuated, dtype=np.bool_)
        self.estimator = FaultEstimator(self.config.estimator)
        self.compiled = use_compiled(compiled)
        """The compiled kernel (``fastestimate.py``) or this numpy reference (the same numbers)."""
        ec = self.estimator.config
        hyp = np.array([[h[0], -1 if h[1] is None else h[1]] for h in (_MODE_HYP[t] for t in MODES)], dtype=np.int64)
        self.design = EstimateDesign(
            self.estimator.weights, self.estimator.scale, float(ec.smoothing), float(ec.distinct), float(ec.memory),
            float(ec.evidence), float(ec.change), float(ec.prior), float(ec.stuck_prior),
            float(self.config.fault_prior), float(self.config.quality_power), float(self.config.held_min),
            np.array([t[0] for t in _TYPICAL]), np.array([t[1] for t in _TYPICAL]), hyp, self._active,
            float(ec.persistence), 1.0 if self.config.variant_blend else 0.0, float(ec.clearing))
        """The settings the compiled kernel reads (``fastestimate.EstimateDesign``)."""
        self._design_fields = tuple(self.design)
        """The same as a plain tuple, as the kernel is called: numba's dispatcher types a plain
        tuple of arrays in C and a named tuple in Python (about 1 µs per 8 fields a call), and the
        kernel unpacks it by position either way."""

    def noise_factors(self, offset_std) -> tuple[float, float]:
        """:func:`noise_factors` with the estimator's scales."""
        e = self.config.estimator
        return noise_factors(offset_std, e.steer_scale, e.torque_scale, self.actuated)

    def with_noise_scale(self, factors) -> EstimatingRecognizer:
        """The same recognizer with the estimator's residual scales widened by ``factors`` (steer,
        motors), for sensors that make the residuals noisier (``Observation.noise_scale``); itself
        for None."""
        if factors is None or tuple(factors) == (1.0, 1.0):
            return self
        fs, ft = (float(f) for f in factors)
        e = self.config.estimator
        est = replace(e, steer_scale=e.steer_scale * fs, torque_scale=e.torque_scale * ft)
        return EstimatingRecognizer(replace(self.config, estimator=est), self.compiled, actuated=self.actuated)

    def initial_state(self) -> EstimatorState:
        return self.estimator.initial_state()

    def _groups(self, sums, fits, dhat, u_now):
        """Per group: degrees of normal, LoE, stuck, and (sigma, delta) of the LoE and stuck
        hypotheses for the group's actuators."""
        est = self.estimator
        b = est.config.smoothing
        g = est.distinct
        p_typ = self.config.fault_prior
        p_fit = est.config.prior
        p_held = est.config.stuck_prior
        n, su, suu, sr, sur, srr = sums.T
        sc = est.scale
        adeg = est.degrees(fits)
        u_new = np.asarray(u_now, dtype=float)
        shrink = est.shrink(fits)
        out = []
        for (i0, i1), (sig, dl) in zip(_GROUPS, _TYPICAL):
            idx = np.array([i for i in range(i0, i1) if self.actuated[i]])
            full = i1 - i0
            pos = idx - i0                       # the group's present actuators, within the group
            dls = dl / sc[idx]
            am = sig - 1.0
            EP = fits.E + fits.P             # the window's misfits and what the slope memory holds against them
            e_n = float(EP[NORMAL, idx].sum())
            e_tl = (b * float(np.sum(srr[idx] - 2.0 * am * sur[idx] + am * am * suu[idx]))
                    + float(fits.penalty(am)[idx].sum()))
            d_tl = b * float(np.sum(am * am * suu[idx]))
            e_ts = (b * float(np.sum(srr[idx] - 2.0 * dls * sr[idx] + dls * dls * n[idx]))
                    + float(fits.P[NORMAL, idx].sum()))
            d_ts = b * float(np.sum(dls * dls * n[idx]))
            e_fl = float(EP[LOE, idx].sum())
            d_fl = float(fits.D[LOE, idx].sum())
            # fitted stuck: per actuator the likelier of an offset and stuck at a value
            # (an actuator whose likeliest reading is normal is not stuck: it must not bring the stuck prior)
            off = (adeg[OFFSET, idx] >= adeg[STUCK, idx]) | (adeg[NORMAL, idx] >= adeg[STUCK, idx])
            e_fs = float(np.where(off, EP[OFFSET, idx], EP[STUCK, idx]).sum())
            d_fs = float(np.where(off, fits.D[OFFSET, idx], fits.D[STUCK, idx]).sum())
            p_fs = p_fit if off.all() else p_held * float(np.min(g(fits.Xm[idx][~off])))
            if fits.persist is not None and not off.all():    # the persistence of those read stuck at a value
                p_fs *= float(np.min(fits.persist[idx][~off]))
            e_min = min(e_n, e_tl, e_ts, e_fl, e_fs)
            ev = est.config.evidence
            deg = lambda p, d, e, ev=ev, e_min=e_min: p * float(g(d)) * math.exp(-0.5 * ev * (e - e_min))  # noqa: E731
            qp = self.config.quality_power
            t_l, f_l = deg(p_typ, d_tl, e_tl), deg(p_fit, d_fl, e_fl) * _q(d_fl, e_fl) ** qp
            t_s, f_s = deg(p_typ, d_ts, e_ts), deg(p_fs, d_fs, e_fs) * _q(d_fs, e_fs) ** qp
            k = len(idx)
            if self.config.variant_blend:     # the two variants' sigmas weighted by their degrees
                wt = t_l / max(t_l + f_l, 1e-12)
                loe = (wt * sig + (1.0 - wt) * (1.0 + shrink[LOE, idx] * fits.a[idx]), np.zeros(k))
            elif t_l >= f_l:
                loe = (np.full(k, sig), np.zeros(k))
            else:
                loe = (1.0 + shrink[LOE, idx] * fits.a[idx], np.zeros(k))
            if t_s >= f_s:
                stuck = (np.ones(k), np.asarray(dhat[idx], dtype=float))
            else:
                # an actuator stuck at c: designed as stuck (sigma = 0, Delta = c) where the evidence is
                # clean and excited, otherwise compensated as an offset c - u (sigma = 1); see the class doc
                sure = shrink[STUCK, idx] * g(fits.X[idx]) >= self.config.held_min
                held_now = ~off & sure
                stuck = (np.where(held_now, 0.0, 1.0),
                         np.where(off, shrink[OFFSET, idx] * fits.delta[idx],
                                  np.where(sure, fits.held[idx], shrink[STUCK, idx] * (fits.held[idx] - u_new[idx]))))

            def whole(sd, pos=pos, full=full):     # an absent actuator: sigma 1, no offset
                s_, d_ = np.ones(full), np.zeros(full)
                s_[pos], d_[pos] = sd
                return s_, d_
            out.append(((math.exp(-0.5 * ev * (e_n - e_min)), max(t_l, f_l), max(t_s, f_s)),
                        (whole((np.ones(k), np.zeros(k))), whole(loe), whole(stuck))))
        return out

    def recognize(self, state, obs, residual: Residual | None):
        if residual is None:
            return Recognition(lambdas=uniform_weights(), features=np.zeros(0), info={"residual": 0.0}), state
        dhat = residual.delta_hat if residual.delta_hat is not None else np.zeros(6)
        if self.compiled:
            return self._recognize_compiled(state, residual, dhat)
        state = self.estimator.update(state, residual.delta_raw, residual.u_cmd, residual.trust)
        sums = self.estimator.sums(state)
        fits = self.estimator.fits(sums, state)
        (ds, ms), (dm, mm) = self._groups(sums, fits, dhat, residual.u_cmd)
        theta = np.empty(len(MODES))
        sigma = np.empty((len(MODES), 6))
        delta = np.empty((len(MODES), 6))
        for j, t in enumerate(MODES):
            hs, hm = _MODE_HYP[t]
            if hm is None:           # mode 5: motors normal or in loss of effectiveness, merged
                hm_deg = max(dm[0], dm[1])
                hm = 0
            else:
                hm_deg = dm[hm]
            theta[j] = ds[hs] * hm_deg
            sigma[j, :2], delta[j, :2] = ms[hs]
            sigma[j, 2:], delta[j, 2:] = mm[hm]
        return Recognition(lambdas=normalise(theta), features=np.concatenate([residual.delta_raw, residual.u_cmd]),
                           info={"residual": 1.0}, magnitudes=(sigma, delta),
                           estimate=self.estimator.estimate(state, fits)), state

    def _recognize_compiled(self, state: EstimatorState, residual: Residual, dhat):
        window = np.empty_like(state.window)
        slope, info = np.empty(6), np.empty(6)
        theta, lam = np.empty(len(MODES)), np.empty(len(MODES))
        sigma = np.empty((len(MODES), 6))
        delta = np.empty((len(MODES), 6))
        kind = np.empty(6, dtype=np.int64)
        est_s, est_d, conf = np.empty(6), np.empty(6), np.empty(6)
        u_cmd = np.asarray(residual.u_cmd, dtype=float)
        # the kernel's named tuples (SlopeMemory, EstimateDesign, EstimateOut) as plain ones, by position
        fastestimate.recognize(state.window, np.asarray(residual.delta_raw, dtype=float), u_cmd, float(residual.trust),
                               self.estimator.scale, window, (state.slope, state.info), (slope, info),
                               self._design_fields, np.asarray(dhat, dtype=float),
                               (theta, sigma, delta, kind, est_s, est_d, conf), lam)
        kinds = tuple(kind.tolist())
        est = FaultEstimate(kind=kinds, sigma=tuple(est_s.tolist()), delta=tuple(est_d.tolist()),
                            stuck=tuple([k == STUCK for k in kinds]), confidence=tuple(conf.tolist()))
        return (Recognition(lambdas=lam, features=np.concatenate((residual.delta_raw, u_cmd)),
                            info={"residual": 1.0}, magnitudes=(sigma, delta), estimate=est),
                EstimatorState(window, slope, info))
