"""The closed loop and its record."""

import math

import numpy as np
import pytest

from mmftc.control.base import Command
from mmftc.control.baselines import PassiveController
from mmftc.sim.loop import saturate, simulate
from mmftc.sim.metrics import METRIC_KEYS, compute_metrics, detection_delay
from mmftc.sim.scenario import load_scenario, parse_scenario
from mmftc.sim.trajectory import Trajectory


@pytest.fixture(scope="module")
def step_traj():
    sc = load_scenario("step-steer-20")
    return simulate(sc, PassiveController(sc.vehicle, sc.Ts))


def test_record_has_every_step_and_the_contract_columns(step_traj):
    assert len(step_traj) == 120
    for c in ("t", "k", "vx", "beta", "gamma", "alpha_f", "kappa_rr", "gamma_r", "alpha_fr", "u_T_fl",
              "act_delta_f", "sigma_T_rr", "du_delta_r", "true_mode", "ctrl_us", "ay", "Fz_fl"):
        assert c in step_traj, c
    np.testing.assert_allclose(np.diff(step_traj["t"]), 0.05)
    assert step_traj.meta["controller"] == "passive" and not step_traj.meta["diverged"]
    # passive passes the driver's steer through
    np.testing.assert_allclose(step_traj["u_delta_f"], step_traj["delta_driver"])


def test_csv_round_trip_is_exact(step_traj, tmp_path):
    p = step_traj.to_csv(tmp_path / "sub" / "traj.csv")
    back = Trajectory.from_csv(p)
    assert back.names == step_traj.names and back.meta == step_traj.meta
    for n in step_traj.names:
        np.testing.assert_array_equal(back[n], step_traj[n])
    assert not list((tmp_path / "sub").glob("*.tmp"))   # atomic write leaves no temporary file


