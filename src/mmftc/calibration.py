"""The offline calibration of the typical operating mode set (Section 3.1.1, Steps 1-3), on this vehicle.

Step 1: the eight typical modes (Table 2, ``mmftc.faults.TYPICAL_MODES``).
Step 2: each mode is simulated on a calibration manoeuvre -- a left turn, the
mode switched on after the turn is established and held -- and the three features
of a feature set are measured after a settling time:

* ``residual`` (the default; the recognizer of ``mmftcs-fuzzy``): the fault-type
  coordinates of the actuator residuals (``recognizer/features.py``)

      c_steer,   c_sum = c_steer + c_motor,   c_motor

  with the calibration controller ``oracle`` -- each mode's own LQR-MPC with the observer,
  read by the features every sample (``control.mmftcs.RecognisingOracle``): the residuals as
  the recognizer sees them once the fault is compensated;
* ``tracking`` (``mmftcs-fuzzy-tracking``): the paper's tracking errors

      dbeta    = |beta - beta_r|,   dalpha_f = |alpha_f - alpha_fr|,   kappa_fl

  with the calibration controller ``mpc`` (the vehicle's own controller without fault
  tolerance, so the features show what each fault does).

Step 3: their intervals per mode (our Table 3), then the membership functions
and the rule table derived from them:

* each feature's levels (the first: S M B; the second: VS S M B VB; the third: M B) group
  the modes by their interval centres: of all contiguous partitions of the sorted
  centres, the combination that leaves the most modes alone in a cell of the
  3 x 5 x 2 rule table, and among those the least within-group spread (on a log
  scale for the two non-negative errors, whose values span decades); a level's
  membership is 1 over
  its modes' intervals and ramps linearly across the gap (or the overlap) to the
  next level's, so the levels are a partition of unity (trapmf);
* rule (i, j, k) gives output theta_t the level VS ... SB that says how well the
  combination matches mode t: per feature, the coverage of level l by mode t's
  interval (the largest membership of l over the interval), decaying by 0.3 per
  level away from the levels the mode covers (``decay``); the minimum over the three
  features, mapped onto the eight output levels.

The result is a JSON file (numbers rounded to 6 significant digits, so it is
the same file on every machine) and the MATLAB .fis of the recognizer.

It simulates the closed loop, so it sits at the top of the package, beside the studies;
the recognizer reads its output through :mod:`mmftc.recognizer.modeset` and imports
nothing of this module.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mmftc.atomic import atomic_write_text
from mmftc.control.mmftcs import RecognisingOracle
from mmftc.control.registry import make_controller
from mmftc.faults import MODES
from mmftc.recognizer.features import ResidualFeatureConfig, ResidualFeatures
from mmftc.recognizer.fuzzy import Variable
from mmftc.recognizer.modeset import (FEATURE_CONTROLLERS, FEATURE_SETS, FORMAT_VERSION, OUTPUT_LEVELS,
                                      feature_controller, levels, modeset_fis, modeset_json, sig6, variable)
from mmftc.recognizer.recognizer import Recognition, uniform_weights
from mmftc.sim.loop import simulate
from mmftc.studies import feature_params, mode_hold_scenario, trajectory_features

DECAY = {"residual": 0.0, "tracking": 0.3}
"""Default rule decay per level away from the levels a mode covers, per feature set.  The residual
coordinates' levels ramp into each other over the whole gap between two readings (their intervals
are nearly points), so their rules need not reach into the neighbouring levels: a rule says SB
for the modes whose cell it is and VS for all others."""
CONTROLLERS = FEATURE_CONTROLLERS
"""The calibration controller of each feature set (``recognizer.modeset.FEATURE_CONTROLLERS``)."""


@dataclass(frozen=True)
class Calibration:
    controller: str | None = None
    """The calibration controller (None: ``CONTROLLERS[features]``; the residual features need
    ``oracle``, whose observer reads the residuals)."""
    speed: float = 20.0
    steer_deg: float = 1.5
    onset: float = 2.0
    duration: float = 6.0
    settle: float = 0.5
    surface: str = "dry"
    features: str = "residual"
    """The feature set: ``residual`` or ``tracking`` (``recognizer.modeset.FEATURE_SETS``)."""
    decay: float | None = None
    """The rules' decay per level away from the levels a mode covers, in [0, 1) (None:
    ``DECAY[features]``)."""
    residual: ResidualFeatureConfig = field(default_factory=ResidualFeatureConfig)
    """The residual features' settings the intervals are measured with."""

    def __post_init__(self) -> None:
        if self.features not in FEATURE_SETS:
            raise ValueError(f"Calibration.features = {self.features!r} is not allowed: must be one of "
                             f"{', '.join(FEATURE_SETS)}")
        object.__setattr__(self, "controller",
                           feature_controller(self.features, self.controller, "Calibration.controller"))
        decay = self.decay
        if decay is None:
            decay = DECAY[self.features]
            object.__setattr__(self, "decay", decay)
        if not (0.0 <= decay < 1.0):
            raise ValueError(f"Calibration.decay = {decay!r} is not allowed: must be in [0, 1)")

    def record(self) -> dict:
        """The settings as the mode set file keeps them."""
        out = {k: getattr(self, k) for k in ("controller", "speed", "steer_deg", "onset", "duration", "settle",
                                             "surface", "features", "decay")}
        if self.features == "residual":
            out["residual"] = dict(self.residual.__dict__)
        return out


