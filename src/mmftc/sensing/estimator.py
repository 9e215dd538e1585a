"""The vehicle state estimator: an extended Kalman filter on the control-oriented model.

Under production sensors the controllers do not read beta, the slip angles or the slip ratios:
this filter estimates them, and the speed, from what the car measures (``sensors.py``).

State (8)::

    z = [beta, gamma, kappa_fl, kappa_fr, kappa_rl, kappa_rr, v, b_ay]

(sideslip, rad; yaw rate, rad/s; slip ratios; longitudinal speed v_x, m/s; the lateral
accelerometer's offset, m/s²).  The gyro's residual offset is not a state: over a run of
seconds the wheel speeds and the model cannot tell it from the model's own error (a filter that
estimated it did worse, docs/sensors.md); its noise allowance covers it.  The slip angles are
not states: with the steer angles the rack sensors read, the kinematics give them
(``alpha_f = delta_f - beta - l_f gamma / v``, ``alpha_r = delta_r - beta + l_r gamma / v``,
``vehicle.geometry.slip_angles``: the control model's own relation, in which its two slip-angle
states are redundant).

Prediction, over one control period with the actuator outputs the rack sensors and the torque
estimates read (the inputs actually delivered, faults included): the yaw rate and the slip
ratios by the control-oriented model of ``vehicle/model.py`` (eqs. 2, 5, 7, 8; tyre stiffnesses
the Magic Formula's secants at the estimate and at the loads the accelerations imply, exactly the
linearisation every bank controller makes, ``kernels.linearise`` / ``model.linearise_discretise``),
integrated exactly (ZOH) over Ts; the sideslip by the kinematics ``beta' = a_y / v - gamma`` with
the measured lateral acceleration (eq. 1 with the measured force instead of the model's: near the
tyres' peak, and on a road whose friction is not the assumed one, the model's forces are wrong and
the accelerometer is right); the speed by ``v' = a_x + v tan(beta) gamma`` with the measured a_x;
the offset as a random walk.  Without a good a_y reading the sideslip follows the model (eq. 1).

Measurements, each a scalar update (Joseph form) with its channel's noise:

* gyro: ``gamma``;
* lateral accelerometer: ``cos(phi) (sum F_y + m_s h_s phi'') / m + g sin(phi) + b_ay`` with the
  tyre forces of the Magic Formula under combined slip at the quasi-static loads (their slopes
  for the Jacobian) and phi, phi'' from the roll model (the sensor rolls with the body);
* the four wheel speeds: ``omega_i = (v_l,i + kappa_i max(|v_l,i|, v_min)) / r``, ``v_l,i`` the
  wheel's velocity along its plane from v, beta, gamma and its steer angle (the plant's kinematics).

Each reading is compared at its own time: its age (latency and sample period) is taken off by
interpolating the predicted measurement between the last estimate and this one.  A reading that
is not finite or beyond its sensor's range is not used, nor one more than ``gate`` standard
deviations from its prediction, twice running; the third such reading running is used with the
weight of one at the gate (a Huber weight: a reading that stays far off means the estimate is
wrong, not the sensor, but it moves the estimate no more than a gate-sized innovation would).
Refused readings are counted (``Estimate.rejected``); a glitched input (steer, torque, a_x) is
replaced by its last good value.

Road friction: the filter and the controllers use the tyre set's nominal friction (``mu``,
default ``vehicle.tyre.mu``); docs/sensors.md measures what a road of another friction costs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from mmftc._jit import use_compiled
from mmftc.params import G, Vehicle
from mmftc.sensing.sensors import Readings, SensorSet
from mmftc.vehicle import kernels
from mmftc.vehicle.geometry import slip_angles, wheel_positions
from mmftc.vehicle.model import ModelParams, linearise_discretise
from mmftc.vehicle.plant import IGAMMA, IVX, IVY, IW, Plant, quasi_static_loads
from mmftc.vehicle.tyre import combined_forces

IB, IG, IK, IV, IBA = 0, 1, slice(2, 6), 6, 7
N_Z = 8

RANGES = {"yaw_rate": 3.0, "ax": 30.0, "ay": 30.0, "wheel_speed": 1000.0, "steer": 1.0, "motor_torque": 1e5}
"""Largest magnitude a reading of each channel may have (a sensor's measuring range, SI units);
beyond it the reading is a glitch."""


@dataclass(frozen=True)
class EstimatorConfig:
    """Process noise (standard deviation of the model's error over one control period) and
    the gate.  Tuned on Tests 1 and 2 and the sine with dwell (docs/sensors.md)."""

    q_beta: float = 4e-4
    """Sideslip, rad."""
    q_gamma: float = 4e-3
    """Yaw rate, rad/s."""
    q_kappa: float = 4e-4
    """Each slip ratio."""
    q_v: float = 0.02
    """Speed, m/s."""
    q_ay_bias: float = 2e-3
    """Lateral accelerometer offset random walk, m/s²."""
    r_gyro_offset: float = 0.0035
    """Allowance for the gyro's residual offset, rad/s, added to its noise (0.2 deg/s)."""
    r_ay_model: float = 0.15
    """Model error of the predicted lateral acceleration (unmodelled roll dynamics, load
    transfer, combined slip), m/s², added to the accelerometer's noise."""
    r_wheel_model: float = 0.02
    """Model error of the predicted wheel speed, rad/s, added to the sensor's noise."""
    gate: float = 6.0
    """A reading more than this many standard deviations from its prediction is not used."""
    p0_beta: float = 0.01
    p0_gamma: float = 0.02
    p0_kappa: float = 0.005
    p0_v: float = 0.5
    p0_ay_bias: float = 0.4

    def __post_init__(self) -> None:
        for n, v in self.__dict__.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"EstimatorConfig.{n} = {v!r} is not allowed: must be a number > 0")


@dataclass(frozen=True)
class EstimatorState:
    """The filter's run state (immutable)."""

    z: np.ndarray
    P: np.ndarray
    u: np.ndarray
    """The last good actuator readings [delta_f, delta_r, T x4]."""
    ax: float
    """The last good longitudinal acceleration reading, m/s²."""
    roll: tuple[float, float] = (0.0, 0.0)
    """The body's roll angle and rate (rad, rad/s) by the roll model, for the accelerometer."""
    ay: float = 0.0
    """The last lateral acceleration of the CG (the reading less its offset and the roll's
    share), m/s²."""
    gated: tuple[int, ...] = (0,) * 6
    """Per measurement, how many readings running the gate has refused: the third is used (a
    reading that stays far from the prediction means the estimate is wrong, not the sensor)."""


@dataclass(frozen=True)
class Estimate:
    """What the controllers get, and what the record keeps."""

    x: np.ndarray
    """[beta, gamma, alpha_f, alpha_r, kappa_fl, kappa_fr, kappa_rl, kappa_rr]."""
    v: float
    ax: float
    """The longitudinal accelerometer's reading, m/s²."""
    ay: float
    """The lateral acceleration: the reading less its estimated offset and the roll's share, m/s²."""
    ay_bias: float
    rejected: int
    """Readings not used at this instant (glitches, out of range, beyond the gate)."""
    sigma_beta: float
    """The filter's standard deviation of beta, rad."""


class VehicleStateEstimator:
    """The EKF of the module docstring, for one vehicle, control period and sensor set."""

    def __init__(self, vehicle: Vehicle, Ts: float, sensors: SensorSet, mu: float | None = None,
                 config: EstimatorConfig | None = None, compiled: bool | None = None):
        if not sensors.production:
            raise ValueError("the state estimator needs the production sensor set")
        self.vehicle = vehicle
        self.Ts = float(Ts)
        self.sensors = sensors
        self.mu = float(vehicle.tyre.mu if mu is None else mu)
        self.config = config or EstimatorConfig()
        b = vehicle.body
        self.body = b
        msh = b.m_sprung * b.h_s
        self._msh = msh
        # the roll model, Ix phi'' = m_s h_s a_y - (K_phi - m_s g h_s) phi - C_phi phi' (the plant's
        # roll equation with the CG lateral acceleration a_y), integrated exactly over Ts
        A = np.array([[0.0, 1.0], [-(b.K_roll - msh * G) / b.Ix, -b.C_roll / b.Ix]])
        M = np.zeros((3, 3))
        M[:2, :2] = A * self.Ts
        M[:2, 2] = np.array([0.0, msh / b.Ix]) * self.Ts
        E = expm(M)
        self._roll_A, self._roll_B = E[:2, :2], E[:2, 2]
        self._xw, self._yw = wheel_positions(b)
        self._plant = Plant(vehicle)
        self._v_min = self._plant.config.v_min
        self._compiled = use_compiled(compiled)
        self._p = kernels.pack(vehicle) if self._compiled else None
        c = self.config
        self._Q = np.diag(np.array([c.q_beta, c.q_gamma] + [c.q_kappa] * 4 + [c.q_v, c.q_ay_bias]) ** 2)
        ch = sensors.channels
        self._R = np.array([ch["yaw_rate"].variance + c.r_gyro_offset ** 2, ch["ay"].variance + c.r_ay_model ** 2]
                           + [ch["wheel_speed"].variance + c.r_wheel_model ** 2] * 4)
        self._ages_of = ("yaw_rate", "ay") + ("wheel_speed",) * 4

    # ------------------------------------------------------------------
    def initial_state(self, readings: Readings, v0: float | None = None) -> EstimatorState:
        """The filter at the first instant: straight ahead, the speed from the wheel speeds (or
        ``v0``), the slip ratios zero, the offsets zero, with the config's uncertainties."""
        c = self.config
        w = np.asarray(readings["wheel_speed"], dtype=float)
        good = w[np.isfinite(w) & (np.abs(w) < RANGES["wheel_speed"])]
        v = float(v0) if v0 is not None else (float(np.median(good)) * self.body.r if good.size else 0.0)
        z = np.zeros(N_Z)
        g = float(readings["yaw_rate"][0])
        z[IG] = g if math.isfinite(g) and abs(g) < RANGES["yaw_rate"] else 0.0
        z[IV] = max(v, 0.0)
        P = np.diag(np.array([c.p0_beta, c.p0_gamma] + [c.p0_kappa] * 4 + [c.p0_v, c.p0_ay_bias]) ** 2)
        u = self._good_inputs(readings, np.zeros(6))[0]
        ax = float(readings["ax"][0])
        return EstimatorState(z=z, P=P, u=u, ax=ax if math.isfinite(ax) and abs(ax) < RANGES["ax"] else 0.0)

    def _good_inputs(self, readings: Readings, u_last: np.ndarray) -> tuple[np.ndarray, int]:
        """The actuator readings, each glitched one replaced by its last good value."""
        u = np.concatenate([np.asarray(readings["steer"], dtype=float),
                            np.asarray(readings["motor_torque"], dtype=float)])
        lim = np.array([RANGES["steer"]] * 2 + [RANGES["motor_torque"]] * 4)
        bad = ~np.isfinite(u) | (np.abs(u) > lim)
        u = np.where(bad, u_last, u)
        return u, int(bad.sum())

    # ------------------------------------------------------------------
    def _x_of(self, z, delta) -> np.ndarray:
        """The control-oriented state with the slip angles from the kinematics."""
        b = self.body
        v = max(float(z[IV]), self._v_min)
        x = np.empty(8)
        x[0], x[1] = z[IB], z[IG]
        x[2], x[3] = slip_angles(z[IB], z[IG], v, b.lf, b.lr, delta[0], delta[1])
        x[4:8] = z[IK]
        return x

    def _step_model(self, x, v, ax, ay):
        """(Phi, B_xi, g, xi0): the model linearised at x and integrated over Ts (ZOH)."""
        if self._compiled:
            Phi, Bxi, g = np.empty((8, 8)), np.empty((8, 6)), np.empty(8)
            xi0, xir, steer = np.empty(8), np.empty(8), np.empty(2)
            kernels.linearise(self._p, x, float(v), float(ax), float(ay), np.full(4, float(self.mu)), self.Ts,
                              True, True, np.zeros(8), Phi, Bxi, g, xi0, xir, steer)
            return Phi, Bxi, g, xi0
        fz = quasi_static_loads(ax, ay, self.body)
        mp = ModelParams.from_vehicle(self.vehicle, mu=self.mu, Fz=fz, x_operating=x)
        Phi, Bxi, g = linearise_discretise(x, np.zeros(6), v, mp, self.Ts, False)
        vv = max(float(v), mp.v_min)
        xi0 = x.copy()
        xi0[2], xi0[3] = slip_angles(x[0], x[1], vv, mp.lf, mp.lr)     # steer-free
        return Phi, Bxi, g, xi0

    def _loads(self, ax, ay):
        return np.asarray(quasi_static_loads(ax, ay, self.body), dtype=float)

    def _roll_acc(self, roll, ay) -> float:
        """phi'' of the roll model at (phi, phi') and the CG lateral acceleration ay."""
        b = self.body
        return (self._msh * ay - (b.K_roll - self._msh * G) * roll[0] - b.C_roll * roll[1]) / b.Ix

    def _measure(self, z, u, ax, ay_true_est, roll=(0.0, 0.0), phidd=0.0):
        """Predicted measurements h (6) and their Jacobian H (6 x 8) at z with inputs u; the
        accelerometer on the body rolled by roll[0] (rad), rolling at phi'' = phidd."""
        b = self.body
        tyre = self.vehicle.tyre
        v = max(float(z[IV]), self._v_min)
        beta, gam = float(z[IB]), float(z[IG])
        d4 = np.array([u[0], u[0], u[1], u[1]])
        h = np.empty(6)
        H = np.zeros((6, N_Z))
        # gyro
        h[0] = gam
        H[0, IG] = 1.0
        # lateral acceleration from the tyre forces (combined slip, below), at the quasi-static loads
        fz = self._loads(ax, ay_true_est)
        af, ar = slip_angles(beta, gam, v, b.lf, b.lr, u[0], u[1])
        alpha = np.array([af, af, ar, ar])
        kap = np.asarray(z[IK], dtype=float)
        # the tyre forces under combined slip (the plant's friction ellipse), their slopes by
        # central differences
        fx, fy = combined_forces(kap, alpha, fz, self.mu, tyre)
        ea, ek = 1e-5, 1e-5
        dfy = (combined_forces(kap, alpha + ea, fz, self.mu, tyre)[1]
               - combined_forces(kap, alpha - ea, fz, self.mu, tyre)[1]) / (2 * ea)
        dfx = (combined_forces(kap + ek, alpha, fz, self.mu, tyre)[0]
               - combined_forces(kap - ek, alpha, fz, self.mu, tyre)[0]) / (2 * ek)
        c, s = np.cos(d4), np.sin(d4)
        cphi = math.cos(roll[0])
        g_imu = cphi / b.m
        # a_y of the CG = (sum Fy + m_s h_s phi'') / m; the sensor reads a_y cos(phi) + g sin(phi)
        h[1] = g_imu * (float(np.sum(fy * c + fx * s)) + self._msh * phidd) + G * math.sin(roll[0]) + z[IBA]
        dfy_c = dfy * c
        H[1, IB] = -g_imu * float(dfy_c.sum())
        H[1, IG] = g_imu * float(-b.lf / v * dfy_c[:2].sum() + b.lr / v * dfy_c[2:].sum())
        H[1, IK] = g_imu * dfx * s
        H[1, IV] = g_imu * float(b.lf * gam / v ** 2 * dfy_c[:2].sum() - b.lr * gam / v ** 2 * dfy_c[2:].sum())
        H[1, IBA] = 1.0
        # wheel speeds
        vx = float(z[IV])
        tb = math.tan(beta)
        vxi = vx - self._yw * gam
        vyi = vx * tb + self._xw * gam
        vl = vxi * c + vyi * s
        den = np.maximum(np.abs(vl), self._v_min)
        floor = np.abs(vl) < self._v_min
        dden = np.where(floor, 0.0, np.sign(vl))
        fac = 1.0 + kap * dden            # d(vl + kappa den)/d vl
        h[2:] = (vl + kap * den) / b.r
        dvl_db = vx * (1.0 + tb * tb) * s
        dvl_dg = -self._yw * c + self._xw * s
        dvl_dv = c + tb * s
        for i in range(4):
            H[2 + i, IB] = fac[i] * dvl_db[i] / b.r
            H[2 + i, IG] = fac[i] * dvl_dg[i] / b.r
            H[2 + i, IV] = fac[i] * dvl_dv[i] / b.r
            H[2 + i, 2 + i] = den[i] / b.r
        return h, H

    # ------------------------------------------------------------------
    def step(self, state: EstimatorState, readings: Readings) -> tuple[Estimate, EstimatorState]:
        """One control period: predict with the inputs just delivered, then update with the
        readings of this instant."""
        cfg, b = self.config, self.body
        u, rejected = self._good_inputs(readings, state.u)
        ax = float(readings["ax"][0])
        if not (math.isfinite(ax) and abs(ax) < RANGES["ax"]):
            ax, rejected = state.ax, rejected + 1
        ay_raw = float(readings["ay"][0])
        ay_ok = math.isfinite(ay_raw) and abs(ay_raw) < RANGES["ay"]
        z0, P0 = state.z, state.P
        # the roll model, driven by the CG lateral acceleration over the period: the reading (a
        # sample from within it) less its offset and the roll's share (two passes)
        if ay_ok:
            ay_cg = self._ay_cg(ay_raw, z0[IBA], state.roll)
            roll1 = self._roll_step(state.roll, ay_cg)
            ay_cg = self._ay_cg(ay_raw, z0[IBA], 0.5 * (np.asarray(state.roll) + roll1))
            roll1 = self._roll_step(state.roll, ay_cg)
        else:
            ay_cg = state.ay
            roll1 = self._roll_step(state.roll, ay_cg)
        phidd = self._roll_acc(roll1, ay_cg)
        ay_mean = ay_cg
        # --- predict -----------------------------------------------------------
        v0 = max(float(z0[IV]), self._v_min)
        x0 = self._x_of(z0, u)
        Phi, Bxi, g, xi0 = self._step_model(x0, v0, ax, ay_cg)
        xi1 = Phi @ xi0 + Bxi @ u + g
        z1 = z0.copy()
        z1[IB], z1[IG], z1[IK] = xi1[0], xi1[1], xi1[4:8]
        beta0, gam0 = float(z0[IB]), float(z0[IG])
        tb = math.tan(beta0)
        z1[IV] = z0[IV] + self.Ts * (0.5 * (ax + state.ax) + z0[IV] * tb * gam0)
        # Jacobian
        T = np.zeros((8, N_Z))
        T[0, IB] = T[1, IG] = 1.0
        T[2, IB] = T[3, IB] = -1.0
        T[2, IG] = -b.lf / v0
        T[3, IG] = b.lr / v0
        T[2, IV] = b.lf * gam0 / v0 ** 2
        T[3, IV] = -b.lr * gam0 / v0 ** 2
        T[4:8, IK] = np.eye(4)
        M = Phi @ T
        F = np.eye(N_Z)
        F[[IB, IG, 2, 3, 4, 5], :] = M[[0, 1, 4, 5, 6, 7], :]
        F[IV, IV] = 1.0 + self.Ts * tb * gam0
        F[IV, IB] = self.Ts * z0[IV] * (1.0 + tb * tb) * gam0
        F[IV, IG] = self.Ts * z0[IV] * tb
        if ay_ok:
            # the sideslip by the kinematics, beta' = a_y / v - gamma, with the measured a_y (less its
            # offset and the roll's share) rather than the model's tyre forces: right where the tyres
            # saturate and where the road's friction is not the one assumed (docs/sensors.md)
            z1[IB] = z0[IB] + self.Ts * (ay_mean / v0 - 0.5 * (z0[IG] + z1[IG]))
            Fk = -0.5 * self.Ts * F[IG]
            Fk[IB] += 1.0
            Fk[IG] -= 0.5 * self.Ts
            Fk[IBA] -= self.Ts / v0
            Fk[IV] -= self.Ts * ay_mean / v0 ** 2
            F[IB] = Fk
        P1 = F @ P0 @ F.T + self._Q
        # --- update ------------------------------------------------------------
        h, H = self._measure(z1, u, ax, ay_cg, roll1, phidd)
        # the measurements just after the last instant (its estimate, the inputs since): a reading
        # of age tau is compared with the prediction interpolated to t_k - tau
        h_prev = self._measure(z0, u, ax, state.ay, state.roll, self._roll_acc(state.roll, state.ay))[0]
        y = np.array([readings["yaw_rate"][0], ay_raw, *np.asarray(readings["wheel_speed"], dtype=float)])
        lim = np.array([RANGES["yaw_rate"], RANGES["ay"]] + [RANGES["wheel_speed"]] * 4)
        z, P = z1, P1
        gated = list(state.gated)
        for i in range(6):
            yi = float(y[i])
            if not (math.isfinite(yi) and abs(yi) < lim[i]):
                rejected += 1
                continue
            a = min(readings.ages[self._ages_of[i]] / self.Ts, 1.0)
            hi = h[i] - a * (h[i] - h_prev[i])
            Hi = H[i]
            PH = P @ Hi
            s = float(Hi @ PH) + self._R[i]
            nu = yi - hi
            r = self._R[i]
            if nu * nu > cfg.gate ** 2 * s:
                if gated[i] < 2:
                    gated[i] += 1
                    rejected += 1
                    continue
                # the third reading running this far off is used, weighted as one at the gate (a
                # Huber weight): it moves the estimate no more than a gate-sized innovation would
                r += nu * nu / cfg.gate ** 2 - s
                s = nu * nu / cfg.gate ** 2
            gated[i] = 0
            K = PH / s
            z = z + K * nu
            IKH = np.eye(N_Z) - np.outer(K, Hi)
            P = IKH @ P @ IKH.T + r * np.outer(K, K)
            # the later rows' predictions follow the corrected state to first order
            h = h + H @ (K * nu)
        z[IV] = max(float(z[IV]), 0.0)
        if ay_ok:       # the CG lateral acceleration with the offset as now estimated
            ay_cg = self._ay_cg(ay_raw, z[IBA], roll1)
        new = EstimatorState(z=z, P=P, u=u, ax=ax, roll=(float(roll1[0]), float(roll1[1])), ay=float(ay_cg),
                             gated=tuple(gated))
        return self.estimate(new, rejected), new

    def _roll_step(self, roll, ay) -> np.ndarray:
        return self._roll_A @ np.asarray(roll, dtype=float) + self._roll_B * float(ay)

    @staticmethod
    def _ay_cg(ay_raw: float, bias: float, roll) -> float:
        """The CG lateral acceleration from the accelerometer's reading: (reading - offset - g sin phi) / cos phi."""
        return (ay_raw - bias - G * math.sin(roll[0])) / math.cos(roll[0])

    def estimate(self, state: EstimatorState, rejected: int = 0) -> Estimate:
        """The control-oriented state at the filter's estimate: the slip angles from the plant's
        wheel kinematics with the steer angles read, the rest the filter's."""
        z = state.z
        s = np.zeros(len(self._plant.state_names))
        s[IVX] = z[IV]
        s[IVY] = z[IV] * math.tan(float(z[IB]))
        s[IGAMMA] = z[IG]
        s[IW] = 0.0
        u = state.u
        _, alpha, _, _ = self._plant.wheel_kinematics(s, u)
        x = np.empty(8)
        x[0], x[1] = z[IB], z[IG]
        x[2] = 0.5 * (alpha[0] + alpha[1])
        x[3] = 0.5 * (alpha[2] + alpha[3])
        x[4:8] = z[IK]
        return Estimate(x=x, v=float(z[IV]), ax=float(state.ax), ay=float(state.ay),
                        ay_bias=float(z[IBA]), rejected=int(rejected), sigma_beta=float(math.sqrt(state.P[IB, IB])))
