"""The compiled kernels: each equation of the vehicle models once, as a scalar numba function.

The numpy modules (``tyre.py``, ``plant.py``, ``model.py``) are the readable reference and read
like docs/model.md; every compiled path (the plant, ``fastplant.py``; the bank's linearisation,
:func:`linearise`; the reference model's slip-angle inversion, :func:`axle_slip_angles`) is
built from the kernels here, and ``tests/test_compiled.py`` checks each against its numpy
reference.  Which path runs is decided by ``mmftc._jit.use_compiled``.

Parameter layout
----------------
The constants travel as one float64 array built by :func:`pack` from a ``Vehicle``, in three
blocks addressed by the named offsets below:

* body block, ``P_*`` (indices 0 .. N_BODY-1): the ``VehicleParams`` fields, the derived
  ``m_sprung``, ``h_s``, ``L``, the speed floor ``v_min`` of the slip denominators, the four
  static loads ``P_FZ .. P_FZ+3`` (fl, fr, rl, rr) and the tyre set's nominal friction
  ``P_TYRE_MU``, and ``P_REAR_STEER`` (1 with a rear steer, 0 in the front-steer-only layout);
* longitudinal Magic Formula block at ``O_LON`` and lateral block at ``O_LAT``, each ``N_MF``
  long: ``MF_B, MF_C, MF_D, MF_E, MF_PK1, MF_PK2, MF_PK3, MF_FZ0, MF_PEAK`` (``peak_slip``).

A Magic Formula kernel takes the array and a block offset ``o`` (``O_LON``, ``O_LAT``, or 0 for
a lone block from :func:`mf_block`).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from mmftc._jit import njit
from mmftc.params import G, MagicFormula, Vehicle
from mmftc.vehicle.geometry import kinematic_steer_jit, slip_angles_jit

# --- body block ------------------------------------------------------------------------------
_BODY_FIELDS = ("m", "Iz", "Ix", "lf", "lr", "track", "h", "r", "J", "m_unsprung", "h_rc",
                "K_roll", "C_roll", "roll_front_share", "load_transfer_tau", "rolling_resistance",
                "drag_area", "air_density")
(P_M, P_IZ, P_IX, P_LF, P_LR, P_TRACK, P_H, P_R, P_J, P_MU_UNSPRUNG, P_HRC, P_KROLL, P_CROLL,
 P_EPS, P_TAU, P_FRR, P_CDA, P_RHO_AIR) = range(len(_BODY_FIELDS))
P_MS = len(_BODY_FIELDS)     # sprung mass
P_HS = P_MS + 1              # sprung CG height above the roll axis
P_L = P_MS + 2               # wheelbase
P_VMIN = P_MS + 3            # speed floor of the slip denominators
P_FZ = P_MS + 4              # static loads fl, fr, rl, rr (4)
P_TYRE_MU = P_FZ + 4         # the tyre set's nominal friction
P_REAR_STEER = P_TYRE_MU + 1  # 1: the car has a rear steer; 0: front-steer-only (delta_r absent)
N_BODY = P_REAR_STEER + 1

# --- Magic Formula blocks --------------------------------------------------------------------
MF_B, MF_C, MF_D, MF_E, MF_PK1, MF_PK2, MF_PK3, MF_FZ0, MF_PEAK = range(9)
N_MF = 9
O_LON = N_BODY
O_LAT = O_LON + N_MF
N_PARAMS = O_LAT + N_MF

RHO_MIN = 1e-12
"""Floor of the normalised combined slip (``tyre._RHO_MIN``)."""


def _mf_values(mf: MagicFormula) -> list[float]:
    return [mf.B, mf.C, mf.D, mf.E, mf.pK1, mf.pK2, mf.pK3, mf.Fz0, mf.peak_slip]


@lru_cache(maxsize=64)
def mf_block(mf: MagicFormula) -> np.ndarray:
    """One Magic Formula block alone (offset 0), cached per coefficient set; do not write to it."""
    return np.array(_mf_values(mf), dtype=np.float64)


def pack(vehicle: Vehicle, v_min: float = 2.0) -> np.ndarray:
    """The parameter array of the module docstring's layout."""
    b, t = vehicle.body, vehicle.tyre
    p = [float(getattr(b, n)) for n in _BODY_FIELDS]
    p += [b.m_sprung, b.h_s, b.L, float(v_min), *b.static_loads(), t.mu, 1.0 if vehicle.limits.rear_steer else 0.0]
    p += _mf_values(t.longitudinal) + _mf_values(t.lateral)
    out = np.array(p, dtype=np.float64)
    assert out.shape == (N_PARAMS,)
    return out


