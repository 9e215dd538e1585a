"""The production sensors and the state estimator over one run, as the closed loop uses them
(``[sensors] set = "production"``): what the loop senses at an instant (:class:`Sensed`), the
sensor model's readings of the plant and the estimate from them (:class:`Production`), and the
wheel spin the 8DOF plant's kinematics give for its slip ratios (:func:`wheel_spin`).

``mmftc.sim.loop`` re-exports all three (their earlier home).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from mmftc.params import WHEELS, Vehicle
from mmftc.sensing.estimator import Estimate, EstimatorState, VehicleStateEstimator
from mmftc.sensing.sensors import Readings, SensorModel, SensorSet, Truth, imu_specific_force
from mmftc.vehicle.geometry import wheel_positions
from mmftc.vehicle.plant import IGAMMA, IVX, Plant
from mmftc.vehicle.protocol import PlantProtocol


@dataclass(frozen=True)
class Sensed:
    """The true measured quantities (x, v, ax, ay) and what the controller sees (``*_m``:
    the same with sensor noise, or the same objects when the scenario has no noise; under
    production sensors the state estimate)."""

    x: np.ndarray
    v: float
    ax: float
    ay: float
    x_m: np.ndarray
    v_m: float
    ax_m: float
    ay_m: float
    noisy: bool
    readings: Readings | None = None
    """Production sensors: the readings at this instant."""
    estimate: Estimate | None = None
    """Production sensors: the state estimator's output."""


class SensedScenario(Protocol):
    """What :class:`Production` reads of a scenario (``mmftc.sim.scenario.Scenario`` has it)."""

    @property
    def Ts(self) -> float: ...

    @property
    def vehicle(self) -> Vehicle: ...

    @property
    def design_vehicle(self) -> Vehicle: ...

    @property
    def sensors(self) -> SensorSet: ...

    @property
    def mu_assumed(self) -> float | None: ...

    @property
    def spec(self) -> Any: ...      # its sensors.seed: the seed of the sensor model's noise


class Production:
    """The production sensors and the state estimator over one run (``[sensors] set =
    "production"``): the sensor model's readings of the plant, then the estimate the controllers
    read instead of the exact state.  Every controller sees the same readings and the same
    estimate (the estimator is part of the car, not of a controller)."""

    def __init__(self, scenario: SensedScenario, plant: PlantProtocol):
        self.scenario = scenario
        self._plant = plant
        self.sensors = scenario.sensors
        mu = scenario.mu_assumed
        self.mu: float = float(scenario.design_vehicle.tyre.mu if mu is None else mu)
        """The friction the estimator and the controllers use (``[sensors] mu_assumed``; the scenario
        gives it under production sensors, else the tyre set's nominal)."""
        self.model = SensorModel(self.sensors, scenario.Ts, scenario.spec.sensors.seed)
        # the estimator is the car's software: it knows the car the controllers are designed on
        self.estimator = VehicleStateEstimator(scenario.design_vehicle, scenario.Ts, self.sensors, mu=self.mu)
        names = tuple(plant.state_names)
        self._iw = [names.index(f"w_{w}") for w in WHEELS] if all(f"w_{w}" in names for w in WHEELS) else None
        self._iphi = names.index("phi") if "phi" in names else None
        self._plant_for_kinematics = Plant(scenario.vehicle)
        self.reset()

    def reset(self) -> None:
        self.model.reset()
        self.state: EstimatorState | None = None

    def truth(self, s: np.ndarray, sensed: Sensed, u_act_prev: np.ndarray) -> Truth:
        """The true signals of every channel at this instant."""
        if self._iw is not None:
            w = np.asarray(s, dtype=float)[self._iw]
        else:   # wheel spin from the slip ratios and the wheels' velocities (the 8DOF plant's kinematics)
            w = wheel_spin(self._plant_for_kinematics, sensed.x, sensed.v, u_act_prev)
        phi = float(s[self._iphi]) if self._iphi is not None else 0.0
        ax, ay = imu_specific_force(sensed.ax, sensed.ay, phi)
        return Truth(yaw_rate=np.array([sensed.x[1]]), ax=np.array([ax]), ay=np.array([ay]), wheel_speed=w,
                     steer=np.asarray(u_act_prev[:2], dtype=float),
                     motor_torque=np.asarray(u_act_prev[2:], dtype=float))

    def after_actuation(self, s: np.ndarray, u_act: np.ndarray, mu4: np.ndarray) -> None:
        """The accelerations just after the new actuator outputs took effect (they jump with the
        steer): where the accelerometers' signal over the next period starts."""
        ax, ay = self._plant.accelerations(s, u_act, mu4)
        phi = float(s[self._iphi]) if self._iphi is not None else 0.0
        ax, ay = imu_specific_force(ax, ay, phi)
        self.model.after_actuation({"ax": np.array([ax]), "ay": np.array([ay])})

    def sense(self, t: float, s: np.ndarray, sensed: Sensed, u_act_prev: np.ndarray) -> Sensed:
        """The readings at t and the estimate from them, as what the controller sees."""
        readings = self.model.read(t, self.truth(s, sensed, u_act_prev))
        state = self.estimator.initial_state(readings) if self.state is None else self.state
        est, self.state = self.estimator.step(state, readings)
        return Sensed(sensed.x, sensed.v, sensed.ax, sensed.ay, est.x, est.v, est.ax, est.ay, noisy=True,
                      readings=readings, estimate=est)


def wheel_spin(plant: Plant, x: np.ndarray, v: float, u: np.ndarray) -> np.ndarray:
    """Each wheel's spin, rad/s, that gives the slip ratios x[4:8] at the velocity (v, beta, gamma)
    and the steer in u (inverts ``Plant.wheel_kinematics``)."""
    s = np.zeros(len(plant.state_names))
    s[IVX] = v
    s[IVX + 1] = v * math.tan(float(x[0]))
    s[IGAMMA] = x[1]
    _, _, c, sn = plant.wheel_kinematics(s, np.asarray(u, dtype=float))
    b = plant.vehicle.body
    xw, yw = wheel_positions(b)
    vl = (v - yw * x[1]) * c + (s[IVX + 1] + xw * x[1]) * sn
    den = np.maximum(np.abs(vl), plant.config.v_min)
    return (vl + np.asarray(x[4:8], dtype=float) * den) / b.r


__all__ = ["Production", "Sensed", "SensedScenario", "wheel_spin"]
