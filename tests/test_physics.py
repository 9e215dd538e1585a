"""Physics tests: the plant, the tyres and the state estimator against answers derived by hand
(issue 30, item 4), not only the compiled twin against its numpy reference.

Each test states the answer it checks and where it comes from: the model's own equations
(docs/model.md, ``vehicle/plant.py``, ``sensing/estimator.py``) solved in closed form, or central
finite differences of the very function a Jacobian claims to differentiate.  The twin checks here
run on the wet, snow and ice sets, where the tyre set's nominal friction mu_0 is not 1, so that a
friction scaling written mu D * mu_0 instead of mu D / mu_0 is caught (on dry, mu_0 = 1 and the two
agree).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmftc.params import G, SURFACES, TYRE_SETS, Vehicle, surface, vehicle_preset
from mmftc.sensing.estimator import (IB, IBA, IG, IK, IV, N_Z, EstimatorConfig, EstimatorState,
                                     VehicleStateEstimator)
from mmftc.sensing.sensors import Readings, sensor_set
from mmftc.vehicle import fastplant, kernels
from mmftc.vehicle.plant import Plant, PlantConfig, quasi_static_loads
from mmftc.vehicle.reference import speed_hold_torques
from mmftc.vehicle.tyre import combined_forces, peak_slip, slip_stiffness

Ts = 0.05
V = 20.0
NOT_DRY = ("wet", "snow", "ice")
CHANNEL_NAMES = ("yaw_rate", "ax", "ay", "wheel_speed", "steer", "motor_torque")


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
@cache
def _vehicle(preset: str = "ddev-midsize", surface_name: str = "dry") -> Vehicle:
    return vehicle_preset(preset, surface_name)


@cache
def steady_turn(preset: str, surface_name: str, steer: float, compiled: bool, seconds: float = 4.0):
    """The plant after ``seconds`` of a constant front steer at 20 m/s with speed-holding torques
    on a road of the tyre set's own friction: (plant, s, u, ax, ay), ay the CG's lateral
    acceleration from the state's derivatives (settled to ~1e-5 relative after 4 s)."""
    veh = _vehicle(preset, surface_name)
    plant = Plant(veh, PlantConfig(compiled=compiled))
    mu = veh.tyre.mu
    s = plant.initial_state(V)
    u = None
    for _ in range(int(round(seconds / Ts))):
        u = np.r_[steer, 0.0, speed_hold_torques(s[3], V, veh)]
        s = plant.step(s, u, mu, Ts)
    ax, ay = plant.accelerations(s, u, mu)
    return plant, s, u, float(ax), float(ay)


def roll_gradient(body) -> float:
    """dphi/da_y of the steady turn, rad per m/s²: m_s h_s / (K_phi - m_s g h_s)."""
    msh = body.m_sprung * body.h_s
    return msh / (body.K_roll - msh * G)


def exact_readings(s, u, ax, ay) -> Readings:
    """What a noise-free production sensor set reads of plant state s under input u, no latency."""
    phi = float(s[6])
    return Readings(values={"yaw_rate": np.array([s[5]]), "ax": np.array([ax]),
                            "ay": np.array([ay * math.cos(phi) + G * math.sin(phi)]),
                            "wheel_speed": np.array(s[8:12], dtype=float), "steer": np.array(u[:2], dtype=float),
                            "motor_torque": np.array(u[2:], dtype=float)},
                    ages={c: 0.0 for c in CHANNEL_NAMES})


# --------------------------------------------------------------------------------------------
# 1. Steady-state roll and lateral load transfer
# --------------------------------------------------------------------------------------------
TURN_CASES = [("ddev-midsize", True), ("ddev-midsize", False), ("ddev-suv", True)]
STEERS = (0.01, 0.025)


