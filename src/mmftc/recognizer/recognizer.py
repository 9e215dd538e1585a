"""Operating status recognizers: what the controller sees -> weights lambda_t of the eight typical
modes (eq. 10).

Every recognizer has one interface, and keeps no run state of its own: its memory is a value
it is given and returns, which the controller holds in its own state::

    s = recognizer.initial_state()
    rec, s = recognizer.recognize(s, obs, residual)   # rec.lambdas: 8 weights, sum 1, each in [0, 1]

``obs`` is the controller's :class:`~mmftc.control.base.Observation`; ``residual`` is what the
stuck-fault observer read at this sample (:class:`Residual`), or None where the controller runs
no observer.  A recognizer uses what it needs of the two, so another recognizer can take the
fuzzy one's place in the MMFTCS without touching the rest.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

import math

from mmftc.faults import MODES, TYPICAL_MODES, FaultEstimate
from mmftc.params import G
from mmftc.recognizer.features import ResidualFeatureConfig, ResidualFeatures
from mmftc.recognizer.fuzzy import FIS, MF, Rule, Variable
from mmftc.recognizer.modeset import FEATURE_SETS, features_from, load_modeset, modeset_fis


@dataclass(frozen=True)
class Residual:
    """What the actuators delivered against what they were asked for, at one sample."""

    delta_raw: np.ndarray
    """The observer's unfiltered offset estimate per actuator, u_delivered - u_d (eq. 21)."""
    u_cmd: np.ndarray
    """The command u_d those deliveries answer to (the controller's previous command)."""
    delta_hat: np.ndarray | None = None
    """The observer's filtered offset estimate, what the stuck modes' controllers compensate."""
    trust: float = 1.0
    """How much this sample's residual counts as evidence, in [0, 1]: 1 where the control model
    holds, less where it is known to be wrong (near the friction limit, :class:`LimitGate`), 0 in
    a commissioning time (``recognizer_holdoff_s``).  The residual recognizers weigh the sample's
    squared misfits by it (the same as widening their residual scales by 1 / sqrt(trust) for this
    sample); the fuzzy recognizer's features weigh it in their filters."""


@dataclass(frozen=True)
class LimitGate:
    """How far the residuals are trusted near the friction limit (docs/recognizer.md, "At the limit").

    The recognizers read a fault in what the control model does not explain, and near the friction
    limit the model is known to be wrong: the tyres' combined slip, the wheels' load transfer in
    transients and the inner wheels' near-zero loads make one-step residuals of several residual
    scales on fault-free runs (measured on ``transients``' fault-free runs: the 95th percentile of
    a scaled residual is about 0.6 below a lateral grip use of 0.2 and 3-6 above 0.4).  The grip
    use is ``rho = sqrt(ax^2 + ay^2) / (mu g)`` from the accelerations measured at the previous
    sample (the operating point the residual's step model was linearised at, so that a fault's own
    jerk does not hide it) and the friction the controller is told; the residual scales are widened by

        f(rho) = 1 + (widen - 1) clip((rho - start) / (full - start), 0, 1)

    for that sample (the sample's ``trust`` is 1 / f^2).  ``widen = 1``: no gate."""

    start: float = 0.4
    """Grip use below which the residuals are trusted fully."""
    full: float = 0.7
    """Grip use from which they are widened by ``widen``."""
    widen: float = 1.0
    """The residual scales' factor from ``full`` on; 1 (the default): the gate is off.  5 with
    ``observer_slip_disturbance = false`` is the measured alternative (docs/recognizer.md)."""

    def __post_init__(self) -> None:
        for n in ("start", "full", "widen"):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)):
                raise ValueError(f"LimitGate.{n} = {v!r} is not allowed: must be a finite number")
        if not (0.0 <= self.start < self.full <= 2.0):
            raise ValueError(f"LimitGate.start = {self.start!r}, full = {self.full!r} are not allowed: "
                             "must be 0 <= start < full <= 2")
        if not (1.0 <= self.widen <= 100.0):
            raise ValueError(f"LimitGate.widen = {self.widen!r} is not allowed: must be in [1, 100]")

    def factor(self, ax: float, ay: float, mu: float) -> float:
        """f(rho) at the measured accelerations (m/s^2) and friction."""
        if self.widen == 1.0:
            return 1.0
        rho = math.hypot(ax, ay) / (max(mu, 1e-3) * G)
        return 1.0 + (self.widen - 1.0) * min(max((rho - self.start) / (self.full - self.start), 0.0), 1.0)

    def trust(self, ax: float, ay: float, mu: float) -> float:
        """1 / f(rho)^2: the weight of this sample's residual."""
        f = self.factor(ax, ay, mu)
        return 1.0 / (f * f)


