"""The 8DOF plant's equations compiled with numba: the same model as ``plant.py``, line for line.

``plant.py`` is the readable reference (vectorised numpy); this module evaluates exactly the
same equations with scalar loops compiled by numba, which removes numpy's per-call overhead
on these small arrays (about 60x faster per control period).  ``Plant.step`` uses it when numba
is installed (``PlantConfig.compiled``); a test checks that both give the same trajectory
to round-off.  Parameters travel as one flat float64 array built by :func:`pack`.
"""

from __future__ import annotations

import math

import numpy as np

from mmftc._jit import AVAILABLE, njit
from mmftc.params import G, MagicFormula, Vehicle

# parameter layout
_BODY = ("m", "Iz", "Ix", "lf", "lr", "track", "h", "r", "J", "m_unsprung", "h_rc", "K_roll",
         "C_roll", "roll_front_share", "load_transfer_tau", "rolling_resistance", "drag_area",
         "air_density")
N_BODY = len(_BODY)          # 18 (indices 0..17)
I_MS, I_HS, I_L, I_VMIN = 18, 19, 20, 21
I_FZ = 22                    # 4 static loads 22..25
I_LON = 26                   # 9 per Magic Formula: B C D E pK1 pK2 pK3 Fz0 peak_slip
I_LAT = I_LON + 9
I_TMU = I_LAT + 9            # the tyre set's nominal mu
N_PARAMS = I_TMU + 1
RR_SPEED = 0.25


def _mf(mf: MagicFormula) -> list[float]:
    return [mf.B, mf.C, mf.D, mf.E, mf.pK1, mf.pK2, mf.pK3, mf.Fz0, mf.peak_slip]


def pack(vehicle: Vehicle, v_min: float) -> np.ndarray:
    b = vehicle.body
    p = [float(getattr(b, n)) for n in _BODY]
    p += [b.m_sprung, b.h_s, b.L, float(v_min)]
    p += list(b.static_loads())
    p += _mf(vehicle.tyre.longitudinal) + _mf(vehicle.tyre.lateral) + [vehicle.tyre.mu]
    out = np.array(p, dtype=np.float64)
    assert out.shape == (N_PARAMS,)
    return out


@njit(cache=True)
def _bfac(p, o, fz):
    dfz = (fz - p[o + 7]) / p[o + 7]
    k = (p[o + 4] + p[o + 5] * dfz) * math.exp(p[o + 6] * dfz)
    return max(k / (p[o + 1] * p[o + 2]), 0.05 * p[o])


@njit(cache=True)
def _magic(x, p, o, fz, mu):
    fz = max(fz, 0.0)
    bx = _bfac(p, o, fz) * x
    return mu * fz * math.sin(p[o + 1] * math.atan(bx - p[o + 3] * (bx - math.atan(bx))))


