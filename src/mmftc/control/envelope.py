"""The stable handling envelope every LQR-MPC keeps and the MMFTCS's supervisor checks.

Four limits on the predicted state x = [beta, gamma, alpha_f, alpha_r, kappa x4] (docs/safety.md
gives each one's source):

* ``|beta| <= beta_lim``: the body sideslip a driver can still recover (ESC practice; the
  metrics' stable range is 5 deg, the default keeps 1 deg of margin to it);
* ``|gamma| <= yaw_rate_margin * mu g / v``: the yaw rate of a steady turn at the friction limit
  (a_y = v gamma <= mu g), the bound of Beal and Gerdes's safe handling envelope and of ESC
  reference models;
* ``|alpha_f|, |alpha_r| <= alpha_lim(mu)``: ``alpha_fraction`` of the slip angle of the lateral
  force's peak at that friction, at most the stable slip angle; the rear axle's bound is Beal and
  Gerdes's sideslip bound beta_max = tan(alpha_r,peak) + l_r gamma / v written in slip-angle form;
* ``|kappa| <= kappa_lim(mu)``: ``kappa_fraction`` of the slip ratio of the longitudinal force's
  peak at that friction, at most ``kappa_margin`` of the stable slip ratio;
* and on the commands, each wheel's delivered torque at most what its tyre can pass on at the
  friction (the friction ellipse's longitudinal share left by the cornering force, from the
  measured accelerations): a hard bound, ``torque_limits``.

The peaks are found on the control model's own tyre (the vehicle's Magic Formula set) at the road
friction the controller is told.  In mmftc's tyre the road's mu scales the peak force and the slip
stiffness alike, so the peak slips do not move with mu and the slip limits stay at the stable
ranges; a tyre model whose peak moves with mu moves them.

One home: :class:`EnvelopeConfig` (the settings, validated), :meth:`EnvelopeConfig.limits` (the
eight limits at a friction and speed, cached by the bank) and :func:`violation` (how far a
predicted trajectory leaves them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mmftc.params import G, Vehicle
from mmftc.vehicle.plant import quasi_static_loads
from mmftc.vehicle.tyre import magic_formula

BETA_LIM_MAX_DEG = 30.0
"""The largest sideslip limit accepted, deg (beyond it no car is recoverable)."""


def _check(name: str, value, lo: float, hi: float, lo_open: bool = True) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        lo_s = f"> {lo:g}" if lo_open else f">= {lo:g}"
        raise ValueError(f"EnvelopeConfig.{name} = {value!r} is not allowed: "
                         f"must be a finite number {lo_s} and <= {hi:g}")


@dataclass(frozen=True)
class EnvelopeConfig:
    """Settings of the stable handling envelope (module docstring)."""

    enabled: bool = True
    """Keep the envelope in every LQR-MPC (soft, with slack) and let the supervisor check it.  False:
    the QPs keep only the stable slip ranges of ``StabilityLimits`` (the behaviour before)."""
    beta_lim_deg: float = 4.0
    """|beta| limit, deg (the stable range of the metrics is 5 deg: 1 deg of margin)."""
    yaw_rate_margin: float = 1.0
    """gamma_lim = yaw_rate_margin * mu g / v."""
    alpha_fraction: float = 1.0
    """alpha_lim = min(stable slip angle, alpha_fraction * peak slip angle at mu)."""
    kappa_fraction: float = 0.5
    """kappa_lim = min(kappa_margin * stable slip ratio, kappa_fraction * peak slip ratio at mu)."""
    kappa_margin: float = 0.9
    """Share of the stable slip ratio the QP keeps as its limit (a wheel predicted at the stable
    range's edge has crossed it between samples)."""
    torque_friction: float = 0.7
    """Each wheel's torque (what its motor delivers) at most this share of what its tyre can pass on
    at the friction: r sqrt((mu F_z)^2 - F_y^2) plus its rolling resistance, the loads and lateral
    forces from the measured accelerations (the friction ellipse; a traction-control limit).  The
    linear model's slip-ratio prediction does not see a tyre whose grip the cornering force has
    used up; this bound does.  0.7: the loads and forces are quasi-static estimates (measured:
    on faults-lowmu's split-mu lane change with the front steer dead 1.0 let a wheel reach a slip
    ratio of 0.12 and 0.8 kept it at 0.076; on faults-offnominal's 50 km/h lane change with the
    front steer stuck 0.8 let one reach 0.113 and 0.7 kept it at 0.045; docs/safety.md)."""

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"EnvelopeConfig.enabled = {self.enabled!r} is not allowed: must be true or false")
        _check("beta_lim_deg", self.beta_lim_deg, 0.0, BETA_LIM_MAX_DEG)
        _check("yaw_rate_margin", self.yaw_rate_margin, 0.0, 2.0)
        _check("alpha_fraction", self.alpha_fraction, 0.0, 1.0)
        _check("kappa_fraction", self.kappa_fraction, 0.0, 1.0)
        _check("kappa_margin", self.kappa_margin, 0.0, 1.0)
        _check("torque_friction", self.torque_friction, 0.0, 2.0)

    def limits(self, vehicle: Vehicle, mu: float, v: float) -> np.ndarray:
        """(8,) the limits on |beta|, |gamma|, |alpha_f|, |alpha_r|, |kappa| x4 at friction mu and
        speed v (SI).  Disabled: the stable ranges on the slips, none (inf) on beta and gamma."""
        st = vehicle.stability
        if not self.enabled:
            return np.r_[np.inf, np.inf, st.slip_angle_front, st.slip_angle_rear, np.full(4, st.slip_ratio)]
        mu = max(float(mu), 1e-3)
        a_pk, k_pk = peak_slips(vehicle, round(mu, 3))
        gam = self.yaw_rate_margin * mu * G / max(float(v), 1.0)
        a_f = min(st.slip_angle_front, self.alpha_fraction * a_pk)
        a_r = min(st.slip_angle_rear, self.alpha_fraction * a_pk)
        kap = min(self.kappa_margin * st.slip_ratio, self.kappa_fraction * k_pk)
        return np.r_[math.radians(self.beta_lim_deg), gam, a_f, a_r, np.full(4, kap)]


    def torque_limits(self, vehicle: Vehicle, ax: float, ay: float, mu4, share: float | None = None) -> np.ndarray:
        """(4,) the largest wheel torques the tyres pass on at the accelerations (ax, ay) and the
        wheels' friction mu4 (``torque_friction``; module docstring), at most the motors' limit.
        The numpy reference; the bank's compiled path runs ``vehicle.kernels.torque_limits``, the
        same to round-off (tested).  ``share``: instead of ``torque_friction`` (the supervisor's)."""
        b = vehicle.body
        tmax = vehicle.limits.torque_max
        if not self.enabled:
            return np.full(4, tmax)
        fz = np.maximum(quasi_static_loads(ax, ay, b), 0.0)
        fy_axle = b.m * float(ay) * np.array([b.lr, b.lr, b.lf, b.lf]) / (b.lf + b.lr)
        cap = np.asarray(mu4, dtype=float) * fz
        pair = np.array([cap[0] + cap[1], cap[0] + cap[1], cap[2] + cap[3], cap[2] + cap[3]])
        fy = fy_axle * cap / np.maximum(pair, 1.0)        # an axle's tyres share it by their grip
        fx = np.sqrt(np.maximum(cap * cap - fy * fy, (0.2 * cap) ** 2))
        c = self.torque_friction if share is None else float(share)
        t = c * b.r * fx + b.r * b.rolling_resistance * fz
        return np.minimum(t, tmax)


