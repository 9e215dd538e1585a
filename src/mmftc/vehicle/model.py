"""The control-oriented model of Sections 2 and 3.2.1: eqs. (1)-(8) and (11)-(16), typos corrected.

State  x = [beta, gamma, alpha_f, alpha_r, kappa_fl, kappa_fr, kappa_rl, kappa_rr]
Input  u = [delta_f, delta_r, T_fl, T_fr, T_rl, T_rr]

Continuous time, with F_yj = C_j alpha_j (eq. 6, axle forces), F_xi = C_ki kappa_i
(eq. 4) and v the measured speed:

    beta'    = (F_yf + F_yr)/(m v) - gamma                                     (1)
    gamma'   = (l_f F_yf - l_r F_yr + M_z)/I_z                                 (2)
    M_z      = (t_w/2)(-F_xfl + F_xfr - F_xrl + F_xrr)
    alpha_f' = -(F_yf + F_yr)/(m v) - (v/L)(alpha_f - alpha_r - delta_f + delta_r)
               - l_f/(v I_z) (l_f F_yf - l_r F_yr + M_z) + delta_f'            (7)
    alpha_r' = -(F_yf + F_yr)/(m v) - (v/L)(alpha_f - alpha_r - delta_f + delta_r)
               + l_r/(v I_z) (l_f F_yf - l_r F_yr + M_z) + delta_r'            (8)
    kappa_i' = r (T_i - T_rr,i)/(J v) - r^2 C_ki kappa_i/(J v)
               - 4 (1 + kappa_i) C_ki kappa_i/(m v)                            (5)

docs/model.md derives these and lists every difference from the printed text.
The steer rates enter only as the jump ``S (u(k) - u(k-1))`` of the slip angles
when a new steer command is applied (``S`` maps delta_f to alpha_f and delta_r to
alpha_r).

In the front-steer-only layout (``ModelParams.rear_steer = False``) delta_r is absent: the model
reads u[1] as zero, its column of B and of S (``steer_map``) is zero, and the steer read from the
state has delta_r = 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
from scipy.linalg import expm

from mmftc._jit import use_compiled
from mmftc.params import G, Vehicle
from mmftc.vehicle import kernels
from mmftc.vehicle.geometry import kinematic_steer as _steer_of_slip_angles
from mmftc.vehicle.tyre import secant_stiffness, slip_stiffness

N_X = 8
N_U = 6
S_STEER = np.zeros((N_X, N_U))
S_STEER[2, 0] = 1.0
S_STEER[3, 1] = 1.0
S_STEER.setflags(write=False)
S_FRONT = np.zeros((N_X, N_U))
S_FRONT[2, 0] = 1.0
S_FRONT.setflags(write=False)
_SIDE = np.array([-1.0, 1.0, -1.0, 1.0])
_PerWheel = tuple[float, float, float, float]
"""One value per wheel fl, fr, rl, rr."""


def steer_map(rear_steer: bool = True) -> np.ndarray:
    """S: the jump of the slip angles a steer command makes (delta_f -> alpha_f, and delta_r ->
    alpha_r where the car has a rear steer).  Read-only."""
    return S_STEER if rear_steer else S_FRONT


@dataclass(frozen=True)
class ModelParams:
    """Constants of the control-oriented model (all SI)."""

    m: float
    Iz: float
    lf: float
    lr: float
    track: float
    r: float
    J: float
    C_af: float
    """Front axle cornering stiffness (both tyres), N/rad (eq. 6)."""
    C_ar: float
    """Rear axle cornering stiffness, N/rad (eq. 6)."""
    C_k: tuple[float, float, float, float]
    """Longitudinal slip stiffness of each wheel, N (eq. 4)."""
    T_rr: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    """Rolling-resistance torque of each wheel, N·m (0 gives the paper's eq. 5 exactly)."""
    v_min: float = 2.0
    """Floor of the speed in the denominators, m/s."""
    rear_steer: bool = True
    """False: the front-steer-only layout, delta_r absent (its input ignored, its columns zero)."""

    @property
    def L(self) -> float:
        return self.lf + self.lr

    @property
    def S(self) -> np.ndarray:
        """The steer map of this model's layout (:func:`steer_map`)."""
        return steer_map(self.rear_steer)

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle, mu: float | np.ndarray | None = None, Fz=None,
                     rolling_resistance: bool = True, v_min: float = 2.0,
                     x_operating=None) -> ModelParams:
        """Linearised tyre stiffnesses at the loads ``Fz`` (default static) and friction ``mu`` (one
        value, or one per wheel fl, fr, rl, rr: a split-mu road).

        With ``x_operating`` (a state [beta, gamma, alpha_f, alpha_r, kappa x4]) the
        stiffnesses are the secants F(x)/x of the Magic Formula at its slip angles and slip
        ratios, so that eqs. (4) and (6) give the tyre forces exactly there; without it they
        are the slopes at zero slip.
        """
        b = vehicle.body
        mu = vehicle.tyre.mu if mu is None else mu
        mu = float(mu) if np.ndim(mu) == 0 else np.asarray(mu, dtype=float)   # one, or one per wheel (4)
        fz = np.asarray(b.static_loads() if Fz is None else Fz, dtype=float)
        lat, lon = vehicle.tyre.lateral, vehicle.tyre.longitudinal
        mu_lat = mu * lat.D / vehicle.tyre.mu
        if x_operating is None:
            c_y = slip_stiffness(lat, fz, mu_lat)
            c_k = slip_stiffness(lon, fz, mu)
        else:
            xo = np.asarray(x_operating, dtype=float)
            alpha = np.array([xo[2], xo[2], xo[3], xo[3]])
            c_y = secant_stiffness(alpha, lat, fz, mu_lat)
            c_k = secant_stiffness(xo[4:8], lon, fz, mu)
        t_rr = b.r * b.rolling_resistance * fz if rolling_resistance else np.zeros(4)
        return cls(m=b.m, Iz=b.Iz, lf=b.lf, lr=b.lr, track=b.track, r=b.r, J=b.J,
                   C_af=float(c_y[0] + c_y[1]), C_ar=float(c_y[2] + c_y[3]),
                   C_k=cast(_PerWheel, tuple(float(c) for c in c_k)),     # fz: the four wheels' loads
                   T_rr=cast(_PerWheel, tuple(float(t) for t in t_rr)),
                   v_min=v_min, rear_steer=vehicle.limits.rear_steer)

    def understeer_gradient(self) -> float:
        """K = m/L^2 (l_r/C_f - l_f/C_r), s²/m²: gamma_ss = v delta / (L (1 + K v^2))."""
        return self.m / self.L ** 2 * (self.lr / self.C_af - self.lf / self.C_ar)


