"""A campaign's summary: per controller the share of stable runs and metric percentiles, and plots.

Written from the rows alone (``DIR/runs/*.json`` or ``results.parquet``):

* ``summary.json`` -- ``{"campaign", "runs", "failed", "controllers": {name: {"runs",
  "failed", "stable_share", "in_stable_range_share", "less_stable_than_mpc",
  "supervisor_intervention_share", "dlc_pass_share", "swd_pass_share",
  <metric>: {"p50", "p90", "p99", "max"}}}, "by_family": ...}``, shares and percentiles over
  the runs that finished (failed runs have no metrics; a diverged run counts as not stable and
  its metrics up to the divergence are included).  ``stable`` is the contract's (no
  divergence: |beta| < 30 deg, |gamma| < 3 rad/s, finite state); ``in_stable_range`` is
  stricter: stable, |beta| within the vehicle's sideslip limit (5 deg) and no |kappa| ever
  beyond its stable range (0.1); the pass shares count the runs of that manoeuvre;
  ``less_stable_than_mpc`` counts the runs out of the stable range whose ``mpc`` twin (the same
  scenario and fault with controller ``mpc``) stays in it (0 for ``mpc``, null without ``mpc``);
  ``supervisor_intervention_share`` is the share of runs with ``supervisor_interventions`` > 0
  (a row without that column, from a campaign before it, counts as 0);
* ``summary.md`` -- the same as tables;
* ``summary.html`` and the paired figures -- ``mmftc.campaign.report``;
* ``figures/yaw_rate_error.png`` -- the distribution of the largest yaw-rate error per
  controller, and ``figures/in_stable_range.png`` -- the
  share of runs in the stable range per family and controller, with the runs less stable
  than mpc's twin.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from mmftc.sim.trajectory import atomic_write_json, atomic_write_text

PERCENTILE_METRICS = ("yaw_rate_error_max", "yaw_rate_error_rms", "alpha_f_error_max", "sideslip_max",
                      "slip_ratio_max", "slip_ratio_violation_s", "controller_step_us_median", "fault_cost_rms",
                      "fault_identification_delay_s", "yaw_rate_steady_error", "supervisor_interventions",
                      "torque_step_max")
CAR_KEYS = ("family", "scenario", "vehicle", "layout", "controller_vehicle")
"""A campaign with the car axes (``vehicle``, ``layout``, ``controller_vehicle``) is also summarised
per these (``by_car``)."""
PERCENTILES = (50, 90, 99)


def _values(rows, key):
    v = [r.get(key) for r in rows if r.get("status") == "ok"]
    return np.array([x for x in v if isinstance(x, (int, float)) and not isinstance(x, bool)
                     and math.isfinite(x)], dtype=float)


def _share(rows, key):
    v = [bool(r[key]) for r in rows if r.get("status") == "ok" and r.get(key) is not None]
    return (sum(v) / len(v)) if v else None


def _intervened(r: dict) -> bool:
    """The supervisor intervened at least once in this run (a missing or null count is 0)."""
    v = r.get("supervisor_interventions")
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def supervisor_intervention_share(rows) -> float | None:
    """Share of the finished runs where the supervisor intervened (None without a finished run)."""
    ok = [r for r in rows if r.get("status") == "ok"]
    return sum(_intervened(r) for r in ok) / len(ok) if ok else None


def _stats(rows) -> dict:
    ok = [r for r in rows if r.get("status") == "ok"]
    out = {"runs": len(rows), "failed": len(rows) - len(ok), "stable_share": _share(rows, "stable"),
           "in_stable_range_share": _share(rows, "in_stable_range"),
           "supervisor_intervention_share": supervisor_intervention_share(rows),
           "dlc_pass_share": _share(rows, "dlc_passes"), "swd_pass_share": _share(rows, "swd_passes")}
    for m in PERCENTILE_METRICS:
        out[m] = _pcts(_values(rows, m))
    out["fault_identified_share"] = _share(rows, "fault_identified")
    out["fault_identified_share_excited_single"] = _share(
        [r for r in rows if r.get("fault_excited") and _single(r)], "fault_identified")
    return out


def _single(r: dict) -> bool:
    """A run whose fault is on one actuator."""
    a = r.get("fault_actuators")
    return isinstance(a, str) and "+" not in a and a not in ("steer", "motors", "all")


def _family_stats(rows) -> dict:
    st = _stats(rows)
    return {"runs": st["runs"], "stable_share": st["stable_share"],
            "fault_cost_rms_p50": (st["fault_cost_rms"] or {}).get("p50"),
            "fault_identified_share": st["fault_identified_share"],
            "in_stable_range_share": st["in_stable_range_share"],
            "supervisor_intervention_share": st["supervisor_intervention_share"],
            "dlc_pass_share": st["dlc_pass_share"],
            "swd_pass_share": st["swd_pass_share"],
            "yaw_rate_error_max_p50": (st["yaw_rate_error_max"] or {}).get("p50"),
            "yaw_rate_error_max_p90": (st["yaw_rate_error_max"] or {}).get("p90")}


TWIN_KEYS = ("family", "scenario", "speed", "mu", "seed", "controller")
"""What a run shares with its fault-free twin (the same manoeuvre, speed, friction, seed, controller)."""
MPC_COST_FLOOR = 1e-3
"""fault_cost_ratio_vs_mpc counts the scenarios where mpc's own fault cost exceeds this (rad/s)."""


