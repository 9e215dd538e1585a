"""The 8DOF plant's equations compiled with numba: the same model as ``plant.py``, line for line.

``plant.py`` is the readable reference (vectorised numpy); this module integrates the same
equations for one vehicle with scalar loops, built from the shared kernels of ``kernels.py``
(wheel loads, combined-slip Magic Formula), which removes numpy's per-call overhead on these
small arrays (about 60x faster per control period).  ``Plant`` uses it when
``mmftc._jit.use_compiled()``; a test checks that both give the same trajectory to round-off.
Parameters travel as the one array of ``kernels.pack``.

The compiled kernels are ``derivatives_kernel``, ``rk4_into``, ``rk4_batch_serial`` and
``rk4_batch_parallel``; the names ``Plant`` calls (:func:`derivatives`, :func:`rk4`,
:func:`rk4_batch`) hand them writeable C-contiguous float64 arrays, whatever they were given.
numba compiles one specialisation per argument type, and a read-only array (``np.broadcast_to``
makes one) is another type than a writeable one: without this each kernel was compiled twice
in a first run, once per caller (docs/performance.md, "Compiling").

A batch (B, 14) is integrated row by row by the same ``rk4_into``, each row written in place
into the result; from :data:`PARALLEL_MIN_BATCH` rows the rows are spread over numba's threads
(``prange``), with the same numbers to the bit (``tests/test_batch_plant.py``).
"""

from __future__ import annotations

import math
import os
import threading

import numpy as np

from mmftc._jit import njit, num_threads, prange
from mmftc.params import ROLLING_RESISTANCE_SPEED, G
from mmftc.vehicle.kernels import (P_CDA, P_CROLL, P_FRR, P_HS, P_IX, P_IZ, P_J, P_KROLL, P_LF, P_LR, P_M, P_MS,
                                   P_R, P_REAR_STEER, P_RHO_AIR, P_TAU, P_TRACK, P_VMIN, combined_forces,
                                   wheel_load)


