"""Metrics that count or judge a run: one meaning per name."""

import math

import numpy as np
import pytest

from mmftc.control.base import Status
from mmftc.faults import MODES
from mmftc.sim.metrics import (LAMBDA_COLUMNS, compute_metrics, detection_delay, in_stable_range,
                               invalid_inputs, mode_accuracy, qp_fallbacks, run_metrics)
from mmftc.sim.trajectory import Trajectory


def _traj(true, rec, **extra):
    """A record of len(true) steps at 0.05 s, recognizing ``rec`` (argmax lambda), else at rest."""
    n = len(true)
    cols = {"t": np.arange(n) * 0.05, "k": np.arange(n), "true_mode": np.asarray(true, dtype=float),
            "ctrl_us": np.ones(n), "ctrl_status": np.zeros(n), "cmd_invalid": np.zeros(n)}
    for c in (("gamma", "gamma_r", "alpha_f", "alpha_fr", "beta")
              + tuple(f"kappa_{w}" for w in ("fl", "fr", "rl", "rr"))
              + tuple(f"u_T_{w}" for w in ("fl", "fr", "rl", "rr"))):
        cols[c] = np.zeros(n)
    if rec is not None:
        for i, m in enumerate(MODES):
            cols[LAMBDA_COLUMNS[i]] = (np.asarray(rec) == m).astype(float)
    cols.update(extra)
    return Trajectory(cols, {"Ts": 0.05, "diverged": False, "sideslip_limit": math.radians(5.0),
                             "slip_ratio_limit": 0.1})


def test_mode_accuracy_is_over_the_samples_with_a_typical_true_mode():
    # 4 samples in mode 8 (3 right), then 4 with a fault that is no typical mode (true mode 0)
    m = compute_metrics(_traj([8, 8, 8, 8, 0, 0, 0, 0], [8, 8, 1, 8, 8, 8, 8, 8]))
    assert m["mode_accuracy"] == pytest.approx(3 / 4)
    assert m["mode_detection_delay_s"] is None            # the only switch is into "no typical mode"
    only_untypical = compute_metrics(_traj([0, 0, 0], [8, 8, 8]))
    assert only_untypical["mode_accuracy"] is None and only_untypical["mode_detection_delay_s"] is None
    assert compute_metrics(_traj([8, 8], None))["mode_accuracy"] is None      # no recognizer
    assert mode_accuracy(np.array([8, 1, 1]), np.array([8, 8, 1])) == pytest.approx(2 / 3)


def test_detection_delay_counts_only_switches_into_a_typical_mode():
    true = np.array([8, 8, 0, 0, 1, 1, 1])
    rec = np.array([8, 8, 8, 8, 8, 8, 1])
    assert detection_delay(true, rec, 0.05) == pytest.approx(0.10)    # 0 -> 1 recognised 2 steps later
    assert compute_metrics(_traj(true, rec))["mode_detection_delay_s"] == pytest.approx(0.10)


def test_qp_fallbacks_and_invalid_inputs_count_different_things():
    status = np.array([Status.OK, Status.FALLBACK, Status.FALLBACK, Status.INVALID_INPUT, Status.OK, Status.OK],
                      dtype=float)
    held = np.array([0, 0, 0, 0, 1, 0], dtype=float)
    tr = _traj([8] * 6, None, ctrl_status=status, cmd_invalid=held)
    assert qp_fallbacks(tr) == 2
    assert invalid_inputs(tr) == 2                    # the controller's hold and the loop's hold
    r = run_metrics(tr)
    assert r["qp_fallbacks"] == 2 and r["invalid_inputs"] == 2 and r["in_stable_range"] is True
    bare = Trajectory({"t": np.arange(3) * 0.05}, {})
    assert qp_fallbacks(bare) == 0 and invalid_inputs(bare) == 0


def test_in_stable_range_is_stable_and_within_the_sideslip_and_slip_ranges():
    assert in_stable_range(_traj([8] * 4, None)) is True
    beta = np.array([0.0, 0.0, math.radians(6.0), 0.0])
    assert in_stable_range(_traj([8] * 4, None, beta=beta)) is False
    kappa = np.array([0.0, 0.2, 0.0, 0.0])
    assert in_stable_range(_traj([8] * 4, None, kappa_rl=kappa)) is False
    spun = _traj([8] * 4, None)
    spun.meta["diverged"] = True
    assert in_stable_range(spun) is False


def test_supervisor_interventions_count_the_samples_where_it_acted():
    from mmftc.sim.metrics import supervisor_interventions
    active = np.array([0.0, 1.0, 1.0, 0.0, np.nan, 1.0])
    tr = _traj([8] * 6, None, supervisor_active=active)
    assert supervisor_interventions(tr) == 3            # a NaN is not an intervention
    r = run_metrics(tr)
    assert r["supervisor_interventions"] == 3 and r["in_stable_range"] is True
    assert run_metrics(_traj([8] * 4, None))["supervisor_interventions"] == 0    # no supervisor: 0
    assert supervisor_interventions(Trajectory({"t": np.zeros(0)}, {})) == 0