# --- Magic Formula (tyre.py) -----------------------------------------------------------------
@njit(cache=True)
def mf_stiffness_factor(p, o, fz):
    """B(Fz) = (pK1 + pK2 dfz) exp(pK3 dfz) / (C D), kept above 5 % of the nominal B
    (``tyre.stiffness_factor``)."""
    dfz = (fz - p[o + MF_FZ0]) / p[o + MF_FZ0]
    k = (p[o + MF_PK1] + p[o + MF_PK2] * dfz) * math.exp(p[o + MF_PK3] * dfz)
    return max(k / (p[o + MF_C] * p[o + MF_D]), 0.05 * p[o + MF_B])


@njit(cache=True)
def mf_force(p, o, x, fz, mu):
    """Pure-slip force of eq. (3) (``tyre.magic_formula``)."""
    fz = max(fz, 0.0)
    bx = mf_stiffness_factor(p, o, fz) * x
    return mu * fz * math.sin(p[o + MF_C] * math.atan(bx - p[o + MF_E] * (bx - math.atan(bx))))


@njit(cache=True)
def mf_force_slope(p, o, x, fz, mu):
    """The force and its slope dF/dx at slip x (``tyre.magic_formula``, ``magic_formula_slope``)."""
    fz = max(fz, 0.0)
    B = mf_stiffness_factor(p, o, fz)
    C, E = p[o + MF_C], p[o + MF_E]
    bx = B * x
    arg = bx - E * (bx - math.atan(bx))
    f = mu * fz * math.sin(C * math.atan(arg))
    darg = B * (1.0 - E + E / (1.0 + bx * bx))
    df = mu * fz * C * math.cos(C * math.atan(arg)) * darg / (1.0 + arg * arg)
    return f, df


@njit(cache=True)
def mf_origin_stiffness(p, o, fz, mu):
    """dF/dx at zero slip, eqs. (4)/(6) (``tyre.slip_stiffness``)."""
    fz = max(fz, 0.0)
    return mf_stiffness_factor(p, o, fz) * p[o + MF_C] * mu * fz


@njit(cache=True)
def mf_secant_stiffness(p, o, x, fz, mu):
    """F(x)/x, the origin stiffness at |x| < 1e-9 (``tyre.secant_stiffness``)."""
    if abs(x) < 1e-9:
        return mf_origin_stiffness(p, o, fz, mu)
    return mf_force(p, o, x, fz, mu) / x


@njit(cache=True)
def mf_peak_slip(p, o, fz):
    """Slip at the force peak at load fz (``tyre.peak_slip``)."""
    return p[o + MF_PEAK] * p[o + MF_B] / mf_stiffness_factor(p, o, fz)


@njit(cache=True)
def combined_forces(p, kappa, alpha, fz, mu):
    """(Fx, Fy) in the wheel frame under combined slip, road friction mu (``tyre.combined_forces``)."""
    kpk = mf_peak_slip(p, np.int64(O_LON), fz)
    apk = mf_peak_slip(p, np.int64(O_LAT), fz)
    sx = kappa / kpk
    sy = alpha / apk
    rr = max(math.sqrt(sx * sx + sy * sy), RHO_MIN)
    fx = mf_force(p, np.int64(O_LON), rr * kpk, fz, mu * p[O_LON + MF_D] / p[P_TYRE_MU]) * (sx / rr)
    fy = mf_force(p, np.int64(O_LAT), rr * apk, fz, mu * p[O_LAT + MF_D] / p[P_TYRE_MU]) * (sy / rr)
    return fx, fy


# --- load transfer (plant.py) ----------------------------------------------------------------
@njit(cache=True)
def wheel_load(p, i, ax, ay, roll_moment):
    """Vertical load of wheel i (0 fl, 1 fr, 2 rl, 3 rr) from the accelerations and the
    suspension roll moment, never below zero (``plant.wheel_loads``)."""
    front = i < 2
    e = p[P_EPS] if front else 1.0 - p[P_EPS]
    share = (p[P_LR] if front else p[P_LF]) / p[P_L]
    lateral = (e * roll_moment + p[P_MS] * ay * share * p[P_HRC]
               + 2.0 * p[P_MU_UNSPRUNG] * ay * p[P_R]) / p[P_TRACK]
    longitudinal = p[P_M] * ax * p[P_H] / (2.0 * p[P_L]) * (-1.0 if front else 1.0)
    side = -1.0 if i % 2 == 0 else 1.0
    return max(p[P_FZ + i] + longitudinal + side * lateral, 0.0)


@njit(cache=True)
def quasi_static_roll_moment(p, ay):
    """K_phi phi at the steady roll angle phi = m_s h_s ay / (K_phi - m_s g h_s)
    (``plant.quasi_static_loads``)."""
    msh = p[P_MS] * p[P_HS]
    phi = msh * ay / (p[P_KROLL] - msh * G)
    return p[P_KROLL] * phi


