"""Small studies a command can regenerate: the controller set under each typical mode held.

``mode_hold_study``: a steady left turn at 20 m/s (a 1.5 deg road-wheel step at 0.5 s),
one typical mode switched on at ``onset`` and held to the end; every controller named
runs the same scenario; metrics are computed over the samples from the onset on.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from mmftc.control.registry import controller_params, make_controller
from mmftc.faults import MODES
from mmftc.params import STATE_NAMES
from mmftc.recognizer.modeset import feature_controller, features_from
from mmftc.sim.loop import REF_NAMES, simulate
from mmftc.sim.metrics import compute_metrics, qp_fallbacks
from mmftc.sim.scenario import Scenario, parse_scenario


def feature_params(controller: str) -> dict:
    """The settings the fuzzy recognizer's features are read under: the controller without its
    offset-free disturbance estimate where it has one (the paper's LQR-MPC, with no integral action:
    an estimate would learn a held fault as a disturbance and take away the tracking errors the
    features are)."""
    return {"offset_free": False} if any(p.name == "offset_free" for p in controller_params(controller)) else {}


def trajectory_features(traj):
    """The fuzzy recognizer's three features ([dbeta, dalpha_f, kappa_fl]) of every recorded sample."""
    return features_from(traj.matrix(STATE_NAMES), traj.matrix(REF_NAMES))


def mode_hold_scenario(mode: int, speed: float = 20.0, steer_deg: float = 1.5, onset: float = 2.0,
                       duration: float = 6.0, surface: str = "dry") -> Scenario:
    modes = [{"start": 0.0, "mode": 8}]
    if mode != 8:
        modes.append({"start": onset, "mode": mode})
    return parse_scenario({
        "name": f"mode-{mode}-held",
        "description": f"left turn at {speed:g} m/s, {steer_deg:g} deg step at 0.5 s, mode {mode} from {onset:g} s",
        "Ts": 0.05, "duration": duration,
        "vehicle": {"surface": surface},
        "speed": {"initial": speed, "target": speed},
        "steer": {"kind": "step", "angle_deg": steer_deg, "start": 0.5},
        "modes": modes,
    })


def mode_hold_study(controllers: Sequence[str], modes: Sequence[int] = MODES,
                    progress: Callable[[int, int], None] | None = None, **scenario_kw) -> list[dict]:
    onset = scenario_kw.get("onset", 2.0)
    rows = []
    total = len(controllers) * len(modes)
    done = 0
    for mode in modes:
        sc = mode_hold_scenario(mode, **scenario_kw)
        for name in controllers:
            traj = simulate(sc, make_controller(name, sc.design_vehicle, sc.Ts))
            m = compute_metrics(traj, t_start=onset)
            rows.append({"mode": mode, "controller": name, **m,
                         "qp_fallbacks": qp_fallbacks(traj),
                         "max_abs_torque_cmd": float(max(abs(traj[f"u_T_{w}"]).max()
                                                         for w in ("fl", "fr", "rl", "rr"))),
                         "slack_max": float(traj["slack"].max()) if "slack" in traj else 0.0})
            done += 1
            if progress:
                progress(done, total)
    return rows


def mode_hold_markdown(rows: list[dict], controllers: Sequence[str]) -> str:
    by = {(r["mode"], r["controller"]): r for r in rows}
    modes = sorted({r["mode"] for r in rows})
    head = ("| mode | " + " | ".join(f"yaw-rate err max {c}" for c in controllers) + " | "
            + " | ".join(f"yaw-rate err rms {c}" for c in controllers) + " | stable |")
    sep = "|" + " --- |" * (1 + 2 * len(controllers) + 1)
    lines = [head, sep]
    for m in modes:
        mx = " | ".join(f"{by[(m, c)]['yaw_rate_error_max']:.4f}" for c in controllers)
        rm = " | ".join(f"{by[(m, c)]['yaw_rate_error_rms']:.4f}" for c in controllers)
        st = "all" if all(by[(m, c)]["stable"] for c in controllers) else ", ".join(
            c for c in controllers if not by[(m, c)]["stable"]) + " diverged"
        lines.append(f"| {m} | {mx} | {rm} | {st} |")
    return "\n".join(lines) + "\n"


def recognition_study(recognizer, controller: str = "mpc", modes: Sequence[int] = MODES,
                      settle: float = 0.5, progress: Callable[[int, int], None] | None = None,
                      **scenario_kw) -> dict:
    """Each mode held after a switch, run with ``controller``; the recognizer reads every sample
    (it does not steer).  Returns the confusion matrix (true mode x argmax lambda) over the
    samples from ``onset + settle`` on, and the share right per mode.

    A recognizer of the tracking errors (``weights(features)``) reads them from the trajectory;
    one of the actuator residuals (``reads_deliverable``) needs the observer, and reads along in
    closed loop with the oracle (``controller = "oracle"``, ``RecognisingOracle``)."""
    import numpy as np

    from mmftc.control.mmftcs import RecognisingOracle
    from mmftc.sim.metrics import LAMBDA_COLUMNS

    residual = getattr(recognizer, "reads_deliverable", False)
    if residual:
        feature_controller("residual", controller)

    onset = scenario_kw.get("onset", 2.0)
    at = {m: i for i, m in enumerate(MODES)}          # row / column of each mode
    conf = np.zeros((len(MODES), len(MODES)), dtype=int)
    for n, mode in enumerate(modes):
        sc = mode_hold_scenario(mode, **scenario_kw)
        if residual:
            traj = simulate(sc, RecognisingOracle(sc.design_vehicle, sc.Ts, recognizer=recognizer,
                                                  **feature_params("oracle")))
            lam = traj.matrix(LAMBDA_COLUMNS)[traj["t"] >= onset + settle - 1e-9]
        else:
            traj = simulate(sc, make_controller(controller, sc.design_vehicle, sc.Ts, **feature_params(controller)))
            lam = recognizer.weights(trajectory_features(traj)[traj["t"] >= onset + settle - 1e-9])
        for g in lam.argmax(axis=1):   # the weights' columns are MODES in order
            conf[at[mode], g] += 1
        if progress:
            progress(n + 1, len(modes))
    rows = conf.sum(axis=1)
    per_mode = {int(m): (float(conf[at[m], at[m]] / rows[at[m]]) if rows[at[m]] else None) for m in modes}
    return {"controller": controller, "settle": settle, "scenario": dict(scenario_kw),
            "confusion": conf.tolist(), "accuracy_per_mode": per_mode,
            "accuracy": float(np.trace(conf) / conf.sum())}


def recognition_markdown(res: dict) -> str:
    conf = res["confusion"]
    lines = ["| true \\ recognised | " + " | ".join(str(m) for m in MODES) + " | share right |",
             "|" + " --- |" * (len(MODES) + 2)]
    for m, counts in zip(MODES, conf):
        acc = res["accuracy_per_mode"].get(m)
        lines.append(f"| {m} | " + " | ".join(str(v) for v in counts) + f" | {'' if acc is None else f'{acc:.2f}'} |")
    lines.append(f"\nOverall: {res['accuracy']:.3f} of the samples.")
    return "\n".join(lines) + "\n"
