"""Metrics of one run, computed from the trajectory record alone (DESIGN.md §4).

Keys and units exactly as the contract gives them:

    yaw_rate_error_max, yaw_rate_error_rms   |gamma - gamma_r|, rad/s
    alpha_f_error_max                        |alpha_f - alpha_fr|, rad
    sideslip_max                             max |beta|, rad
    slip_ratio_max                           max |kappa| over the four wheels
    slip_ratio_violation_s                   seconds any |kappa| exceeds the stable range
    torque_limit_violation_s                 seconds any commanded torque exceeds its limit
    mode_accuracy                            share of steps where argmax lambda is the true mode,
                                             over the steps whose true mode is one of the eight
                                             typical modes (None where the controller has no
                                             recognizer or no typical mode is ever true)
    mode_detection_delay_s                   mean time from a switch into a typical mode to argmax
                                             lambda being right (None: no such switch)
    stable                                   True when the run ends with no divergence
    controller_step_us_median                wall time of one controller step, microseconds

A switch that is never recognised before the next switch (or the end) counts
with the whole time to that point.  A fault that is none of the typical modes
(true mode 0, e.g. one wheel's motor) cannot be recognised by a recognizer of
the eight modes: its samples and the switches into it are left out of both.

Beside the contract metrics, counts and a verdict that ``mmftc run``, the paper's
``extra.json``, the studies and campaigns report under the same names:

    qp_fallbacks        steps where a QP failed and the LQR law was used (Status.FALLBACK)
    invalid_inputs      steps where the observation was not valid (Status.INVALID_INPUT) or the
                        command was not finite and the last one was held (cmd_invalid)
    in_stable_range     stable, max |beta| within the vehicle's sideslip limit and no |kappa|
                        ever beyond its stable range
    sensor_rejections   production sensors: readings the state estimator did not use (not
                        finite, out of range, or beyond its gate); only in runs with them
    supervisor_interventions  samples where the controller's safety supervisor replaced its
                        command (the record column ``supervisor_active`` nonzero); 0 for a
                        controller without a supervisor (no such column)

With production sensors (``[sensors] set = "production"``), two more of the contract's:

    sideslip_estimate_error_rms   RMS of the estimator's beta less the true beta, rad
    false_detection_share         share of the fault-free samples (every actuator nominal) where
                                  argmax lambda is not the normal mode (None: no recognizer, or
                                  no fault-free sample)

``run_metrics`` gives all of them at once.
"""

from __future__ import annotations

import math

import numpy as np

from mmftc.control.base import Status
from mmftc.faults import MODES, NORMAL_MODE
from mmftc.params import WHEELS, StabilityLimits
from mmftc.sim.trajectory import Trajectory

METRIC_KEYS = (
    "yaw_rate_error_max", "yaw_rate_error_rms", "alpha_f_error_max", "sideslip_max",
    "slip_ratio_max", "slip_ratio_violation_s", "torque_limit_violation_s", "mode_accuracy",
    "mode_detection_delay_s", "stable", "controller_step_us_median",
)
LAMBDA_COLUMNS = tuple(f"lambda_{i}" for i in MODES)


def recognised_mode(traj: Trajectory) -> np.ndarray | None:
    """argmax lambda as a typical mode number (``MODES``) per step, or None if the run has no recognizer."""
    if not all(c in traj for c in LAMBDA_COLUMNS):
        return None
    lam = traj.matrix(LAMBDA_COLUMNS)
    return np.asarray(MODES)[np.argmax(lam, axis=1)]


def mode_accuracy(true: np.ndarray, rec: np.ndarray) -> float | None:
    """Share of the steps whose true mode is a typical mode where ``rec`` is that mode;
    None when no step has a typical true mode."""
    typical = np.isin(true, MODES)
    if not typical.any():
        return None
    return float(np.mean(rec[typical] == true[typical]))