# --- ZOH (model.zoh_integral) ----------------------------------------------------------------
@njit(cache=True)
def _matmul(X, Y, out):
    """out = X Y (out apart from X and Y), each entry summed over k in order.  Loops, not ``@``:
    numba's matrix product compiles its BLAS wrappers (``dot_2_mm``, ``dot_2_mv``, ``dot_3``), 1.5-3 s
    of the cold start, for products of 8 x 8 matrices (docs/performance.md, "What it compiles").
    They cost the call about 1 us more than BLAS (``linearise`` 7.9 against 6.8 us)."""
    for i in range(X.shape[0]):
        for j in range(Y.shape[1]):
            s = 0.0
            for k in range(X.shape[1]):
                s += X[i, k] * Y[k, j]
            out[i, j] = s


@njit(cache=True)
def zoh(A, Ts):
    """(Phi, Gamma0) = (e^{A Ts}, integral_0^Ts e^{A t} dt) by scaling and squaring: the Taylor
    series of Gamma0 over h = Ts / 2^s with ||A h||_1 <= 1/2 (16 terms: truncation below 1e-19),
    then Gamma(2h) = (I + Phi(h)) Gamma(h), Phi(2h) = Phi(h)^2.  Element loops throughout (no
    array expressions, ``np.eye`` or ``@``: each compiles machinery of its own)."""
    n = A.shape[0]
    norm = 0.0
    for j in range(n):
        c = 0.0
        for i in range(n):
            c += abs(A[i, j])
        norm = max(norm, c)
    s = 0
    while norm * Ts / 2.0 ** s > 0.5:
        s += 1
    h = Ts / 2.0 ** s
    Ah = np.empty((n, n))
    term = np.zeros((n, n))      # the series' k-th term (A h)^k / (k + 1)!, from I
    Gm = np.zeros((n, n))
    tmp = np.empty((n, n))
    Phi = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            Ah[i, j] = A[i, j] * h
        term[i, i] = 1.0
        Gm[i, i] = 1.0
    for k in range(1, 17):
        _matmul(term, Ah, tmp)
        for i in range(n):
            for j in range(n):
                term[i, j] = tmp[i, j] / (k + 1.0)
                Gm[i, j] += term[i, j]
    for i in range(n):
        for j in range(n):
            Gm[i, j] *= h
    _matmul(A, Gm, Phi)
    for i in range(n):
        Phi[i, i] += 1.0
    for _ in range(s):
        _matmul(Phi, Gm, tmp)
        for i in range(n):
            for j in range(n):
                Gm[i, j] += tmp[i, j]
        _matmul(Phi, Phi, tmp)
        Phi, tmp = tmp, Phi
    return Phi, Gm


# --- the control model's step (model.linearise_discretise, bank.prepare) ---------------------
@njit(cache=True)
def linearise(p, x, v, ax, ay, mu, Ts, use_imu, secant, ref, Phi_out, Bxi_out, g_out, xi0_out, xiref_out,
              steer_out):
    """What ``ControllerBank.prepare`` computes on the reference path, in one call: the tyre
    stiffnesses (``ModelParams.from_vehicle``: secant or origin, at the quasi-static or static
    loads), the step model (``model.linearise_discretise`` at u = 0: Phi, B_xi, g), the steer in
    force (``model.kinematic_steer``) and the steer-free state and reference.  ``mu`` (4): the road
    friction at each wheel."""
    m, Iz, lf, lr, track, r, J = p[P_M], p[P_IZ], p[P_LF], p[P_LR], p[P_TRACK], p[P_R], p[P_J]
    L = p[P_L]
    rear = p[P_REAR_STEER]
    fz = np.empty(4)
    if use_imu:
        rm = quasi_static_roll_moment(p, ay)
        for i in range(4):
            fz[i] = wheel_load(p, i, ax, ay, rm)
    else:
        for i in range(4):
            fz[i] = p[P_FZ + i]
    cy = np.empty(4)
    ck = np.empty(4)
    trr = np.empty(4)
    for i in range(4):
        a = x[2] if i < 2 else x[3]
        mu_lat = mu[i] * p[O_LAT + MF_D] / p[P_TYRE_MU]
        if secant:
            cy[i] = mf_secant_stiffness(p, np.int64(O_LAT), a, fz[i], mu_lat)
            ck[i] = mf_secant_stiffness(p, np.int64(O_LON), x[4 + i], fz[i], mu[i])
        else:
            cy[i] = mf_origin_stiffness(p, np.int64(O_LAT), fz[i], mu_lat)
            ck[i] = mf_origin_stiffness(p, np.int64(O_LON), fz[i], mu[i])
        trr[i] = r * p[P_FRR] * fz[i]
    c_af = cy[0] + cy[1]
    c_ar = cy[2] + cy[3]
    v = max(v, p[P_VMIN])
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
        B[row, 1] = -v / L * rear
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
    c = np.empty(8)
    for i in range(8):
        s = 0.0
        for k in range(8):
            s += A[i, k] * x[k]
        c[i] = f[i] - s
    Phi, G0 = zoh(A, Ts)
    _matmul(G0, B, Bxi_out)
    for i in range(8):       # Phi S - S + G0 B, S mapping delta_f -> alpha_f, delta_r -> alpha_r
        Bxi_out[i, 0] += Phi[i, 2]
        Bxi_out[i, 1] += Phi[i, 3] * rear
    Bxi_out[2, 0] -= 1.0
    Bxi_out[3, 1] -= rear
    # element by element, as everywhere here: a slice assignment (``g_out[:] = ...``) compiles
    # numba's shape-error text (its string machinery, about 1.5 s), ``@`` its BLAS wrappers
    for i in range(8):
        s = 0.0
        for k in range(8):
            s += G0[i, k] * c[k]
        g_out[i] = s
        for j in range(8):
            Phi_out[i, j] = Phi[i, j]
    d_f, d_r = kinematic_steer_jit(x[0], x[1], x[2], x[3], v, lf, lr)     # geometry.kinematic_steer
    steer_out[0] = d_f
    steer_out[1] = d_r * rear
    for i in range(8):
        xi0_out[i] = x[i]
        xiref_out[i] = ref[i]
    xi0_out[2] -= steer_out[0]
    xi0_out[3] -= steer_out[1]
    xiref_out[2], xiref_out[3] = slip_angles_jit(ref[0], ref[1], v, lf, lr, 0.0, 0.0)   # steer-free


