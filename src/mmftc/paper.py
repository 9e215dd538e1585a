"""The paper's Section 4 reproduced: Tests 1 and 2 with every controller, side by side.

``run_paper(out)`` runs the shipped scenarios ``test1`` and ``test2`` (their files say how
the lost Table 5 is read) with each controller and writes

    out/summary.json                 the contract metrics (DESIGN.md section 4), exactly those keys
    out/extra.json                   switching smoothness and the metrics from the first switch on
    out/report.md                    the tables, the paper's numbers beside ours, the figures
    out/trajectories/TEST_CTRL.csv   one trajectory per run
    out/figures/TEST_CTRL.png        figures like the paper's Figs. 7-10
"""

from __future__ import annotations

import dataclasses

from collections.abc import Callable, Sequence
from pathlib import Path

from mmftc.atomic import StagedFolder
from mmftc.sim.build import controller_for
from mmftc.errors import UserInputError
from mmftc.report.figures import plot_paper
from mmftc.sim.loop import simulate
from mmftc.sim.metrics import METRIC_KEYS, compute_metrics, production_metrics, qp_fallbacks, switching_jumps
from mmftc.params import MAX_DELAY_STEPS
from mmftc.sim.scenario import MAX_STEPS, load_scenario, with_delay, with_sensors
from mmftc.sim.trajectory import atomic_write_json, atomic_write_text

TESTS = ("test1", "test2")
CONTROLLERS = ("mmftcs", "mpc", "hard-switch", "oracle", "fault-oracle", "passive", "mmftcs-typical", "mmftcs-fuzzy",
               "mmftcs-fuzzy-tracking")

# What the paper reports (Section 4.2, 4.3), for the report's side-by-side columns.
PAPER_REPORTS = {
    "test1": {"mmftcs": {"yaw_rate_error_max": "< 0.002", "alpha_f_error_max": "< 0.005"},
              "mpc": {"yaw_rate_error_max": "about 0.05", "alpha_f_error_max": "about 0.015"}},
    "test2": {"mmftcs": {"yaw_rate_error_max": "< 0.001", "alpha_f_error_max": "< 0.002"},
              "mpc": {"yaw_rate_error_max": "not given", "alpha_f_error_max": "about 0.015"}},
}


def run_paper(out, controllers: Sequence[str] = CONTROLLERS, tests: Sequence[str] = TESTS,
              steps: int | None = None, figures: bool = True,
              progress: Callable[[str, int, int], None] | None = None,
              params: dict[str, dict] | None = None, force: bool = False,
              staged: StagedFolder | None = None, sensors: str = "ideal", delay_steps: int = 0) -> dict:
    """Run and write everything; ``steps`` shortens every test (for quick checks); ``params``:
    controller parameters by controller name (``make_controller``'s); ``sensors``: ``"ideal"``
    (the paper's exact state) or ``"production"`` (docs/sensors.md: the controllers read the state
    estimate; summary.json gets ``sideslip_estimate_error_rms`` and ``false_detection_share`` too);
    ``delay_steps``: every command reaches the actuators that many control periods late
    (``[actuators] delay_steps``), and every controller that can compensates it.

    The results are written into a temporary folder beside ``out`` and moved into place at the
    end (``atomic.StagedFolder``): a used ``out`` is replaced whole with ``force`` and refused
    otherwise, and an interrupted run leaves the old complete results or nothing new."""
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int)
                              or not 1 <= steps <= MAX_STEPS):
        raise UserInputError(f"steps = {steps!r} is not allowed: must be an integer in [1, {MAX_STEPS}]")
    if sensors not in ("ideal", "production"):
        raise UserInputError(f"sensors = {sensors!r} is not allowed: must be 'ideal' or 'production'")
    if (isinstance(delay_steps, bool) or not isinstance(delay_steps, int)
            or not 0 <= delay_steps <= MAX_DELAY_STEPS):
        raise UserInputError(f"delay_steps = {delay_steps!r} is not allowed: must be an integer in "
                             f"0..{MAX_DELAY_STEPS} (control periods)")
    staged = StagedFolder(out, force) if staged is None else staged
    with staged as tmp:
        return _run_paper(Path(tmp), controllers, tests, steps, figures, progress, params or {}, sensors,
                          delay_steps)


