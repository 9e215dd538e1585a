"""The reference model R_r = [beta_r, gamma_r, alpha_fr, alpha_rr, kappa_r x4].

From the driver's road-wheel steer delta_d, the speed v, the target speed
v_ref and the road friction mu (docs/model.md, "Reference model"):

    gamma_r  = sat( v delta_d / (L (1 + K v^2)),  c_mu mu g / v )     (linear bicycle, friction bound)
    alpha_fr = m v gamma_r l_r / (L C_f)                               (front axle force of steady turning)
    alpha_rr = m v gamma_r l_f / (L C_r)
    beta_r   = l_r gamma_r / v - alpha_rr                              (rear kinematics, no rear steer)
    F_x      = m k_v (v_ref - v) + F_aero(v)                           (speed holding)
    kappa_ri = (F_x / 4) / C_ki

K is the understeer gradient of the model's own cornering stiffnesses
(``ModelParams.understeer_gradient``) unless one is given.  Below the friction
bound beta_r is the steady-state sideslip of the linear bicycle model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmftc.params import G, VehicleParams
from mmftc.vehicle.model import ModelParams


@dataclass(frozen=True)
class ReferenceConfig:
    """Choices of the reference model."""

    friction_margin: float = 0.85
    """c_mu: the yaw-rate bound is c_mu mu g / v."""
    sideslip: str = "bicycle"
    """'bicycle' (steady-state sideslip of the bounded reference) or 'zero'."""
    speed_gain: float = 1.0
    """k_v of the speed-holding longitudinal demand, 1/s."""
    understeer_gradient: float | None = None
    """K, s²/m²; None takes it from the model's cornering stiffnesses."""

    def __post_init__(self) -> None:
        if not (0.0 < self.friction_margin <= 1.0):
            raise ValueError(f"ReferenceConfig.friction_margin = {self.friction_margin!r} is not allowed: must be in (0, 1]")
        if self.sideslip not in ("bicycle", "zero"):
            raise ValueError(f"ReferenceConfig.sideslip = {self.sideslip!r} is not allowed: must be 'bicycle' or 'zero'")
        if not (self.speed_gain >= 0.0):
            raise ValueError(f"ReferenceConfig.speed_gain = {self.speed_gain!r} is not allowed: must be >= 0")


def aero_drag(v, body: VehicleParams):
    """Aerodynamic drag force, N (positive opposes forward motion)."""
    v = np.asarray(v, dtype=float)
    return 0.5 * body.air_density * body.drag_area * v * np.abs(v)


def longitudinal_demand(v, v_ref, body: VehicleParams, gain: float = 1.0):
    """Total tyre force that holds the target speed: ``m k_v (v_ref - v) + F_aero(v)``, N."""
    return body.m * gain * (np.asarray(v_ref, dtype=float) - np.asarray(v, dtype=float)) + aero_drag(v, body)


def reference(delta_d, v, v_ref, mu, mp: ModelParams, body: VehicleParams,
              cfg: ReferenceConfig | None = None):
    """R_r (shape (..., 8)) for the driver's road-wheel steer ``delta_d`` (rad)."""
    cfg = cfg or ReferenceConfig()
    delta_d = np.asarray(delta_d, dtype=float)
    v = np.maximum(np.asarray(v, dtype=float), mp.v_min)
    K = mp.understeer_gradient() if cfg.understeer_gradient is None else cfg.understeer_gradient
    gamma_lin = v * delta_d / (mp.L * (1.0 + K * v * v))
    bound = cfg.friction_margin * np.asarray(mu, dtype=float) * G / v
    gamma_r = np.clip(gamma_lin, -bound, bound)
    a_fr = mp.m * v * gamma_r * mp.lr / (mp.L * mp.C_af)
    a_rr = mp.m * v * gamma_r * mp.lf / (mp.L * mp.C_ar)
    beta_r = mp.lr * gamma_r / v - a_rr if cfg.sideslip == "bicycle" else np.zeros_like(gamma_r)
    fx = longitudinal_demand(v, v_ref, body, cfg.speed_gain)
    out = np.empty(np.broadcast_shapes(delta_d.shape, v.shape) + (8,))
    out[..., 0] = beta_r
    out[..., 1] = gamma_r
    out[..., 2] = a_fr
    out[..., 3] = a_rr
    out[..., 4:8] = (np.asarray(fx)[..., None] / 4.0) / np.asarray(mp.C_k)
    return out