def _twin_key(r: dict) -> tuple:
    """The scenario without its faults and the controller (with its parameters); rows written
    before ``scenario_key`` existed fall back to TWIN_KEYS."""
    if r.get("scenario_key"):
        return (r["scenario_key"], r.get("controller"), r.get("controller_params"))
    return tuple(r.get(k) for k in TWIN_KEYS)


def with_fault_costs(rows: list[dict]) -> list[dict]:
    """Each row with ``fault_cost_rms``: its yaw-rate RMS above its fault-free twin's (the run of
    the same scenario less its faults, with the same controller, ``fault_kind = "none"``, which the
    campaign adds itself, in whichever family it was made); None for the fault-free runs themselves and where the twin
    has not run or failed.  New dicts; the rows given are not changed."""
    free = {_twin_key(r): r.get("yaw_rate_error_rms") for r in rows
            if r.get("fault_kind") == "none" and r.get("status") == "ok"}
    out = []
    for r in rows:
        cost = None
        if r.get("fault_kind") != "none" and r.get("status") == "ok":
            base = free.get(_twin_key(r))
            own = r.get("yaw_rate_error_rms")
            if base is not None and own is not None:
                cost = float(own) - float(base)
        out.append({**r, "fault_cost_rms": cost})
    return out


def paired_costs(rows: list[dict], reference: str = "mpc") -> dict[str, list[tuple[dict, float]]]:
    """Per controller, each of its faulty runs with a fault cost, paired with ``reference``'s fault
    cost on the same scenario and fault (the family and :func:`_pair_key`): (row, reference cost);
    runs without such a twin are left out."""
    ref = {}
    for r in rows:
        if r.get("controller") == reference and r.get("fault_cost_rms") is not None:
            ref[(r.get("family"),) + _pair_key(r)] = r["fault_cost_rms"]
    out: dict[str, list] = defaultdict(list)
    for r in rows:
        c = r.get("fault_cost_rms")
        if c is None:
            continue
        m = ref.get((r.get("family"),) + _pair_key(r))
        if m is not None:
            out[r["controller"]].append((r, m))
    return dict(out)


def paired_metric(rows: list[dict], metric: str, reference: str) -> dict[str, list[tuple[float, float]]]:
    """Per controller, each of its finished faulty runs' ``metric`` with ``reference``'s on the same
    scenario and fault (the family and :func:`_pair_key`): (its value, the reference's); runs
    without the metric or such a twin are left out."""
    def ok(r):
        v = r.get(metric)
        return (r.get("status") == "ok" and r.get("fault_kind") not in ("none", None)
                and isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v))
    ref = {(r.get("family"),) + _pair_key(r): float(r[metric]) for r in rows
           if r.get("controller") == reference and ok(r)}
    out: dict[str, list] = defaultdict(list)
    for r in rows:
        if ok(r):
            m = ref.get((r.get("family"),) + _pair_key(r))
            if m is not None:
                out[r["controller"]].append((float(r[metric]), m))
    return dict(out)


