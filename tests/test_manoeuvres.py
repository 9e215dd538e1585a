"""Standard manoeuvres: track geometry, the path-following driver, and the criteria against known answers."""

import math

import numpy as np
import pytest

from mmftc.control.registry import make_controller
from mmftc.errors import UserInputError
from mmftc.sim import manoeuvres, paths
from mmftc.sim.criteria import lane_change_criteria, manoeuvre_criteria, step_criteria
from mmftc.sim.loop import simulate
from mmftc.sim.scenario import load_scenario, parse_scenario
from mmftc.sim.trajectory import Trajectory


def test_iso3888_2_lane_widths_and_lengths():
    g1, g3, g5 = paths.iso3888_2_lanes(1.8)
    assert g1.y_high - g1.y_low == pytest.approx(1.1 * 1.8 + 0.25)
    assert g3.y_high - g3.y_low == pytest.approx(2.8)
    assert g5.y_high - g5.y_low == pytest.approx(1.3 * 1.8 + 0.25)
    assert g3.y_low - g1.y_high == pytest.approx(1.0)            # the 1 m lane offset
    assert (g1.x1 - g1.x0, g3.x0 - g1.x1, g3.x1 - g3.x0, g5.x0 - g3.x1, g5.x1 - g5.x0) == (12, 13.5, 11, 12.5, 12)
    assert paths.iso3888_2_lanes(2.3)[2].y_high == 3.0           # the exit lane is at most 3 m wide


def test_path_runs_along_the_lane_centres_inside_every_lane():
    p = paths.iso3888_2(1.8, approach=30.0)
    for g in p.gates:
        sel = (p.x >= g.x0) & (p.x <= g.x1)
        c = (g.y_low + g.y_high) / 2
        assert np.max(np.abs(p.y[sel] - c)) < 0.08
    assert p.y[0] == 0.0 and p.x[0] == 0.0
    right = paths.iso3888_2(1.8, direction=-1)
    assert np.allclose(right.y, -p.y)


def test_pure_pursuit_on_a_circle_steers_the_ackermann_angle():
    """On the circle, aimed at a point on it, pure pursuit gives delta = atan(L / R) exactly."""
    R, L = 40.0, 2.66
    p = paths.circle(R, approach=0.0)
    drv = paths.PathFollower(p, L, preview_time=0.5, min_preview=4.0)
    drv.reset()
    th = 0.3                                    # on the circle, heading along its tangent
    state = [R * math.sin(th), R * (1 - math.cos(th)), th, 10.0]
    # the look-ahead point is l_d = 5 m along the arc: chord c = 2R sin(s/2R), eta = s/2R
    s = 5.0
    eta = s / (2 * R)
    want = math.atan2(2 * L * math.sin(eta), 2 * R * math.sin(eta))
    assert drv(0.0, state) == pytest.approx(want, rel=1e-3)
    assert want == pytest.approx(math.atan(L / R), rel=1e-12)


def test_steady_circle_matches_v2_over_r():
    sc = load_scenario("circle-40m")
    traj = simulate(sc, make_controller("passive", sc.vehicle, sc.Ts))
    c = manoeuvre_criteria(traj, sc)
    assert c["circle_radius"] == pytest.approx(40.0, rel=0.01)
    v = c["circle_speed"]
    assert c["circle_lateral_acceleration"] == pytest.approx(v * v / 40.0, rel=0.03)
    assert c["circle_yaw_rate"] == pytest.approx(v / 40.0, rel=0.01)
    # a mildly understeering car needs a little more than the Ackermann angle
    assert math.atan(sc.vehicle.body.L / 40.0) < c["circle_steer"] < 1.3 * math.atan(sc.vehicle.body.L / 40.0)


def test_lane_change_passive_passes_the_cones():
    sc = load_scenario("iso3888-2-40kmh")
    traj = simulate(sc, make_controller("passive", sc.vehicle, sc.Ts))
    c = manoeuvre_criteria(traj, sc)
    assert c["dlc_completed"] and c["dlc_passes"] and c["dlc_cone_violation_m"] == 0.0
    assert c["path_error_max"] < 0.3 and 3.0 < c["path_lateral_acceleration_max"] < 7.0