# --- the reference model's slip-angle inversion (reference.axle_slip_angle) ------------------
@njit(cache=True)
def axle_slip_angles(p, o, force, fz1, fz2, mu, out):
    """Element by element: the slip angle at which two tyres (loads fz1, fz2, friction mu) give
    ``force`` together, Newton from the linear guess, capped at the peak slip (into ``out``)."""
    for k in range(force.shape[0]):
        target = abs(force[k])
        a_pk = min(mf_peak_slip(p, o, fz1[k]), mf_peak_slip(p, o, fz2[k]))
        c0 = mf_origin_stiffness(p, o, fz1[k], mu[k]) + mf_origin_stiffness(p, o, fz2[k], mu[k])
        a = min(target / max(c0, 1e-9), a_pk)
        for _ in range(12):
            f1, d1 = mf_force_slope(p, o, a, fz1[k], mu[k])
            f2, d2 = mf_force_slope(p, o, a, fz2[k], mu[k])
            a_new = min(max(a - (f1 + f2 - target) / max(d1 + d2, 1e-9), 0.0), a_pk)
            done = abs(a_new - a) <= 1e-15
            a = a_new
            if done:
                break
        out[k] = a if force[k] > 0 else (-a if force[k] < 0 else 0.0)


__all__ = ["pack", "mf_block", "mf_stiffness_factor", "mf_force", "mf_force_slope", "mf_origin_stiffness",
           "mf_secant_stiffness", "mf_peak_slip", "combined_forces", "wheel_load", "quasi_static_roll_moment",
           "zoh", "linearise", "axle_slip_angles"]


# --- the tyres' torque bound (control.envelope.EnvelopeConfig.torque_limits) ------------------
@njit(cache=True)
def torque_limits(p, ax, ay, mu, share, tmax, out):
    """``EnvelopeConfig.torque_limits`` into out (4): each wheel's largest delivered torque, share x
    r sqrt((mu_i Fz_i)^2 - Fy_i^2) (at least 0.2 mu_i Fz_i of longitudinal force) plus its rolling
    resistance, at most tmax; the loads quasi-static at (ax, ay), an axle's lateral force
    m ay l_{r,f} / L shared by its tyres' grip mu_i Fz_i."""
    rm = quasi_static_roll_moment(p, ay)
    cap = np.empty(4)
    fz = np.empty(4)
    for i in range(4):
        fz[i] = wheel_load(p, i, ax, ay, rm)
        cap[i] = mu[i] * fz[i]
    for i in range(4):
        front = i < 2
        fy_axle = p[P_M] * ay * (p[P_LR] if front else p[P_LF]) / p[P_L]
        pair = cap[0] + cap[1] if front else cap[2] + cap[3]
        fy = fy_axle * cap[i] / max(pair, 1.0)
        fx2 = max(cap[i] * cap[i] - fy * fy, (0.2 * cap[i]) ** 2)
        t = share * p[P_R] * np.sqrt(fx2) + p[P_R] * p[P_FRR] * fz[i]
        out[i] = min(t, tmax)
