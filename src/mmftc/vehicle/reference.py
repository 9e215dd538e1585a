"""The reference model R_r = [beta_r, gamma_r, alpha_fr, alpha_rr, kappa_r x4].

From the driver's road-wheel steer delta_d, the speed v, the target speed
v_ref and the road friction mu (docs/model.md, "Reference model"):

    gamma_r  = sat( v delta_d / (L (1 + K v^2)),  c_mu mu g / v )     (linear bicycle, friction bound)
    alpha_fr : the front axle's tyres give m v gamma_r l_r / L         (the force of steady turning)
    alpha_rr : the rear axle's tyres give m v gamma_r l_f / L
    beta_r   = min(1, mu)^2 (l_r gamma_r / v - alpha_rr)               (rear kinematics, no rear steer;
                                                                        friction-scaled, ReferenceConfig.sideslip)
    F_x      = m k_v (v_ref - v) + F_aero(v)                           (speed holding)
    kappa_ri = (F_x / 4) / C_ki

K is the understeer gradient of the model's own cornering stiffnesses
(``ModelParams.understeer_gradient``) unless one is given.  The slip angles come
from inverting the Magic Formula at the steady-state wheel loads (default), or,
with ``slip_angles='linear'``, from the cornering stiffnesses of eq. (6) -- then
beta_r is exactly the steady-state sideslip of the linear bicycle model (at mu >= 1, or with sideslip='bicycle').
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmftc._jit import use_compiled
from mmftc.params import G, TyreParams, Vehicle, VehicleParams
from mmftc.vehicle import kernels
from mmftc.vehicle.model import ModelParams
from mmftc.vehicle.plant import quasi_static_loads
from mmftc.vehicle.tyre import magic_formula, magic_formula_slope, peak_slip, slip_stiffness


@dataclass(frozen=True)
class ReferenceConfig:
    """Choices of the reference model."""

    friction_margin: float = 0.85
    """c_mu: the yaw-rate bound is c_mu mu g / v."""
    sideslip: str = "friction"
    """'friction' (the default): the steady-state sideslip of the bounded reference's bicycle model
    times min(1, mu)^2, so on dry roads the bicycle's and on a slippery road little: there a steady
    turn's sideslip is large (a force takes 1/mu times the slip angle in mmftc's tyre), no car builds
    it in a transient, and following it rotates the car to more sideslip than no control gives
    (docs/safety.md); 'bicycle': the steady-state sideslip on every road; 'zero'."""
    speed_gain: float = 1.0
    """k_v of the speed-holding longitudinal demand, 1/s."""
    understeer_gradient: float | None = None
    """K, s²/m²; None takes it from the model's cornering stiffnesses."""
    slip_angles: str = "tyre"
    """How alpha_fr, alpha_rr are found from the axle forces of the steady turn: 'tyre' inverts the
    Magic Formula at the steady-state loads (the slip angles the real tyres need), 'linear'
    divides by the cornering stiffnesses of eq. (6)."""

    def __post_init__(self) -> None:
        if not (0.0 < self.friction_margin <= 1.0):
            raise ValueError(f"ReferenceConfig.friction_margin = {self.friction_margin!r} is not allowed: "
                             "must be in (0, 1]")
        if self.sideslip not in ("bicycle", "zero", "friction"):
            raise ValueError(f"ReferenceConfig.sideslip = {self.sideslip!r} is not allowed: must be 'bicycle', "
                             "'zero' or 'friction'")
        if self.slip_angles not in ("tyre", "linear"):
            raise ValueError(f"ReferenceConfig.slip_angles = {self.slip_angles!r} is not allowed: "
                             "must be 'tyre' or 'linear'")
        if not (self.speed_gain >= 0.0):
            raise ValueError(f"ReferenceConfig.speed_gain = {self.speed_gain!r} is not allowed: must be >= 0")


def aero_drag(v, body: VehicleParams):
    """Aerodynamic drag force, N (positive opposes forward motion)."""
    v = np.asarray(v, dtype=float)
    return 0.5 * body.air_density * body.drag_area * v * np.abs(v)


def longitudinal_demand(v, v_ref, body: VehicleParams, gain: float = 1.0):
    """Total tyre force that holds the target speed: ``m k_v (v_ref - v) + F_aero(v)``, N."""
    return body.m * gain * (np.asarray(v_ref, dtype=float) - np.asarray(v, dtype=float)) + aero_drag(v, body)


def speed_hold_torques(v: float, v_ref: float, vehicle: Vehicle, gain: float = 1.0) -> np.ndarray:
    """Equal wheel torques that hold the target speed: ``r (F_x/4 + f_r Fz_i)``, clipped, N·m.

    F_x is :func:`longitudinal_demand`.
    """
    b = vehicle.body
    fx = float(longitudinal_demand(v, v_ref, b, gain))
    t = b.r * (fx / 4.0 + b.rolling_resistance * np.asarray(b.static_loads()))
    lim = vehicle.limits.torque_max
    return np.clip(t, -lim, lim)


