"""The controller set in the closed loop: the baselines, the observer, constraints."""

import math

import numpy as np
import pytest

from mmftc.control.registry import controller_names, make_controller
from mmftc.faults import MOTOR_STUCK_DELTA, STEER_STUCK_DELTA
from mmftc.params import WHEELS
from mmftc.sim.loop import simulate
from mmftc.sim.metrics import compute_metrics
from mmftc.sim.scenario import parse_scenario
from mmftc.studies import mode_hold_scenario, mode_hold_study

CONTROLLERS = ["oracle", "mpc", "passive"]


def test_registry_has_the_baselines():
    assert {"passive", "mpc", "oracle", "hard-switch"} <= set(controller_names())


@pytest.fixture(scope="module")
def study():
    """A short version of `mmftc modes`: each typical mode held from 1.5 s on a 20 m/s left turn."""
    rows = mode_hold_study(CONTROLLERS, onset=1.5, duration=3.5)
    return {(r["mode"], r["controller"]): r for r in rows}


@pytest.mark.parametrize("mode", range(1, 9))
def test_oracle_tolerates_every_typical_mode(study, mode):
    o, m, p = (study[(mode, c)] for c in CONTROLLERS)
    assert o["stable"] and m["stable"] and p["stable"]
    if mode == 8:   # normal: the oracle's controller is the single MPC
        assert o["yaw_rate_error_rms"] == pytest.approx(m["yaw_rate_error_rms"], rel=1e-9, abs=1e-12)
        assert o["yaw_rate_error_rms"] < p["yaw_rate_error_rms"]
        return
    assert o["yaw_rate_error_rms"] < m["yaw_rate_error_rms"]
    assert o["yaw_rate_error_rms"] < p["yaw_rate_error_rms"]
    assert o["yaw_rate_error_max"] < p["yaw_rate_error_max"]
    if mode != 4:   # mode 4's onset transient: see docs/controllers.md
        assert o["yaw_rate_error_max"] < m["yaw_rate_error_max"]
    for r in (o, m):
        assert r["torque_limit_violation_s"] == 0.0 and r["qp_fallbacks"] == 0
        assert r["max_abs_torque_cmd"] <= 1000.0


def _dhat_settles(traj, column, truth, onset, tol):
    """Samples after the onset until the estimate stays within tol of the truth."""
    k0 = int(np.argmax(traj["t"] >= onset - 1e-9))
    err = np.abs(traj[column][k0:] - truth)
    bad = np.nonzero(err > tol * abs(truth))[0]
    return 0 if bad.size == 0 else int(bad[-1] + 1)


@pytest.mark.parametrize("mode,columns,truth", [
    (4, [f"dhat_T_{w}" for w in WHEELS], MOTOR_STUCK_DELTA),
    (5, ["dhat_delta_f", "dhat_delta_r"], STEER_STUCK_DELTA),
    (7, ["dhat_delta_f", "dhat_delta_r"] + [f"dhat_T_{w}" for w in WHEELS], None),
])
def test_observer_estimates_a_constant_stuck_offset_within_8_samples(mode, columns, truth):
    """The estimate enters and stays within 5 % of the true offset at most 8 samples after the onset.

    (The estimate at sample k is the one used for the command at k, made from x(k); so the
    first sample after the onset cannot know yet.)"""
    sc = mode_hold_scenario(mode, onset=1.5, duration=3.5)
    traj = simulate(sc, make_controller("oracle", sc.vehicle, sc.Ts))
    for col in columns:
        t_ = truth if truth is not None else (STEER_STUCK_DELTA if "delta" in col else MOTOR_STUCK_DELTA)
        n = _dhat_settles(traj, col, t_, 1.5, 0.05)
        assert n <= 8, (col, n)


def test_observer_reads_nothing_when_there_is_no_fault():
    sc = mode_hold_scenario(8, duration=3.0)
    traj = simulate(sc, make_controller("oracle", sc.vehicle, sc.Ts))
    late = traj["t"] > 1.5
    assert np.abs(traj["dhat_delta_f"][late]).max() < math.radians(0.05)
    for w in WHEELS:
        assert np.abs(traj[f"dhat_T_{w}"][late]).max() < 5.0     # N·m: model mismatch only


def test_constraints_hold_in_a_hard_manoeuvre():
    """A large sine steer on wet asphalt with stuck motors: commands stay inside their limits
    and nothing falls back."""
    sc = parse_scenario({
        "name": "hard", "Ts": 0.05, "duration": 4.0, "vehicle": {"surface": "wet"},
        "steer": {"kind": "sine", "angle_deg": 5.0, "frequency": 0.5, "start": 0.2},
        "modes": [{"start": 0.0, "mode": 8}, {"start": 1.0, "mode": 7}],
    })
    for name in ("mpc", "oracle", "hard-switch"):
        traj = simulate(sc, make_controller(name, sc.vehicle, sc.Ts))
        lim = sc.vehicle.limits
        assert np.abs(traj["u_delta_f"]).max() <= lim.steer_front_max + 1e-12
        assert np.abs(traj["u_delta_r"]).max() <= lim.steer_rear_max + 1e-12
        for w in WHEELS:
            assert np.abs(traj[f"u_T_{w}"]).max() <= lim.torque_max + 1e-9
        assert compute_metrics(traj)["torque_limit_violation_s"] == 0.0
        assert "slack" in traj and np.all(traj["slack"] >= 0)
        assert np.all(traj["ctrl_status"] == 0)


def test_soft_limits_that_cannot_hold_use_slack_and_never_make_the_qp_infeasible():
    """A stable range for alpha_f of 0.3 deg on a turn that needs about 1.2 deg: the QP stays
    feasible at every sample, the slack is recorded, the vehicle stays stable."""
    sc = parse_scenario({
        "name": "tight", "Ts": 0.05, "duration": 2.5, "vehicle": {"stability": {"slip_angle_front": 0.005}},
        "steer": {"kind": "step", "angle_deg": 1.5, "start": 0.2},
    })
    for name in ("mpc", "oracle"):
        traj = simulate(sc, make_controller(name, sc.vehicle, sc.Ts))
        assert np.all(traj["ctrl_status"] == 0) and compute_metrics(traj)["stable"]
        assert traj["slack"].max() > 0.01   # scaled units (the slip angle over its 5 deg nominal range)


def test_hard_switch_with_the_given_signal_is_the_oracle():
    sc = mode_hold_scenario(6, onset=1.0, duration=2.0)
    a = simulate(sc, make_controller("oracle", sc.vehicle, sc.Ts))
    b = simulate(sc, make_controller("hard-switch-oracle", sc.vehicle, sc.Ts))
    np.testing.assert_allclose(a["u_T_fl"], b["u_T_fl"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a["u_delta_f"], b["u_delta_f"], rtol=1e-9, atol=1e-12)
