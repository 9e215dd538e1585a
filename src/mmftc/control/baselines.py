"""Baseline controllers.

``passive``: no fault tolerance at all.  The driver's steer goes straight to the
front wheels, the rear wheels stay straight, and the four motors share the
force that holds the target speed (plus their rolling-resistance torque).  It
is the open-loop reference every fault-tolerant controller is compared with.
"""

from __future__ import annotations

import numpy as np

from mmftc.control.base import Command, Observation, register_controller
from mmftc.params import Vehicle
from mmftc.vehicle.reference import longitudinal_demand


def speed_hold_torques(v: float, v_ref: float, vehicle: Vehicle, gain: float = 1.0) -> np.ndarray:
    """Equal wheel torques that hold the target speed: ``r (F_x/4 + f_r Fz_i)``, clipped, N·m.

    F_x is :func:`mmftc.vehicle.reference.longitudinal_demand`.
    """
    b = vehicle.body
    fx = float(longitudinal_demand(v, v_ref, b, gain))
    t = b.r * (fx / 4.0 + b.rolling_resistance * np.asarray(b.static_loads()))
    lim = vehicle.limits.torque_max
    return np.clip(t, -lim, lim)


class PassiveController:
    """Driver's steer passed through, speed held by :func:`speed_hold_torques`."""

    name = "passive"

    def __init__(self, vehicle: Vehicle, Ts: float, speed_gain: float = 1.0):
        self.vehicle = vehicle
        self.Ts = Ts
        self.speed_gain = speed_gain

    def reset(self) -> None:
        """Nothing to reset: the passive law has no memory."""

    def step(self, obs: Observation) -> Command:
        lim = self.vehicle.limits
        if not obs.valid:
            return Command(u=np.asarray(obs.u_prev, dtype=float).copy(), status=2)
        u = np.empty(6)
        u[0] = np.clip(obs.delta_driver, -lim.steer_front_max, lim.steer_front_max)
        u[1] = 0.0
        u[2:] = speed_hold_torques(obs.v, obs.v_ref, self.vehicle, self.speed_gain)
        return Command(u=u)


@register_controller("passive", "no fault tolerance: driver's steer to the front wheels, speed held by equal wheel torques")
def _passive(vehicle: Vehicle, Ts: float) -> PassiveController:
    return PassiveController(vehicle, Ts)
