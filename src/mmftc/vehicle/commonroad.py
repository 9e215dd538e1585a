"""CommonRoad's multi-body vehicle model as an mmftc plant (the plant protocol).

``CommonRoadMBPlant(vehicle_id)`` drives ``vehiclemodels.vehicle_dynamics_mb`` of
commonroad-vehicle-models (3.x, the ``commonroad`` extra: ``pip install 'mmftc[commonroad]'``), the
29-state multi-body model of the CommonRoad benchmarks (Althoff and Würsching, "CommonRoad: Vehicle
Models", 2020), for its vehicles 1 (Ford Escort), 2 (BMW 320i) and 3 (VW Vanagon).  A scenario
names it with ``[plant] kind = "commonroad-mb"`` and ``vehicle_id``.

**Axes.**  CommonRoad's multi-body equations are written in SAE J670 vehicle axes: x forward, y
to the right, z down (its vertical equations carry +g, a positive pitch lifts the nose under drive,
its left wheels run at ``vx + T/2 * yaw rate``; measured: a positive steer gives a positive yaw rate
with the *left* wheels the loaded, faster outer ones).  The adapter turns it into ISO 8855 (x
forward, y left, z up) by the 180° rotation about x: ``Y, psi, vy, gamma``, the steer angle, the
lateral velocities of the axles and the lateral compliances change sign, so do the pitch and the
heights; the roll (right side down) and the wheel labels are the same in both.  Every quantity
this plant gives (state, ``measure``, ``accelerations``, ``vertical_loads``) is ISO 8855 as
``mmftc.vehicle.protocol`` states; a wheel's slip angle is CommonRoad's ``atan(v_t/v_l) - delta``
in its own axes, which is the protocol's ``-atan(v_t/|v_l|)`` in ISO axes, and the slip ratio is
minus CommonRoad's ``1 - R_w omega / v_l`` (positive under drive).

**Inputs.**  The model's own input is (front steer rate, longitudinal acceleration).  mmftc's six
actuator values reach it as follows:

- ``delta_f``: a steer servo, a first-order lag of time constant ``steer_time_constant`` (0.02 s)
  on the road-wheel angle, whose rate goes through CommonRoad's ``steering_constraints`` (the
  vehicle's steer rate limit, ±0.4 rad/s, and its angle limits, about ±1 rad).  The steer angle is
  a state (``delta``), so ``measure`` gives the slip angles at the steer the wheels have, which can
  lag what was asked (the protocol's servo case).
- ``delta_r``: ignored — the CommonRoad cars have no rear steer (scenarios use
  ``layout = "front-steer-only"``, so it is always 0).
- ``T_fl, T_fr, T_rl, T_rr``: each wheel's torque enters that wheel's spin equation directly,
  ``I_y_w * domega/dt = -R_w F_x + T``.  The model turns its acceleration input into exactly such
  torques (``T = m R_w a``, split front/rear by ``T_se``/``T_sb`` and equally left/right); the
  adapter calls it with zero acceleration and adds mmftc's four torques instead, so the per-wheel
  distribution, and with it the direct yaw moment of unequal torques, is kept.  What the
  acceleration input also did is kept on the sum: CommonRoad's ``acceleration_constraints`` (the
  powertrain's ``a_max`` and its power limit above ``v_switch``) bound the equivalent acceleration
  ``sum(T) / (m R_w)``; where they cut it, the excess is taken off all four wheels equally, which
  keeps the torque differences (the yaw moment).  What is lost: the model's own drivetrain (engine
  and brake split), and nothing else; there is no motor model beyond mmftc's actuator limits.
- ``mu`` (per wheel): the model has one tyre for all four wheels; a friction other than 1 scales
  its peak coefficients ``p_dx1`` and ``p_dy1`` (Pacejka's lambda_mu; the cornering and slip
  stiffness stay), ``mu = 1`` being CommonRoad's tyre as it is.  Unequal frictions use their mean
  (a scenario refuses split-mu with this plant).

**Initial state.**  ``initial_state(v)`` is the model's own straight-line equilibrium at ``v``:
the steer at 0, the suspension settled, the wheels turning at the speed their tyres need, and the
equal wheel torque that holds the speed (``speed_hold_torques``; almost nothing, as the model has
no rolling resistance or aerodynamic drag), found by Newton's method on the 25 equations
d/dt = 0 from CommonRoad's ``init_mb`` guess.

**Integration.**  RK4 with the inputs held over a period, in substeps of at most 2 ms and at most
1 / (the fastest wheel-spin eigenvalue) at low speed (the model's stiffest modes at 20 m/s are
about 270 1/s).  Pure Python: about 6 ms of wall time per 50 ms control period.  Where the model's
equations fail (a division by zero once a spun car's wheel stands still) the state becomes NaN,
which the closed loop stops on as a divergence.

The steady behaviour, the sign checks and what mmftc's controllers do on this plant are measured
in docs/interop.md ("CommonRoad's multi-body model as the plant") and tests/test_commonroad.py.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from mmftc.errors import UserInputError
from mmftc.vehicle.protocol import KINEMATIC_STATE_NAMES

EXTRA_HINT = "pip install 'mmftc[commonroad]' (or pip install commonroad-vehicle-models)"
VEHICLES = {1: "Ford Escort", 2: "BMW 320i", 3: "VW Vanagon"}
"""The CommonRoad vehicles with multi-body parameters."""

STATE_NAMES: tuple[str, ...] = KINEMATIC_STATE_NAMES + (
    "delta",                                   # front road-wheel steer angle (the servo's state), rad
    "phi", "phi_dot",                          # sprung-mass roll (right side down), rad, rad/s
    "theta", "theta_dot",                      # sprung-mass pitch (nose down), rad, rad/s
    "z_s", "vz_s",                             # sprung-mass height change (up), m, m/s
    "phi_uf", "phi_dot_uf", "vy_uf", "z_uf", "vz_uf",   # front unsprung mass: roll, lateral velocity, height
    "phi_ur", "phi_dot_ur", "vy_ur", "z_ur", "vz_ur",   # rear unsprung mass
    "w_fl", "w_fr", "w_rl", "w_rr",            # wheel spin, rad/s
    "dy_f", "dy_r",                            # lateral compliance of the front and rear joints, m
)
"""The plant's state, ISO 8855 signs (module text)."""