@pytest.mark.parametrize("preset,compiled", TURN_CASES)
def test_steady_roll_angle_and_gradient_are_the_roll_equations_steady_state(preset, compiled):
    """The plant's roll equation (docs/model.md)

        -m_s h_s v_y' + I_x phi'' = m_s h_s v_x gamma + (m_s g h_s - K_phi) phi - C_phi phi'

    in a steady turn (phi'' = phi' = v_y' = 0, a_y = v_x gamma) gives

        phi = m_s h_s a_y / (K_phi - m_s g h_s),

    a roll gradient dphi/da_y = m_s h_s / (K_phi - m_s g h_s): 5.29 deg/g for the midsize
    (VehicleParams.K_roll's docstring: "about 5 deg/g").  Positive a_y (left turn) rolls the body
    right side down (phi > 0).  Both integrators (compiled and numpy)."""
    b = _vehicle(preset).body
    k = roll_gradient(b)
    phis, ays = [], []
    for steer in STEERS:
        _, s, _, _, ay = steady_turn(preset, "dry", steer, compiled)
        assert 0.5 < ay < 6.0, ay                           # a real, sub-limit turn
        assert abs(s[7]) < 1e-4                             # settled: no roll rate
        assert s[6] > 0                                     # rolls outwards
        assert s[6] == pytest.approx(k * ay, rel=1e-4)
        phis.append(s[6])
        ays.append(ay)
    assert (phis[1] - phis[0]) / (ays[1] - ays[0]) == pytest.approx(k, rel=1e-3)
    if preset == "ddev-midsize":
        assert math.degrees(k) * G == pytest.approx(5.29, abs=0.01)


@pytest.mark.parametrize("preset,compiled", TURN_CASES)
def test_steady_lateral_load_transfer_per_axle_and_moment_balance(preset, compiled):
    """In the steady turn, with phi the steady roll angle above, the load transfer of each axle
    (half the outer-minus-inner difference) is (docs/model.md, "Vertical loads")

        dFz_f = [eps K_phi phi + m_s a_y (l_r/L) h_rc + 2 m_u a_y r] / t_w,
        dFz_r = [(1 - eps) K_phi phi + m_s a_y (l_f/L) h_rc + 2 m_u a_y r] / t_w;

    their sum is the whole car's moment balance about the ground, independent of the roll
    stiffness distribution eps:

        (dFz_f + dFz_r) t_w = m_s a_y h + 4 m_u a_y r + m_s g h_s phi

    (the sprung mass at height h, the unsprung at r, the roll shifting the sprung weight by
    h_s phi).  The loads sum to m g and lateral transfer leaves each axle's total unchanged
    (static plus the longitudinal transfer m a_x h / (2L) only); the outer (right) wheels carry more."""
    b = _vehicle(preset).body
    k = roll_gradient(b)
    for steer in STEERS:
        plant, s, _, ax, ay = steady_turn(preset, "dry", steer, compiled)
        fz = plant.vertical_loads(s)
        phi = k * ay                                        # the analytic steady roll angle
        eps = b.roll_front_share
        d_front = (eps * b.K_roll * phi + b.m_sprung * ay * b.lr / b.L * b.h_rc + 2 * b.m_unsprung * ay * b.r) / b.track
        d_rear = ((1 - eps) * b.K_roll * phi + b.m_sprung * ay * b.lf / b.L * b.h_rc
                  + 2 * b.m_unsprung * ay * b.r) / b.track
        assert 0.5 * (fz[1] - fz[0]) == pytest.approx(d_front, rel=1e-4)
        assert 0.5 * (fz[3] - fz[2]) == pytest.approx(d_rear, rel=1e-4)
        total = (b.m_sprung * ay * b.h + 4 * b.m_unsprung * ay * b.r + b.m_sprung * G * b.h_s * phi) / b.track
        assert 0.5 * (fz[1] - fz[0] + fz[3] - fz[2]) == pytest.approx(total, rel=1e-4)
        assert fz.sum() == pytest.approx(b.m * G, rel=1e-12)
        static = np.asarray(b.static_loads())
        lon = b.m * ax * b.h / b.L                          # per axle
        assert fz[0] + fz[1] == pytest.approx(static[0] + static[1] - lon, abs=0.01)
        assert fz[2] + fz[3] == pytest.approx(static[2] + static[3] + lon, abs=0.01)
        assert fz[1] > fz[0] and fz[3] > fz[2]