def compute_metrics(traj: Trajectory, t_start: float | None = None) -> dict:
    """The contract metrics of one run; ``t_start`` restricts them to the samples from then on."""
    if t_start is not None:
        traj = traj.where(traj["t"] >= t_start - 1e-9)
    n = len(traj)
    Ts = float(traj.meta.get("Ts", traj["t"][1] - traj["t"][0] if n > 1 else 0.05))
    if n == 0:   # nothing to measure: an empty record, or a window after the end of the run
        out: dict = {k: None for k in METRIC_KEYS}
        if t_start is not None:   # a window of a run: the run's verdict
            out["stable"] = bool(not traj.meta.get("diverged", False))
        return out
    yaw_err = np.abs(traj["gamma"] - traj["gamma_r"])
    af_err = np.abs(traj["alpha_f"] - traj["alpha_fr"])
    kappa = np.abs(traj.matrix([f"kappa_{w}" for w in WHEELS]))
    torque = np.abs(traj.matrix([f"u_T_{w}" for w in WHEELS]))
    kappa_lim = float(traj.meta.get("slip_ratio_limit", 0.1))
    t_lim = float(traj.meta.get("torque_max", 1000.0))
    finite = bool(np.all(np.isfinite(yaw_err)))

    out = {
        "yaw_rate_error_max": float(yaw_err.max()) if n else math.nan,
        "yaw_rate_error_rms": float(np.sqrt(np.mean(yaw_err ** 2))) if n else math.nan,
        "alpha_f_error_max": float(af_err.max()) if n else math.nan,
        "sideslip_max": float(np.abs(traj["beta"]).max()) if n else math.nan,
        "slip_ratio_max": float(kappa.max()) if n else math.nan,
        "slip_ratio_violation_s": float(np.any(kappa > kappa_lim, axis=1).sum() * Ts),
        "torque_limit_violation_s": float(np.any(torque > t_lim * (1 + 1e-9), axis=1).sum() * Ts),
        "mode_accuracy": None,
        "mode_detection_delay_s": None,
        "stable": bool(not traj.meta.get("diverged", False) and finite),
        "controller_step_us_median": float(np.median(traj["ctrl_us"])) if n else math.nan,
    }
    rec = recognised_mode(traj)
    if rec is not None:
        true = traj["true_mode"].astype(int)
        out["mode_accuracy"] = mode_accuracy(true, rec)
        out["mode_detection_delay_s"] = detection_delay(true, rec, Ts)
    return out


def detection_delay(true: np.ndarray, rec: np.ndarray, Ts: float) -> float | None:
    """Mean over the switches into a typical mode of the time until the recognised mode equals
    the new true mode (until the next switch or the end if never); None without such a switch."""
    switches = [i for i in range(1, len(true)) if true[i] != true[i - 1]]
    ends = switches[1:] + [len(true)]
    delays = []
    for i, end in zip(switches, ends):
        if true[i] not in MODES:
            continue
        hit = np.nonzero(rec[i:end] == true[i])[0]
        delays.append((hit[0] if hit.size else end - i) * Ts)
    return float(np.mean(delays)) if delays else None


PRODUCTION_KEYS = ("sideslip_estimate_error_rms", "false_detection_share")
"""The contract's keys beside METRIC_KEYS for runs with production sensors."""


def sideslip_estimate_error_rms(traj: Trajectory) -> float | None:
    """RMS over the run of what the controllers read as beta (the estimate, column meas_beta)
    less the true beta, rad; None where the record has no estimate (ideal sensors)."""
    if "meas_beta" not in traj or len(traj) == 0:
        return None
    e = traj["meas_beta"] - traj["beta"]
    return float(np.sqrt(np.mean(e * e)))


def fault_free(traj: Trajectory) -> np.ndarray:
    """The samples where every actuator is nominal (sigma 1, no offset)."""
    from mmftc.params import ACTUATORS
    if not all(f"sigma_{a}" in traj for a in ACTUATORS):
        return traj["true_mode"] == NORMAL_MODE
    sig = traj.matrix([f"sigma_{a}" for a in ACTUATORS])
    dl = traj.matrix([f"du_{a}" for a in ACTUATORS])
    return np.all((sig == 1.0) & (dl == 0.0), axis=1)


def false_detection_share(traj: Trajectory) -> float | None:
    """Share of the fault-free samples where the most likely mode (argmax lambda) is not the
    normal one; None without a recognizer or without a fault-free sample."""
    rec = recognised_mode(traj)
    if rec is None:
        return None
    ff = fault_free(traj)
    if not ff.any():
        return None
    return float(np.mean(rec[ff] != NORMAL_MODE))


def production_metrics(traj: Trajectory) -> dict:
    """:data:`PRODUCTION_KEYS` of one run."""
    return {"sideslip_estimate_error_rms": sideslip_estimate_error_rms(traj),
            "false_detection_share": false_detection_share(traj)}