# ISO state entry i is _SIGN[i] * (CommonRoad state entry _CR[i]).
_CR = np.array([0, 1, 4, 3, 10, 5, 2, 6, 7, 8, 9, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22,
                23, 24, 25, 26, 27, 28])
_SIGN = np.array([1, -1, -1, 1, -1, -1, -1, 1, 1, -1, -1, -1, -1, 1, 1, -1, -1, -1, 1, 1, -1, -1, -1,
                  1, 1, 1, 1, -1, -1], dtype=float)
N_STATE = len(STATE_NAMES)
_IW = 23            # CommonRoad's first wheel-spin entry (LF, RF, LR, RR follow)
_MAX_SUBSTEP = 2e-3
_MAX_SUBSTEPS = 2000


def require_vehiclemodels():
    """The ``vehiclemodels`` package, or a UserInputError naming the extra to install."""
    try:
        import vehiclemodels
        import vehiclemodels.vehicle_dynamics_mb  # noqa: F401  (and what it needs: a broken install fails here)
        import vehiclemodels.vehicle_parameters  # noqa: F401
    except ImportError:
        raise UserInputError(f"[plant] kind = 'commonroad-mb' needs commonroad-vehicle-models: {EXTRA_HINT}") from None
    return vehiclemodels


def to_commonroad(s: np.ndarray) -> np.ndarray:
    """The CommonRoad (SAE J670) state of an ISO 8855 state of this plant."""
    x = np.empty(N_STATE)
    x[_CR] = _SIGN * np.asarray(s, dtype=float)
    return x


def from_commonroad(x) -> np.ndarray:
    """The ISO 8855 state (or derivative) of a CommonRoad state (or derivative)."""
    return _SIGN * np.asarray(x, dtype=float)[_CR]