@pytest.mark.parametrize("preset,compiled", TURN_CASES)
def test_quasi_static_loads_are_the_plants_steady_loads(preset, compiled):
    """``quasi_static_loads(a_x, a_y)`` (what the EKF and every controller linearise at) and the
    compiled ``kernels.quasi_static_roll_moment`` are the steady state of the plant's own loads."""
    veh = _vehicle(preset)
    p = kernels.pack(veh)
    for steer in STEERS:
        plant, s, _, ax, ay = steady_turn(preset, "dry", steer, compiled)
        fz = plant.vertical_loads(s)
        assert np.allclose(quasi_static_loads(ax, ay, veh.body), fz, rtol=1e-4)
        rm = kernels.quasi_static_roll_moment(p, ay)
        assert rm == pytest.approx(veh.body.K_roll * s[6], rel=1e-4)
        assert np.allclose([kernels.wheel_load(p, i, ax, ay, rm) for i in range(4)], fz, rtol=1e-4)


# --------------------------------------------------------------------------------------------
# 2. The EKF's Jacobians against central differences
# --------------------------------------------------------------------------------------------
def _estimator(surface_name="dry", compiled=None, config=None) -> VehicleStateEstimator:
    return VehicleStateEstimator(_vehicle("ddev-midsize", surface_name), Ts, sensor_set("production"),
                                 config=config, compiled=compiled)


def _central(f, z, rel=1e-6):
    """Central differences of f at z, one column per entry of z."""
    f0 = np.asarray(f(z))
    J = np.zeros((f0.size, z.size))
    for j in range(z.size):
        e = rel * max(1.0, abs(z[j]))
        zp, zm = z.copy(), z.copy()
        zp[j] += e
        zm[j] -= e
        J[:, j] = (np.asarray(f(zp)) - np.asarray(f(zm))) / (2 * e)
    return J


def _measure_points(mu):
    """(z, u, ax, ay, roll, phidd): left and right turns at 20 m/s, scaled to the road's friction;
    with the slip ratios zero and not."""
    pts = []
    for sign in (1.0, -1.0):
        for kap in (np.zeros(4), np.array([0.004, -0.001, 0.003, 0.002]) * mu):
            z = np.r_[-0.004 * mu * sign, 0.12 * mu * sign, kap, V, 0.05]
            u = np.array([0.03 * mu * sign, 0.002 * sign, 100.0, 120.0, 90.0, 110.0])
            pts.append((z, u, 0.2, 2.4 * mu * sign, (0.01 * mu * sign, 0.001 * sign), 0.05 * sign))
    return pts