@njit(cache=True)
def derivatives(s, u, mu, p, ds):
    """ds/dt of the 8DOF model for one vehicle (writes into ds)."""
    m, Iz, Ix, lf, lr, tw, h, r, J = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], p[8]
    mu_, hrc, Kr, Cr, eps, tau, fr, cda, rho = p[9], p[10], p[11], p[12], p[13], p[14], p[15], p[16], p[17]
    ms, hs, L, vmin = p[I_MS], p[I_HS], p[I_L], p[I_VMIN]
    vx, vy, gam, phi, phid = s[3], s[4], s[5], s[6], s[7]
    ax_f, ay_f = s[12], s[13]
    roll_moment = Kr * phi + Cr * phid
    fx_sum = 0.0
    fy_sum = 0.0
    mz = 0.0
    for i in range(4):
        front = i < 2
        xi = lf if front else -lr
        yi = 0.5 * tw if (i % 2 == 0) else -0.5 * tw
        side = -1.0 if (i % 2 == 0) else 1.0
        # vertical load (wheel_loads)
        e = eps if front else 1.0 - eps
        share = (lr if front else lf) / L
        lateral = (e * roll_moment + ms * ay_f * share * hrc + 2.0 * mu_ * ay_f * r) / tw
        longi = m * ax_f * h / (2.0 * L) * (-1.0 if front else 1.0)
        fz = max(p[I_FZ + i] + longi + side * lateral, 0.0)
        # kinematics
        d = u[0] if front else u[1]
        vxi = vx - yi * gam
        vyi = vy + xi * gam
        c = math.cos(d)
        sn = math.sin(d)
        vl = vxi * c + vyi * sn
        vt = -vxi * sn + vyi * c
        den = max(abs(vl), vmin)
        kappa = (s[8 + i] * r - vl) / den
        alpha = -math.atan(vt / den)
        # combined forces (tyre.combined_forces)
        kpk = p[I_LON + 8] * p[I_LON] / _bfac(p, I_LON, fz)
        apk = p[I_LAT + 8] * p[I_LAT] / _bfac(p, I_LAT, fz)
        sx = kappa / kpk
        sy = alpha / apk
        rr = max(math.sqrt(sx * sx + sy * sy), 1e-12)
        mui = mu[i]
        fxw = _magic(rr * kpk, p, I_LON, fz, mui * p[I_LON + 2] / p[I_TMU]) * (sx / rr)
        fyw = _magic(rr * apk, p, I_LAT, fz, mui * p[I_LAT + 2] / p[I_TMU]) * (sy / rr)
        fxb = fxw * c - fyw * sn
        fyb = fxw * sn + fyw * c
        fx_sum += fxb
        fy_sum += fyb
        mz += xi * fyb - yi * fxb
        rres = fr * fz * math.tanh(s[8 + i] * r / RR_SPEED)
        ds[8 + i] = (u[2 + i] - r * (fxw + rres)) / J
    drag = 0.5 * rho * cda * vx * abs(vx)
    ax = (fx_sum - drag) / m
    msh = ms * hs
    det = m * Ix - msh * msh
    rhs_y = fy_sum - m * vx * gam
    rhs_r = msh * vx * gam + (msh * G - Kr) * phi - Cr * phid
    vy_dot = (Ix * rhs_y + msh * rhs_r) / det
    phi_dd = (msh * rhs_y + m * rhs_r) / det
    ay = vy_dot + vx * gam
    psi = s[2]
    cp = math.cos(psi)
    sp = math.sin(psi)
    ds[0] = vx * cp - vy * sp
    ds[1] = vx * sp + vy * cp
    ds[2] = gam
    ds[3] = ax + vy * gam
    ds[4] = vy_dot
    ds[5] = mz / Iz
    ds[6] = phid
    ds[7] = phi_dd
    ds[12] = (ax - ax_f) / tau
    ds[13] = (ay - ay_f) / tau


@njit(cache=True)
def rk4(s, u, mu, p, dt, n):
    """n classical RK4 substeps of dt/n with u and mu held; returns the new state."""
    h = dt / n
    x = s.copy()
    k1 = np.empty(14)
    k2 = np.empty(14)
    k3 = np.empty(14)
    k4 = np.empty(14)
    tmp = np.empty(14)
    for _ in range(n):
        derivatives(x, u, mu, p, k1)
        for j in range(14):
            tmp[j] = x[j] + 0.5 * h * k1[j]
        derivatives(tmp, u, mu, p, k2)
        for j in range(14):
            tmp[j] = x[j] + 0.5 * h * k2[j]
        derivatives(tmp, u, mu, p, k3)
        for j in range(14):
            tmp[j] = x[j] + h * k3[j]
        derivatives(tmp, u, mu, p, k4)
        for j in range(14):
            x[j] = x[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    return x


@njit(cache=True)
def rk4_batch(S, U, MU, p, dt, n):
    out = np.empty_like(S)
    for b in range(S.shape[0]):
        out[b] = rk4(S[b], U[b], MU[b], p, dt, n)
    return out