def sensor_rejections(traj: Trajectory) -> int:
    """Readings the state estimator did not use over the run (0 without production sensors)."""
    return int(np.nansum(traj["se_rejected"])) if "se_rejected" in traj else 0


def qp_fallbacks(traj: Trajectory) -> int:
    """Steps where a QP failed or was infeasible and the clipped LQR law was used."""
    if "ctrl_status" not in traj:
        return 0
    return int(np.sum(traj["ctrl_status"] == Status.FALLBACK))


def invalid_inputs(traj: Trajectory) -> int:
    """Steps where the observation was not valid (the controller held its last command) or the
    command was not finite (the loop held the last one)."""
    bad = np.zeros(len(traj), dtype=bool)
    if "ctrl_status" in traj:
        bad |= traj["ctrl_status"] == Status.INVALID_INPUT
    if "cmd_invalid" in traj:
        bad |= traj["cmd_invalid"] != 0
    return int(bad.sum())


SUPERVISOR_COLUMN = "supervisor_active"
"""The record column (a controller's ``info`` entry, 0/1 per sample) that says the supervisor
replaced the controller's command at that sample."""


def supervisor_interventions(traj: Trajectory) -> int:
    """Samples where the supervisor intervened (``SUPERVISOR_COLUMN`` finite and nonzero); 0 where the
    record has no such column (a controller without a supervisor)."""
    if SUPERVISOR_COLUMN not in traj or len(traj) == 0:
        return 0
    v = np.asarray(traj[SUPERVISOR_COLUMN], dtype=float)
    return int(np.sum(np.isfinite(v) & (v != 0.0)))


def in_stable_range(traj: Trajectory, metrics: dict | None = None) -> bool | None:
    """Stricter than ``stable``: no divergence, max |beta| within the vehicle's sideslip limit
    (the record's ``sideslip_limit``) and no |kappa| ever beyond its stable range.
    ``metrics``: this run's ``compute_metrics``, if already computed."""
    m = compute_metrics(traj) if metrics is None else metrics
    if m["stable"] is None:   # an empty record: no verdict
        return None
    if not m["stable"]:
        return False
    if m["sideslip_max"] is None:   # no samples: nothing went out of range
        return True
    return bool(m["sideslip_max"] <= float(traj.meta.get("sideslip_limit", StabilityLimits.sideslip))
                and m["slip_ratio_violation_s"] == 0.0)


STEADY_WINDOW_S = 1.0
"""The steady yaw-rate error is measured over the last this many seconds of a run."""
STEADY_MIN_YAW_RATE = 0.01
"""Below this mean reference yaw rate (rad/s) over that window there is no turn to measure it on."""


def steady_yaw_rate_error(traj: Trajectory, window: float = STEADY_WINDOW_S) -> float | None:
    """The steady yaw-rate error relative to the reference: |mean(gamma - gamma_r)| / |mean(gamma_r)|
    over the last ``window`` seconds (a steady turn's offset: what a controller without integral
    action leaves when its model is not the car).  None where the run is shorter than the window, it
    diverged, or the reference is below ``STEADY_MIN_YAW_RATE`` there."""
    n = len(traj)
    if n == 0 or traj.meta.get("diverged"):
        return None
    t = traj["t"]
    if t[-1] - t[0] < window:
        return None
    sel = t >= t[-1] - window + 1e-9
    ref = float(np.mean(traj["gamma_r"][sel]))
    if abs(ref) < STEADY_MIN_YAW_RATE:
        return None
    return abs(float(np.mean(traj["gamma"][sel])) - ref) / abs(ref)


def torque_step_max(traj: Trajectory) -> float | None:
    """The largest change between two consecutive samples of any commanded wheel torque over the
    whole run, N·m (None with fewer than two samples)."""
    if len(traj) < 2 or not all(f"u_T_{w}" in traj for w in WHEELS):
        return None
    T = traj.matrix([f"u_T_{w}" for w in WHEELS])
    return float(np.abs(np.diff(T, axis=0)).max())


