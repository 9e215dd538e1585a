"""The 8DOF vehicle plant: the truth model the controllers are tested against (Fig. 6).

Degrees of freedom: longitudinal, lateral, yaw and roll of the body, and the spin
of the four wheels.  Load transfer is lateral (elastic through the roll of the
sprung mass, geometric through the roll centres, and through the unsprung
masses) and longitudinal.  Inputs are the front and rear road-wheel steer
angles and the four in-wheel motor torques; the road friction is given per
wheel and may change from one control period to the next.

The state vector (``PLANT_STATE_NAMES``) is

    [X, Y, psi, vx, vy, gamma, phi, phi_dot, w_fl, w_fr, w_rl, w_rr, ax_f, ay_f]

X, Y, psi: position and heading on the ground (m, m, rad); vx, vy: velocity of
the CG in the body frame (m/s); gamma: yaw rate (rad/s); phi, phi_dot: roll
angle and rate (rad, rad/s; positive right side down, as in a left turn);
w_*: wheel spin (rad/s); ax_f, ay_f: the accelerations seen by the longitudinal
and roll-centre load transfer, first-order lags of the CG acceleration with
time constant ``VehicleParams.load_transfer_tau`` (they stand for the pitch and
heave dynamics that the model leaves out, and break the algebraic loop between
load and tyre force).

Everything is vectorised over leading batch axes: a state of shape ``(..., 14)``,
inputs ``(..., 6)``, friction ``(..., 4)``.  The equations are in docs/model.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mmftc._jit import use_compiled
from mmftc.params import G, ROLLING_RESISTANCE_SPEED, Vehicle, VehicleParams
from mmftc.vehicle.geometry import wheel_positions
from mmftc.vehicle.tyre import combined_forces, slip_stiffness

PLANT_STATE_NAMES: tuple[str, ...] = (
    "X", "Y", "psi", "vx", "vy", "gamma", "phi", "phi_dot",
    "w_fl", "w_fr", "w_rl", "w_rr", "ax_f", "ay_f",
)
N_PLANT = len(PLANT_STATE_NAMES)
IX, IY, IPSI, IVX, IVY, IGAMMA, IPHI, IPHID = range(8)
IW = slice(8, 12)
IAX, IAY = 12, 13

"""Speed scale of the tanh that makes rolling resistance smooth through standstill, m/s."""


@dataclass(frozen=True)
class PlantConfig:
    """How the plant is integrated."""

    substeps: int = 20
    """Fewest RK4 substeps per control period (more are taken where the wheel dynamics need them)."""
    v_min: float = 2.0
    """Speed below which the slip denominators are held at v_min, m/s (regularises slip at low speed)."""
    stability_margin: float = 2.0
    """Largest |lambda h| allowed for the fastest wheel-spin mode (RK4 is stable up to 2.78)."""
    max_substeps: int = 2000
    """Hard cap on substeps per control period."""
    compiled: bool | None = None
    """None (the default): the global switch ``mmftc._jit.use_compiled()`` decides whether to
    integrate with the numba-compiled equations (``fastplant.py``: the same model, ~60x faster)
    or the numpy reference here; True/False pins one path (read when the plant is built)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ValueError(f"PlantConfig.substeps = {self.substeps!r} is not allowed: must be an integer >= 1")
        if not (math.isfinite(self.v_min) and self.v_min > 0):
            raise ValueError(f"PlantConfig.v_min = {self.v_min!r} is not allowed: must be > 0")
        if not (0 < self.stability_margin <= 2.78):
            raise ValueError(f"PlantConfig.stability_margin = {self.stability_margin!r} is not allowed: "
                             "must be in (0, 2.78]")
        if not (isinstance(self.max_substeps, int) and self.max_substeps >= self.substeps):
            raise ValueError(f"PlantConfig.max_substeps = {self.max_substeps!r} is not allowed: "
                             "must be an integer >= substeps")