@pytest.mark.parametrize("surface_name", SURFACES)
def test_measurement_jacobian_matches_central_differences(surface_name):
    """H of ``_measure`` (gyro, lateral accelerometer, four wheel speeds) against central
    differences of its own h, entry by entry (relative 2e-3; the wheel speeds to 1e-6 absolute).
    With zero slip ratios the whole a_y row is exact; with slip ratios the a_y row's slip-ratio
    columns are not checked: H keeps only the steer's rotation dF_x/dkappa sin(delta) there and
    leaves out the friction ellipse's dF_y/dkappa (of order 1 m/s² per unit slip ratio, below the
    accelerometer's noise for any slip-ratio error the filter sees)."""
    est = _estimator(surface_name)
    mu = est.mu
    for z, *args in _measure_points(mu):
        _, H = est._measure(z, *args)
        Hn = _central(lambda zz, args=args: est._measure(zz, *args)[0], z)
        cols = list(range(N_Z)) if not np.any(z[IK]) else [IB, IG, IV, IBA]
        for row in (0, 1):
            np.testing.assert_allclose(H[row, cols], Hn[row, cols], rtol=2e-3, atol=1e-8,
                                       err_msg=f"{surface_name} row {row} at z = {z}")
        np.testing.assert_allclose(H[2:], Hn[2:], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("surface_name", SURFACES)
def test_the_sign_of_d_ay_d_v(surface_name):
    """d a_y / d v at fixed beta and gamma.  With alpha_f = delta_f - beta - l_f gamma / v and
    alpha_r = delta_r - beta + l_r gamma / v, a_y ~ (C_f alpha_f + C_r alpha_r) / m gives

        d a_y / d v = (gamma / v²) (l_f C_f - l_r C_r) / m,

    negative in a left turn (gamma > 0) for an understeering car (l_r C_r > l_f C_f: the
    understeer gradient K = m/L² (l_r/C_f - l_f/C_r) > 0), positive in a right turn.  Checked in
    the linear range against the cornering stiffnesses at the quasi-static loads (within 3 %), and
    against central differences of the filter's own h."""
    est = _estimator(surface_name)
    veh, b, mu = est.vehicle, est.body, est.mu
    for sign in (1.0, -1.0):
        gam = 0.02 * mu * sign
        z = np.r_[0.0, gam, np.zeros(4), V, 0.0]
        u = np.array([b.L * gam / V * 1.05, 0.0, 0.0, 0.0, 0.0, 0.0])
        ay = V * gam
        _, H = est._measure(z, u, 0.0, ay)
        fz = quasi_static_loads(0.0, ay, b)
        cy = slip_stiffness(veh.tyre.lateral, fz, mu * veh.tyre.lateral.D / veh.tyre.mu)
        c_f, c_r = cy[0] + cy[1], cy[2] + cy[3]
        assert b.lr * c_r > b.lf * c_f                      # the car understeers
        expect = gam / V ** 2 * (b.lf * c_f - b.lr * c_r) / b.m
        assert np.sign(H[1, IV]) == np.sign(expect) == -sign
        assert H[1, IV] == pytest.approx(expect, rel=0.03)
        Hn = _central(lambda zz, u=u, ay=ay: est._measure(zz, u, 0.0, ay)[0], z)
        assert H[1, IV] == pytest.approx(Hn[1, IV], rel=1e-4)


def _prior(est, z0, u, ax, ay_reading):
    """Run one filter step in which every reading is refused (a gate of 1e-9 standard deviations,
    no earlier refusals): the result is the prediction.  Returns a function z -> z1 and a function
    P0 -> P1 for this step."""
    r = Readings(values={"yaw_rate": np.array([z0[IG]]), "ax": np.array([ax]), "ay": np.array([ay_reading]),
                         "wheel_speed": np.full(4, z0[IV] / est.body.r), "steer": u[:2].copy(),
                         "motor_torque": u[2:].copy()},
                 ages={c: 0.0 for c in CHANNEL_NAMES})

    def run(z, P):
        state = EstimatorState(z=z, P=P, u=u.copy(), ax=ax, roll=(0.0, 0.0), ay=float(np.nan_to_num(ay_reading)),
                               gated=(0,) * 6)
        e, new = est.step(state, r)
        assert e.rejected == 6                              # nothing updated: a pure prediction
        return new

    return (lambda z: run(z, np.eye(N_Z)).z), (lambda P: run(z0.copy(), P).P)


def _jacobian_by_probing(P_of, Q):
    """F of P1 = F P0 F^T + Q, column by column from rank-one P0 = w w^T (then P1 - Q = (F w)(F w)^T):
    w = e_v gives F's speed column (F[v, v] = 1 + Ts tan(beta) gamma > 0 fixes its sign), and
    w = e_j + 10 e_v gives F e_j + 10 F e_v, whose speed entry is positive."""
    eye = np.eye(N_Z)
    F = np.zeros((N_Z, N_Z))

    def col(w):
        M = P_of(np.outer(w, w)) - Q
        return M[:, IV] / math.sqrt(M[IV, IV])

    F[:, IV] = col(eye[IV])
    for j in range(N_Z):
        if j != IV:
            F[:, j] = col(eye[j] + 10.0 * eye[IV]) - 10.0 * F[:, IV]
    return F


PROCESS_POINTS = {
    # (z, u, ax, ay reading): a mild, linear-range left turn and a moderate one (0.25 g)
    "linear": (np.array([-4e-4, 0.012, 4e-4, -1e-4, 3e-4, 2e-4, V, 0.05]),
               np.array([0.003, 2e-4, 100.0, 120.0, 90.0, 110.0]), 0.2, 0.24),
    "moderate": (np.array([-0.004, 0.12, 0.004, -0.001, 0.003, 0.002, V, 0.05]),
                 np.array([0.03, 0.002, 100.0, 120.0, 90.0, 110.0]), 0.2, 2.4),
}


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("point", list(PROCESS_POINTS))
def test_process_jacobian_matches_central_differences(point, compiled):
    """The prediction's Jacobian F (read from the covariance the filter propagates) against central
    differences of the prediction itself (the same step with every reading refused).

    * speed row, v' = a_x + v tan(beta) gamma: exact;  offset row (random walk): the identity;
    * sideslip row with a good a_y reading, beta' = a_y / v - gamma, in particular
      d beta1 / d v = -Ts a_y / v² - (Ts/2) d gamma1 / d v: within 5 % (the rest is the
      frozen-secant yaw-rate row, below);
    * yaw-rate row (the control model, ZOH): in the linear range its sideslip, yaw-rate and
      slip-ratio columns within 2 % of the row's largest entry; its speed column within 25 %
      (F holds the linearisation's matrices fixed: the 1/(m v) and v/L of A are not differentiated).
    """
    z0, u, ax, ay = PROCESS_POINTS[point]
    est = _estimator("dry", compiled=compiled, config=EstimatorConfig(gate=1e-9))
    for ay_reading in (ay, np.nan):
        z_of, P_of = _prior(est, z0, u, ax, ay_reading)
        F = _jacobian_by_probing(P_of, est._Q)
        Fn = _central(z_of, z0.copy())
        np.testing.assert_allclose(F[IV], Fn[IV], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(F[IBA], np.eye(N_Z)[IBA], atol=1e-12)
        np.testing.assert_allclose(Fn[IBA], np.eye(N_Z)[IBA], atol=1e-9)
        assert F[IV, IV] == pytest.approx(1 + Ts * math.tan(z0[IB]) * z0[IG], rel=1e-12)
        if not np.isnan(ay_reading):
            assert F[IB, IV] < 0 and Fn[IB, IV] < 0       # a_y / v falls with v
            assert F[IB, IV] == pytest.approx(Fn[IB, IV], rel=0.05)
            assert F[IB, IBA] == pytest.approx(-Ts / V, rel=0.1)   # the offset is taken off a_y
            np.testing.assert_allclose(F[IB], Fn[IB], rtol=0.06, atol=1e-4)
        if point == "linear":
            scale = np.max(np.abs(Fn[IG]))
            cols = [IB, IG, 2, 3, 4, 5]
            np.testing.assert_allclose(F[IG, cols], Fn[IG, cols], atol=0.02 * scale)
            if np.isnan(ay_reading):
                np.testing.assert_allclose(F[IB, cols], Fn[IB, cols], atol=0.02 * np.max(np.abs(Fn[IB])))
        assert np.sign(F[IG, IV]) == np.sign(Fn[IG, IV])
        assert F[IG, IV] == pytest.approx(Fn[IG, IV], rel=0.25)


# --------------------------------------------------------------------------------------------
# 3. The gate: two readings running are refused, the third is used
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def converged_filter():
    """The filter after 1.5 s on the exact readings of a steady left turn (0.27 g), and those readings."""
    _, s, u, ax, ay = steady_turn("ddev-midsize", "dry", 0.02, True)
    est = _estimator("dry")
    r = exact_readings(s, u, ax, ay)
    state = est.initial_state(r)
    for _ in range(30):
        _, state = est.step(state, r)
    return est, state, r, s


def _with(r: Readings, channel: str, index: int, value: float) -> Readings:
    v = {c: a.copy() for c, a in r.values.items()}
    v[channel][index] = value
    return Readings(values=v, ages=r.ages)


@pytest.mark.parametrize("channel,index,row,offset", [("yaw_rate", 0, 0, 0.3), ("wheel_speed", 3, 5, 5.0)])
def test_gate_refuses_exactly_two_readings_running_and_uses_the_third(converged_filter, channel, index, row,
                                                                       offset):
    """A reading far beyond the gate (here ~40 standard deviations) is refused twice running: the
    filter then does exactly what it does with the reading missing (the same state and covariance,
    counted as rejected).  The third such reading running is used, with the Huber weight of one at
    the gate: it pulls the estimate towards itself, by less than the whole gap.  The count then
    starts again: the next far reading is refused.  (The count is 2: with 1 or 3 this fails.)"""
    est, state0, r, s = converged_filter
    far = float(r[channel][index]) + offset
    off_seq = [_with(r, channel, index, far)] * 5
    gap_seq = [_with(r, channel, index, np.nan)] * 5
    st_off, st_gap = state0, state0
    for k in range(3):
        e_off, st_off = est.step(st_off, off_seq[k])
        e_gap, st_gap = est.step(st_gap, gap_seq[k])
        if k < 2:                                           # refused = missing
            assert e_off.rejected == e_gap.rejected == 1, k
            assert st_off.gated[row] == k + 1
            np.testing.assert_array_equal(st_off.z, st_gap.z)
            np.testing.assert_array_equal(st_off.P, st_gap.P)
        else:                                               # the third is used
            assert e_off.rejected == 0 and e_gap.rejected == 1
            assert st_off.gated[row] == 0
            h_gap = est._measure(st_gap.z, st_gap.u, st_gap.ax, st_gap.ay)[0][row]
            h_off = est._measure(st_off.z, st_off.u, st_off.ax, st_off.ay)[0][row]
            assert 0 < (h_off - h_gap) / (far - h_gap) < 0.5
    e_off, st_off = est.step(st_off, off_seq[3])               # the count restarted
    assert e_off.rejected == 1 and st_off.gated[row] == 1


# --------------------------------------------------------------------------------------------
# 4. Wet, snow and ice: the friction scaling, and numpy = numba
# --------------------------------------------------------------------------------------------
@cache
def _surface_vehicle(surface_name: str, tyre_set: str) -> Vehicle:
    return Vehicle(tyre=surface(surface_name, tyre_set), tyre_set=tyre_set)


@settings(max_examples=60, deadline=None)
@given(surface_name=st.sampled_from(SURFACES), tyre_set=st.sampled_from(list(TYRE_SETS)),
       fz=st.floats(500.0, 9000.0), mu_rel=st.floats(0.2, 1.3))
def test_tyre_peak_is_the_sets_peak_scaled_by_mu_over_mu0(surface_name, tyre_set, fz, mu_rel):
    """Pacejka's friction scaling lambda_mu = mu / mu_0 (params.MagicFormula; docs/model.md): on a
    road of friction mu, a set fitted on mu_0 (the longitudinal D) peaks at (mu / mu_0) D F_z in
    each direction, at its own peak slip.  For the MathWorks sets D_lat = D_lon = mu_0: the peak is
    mu F_z.  At mu = mu_0 each direction peaks at its own D F_z.  The numpy tyre and the compiled
    kernel, pure longitudinal and pure lateral slip."""
    veh = _surface_vehicle(surface_name, tyre_set)
    tyre = veh.tyre
    mu0 = tyre.mu
    mu = mu_rel * mu0
    lon, lat = tyre.longitudinal, tyre.lateral
    kpk, apk = float(peak_slip(lon, fz)), float(peak_slip(lat, fz))
    p = kernels.pack(veh)
    for road in (mu, mu0):
        want_x = road / mu0 * lon.D * fz
        want_y = road / mu0 * lat.D * fz
        if tyre_set == "mathworks":
            assert want_x == pytest.approx(road * fz) and want_y == pytest.approx(road * fz)
        fx = float(combined_forces(kpk, 0.0, fz, road, tyre)[0])
        fy = float(combined_forces(0.0, apk, fz, road, tyre)[1])
        assert fx == pytest.approx(want_x, rel=1e-9)
        assert fy == pytest.approx(want_y, rel=1e-9)
        assert kernels.combined_forces(p, kpk, 0.0, fz, road)[0] == pytest.approx(want_x, rel=1e-9)
        assert kernels.combined_forces(p, 0.0, apk, fz, road)[1] == pytest.approx(want_y, rel=1e-9)
        # it is the peak: a little more or less slip gives less force
        for f in (0.97, 1.03):
            assert combined_forces(kpk * f, 0.0, fz, road, tyre)[0] < fx
            assert combined_forces(0.0, apk * f, fz, road, tyre)[1] < fy


@pytest.mark.parametrize("tyre_set", list(TYRE_SETS))
@pytest.mark.parametrize("surface_name", NOT_DRY)
def test_combined_slip_numpy_equals_numba_on_wet_snow_and_ice(surface_name, tyre_set):
    """``tyre.combined_forces`` and ``kernels.combined_forces`` at random combined slips, loads and
    road frictions (1e-12 relative), and the friction ellipse holds: |(F_x/D_x, F_y/D_y)| <= (mu/mu_0) F_z."""
    veh = _surface_vehicle(surface_name, tyre_set)
    tyre, p = veh.tyre, kernels.pack(veh)
    rng = np.random.default_rng(30)
    n = 200
    kap = rng.uniform(-0.3, 0.3, n)
    alpha = rng.uniform(-0.3, 0.3, n)
    fz = rng.uniform(0.0, 9000.0, n)
    mu = tyre.mu * rng.uniform(0.2, 1.3, n)
    fx, fy = combined_forces(kap, alpha, fz, mu, tyre)
    got = np.array([kernels.combined_forces(p, kap[i], alpha[i], fz[i], mu[i]) for i in range(n)])
    np.testing.assert_allclose(got[:, 0], fx, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(got[:, 1], fy, rtol=1e-12, atol=1e-9)
    ellipse = np.hypot(fx / tyre.longitudinal.D, fy / tyre.lateral.D)
    assert np.all(ellipse <= mu / tyre.mu * fz * (1 + 1e-9) + 1e-9)


@pytest.mark.parametrize("surface_name", NOT_DRY)
def test_plant_numpy_equals_numba_on_wet_snow_and_ice(surface_name):
    """The 8DOF plant's derivatives (numpy reference and compiled) at random states, inputs and
    frictions around the surface's own, and one control period of each integrator."""
    veh = _vehicle("ddev-midsize", surface_name)
    ref = Plant(veh, PlantConfig(compiled=False))
    fast = Plant(veh, PlantConfig(compiled=True))
    p = kernels.pack(veh)
    rng = np.random.default_rng(4)
    mu0 = veh.tyre.mu
    for _ in range(40):
        s = ref.initial_state(rng.uniform(5.0, 30.0))
        s[4] = rng.normal(0, 0.5)
        s[5] = rng.normal(0, 0.3)
        s[6], s[7] = rng.normal(0, 0.03), rng.normal(0, 0.1)
        s[8:12] *= 1 + rng.normal(0, 0.05, 4)
        s[12], s[13] = rng.normal(0, 2.0 * mu0), rng.normal(0, 3.0 * mu0)
        u = np.r_[rng.normal(0, 0.05), rng.normal(0, 0.02), rng.normal(0, 200.0, 4)]
        mu = mu0 * rng.uniform(0.5, 1.2, 4)
        ds = np.empty(14)
        fastplant.derivatives(s, u, mu, p, ds)
        np.testing.assert_allclose(ds, ref.derivatives(s, u, mu), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(fast.step(s, u, mu, Ts), ref.step(s, u, mu, Ts), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("surface_name", SURFACES)
def test_ekf_ay_model_reads_the_plants_accelerometer_on_every_surface(surface_name):
    """In a steady turn of each surface (road friction = the set's own, 0.06 to 0.5 mu g), the
    filter's lateral-accelerometer model at the plant's true state (tyre forces under combined slip
    at the quasi-static loads, the body rolled) gives what the accelerometer reads,
    a_y cos(phi) + g sin(phi), within 0.3 %; and its wheel-speed model the wheels' spin."""
    veh = _vehicle("ddev-midsize", surface_name)
    mu = veh.tyre.mu
    est = _estimator(surface_name)
    assert est.mu == mu
    for steer in (0.015 * mu, 0.04 * mu):
        plant, s, u, ax, ay = steady_turn("ddev-midsize", surface_name, steer, True)
        x = plant.measure(s, u)
        z = np.r_[x[0], x[1], x[4:8], s[3], 0.0]
        roll = (float(s[6]), float(s[7]))
        h, _ = est._measure(z, u, ax, ay, roll, est._roll_acc(roll, ay))
        reading = ay * math.cos(s[6]) + G * math.sin(s[6])
        assert 0.04 * mu * G < ay < 0.6 * mu * G
        assert h[1] == pytest.approx(reading, rel=3e-3)
        np.testing.assert_allclose(h[2:], s[8:12], rtol=1e-9)


@pytest.mark.parametrize("surface_name", NOT_DRY)
def test_ekf_step_model_numpy_equals_numba_on_wet_snow_and_ice(surface_name):
    """The filter's prediction model (the control model linearised at the secant stiffnesses and the
    quasi-static loads, ZOH over Ts): ``kernels.linearise`` against ``model.linearise_discretise``,
    at random states and accelerations on the surface."""
    fast = _estimator(surface_name, compiled=True)
    ref = _estimator(surface_name, compiled=False)
    mu = fast.mu
    rng = np.random.default_rng(7)
    for _ in range(10):
        x = np.r_[rng.normal(0, 0.01), rng.normal(0, 0.1 * mu), rng.normal(0, 0.03, 2),
                  rng.normal(0, 0.02 * mu, 4)]
        v, ax, ay = rng.uniform(5.0, 30.0), rng.normal(0, mu), rng.normal(0, 3.0 * mu)
        for a, b in zip(fast._step_model(x, v, ax, ay), ref._step_model(x, v, ax, ay)):
            np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("surface_name", NOT_DRY)
def test_ekf_prediction_model_stiffness_is_the_tyres_slope_on_wet_snow_and_ice(surface_name):
    """The prediction's front cornering stiffness, read as d beta'/d alpha_f = C_f/(m v) of the
    control model in the filter's step (Phi(ts)[beta, alpha_f] / ts over a step ts = 1e-6 s), at
    zero slip equals the slope at zero slip angle of the two front tyres' combined-slip lateral
    force at the road's friction (central differences of ``tyre.combined_forces``), on both paths."""
    veh = _vehicle("ddev-midsize", surface_name)
    b = veh.body
    fz = quasi_static_loads(0.0, 0.0, b)
    e = 1e-6
    slope = sum((combined_forces(0.0, e, fz[i], veh.tyre.mu, veh.tyre)[1]
                 - combined_forces(0.0, -e, fz[i], veh.tyre.mu, veh.tyre)[1]) / (2 * e) for i in (0, 1))
    ts = 1e-6
    for compiled in (True, False):
        est = VehicleStateEstimator(veh, ts, sensor_set("production"), compiled=compiled)
        Phi = est._step_model(np.zeros(8), V, 0.0, 0.0)[0]
        assert Phi[0, 2] / ts == pytest.approx(slope / (b.m * V), rel=1e-3)