@njit(cache=True)
def derivatives_kernel(s, u, mu, p, ds):
    """ds/dt of the 8DOF model for one vehicle (writes into ds)."""
    m, Iz, Ix, lf, lr, tw, r, J = p[P_M], p[P_IZ], p[P_IX], p[P_LF], p[P_LR], p[P_TRACK], p[P_R], p[P_J]
    Kr, Cr, tau, fr, cda, rho = p[P_KROLL], p[P_CROLL], p[P_TAU], p[P_FRR], p[P_CDA], p[P_RHO_AIR]
    ms, hs, vmin = p[P_MS], p[P_HS], p[P_VMIN]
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
        fz = wheel_load(p, i, ax_f, ay_f, roll_moment)
        # kinematics
        d = u[0] if front else u[1] * p[P_REAR_STEER]
        vxi = vx - yi * gam
        vyi = vy + xi * gam
        c = math.cos(d)
        sn = math.sin(d)
        vl = vxi * c + vyi * sn
        vt = -vxi * sn + vyi * c
        den = max(abs(vl), vmin)
        kappa = (s[8 + i] * r - vl) / den
        alpha = -math.atan(vt / den)
        fxw, fyw = combined_forces(p, kappa, alpha, fz, mu[i])
        fxb = fxw * c - fyw * sn
        fyb = fxw * sn + fyw * c
        fx_sum += fxb
        fy_sum += fyb
        mz += xi * fyb - yi * fxb
        rres = fr * fz * math.tanh(s[8 + i] * r / ROLLING_RESISTANCE_SPEED)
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
def rk4_into(s, u, mu, p, dt, n, x):
    """n classical RK4 substeps of dt/n with u and mu held, from ``s``; the new state is written
    into ``x`` (14; a row of the batch's result, so that no state is copied)."""
    h = dt / n
    for j in range(14):
        x[j] = s[j]
    k1 = np.empty(14)
    k2 = np.empty(14)
    k3 = np.empty(14)
    k4 = np.empty(14)
    tmp = np.empty(14)
    for _ in range(n):
        derivatives_kernel(x, u, mu, p, k1)
        for j in range(14):
            tmp[j] = x[j] + 0.5 * h * k1[j]
        derivatives_kernel(tmp, u, mu, p, k2)
        for j in range(14):
            tmp[j] = x[j] + 0.5 * h * k2[j]
        derivatives_kernel(tmp, u, mu, p, k3)
        for j in range(14):
            tmp[j] = x[j] + h * k3[j]
        derivatives_kernel(tmp, u, mu, p, k4)
        for j in range(14):
            x[j] = x[j] + (h / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(cache=True)
def rk4_batch_serial(S, U, MU, p, dt, n):
    """:func:`rk4_into` for each row of a batch (B, 14), one after the other: the reference of
    :func:`rk4_batch_parallel`, and the path for batches below :data:`PARALLEL_MIN_BATCH`."""
    out = np.empty_like(S)
    for b in range(S.shape[0]):
        rk4_into(S[b], U[b], MU[b], p, dt, n, out[b])
    return out


@njit(cache=True, parallel=True)
def rk4_batch_parallel(S, U, MU, p, dt, n):
    """:func:`rk4_into` for each row of a batch (B, 14), the rows spread over numba's threads
    (``prange`` over the batch axis).  Each row is the same call as in :func:`rk4_batch_serial`, on its
    own workspace, so the result is the same to the bit (``tests/test_batch_plant.py``)."""
    out = np.empty_like(S)
    for b in prange(S.shape[0]):
        rk4_into(S[b], U[b], MU[b], p, dt, n, out[b])
    return out


PARALLEL_MIN_BATCH = 8
"""Smallest batch integrated by :func:`rk4_batch_parallel`; smaller ones stay on the serial loop.
A parallel launch wakes numba's sleeping threads (passive, below), which took about 0.1 ms on
this project's 2-core machine, against about 60 µs per vehicle of work: two vehicles gained
nothing (73 against 69 µs per vehicle), a thousand halved the time (31 against 65)."""

_LAUNCH = threading.Lock()

# numba's OpenMP threading layer (GNU libgomp, the one numba picks on Linux without TBB) spins its
# idle threads by default; on a machine whose cores are taken by other processes a spinning thread
# holds the core the working one waits for: a launch of two vehicles measured 6-8 ms instead of
# 0.1 ms (docs/performance.md, "The batched plant").  Passive threads sleep instead.  libgomp reads
# this when it loads (at the first parallel launch), so it is set on import, unless the user did.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


def _f64(a) -> np.ndarray:
    """``a`` as a writeable C-contiguous float64 array (itself where it is one already)."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=np.float64, order="C")


def derivatives(s, u, mu, p, ds) -> None:
    """ds/dt of the 8DOF model for one vehicle, written into ``ds`` (14): ``s`` (14), ``u`` (6),
    ``mu`` (4), ``p`` (``kernels.pack``)."""
    derivatives_kernel(_f64(s), _f64(u), _f64(mu), p, ds)


def rk4(s, u, mu, p, dt, n) -> np.ndarray:
    """``n`` classical RK4 substeps of ``dt / n`` for one vehicle with ``u`` and ``mu`` held; the
    new state (a new array)."""
    x = np.empty(14)
    rk4_into(_f64(s), _f64(u), _f64(mu), p, float(dt), int(n), x)
    return x


def rk4_batch(S, U, MU, p, dt, n) -> np.ndarray:
    """One control period of RK4 for a batch of vehicles (B, 14): each row ``S[b]``, ``U[b]``,
    ``MU[b]`` integrated by :func:`rk4_into` with the same substeps ``n``; a new (B, 14) array.

    Batches of :data:`PARALLEL_MIN_BATCH` (8) rows or more go to :func:`rk4_batch_parallel`
    (``prange`` over the rows, on ``NUMBA_NUM_THREADS`` threads, by default one per core) where
    numba runs more than one thread (``numba.set_num_threads``); each launch holds a lock, since
    numba's ``workqueue`` threading layer (the one used where neither OpenMP nor TBB is found)
    must not be entered from two Python threads at once.  Smaller batches, or one thread, run
    the serial loop :func:`rk4_batch_serial`.  Both give the same numbers."""
    S, U, MU = _f64(S), _f64(U), _f64(MU)
    dt, n = float(dt), int(n)
    if S.shape[0] >= PARALLEL_MIN_BATCH and num_threads() > 1:
        with _LAUNCH:
            return rk4_batch_parallel(S, U, MU, p, dt, n)
    return rk4_batch_serial(S, U, MU, p, dt, n)