class CommonRoadMBPlant:
    """CommonRoad's multi-body model of vehicle ``vehicle_id`` behind the plant protocol (module text)."""

    state_names = STATE_NAMES

    def __init__(self, vehicle_id: int = 2, steer_time_constant: float = 0.02):
        require_vehiclemodels()
        from vehiclemodels.utils.acceleration_constraints import acceleration_constraints
        from vehiclemodels.vehicle_dynamics_mb import vehicle_dynamics_mb
        from vehiclemodels.vehicle_parameters import setup_vehicle_parameters

        if isinstance(vehicle_id, bool) or vehicle_id not in VEHICLES:
            raise UserInputError(f"[plant] vehicle_id = {vehicle_id!r} is not allowed: must be one of "
                                 + ", ".join(f"{k} ({n})" for k, n in VEHICLES.items()))
        if not (isinstance(steer_time_constant, (int, float)) and math.isfinite(steer_time_constant)
                and 0 < steer_time_constant <= 1.0):
            raise UserInputError(f"[plant] steer_time_constant = {steer_time_constant!r} is not allowed: "
                                 "must be in (0, 1] s")
        self.vehicle_id = int(vehicle_id)
        self.steer_time_constant = float(steer_time_constant)
        self.name = f"commonroad-mb:vehicle{self.vehicle_id}"
        self.params = setup_vehicle_parameters(vehicle_id=self.vehicle_id)
        """CommonRoad's parameters of the vehicle (``vehiclemodels.vehicle_parameters``), mu = 1."""
        self._dyn = vehicle_dynamics_mb
        self._acc_limit = acceleration_constraints
        self._by_mu: dict[float, Any] = {1.0: self.params}   # vehiclemodels' parameters (untyped)
        self._steady: dict[float, tuple[np.ndarray, float]] = {}
        p = self.params
        # the fastest wheel-spin eigenvalue times the speed: R_w^2 K_x / I_y_w, K_x = p_kx1 Fz at the
        # largest load a wheel sees (twice its static share)
        fz = 2.0 * p.m * 9.81 / 4.0
        self._wheel_lambda_v = p.R_w ** 2 * abs(p.tire.p_kx1) * fz / p.I_y_w

    # ---- parameters ----------------------------------------------------------------------------
    def _p(self, mu) -> Any:
        m = float(np.mean(mu))
        key = round(m, 12)
        p = self._by_mu.get(key)
        if p is None:
            p = copy.deepcopy(self.params)
            p.tire.p_dx1 *= m
            p.tire.p_dy1 *= m
            self._by_mu[key] = p
        return p

    @property
    def wheelbase(self) -> float:
        return float(self.params.a + self.params.b)

    # ---- the model in CommonRoad's axes ---------------------------------------------------------
    def _torques(self, vx: float, torques, p) -> list[float]:
        """The four wheel torques [LF, RF, LR, RR] after CommonRoad's powertrain limits on their sum."""
        t = list(torques)
        total = t[0] + t[1] + t[2] + t[3]
        if total == 0.0:
            return t
        mr = p.m * p.R_w
        a = total / mr
        a_lim = self._acc_limit(vx, a, p.longitudinal)
        if a_lim != a:
            cut = (a - a_lim) * mr / 4.0
            t = [v - cut for v in t]
        return t

    def _f_cr(self, x: np.ndarray, delta_cmd_cr: float, torques, p) -> np.ndarray:
        """CommonRoad's state derivative with the steer servo and the wheel torques applied."""
        xl = x.tolist()
        rate = (delta_cmd_cr - xl[2]) / self.steer_time_constant     # steering_constraints clip it inside
        try:
            f = self._dyn(xl, [rate, 0.0], p)
        except (ArithmeticError, ValueError):      # a spun car: a wheel at standstill, a slip 0/0
            return np.full(N_STATE, np.nan)
        t = self._torques(xl[3], torques, p)
        inv = 1.0 / p.I_y_w
        for i in range(4):
            j = _IW + i
            fj = f[j] + t[i] * inv
            if xl[j] <= 0.0 and fj < 0.0:      # CommonRoad forbids negative wheel spin
                fj = 0.0
            f[j] = fj
        return np.array(f)

    def derivatives(self, s, u, mu=1.0) -> np.ndarray:
        """ds/dt in ISO 8855 of state ``s`` with the six actuator values ``u`` and friction ``mu``."""
        u = np.asarray(u, dtype=float)
        x = to_commonroad(s)
        return from_commonroad(self._f_cr(x, -float(u[0]), u[2:6].tolist(), self._p(mu)))

    # ---- the plant protocol ----------------------------------------------------------------------
    def initial_state(self, speed: float) -> np.ndarray:
        """The model's straight-line equilibrium at ``speed`` m/s (module text), at X = Y = psi = 0."""
        return self._steady_state(float(speed))[0].copy()

    def speed_hold_torques(self, speed: float) -> np.ndarray:
        """The four equal wheel torques that hold ``speed`` on a straight line, N·m (the equilibrium's)."""
        return np.full(4, self._steady_state(float(speed))[1])

    def _steady_state(self, v: float) -> tuple[np.ndarray, float]:
        key = round(v, 9)
        if key in self._steady:
            return self._steady[key]
        from vehiclemodels.init_mb import init_mb
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"CommonRoadMBPlant.initial_state: speed = {v!r} must be finite and > 0")
        s0 = from_commonroad(init_mb([0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0], self.params))
        free = np.r_[4, 5, 7:N_STATE]                # all but X, Y, psi, vx and the steer
        eqs = np.r_[3, 4, 5, 7:N_STATE]              # d/dt of all but X, Y, psi and the steer

        def residual(z):
            s = s0.copy()
            s[free] = z[:-1]
            return self.derivatives(s, np.r_[0.0, 0.0, np.full(4, z[-1])], 1.0)[eqs]

        z = np.r_[s0[free], 0.0]
        scale = np.r_[np.maximum(np.abs(s0[free]), 1e-3), 10.0]
        for _ in range(30):
            r = residual(z)
            J = np.empty((len(r), len(z)))
            for j in range(len(z)):
                dz = np.zeros(len(z))
                dz[j] = 1e-7 * scale[j]
                J[:, j] = (residual(z + dz) - r) / dz[j]
            step = np.linalg.lstsq(J, -r, rcond=None)[0]
            z = z + step
            if np.max(np.abs(step) / scale) < 1e-10:
                break
        s = s0.copy()
        s[free] = z[:-1]
        res = float(np.max(np.abs(residual(z))))
        if not np.all(np.isfinite(s)) or res > 1e-6:
            raise RuntimeError(f"{self.name}: no straight-line equilibrium found at {v:g} m/s "
                               f"(largest derivative {res:.3g})")
        self._steady[key] = (s, float(z[-1]))
        return s, float(z[-1])

    def substeps_for(self, s, dt: float) -> int:
        """RK4 substeps for one period: h <= 2 ms and h <= 1 / (fastest wheel-spin eigenvalue)."""
        v = max(abs(float(s[3])), 1.0)
        h = min(_MAX_SUBSTEP, v / self._wheel_lambda_v)
        return int(min(max(math.ceil(dt / h - 1e-9), 1), _MAX_SUBSTEPS))

    def step(self, s, u, mu, dt: float) -> np.ndarray:
        """The state after ``dt`` s with the inputs ``u`` and friction ``mu`` held (RK4, substeps)."""
        s = np.asarray(s, dtype=float)
        if s.shape != (N_STATE,):
            raise ValueError(f"{type(self).__name__}.step: the state has shape {s.shape}; allowed: ({N_STATE},)")
        u = np.asarray(u, dtype=float)
        if u.shape != (6,):
            raise ValueError(f"{type(self).__name__}.step: the input has shape {u.shape}; allowed: (6,)")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"{type(self).__name__}.step: dt = {dt!r} must be a finite number of seconds > 0")
        if not np.all(np.isfinite(s)) or not np.all(np.isfinite(u)):
            return np.full(N_STATE, np.nan)
        p = self._p(mu)
        cmd, tq = -float(u[0]), u[2:6].tolist()
        n = self.substeps_for(s, dt)
        h = dt / n
        lo, hi = p.steering.min, p.steering.max
        x = to_commonroad(s)
        f = self._f_cr
        for _ in range(n):
            k1 = f(x, cmd, tq, p)
            k2 = f(x + 0.5 * h * k1, cmd, tq, p)
            k3 = f(x + 0.5 * h * k2, cmd, tq, p)
            k4 = f(x + h * k3, cmd, tq, p)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            if not np.all(np.isfinite(x)):
                break
            x[2] = min(max(x[2], lo), hi)          # the steer's mechanical stops
        return from_commonroad(x)

    def wheel_kinematics(self, s) -> tuple[np.ndarray, np.ndarray]:
        """Slip ratios and slip angles [fl, fr, rl, rr] (ISO 8855) at the steer the wheels have."""
        x = to_commonroad(s)
        p = self.params
        vx, gam, vy, d = x[3], x[5], x[10], x[2]
        tf, tr = 0.5 * p.T_f, 0.5 * p.T_r
        c, sn = math.cos(d), math.sin(d)
        u_w = np.array([(vx + tf * gam) * c + (vy + p.a * gam) * sn, (vx - tf * gam) * c + (vy + p.a * gam) * sn,
                        vx + tr * gam, vx - tr * gam])
        den = np.maximum(u_w, 0.1)
        kappa = (p.R_w * x[_IW:_IW + 4] - den) / den          # = -(1 - R_w omega / u_w)
        vyf = vy + p.a * gam - x[14] * (p.R_w - x[16])
        vyr = vy - p.b * gam - x[19] * (p.R_w - x[21])
        vxl = np.array([vx + tf * gam, vx - tf * gam, vx + tr * gam, vx - tr * gam])
        vxl = np.where(np.abs(vxl) < 0.1, 0.1, vxl)
        alpha = np.arctan(np.array([vyf, vyf, vyr, vyr]) / vxl) - np.array([d, d, 0.0, 0.0])
        if abs(vx) < 0.1:                                      # CommonRoad's kinematic regime
            kappa, alpha = np.zeros(4), np.zeros(4)
        return kappa, alpha

    def measure(self, s, u) -> np.ndarray:
        """x = [beta, gamma, alpha_f, alpha_r, kappa x4], ISO 8855, at the steer the servo has."""
        s = np.asarray(s, dtype=float)
        kappa, alpha = self.wheel_kinematics(s)
        return np.array([math.atan2(s[4], s[3]), s[5], 0.5 * (alpha[0] + alpha[1]), 0.5 * (alpha[2] + alpha[3]),
                         *kappa])

    def accelerations(self, s, u, mu) -> tuple[float, float]:
        """The CG acceleration (ax, ay), body frame, ISO 8855: the tyre forces' sums over the mass
        (ay from the three bodies' lateral accelerations, weighted by their masses)."""
        u = np.asarray(u, dtype=float)
        x = to_commonroad(s)
        p = self._p(mu)
        f = self._f_cr(x, -float(u[0]), u[2:6].tolist(), p)
        ax = f[3] - x[5] * x[10]
        vg = x[5] * x[3]
        ay_sae = (p.m_s * (f[10] + vg) + p.m_uf * (f[15] + vg) + p.m_ur * (f[20] + vg)) / p.m
        return float(ax), float(-ay_sae)

    def vertical_loads(self, s) -> np.ndarray:
        """The tyre loads [fl, fr, rl, rr], N, as the model computes them (its vertical tyre springs)."""
        x = to_commonroad(s)
        p = self.params
        rw, k = p.R_w, p.K_zt
        return np.array([
            (x[16] + rw * (math.cos(x[13]) - 1) - 0.5 * p.T_f * math.sin(x[13])) * k,
            (x[16] + rw * (math.cos(x[13]) - 1) + 0.5 * p.T_f * math.sin(x[13])) * k,
            (x[21] + rw * (math.cos(x[18]) - 1) - 0.5 * p.T_r * math.sin(x[18])) * k,
            (x[21] + rw * (math.cos(x[18]) - 1) + 0.5 * p.T_r * math.sin(x[18])) * k,
        ])


def linear_yaw_rate_gain(params, speed: float) -> float:
    """The steady yaw-rate gain gamma / delta (1/s) of the linear bicycle model of CommonRoad
    parameters ``params`` at ``speed``: v / (L (1 + K v^2)), the axle cornering stiffnesses the
    tyre's ``|p_ky1| Fz`` at the static axle loads of the whole car (sprung and unsprung masses)."""
    p = params
    L = p.a + p.b
    m = p.m
    x_cg = (p.m_s * p.a + p.m_ur * L) / m        # the whole car's CG behind the front axle
    a, b = x_cg, L - x_cg
    fz_f, fz_r = m * 9.81 * b / L, m * 9.81 * a / L
    c_f, c_r = abs(p.tire.p_ky1) * fz_f, abs(p.tire.p_ky1) * fz_r
    k_us = m * (b / c_f - a / c_r) / L ** 2
    return speed / (L * (1.0 + k_us * speed ** 2))
