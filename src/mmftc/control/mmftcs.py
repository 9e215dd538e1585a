"""The MMFTCS (Fig. 2 of the paper): operating status recognizer + the bank of eight LQR-MPCs
+ the weighted output u = sum_t lambda_t u_t (eq. 23), saturated to the actuator limits.

Every sample: the bank linearises once and the observer updates; the recognizer gives
lambda_1..8 (first-order filtered, ``weight_filter``); all eight LQR-MPCs solve (each with its own sigma and, for the stuck
modes, the observer's offset estimate); the command is their weighted sum.  Blending
all eight is exact; nothing is skipped.

Two recognizers can sit in it (``recognizer=``): ``"fuzzy"``, the paper's (the three
tracking-error features and the Mamdani system of the measured mode set), and
``"residual"``, matching what the actuators deliver (``recognizer/residual.py``).
"""

from __future__ import annotations

import numpy as np

from mmftc.control.base import Observation, register_controller
from mmftc.control.baselines import _BankController
from mmftc.control.bank import BankConfig
from mmftc.modeset import MODES
from mmftc.params import Vehicle


def make_recognizer(kind: str):
    if kind == "fuzzy":
        from mmftc.recognizer.recognizer import FuzzyRecognizer
        return FuzzyRecognizer()
    if kind == "residual":
        from mmftc.recognizer.residual import ResidualRecognizer
        return ResidualRecognizer()
    raise ValueError(f"recognizer = {kind!r} is not allowed: must be 'fuzzy' or 'residual'")


class _Recognising(_BankController):
    """A bank controller that runs a recognizer every sample (after the observer update)."""

    def __init__(self, vehicle: Vehicle, Ts: float, recognizer: str = "residual",
                 config: BankConfig | None = None):
        self.recognizer = make_recognizer(recognizer) if isinstance(recognizer, str) else recognizer
        self._lam = np.full(len(MODES), 1.0 / len(MODES))
        super().__init__(vehicle, Ts, config)

    def reset(self) -> None:
        super().reset()
        self.recognizer.reset()

    def observe(self, obs: Observation, ost) -> None:
        residual = None if ost is None else (ost.delta_raw, np.asarray(obs.u_prev, dtype=float))
        if hasattr(self.recognizer, "degrees"):
            rec = self.recognizer.recognize(obs, residual)
        else:
            rec = self.recognizer.recognize(obs)
        self._lam = rec.lambdas

    def lambda_info(self) -> dict:
        return {f"lambda_{m}": float(v) for m, v in zip(MODES, self._lam)}


class MMFTCSController(_Recognising):
    """The MMFTCS.  ``weight_filter`` a in (0, 1]: the blend weights follow the recognizer's by
    lambda <- (1 - a) lambda + a lambda_recognized (still summing to 1), so that when the
    recognizer's degrees switch sharply the blended command moves over a few samples instead of
    jumping (a = 1: no filter)."""

    name = "mmftcs"

    def __init__(self, vehicle: Vehicle, Ts: float, recognizer: str = "residual",
                 config: BankConfig | None = None, weight_filter: float = 0.6):
        if not (0.0 < weight_filter <= 1.0):
            raise ValueError(f"weight_filter = {weight_filter!r} is not allowed: must be in (0, 1]")
        self.weight_filter = weight_filter
        super().__init__(vehicle, Ts, recognizer, config)

    def reset(self) -> None:
        super().reset()
        self._lam_f = None

    def observe(self, obs: Observation, ost) -> None:
        super().observe(obs, ost)
        raw = self._lam
        self._lam = raw if self._lam_f is None else (1.0 - self.weight_filter) * self._lam_f + self.weight_filter * raw
        self._lam_f = self._lam

    def select(self, obs):
        return list(MODES)

    def combine(self, obs, results):
        lam = self._lam
        u = np.zeros(6)
        for m, w in zip(MODES, lam):
            u += w * results[m].u
        umax = np.asarray(self.vehicle.limits.u_max)
        u = np.clip(u, -umax, umax)
        status = max(r.status for r in results.values())
        info = self.lambda_info()
        info.update({"mode_used": float(MODES[int(np.argmax(lam))]),
                     "slack": float(sum(w * results[m].slack for m, w in zip(MODES, lam)))})
        return u, status, info


class RecognisingHardSwitch(_Recognising):
    """The bank with the recognizer's single most likely mode, switched hard (no blend)."""

    name = "hard-switch"

    def select(self, obs):
        return [int(MODES[int(np.argmax(self._lam))])]

    def combine(self, obs, results):
        u, status, info = super().combine(obs, results)
        info.update(self.lambda_info())
        return u, status, info


@register_controller("mmftcs", "the MMFTCS: eight LQR-MPCs blended by the weights of the residual recognizer (eq. 23)")
def _mmftcs(vehicle: Vehicle, Ts: float) -> MMFTCSController:
    return MMFTCSController(vehicle, Ts, "residual")


@register_controller("mmftcs-fuzzy", "the MMFTCS with the paper's fuzzy recognizer on the tracking-error features")
def _mmftcs_fuzzy(vehicle: Vehicle, Ts: float) -> MMFTCSController:
    c = MMFTCSController(vehicle, Ts, "fuzzy")
    c.name = "mmftcs-fuzzy"
    return c


@register_controller("hard-switch", "the bank with the residual recognizer's most likely mode, switched hard (no blend)")
def _hard_switch(vehicle: Vehicle, Ts: float) -> RecognisingHardSwitch:
    return RecognisingHardSwitch(vehicle, Ts, "residual")