def _run_paper(out: Path, controllers, tests, steps, figures, progress, params, sensors="ideal",
               delay_steps: int = 0) -> dict:
    summary: dict = {"tests": {}}
    extra: dict = {"tests": {}}
    total = len(tests) * len(controllers)
    n = 0
    for test in tests:
        sc = with_sensors(load_scenario(test), sensors)
        if delay_steps:
            sc = with_delay(sc, delay_steps)
        if steps is not None:
            sc = dataclasses.replace(sc, spec=sc.spec.model_copy(update={"steps": min(steps, sc.n_steps)}))
        summary["tests"][test] = {}
        extra["tests"][test] = {}
        first_switch = sc.faults.modes.switch_times[0] if sc.faults.modes else 0.0
        for name in controllers:
            ctrl = controller_for(name, sc, **params.get(name, {}))
            cb = None
            if progress is not None:
                label = f"{test} {name} ({n + 1}/{total})"
                cb = lambda d, tot, label=label: progress(label, d, tot)  # noqa: E731
            traj = simulate(sc, ctrl, progress=cb)
            traj.to_csv(out / "trajectories" / f"{test}_{name}.csv")
            m = compute_metrics(traj)
            summary["tests"][test][name] = {k: m[k] for k in METRIC_KEYS}
            if sensors == "production":
                summary["tests"][test][name].update(production_metrics(traj))
            after = compute_metrics(traj, t_start=first_switch)
            switches = sc.faults.modes.switch_times if sc.faults.modes else []
            windows = {f"{w:g}": _settled(traj, switches, w) for w in SETTLE_WINDOWS_S}
            extra["tests"][test][name] = {**switching_jumps(traj),
                                          "from_first_switch": {k: after[k] for k in METRIC_KEYS},
                                          "settled": windows[f"{SETTLE_S:g}"],
                                          "late": _settled(traj, switches, LATE_S),
                                          "settled_by_window_s": windows,
                                          "qp_fallbacks": qp_fallbacks(traj)}
            if figures:
                plot_paper(traj, out / "figures" / f"{test}_{name}.png",
                           title=f"{test}: {name} ({sc.description.split(':')[0]})")
            n += 1
    atomic_write_json(out / "summary.json", summary)
    atomic_write_json(out / "extra.json", extra)
    atomic_write_text(out / "report.md", report_markdown(summary, extra, controllers, tests, figures))
    return summary


SETTLE_S = 0.5
"""``settled``: not within this long after a mode switch (and after the turn-in)."""
LATE_S = 1.0
"""``late``: more than this long after any switch (and after the turn-in)."""
SETTLE_WINDOWS_S = (0.25, 0.4, 0.5, 0.6, 0.75, 1.0)
"""The windows of ``settled_by_window_s`` (docs/paper.md: what "settled" depends on)."""
TURN_IN_END_S = 1.25
PRODUCTION_ROWS = [("sideslip_estimate_error_rms", "sideslip estimate error RMS (rad)"),
                   ("false_detection_share", "false detection share (fault-free samples)")]


def _settled(traj, switches, window: float) -> dict:
    """The yaw-rate and front slip-angle error maxima over :func:`settled_mask`'s samples."""
    m = compute_metrics(traj.where(settled_mask(traj, switches, settle=window)))
    return {k: m[k] for k in ("yaw_rate_error_max", "alpha_f_error_max")}


def settled_mask(traj, switch_times, settle: float = SETTLE_S, turn_in_end: float = TURN_IN_END_S):
    """Samples after the turn-in and not within ``settle`` seconds after a mode switch."""
    import numpy as np
    t = traj["t"]
    m = t >= turn_in_end - 1e-9
    for ts in switch_times:
        m &= ~((t >= ts - 1e-9) & (t < ts + settle - 1e-9))
    return np.asarray(m)


def _fmt(v, digits=4):
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    return f"{v:.{digits}g}"


