"""A vehicle's derived quantities (what ``mmftc vehicle`` prints under ``[derived]``): static loads,
the tyres' peak slip and stiffnesses, the linear bicycle model's understeer gradient, characteristic
speed and steady yaw-rate gains, and the roll model's gradient and natural frequency.

Linear bicycle model (eqs. 1, 2 and 6 at static loads, tyre slopes at zero slip)::

    K       = m / L^2 (l_r / C_f - l_f / C_r)               understeer gradient, s^2/m^2
    gamma   = v delta_f / (L (1 + K v^2))                   steady yaw rate
    v_char  = 1 / sqrt(K)                                   (K > 0): the yaw-rate gain is largest there

Roll (the plant's roll equation, ``Ix phi'' = m_s h_s a_y - (K_phi - m_s g h_s) phi - C_phi phi'``)::

    phi / a_y = m_s h_s / (K_phi - m_s g h_s)               steady roll per lateral acceleration
    f_roll    = sqrt((K_phi - m_s g h_s) / I_x) / (2 pi)    undamped natural frequency, Hz
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mmftc.params import G, Vehicle
from mmftc.vehicle.model import ModelParams
from mmftc.vehicle.tyre import peak_slip

YAW_GAIN_SPEEDS: tuple[float, ...] = (10.0, 20.0, 30.0)
"""The speeds, m/s, of :attr:`VehicleSummary.yaw_rate_gains` by default."""


@dataclass(frozen=True)
class VehicleSummary:
    """The derived quantities of one vehicle (SI units; ``*_deg_per_g``: degrees per g)."""

    static_loads: tuple[float, float, float, float]
    """Each wheel's static vertical load (fl, fr, rl, rr), N."""
    front_weight_share: float
    """Share of the weight on the front axle, l_r / L."""
    peak_slip_front: float
    """Lateral peak slip angle of a front tyre at its static load, rad."""
    peak_slip_rear: float
    """Lateral peak slip angle of a rear tyre at its static load, rad."""
    C_af: float
    """Front axle cornering stiffness, N/rad (eq. 6)."""
    C_ar: float
    """Rear axle cornering stiffness, N/rad (eq. 6)."""
    C_k: tuple[float, float, float, float]
    """Each wheel's longitudinal slip stiffness, N (eq. 4)."""
    wheelbase: float
    """L = l_f + l_r, m."""
    understeer_gradient: float
    """K, s^2/m^2 (positive: understeer)."""
    characteristic_speed: float | None
    """1 / sqrt(K), m/s; None where K <= 0 (neutral steer or oversteer: no such speed)."""
    yaw_rate_gains: tuple[tuple[float, float], ...]
    """(v, gamma / delta_f) at each speed asked for, 1/s."""
    roll_gradient: float
    """Steady roll angle per lateral acceleration, rad / (m/s^2)."""
    roll_frequency: float
    """Undamped natural frequency of the roll, Hz."""

    @property
    def understeer_deg_per_g(self) -> float:
        """K L: the extra steer per lateral acceleration, in degrees per g."""
        return math.degrees(self.understeer_gradient * self.wheelbase) * G

    @property
    def roll_gradient_deg_per_g(self) -> float:
        """The roll gradient in degrees per g."""
        return math.degrees(self.roll_gradient) * G

    def yaw_rate_gain(self, v: float) -> float:
        """Steady yaw rate per front steer angle at speed v, v / (L (1 + K v^2)), 1/s."""
        return yaw_rate_gain(v, self.wheelbase, self.understeer_gradient)


def yaw_rate_gain(v: float, L: float, K: float) -> float:
    """The linear bicycle model's steady gamma / delta_f at speed v, wheelbase L and understeer
    gradient K, 1/s."""
    return v / (L * (1 + K * v * v))


def vehicle_summary(vehicle: Vehicle, speeds: tuple[float, ...] = YAW_GAIN_SPEEDS) -> VehicleSummary:
    """The derived quantities of ``vehicle`` at its tyre set's nominal friction (``speeds``: where
    the yaw-rate gains are given)."""
    b = vehicle.body
    mp = ModelParams.from_vehicle(vehicle)
    fz = b.static_loads()
    K = mp.understeer_gradient()
    msh = b.m_sprung * b.h_s
    stiffness = b.K_roll - msh * G
    return VehicleSummary(
        static_loads=fz,
        front_weight_share=b.lr / b.L,
        peak_slip_front=float(peak_slip(vehicle.tyre.lateral, fz[0])),
        peak_slip_rear=float(peak_slip(vehicle.tyre.lateral, fz[2])),
        C_af=mp.C_af,
        C_ar=mp.C_ar,
        C_k=mp.C_k,
        wheelbase=mp.L,
        understeer_gradient=K,
        characteristic_speed=1 / math.sqrt(K) if K > 0 else None,
        yaw_rate_gains=tuple((float(v), yaw_rate_gain(float(v), mp.L, K)) for v in speeds),
        roll_gradient=msh / stiffness,
        roll_frequency=math.sqrt(stiffness / b.Ix) / (2 * math.pi),
    )


__all__ = ["VehicleSummary", "YAW_GAIN_SPEEDS", "vehicle_summary", "yaw_rate_gain"]