@dataclass(frozen=True)
class Recognition:
    lambdas: np.ndarray
    """Weights of modes 1..8, eq. (10)."""
    features: np.ndarray
    """The inputs the recognizer used."""
    info: dict = field(default_factory=dict)
    magnitudes: tuple[np.ndarray, np.ndarray] | None = None
    """Per typical mode (rows in MODES order) the sigma and Delta_u of the six actuators that
    mode's controller is to use now, (8, 6) each; None: the typical modes' own (Table 2, with
    the observer's offsets in the stuck modes)."""
    estimate: FaultEstimate | None = None
    """The per-actuator fault estimate, where the recognizer makes one."""

    @property
    def mode(self) -> int:
        """argmax lambda as a mode number."""
        return int(MODES[int(np.argmax(self.lambdas))])


@runtime_checkable
class Recognizer(Protocol):
    name: str

    def initial_state(self) -> Any: ...

    def recognize(self, state: Any, obs, residual: Residual | None) -> tuple[Recognition, Any]: ...


def uniform_weights() -> np.ndarray:
    """Every typical mode equally likely (what a recognizer gives when it has nothing to go on)."""
    return np.full(len(MODES), 1.0 / len(MODES))


def normalise(theta) -> np.ndarray:
    """lambda_t = theta_t / sum theta (eq. 10); uniform if every theta is zero."""
    theta = np.clip(np.asarray(theta, dtype=float), 0.0, None)
    s = theta.sum(axis=-1, keepdims=True)
    n = theta.shape[-1]
    return np.where(s > 0, theta / np.where(s > 0, s, 1.0), 1.0 / n)


def _check_fis(fis: FIS, feature_set: str) -> None:
    if len(fis.inputs) != 3 or len(fis.outputs) != len(MODES):
        raise ValueError("the fuzzy recognizer needs a FIS with 3 inputs and 8 outputs")
    names = tuple(v.name for v in fis.inputs)
    if names != FEATURE_SETS[feature_set]:
        raise ValueError(f"the FIS's inputs are {', '.join(names)}; this recognizer reads the {feature_set} "
                         f"features {', '.join(FEATURE_SETS[feature_set])}")


class FuzzyRecognizer:
    """The paper's recognizer on the paper's features, the tracking errors: [dbeta, dalpha_f,
    kappa_fl] -> Mamdani FIS -> theta_1..8 -> lambda (``mmftcs-fuzzy-tracking``).

    It has no memory: its state is None."""

    name = "fuzzy-tracking"

    def __init__(self, fis: FIS | None = None):
        self.fis = fis if fis is not None else modeset_fis(load_modeset(feature_set="tracking"))
        _check_fis(self.fis, "tracking")

    @classmethod
    def from_modeset(cls, path=None) -> FuzzyRecognizer:
        return cls(modeset_fis(load_modeset(path, feature_set="tracking")))

    def initial_state(self) -> None:
        return None

    def weights(self, features) -> np.ndarray:
        """lambda (batch, 8) for features (batch, 3); raises ValueError for non-finite features."""
        res = self.fis.evaluate(np.atleast_2d(features))
        return normalise(res.outputs)

    def recognize(self, state, obs, residual: Residual | None = None) -> tuple[Recognition, None]:
        f = features_from(obs.x, obs.ref)
        res = self.fis.evaluate(f)
        lam = normalise(res.outputs)
        return Recognition(lambdas=lam, features=f,
                           info={"rules_fired": float((res.firing > 0).sum()),
                                 "no_rule_fired": float(not res.fired.all())}), None


WEIGHTINGS = ("eq10", "floor", "threshold", "power")
MAGNITUDES = ("observer", "residual")


def term_centroids(fis: FIS, output: int = 0) -> np.ndarray:
    """The crisp output of ``output`` when one rule alone gives each of its terms fully: the value
    the centroid returns for 'this level and nothing else' (VS gives 1/21, not 0, on [0, 1])."""
    one = Variable("x", (0.0, 1.0), (("one", MF("trapmf", (0.0, 0.0, 1.0, 1.0))),))
    var = fis.outputs[output]
    return np.array([FIS("term", (one,), (var,), (Rule((1,), (t + 1,)),), num_points=fis.num_points,
                         centroid=fis.centroid, compiled=False).evaluate([0.5]).outputs[0]
                     for t in range(len(var.terms))])