def report_markdown(summary: dict, extra: dict, controllers, tests, figures: bool = True) -> str:
    rows_spec = [("yaw_rate_error_max", "yaw-rate error max (rad/s)"),
                 ("yaw_rate_error_rms", "yaw-rate error RMS (rad/s)"),
                 ("alpha_f_error_max", "α_f error max (rad)"),
                 ("sideslip_max", "sideslip max (rad)"),
                 ("slip_ratio_max", "slip ratio max"),
                 ("slip_ratio_violation_s", "slip ratio outside stable range (s)"),
                 ("torque_limit_violation_s", "commanded torque over limit (s)"),
                 ("mode_accuracy", "mode accuracy"),
                 ("mode_detection_delay_s", "mode detection delay (s)"),
                 ("stable", "stable"),
                 ("controller_step_us_median", "controller step, median (µs)")]
    lines = ["# The paper's Tests 1 and 2, reproduced", "",
             "Made by `mmftc paper`; every number below is computed from the trajectory files in",
             "`trajectories/`. Test settings: `src/mmftc/scenarios/test1.toml` and `test2.toml` (the",
             "paper's Table 5 was lost; the files say how it is read). Controllers: "
             + ", ".join(f"`{c}`" for c in controllers) + ".", ""]
    for test in tests:
        s, e = summary["tests"][test], extra["tests"][test]
        lines += [f"## {test}", "", "Whole run:", "",
                  "| metric | " + " | ".join(controllers) + " |", "|" + " --- |" * (len(controllers) + 1)]
        for key, label in rows_spec + [r for r in PRODUCTION_ROWS if r[0] in s[controllers[0]]]:
            lines.append(f"| {label} | " + " | ".join(_fmt(s[c][key]) for c in controllers) + " |")
        lines += ["", "From the first fault on (the turn established; what the paper's text describes):", "",
                  "| metric | " + " | ".join(controllers) + " |", "|" + " --- |" * (len(controllers) + 1)]
        for key, label in rows_spec[:3] + rows_spec[7:9]:
            lines.append(f"| {label} | " + " | ".join(_fmt(e[c]["from_first_switch"][key]) for c in controllers) + " |")
        lines.append("| largest torque step within 1 s of a switch (N·m) | "
                     + " | ".join(_fmt(e[c]["torque_jump_at_switch_max"]) for c in controllers) + " |")
        lines.append("| largest steer step within 1 s of a switch (rad) | "
                     + " | ".join(_fmt(e[c]["steer_jump_at_switch_max"]) for c in controllers) + " |")
        lines.append("| QP fallbacks | " + " | ".join(str(e[c]["qp_fallbacks"]) for c in controllers) + " |")
        lines.append(f"| settled yaw-rate error max (rad/s): from {TURN_IN_END_S:g} s, "
                     f"not within {SETTLE_S:g} s of a switch | "
                     + " | ".join(_fmt(e[c]["settled"]["yaw_rate_error_max"]) for c in controllers) + " |")
        lines.append("| settled α_f error max (rad) | "
                     + " | ".join(_fmt(e[c]["settled"]["alpha_f_error_max"]) for c in controllers) + " |")
        lines.append(f"| late yaw-rate error max (rad/s): from {TURN_IN_END_S:g} s, more than {LATE_S:g} s "
                     "after any switch | " + " | ".join(_fmt(e[c]["late"]["yaw_rate_error_max"]) for c in controllers)
                     + " |")
        lines.append("| late α_f error max (rad) | "
                     + " | ".join(_fmt(e[c]["late"]["alpha_f_error_max"]) for c in controllers) + " |")
        paper = PAPER_REPORTS.get(test, {})
        if paper:
            lines += ["", "The paper's own figures beside ours (ours from the first fault on):", "",
                      "| | paper MMFTCS | ours mmftcs | paper MPC | ours mpc |", "| --- | --- | --- | --- | --- |"]
            for key, label in (("yaw_rate_error_max", "yaw-rate error max (rad/s)"),
                               ("alpha_f_error_max", "α_f error max (rad)")):
                ours = {c: _fmt(e[c]["from_first_switch"][key]) if c in e else "–" for c in ("mmftcs", "mpc")}
                lines.append(f"| {label} | {paper['mmftcs'][key]} | {ours['mmftcs']} | "
                             f"{paper['mpc'][key]} | {ours['mpc']} |")
        if figures:
            lines += [""] + [f"![{test} {c}](figures/{test}_{c}.png)" for c in controllers]
        lines.append("")
    return "\n".join(lines) + "\n"