EVIDENCE_KEYS = ("peak_ratio_vs_mpc", "torque_step_ratio_vs_fault_oracle", "yaw_rms_beats_mpc_share",
                 "false_detection_share")
"""The summary's keys of how a controller acts on evidence (DESIGN.md §4):

* ``peak_ratio_vs_mpc`` {p50, p95, max}: on faulty runs, the whole-run yaw-rate error maximum over
  ``mpc``'s twin's;
* ``torque_step_ratio_vs_fault_oracle`` {p50, p90}: the largest step of a commanded wheel torque
  (``torque_step_max``) over ``fault-oracle``'s twin's (twins whose step is below 1 N·m left out);
* ``yaw_rms_beats_mpc_share``: the share of faulty runs whose yaw-rate RMS is below ``mpc``'s twin's;
* ``false_detection_share`` {p50, max}: over the fault-free runs, the share of their samples where
  the most likely mode is a fault (controllers with a recognizer).

Each is null where the campaign has no run to compare (no ``mpc`` or ``fault-oracle``, rows from
before the metric existed)."""
TORQUE_STEP_FLOOR = 1.0
"""N·m: a fault-oracle twin whose largest torque step is below this is left out of the ratio."""


def evidence_stats(rows: list[dict]) -> dict[str, dict]:
    """Per controller, :data:`EVIDENCE_KEYS` over ``rows``."""
    peak = paired_metric(rows, "yaw_rate_error_max", "mpc")
    rms = paired_metric(rows, "yaw_rate_error_rms", "mpc")
    step = paired_metric(rows, "torque_step_max", "fault-oracle")
    out = {}
    for c in dict.fromkeys(r["controller"] for r in rows):
        pk = np.array([a / b for a, b in peak.get(c, []) if b > 0.0])
        st = np.array([a / b for a, b in step.get(c, []) if b >= TORQUE_STEP_FLOOR])
        rm = rms.get(c, [])
        fd = _values([r for r in rows if r["controller"] == c and r.get("fault_kind") == "none"],
                     "false_detection_share")
        out[c] = {"peak_ratio_vs_mpc": _pcts(pk, (50, 95)),
                  "torque_step_ratio_vs_fault_oracle": _pcts(st, (50, 90), top=False),
                  "yaw_rms_beats_mpc_share": (sum(a < b for a, b in rm) / len(rm)) if rm else None,
                  "false_detection_share": ({"p50": float(np.percentile(fd, 50)), "max": float(fd.max())}
                                            if fd.size else None)}
    return out


def fault_cost_ratios(rows: list[dict], reference: str = "mpc") -> dict[str, np.ndarray]:
    """Per controller, its fault cost over ``reference``'s on the same scenario (paired by
    everything but the controller: the family and :func:`_pair_key`, so that runs that differ
    only in an axis such as ``delay_steps`` are not mixed), where the reference's cost exceeds
    MPC_COST_FLOOR."""
    return {c: np.array([r["fault_cost_rms"] / m for r, m in v if m > MPC_COST_FLOOR])
            for c, v in paired_costs(rows, reference).items()}


def _pair_key(r: dict) -> tuple:
    """What a run shares with the other controllers' runs of the same scenario and fault: the
    scenario without its faults (``scenario_key``, which holds the car axes too) and the fault
    columns; rows written before ``scenario_key`` existed fall back to the axis columns."""
    fault = (r.get("fault_kind"), str(r.get("fault_actuators")), r.get("fault_magnitude"), r.get("fault_onset"),
             r.get("mode"))
    if r.get("scenario_key"):
        return (r["scenario_key"],) + fault
    return tuple(r.get(k) for k in ("family", "scenario", "speed", "mu", "seed")) + fault


