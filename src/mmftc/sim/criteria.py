"""The criteria of the standard manoeuvres, computed from the trajectory record.

:func:`manoeuvre_criteria` picks the ones that fit the scenario's driver input and
returns a flat dict (the keys are the column names a campaign writes; a value is
None where the run is too short to measure it):

* **ISO 7401 step steer** (``step_*``): steady-state yaw rate and lateral
  acceleration (means over the last ``STEADY_WINDOW`` seconds), yaw-rate gain
  (steady yaw rate over the road-wheel steer), the response times of yaw rate
  and lateral acceleration (from 50 % of the steer input to 90 % of the steady
  value), the yaw-rate peak response time and overshoot ((peak - steady)/steady).
* **FMVSS 126 / UN R140 sine with dwell** (``swd_*``): see
  :func:`mmftc.sim.metrics.sine_with_dwell_criteria`.
* **A path-following manoeuvre** (``path_*``): the largest and RMS distance of
  the CG from the path, the largest |a_y|; on the **ISO 3888-2** track
  (``dlc_*``) whether the run got through the last cones, how far the body's
  corners went beyond the cone lines (the body a rectangle of the vehicle's
  width and length, placed by the CG position and the heading, checked every
  0.1 m of travel between samples), and ``dlc_passes`` when nothing touched a
  cone; on a **circle** (``circle_*``, ISO 4138 constant radius) the steady
  radius, speed, lateral acceleration, yaw rate, sideslip and driver's steer,
  means over the last ``STEADY_WINDOW`` seconds.
"""

from __future__ import annotations

import math

import numpy as np

from mmftc.sim import manoeuvres
from mmftc.sim.trajectory import Trajectory

STEADY_WINDOW = 1.0
"""Seconds at the end of a run over which steady-state values are averaged."""

STEP_KEYS = ("step_yaw_rate_steady", "step_yaw_rate_gain", "step_yaw_rate_response_time",
             "step_yaw_rate_peak_response_time", "step_yaw_rate_overshoot",
             "step_lateral_acceleration_steady", "step_lateral_acceleration_response_time")
SWD_KEYS = ("swd_yaw_rate_ratio_1_00", "swd_yaw_rate_ratio_1_75", "swd_lateral_displacement_1_07",
            "swd_passes")
PATH_KEYS = ("path_error_max", "path_error_rms", "path_lateral_acceleration_max")
DLC_KEYS = ("dlc_completed", "dlc_cone_violation_m", "dlc_passes")
CIRCLE_KEYS = ("circle_radius", "circle_speed", "circle_lateral_acceleration", "circle_yaw_rate",
               "circle_sideslip", "circle_steer")
CRITERIA_KEYS = STEP_KEYS + SWD_KEYS + PATH_KEYS + DLC_KEYS + CIRCLE_KEYS


def _crossing_time(t, y, level, t_from):
    """First time from ``t_from`` at which y reaches ``level`` (linear between samples), or None."""
    sel = np.nonzero(t >= t_from - 1e-12)[0]
    for a, b in zip(sel[:-1], sel[1:]):
        if (y[a] - level) * (y[b] - level) <= 0 and y[b] != y[a]:
            return float(t[a] + (level - y[a]) / (y[b] - y[a]) * (t[b] - t[a]))
    return None


def step_criteria(traj: Trajectory, step: manoeuvres.Step) -> dict:
    """ISO 7401 step-steer response values (see the module docstring)."""
    out = dict.fromkeys(STEP_KEYS)
    t = traj["t"]
    t50 = step.start + 0.5 * step.rise_time
    if len(t) < 3 or t[-1] < step.start + step.rise_time + 2 * STEADY_WINDOW or step.angle == 0:
        return out
    tail = t >= t[-1] - STEADY_WINDOW + 1e-9
    sign = 1.0 if step.angle > 0 else -1.0
    g, ay = traj["gamma"], traj["ay"]
    g_ss, ay_ss = float(np.mean(g[tail])), float(np.mean(ay[tail]))
    out["step_yaw_rate_steady"] = g_ss
    out["step_yaw_rate_gain"] = g_ss / step.angle
    out["step_lateral_acceleration_steady"] = ay_ss
    if g_ss * sign > 0:
        tg = _crossing_time(t, g, 0.9 * g_ss, t50)
        out["step_yaw_rate_response_time"] = None if tg is None else tg - t50
        after = t >= t50
        i = int(np.argmax(sign * g[after]))
        out["step_yaw_rate_peak_response_time"] = float(t[after][i] - t50)
        out["step_yaw_rate_overshoot"] = float((sign * g[after][i] - sign * g_ss) / (sign * g_ss))
    if ay_ss * sign > 0:
        ta = _crossing_time(t, ay, 0.9 * ay_ss, t50)
        out["step_lateral_acceleration_response_time"] = None if ta is None else ta - t50
    return out


