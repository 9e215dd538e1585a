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

from mmftc.faults import MODES, FaultEstimate
from mmftc.recognizer.fuzzy import FIS
from mmftc.recognizer.modeset import features_from, load_modeset, modeset_fis


@dataclass(frozen=True)
class Residual:
    """What the actuators delivered against what they were asked for, at one sample."""

    delta_raw: np.ndarray
    """The observer's unfiltered offset estimate per actuator, u_delivered - u_d (eq. 21)."""
    u_cmd: np.ndarray
    """The command u_d those deliveries answer to (the controller's previous command)."""
    delta_hat: np.ndarray | None = None
    """The observer's filtered offset estimate, what the stuck modes' controllers compensate."""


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


class FuzzyRecognizer:
    """The paper's recognizer: [dbeta, dalpha_f, kappa_fl] -> Mamdani FIS -> theta_1..8 -> lambda.

    It has no memory: its state is None."""

    name = "fuzzy"

    def __init__(self, fis: FIS | None = None):
        self.fis = fis if fis is not None else modeset_fis(load_modeset())
        if len(self.fis.inputs) != 3 or len(self.fis.outputs) != len(MODES):
            raise ValueError("the fuzzy recognizer needs a FIS with 3 inputs and 8 outputs")

    @classmethod
    def from_modeset(cls, path=None) -> "FuzzyRecognizer":
        return cls(modeset_fis(load_modeset(path)))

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
