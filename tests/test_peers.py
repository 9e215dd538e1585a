"""The peers of the benchmarks solve the same problems: checked here, timed only in `mmftc bench`."""

from dataclasses import replace

import numpy as np
import pytest

from mmftc.bench import _representative, cvxpy_bank, plant_vs_commonroad


def test_the_banks_qps_written_in_cvxpy_give_the_same_commands():
    pytest.importorskip("cvxpy")
    sc, obs, ctrl = _representative()
    bank = ctrl.bank
    umax = np.asarray(sc.vehicle.limits.u_max)
    rng = np.random.default_rng(4)
    peer = None
    for trial in range(4):
        o = obs if trial == 0 else replace(obs, x=obs.x * rng.uniform(0.5, 3.0), ref=obs.ref * rng.uniform(0.5, 2.0))
        ctx = bank.prepare(o)
        peer = peer or cvxpy_bank(bank, ctx)
        dh = ctrl.state.observer.delta_hat
        theirs = peer(ctx, dh)
        ours = bank.solve(ctx, range(1, 9), dh)
        for m in range(1, 9):
            np.testing.assert_allclose(theirs[m] / umax, ours[m].u / umax, atol=1e-5)


def test_commonroad_multibody_peer_runs_the_same_step():
    pytest.importorskip("vehiclemodels")
    r = plant_vs_commonroad(seconds=2.0)
    assert r["plant_vs_commonroad_ratio"] > 0
    # a different car (BMW 320i against our mid-size EV), but the same manoeuvre: both turn left
    # with a yaw rate of the same size (linear bicycle: about 0.17 rad/s for ours)
    assert 0.1 < r["plant_yaw_rate_end"] < 0.25 and 0.1 < r["commonroad_mb_yaw_rate_end"] < 0.3
