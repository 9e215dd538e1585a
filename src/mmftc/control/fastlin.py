"""The bank's per-sample linearisation compiled with numba: the same equations as the reference.

``ControllerBank.prepare`` on the reference path calls, with numpy, the tyre linearisation
(``ModelParams.from_vehicle``: eqs. 4 and 6, secant or slope, at the quasi-static loads of
``quasi_static_loads``), the Jacobians and the affine term of the control-oriented model
(``model.jacobians``, ``model.derivatives``), the ZOH discretisation and the kinematic steer.
Each is a handful of operations on arrays of four or eight numbers, so numpy's per-call
overhead is most of the ~150 µs.  :func:`linearise` evaluates exactly the same equations
line for line in one compiled call (~10 µs).  A test checks both paths give the same step
model, coordinates and steer to round-off, for both stiffness readings and both load sources.
"""

from __future__ import annotations

import numpy as np

from mmftc._jit import AVAILABLE, njit
from mmftc.params import G, Vehicle
from mmftc.vehicle.model import _zoh_series

# parameter layout of pack()
_I = {n: i for i, n in enumerate((
    "m", "Iz", "lf", "lr", "track", "r", "J", "f_rr", "m_sprung", "h_s", "K_roll", "eps_f", "h_rc",
    "m_u", "h", "L", "fz_fl", "fz_fr", "fz_rl", "fz_rr", "tyre_mu", "v_min"))}
I_LAT = len(_I)
I_LON = I_LAT + 8


def pack(vehicle: Vehicle, v_min: float = 2.0) -> np.ndarray:
    """The constants :func:`linearise` needs, as one float64 array."""
    b, t = vehicle.body, vehicle.tyre
    vals = [b.m, b.Iz, b.lf, b.lr, b.track, b.r, b.J, b.rolling_resistance, b.m_sprung, b.h_s,
            b.K_roll, b.roll_front_share, b.h_rc, b.m_unsprung, b.h, b.L, *b.static_loads(), t.mu, v_min]
    for mf in (t.lateral, t.longitudinal):
        vals += [mf.B, mf.C, mf.D, mf.E, mf.pK1, mf.pK2, mf.pK3, mf.Fz0]
    return np.array(vals, dtype=np.float64)


@njit(cache=True)
def _stiffness_factor(p, o, fz):
    dfz = (fz - p[o + 7]) / p[o + 7]
    k = (p[o + 4] + p[o + 5] * dfz) * np.exp(p[o + 6] * dfz)
    return max(k / (p[o + 1] * p[o + 2]), 0.05 * p[o + 0])


@njit(cache=True)
def _stiffness(p, o, x, fz, mu, secant):
    """eqs. (4)/(6): the secant F(x)/x of the Magic Formula, or its slope at zero slip."""
    fz = max(fz, 0.0)
    B = _stiffness_factor(p, o, fz)
    C, E = p[o + 1], p[o + 3]
    if not secant or abs(x) < 1e-9:
        return B * C * mu * fz
    bx = B * x
    return mu * fz * np.sin(C * np.arctan(bx - E * (bx - np.arctan(bx)))) / x


