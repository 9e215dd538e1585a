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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mmftc.faults import MODES, MOTOR_LOE_SIGMA, MOTOR_STUCK_DELTA, STEER_LOE_SIGMA, STEER_STUCK_DELTA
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


class ResidualRecognizer:
    """Its state is the smoothed misfits of the three hypotheses, per group (steering, motors)."""

    name = "residual"

    def __init__(self, config: ResidualConfig | None = None):
        self.config = config or ResidualConfig()

    def initial_state(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        return ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))

    def degrees(self, state, residual, u_cmd):
        """Matching degrees of the three hypotheses of each group, and the new smoothed misfits.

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
        for (i0, i1, sig, dl, sc), E in zip(groups, state):
            e = [0.0, 0.0, 0.0]
            for i in range(i0, i1):
                e[0] += (r[i] / sc) ** 2
                e[1] += ((r[i] - (sig - 1.0) * u[i]) / sc) ** 2
                e[2] += ((r[i] - dl) / sc) ** 2
            En = tuple((1.0 - b) * E[h] + b * e[h] for h in range(3))
            lo = min(En)
            new.append(En)
            deg.append([prior[h] * math.exp(-0.5 * (En[h] - lo)) for h in range(3)])
        return deg, tuple(new)

    def recognize(self, state, obs, residual: Residual | None) -> tuple[Recognition, tuple]:
        if residual is None:
            return Recognition(lambdas=uniform_weights(), features=np.zeros(0), info={"residual": 0.0}), state
        (ds, dm), state = self.degrees(state, residual.delta_raw, residual.u_cmd)
        theta = np.array([ds[s] * (max(dm[0], dm[1]) if m is None else dm[m])
                          for s, m in (_MODE_HYP[t] for t in MODES)])
        return Recognition(lambdas=normalise(theta), features=np.concatenate([residual.delta_raw, residual.u_cmd]),
                           info={"residual": 1.0}), state
