"""A supervisor in the style of the simplex architecture: the fault-tolerant command goes out only
where it keeps the stable handling envelope, or where the nominal law would not keep it either.

The simplex architecture (Sha, 2001; Seto, Krogh, Sha and Chutinan, 1998) runs a high-performance
controller beside a verified safety controller, and a decision module passes the first one's
command only while the plant stays in a region from which the safety controller can recover it.
Here the high-performance controller is the MMFTCS, the safety controller its nominal LQR-MPC (the
single MPC's law, mode 8 designed for healthy actuators, with the same disturbance estimate), and
the region the envelope of ``envelope.py``, checked on the one-horizon prediction of the control
model with the command held and the actuators delivering what the controller believes they do
(``BankController.believed_delivery``: sigma u + Delta), and each wheel's commanded torque within
what its tyre passes on (``EnvelopeConfig.torque_limits``), as if the motor delivered it whole: the
wheel spins within a sample, faster than the linear prediction sees, and a wrong belief of a stuck
motor (an offset the command "cancels") must not let a healthy motor spin its wheel; a real fault's
compensation stays inside it (a stuck motor's cancelling command and a weak motor's larger one
stay within the tyre's grip).  With ``healthy_check`` the states are also predicted delivering it
whole (healthy actuators), a command judged by the worse of the two.  That check is off by
default: it cuts the compensation of every real loss of effectiveness (a weak steer's larger
command, delivered whole, leaves the envelope), and on faults-offnominal it took the fault cost's
p90 from 0.57 to 0.90 of mpc's (docs/safety.md).  Per sample:

1. the MMFTCS's command u_m predicts inside the envelope: it goes out;
2. otherwise the nominal command u_n is solved (one more QP; only then);
3. u_n predicts inside: the command nearest u_m on the segment from u_n to u_m that keeps the
   envelope goes out, ``u_n + theta (u_m - u_n)`` with the largest such theta (exact: the
   prediction is affine in the command);
4. neither predicts inside: u_m goes out if it leaves the envelope no more than u_n (to the
   tolerance: two nearly equal commands do not flap); otherwise, the command that leaves it least
   on the segment (an 11-point search), counted as a fallback (while it recovers, the search stops
   at the share the recovery allows).

After an intervention u_m's share theta rises back to 1 over ``recovery_s`` (the simplex
architecture's dwell in the safety controller: a command the one-horizon prediction misjudged does
not take over again at the next sample); while it recovers, u_n is solved every sample.

Every convex combination of u_n and u_m keeps the hard limits both keep (angle, rate, torque), so
the supervisor never makes a command the actuators cannot take.  A step where the nominal QP fails
falls back to u_n as the bank gives it (the LQR law, clipped), still counted, never raised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmftc._jit import njit

SEARCH_POINTS = 11
"""Points of the segment searched where neither end keeps the envelope."""


@dataclass(frozen=True)
class SupervisorConfig:
    enabled: bool = True
    """Check every command (the MMFTCS's); False: the MMFTCS's command always goes out."""
    tolerance: float = 0.02
    """Relative excess over a limit still counted as inside (the prediction is a linearised model's):
    0.02 is 2 % of each limit."""
    healthy_check: bool = False
    """Judge a command also by what healthy actuators would make of it (delivered whole), not only
    by the controller's belief; False: the belief alone."""
    torque_share: float = 0.9
    """The supervisor's check of each wheel's commanded torque: at most this share of what its tyre
    passes on (``EnvelopeConfig.torque_limits`` at this share).  Looser than the QPs' bound on what
    is delivered (``torque_friction``, 0.7): at 0.7 it cut the compensation of motor offsets at the
    limit of friction (faults-offnominal's fault cost over mpc's p90 0.616), at 0.9 it keeps it
    (docs/safety.md)."""
    torque_step: float = 1.0
    """A wheel torque command moves by at most this share of what its tyre passes on
    (``EnvelopeConfig.torque_limits``) from one sample to the next, after the decision: a torque
    reversal beyond the tyre's grip within a sample spins the wheel before the prediction sees it
    (measured: a wrong belief of stuck motors in a lane change with the front steer dead swung the
    inner wheels' torques by 1,800 N·m a sample).  A fault's compensation goes through one sample
    later.  0: no limit."""
    recovery_s: float = 1.0
    """After the supervisor stepped in, the MMFTCS's share of the command (theta) rises back to 1 over
    this many seconds, not at once: the simplex architecture's dwell in the safety controller, so that
    a command the one-horizon prediction misjudges cannot take over again the next sample (0: at
    once)."""

    def __post_init__(self) -> None:
        if not isinstance(self.healthy_check, bool):
            raise ValueError(f"SupervisorConfig.healthy_check = {self.healthy_check!r} is not allowed: must be "
                             "true or false")
        if not isinstance(self.enabled, bool):
            raise ValueError(f"SupervisorConfig.enabled = {self.enabled!r} is not allowed: must be true or false")
        t = self.tolerance
        if not (isinstance(t, (int, float)) and np.isfinite(t) and 0.0 <= t <= 1.0):
            raise ValueError(f"SupervisorConfig.tolerance = {t!r} is not allowed: must be in [0, 1]")
        sh = self.torque_share
        if not (isinstance(sh, (int, float)) and np.isfinite(sh) and 0.0 < sh <= 2.0):
            raise ValueError(f"SupervisorConfig.torque_share = {sh!r} is not allowed: must be in (0, 2]")
        ts = self.torque_step
        if not (isinstance(ts, (int, float)) and np.isfinite(ts) and 0.0 <= ts <= 10.0):
            raise ValueError(f"SupervisorConfig.torque_step = {ts!r} is not allowed: must be in [0, 10] (0: no limit)")
        r = self.recovery_s
        if not (isinstance(r, (int, float)) and np.isfinite(r) and 0.0 <= r <= 60.0):
            raise ValueError(f"SupervisorConfig.recovery_s = {r!r} is not allowed: must be in [0, 60]")


@dataclass(frozen=True)
class Decision:
    u: np.ndarray
    active: bool
    """The MMFTCS's command was replaced."""
    theta: float
    """The share of the MMFTCS's command in what went out (1: it went out as it was)."""
    fallback: bool
    """Neither command kept the envelope and the nominal one left it less."""
    excess: float
    """The predicted relative excess of what went out (<= 0 inside)."""


def held_prediction(Phi, B_xi, g, xi0, S, sigma, delta, rho: int):
    """The predicted states x(k+1..k+rho) as ``a[j] + M[j] u`` for a command u held over the
    horizon, delivered as ``sigma u + delta``: (a (rho, 8), M (rho, 8, 6))."""
    Bs = B_xi * sigma[None, :]
    Ss = S * sigma[None, :]
    c = B_xi @ delta + g
    sd = S @ delta
    a = np.empty((rho, 8))
    M = np.empty((rho, 8, 6))
    xi = np.asarray(xi0, dtype=float)
    Mx = np.zeros((8, 6))
    for j in range(rho):
        xi = Phi @ xi + c
        Mx = Phi @ Mx + Bs
        a[j] = xi + sd
        M[j] = Mx + Ss
    return a, M


@njit(cache=True)
def held_excess(Phi, Bxi, g, xi0, s_rear, sig, dl, rho, u, lims, tlims):
    """The relative excess of the command u held over the horizon (the first check of
    :func:`supervise`, in one compiled call): the predicted states of :func:`held_prediction` (the
    steer map S with ``s_rear`` its delta_r -> alpha_r entry) against ``lims`` (8), and the four
    wheel torques of u against ``tlims`` (4); <= 0 inside.  The bank controller's compiled path
    runs it before anything else, the same number as ``supervise``'s to round-off (tested)."""
    w = np.empty(6)
    for a in range(6):
        w[a] = sig[a] * u[a] + dl[a]
    xi = xi0.copy()
    xn = np.empty(8)
    ex = -np.inf
    for _ in range(rho):
        for i in range(8):
            acc = g[i]
            for k in range(8):
                acc += Phi[i, k] * xi[k]
            for a in range(6):
                acc += Bxi[i, a] * w[a]
            xn[i] = acc
        for i in range(8):
            xi[i] = xn[i]
            x = xn[i]
            if i == 2:
                x += w[0]
            elif i == 3:
                x += s_rear * w[1]
            e = (abs(x) - lims[i]) / lims[i]
            if e > ex:
                ex = e
    for i in range(4):
        e = (abs(u[2 + i]) - tlims[i]) / tlims[i]
        if e > ex:
            ex = e
    return ex


def _excess(X, lims):
    """The largest relative excess over the limits of predictions X (<= 0 inside)."""
    return float(((np.abs(X) - lims) / lims).max())


def supervise(u_m, nominal, a, M, lims, cfg: SupervisorConfig, theta_max: float = 1.0) -> Decision:
    """The decision of the module docstring.  ``nominal``: a callable giving u_n (called only when
    u_m leaves the envelope, or while ``theta_max`` < 1); ``a`` (H, rho, 8), ``M`` (H, rho, 8, 6):
    :func:`held_prediction` under each of H beliefs of what the actuators deliver (the controller's,
    and healthy actuators): a command is judged by its worst prediction, so that a wrong fault
    estimate cannot hide a command the healthy actuators would turn into wheel spin; ``lims`` (8):
    the limits, SI (an infinite one never binds), broadcast to ``a``; ``theta_max``: the largest
    share of u_m allowed now (the recovery after an intervention, ``SupervisorConfig.recovery_s``).
    Any rows of the form ``a + M u`` with their limits can be given (flattened, a (R,), M (R, 6),
    lims (R,)): the bank controller adds the wheel torques as commanded (module docstring)."""
    u_m = np.asarray(u_m, dtype=float)
    a = np.asarray(a, dtype=float)
    lims = np.broadcast_to(np.asarray(lims, dtype=float), a.shape).reshape(-1)   # one row per limit
    a, M = a.reshape(-1), np.asarray(M, dtype=float).reshape(-1, u_m.shape[0])
    tol = cfg.tolerance
    x_m = a + M @ u_m
    e_m = _excess(x_m, lims)
    if e_m <= tol and theta_max >= 1.0:
        return Decision(u=u_m, active=False, theta=1.0, fallback=False, excess=e_m)
    u_n = np.asarray(nominal(), dtype=float)
    if u_n.shape != u_m.shape or not np.all(np.isfinite(u_n)):
        # no nominal command to fall back on: the controller's own goes out, counted
        return Decision(u=u_m, active=False, theta=1.0, fallback=True, excess=e_m)
    x_n = a + M @ u_n
    e_n = _excess(x_n, lims)
    if e_n <= tol:
        if e_m <= tol:
            theta = theta_max                     # both inside: every point between them is too
        else:
            d = M @ (u_m - u_n)                   # the predicted change from u_n to u_m
            lim = lims * (1.0 + tol)
            with np.errstate(divide="ignore", invalid="ignore"):
                up = np.where(d > 0.0, (lim - x_n) / d, np.inf)
                dn = np.where(d < 0.0, (-lim - x_n) / d, np.inf)
            theta = float(np.clip(min(up.min(), dn.min(), theta_max), 0.0, 1.0))
        u = u_n + theta * (u_m - u_n)
        return Decision(u=u, active=theta < 1.0, theta=theta, fallback=False, excess=_excess(a + M @ u, lims))
    if e_m <= e_n + tol and theta_max >= 1.0:    # no worse than the nominal law (to the tolerance)
        return Decision(u=u_m, active=False, theta=1.0, fallback=False, excess=e_m)
    thetas = np.linspace(0.0, min(theta_max, 1.0), SEARCH_POINTS)
    U = u_n[None, :] + thetas[:, None] * (u_m - u_n)[None, :]
    X = a[None] + U @ M.T
    ex = ((np.abs(X) - lims) / lims).max(axis=1)
    best = int(np.flatnonzero(ex <= ex.min() + 1e-12).max())
    return Decision(u=U[best], active=True, theta=float(thetas[best]), fallback=True, excess=float(ex[best]))