def _speed(v, mp: ModelParams):
    return np.maximum(np.asarray(v, dtype=float), mp.v_min)


def derivatives(x, u, v, mp: ModelParams, u_dot=None):
    """dx/dt of the control-oriented model; batch over leading axes."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    v = _speed(v, mp)
    ck = np.asarray(mp.C_k)
    fyf = mp.C_af * x[..., 2]
    fyr = mp.C_ar * x[..., 3]
    kap = x[..., 4:8]
    fx = ck * kap
    mz = 0.5 * mp.track * (fx * _SIDE).sum(axis=-1)
    p = mp.lf * fyf - mp.lr * fyr + mz
    lat = (fyf + fyr) / (mp.m * v)
    delta_r = u[..., 1] if mp.rear_steer else 0.0
    kin = (v / mp.L) * (x[..., 2] - x[..., 3] - u[..., 0] + delta_r)
    out = np.empty(np.broadcast_shapes(x.shape, u.shape[:-1] + (N_X,)))
    out[..., 0] = lat - x[..., 1]
    out[..., 1] = p / mp.Iz
    out[..., 2] = -lat - kin - mp.lf * p / (v * mp.Iz)
    out[..., 3] = -lat - kin + mp.lr * p / (v * mp.Iz)
    vv = v[..., None]
    out[..., 4:8] = (mp.r * (u[..., 2:6] - np.asarray(mp.T_rr)) / (mp.J * vv)
                     - mp.r ** 2 * fx / (mp.J * vv)
                     - 4.0 * (1.0 + kap) * fx / (mp.m * vv))
    if u_dot is not None:
        u_dot = np.asarray(u_dot, dtype=float)
        out[..., 2] += u_dot[..., 0]
        if mp.rear_steer:
            out[..., 3] += u_dot[..., 1]
    return out


def jacobians(x, u, v, mp: ModelParams):
    """Analytic Jacobians A = df/dx (8x8) and B = df/du (8x6) at one operating point."""
    x = np.asarray(x, dtype=float)
    v = float(_speed(v, mp))
    m, Iz, lf, lr, L = mp.m, mp.Iz, mp.lf, mp.lr, mp.L
    ck = np.asarray(mp.C_k)
    half = 0.5 * mp.track
    A = np.zeros((N_X, N_X))
    B = np.zeros((N_X, N_U))
    caf, car = mp.C_af, mp.C_ar
    mz_k = half * _SIDE * ck                    # d M_z / d kappa_i
    # beta
    A[0, 1] = -1.0
    A[0, 2] = caf / (m * v)
    A[0, 3] = car / (m * v)
    # gamma
    A[1, 2] = lf * caf / Iz
    A[1, 3] = -lr * car / Iz
    A[1, 4:8] = mz_k / Iz
    # alpha_f, alpha_r
    for row, lever in ((2, -lf), (3, lr)):
        A[row, 2] = -caf / (m * v) - v / L + lever * lf * caf / (v * Iz)
        A[row, 3] = -car / (m * v) + v / L - lever * lr * car / (v * Iz)
        A[row, 4:8] = lever * mz_k / (v * Iz)
        B[row, 0] = v / L
        B[row, 1] = -v / L if mp.rear_steer else 0.0
    # kappa
    kap = x[4:8]
    for i in range(4):
        A[4 + i, 4 + i] = -mp.r ** 2 * ck[i] / (mp.J * v) - 4.0 * ck[i] * (1.0 + 2.0 * kap[i]) / (m * v)
        B[4 + i, 2 + i] = mp.r / (mp.J * v)
    return A, B


def zoh_integral(A, Ts: float, compiled: bool | None = None):
    """(Phi, Gamma0) = (e^{A Ts}, integral_0^Ts e^{A t} dt).

    The numpy reference: scipy's ``expm`` of the augmented matrix [[A Ts, I Ts], [0, 0]].  On the
    compiled path (``mmftc._jit.use_compiled(compiled)``; ``compiled=None``: the global switch)
    ``kernels.zoh``, scaling and squaring of the series, ~20x faster on 8 x 8; they agree to
    1e-13 (tested)."""
    if use_compiled(compiled):
        return kernels.zoh(np.ascontiguousarray(A, dtype=np.float64), float(Ts))
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = A * Ts
    M[:n, n:] = np.eye(n) * Ts
    E = expm(M)
    return np.ascontiguousarray(E[:n, :n]), np.ascontiguousarray(E[:n, n:])


def linearise_discretise(x, u, v, mp: ModelParams, Ts: float, compiled: bool | None = None):
    """Linearise the model at ``(x, u)`` and integrate the linearised model exactly over Ts (ZOH).

    Returns ``(Phi, B_xi, g)`` of ``xi(k+1) = Phi xi(k) + B_xi w(k) + g`` in the steer-free
    coordinates ``xi = x - S u`` (``Phi = e^{A Ts}``, ``B_xi = Phi S - S + Gamma0 B``,
    ``g = Gamma0 c`` with ``c = f(x, u) - A x - B u``).  ``discrete_linear`` and
    ``lqr_mpc.step_model`` are built on it; ``compiled`` selects the ZOH (see
    :func:`zoh_integral`).
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    A, B = jacobians(x, u, v, mp)
    c = derivatives(x, u, v, mp) - A @ x - B @ u
    Phi, G0 = zoh_integral(A, Ts, compiled)
    S = mp.S
    return Phi, Phi @ S - S + G0 @ B, G0 @ c