def _body_corners(X, Y, psi, body):
    """The four corners of the body rectangle, each an (x, y) array over the samples."""
    fwd, back, half = body.lf + body.overhang_front, body.lr + body.overhang_rear, body.width / 2
    c, s = np.cos(psi), np.sin(psi)
    return [(X + a * c - b * s, Y + a * s + b * c) for a in (fwd, -back) for b in (half, -half)]


def lane_change_criteria(traj: Trajectory, path, body) -> dict:
    """ISO 3888-2 cone check (see the module docstring)."""
    X, Y, psi = traj["X"], traj["Y"], traj["psi"]
    last = path.gates[-1]
    completed = bool(X[-1] >= last.x1)
    # resample every 0.1 m of travel so that the check does not depend on Ts
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(X), np.diff(Y)))])
    if s[-1] > 0:
        ss = np.arange(0.0, s[-1], 0.1)
        X, Y, psi = np.interp(ss, s, X), np.interp(ss, s, Y), np.interp(ss, s, np.unwrap(psi))
    corners = _body_corners(X, Y, psi, body)
    worst = 0.0
    for g in path.gates:
        for cx, cy in corners:
            inside = (cx >= g.x0) & (cx <= g.x1)
            if inside.any():
                worst = max(worst, float(np.max(np.maximum(g.y_low - cy[inside], cy[inside] - g.y_high))))
    worst = max(worst, 0.0)
    return {"dlc_completed": completed, "dlc_cone_violation_m": worst,
            "dlc_passes": bool(completed and worst == 0.0)}


def circle_criteria(traj: Trajectory, path) -> dict:
    out = dict.fromkeys(CIRCLE_KEYS)
    t = traj["t"]
    if len(t) < 3 or t[-1] < 3 * STEADY_WINDOW:
        return out
    tail = t >= t[-1] - STEADY_WINDOW + 1e-9
    cx, cy = path.center
    out["circle_radius"] = float(np.mean(np.hypot(traj["X"][tail] - cx, traj["Y"][tail] - cy)))
    out["circle_speed"] = float(np.mean(traj["v"][tail]))
    out["circle_lateral_acceleration"] = float(np.mean(traj["ay"][tail]))
    out["circle_yaw_rate"] = float(np.mean(traj["gamma"][tail]))
    out["circle_sideslip"] = float(np.mean(traj["beta"][tail]))
    out["circle_steer"] = float(np.mean(traj["delta_driver"][tail]))
    return out


def manoeuvre_criteria(traj: Trajectory, scenario) -> dict:
    """All criteria keys (None where they do not apply), filled for the scenario's manoeuvre."""
    from mmftc.sim.metrics import sine_with_dwell_criteria
    from mmftc.sim.paths import PathFollower

    out = dict.fromkeys(CRITERIA_KEYS)
    steer = scenario.steer
    if len(traj) == 0:
        return out
    if isinstance(steer, manoeuvres.Step):
        out.update(step_criteria(traj, steer))
    elif isinstance(steer, manoeuvres.SineWithDwell):
        c = sine_with_dwell_criteria(traj, steer)
        out.update({"swd_yaw_rate_ratio_1_00": c["yaw_rate_ratio_1_00"],
                    "swd_yaw_rate_ratio_1_75": c["yaw_rate_ratio_1_75"],
                    "swd_lateral_displacement_1_07": c["lateral_displacement_1_07"],
                    "swd_passes": c["passes"]})
    elif isinstance(steer, PathFollower):
        err = steer.path.lateral_error(traj["X"], traj["Y"])
        out["path_error_max"] = float(err.max())
        out["path_error_rms"] = float(math.sqrt(np.mean(err ** 2)))
        out["path_lateral_acceleration_max"] = float(np.abs(traj["ay"]).max())
        if steer.path.gates:
            out.update(lane_change_criteria(traj, steer.path, scenario.vehicle.body))
        if steer.path.center is not None:
            out.update(circle_criteria(traj, steer.path))
    return out
