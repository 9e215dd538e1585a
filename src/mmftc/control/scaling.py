"""The one place where states and inputs are scaled before the weights apply (DESIGN.md §3).

The paper's weights (Q = 1e4 I8, R = 10 I8, S = 10 I8, F = 10 I6) only make sense on
variables of comparable size: in SI units F = 10 on torques of hundreds of N·m would
forbid the motors and Q = 1e4 on slip ratios of 0.05 would ignore them.  Every
controller and the observer work on ``x / x_scale`` and ``u / u_scale``.

Default nominal ranges: sideslip and slip angles 5 deg (their stable range), yaw
rate 0.5 rad/s (about mu g / v at 20 m/s on dry asphalt), slip ratios 0.1 (their
stable range); steer angles and torques their actuator limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mmftc.params import Vehicle


@dataclass(frozen=True)
class Scaling:
    x_scale: tuple[float, ...]
    """Nominal range of [beta, gamma, alpha_f, alpha_r, kappa x4]."""
    u_scale: tuple[float, ...]
    """Nominal range of [delta_f, delta_r, T x4]."""

    def __post_init__(self) -> None:
        if len(self.x_scale) != 8 or len(self.u_scale) != 6:
            raise ValueError("Scaling needs 8 state scales and 6 input scales")
        for name, vals in (("x_scale", self.x_scale), ("u_scale", self.u_scale)):
            for i, s in enumerate(vals):
                if not (math.isfinite(s) and s > 0):
                    raise ValueError(f"Scaling.{name}[{i}] = {s!r} is not allowed: must be > 0")

    @classmethod
    def for_vehicle(cls, vehicle: Vehicle, yaw_rate: float = 0.5) -> Scaling:
        st, lim = vehicle.stability, vehicle.limits
        x = (st.sideslip, yaw_rate, st.slip_angle_front, st.slip_angle_rear) + (st.slip_ratio,) * 4
        t = lim.torque_max          # (steer_rear_max, not u_max: an absent rear steer still has a scale)
        return cls(x_scale=x, u_scale=(lim.steer_front_max, lim.steer_rear_max, t, t, t, t))

    @property
    def Sx(self) -> np.ndarray:
        return np.diag(self.x_scale)

    @property
    def Su(self) -> np.ndarray:
        return np.diag(self.u_scale)