@lru_cache(maxsize=256)
def _peak(mf, fz: float, mu: float) -> float:
    """The slip (rad or ratio) of the pure-slip Magic Formula's force peak at load fz and friction mu:
    a fine grid and a parabola through the best three points."""
    x = np.linspace(1e-4, 1.0, 4001)
    f = magic_formula(x, mf, fz, mu)
    i = int(np.argmax(f))
    if 0 < i < len(x) - 1:
        y0, y1, y2 = f[i - 1], f[i], f[i + 1]
        den = y0 - 2.0 * y1 + y2
        if den < 0.0:
            return float(x[i] + 0.5 * (y0 - y2) / den * (x[1] - x[0]))
    return float(x[i])


def peak_slips(vehicle: Vehicle, mu: float) -> tuple[float, float]:
    """(slip angle, slip ratio) of the lateral and longitudinal force peaks of the vehicle's tyre at
    the mean static wheel load and road friction mu (the scaling of ``tyre.combined_forces``)."""
    tyre = vehicle.tyre
    fz = float(np.mean(vehicle.body.static_loads()))
    lat, lon = tyre.lateral, tyre.longitudinal
    return (_peak(lat, fz, mu * lat.D / tyre.mu), _peak(lon, fz, mu * lon.D / tyre.mu))


def violation(X: np.ndarray, lims: np.ndarray) -> np.ndarray:
    """How far predicted states leave the envelope: max over the rows of (|x_i| - lim_i) / lim_i,
    per trajectory (X (..., rho, 8)); <= 0 inside."""
    rel = (np.abs(X) - lims) / lims
    return rel.reshape(rel.shape[:-2] + (-1,)).max(axis=-1)