def run_metrics(traj: Trajectory) -> dict:
    """The contract metrics of one run and ``qp_fallbacks``, ``invalid_inputs``, ``in_stable_range``,
    ``supervisor_interventions``, ``yaw_rate_steady_error``, ``torque_step_max`` and
    ``false_detection_share`` (under every sensor set; None for a controller without a recognizer)
    (what ``mmftc run`` writes to metrics.json and a campaign to its rows)."""
    m = compute_metrics(traj)
    out = {**m, "qp_fallbacks": qp_fallbacks(traj), "invalid_inputs": invalid_inputs(traj),
           "in_stable_range": in_stable_range(traj, m), "supervisor_interventions": supervisor_interventions(traj),
           "yaw_rate_steady_error": steady_yaw_rate_error(traj), "torque_step_max": torque_step_max(traj),
           "false_detection_share": false_detection_share(traj)}
    if "se_rejected" in traj:      # production sensors
        out.update(production_metrics(traj))
        out["sensor_rejections"] = sensor_rejections(traj)
    return out


IDENTIFY_WITHIN_S = 0.5
"""A fault counts as identified when the estimate names it within this time of its onset."""
IDENTIFY_HOLD = 3
"""... and keeps naming it for this many samples (a one-sample coincidence is not an identification)."""
EXCITATION_SCALES = tuple(3.0 * s for s in (math.radians(0.1), math.radians(0.1), 10.0, 10.0, 10.0, 10.0))
"""Per actuator, what a fault must change in the delivered value to be clearly visible: three
times the estimator's noise scales (0.1 deg for the steers, 10 N·m for the motors)."""


def fault_identification(traj: Trajectory) -> dict:
    """Whether the controller's fault estimate (record columns est_kind_*) named the run's fault.

    The onset is the first sample where the true fault (sigma_*, du_*) is not nominal; the fault
    is identified when, within ``IDENTIFY_WITHIN_S`` of it, the estimated kind of every actuator is
    the true one (:func:`mmftc.faults.kind_matches`: normal where healthy, the fault's kind on
    the faulty ones) for ``IDENTIFY_HOLD`` samples running; the delay is from the onset to the
    first of them.  ``fault_excited``: over the same window the fault changed what every faulty
    actuator delivered by more than three noise scales on average (a loss of effectiveness of a
    command near zero, say, is not: nothing can see it), and for an actuator stuck at a value the
    command moved by more than that scale (a stuck actuator whose command stays put cannot be told
    from an offset).  All None where the run has no fault or
    the controller makes no estimate."""
    from mmftc.faults import fault_kinds, kind_matches
    from mmftc.params import ACTUATORS

    out: dict = {"fault_identified": None, "fault_identification_delay_s": None, "fault_excited": None}
    n = len(traj)
    if n == 0 or not all(f"sigma_{a}" in traj for a in ACTUATORS):
        return out
    sig = traj.matrix([f"sigma_{a}" for a in ACTUATORS])
    dl = traj.matrix([f"du_{a}" for a in ACTUATORS])
    faulty = np.flatnonzero(np.any((sig != 1.0) | (dl != 0.0), axis=1))
    if faulty.size == 0:
        return out
    k0 = int(faulty[0])
    Ts = float(traj.meta.get("Ts", 0.05))
    k1 = min(n, k0 + int(round(IDENTIFY_WITHIN_S / Ts)) + 1)
    u = traj.matrix([f"u_{a}" for a in ACTUATORS])
    true0 = fault_kinds(sig[k0], dl[k0])
    bad = [i for i, kd in enumerate(true0) if kd != 0]
    scale = np.asarray(EXCITATION_SCALES)
    seen = np.abs((sig[k0:k1] - 1.0) * u[k0:k1] + dl[k0:k1])     # what the fault changed
    moved = u[k0:k1].std(axis=0)                                  # what the command did
    out["fault_excited"] = bool(all(seen[:, i].mean() > scale[i] and (true0[i] != 3 or moved[i] > scale[i])
                                    for i in bad))
    if not all(f"est_kind_{a}" in traj for a in ACTUATORS):
        return out
    est = traj.matrix([f"est_kind_{a}" for a in ACTUATORS]).astype(int)
    run = 0
    for k in range(k0, n):
        tk = fault_kinds(sig[k], dl[k])
        ok = all(kind_matches(tk[i], float(sig[k, i]), float(dl[k, i]), int(est[k, i])) for i in range(6))
        run = run + 1 if ok else 0
        if run >= IDENTIFY_HOLD:
            first = k - IDENTIFY_HOLD + 1
            delay = (first - k0) * Ts
            out["fault_identification_delay_s"] = float(delay)
            out["fault_identified"] = bool(first < k1)
            return out
    out["fault_identified"] = False
    return out