def wheel_loads(ax, ay, roll_moment, body: VehicleParams):
    """Vertical loads [fl, fr, rl, rr] from the accelerations and the suspension roll moment, N.

    Static load, plus the longitudinal transfer ``m ax h / (2L)``, plus the lateral
    transfer of each axle: the axle's share of the suspension roll moment
    ``K_phi phi + C_phi phi'``, the roll-centre part ``m_s ay (l_other/L) h_rc`` and the
    unsprung part ``2 m_u ay r``, all over the track.  A positive ay (left turn)
    loads the right wheels.  Loads never go below zero (wheel lift).
    """
    b = body
    ax = np.asarray(ax, dtype=float)[..., None]
    ay = np.asarray(ay, dtype=float)[..., None]
    roll_moment = np.asarray(roll_moment, dtype=float)[..., None]
    eps = np.array([b.roll_front_share, b.roll_front_share,
                    1 - b.roll_front_share, 1 - b.roll_front_share])
    axle_share = np.array([b.lr, b.lr, b.lf, b.lf]) / b.L
    lateral = (eps * roll_moment + b.m_sprung * ay * axle_share * b.h_rc
               + 2.0 * b.m_unsprung * ay * b.r) / b.track
    longitudinal = b.m * ax * b.h / (2.0 * b.L) * np.array([-1.0, -1.0, 1.0, 1.0])
    side = np.array([-1.0, 1.0, -1.0, 1.0])
    return np.maximum(np.asarray(b.static_loads()) + longitudinal + side * lateral, 0.0)


def quasi_static_loads(ax, ay, body: VehicleParams):
    """Wheel loads in steady state at the accelerations (ax, ay), e.g. from an IMU, N.

    The steady roll angle is ``m_s h_s ay / (K_phi - m_s g h_s)``.
    """
    b = body
    msh = b.m_sprung * b.h_s
    phi = msh * np.asarray(ay, dtype=float) / (b.K_roll - msh * G)
    return wheel_loads(ax, ay, b.K_roll * phi, b)