@njit(cache=True)
def linearise(p, x, v, ax, ay, mu, Ts, use_imu, secant, ref, Phi_out, Bxi_out, g_out, xi0_out, xiref_out,
              steer_out):
    """Fill the step model (Phi, B_xi, g), the steer-free state and reference, and the steer in
    force -- what ``ControllerBank.prepare`` computes (see the module docstring)."""
    m, Iz, lf, lr, track, r, J = p[0], p[1], p[2], p[3], p[4], p[5], p[6]
    L = p[15]
    fz = np.empty(4)
    if use_imu:   # quasi_static_loads -> wheel_loads
        msh = p[8] * p[9]
        phi = msh * ay / (p[10] - msh * G)
        roll_moment = p[10] * phi
        eps = (p[11], p[11], 1.0 - p[11], 1.0 - p[11])
        share = (lr / L, lr / L, lf / L, lf / L)
        lon = (-1.0, -1.0, 1.0, 1.0)
        side = (-1.0, 1.0, -1.0, 1.0)
        for i in range(4):
            lat = (eps[i] * roll_moment + p[8] * ay * share[i] * p[12] + 2.0 * p[13] * ay * r) / track
            fz[i] = max(p[16 + i] + m * ax * p[14] / (2.0 * L) * lon[i] + side[i] * lat, 0.0)
    else:
        for i in range(4):
            fz[i] = p[16 + i]
    mu_lat = mu * p[I_LAT + 2] / p[20]
    alpha = (x[2], x[2], x[3], x[3])
    c_af = _stiffness(p, I_LAT, alpha[0], fz[0], mu_lat, secant) + _stiffness(p, I_LAT, alpha[1], fz[1], mu_lat, secant)
    c_ar = _stiffness(p, I_LAT, alpha[2], fz[2], mu_lat, secant) + _stiffness(p, I_LAT, alpha[3], fz[3], mu_lat, secant)
    ck = np.empty(4)
    trr = np.empty(4)
    for i in range(4):
        ck[i] = _stiffness(p, I_LON, x[4 + i], fz[i], mu, secant)
        trr[i] = r * p[7] * fz[i]
    v = max(v, p[21])
    half = 0.5 * track
    side = (-1.0, 1.0, -1.0, 1.0)
    A = np.zeros((8, 8))
    B = np.zeros((8, 6))
    A[0, 1] = -1.0
    A[0, 2] = c_af / (m * v)
    A[0, 3] = c_ar / (m * v)
    A[1, 2] = lf * c_af / Iz
    A[1, 3] = -lr * c_ar / Iz
    for i in range(4):
        A[1, 4 + i] = half * side[i] * ck[i] / Iz
    for row in range(2, 4):
        lever = -lf if row == 2 else lr
        A[row, 2] = -c_af / (m * v) - v / L + lever * lf * c_af / (v * Iz)
        A[row, 3] = -c_ar / (m * v) + v / L - lever * lr * c_ar / (v * Iz)
        for i in range(4):
            A[row, 4 + i] = lever * half * side[i] * ck[i] / (v * Iz)
        B[row, 0] = v / L
        B[row, 1] = -v / L
    for i in range(4):
        A[4 + i, 4 + i] = -r * r * ck[i] / (J * v) - 4.0 * ck[i] * (1.0 + 2.0 * x[4 + i]) / (m * v)
        B[4 + i, 2 + i] = r / (J * v)
    # f(x, 0), then the affine term c = f(x, 0) - A x
    fyf, fyr = c_af * x[2], c_ar * x[3]
    mz = 0.0
    for i in range(4):
        mz += side[i] * ck[i] * x[4 + i]
    mz *= half
    pp = lf * fyf - lr * fyr + mz
    lat = (fyf + fyr) / (m * v)
    kin = (v / L) * (x[2] - x[3])
    f = np.empty(8)
    f[0] = lat - x[1]
    f[1] = pp / Iz
    f[2] = -lat - kin - lf * pp / (v * Iz)
    f[3] = -lat - kin + lr * pp / (v * Iz)
    for i in range(4):
        fx = ck[i] * x[4 + i]
        f[4 + i] = r * (0.0 - trr[i]) / (J * v) - r * r * fx / (J * v) - 4.0 * (1.0 + x[4 + i]) * fx / (m * v)
    c = f - A @ x
    Phi, G0 = _zoh_series(A, Ts)
    Bxi = G0 @ B
    for i in range(8):       # Phi S - S + G0 B, S mapping delta_f -> alpha_f, delta_r -> alpha_r
        Bxi[i, 0] += Phi[i, 2]
        Bxi[i, 1] += Phi[i, 3]
    Bxi[2, 0] -= 1.0
    Bxi[3, 1] -= 1.0
    Phi_out[:, :] = Phi
    Bxi_out[:, :] = Bxi
    g_out[:] = G0 @ c
    steer_out[0] = x[0] + x[2] + lf * x[1] / v
    steer_out[1] = x[0] + x[3] - lr * x[1] / v
    for i in range(8):
        xi0_out[i] = x[i]
        xiref_out[i] = ref[i]
    xi0_out[2] -= steer_out[0]
    xi0_out[3] -= steer_out[1]
    xiref_out[2] = -ref[0] - lf * ref[1] / v
    xiref_out[3] = -ref[0] + lr * ref[1] / v


__all__ = ["AVAILABLE", "linearise", "pack"]