class ResidualFuzzyRecognizer:
    """The paper's recognizer on features that compensation does not hide (``mmftcs-fuzzy``).

    The three fault-type coordinates of the actuator residuals (``recognizer/features.py``)
    -> the Mamdani system of the measured mode set (3, 5 and 2 levels, 30 rules, eight outputs of
    eight levels, centroid; ``data/modeset.json``) -> theta_1..8 -> lambda (eq. 10).

    The blend u = sum lambda_t u_t takes every mode's command in proportion to its weight, and
    the centroid never returns 0: a mode whose rules all say VS (no match) still has theta = 1/21
    -- with seven such modes, eq. (10) puts a quarter of the blend on the wrong modes' commands.
    ``weighting`` says how theta becomes lambda:

    * ``"eq10"``: lambda = theta / sum theta, as the paper writes it;
    * ``"floor"`` (the default): theta is first mapped from [theta(VS), theta(SB)] -- the outputs
      of 'VS alone' and 'SB alone' -- onto [0, 1] and clipped, so that 'no match' weighs nothing;
    * ``"threshold"``: thetas below ``threshold`` weigh nothing;
    * ``"power"``: lambda proportional to theta ** ``power``.

    Where no mode keeps a weight, the weights are eq. (10)'s.

    ``magnitudes`` says what each mode's LQR-MPC is solved for: Table 2's sigma, and in the stuck
    modes the offset of each stuck actuator read as ``"residual"`` (the default: each actuator's
    residual smoothed with the features' own memory, restarted with it on a change, so a new
    offset is compensated from the sample it is recognised at) or ``"observer"`` (the observer's
    filtered estimate, which follows a change over a few samples).  The memory is the
    features' (smoothed misfits and residuals, the noise estimate)."""

    name = "fuzzy"
    reads_deliverable = True
    """Its residual is against what healthy actuators could have delivered (rate and magnitude limited)."""

    def __init__(self, fis: FIS | None = None, config: ResidualFeatureConfig | None = None,
                 weighting: str = "floor", threshold: float = 0.5, power: float = 4.0,
                 magnitudes: str = "residual"):
        self.fis = fis if fis is not None else modeset_fis(load_modeset(feature_set="residual"))
        _check_fis(self.fis, "residual")
        if weighting not in WEIGHTINGS:
            raise ValueError(f"weighting = {weighting!r} is not allowed: must be one of {', '.join(WEIGHTINGS)}")
        if not (isinstance(threshold, (int, float)) and 0.0 <= threshold <= 1.0):
            raise ValueError(f"threshold = {threshold!r} is not allowed: must be in [0, 1]")
        if not (isinstance(power, (int, float)) and math.isfinite(power) and power > 0):
            raise ValueError(f"power = {power!r} is not allowed: must be a finite number > 0")
        if magnitudes not in MAGNITUDES:
            raise ValueError(f"magnitudes = {magnitudes!r} is not allowed: must be one of {', '.join(MAGNITUDES)}")
        self.features = ResidualFeatures(config)
        self.weighting, self.threshold, self.power = weighting, float(threshold), float(power)
        self.magnitudes = magnitudes
        faults = [TYPICAL_MODES[m].fault() for m in MODES]
        self._sigma = np.array([f.sigma for f in faults])
        self._stuck = np.array([f.delta for f in faults]) != 0.0
        c = term_centroids(self.fis)
        self._floor = (float(c.min()), float(c.max()))

    @classmethod
    def from_modeset(cls, path=None, **kw) -> ResidualFuzzyRecognizer:
        return cls(modeset_fis(load_modeset(path, feature_set="residual")), **kw)

    def initial_state(self):
        return self.features.initial_state()

    def weights_of(self, theta) -> np.ndarray:
        """lambda from the FIS outputs theta (..., 8), by ``weighting``."""
        theta = np.clip(np.asarray(theta, dtype=float), 0.0, None)
        if self.weighting == "floor":
            lo, hi = self._floor
            w = np.clip((theta - lo) / (hi - lo), 0.0, None)
        elif self.weighting == "threshold":
            w = np.where(theta >= self.threshold, theta, 0.0)
        elif self.weighting == "power":
            w = theta ** self.power
        else:
            w = theta
        none = w.sum(axis=-1, keepdims=True) <= 0.0
        return normalise(np.where(none, theta, w))

    def weights(self, features) -> np.ndarray:
        """lambda (batch, 8) for features (batch, 3); raises ValueError for non-finite features."""
        return self.weights_of(self.fis.evaluate(np.atleast_2d(features)).outputs)

    def recognize(self, state, obs, residual: Residual | None):
        if residual is None:
            return Recognition(lambdas=uniform_weights(), features=np.zeros(0), info={"residual": 0.0}), state
        f, state = self.features.update(state, residual.delta_raw, residual.u_cmd, residual.trust)
        res = self.fis.evaluate(f)
        mags = None
        if self.magnitudes == "residual":
            mags = (self._sigma, np.where(self._stuck, self.features.offsets(state)[None, :], 0.0))
        return Recognition(lambdas=self.weights_of(res.outputs), features=f, magnitudes=mags,
                           info={"rules_fired": float((res.firing > 0).sum())}), state