def test_not_a_trajectory_file(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not an mmftc trajectory"):
        Trajectory.from_csv(p)


def test_same_scenario_same_numbers():
    sc = load_scenario("sine-steer-20")
    a = simulate(sc, PassiveController(sc.vehicle, sc.Ts))
    b = simulate(sc, PassiveController(sc.vehicle, sc.Ts))
    for n in a.names:
        if n != "ctrl_us":
            np.testing.assert_array_equal(a[n], b[n])


class _Broken:
    name = "broken"

    def reset(self):
        self.k = 0

    def step(self, obs):
        self.k += 1
        u = np.r_[obs.delta_driver, 0, 50, 50, 50, 50]
        if self.k > 5:
            u[3] = np.nan
        return Command(u=u)


def test_non_finite_command_never_reaches_the_plant():
    sc = parse_scenario({"name": "nan", "steps": 12, "steer": {"kind": "constant", "angle_deg": 1.0}})
    traj = simulate(sc, _Broken())
    assert np.all(np.isfinite(traj.matrix([f"act_{a}" for a in ("delta_f", "T_fl", "T_fr")])))
    assert np.all(traj["cmd_invalid"][5:] == 1) and np.all(traj["cmd_invalid"][:5] == 0)
    np.testing.assert_allclose(traj["u_T_fr"][5:], 50.0)   # the last good command is held
    assert not traj.meta["diverged"]


def test_saturation_rate_then_magnitude(vehicle):
    lim = vehicle.limits
    prev = np.array([0.0, 0.0, 0, 0, 0, 0])
    u = saturate([1.0, -1.0, 5000, -5000, 10, 0], prev, lim, 0.05)
    np.testing.assert_allclose(u, [lim.steer_front_rate * 0.05, -lim.steer_rear_rate * 0.05,
                                   1000, -1000, 10, 0])
    u = saturate([1.0, 0, 0, 0, 0, 0], np.r_[0.5, 0, 0, 0, 0, 0], lim, 1.0)
    assert u[0] == pytest.approx(lim.steer_front_max)


def test_divergence_stops_the_run():
    """A hard turn on ice with the rear motors stuck at full drive torque spins the car."""
    sc = parse_scenario({"name": "spin", "steps": 200, "vehicle": {"surface": "ice"},
                         "steer": {"kind": "step", "angle_deg": 6.0, "start": 0.2},
                         "faults": [{"actuators": ["T_rl", "T_rr"], "kind": "stuck", "value": 1000.0}]})
    traj = simulate(sc, PassiveController(sc.vehicle, sc.Ts))
    assert traj.meta["diverged"] and len(traj) < 200
    m = compute_metrics(traj)
    assert m["stable"] is False


def test_metrics_keys_and_values(step_traj):
    m = compute_metrics(step_traj)
    assert tuple(m) == METRIC_KEYS
    err = np.abs(step_traj["gamma"] - step_traj["gamma_r"])
    assert m["yaw_rate_error_max"] == pytest.approx(err.max())
    assert m["yaw_rate_error_rms"] == pytest.approx(math.sqrt(np.mean(err ** 2)))
    assert m["mode_accuracy"] is None and m["stable"] is True
    assert m["torque_limit_violation_s"] == 0.0 and m["slip_ratio_violation_s"] == 0.0


def test_detection_delay():
    true = np.array([8, 8, 1, 1, 1, 4, 4, 4, 4])
    rec = np.array([8, 8, 8, 1, 1, 8, 8, 4, 1])
    assert detection_delay(true, rec, 0.05) == pytest.approx((0.05 + 0.10) / 2)
    assert detection_delay(np.array([8, 8]), np.array([8, 8]), 0.05) is None


def test_sensor_noise_is_seeded_and_only_the_controller_sees_it():
    base = {"name": "noisy", "steps": 60, "steer": {"kind": "constant", "angle_deg": 1.0},
            "sensors": {"seed": 7, "gamma": 0.01, "kappa": 0.002, "speed": 0.1}}
    sc = parse_scenario(base)
    a = simulate(sc, PassiveController(sc.vehicle, sc.Ts))
    b = simulate(sc, PassiveController(sc.vehicle, sc.Ts))
    np.testing.assert_array_equal(a["meas_gamma"], b["meas_gamma"])            # same seed, same numbers
    c = simulate(parse_scenario({**base, "sensors": {**base["sensors"], "seed": 8}}),
                 PassiveController(sc.vehicle, sc.Ts))
    assert not np.array_equal(a["meas_gamma"], c["meas_gamma"])
    err = a["meas_gamma"] - a["gamma"]                                          # truth kept beside it
    assert 0.006 < err.std() < 0.014 and abs(err.mean()) < 0.005
    np.testing.assert_array_equal(a["meas_beta"], a["beta"])                    # no noise asked for beta
    clean = simulate(parse_scenario({k: v for k, v in base.items() if k != "sensors"}),
                     PassiveController(sc.vehicle, sc.Ts))
    assert "meas_gamma" not in clean


def test_split_mu_yaws_the_car_towards_the_low_friction_side_under_drive():
    """Accelerating with equal torques on split-mu (left 1.0, right 0.2): the right wheels spin up,
    the left ones push harder, the car yaws right (negative yaw rate)."""
    sc = parse_scenario({"name": "split", "steps": 30, "speed": {"initial": 10.0, "target": 16.0},
                         "road": {"mu": 1.0, "mu_right": 0.2, "split_start": 0.5}})
    traj = simulate(sc, PassiveController(sc.vehicle, sc.Ts))
    on = traj["t"] >= 0.5
    assert np.all(traj["mu_left"] == 1.0) and np.all(traj["mu_right"][on] == 0.2)
    assert np.all(traj["mu_right"][~on] == 1.0)
    assert traj["gamma"][-1] < -1e-3
    assert traj["kappa_fr"][-1] > traj["kappa_fl"][-1]


def test_a_controller_built_for_another_sampling_time_is_refused():
    from mmftc.errors import UserInputError
    sc = parse_scenario({"name": "ts", "steps": 3, "Ts": 0.05})
    with pytest.raises(UserInputError, match=r"Ts = 0\.1 s.*Ts = 0\.05 s"):
        simulate(sc, PassiveController(sc.vehicle, 0.1))
    simulate(sc, PassiveController(sc.vehicle, 0.05 * (1 + 1e-14)))   # the same Ts, rounding aside
    assert len(simulate(sc, _Broken())) == 3                           # no Ts attribute: not checked