class Plant:
    """The 8DOF plant for one vehicle description (configuration only, no run state); it
    implements the plant protocol (``mmftc.vehicle.protocol.PlantProtocol``).

    >>> from mmftc.params import vehicle_preset
    >>> plant = Plant(vehicle_preset())
    >>> s = plant.initial_state(20.0)
    >>> s2 = plant.step(s, [0.01, 0, 50, 50, 50, 50], 1.0, 0.05)
    >>> bool(s2[5] > 0)  # a left steer gives a positive yaw rate
    True
    """

    state_names: tuple[str, ...] = PLANT_STATE_NAMES
    """The plant protocol's names of the state's entries (``mmftc.vehicle.protocol``)."""

    def __init__(self, vehicle: Vehicle, config: PlantConfig | None = None):
        self.vehicle = vehicle
        self.config = config or PlantConfig()
        b = vehicle.body
        self._xw, self._yw = wheel_positions(b)
        self._fz_static = np.array(b.static_loads())
        ms, hs = b.m_sprung, b.h_s
        self._det = b.m * b.Ix - (ms * hs) ** 2
        # largest slip stiffness of any wheel (at twice the largest static load), for the substep bound
        self._k_max = float(slip_stiffness(vehicle.tyre.longitudinal, 2.0 * self._fz_static.max(), 1.5))
        self._fast = self._packed = None
        if use_compiled(self.config.compiled):
            from mmftc.vehicle import fastplant, kernels
            self._fast = fastplant
            self._packed = kernels.pack(vehicle, self.config.v_min)

    # ------------------------------------------------------------------
    def initial_state(self, speed: float, heading: float = 0.0) -> np.ndarray:
        """Straight-ahead motion at ``speed`` with the wheels rolling freely."""
        s = np.zeros(N_PLANT)
        s[IPSI] = heading
        s[IVX] = speed
        s[IW] = speed / self.vehicle.body.r
        return s

    # ------------------------------------------------------------------
    def wheel_kinematics(self, s, u):
        """Slip ratio and slip angle of each wheel (shape (..., 4) each)."""
        vx, vy, gam = s[..., IVX, None], s[..., IVY, None], s[..., IGAMMA, None]
        rear = u[..., 1] if self.vehicle.limits.rear_steer else np.zeros_like(u[..., 1])   # no rear steer: none
        d = np.stack([u[..., 0], u[..., 0], rear, rear], axis=-1)
        vxi = vx - self._yw * gam
        vyi = vy + self._xw * gam
        c, sn = np.cos(d), np.sin(d)
        vl = vxi * c + vyi * sn
        vt = -vxi * sn + vyi * c
        den = np.maximum(np.abs(vl), self.config.v_min)
        kappa = (s[..., IW] * self.vehicle.body.r - vl) / den
        alpha = -np.arctan(vt / den)
        return kappa, alpha, c, sn

    def vertical_loads(self, s):
        """Vertical load of each wheel (shape (..., 4)), N; never negative."""
        b = self.vehicle.body
        roll_moment = b.K_roll * s[..., IPHI] + b.C_roll * s[..., IPHID]
        return wheel_loads(s[..., IAX], s[..., IAY], roll_moment, b)

    def forces(self, s, u, mu):
        """Tyre forces: a dict of per-wheel arrays (wheel frame and body frame) and loads."""
        fz = self.vertical_loads(s)
        kappa, alpha, c, sn = self.wheel_kinematics(s, u)
        fxw, fyw = combined_forces(kappa, alpha, fz, np.asarray(mu, dtype=float), self.vehicle.tyre)
        return {
            "Fz": fz, "kappa": kappa, "alpha": alpha, "Fxw": fxw, "Fyw": fyw,
            "Fx": fxw * c - fyw * sn, "Fy": fxw * sn + fyw * c,
        }

    def derivatives(self, s, u, mu):
        """ds/dt of the 8DOF model.  ``s`` (..., 14), ``u`` (..., 6), ``mu`` (..., 4) or scalar."""
        s = np.asarray(s, dtype=float)
        u = np.asarray(u, dtype=float)
        b = self.vehicle.body
        f = self.forces(s, u, mu)
        vx, vy, gam = s[..., IVX], s[..., IVY], s[..., IGAMMA]
        phi, phid, psi = s[..., IPHI], s[..., IPHID], s[..., IPSI]
        w = s[..., IW]

        fx_sum = f["Fx"].sum(axis=-1)
        fy_sum = f["Fy"].sum(axis=-1)
        mz = (self._xw * f["Fy"] - self._yw * f["Fx"]).sum(axis=-1)
        drag = 0.5 * b.air_density * b.drag_area * vx * np.abs(vx)

        ax = (fx_sum - drag) / b.m                      # CG acceleration, body x
        msh = b.m_sprung * b.h_s
        rhs_y = fy_sum - b.m * vx * gam                 # m vy' - ms hs phi'' = rhs_y
        rhs_r = msh * vx * gam + (msh * G - b.K_roll) * phi - b.C_roll * phid
        vy_dot = (b.Ix * rhs_y + msh * rhs_r) / self._det
        phi_dd = (msh * rhs_y + b.m * rhs_r) / self._det
        ay = vy_dot + vx * gam                          # CG acceleration, body y

        rr = b.rolling_resistance * f["Fz"] * np.tanh(w * b.r / ROLLING_RESISTANCE_SPEED)
        w_dot = (u[..., 2:6] - b.r * (f["Fxw"] + rr)) / b.J

        ds = np.empty(np.broadcast_shapes(s.shape, u.shape[:-1] + (1,)))
        c, sn = np.cos(psi), np.sin(psi)
        ds[..., IX] = vx * c - vy * sn
        ds[..., IY] = vx * sn + vy * c
        ds[..., IPSI] = gam
        ds[..., IVX] = ax + vy * gam
        ds[..., IVY] = vy_dot
        ds[..., IGAMMA] = mz / b.Iz
        ds[..., IPHI] = phid
        ds[..., IPHID] = phi_dd
        ds[..., IW] = w_dot
        ds[..., IAX] = (ax - s[..., IAX]) / b.load_transfer_tau
        ds[..., IAY] = (ay - s[..., IAY]) / b.load_transfer_tau
        return ds

    def accelerations(self, s, u, mu):
        """CG acceleration (ax, ay) in the body frame, m/s², from the current state and input
        (for one vehicle, by the compiled equations on the compiled path)."""
        s = np.asarray(s, dtype=float)
        if self._fast is not None and s.ndim == 1:
            ds = np.empty(14)
            self._fast.derivatives(s, np.ascontiguousarray(u, dtype=np.float64),
                                   np.ascontiguousarray(np.broadcast_to(np.asarray(mu, dtype=float), (4,))),
                                   self._packed, ds)
        else:
            ds = self.derivatives(s, u, mu)
        return ds[..., IVX] - s[..., IVY] * s[..., IGAMMA], ds[..., IVY] + s[..., IVX] * s[..., IGAMMA]

    # ------------------------------------------------------------------
    def substeps_for(self, s, mu, dt: float) -> int:
        """RK4 substeps for one period ``dt``: at least ``config.substeps``, more at low speed.

        The fastest mode is the wheel spin, with eigenvalue about
        ``-K r^2 / (J v)`` (K the slip stiffness); the substep h is chosen so that
        ``|lambda| h <= stability_margin``.  It depends on the state only, so a run
        is deterministic.
        """
        b = self.vehicle.body
        cfg = self.config
        v = max(float(np.min(np.abs(s[..., IVX]))), cfg.v_min)
        mu_max = float(np.max(mu))
        lam = self._k_max * mu_max / 1.5 * b.r ** 2 / (b.J * v) + 1.0 / b.load_transfer_tau
        n = math.ceil(dt * lam / cfg.stability_margin)
        return int(min(max(cfg.substeps, n), cfg.max_substeps))

    def step(self, s, u, mu, dt: float) -> np.ndarray:
        """Integrate over ``dt`` with the input and friction held (zero-order hold), RK4.

        ``s``: the state (``len(state_names)``), or a batch of them (B, n); ``u``: six actuator
        values (or one row per state); ``mu``: one friction, four (one per wheel) or one row per
        state; ``dt`` > 0, finite.  Anything else is a ValueError naming the argument and what is
        allowed (a non-finite entry of ``s`` or ``u`` is integrated as it is: the loop's divergence
        check reads the result)."""
        s = np.array(s, dtype=float)
        u = np.asarray(u, dtype=float)
        self._check_step(s, u, mu, dt)
        mu = np.broadcast_to(np.asarray(mu, dtype=float), s.shape[:-1] + (4,))
        n = self.substeps_for(s, mu, dt)
        if self._fast is not None and s.ndim in (1, 2):
            u_ = np.ascontiguousarray(np.broadcast_to(u, s.shape[:-1] + (6,)), dtype=np.float64)
            mu_ = np.ascontiguousarray(mu, dtype=np.float64)
            if s.ndim == 1:
                return self._fast.rk4(s, u_, mu_, self._packed, float(dt), int(n))
            return self._fast.rk4_batch(np.ascontiguousarray(s), u_, mu_, self._packed, float(dt), int(n))
        h = dt / n
        f = self.derivatives
        for _ in range(n):
            k1 = f(s, u, mu)
            k2 = f(s + 0.5 * h * k1, u, mu)
            k3 = f(s + 0.5 * h * k2, u, mu)
            k4 = f(s + h * k3, u, mu)
            s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return s

    def _check_step(self, s: np.ndarray, u: np.ndarray, mu, dt) -> None:
        n = len(self.state_names)
        if s.ndim not in (1, 2) or s.shape[-1] != n:
            raise ValueError(f"Plant.step: the state has shape {s.shape}; allowed: ({n},) (the plant's states, "
                             f"{', '.join(self.state_names[:4])}, ...) or (B, {n}) for a batch")
        if u.shape not in ((6,), s.shape[:-1] + (6,)):
            raise ValueError(f"Plant.step: the input has shape {u.shape}; allowed: (6,) (delta_f, delta_r, T_fl, "
                             f"T_fr, T_rl, T_rr)" + (f" or {s.shape[:-1] + (6,)}" if s.ndim == 2 else ""))
        m = np.asarray(mu, dtype=float)
        if m.shape not in ((), (4,), s.shape[:-1] + (4,)) or not np.all(np.isfinite(m)) or np.any(m <= 0):
            shown = repr(float(m)) if m.ndim == 0 else np.array2string(m, threshold=8)
            raise ValueError(f"Plant.step: mu = {shown} is not allowed: one friction or "
                             "four (fl, fr, rl, rr), each finite and > 0")
        if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)) or not math.isfinite(dt) or dt <= 0:
            raise ValueError(f"Plant.step: dt = {dt!r} is not allowed: must be a finite number of seconds > 0")

    # ------------------------------------------------------------------
    def measure(self, s, u):
        """The control-oriented state x = [beta, gamma, alpha_f, alpha_r, kappa x4] (Section 3.2.1).

        ``u`` is the input being applied (the steer angles enter the slip angles).
        alpha_f and alpha_r are the means over the axle's two wheels.
        """
        s = np.asarray(s, dtype=float)
        kappa, alpha, _, _ = self.wheel_kinematics(s, np.asarray(u, dtype=float))
        beta = np.arctan2(s[..., IVY], np.maximum(s[..., IVX], self.config.v_min))
        x = np.empty(s.shape[:-1] + (8,))
        x[..., 0] = beta
        x[..., 1] = s[..., IGAMMA]
        x[..., 2] = 0.5 * (alpha[..., 0] + alpha[..., 1])
        x[..., 3] = 0.5 * (alpha[..., 2] + alpha[..., 3])
        x[..., 4:8] = kappa
        return x