class _FeatureReader:
    """A recognizer that only reads the residual features (lambda uniform): the calibration's
    probe, recorded as the columns ``x_<feature>``."""

    name = "residual-features"
    reads_deliverable = True

    def __init__(self, config: ResidualFeatureConfig):
        self.features = ResidualFeatures(config)

    def initial_state(self):
        return self.features.initial_state()

    def recognize(self, state, obs, residual):
        f, state = self.features.update(state, residual.delta_raw, residual.u_cmd)
        return Recognition(lambdas=uniform_weights(), features=f,
                           info={f"x_{n}": float(v) for n, v in zip(self.features.names, f)}), state


def calibration_run(cal: Calibration, mode: int):
    """One mode held on the calibration manoeuvre: the trajectory and its features (n, 3)."""
    sc = mode_hold_scenario(mode, speed=cal.speed, steer_deg=cal.steer_deg, onset=cal.onset,
                            duration=cal.duration, surface=cal.surface)
    if cal.features == "residual":
        traj = simulate(sc, RecognisingOracle(sc.vehicle, sc.Ts, recognizer=_FeatureReader(cal.residual),
                                              **feature_params("oracle")))
        return traj, traj.matrix([f"x_{n}" for n in FEATURE_SETS["residual"]])
    assert cal.controller is not None           # __post_init__ fills it in
    traj = simulate(sc, make_controller(cal.controller, sc.vehicle, sc.Ts, **feature_params(cal.controller)))
    return traj, trajectory_features(traj)


def measure_intervals(cal: Calibration, progress=None) -> dict[int, dict[str, list[float]]]:
    out = {}
    names = FEATURE_SETS[cal.features]
    for n, mode in enumerate(MODES):
        traj, f = calibration_run(cal, mode)
        f = f[traj["t"] >= cal.onset + cal.settle - 1e-9]
        out[mode] = {name: [sig6(f[:, i].min()), sig6(f[:, i].max())] for i, name in enumerate(names)}
        if progress:
            progress(n + 1, len(MODES))
    return out


def _spread(key_sorted: np.ndarray, cuts: tuple[int, ...]) -> float:
    bounds = (0,) + cuts + (len(key_sorted),)
    return float(sum(((key_sorted[a:b] - key_sorted[a:b].mean()) ** 2).sum()
                     for a, b in zip(bounds, bounds[1:])))


def choose_groups(intervals: dict[int, dict[str, list[float]]],
                  feature_set: str = "tracking") -> dict[str, list[list[int]]]:
    """The levels' mode groups, one contiguous partition per feature of the modes sorted by their
    interval centres.  Two modes are told apart by a feature when a cut between them falls in a
    gap between the intervals on either side (a clean cut).  Chosen: the partitions that tell the
    most modes apart from all others, then the most clean cuts, then the least within-group
    spread (on a log scale for the non-negative errors)."""
    feats, lvls = FEATURE_SETS[feature_set], levels(feature_set)
    keys, orders, options, clean = {}, {}, {}, {}
    for feat in feats:
        lo = np.array([intervals[m][feat][0] for m in MODES])
        hi = np.array([intervals[m][feat][1] for m in MODES])
        centre = 0.5 * (lo + hi)
        key = np.log10(centre + 1e-6 * hi.max()) if lo.min() >= 0 else centre
        order = np.argsort(key, kind="stable")
        keys[feat], orders[feat] = key[order], order
        los, his = lo[order], hi[order]
        clean[feat] = {c: bool(his[:c].max() < los[c:].min()) for c in range(1, len(MODES))}
        options[feat] = list(itertools.combinations(range(1, len(MODES)), len(lvls[feat]) - 1))
    n = len(MODES)
    best, best_score = None, None
    for combo in itertools.product(*(options[f] for f in feats)):
        apart = np.zeros((n, n), dtype=bool)
        n_clean = 0
        for feat, cuts in zip(feats, combo):
            pos = np.empty(n, dtype=int)
            pos[orders[feat]] = np.arange(n)           # sorted position of each mode
            good = [c for c in cuts if clean[feat][c]]
            n_clean += len(good)
            for c in good:
                left = pos < c
                apart |= left[:, None] != left[None, :]
        alone = int(np.all(apart | np.eye(n, dtype=bool), axis=1).sum())
        spread = sum(_spread(keys[f], c) for f, c in zip(feats, combo))
        score = (alone, n_clean, -spread)
        if best_score is None or score > best_score:
            best, best_score = combo, score
    assert best is not None                     # the product of the options is never empty
    out = {}
    for feat, cuts in zip(feats, best):
        bounds = (0,) + cuts + (len(MODES),)
        out[feat] = [[int(MODES[orders[feat][i]]) for i in range(a, b)] for a, b in zip(bounds, bounds[1:])]
    return out


