"""Operating status recognizers: features -> weights lambda_t of the eight typical modes (eq. 10).

Every recognizer has one interface::

    recognizer.reset()
    rec = recognizer.recognize(obs)      # rec.lambdas: 8 weights, sum 1, each in [0, 1]

so another recognizer (one based on model residuals, say) can take the fuzzy one's place
in the MMFTCS without touching the rest.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from mmftc.modeset import MODES, features_from, load_modeset, modeset_fis
from mmftc.recognizer.fuzzy import FIS


@dataclass(frozen=True)
class Recognition:
    lambdas: np.ndarray
    """Weights of modes 1..8, eq. (10)."""
    features: np.ndarray
    """The inputs the recognizer used."""
    info: dict = field(default_factory=dict)

    @property
    def mode(self) -> int:
        """argmax lambda as a mode number."""
        return int(MODES[int(np.argmax(self.lambdas))])


@runtime_checkable
class Recognizer(Protocol):
    name: str

    def reset(self) -> None: ...

    def recognize(self, obs) -> Recognition: ...


def normalise(theta) -> np.ndarray:
    """lambda_t = theta_t / sum theta (eq. 10); uniform if every theta is zero."""
    theta = np.clip(np.asarray(theta, dtype=float), 0.0, None)
    s = theta.sum(axis=-1, keepdims=True)
    n = theta.shape[-1]
    return np.where(s > 0, theta / np.where(s > 0, s, 1.0), 1.0 / n)


class FuzzyRecognizer:
    """The paper's recognizer: [dbeta, dalpha_f, kappa_fl] -> Mamdani FIS -> theta_1..8 -> lambda."""

    name = "fuzzy"

    def __init__(self, fis: FIS | None = None):
        self.fis = fis if fis is not None else modeset_fis(load_modeset())
        if len(self.fis.inputs) != 3 or len(self.fis.outputs) != len(MODES):
            raise ValueError("the fuzzy recognizer needs a FIS with 3 inputs and 8 outputs")

    @classmethod
    def from_modeset(cls, path=None) -> "FuzzyRecognizer":
        return cls(modeset_fis(load_modeset(path)))

    def reset(self) -> None:
        """The fuzzy recognizer has no memory."""

    def weights(self, features) -> np.ndarray:
        """lambda (batch, 8) for features (batch, 3); raises ValueError for non-finite features."""
        res = self.fis.evaluate(np.atleast_2d(features))
        return normalise(res.outputs)

    def recognize(self, obs) -> Recognition:
        f = features_from(obs.x, obs.ref)
        res = self.fis.evaluate(f)
        lam = normalise(res.outputs)
        return Recognition(lambdas=lam, features=f,
                           info={"rules_fired": float((res.firing > 0).sum()),
                                 "no_rule_fired": float(not res.fired.all())})