def discrete_linear(x0, u0, u_prev, v, mp: ModelParams, Ts: float, method: str = "zoh"):
    """Affine discrete model ``x(k+1) ~ Ad x(k) + Bd u(k) + dd`` about ``(x0, u0)``.

    ``method="euler"`` is the paper's eqs. (11)-(16): ``x + Ts f(x, u) + S (u - u_prev)``.
    ``method="zoh"`` (the default) applies the steer jump, then integrates the
    linearised model exactly over Ts.  It matters: the wheel-slip modes have time
    constants of a few ms, and with Ts = 50 ms forward Euler maps them to
    ``1 + Ts*lambda`` of about -12, an unstable discrete model (docs/model.md).
    """
    x0 = np.asarray(x0, dtype=float)
    u0 = np.asarray(u0, dtype=float)
    u_prev = np.asarray(u_prev, dtype=float)
    S = mp.S
    if method == "euler":
        A, B = jacobians(x0, u0, v, mp)
        c = derivatives(x0, u0, v, mp) - A @ x0 - B @ u0
        return np.eye(N_X) + Ts * A, Ts * B + S, Ts * c - S @ u_prev
    if method == "zoh":
        Phi, B_xi, g = linearise_discretise(x0 + S @ (u0 - u_prev), u0, v, mp, Ts)
        return Phi, B_xi + S, g - Phi @ S @ u_prev
    raise ValueError(f"method = {method!r} is not allowed: must be 'zoh' or 'euler'")


def predict(x, u, u_prev, v, mp: ModelParams, Ts: float, method: str = "zoh"):
    """One-step prediction x(k+1) from x(k), the new input u(k) and the previous u(k-1)."""
    Ad, Bd, dd = discrete_linear(x, u, u_prev, v, mp, Ts, method)
    return Ad @ np.asarray(x, dtype=float) + Bd @ np.asarray(u, dtype=float) + dd


def kinematic_steer(x, v, mp: ModelParams):
    """The steer angles in force, read from the state: delta_f = beta + alpha_f + l_f gamma/v,
    delta_r = beta + alpha_r - l_r gamma/v (the kinematics of the slip angles).

    Returns a 6-vector with the torque entries zero, so ``x - S_STEER @ kinematic_steer(x)``
    is the state in the steer-free coordinates xi that the LQR-MPC predicts in.
    """
    x = np.asarray(x, dtype=float)
    v = float(_speed(v, mp))
    out = np.zeros(x.shape[:-1] + (N_U,))
    d_f, d_r = _steer_of_slip_angles(x[..., 0], x[..., 1], x[..., 2], x[..., 3], v, mp.lf, mp.lr)
    out[..., 0] = d_f
    if mp.rear_steer:
        out[..., 1] = d_r
    return out


__all__ = ["ModelParams", "derivatives", "jacobians", "discrete_linear", "linearise_discretise", "predict",
           "zoh_integral", "S_STEER", "S_FRONT", "steer_map", "N_X", "N_U", "G"]