def derive_membership(intervals: dict[int, dict[str, list[float]]], feature_set: str = "tracking"):
    """Levels, groups and trapmf parameters per feature (Fig. 5, derived)."""
    membership, groups = {}, {}
    chosen = choose_groups(intervals, feature_set)
    for feat in FEATURE_SETS[feature_set]:
        names = levels(feature_set)[feat]
        lo = np.array([intervals[m][feat][0] for m in MODES])
        hi = np.array([intervals[m][feat][1] for m in MODES])
        g_modes = chosen[feat]
        span = float(hi.max() - min(lo.min(), 0.0))
        u_lo = sig6(min(0.0, float(lo.min()) - 0.1 * span))
        u_hi = sig6(float(hi.max()) + 0.5 * span)
        min_w = 1e-3 * (u_hi - u_lo)
        trans = []
        for g_left, g_right in zip(g_modes, g_modes[1:]):
            right = max(intervals[m][feat][1] for m in g_left)
            left = min(intervals[m][feat][0] for m in g_right)
            t0, t1 = min(right, left), max(right, left)
            if t1 - t0 < min_w:
                mid = 0.5 * (t0 + t1)
                t0, t1 = mid - 0.5 * min_w, mid + 0.5 * min_w
            trans.append((t0, t1))
        for i in range(1, len(trans)):          # keep the transitions ordered
            if trans[i][0] < trans[i - 1][1]:
                mid = 0.5 * (trans[i - 1][1] + trans[i][0])
                trans[i - 1] = (trans[i - 1][0], mid)
                trans[i] = (mid, trans[i][1])
        terms = {}
        for g, name in enumerate(names[:len(g_modes)]):
            a, b = (u_lo, u_lo) if g == 0 else trans[g - 1]
            c, d = (u_hi, u_hi) if g == len(g_modes) - 1 else trans[g]
            terms[name] = ["trapmf", [sig6(a), sig6(b), sig6(c), sig6(d)]]
        membership[feat] = {"range": [u_lo, u_hi], "terms": terms}
        groups[feat] = {name: g for name, g in zip(names, g_modes)}
    return membership, groups


def _coverage(var: Variable, lo: float, hi: float) -> np.ndarray:
    """Largest membership of each level over the interval [lo, hi]."""
    pts = np.unique(np.r_[np.linspace(lo, hi, 201),
                          [p for _, mf in var.terms for p in mf.breakpoints if lo <= p <= hi]])
    return var.memberships(np.clip(pts, *var.range)).max(axis=0)


def derive_rules(intervals, membership, feature_set: str = "tracking", decay: float = DECAY["tracking"]) -> list[list]:
    feats = FEATURE_SETS[feature_set]
    vars_ = {f: variable(f, membership[f]) for f in feats}
    score = {}
    for f in feats:
        n_l = len(vars_[f].terms)
        s = np.zeros((len(MODES), n_l))
        for r, m in enumerate(MODES):
            cov = _coverage(vars_[f], *intervals[m][f])
            for t in range(n_l):
                s[r, t] = max(cov[t2] * decay ** abs(t - t2) for t2 in range(n_l))
        score[f] = s
    rules = []
    for i, j, k in itertools.product(*(range(len(vars_[f].terms)) for f in feats)):
        deg = np.minimum(np.minimum(score[feats[0]][:, i], score[feats[1]][:, j]), score[feats[2]][:, k])
        rules.append([i + 1, j + 1, k + 1, [int(1 + round(7 * float(d))) for d in deg]])
    return rules


def build_modeset(cal: Calibration | None = None, progress=None) -> dict:
    cal = cal or Calibration()
    fs = cal.features
    intervals = measure_intervals(cal, progress)
    membership, groups = derive_membership(intervals, fs)
    assert cal.decay is not None                # __post_init__ fills it in
    rules = derive_rules(intervals, membership, fs, cal.decay)
    return {
        "format": FORMAT_VERSION,
        "feature_set": fs,
        "calibration": cal.record(),
        "features": list(FEATURE_SETS[fs]),
        "intervals": {str(m): v for m, v in intervals.items()},
        "levels": {f: list(v) for f, v in levels(fs).items()},
        "groups": groups,
        "membership": membership,
        "output_levels": list(OUTPUT_LEVELS),
        "rules": rules,
    }


def write_modeset(ms: dict, path) -> tuple[Path, Path]:
    path = Path(path)
    atomic_write_text(path, modeset_json(ms))
    fis_path = path.with_suffix(".fis")
    modeset_fis(ms).save(fis_path)
    return path, fis_path