def _flag(v) -> bool | None:
    """A row's boolean (Python, numpy or 0/1), None where missing or NaN."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return None
    return bool(v)


def mpc_in_range(rows: list[dict], reference: str = "mpc") -> dict[tuple, bool] | None:
    """Per pair key, whether ``reference``'s finished run stayed in the stable range; None when
    the campaign has no run of ``reference``."""
    ref = [r for r in rows if r.get("controller") == reference]
    if not ref:
        return None
    return {_pair_key(r): flag for r in ref
            if r.get("status") == "ok" and (flag := _flag(r.get("in_stable_range"))) is not None}


def less_stable_than_mpc_runs(rows: list[dict], reference: str = "mpc",
                              twins: dict[tuple, bool] | None = None) -> list[dict] | None:
    """The finished runs, of any controller but ``reference``, that left the stable range where
    ``reference``'s twin (the same scenario and fault) stayed in it; None when the campaign has no
    run of ``reference``.  ``twins``: :func:`mpc_in_range` of the whole campaign, when ``rows``
    are a part of it."""
    twins = mpc_in_range(rows, reference) if twins is None else twins
    if twins is None:
        return None
    return [r for r in rows if r.get("controller") != reference and r.get("status") == "ok"
            and _flag(r.get("in_stable_range")) is False and twins.get(_pair_key(r)) is True]


def less_stable_counts(rows: list[dict], twins: dict[tuple, bool] | None,
                        controllers, reference: str = "mpc") -> Mapping[str, int | None]:
    """Per controller, how many of ``rows`` are less stable than ``reference``'s twin."""
    if twins is None:
        return {c: None for c in controllers}
    counts = {c: 0 for c in controllers}
    runs = less_stable_than_mpc_runs(rows, reference, twins)
    assert runs is not None         # None only where twins is
    for r in runs:
        counts[r["controller"]] = counts.get(r["controller"], 0) + 1
    return counts


def _pcts(v: np.ndarray, ps=PERCENTILES, top=True) -> dict | None:
    if not v.size:
        return None
    d = {f"p{p}": float(np.percentile(v, p)) for p in ps}
    return d | {"max": float(v.max())} if top else d


def summarise(rows: list[dict], name: str = "") -> dict:
    by_c: dict[str, list] = defaultdict(list)
    by_fc: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        by_c[r["controller"]].append(r)
        by_fc[r.get("family", "")][r["controller"]].append(r)
    ratios = fault_cost_ratios(rows)
    twins = mpc_in_range(rows)
    controllers = {c: _stats(rs) for c, rs in by_c.items()}
    less = less_stable_counts(rows, twins, controllers)
    evidence = evidence_stats(rows)
    for c, st in controllers.items():
        st["fault_cost_ratio_vs_mpc"] = _pcts(ratios.get(c, np.zeros(0)), (50, 90), top=False)
        st["less_stable_than_mpc"] = less[c]
        st.update(evidence[c])
    by_family = {}
    for f, d in by_fc.items():
        frows = [r for rs in d.values() for r in rs]
        fr = fault_cost_ratios(frows)
        fless = less_stable_counts(frows, twins, d)
        fev = evidence_stats(frows)
        by_family[f] = {c: _family_stats(rs) | {"fault_cost_ratio_vs_mpc": _pcts(fr.get(c, np.zeros(0)), (50, 90),
                                                                                  top=False),
                                                "less_stable_than_mpc": fless[c]} | fev[c]
                        for c, rs in d.items()}
    out = {
        "campaign": name,
        "runs": len(rows),
        "failed": sum(r.get("status") != "ok" for r in rows),
        "run_seconds_total": float(sum(r.get("wall_s") or 0.0 for r in rows)),
        "controllers": controllers,
        "by_family": by_family,
    }
    if any("vehicle" in r for r in rows):
        out["by_car"] = by_car(rows)
    return out


