"""Magic Formula tyre: pure slip (eq. 3), combined slip, and the linearisations (eqs. 4, 6).

All functions take numpy arrays (or floats) and broadcast.  Conventions:

* slip ratio ``kappa = (omega r - v_x) / v_x``: positive when driving;
* slip angle ``alpha``: positive when the wheel points left of its velocity, so
  a positive slip angle gives a positive (leftward) lateral force
  (Rajamani's convention, the paper's reference [19]);
* ``mu`` is the road friction: the peak force is ``mu * Fz``.
"""

from __future__ import annotations

import numpy as np

from mmftc.params import MagicFormula, TyreParams

_RHO_MIN = 1e-12


def stiffness_factor(mf: MagicFormula, Fz):
    """The load-dependent stiffness factor ``B(Fz) = (pK1 + pK2 dfz) exp(pK3 dfz) / (C D)``.

    Kept above 5 % of the nominal B so a far-off load cannot flip its sign.
    """
    dfz = (np.asarray(Fz, dtype=float) - mf.Fz0) / mf.Fz0
    k = (mf.pK1 + mf.pK2 * dfz) * np.exp(mf.pK3 * dfz)
    return np.maximum(k / (mf.C * mf.D), 0.05 * mf.B)


def magic_formula(x, mf: MagicFormula, Fz, mu=None):
    """Pure-slip force of eq. (3): ``mu Fz sin(C atan(B x - E (B x - atan(B x))))``.

    Parameters
    ----------
    x : slip (slip ratio, or slip angle in rad)
    mf : the coefficient set
    Fz : vertical load, N (negative loads give zero force)
    mu : road friction; defaults to the set's D
    """
    mu = mf.D if mu is None else mu
    Fz = np.maximum(np.asarray(Fz, dtype=float), 0.0)
    bx = stiffness_factor(mf, Fz) * np.asarray(x, dtype=float)
    return mu * Fz * np.sin(mf.C * np.arctan(bx - mf.E * (bx - np.arctan(bx))))


def magic_formula_slope(x, mf: MagicFormula, Fz, mu=None):
    """dF/dx of :func:`magic_formula`: the tangent slip stiffness at slip ``x``."""
    mu = mf.D if mu is None else mu
    Fz = np.maximum(np.asarray(Fz, dtype=float), 0.0)
    B = stiffness_factor(mf, Fz)
    bx = B * np.asarray(x, dtype=float)
    arg = bx - mf.E * (bx - np.arctan(bx))
    darg = B * (1.0 - mf.E + mf.E / (1.0 + bx * bx))
    return mu * Fz * mf.C * np.cos(mf.C * np.arctan(arg)) * darg / (1.0 + arg * arg)


def slip_stiffness(mf: MagicFormula, Fz, mu=None):
    """The linearisation of eqs. (4) and (6): dF/dx at zero slip.

    ``C = Fz (pK1 + pK2 dfz) exp(pK3 dfz) * mu / D`` (eq. 4's form, scaled by the
    road friction like the peak).
    """
    mu = mf.D if mu is None else mu
    Fz = np.maximum(np.asarray(Fz, dtype=float), 0.0)
    return stiffness_factor(mf, Fz) * mf.C * mu * Fz


def secant_stiffness(x, mf: MagicFormula, Fz, mu=None):
    """F(x)/x: the stiffness of the line through the origin and the operating point.

    At x = 0 it is the slope of eq. (4)/(6); elsewhere it makes ``F = C x`` exact at x.
    """
    x = np.asarray(x, dtype=float)
    small = np.abs(x) < 1e-9
    xs = np.where(small, 1e-9, x)
    return np.where(small, slip_stiffness(mf, Fz, mu), magic_formula(xs, mf, Fz, mu) / xs)


def peak_slip(mf: MagicFormula, Fz):
    """Slip at the force peak at load Fz (moves with the load-dependent B)."""
    return mf.peak_slip * mf.B / stiffness_factor(mf, Fz)


def combined_forces(kappa, alpha, Fz, mu, tyre: TyreParams):
    """Longitudinal and lateral force under combined slip (friction ellipse).

    Each slip is normalised by its peak slip, ``s_x = kappa/kappa_pk``,
    ``s_y = alpha/alpha_pk``, with resultant ``rho = |(s_x, s_y)|``; each force is
    the pure-slip force at the resultant slip, shared in the direction of the
    slip:  ``Fx = Fx0(rho kappa_pk) s_x/rho``, ``Fy = Fy0(rho alpha_pk) s_y/rho``
    (the similarity method of Bakker, Nyborg and Pacejka, 1987).  With one slip
    zero this is the pure formula; the resultant always lies inside the
    friction ellipse of semi-axes ``mu Fz``; at small slip it is linear with the
    stiffnesses of eqs. (4) and (6).

    Returns
    -------
    (Fx, Fy) in the wheel frame, N.
    """
    lon, lat = tyre.longitudinal, tyre.lateral
    kpk = peak_slip(lon, Fz)
    apk = peak_slip(lat, Fz)
    sx = np.asarray(kappa, dtype=float) / kpk
    sy = np.asarray(alpha, dtype=float) / apk
    rho = np.maximum(np.sqrt(sx * sx + sy * sy), _RHO_MIN)
    # the road friction scales both directions' peaks alike (relative to the set's own D)
    fx = magic_formula(rho * kpk, lon, Fz, mu * lon.D / tyre.mu) * (sx / rho)
    fy = magic_formula(rho * apk, lat, Fz, mu * lat.D / tyre.mu) * (sy / rho)
    return fx, fy