def switching_jumps(traj: Trajectory, window_s: float = 1.0) -> dict:
    """Smoothness at the mode switches: the largest change between consecutive samples of any
    commanded wheel torque (N·m) and of any commanded steer angle (rad) within ``window_s``
    after each true-mode switch.  None if the run has no switch."""
    true = traj["true_mode"]
    t = traj["t"]
    switches = [t[i] for i in range(1, len(true)) if true[i] != true[i - 1]]
    if not switches:
        return {"torque_jump_at_switch_max": None, "steer_jump_at_switch_max": None}
    T = traj.matrix([f"u_T_{w}" for w in WHEELS])
    D = traj.matrix(["u_delta_f", "u_delta_r"])
    dT = np.abs(np.diff(T, axis=0)).max(axis=1)
    dD = np.abs(np.diff(D, axis=0)).max(axis=1)
    tt = t[1:]
    sel = np.zeros(len(tt), dtype=bool)
    for ts in switches:
        sel |= (tt >= ts - 1e-9) & (tt < ts + window_s - 1e-9)
    return {"torque_jump_at_switch_max": float(dT[sel].max()), "steer_jump_at_switch_max": float(dD[sel].max())}


def sine_with_dwell_criteria(traj: Trajectory, manoeuvre) -> dict:
    """The FMVSS 126 / UN R140 criteria of a sine-with-dwell run (``manoeuvre`` a
    :class:`~mmftc.sim.manoeuvres.SineWithDwell`), from the record:

    * ``yaw_rate_ratio_1_00``, ``yaw_rate_ratio_1_75``: the yaw rate 1.00 s and 1.75 s after the
      completion of steer over the first local peak of yaw rate after the steer changes sign
      (limits 0.35 and 0.20); None when the yaw rate never turns the other way (a vehicle that
      does not respond to the steer, e.g. with a dead front steer: it fails the test);
    * ``lateral_displacement_1_07``: how far the CG has moved sideways, in the direction of the
      first steer, 1.07 s after the beginning of steer (at least 1.83 m for a vehicle of up to
      3500 kg, at amplitudes of 5A and above);
    * ``passes``: the two yaw-rate limits and the displacement limit.
    Values between samples are interpolated linearly; None where the run is too short.
    """
    t = traj["t"]
    g = traj["gamma"]
    cos = manoeuvre.completion
    sign = 1.0 if manoeuvre.angle >= 0 else -1.0
    after = (t >= manoeuvre.reversal - 1e-9) & (t <= cos + 1e-9)
    if not after.any() or t[-1] < cos + 1.75 - 1e-9:
        return {"yaw_rate_peak": None, "yaw_rate_ratio_1_00": None, "yaw_rate_ratio_1_75": None,
                "lateral_displacement_1_07": None, "passes": None}
    second = -sign * g[after]                         # the second lobe turns the other way
    peak = -sign * float(second.max())
    if float(second.max()) <= 1e-9:   # no second lobe (e.g. a dead steer): the ratios are undefined
        r100 = r175 = None
    else:
        r100 = float(np.interp(cos + 1.00, t, g)) / peak
        r175 = float(np.interp(cos + 1.75, t, g)) / peak
    # sideways displacement in the initial heading frame, in the direction of the first steer
    psi0 = float(np.interp(manoeuvre.start, t, traj["psi"]))
    X0, Y0 = float(np.interp(manoeuvre.start, t, traj["X"])), float(np.interp(manoeuvre.start, t, traj["Y"]))
    tl = manoeuvre.start + 1.07
    dX, dY = float(np.interp(tl, t, traj["X"])) - X0, float(np.interp(tl, t, traj["Y"])) - Y0
    lateral = sign * (-np.sin(psi0) * dX + np.cos(psi0) * dY)
    return {"yaw_rate_peak": peak, "yaw_rate_ratio_1_00": r100, "yaw_rate_ratio_1_75": r175,
            "lateral_displacement_1_07": float(lateral),
            "passes": bool(r100 is not None and r175 is not None and r100 <= 0.35 and r175 <= 0.20
                           and lateral >= 1.83)}