def by_car(rows: list[dict]) -> dict:
    """Per family, scenario, vehicle, layout and controller vehicle (``CAR_KEYS``, joined by ' / '),
    per controller: runs, stable share, the yaw-rate error RMS and the steady yaw-rate error (p50 and
    max over the group's runs), and the mode accuracy (p50)."""
    groups: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        groups[" / ".join(str(r.get(k)) for k in CAR_KEYS)][r["controller"]].append(r)
    out: dict[str, dict] = {}
    for key, d in groups.items():
        out[key] = {}
        for c, rs in d.items():
            st = {"runs": len(rs), "stable_share": _share(rs, "stable")}
            for m in ("yaw_rate_error_rms", "yaw_rate_steady_error", "mode_accuracy"):
                v = _values(rs, m)
                st[m] = {"p50": float(np.percentile(v, 50)), "max": float(v.max())} if v.size else None
            out[key][c] = st
    return out


def _fmt(x, spec=".4g"):
    return "-" if x is None else format(x, spec)


def summary_markdown(s: dict, wall: dict | None = None) -> str:
    lines = [f"# Campaign {s['campaign']}", "",
             f"{s['runs']} runs, {s['failed']} failed; {s.get('run_seconds_total', 0):.0f} s of run time "
             "in all (the sum over runs of each run's wall time)." + (
                 f" {wall['ran']} run this time in {wall['wall_s']:.0f} s on {wall['workers']} "
                 f"worker(s) ({wall['skipped']} already done)." if wall else ""), "",
             "| controller | runs | failed | stable share | in stable range "
             "| yaw-rate error max p50 / p90 / p99 / max (rad/s) "
             "| yaw-rate error RMS p50 / p90 | alpha_f error max p50 / p90 (rad) | slip ratio max p90 |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c, st in s["controllers"].items():
        y, yr, af, k = (st[m] or {} for m in ("yaw_rate_error_max", "yaw_rate_error_rms",
                                              "alpha_f_error_max", "slip_ratio_max"))
        lines.append(f"| {c} | {st['runs']} | {st['failed']} | {_fmt(st['stable_share'], '.3f')} | "
                     f"{_fmt(st['in_stable_range_share'], '.3f')} | "
                     f"{_fmt(y.get('p50'))} / {_fmt(y.get('p90'))} / {_fmt(y.get('p99'))} / {_fmt(y.get('max'))} | "
                     f"{_fmt(yr.get('p50'))} / {_fmt(yr.get('p90'))} | {_fmt(af.get('p50'))} / {_fmt(af.get('p90'))} | "
                     f"{_fmt(k.get('p90'))} |")
    lines += ["", "Fault costs (yaw-rate RMS above the same controller's fault-free run of the same scenario, "
              "rad/s), the cost over the single MPC's on the same scenario (where the MPC's exceeds "
              f"{MPC_COST_FLOOR:g} rad/s), and the share of runs whose fault the estimate named within "
              "0.5 s (all runs with an estimate; single-actuator runs whose fault was clearly excited):", "",
              "| controller | fault cost p50 / p90 / p99 / max | cost over mpc's p50 / p90 | identified | "
              "identified, excited single | identification delay p50 / p90 (s) |",
              "| --- | --- | --- | --- | --- | --- |"]
    for c, st in s["controllers"].items():
        fc, rt, dl = (st.get(m) or {} for m in ("fault_cost_rms", "fault_cost_ratio_vs_mpc",
                                                "fault_identification_delay_s"))
        lines.append(f"| {c} | {_fmt(fc.get('p50'))} / {_fmt(fc.get('p90'))} / {_fmt(fc.get('p99'))} / "
                     f"{_fmt(fc.get('max'))} | {_fmt(rt.get('p50'))} / {_fmt(rt.get('p90'))} | "
                     f"{_fmt(st.get('fault_identified_share'), '.3f')} | "
                     f"{_fmt(st.get('fault_identified_share_excited_single'), '.3f')} | "
                     f"{_fmt(dl.get('p50'))} / {_fmt(dl.get('p90'))} |")
    lines += ["", "By family (the pass shares count the runs of that manoeuvre):", "",
              "| family | controller | runs | stable share | in stable range | ISO 3888-2 pass | sine-with-dwell pass "
              "| yaw-rate error max p50 / p90 | fault cost p50 | cost over mpc's p50 / p90 | identified |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for f, d in s["by_family"].items():
        for c, st in d.items():
            lines.append(f"| {f} | {c} | {st['runs']} | {_fmt(st['stable_share'], '.3f')} | "
                         f"{_fmt(st['in_stable_range_share'], '.3f')} | {_fmt(st['dlc_pass_share'], '.3f')} | "
                         f"{_fmt(st['swd_pass_share'], '.3f')} | "
                         f"{_fmt(st['yaw_rate_error_max_p50'])} / {_fmt(st['yaw_rate_error_max_p90'])} | "
                         f"{_fmt(st.get('fault_cost_rms_p50'))} | "
                         f"{_fmt((st.get('fault_cost_ratio_vs_mpc') or {}).get('p50'))} / "
                         f"{_fmt((st.get('fault_cost_ratio_vs_mpc') or {}).get('p90'))} | "
                         f"{_fmt(st.get('fault_identified_share'), '.3f')} |")
    lines += ["", "Safety: in stable range share, less stable than mpc, supervisor interventions (the runs out of "
              "the stable range whose mpc twin, the same scenario and fault, stays in it; the share of runs "
              "where the supervisor replaced the controller's command at least once):", "",
              "| family | controller | runs | in stable range | less stable than mpc | supervisor intervened |",
              "| --- | --- | --- | --- | --- | --- |"]
    blocks = [("all", s["controllers"])] + list(s["by_family"].items())
    for f, d in blocks:
        for c, st in d.items():
            less = st.get("less_stable_than_mpc")
            lines.append(f"| {f} | {c} | {st['runs']} | {_fmt(st.get('in_stable_range_share'), '.3f')} | "
                         f"{'-' if less is None else less} | "
                         f"{_fmt(st.get('supervisor_intervention_share'), '.3f')} |")
    lines += ["", "Evidence (faulty runs against their mpc and fault-oracle twins; false detections over the "
              "fault-free runs; docs/campaigns.md):", "",
              "| family | controller | peak over mpc's p50 / p95 / max | torque step over fault-oracle's p50 / p90 "
              "| yaw RMS below mpc's | false detection share p50 / max |",
              "| --- | --- | --- | --- | --- | --- |"]
    for f, d in blocks:
        for c, st in d.items():
            pk, ts, fd = (st.get(k) or {} for k in ("peak_ratio_vs_mpc", "torque_step_ratio_vs_fault_oracle",
                                                     "false_detection_share"))
            lines.append(f"| {f} | {c} | {_fmt(pk.get('p50'))} / {_fmt(pk.get('p95'))} / {_fmt(pk.get('max'))} | "
                         f"{_fmt(ts.get('p50'))} / {_fmt(ts.get('p90'))} | "
                         f"{_fmt(st.get('yaw_rms_beats_mpc_share'), '.3f')} | "
                         f"{_fmt(fd.get('p50'), '.3f')} / {_fmt(fd.get('max'), '.3f')} |")
    if s.get("by_car"):
        lines += ["", "By car (" + " / ".join(CAR_KEYS) + "; p50 over the group's runs):", "",
                  "| " + " / ".join(CAR_KEYS) + " | controller | runs | stable share | yaw-rate error RMS (rad/s) "
                  "| steady yaw-rate error (of the reference) | mode accuracy |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for key, d in s["by_car"].items():
            for c, st in d.items():
                p = {m: (st.get(m) or {}).get("p50") for m in ("yaw_rate_error_rms", "yaw_rate_steady_error",
                                                                "mode_accuracy")}
                lines.append(f"| {key} | {c} | {st['runs']} | {_fmt(st['stable_share'], '.3f')} | "
                             f"{_fmt(p['yaw_rate_error_rms'])} | {_fmt(p['yaw_rate_steady_error'], '.3%')} | "
                             f"{_fmt(p['mode_accuracy'], '.3f')} |")
    lines += ["", "The whole report, with the paired figures and the worst runs: [summary.html](summary.html).",
              "", "![yaw-rate error](figures/yaw_rate_error.png)", "",
              "![stable share against fault magnitude](figures/stable_vs_magnitude.png)", "",
              "![in stable range share per family](figures/in_stable_range.png)", ""]
    return "\n".join(lines)


def plot_summary(rows: list[dict], folder: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    written = []

    fig, ax = plt.subplots(figsize=(7, 4))
    data = [np.maximum(_values([r for r in rows if r["controller"] == c], "yaw_rate_error_max"), 1e-6)
            for c in controllers]
    keep = [i for i, d in enumerate(data) if d.size]
    if keep:
        ax.boxplot([data[i] for i in keep], whis=(1, 99), showfliers=True)
        ax.set_xticks(range(1, len(keep) + 1), [controllers[i] for i in keep])
    ax.set_yscale("log")
    ax.set_ylabel("largest |γ − γ_r| of a run (rad/s)")
    ax.set_title(f"Yaw-rate error over {len(rows)} runs (whiskers 1–99 %)")
    ax.grid(True, which="both", alpha=0.3)
    p = folder / "yaw_rate_error.png"
    save_figure(fig, p)
    written.append(p)

    p = folder / "in_stable_range.png"
    plot_in_stable_range(rows, p, controllers)
    written.append(p)
    return written


def plot_in_stable_range(rows: list[dict], path: Path, controllers: list[str] | None = None) -> None:
    """Bars of the share of runs in the stable range per family and controller; above each bar of
    a controller with runs less stable than mpc's twin, their number."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    controllers = controllers or list(dict.fromkeys(r["controller"] for r in rows))
    families = list(dict.fromkeys(r.get("family", "") for r in rows))
    twins = mpc_in_range(rows)
    width = 0.8 / max(1, len(controllers))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.5 * len(families) * len(controllers) + 2.0), 4.2))
    x = np.arange(len(families))
    for ci, c in enumerate(controllers):
        shares, less = [], []
        for f in families:
            rs = [r for r in rows if r.get("family", "") == f and r["controller"] == c]
            sh = _share(rs, "in_stable_range")
            shares.append(np.nan if sh is None else sh)
            less.append(less_stable_counts(rs, twins, [c])[c])
        xs = x + (ci - (len(controllers) - 1) / 2) * width
        ax.bar(xs, shares, width, label=c, color=f"C{ci}")
        for xi, sh, n in zip(xs, shares, less):
            if n and np.isfinite(sh):
                ax.annotate(f"{n}", (xi, sh), xytext=(0, 2), textcoords="offset points", ha="center",
                            va="bottom", fontsize=7, color="black")
    ax.set_xticks(x, families, rotation=20 if len(families) > 3 else 0, ha="right" if len(families) > 3 else "center")
    ax.set_ylim(0, 1.08)
    ax.set_ylabel("share of runs in the stable range")
    ax.set_title("In the stable range per family (numbers: runs out of it whose mpc twin stays in)", fontsize=9)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    save_figure(fig, path)


def save_figure(fig, path: Path) -> None:
    import os

    import matplotlib.pyplot as plt
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.png")
    fig.tight_layout()
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def write_summary(rows: list[dict], out: Path, name: str, wall: dict | None = None,
                  figures: bool = True) -> tuple[dict, list[Path]]:
    """Write summary.json, summary.md and the summary's figures; returns the summary and the paths
    (``mmftc.campaign.report.write_outputs`` adds the report: what ``mmftc campaign`` writes)."""
    s = summarise(rows, name)
    if wall:
        s["last_session"] = wall
    atomic_write_json(out / "summary.json", s)
    atomic_write_text(out / "summary.md", summary_markdown(s, wall))
    written = [out / "summary.json", out / "summary.md"]
    if figures and rows:
        written += plot_summary(rows, out / "figures")
    return s, written