def axle_slip_angle(force, tyre: TyreParams, fz_pair, mu, compiled: bool | None = None):
    """The slip angle at which two tyres with loads ``fz_pair`` (..., 2) give ``force`` together.

    Inverts the pure lateral Magic Formula by Newton's method from the linear guess; on the
    concave rising branch the iterates approach from below.  Forces beyond the peak give the
    peak slip angle.  On the compiled path (``mmftc._jit.use_compiled(compiled)``; None: the
    global switch) ``kernels.axle_slip_angles`` runs the same iteration element by element (it
    runs every control step; equal to the numpy path here to 1e-15, tested).
    """
    lat = tyre.lateral
    if use_compiled(compiled):
        fz_pair = np.asarray(fz_pair, dtype=float)
        f, f1, f2, m = np.broadcast_arrays(np.asarray(force, dtype=float), fz_pair[..., 0], fz_pair[..., 1],
                                           np.asarray(mu, dtype=float) * lat.D / tyre.mu)
        out = np.empty(f.size)
        kernels.axle_slip_angles(kernels.mf_block(lat), 0, np.ascontiguousarray(f).ravel(),
                                 np.ascontiguousarray(f1).ravel(), np.ascontiguousarray(f2).ravel(),
                                 np.ascontiguousarray(m).ravel(), out)
        return out.reshape(f.shape) if f.shape else np.float64(out[0])
    mu_lat = np.asarray(mu, dtype=float) * lat.D / tyre.mu
    fz = np.asarray(fz_pair, dtype=float)
    target = np.abs(np.asarray(force, dtype=float))
    a_pk = np.min(peak_slip(lat, fz), axis=-1)
    c0 = np.sum(slip_stiffness(lat, fz, mu_lat[..., None]), axis=-1)
    a = np.minimum(target / np.maximum(c0, 1e-9), a_pk)
    for _ in range(12):
        f = np.sum(magic_formula(a[..., None], lat, fz, mu_lat[..., None]), axis=-1) - target
        df = np.sum(magic_formula_slope(a[..., None], lat, fz, mu_lat[..., None]), axis=-1)
        a_new = np.clip(a - f / np.maximum(df, 1e-9), 0.0, a_pk)
        done = np.all(np.abs(a_new - a) <= 1e-15)
        a = a_new
        if done:        # converged (quadratically): further iterations change nothing
            break
    return np.sign(force) * a


def reference(delta_d, v, v_ref, mu, mp: ModelParams, body: VehicleParams,
              cfg: ReferenceConfig | None = None, tyre: TyreParams | None = None):
    """R_r (shape (..., 8)) for the driver's road-wheel steer ``delta_d`` (rad).

    ``tyre`` is needed for ``slip_angles='tyre'`` (without it the linear reading is used).
    """
    cfg = cfg or ReferenceConfig()
    delta_d = np.asarray(delta_d, dtype=float)
    v = np.maximum(np.asarray(v, dtype=float), mp.v_min)
    K = mp.understeer_gradient() if cfg.understeer_gradient is None else cfg.understeer_gradient
    gamma_lin = v * delta_d / (mp.L * (1.0 + K * v * v))
    bound = cfg.friction_margin * np.asarray(mu, dtype=float) * G / v
    gamma_r = np.clip(gamma_lin, -bound, bound)
    f_front = mp.m * v * gamma_r * mp.lr / mp.L
    f_rear = mp.m * v * gamma_r * mp.lf / mp.L
    if cfg.slip_angles == "tyre" and tyre is not None:
        fz = quasi_static_loads(0.0 * v, v * gamma_r, body)
        a_fr = axle_slip_angle(f_front, tyre, fz[..., 0:2], mu)
        a_rr = axle_slip_angle(f_rear, tyre, fz[..., 2:4], mu)
    else:
        a_fr = f_front / mp.C_af
        a_rr = f_rear / mp.C_ar
    if cfg.sideslip == "zero":
        beta_r = np.zeros_like(gamma_r)
    else:
        beta_r = mp.lr * gamma_r / v - a_rr
        if cfg.sideslip == "friction":
            beta_r = beta_r * np.minimum(np.asarray(mu, dtype=float), 1.0) ** 2
    fx = longitudinal_demand(v, v_ref, body, cfg.speed_gain)
    out = np.empty(np.broadcast_shapes(delta_d.shape, v.shape) + (8,))
    out[..., 0] = beta_r
    out[..., 1] = gamma_r
    out[..., 2] = a_fr
    out[..., 3] = a_rr
    out[..., 4:8] = (np.asarray(fx)[..., None] / 4.0) / np.asarray(mp.C_k)
    return out