def test_cone_check_of_a_car_that_goes_straight_is_the_known_distance():
    """Driving straight along the entry lane's centre misses the side lane by a known amount:
    its near edge is w1/2 + 1 m to the left, the body's far (right) corner W/2 to the right."""
    W = 1.8
    p = paths.iso3888_2(W, approach=30.0)
    t = np.arange(0, 9, 0.05)
    X = 11.11 * t
    traj = Trajectory({"t": t, "X": X, "Y": np.zeros_like(t), "psi": np.zeros_like(t)})
    from mmftc.params import VehicleParams
    c = lane_change_criteria(traj, p, VehicleParams())
    w1 = 1.1 * W + 0.25
    assert c["dlc_cone_violation_m"] == pytest.approx(w1 / 2 + 1.0 + W / 2, abs=1e-9)
    assert c["dlc_completed"] and not c["dlc_passes"]


def test_step_criteria_of_a_first_order_response():
    """gamma = G (1 - exp(-(t - t50)/tau)): the 90 % response time is tau ln 10, no overshoot."""
    step = manoeuvres.Step(math.radians(1.0), start=0.5, rise_time=0.0)
    t = np.arange(0.0, 6.0, 0.001)
    G, tau = 0.2, 0.15
    g = np.where(t > 0.5, G * (1 - np.exp(-(t - 0.5) / tau)), 0.0)
    traj = Trajectory({"t": t, "gamma": g, "ay": 20.0 * g})
    c = step_criteria(traj, step)
    assert c["step_yaw_rate_response_time"] == pytest.approx(tau * math.log(10), abs=2e-3)
    assert c["step_yaw_rate_steady"] == pytest.approx(G, rel=1e-6)
    assert c["step_yaw_rate_gain"] == pytest.approx(G / math.radians(1.0), rel=1e-6)
    assert c["step_yaw_rate_overshoot"] == pytest.approx(0.0, abs=1e-6)
    assert c["step_lateral_acceleration_response_time"] == pytest.approx(tau * math.log(10), abs=2e-3)


def test_iso7401_step_reaches_about_4_m_s2():
    sc = load_scenario("iso7401-step-80kmh")
    traj = simulate(sc, make_controller("passive", sc.vehicle, sc.Ts))
    c = manoeuvre_criteria(traj, sc)
    assert 3.5 < c["step_lateral_acceleration_steady"] < 4.5
    assert 0.05 < c["step_yaw_rate_response_time"] < 0.5


@pytest.mark.parametrize("steer,expect", [
    ({"kind": "path"}, "kind = 'path' needs path"),
    ({"kind": "path", "path": "circle"}, "needs radius"),
    ({"kind": "path", "path": "points", "points": [[0, 0]]}, "at least two"),
    ({"kind": "step", "path": "circle", "radius": 5.0}, "path is only used with kind = 'path'"),
    ({"kind": "path", "path": "figure8"}, "steer.path"),
    ({"kind": "path", "path": "circle", "radius": -4.0}, "steer.radius"),
    ({"kind": "path", "path": "iso3888-2", "preview_time": 0.0}, "steer.preview_time"),
])
def test_bad_path_scenarios(steer, expect):
    with pytest.raises(UserInputError, match=None) as e:
        parse_scenario({"name": "x", "steps": 10, "steer": steer})
    assert expect in str(e.value)


def test_a_path_of_points_is_followed():
    sc = parse_scenario({"name": "pts", "duration": 6.0, "speed": {"initial": 10.0},
                         "steer": {"kind": "path", "path": "points",
                                   "points": [[0, 0], [20, 0], [60, 5], [120, 5]]}})
    traj = simulate(sc, make_controller("passive", sc.vehicle, sc.Ts))
    c = manoeuvre_criteria(traj, sc)
    assert c["path_error_max"] < 0.5 and traj["Y"][-1] == pytest.approx(5.0, abs=0.3)
