"""Per-actuator fault estimation on the stuck-fault observer's residuals.

Every sample the observer (eqs. 19-21, ``control/observer.py``) reads, per actuator i, the raw
offset ``r_i = w_i - u_i`` between what the actuator delivered (w) and what it was asked for
(u, the previous command).  Eq. (9) says ``w_i = sigma_i u_i + Delta_i``.  Four hypotheses per
actuator, each with at most one parameter fitted to the recent samples:

    normal                 w = u                      (nothing fitted)
    loss of effectiveness  w = sigma u                (sigma in [0, 1])
    offset (the paper's    w = u + Delta              (sigma = 1)
      "stuck": T = T_d + Delta T)
    stuck at a value       w = c                      (sigma = 0, Delta = c: no longer follows u)

The fits are weighted least squares over the last ``window`` samples (weights ``f^j`` for the
sample j steps back, ``f = 1 - smoothing``), from six sums per actuator on scaled values (u/s,
r/s, with s the residual that counts as one standard deviation: ``steer_scale``,
``torque_scale``)::

    S = sum_j f^j [1, u_j, u_j^2, r_j, u_j r_j, r_j^2]

so a fault that starts, changes or ends is followed within a few samples, and the samples from
before a change are gone entirely after ``window`` samples.  Every hypothesis h
has two numbers, both on the scale of a smoothed squared residual (``b = 1 - f`` times the sums,
the same scale as the typical-mode misfits of ``residual.py``):

* its misfit ``E_h``: the weighted squared residual left with the fitted parameter;
* its distinctness ``D_h``: the weighted squared difference between what it predicts and what
  the normal hypothesis predicts.  For a one-parameter least-squares fit ``E_normal - E_h = D_h``
  (the fit can only explain what it is distinct by), and where the command has been near zero
  (loss of effectiveness) or the fitted value is near nominal, D_h is near zero: the data cannot
  tell that hypothesis from normal, and it gets no weight, ``g(D) = 1 - exp(-D / D0)``.

The estimate per actuator is then: each hypothesis's matching degree
``prior_h g(D_h) exp(-(E_h - E_min)/2)`` (normal: prior 1, g = 1), the most likely kind, its
confidence (its share of the degrees), and the magnitudes: ``sigma_hat = 1 + g(D_L) a`` for loss
of effectiveness (a = sigma - 1 fitted, shrunk to nominal where it is not distinct),
``Delta_hat = g(D_O) Delta`` for an offset, ``(0, c)`` for stuck at c.  ``stuck`` is the flag
"the delivered value no longer follows the command": the stuck hypothesis is the most likely.

Two things carry what one window cannot tell (docs/estimation.md): an actuator's window restarts
from its newest sample when no hypothesis fitted over the window explains it (``change``,
:meth:`FaultEstimator.restart`), and a slope memory keeps dr/du of the windows whose command
moved, which a window whose command stood still is held to (``memory``, :meth:`FaultEstimator.remember`,
``Fits.P``): a compensated offset, whose command holds -Delta and whose actuator delivers 0, stays
an offset rather than becoming a dead actuator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mmftc.faults import FaultEstimate

KINDS = ("normal", "loss_of_effectiveness", "offset", "stuck")
CLEARING_EXCITATION = 4.0
"""|u| / s a sample must have to count towards a clearing (``EstimatorConfig.clearing``): near a
zero of the command a loss of effectiveness delivers what is asked, as a healthy actuator does."""
NORMAL, LOE, OFFSET, STUCK = range(4)
_TINY = 1e-12


@dataclass(frozen=True)
class EstimatorConfig:
    steer_scale: float = math.radians(0.05)
    """Residual that counts as one standard deviation for a steer actuator, rad (half the
    residual recognizer's 0.1 deg: with the restart at a change and the slope memory, the smaller
    rear-steer faults are read without false readings at the fault onsets of Tests 1 and 2;
    docs/estimation.md)."""
    torque_scale: float = 10.0
    """The same for a motor, N·m (the no-fault model mismatch is below 5 N·m)."""
    smoothing: float = 0.4
    """b = 1 - f, the weight of the newest sample, in (0, 1]."""
    distinct: float = 2.0
    """D0 of g(D) = 1 - exp(-D / D0): how distinct from normal a hypothesis must be to count."""
    prior: float = 0.1
    """Prior weight of a fitted faulty hypothesis against the normal one (1)."""
    stuck_prior: float = 0.05
    """Prior of 'stuck at a value' (a little below the others: with a steady command it explains
    the data exactly as well as they do, and then they are the likelier reading)."""
    window: int = 6
    """Samples the fits look back over (with weights f^j): after a change, the samples from
    before it are forgotten entirely within this many samples."""
    evidence: float = 1.0
    """How many samples' worth of evidence a window's misfits count as: the degrees are
    exp(-evidence (E - E_min) / 2), E the smoothed squared residual (one sample's scale)."""
    change: float = 4.0
    """Squared scaled residual of the newest sample that no hypothesis fitted over the window
    explains, above which the actuator's window restarts from that sample (a change: a fault that
    starts, changes or ends); 0: never."""
    memory: float = 20.0
    """Most information the slope memory lends a window whose command did not move (scaled
    squared residual units, like the misfits); 0: no memory (each window judged alone)."""
    persistence: float = 0.0
    """m0 of the persistence factor ``1 - exp(-(m - 1) / m0)`` on the weight and magnitude of the
    two readings whose designs amplify or give up an actuator, loss of effectiveness (its sigma,
    shrunk towards 1) and "stuck at a value" (sigma = 0), m the *excited* samples in the
    actuator's window (present, and a command of at least one residual scale): a reading from one
    excited sample gets none, from two 1 - exp(-1/m0).  At the turn-in of a sine a -0.5 deg
    front-steer offset, read from its first excited sample as the steer at 2 % effectiveness, had
    the design command 14 deg (docs/estimation.md).  0: no such factor.  (Counting every sample,
    and on offsets too, it cost Test 1 25 % of its RMS: an offset read from the first sample is
    what compensates it at once.)"""

    clearing: int = 0
    """k: the window restarts after k samples in a row that normal explains and the faulty reading
    of the samples before them does not (:meth:`FaultEstimator.restart`; 0: off).  At a fault's
    clearing the window otherwise mixes the two and reads "stuck at a value" for a sample or two:
    the σ = 0 design then stops the steer (docs/estimation.md, "A fault that clears")."""

    def __post_init__(self) -> None:
        if not (isinstance(self.clearing, int) and not isinstance(self.clearing, bool)
                and 0 <= self.clearing <= 3):
            raise ValueError(f"EstimatorConfig.clearing = {self.clearing!r} is not allowed: must be an integer "
                             "in 0..3 (0: off)")
        if not (math.isfinite(self.change) and self.change >= 0):
            raise ValueError(f"EstimatorConfig.change = {self.change!r} is not allowed: must be >= 0 (0: never)")
        for n in ("steer_scale", "torque_scale", "distinct", "evidence"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"EstimatorConfig.{n} = {v!r} is not allowed: must be > 0")
        if not (isinstance(self.window, int) and 2 <= self.window <= 100):
            raise ValueError(f"EstimatorConfig.window = {self.window!r} is not allowed: must be an integer in 2..100")
        if not (math.isfinite(self.persistence) and self.persistence >= 0):
            raise ValueError(f"EstimatorConfig.persistence = {self.persistence!r} is not allowed: must be >= 0 "
                             "(0: off)")
        if not (math.isfinite(self.memory) and self.memory >= 0):
            raise ValueError(f"EstimatorConfig.memory = {self.memory!r} is not allowed: must be >= 0 (0: no memory)")
        for n in ("smoothing", "prior", "stuck_prior"):
            v = getattr(self, n)
            if not (0.0 < v <= 1.0):
                raise ValueError(f"EstimatorConfig.{n} = {v!r} is not allowed: must be in (0, 1]")

    def scales(self) -> np.ndarray:
        return np.array([self.steer_scale] * 2 + [self.torque_scale] * 4)


def _fitted(sums: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The one parameter of each faulty hypothesis, least squares on the window's sums (scaled):
    a = sigma - 1 (clipped to [-1, 0]), the offset Delta and the stuck value c."""
    n, su, suu, sr, sur, _ = sums.T
    n_ = np.maximum(n, _TINY)
    a = np.clip(np.where(suu > _TINY, sur / np.maximum(suu, _TINY), 0.0), -1.0, 0.0)
    return a, sr / n_, (su + sr) / n_


class EstimatorState(NamedTuple):
    """The estimator's memory: the last ``window`` samples and the slope memory."""

    window: np.ndarray
    """(window, 3, 6): [present, u/s, r/s] per actuator, newest first; ``present`` is the sample's
    weight (its ``Residual.trust``; 0 once a restart dropped it)."""
    slope: np.ndarray
    """(6,) the slope dr/du of the last windows whose command moved (0 normal or an offset,
    sigma - 1 a loss of effectiveness, -1 stuck), in [-1, 0]."""
    info: np.ndarray
    """(6,) how much command movement that slope was measured over (X of those windows)."""


@dataclass(frozen=True)
class Fits:
    """The hypotheses of every actuator at one sample (arrays over the six actuators)."""

    E: np.ndarray
    """(4, 6) misfits of normal, loss of effectiveness, offset, stuck."""
    D: np.ndarray
    """(4, 6) distinctness from normal (0 for normal)."""
    a: np.ndarray
    """(6,) fitted sigma - 1 (loss of effectiveness)."""
    delta: np.ndarray
    """(6,) fitted offset, SI units."""
    held: np.ndarray
    """(6,) fitted stuck value c, SI units."""
    X: np.ndarray
    """(6,) how much the command varied over the window (b times its weighted variance, scaled):
    what tells 'stuck at a value' from an offset."""
    P: np.ndarray
    """(4, 6) what the slope memory holds against each hypothesis where this window's command
    did not move: ``(1 - g(X)) min(info, memory) (slope - s_h)^2`` with s_h the slope the
    hypothesis predicts (normal and offset 0, loss of effectiveness a, stuck -1)."""
    Xm: np.ndarray
    """(6,) the command movement the stuck hypothesis may count on: X plus the remembered."""
    lend: np.ndarray
    """(6,) the information the slope memory lends this window, (1 - g(X)) min(info, memory)."""
    slope: np.ndarray
    """(6,) the remembered slope."""
    persist: np.ndarray | None = None
    """(6,) the persistence factor of the fitted hypotheses (``EstimatorConfig.persistence``);
    None: 1."""

    def penalty(self, s) -> np.ndarray:
        """(6,) what the slope memory holds against a hypothesis predicting slope(s) ``s``."""
        return self.lend * (self.slope - s) ** 2

    @property
    def quality(self) -> np.ndarray:
        """(4, 6) the share of what makes a hypothesis distinct that it explains, D / (D + E)
        (normal: 1).  Near 1 for a fault that is there and steady; lower while the window still
        mixes samples from before and after a change."""
        q = self.D / np.maximum(self.D + self.E, _TINY)
        q[NORMAL] = 1.0
        return q


class FaultEstimator:
    """The estimator; its state (:class:`EstimatorState`) is the last ``window`` samples, newest
    first, and the slope memory (see the module docstring)."""

    def __init__(self, config: EstimatorConfig | None = None):
        self.config = config or EstimatorConfig()
        self.scale = self.config.scales()
        self.weights = (1.0 - self.config.smoothing) ** np.arange(self.config.window)

    def initial_state(self) -> EstimatorState:
        return EstimatorState(np.zeros((self.config.window, 3, 6)), np.zeros(6), np.zeros(6))

    def update(self, state: EstimatorState, residual, u_cmd, trust: float = 1.0) -> EstimatorState:
        """The state after one more sample (new arrays): the sample enters the window (weighed by
        ``trust``, ``Residual.trust``), and the slope memory moves towards the window's slope as far
        as its command moved, g(X)."""
        window = self.restart(self.push(state.window, residual, u_cmd, trust))
        return EstimatorState(window, *self.remember(state, window))

    def restart(self, window: np.ndarray) -> np.ndarray:
        """The window with the samples before the newest dropped (``present`` = 0) for every
        actuator whose newest sample no hypothesis fitted over the window explains: its squared
        residual against each hypothesis's prediction above ``change``.  The fits then see the new
        behaviour alone, and a fault is read at once rather than once the window has forgotten
        what came before it.  With ``clearing`` k > 0, also the samples before the k newest where
        those k are each explained by normal and by none of the faulty readings that fit the
        samples before them better than normal by more than ``change`` (there being one: a fault
        that clears; normal explains every new sample, so the first rule never fires, and the mixed
        window reads "stuck at a value" for a sample or two)."""
        if self.config.change == 0.0:
            return window
        a, dl, c = _fitted(self.sums(window))
        u0, r0 = window[0, 1], window[0, 2]
        pred = np.stack([np.zeros(6), a * u0, dl, c - u0])
        changed = np.min((r0 - pred) ** 2, axis=0) * window[0, 0] > self.config.change
        k = self.config.clearing
        if k:
            # a clearing: the k newest samples normal, and the samples before them a faulty reading
            # those k do not fit (the change rule cannot see it: normal explains each of them)
            old = window.copy()
            old[:k, 0] = 0.0
            so = self.sums(old)
            ao, dlo, co = _fitted(so)
            n, su, suu, sr, sur, srr = so.T
            n_ = np.maximum(n, _TINY)
            sw, sww = su + sr, suu + 2.0 * sur + srr
            e_old = np.stack([srr - 2.0 * ao * sur + ao * ao * suu, srr - sr * sr / n_, sww - sw * sw / n_])
            # the faulty readings (loss of effectiveness, offset, stuck) that explain the samples
            # before the k newest better than normal by more than the change threshold
            held = self.config.smoothing * (srr[None, :] - e_old) > self.config.change
            cleared = held.any(axis=0)
            for q in range(k):
                uq, rq, pq = window[q, 1], window[q, 2], window[q, 0]
                miss = (rq - np.stack([ao * uq, dlo, co - uq])) ** 2 * pq > self.config.change
                cleared &= ((rq * rq * pq <= self.config.change) & (miss | ~held).all(axis=0)
                            & (np.abs(uq) >= CLEARING_EXCITATION))
            if cleared.any():
                window = window.copy()
                window[k:, 0, cleared] = 0.0
        if changed.any():
            window = window.copy()
            window[1:, 0, changed] = 0.0
        return window

    def push(self, window: np.ndarray, residual, u_cmd, trust: float = 1.0) -> np.ndarray:
        """The window with one more sample (a new array); its weight ``present`` is ``trust`` (1: a
        sample the model explains as well as any, less where it is known to be wrong)."""
        out = np.empty_like(window)
        out[1:] = window[:-1]
        out[0, 0] = trust
        out[0, 1] = np.asarray(u_cmd, dtype=float) / self.scale
        out[0, 2] = np.asarray(residual, dtype=float) / self.scale
        return out

    def remember(self, state: EstimatorState, window: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The slope memory after ``window``: slope and info move towards the window's centred
        slope C/X (clipped to [-1, 0]) and its command movement X by g(X) — a window whose command
        did not move leaves the memory as it was."""
        n, su, suu, sr, sur, _ = self.sums(window).T
        b = self.config.smoothing
        n_ = np.maximum(n, _TINY)
        X = b * np.maximum(suu - su * su / n_, 0.0)
        C = b * (sur - su * sr / n_)
        moved = X > _TINY
        aw = np.where(moved, np.clip(C / np.where(moved, X, 1.0), -1.0, 0.0), state.slope)
        rho = self.distinct(X)
        return state.slope + rho * (aw - state.slope), state.info + rho * (X - state.info)

    def sums(self, state) -> np.ndarray:
        """(6, 6) weighted sums [n, Su, Suu, Sr, Sur, Srr] per actuator, weights f^j."""
        window = state.window if isinstance(state, EstimatorState) else state
        w = self.weights[:, None] * window[:, 0]
        u, r = window[:, 1], window[:, 2]
        return np.stack([w.sum(0), (w * u).sum(0), (w * u * u).sum(0), (w * r).sum(0),
                         (w * u * r).sum(0), (w * r * r).sum(0)], axis=1)

    def fits(self, sums: np.ndarray, state: EstimatorState | None = None) -> Fits:
        """The four hypotheses' fits on the window's sums, and what the slope memory of ``state``
        (None: no memory) holds against each."""
        b = self.config.smoothing
        n, su, suu, sr, sur, srr = sums.T
        n_ = np.maximum(n, _TINY)
        a, dl, c = _fitted(sums)
        # loss of effectiveness: r = a u, a in [-1, 0]
        e_l = srr - 2.0 * a * sur + a * a * suu
        d_l = a * a * suu
        # offset: r = Delta
        e_o = srr - sr * sr / n_
        d_o = sr * sr / n_
        # stuck at c: w = u + r = c
        sw = su + sr
        sww = suu + 2.0 * sur + srr
        e_h = sww - sw * sw / n_
        d_h = n * c * c - 2.0 * c * su + suu
        E = b * np.maximum(np.stack([srr, e_l, e_o, e_h]), 0.0)
        D = b * np.maximum(np.stack([np.zeros(6), d_l, d_o, d_h]), 0.0)
        X = b * np.maximum(suu - su * su / n_, 0.0)
        if state is None or self.config.memory == 0.0:
            lend, slope = np.zeros(6), np.zeros(6)
        else:
            lend = (1.0 - self.distinct(X)) * np.minimum(state.info, self.config.memory)
            slope = state.slope
        P = lend * (slope - np.stack([np.zeros(6), a, np.zeros(6), -np.ones(6)])) ** 2
        return Fits(E=E, D=D, a=a, delta=dl * self.scale, held=c * self.scale, X=X, P=P, Xm=X + lend,
                    lend=lend, slope=slope, persist=self.persist(state))

    def persist(self, state: EstimatorState | None) -> np.ndarray | None:
        """(6,) ``1 - exp(-(m - 1) / m0)``, m the excited samples in each actuator's window (present,
        |u / s| >= 1); None where the factor is off or there is no window."""
        m0 = self.config.persistence
        if m0 == 0.0 or state is None:
            return None
        w = state.window
        m = ((w[:, 0, :] > 0.0) & (np.abs(w[:, 1, :]) >= 1.0)).sum(axis=0)
        return 1.0 - np.exp(-np.maximum(m - 1.0, 0.0) / m0)

    def distinct(self, D):
        """g(D): 0 where a hypothesis cannot be told from normal, towards 1 where it clearly can."""
        return 1.0 - np.exp(-np.asarray(D) / self.config.distinct)

    def degrees(self, fits: Fits) -> np.ndarray:
        """(4, 6) matching degrees of the hypotheses of each actuator, the largest 1."""
        cfg = self.config
        prior = np.array([1.0, cfg.prior, cfg.prior, cfg.stuck_prior])[:, None]
        g = self.shrink(fits)
        g[NORMAL] = 1.0
        g[STUCK] *= self.distinct(fits.Xm)    # stuck: only where the command moved and w did not
        e = fits.E + fits.P
        e = e - e.min(axis=0)
        deg = prior * g * np.exp(-0.5 * cfg.evidence * e)
        return deg / deg.max(axis=0)

    def shrink(self, fits: Fits) -> np.ndarray:
        """(4, 6) how much of a fitted magnitude to believe: g(D) times the fit's quality (and, for
        loss of effectiveness and stuck at a value, the persistence factor where it is on)."""
        g = self.distinct(fits.D) * fits.quality
        if fits.persist is not None:
            g[LOE] *= fits.persist
            g[STUCK] *= fits.persist
        return g

    def estimate(self, state: EstimatorState, fits: Fits | None = None) -> FaultEstimate:
        """The per-actuator estimate (kind, sigma, Delta, stuck flag, confidence)."""
        f = fits if fits is not None else self.fits(self.sums(state), state)
        deg = self.degrees(f)
        kind = np.argmax(deg, axis=0)
        conf = deg[kind, np.arange(6)] / deg.sum(axis=0)
        g = self.shrink(f)
        sigma = np.ones(6)
        delta = np.zeros(6)
        loe, off, stk = kind == LOE, kind == OFFSET, kind == STUCK
        sigma[loe] = 1.0 + g[LOE][loe] * f.a[loe]
        delta[off] = g[OFFSET][off] * f.delta[off]
        sigma[stk] = 0.0
        delta[stk] = f.held[stk]
        return FaultEstimate(kind=tuple(int(k) for k in kind), sigma=tuple(sigma), delta=tuple(delta),
                             stuck=tuple(bool(s) for s in stk), confidence=tuple(conf))


class SlopeMemory(NamedTuple):
    """The estimator's slope memory per actuator (``FaultEstimator``'s ``slope`` and ``info``)."""

    slope: np.ndarray
    """(6) the remembered slope of residual on command."""
    info: np.ndarray
    """(6) the information it carries."""


class EstimateDesign(NamedTuple):
    """The recognizer's settings ``fastestimate.recognize`` reads (fixed when it is built)."""

    weights: np.ndarray
    """(W) the window's sample weights."""
    scales: np.ndarray
    """(6) the residual scales."""
    smoothing: float
    distinct: float
    memory: float
    evidence: float
    change: float
    prior: float
    stuck_prior: float
    fault_prior: float
    quality_power: float
    held_min: float
    typ_sigma: np.ndarray
    """(2) the typical LoE sigma of the steer and motor groups."""
    typ_delta: np.ndarray
    """(2) their typical stuck offsets, SI."""
    mode_hyp: np.ndarray
    """(8, 2) each mode's steer and motor hypothesis (0 normal, 1 LoE, 2 stuck; -1: the larger of
    normal and LoE, mode 5's motors)."""
    active: np.ndarray
    """(6) which actuators the car has (a group's hypotheses are over those; an absent one keeps
    sigma 1, no offset)."""
    persistence: float
    """m0 of the fitted hypotheses' persistence factor (``EstimatorConfig.persistence``; 0 off)."""
    variant_blend: float
    """1: a group's loss-of-effectiveness design takes the typical and the fitted variants' sigmas
    weighted by their degrees; 0: the likelier variant's (``EstimatingConfig.variant_blend``)."""
    clearing: float
    """k of ``EstimatorConfig.clearing`` (0: off)."""


class EstimateOut(NamedTuple):
    """``fastestimate.recognize``'s outputs."""

    theta: np.ndarray
    sigma: np.ndarray
    delta: np.ndarray
    kind: np.ndarray
    est_sigma: np.ndarray
    est_delta: np.ndarray
    confidence: np.ndarray
