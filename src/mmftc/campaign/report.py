"""A campaign's report: figures that keep the pairing of its runs, and one self-contained HTML page.

Everything is drawn from the rows alone (``results.parquet`` or ``runs/*.json``), so that
``mmftc campaign-report DIR`` rebuilds it from a finished or partial campaign folder.  Every
scenario is run by every controller and has a fault-free twin; the fault cost of a run is its
yaw-rate RMS above its twin's (``summary.with_fault_costs``), and a controller's cost is compared
with ``mpc``'s (and ``fault-oracle``'s) on the same scenario and fault (``summary.paired_costs``).

Figures (``DIR/figures/``):

* ``fault_cost_pairs.png`` -- per controller, each faulty scenario's fault cost against the
  reference's on the same scenario, log-log, with the diagonal and the 0.3 line, coloured by
  actuator group, the ratio's p50 and p90 written on it; against ``mpc`` and against
  ``fault-oracle`` where the campaign has them;
* ``fault_cost_ratio_cdf.png`` -- the distribution of those ratios, one curve per controller;
* ``fault_cost_heatmap.png`` (and its numbers, ``fault_cost_heatmap.json``) -- the median ratio
  against ``mpc`` by actuator (or actuator set, or typical mode) and by fault kind and magnitude,
  the magnitude in its group's own unit (σ, degrees of steer, N·m), the run count in each cell;
* ``safety.png`` -- per family and controller the runs out of the stable range by cause: a
  divergence, |κ| beyond its stable range, |β| beyond the sideslip limit (or both), with the
  runs less stable than ``mpc``'s twin;
* ``stable_vs_magnitude.png`` -- the share of runs stable and in the stable range per magnitude,
  one panel per actuator group and fault kind in its own unit, no line across categories.

``summary.html``: the headline table, those figures (and the summary's older three) embedded, the
tables per family and per controller, and each controller's ten worst runs against ``mpc``, each
with the ``mmftc run`` command that reproduces it (its scenario written to ``DIR/worst/``).  A
figure that cannot be drawn is replaced by a sentence saying why; the report never fails a run.
"""

from __future__ import annotations

import base64
import functools
import html
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from mmftc.atomic import atomic_write_json, atomic_write_text
from mmftc.campaign.summary import (MPC_COST_FLOOR, less_stable_counts, mpc_in_range, paired_costs, save_figure,
                                   write_summary)

REPORT_FIGURES = ("fault_cost_pairs.png", "fault_cost_ratio_cdf.png", "fault_cost_heatmap.png", "safety.png",
                  "stable_vs_magnitude.png")
"""The report's own figures (the summary's ``yaw_rate_error.png`` and ``in_stable_range.png`` are
embedded too)."""
REFERENCES = ("mpc", "fault-oracle")
COST_FLOOR = 1e-5
"""Fault costs at or below this (rad/s; a faulty run can track better than its twin) are drawn at it
on the log axes."""
GROUP_COLOURS = {"steer": "C0", "motor": "C1", "steer+motor": "C2", "mode": "C3", "other": "C7"}
WORST_N = 10
@functools.cache
def _sideslip_limit() -> float:
    """The presets' sideslip limit (all share it), for telling |β| from |κ| where a run broke both."""
    from mmftc.params import StabilityLimits
    return float(StabilityLimits().sideslip)


# ---- what a fault is ---------------------------------------------------------------------------
def actuators_of(r: dict) -> list[str]:
    """The actuators a row's fault names (``T_fl+T_rl`` is two; groups as written)."""
    a = r.get("fault_actuators")
    return [] if not a else [x for x in str(a).split("+") if x]


def actuator_group(r: dict) -> str:
    """'steer', 'motor', 'steer+motor', 'mode' (a typical mode of Table 2) or 'other'."""
    if r.get("fault_kind") == "mode":
        return "mode"
    acts = actuators_of(r)
    steer = any(a.startswith("delta") or a == "steer" for a in acts)
    motor = any(a.startswith("T_") or a == "motors" for a in acts)
    if "all" in acts or (steer and motor):
        return "steer+motor"
    return "steer" if steer else "motor" if motor else "other"


def fault_name(r: dict) -> str:
    """The heatmap's row: the actuator or actuator set, or the typical mode."""
    if r.get("fault_kind") == "mode":
        return f"mode {r.get('mode')}"
    return str(r.get("fault_actuators") or r.get("fault_kind"))


def magnitude_label(r: dict) -> tuple[str, float, str]:
    """(unit, value to sort by, label) of a row's fault magnitude in its group's unit: σ for loss
    of effectiveness, degrees for steer offsets and stuck values, N·m for torques; 'held' for a
    stuck-at without a value, 'Table 2' for a typical mode."""
    kind, m = r.get("fault_kind"), r.get("fault_magnitude")
    if kind == "mode":
        return "", 0.0, "Table 2"
    if m is None or (isinstance(m, float) and not math.isfinite(m)):
        return "", -math.inf, "held"
    if kind == "loss_of_effectiveness":
        return "σ", float(m), f"σ {float(m):g}"
    group = actuator_group(r)
    if group == "steer":
        d = math.degrees(float(m))
        return "deg", d, f"{d:+.2g}°" if d else "0°"
    if group == "motor":
        return "N·m", float(m), f"{float(m):+g} N·m" if m else "0 N·m"
    return "SI", float(m), f"{float(m):g} (SI)"


def out_of_range_cause(r: dict) -> str | None:
    """Why a finished run is out of the stable range: 'divergence', 'kappa', 'beta', 'beta+kappa';
    None when it is in it (or unknown)."""
    if r.get("status") != "ok" or r.get("in_stable_range") is None or bool(r.get("in_stable_range")):
        return None
    if not bool(r.get("stable")):
        return "divergence"
    kappa = (r.get("slip_ratio_violation_s") or 0.0) > 0.0
    beta = (r.get("sideslip_max") or 0.0) > _sideslip_limit() + 1e-12
    if kappa and beta:
        return "beta+kappa"
    if kappa:
        return "kappa"
    return "beta"


# ---- the report ----------------------------------------------------------------------------------
def _controllers(rows) -> list[str]:
    return list(dict.fromkeys(r["controller"] for r in rows))


def _pairs(rows, controllers) -> dict[str, dict[str, list]]:
    """Per reference in the campaign, per other controller, the (row, reference cost) pairs."""
    out = {}
    for ref in REFERENCES:
        if ref in controllers:
            out[ref] = {c: v for c, v in paired_costs(rows, ref).items() if c != ref}
    return out


def _ratio(row, ref_cost):
    return row["fault_cost_rms"] / ref_cost if ref_cost > MPC_COST_FLOOR else None


def _figure_error(folder: Path, name: str, why: str) -> str:
    """A figure that cannot be drawn: its file removed (no stale image), the reason returned."""
    p = folder / name
    if p.exists():
        p.unlink()
    return why


def plot_pairs(rows, pairs, path: Path) -> str | None:
    """The paired scatter (module docstring); returns why it was not drawn, or None."""
    panels = [(ref, c, v) for ref, by in pairs.items() for c, v in by.items() if v]
    if not panels:
        return "no faulty scenario was run by mpc (or fault-oracle) and another controller with fault-free twins"
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncol = min(4, len(panels))
    nrow = math.ceil(len(panels) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 3.4 * nrow), squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.axis("off")
    for ax, (ref, c, v) in zip(axes.flat, panels):
        xs = np.array([max(rc, COST_FLOOR) for _, rc in v])
        ys = np.array([max(r["fault_cost_rms"], COST_FLOOR) for r, _ in v])
        groups = [actuator_group(r) for r, _ in v]
        for g in GROUP_COLOURS:
            sel = [i for i, gg in enumerate(groups) if gg == g]
            if sel:
                ax.scatter(xs[sel], ys[sel], s=8, alpha=0.6, color=GROUP_COLOURS[g], label=g, linewidths=0)
        lo = COST_FLOOR
        hi = max(float(xs.max()), float(ys.max()), 10 * lo) * 1.5
        ax.plot([lo, hi], [lo, hi], color="k", lw=0.8, label="equal")
        ax.plot([lo, hi], [0.3 * lo, 0.3 * hi], color="k", lw=0.8, ls="--", label="0.3 of it")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(lo * 0.8, hi)
        ax.set_ylim(lo * 0.8, hi)
        ratios = np.array([x for x in (_ratio(r, rc) for r, rc in v) if x is not None])
        txt = (f"ratio p50 {np.percentile(ratios, 50):.3g}, p90 {np.percentile(ratios, 90):.3g}\n"
               f"({ratios.size} with {ref}'s cost > {MPC_COST_FLOOR:g})" if ratios.size
               else f"no scenario with {ref}'s cost > {MPC_COST_FLOOR:g}")
        ax.text(0.03, 0.97, txt, transform=ax.transAxes, va="top", fontsize=7)
        ax.set_xlabel(f"{ref}'s fault cost (rad/s)", fontsize=8)
        ax.set_ylabel(f"{c}'s fault cost (rad/s)", fontsize=8)
        ax.set_title(f"{c} against {ref}", fontsize=9)
        ax.grid(True, which="both", alpha=0.2)
    axes.flat[0].legend(fontsize=6, loc="lower right")
    fig.suptitle(f"Fault cost per scenario, paired (costs ≤ {COST_FLOOR:g} drawn at {COST_FLOOR:g})", fontsize=9)
    save_figure(fig, path)
    return None


def plot_ratio_cdf(pairs, path: Path, controllers=()) -> str | None:
    """The CDF of the fault-cost ratio against each reference, one curve per controller (each in
    the same colour in every panel: its place in ``controllers``)."""
    refs = [(ref, by) for ref, by in pairs.items()
            if any(_ratio(r, rc) is not None for v in by.values() for r, rc in v)]
    if not refs:
        return f"no scenario where mpc's (or fault-oracle's) fault cost exceeds {MPC_COST_FLOOR:g} rad/s"
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(refs), figsize=(5.2 * len(refs), 3.8), squeeze=False)
    for ax, (ref, by) in zip(axes[0], refs):
        order = list(controllers) + [c for c in by if c not in controllers]
        for c, v in by.items():
            x = np.sort([q for q in (_ratio(r, rc) for r, rc in v) if q is not None])
            if not x.size:
                continue
            ax.step(np.maximum(x, 1e-3), np.arange(1, x.size + 1) / x.size, where="post", label=f"{c} ({x.size})",
                    color=f"C{order.index(c) % 10}")
        for at, ls in ((1.0, "-"), (0.3, "--")):
            ax.axvline(at, color="k", lw=0.8, ls=ls)
        ax.set_xscale("log")
        ax.set_ylim(0, 1.02)
        ax.set_xlabel(f"fault cost over {ref}'s on the same scenario (≤ 1e-3 drawn at 1e-3)", fontsize=8)
        ax.set_ylabel("share of scenarios at or below", fontsize=8)
        ax.set_title(f"against {ref}", fontsize=9)
        ax.grid(True, which="both", alpha=0.2)
        ax.legend(fontsize=7, loc="lower right")
    save_figure(fig, path)
    return None


def heatmap_data(rows, reference: str = "mpc") -> dict:
    """Per controller (other than ``reference``): the heatmap's rows (faults), columns (kind and
    magnitude), the median fault-cost ratio and the run count per cell (None where no run)."""
    out = {}
    for c, v in paired_costs(rows, reference).items():
        if c == reference:
            continue
        cells: dict[tuple, list] = defaultdict(list)
        cols: dict[tuple, tuple] = {}
        names = {}
        for r, rc in v:
            q = _ratio(r, rc)
            if q is None:
                continue
            unit, val, label = magnitude_label(r)
            col = (str(r.get("fault_kind")), label)
            cols[col] = (str(r.get("fault_kind")), unit, val)
            row = fault_name(r)
            names[row] = (actuator_group(r), row)
            cells[(row, col)].append(q)
        if not cells:
            continue
        row_order = sorted(names, key=lambda n: names[n])
        col_order = sorted(cols, key=lambda k: cols[k])
        med = [[float(np.median(cells[(rw, cl)])) if cells.get((rw, cl)) else None for cl in col_order]
               for rw in row_order]
        cnt = [[len(cells.get((rw, cl), [])) for cl in col_order] for rw in row_order]
        out[c] = {"reference": reference, "rows": row_order, "columns": [list(cl) for cl in col_order],
                  "median_ratio": med, "runs": cnt}
    return out


def plot_heatmap(data: dict, path: Path) -> str | None:
    if not data:
        return f"no faulty scenario where mpc's fault cost exceeds {MPC_COST_FLOOR:g} rad/s (the ratios need mpc)"
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    panels = list(data.items())
    heights = [max(2.2, 0.28 * len(d["rows"]) + 1.6) for _, d in panels]
    width = max(6.0, 0.55 * max(len(d["columns"]) for _, d in panels) + 3.0)
    fig, axes = plt.subplots(len(panels), 1, figsize=(width, sum(heights)), squeeze=False,
                             gridspec_kw={"height_ratios": heights})
    norm = LogNorm(vmin=0.03, vmax=30.0)
    for ax, (c, d) in zip(axes[:, 0], panels):
        m = np.array([[np.nan if x is None else x for x in row] for row in d["median_ratio"]], dtype=float)
        im = ax.imshow(np.clip(m, 0.03, 30.0), cmap="RdYlGn_r", norm=norm, aspect="auto")
        for i in range(m.shape[0]):
            for j in range(m.shape[1]):
                n = d["runs"][i][j]
                if n:
                    ax.text(j, i, f"{m[i, j]:.2g}\n{n}", ha="center", va="center", fontsize=5.5)
        ax.set_yticks(range(len(d["rows"])), d["rows"], fontsize=7)
        ax.set_xticks(range(len(d["columns"])), [f"{k.replace('loss_of_effectiveness', 'LoE')}\n{lab}"
                                                 for k, lab in d["columns"]], fontsize=6, rotation=90)
        ax.set_title(f"{c}: median fault cost over {d['reference']}'s (cell: median, runs)", fontsize=9)
        fig.colorbar(im, ax=ax, fraction=0.03, pad=0.01)
    save_figure(fig, path)
    return None


CAUSES = (("divergence", "diverged", "C3"), ("beta+kappa", "|β| and |κ|", "C4"), ("beta", "|β| over its limit", "C1"),
          ("kappa", "|κ| over its range", "C0"))


def plot_safety(rows, path: Path, controllers) -> str | None:
    finished = [r for r in rows if r.get("status") == "ok" and r.get("in_stable_range") is not None]
    if not finished:
        return "no finished run has the in_stable_range metric"
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    families = list(dict.fromkeys(r.get("family", "") for r in rows))
    twins = mpc_in_range(rows)
    labels, stacks, less = [], [], []
    for f in families:
        for c in controllers:
            rs = [r for r in finished if r.get("family", "") == f and r["controller"] == c]
            if not rs:
                continue
            causes = [out_of_range_cause(r) for r in rs]
            labels.append(f"{f}\n{c}")
            stacks.append([sum(x == k for x in causes) / len(rs) for k, _, _ in CAUSES])
            less.append(less_stable_counts(rs, twins, [c])[c])
    fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * len(labels) + 2.5), 4.4))
    x = np.arange(len(labels))
    bottom = np.zeros(len(labels))
    for k, (_key, name, col) in enumerate(CAUSES):
        h = np.array([s[k] for s in stacks])
        ax.bar(x, h, 0.75, bottom=bottom, color=col, label=name)
        bottom += h
    for xi, b, n in zip(x, bottom, less):
        if n:
            ax.annotate(f"{n} < mpc", (xi, b), xytext=(0, 2), textcoords="offset points", ha="center",
                        fontsize=6)
    ax.set_xticks(x, labels, fontsize=6, rotation=90)
    ax.set_ylabel("share of runs out of the stable range")
    ax.set_ylim(0, max(0.05, float(bottom.max()) * 1.25 if bottom.size else 0.05))
    ax.set_title("Runs out of the stable range, by cause (n < mpc: runs whose mpc twin stays in it)", fontsize=9)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    save_figure(fig, path)
    return None


def plot_stable_vs_magnitude(rows, path: Path, controllers) -> str | None:
    sel = [r for r in rows if r.get("status") == "ok" and r.get("fault_kind") not in (None, "none", "mode", "scenario")]
    if not sel:
        return "no single-actuator fault with a magnitude in this campaign"
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(actuator_group(r), r["fault_kind"]) for r in sel})
    ncol = min(3, len(panels))
    nrow = math.ceil(len(panels) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.4 * ncol, 3.2 * nrow), squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.axis("off")
    width = 0.8 / max(1, len(controllers))
    cells: dict[tuple, list] = defaultdict(list)     # (group, kind, controller, label) -> rows
    units: dict[tuple, str] = {}
    labels: dict[tuple, set] = defaultdict(set)
    for r in sel:
        unit, val, lab = magnitude_label(r)
        panel = (actuator_group(r), r["fault_kind"])
        cells[panel + (r["controller"], lab)].append(r)
        labels[panel].add((val, lab))
        if unit:
            units.setdefault(panel, unit)
    for ax, (g, kind) in zip(axes.flat, panels):
        labs = sorted(labels[(g, kind)])
        unit = units.get((g, kind), "")
        for ci, c in enumerate(controllers):
            xs, st, inr = [], [], []
            for j, (_, lab) in enumerate(labs):
                at = cells.get((g, kind, c, lab))
                if at:
                    xs.append(j + (ci - (len(controllers) - 1) / 2) * width)
                    st.append(np.mean([bool(r["stable"]) for r in at]))
                    inr.append(np.mean([bool(r.get("in_stable_range")) for r in at]))
            ax.scatter(xs, inr, marker="s", s=18, color=f"C{ci}", label=f"{c}: in stable range")
            ax.scatter(xs, st, marker="o", s=18, facecolors="none", edgecolors=f"C{ci}", label=f"{c}: stable")
        ax.set_xticks(range(len(labs)), [lab for _, lab in labs], fontsize=6, rotation=45)
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"{g}: {kind.replace('_', ' ')}" + (f" ({unit})" if unit else ""), fontsize=9)
        ax.grid(True, axis="y", alpha=0.3)
    axes.flat[0].set_ylabel("share of runs")
    axes.flat[0].legend(fontsize=6)
    save_figure(fig, path)
    return None


# ---- worst runs and the page -----------------------------------------------------------------------
def worst_runs(pairs: dict, reference: str = "mpc", n: int = WORST_N) -> dict[str, list[dict]]:
    """Per controller, its ``n`` scenarios with the largest fault cost over ``reference``'s."""
    out = {}
    for c, v in pairs.get(reference, {}).items():
        scored = [(q, r, rc) for r, rc in v if (q := _ratio(r, rc)) is not None]
        scored.sort(key=lambda t: (-t[0], str(t[1].get("run_id"))))
        out[c] = [{"row": r, "ratio": q, "reference_cost": rc} for q, r, rc in scored[:n]]
    return out


def scenarios_by_run(out: Path, name: str, wanted: set[str]) -> tuple[dict[str, tuple[dict, dict]], str | None]:
    """The scenario dict and controller parameters of each wanted run id, from the campaign's spec
    (``campaign.json``, or the shipped campaign of that name); and why not, where they cannot be
    rebuilt."""
    from mmftc.campaign.spec import expand, parse_campaign, shipped_campaigns
    from mmftc.errors import UserInputError

    spec, folder, why = None, None, None
    manifest = out / "campaign.json"
    try:
        if manifest.exists():
            m = json.loads(manifest.read_text())
            spec = parse_campaign(m["spec"], str(manifest))
            folder = Path(m.get("spec_folder") or ".")
        elif name in shipped_campaigns():
            from mmftc.campaign.spec import load_campaign_file
            spec, folder = load_campaign_file(shipped_campaigns()[name])
        else:
            return {}, f"no campaign.json in {out} and no shipped campaign named {name!r}"
        found = {r.run_id: (r.scenario, r.controller_params) for r in expand(spec, folder, validate=False)
                 if r.run_id in wanted}
    except (UserInputError, OSError, ValueError, KeyError) as e:
        return {}, f"the campaign's spec could not be expanded again ({e})"
    missing = wanted - set(found)
    if missing:
        why = (f"{len(missing)} of the runs are not in the spec as it is now (it changed since they ran); "
               "their parameters are listed instead")
    return found, why


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img alt="{html.escape(path.stem)}" src="data:image/png;base64,{data}">'


def _fmt(x, spec=".3g") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return format(x, spec)


def _table(head: list[str], rows: list[list[str]]) -> str:
    h = "".join(f"<th>{html.escape(x)}</th>" for x in head)
    body = "".join("<tr>" + "".join(f"<td>{x}</td>" for x in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>"


FIGURE_TEXT = {
    "fault_cost_pairs.png": ("Fault cost, paired", "Each point is one faulty scenario: its fault cost (yaw-rate RMS "
                             "above the same controller's fault-free twin) under the controller named against the "
                             "reference's on the same scenario. Below the diagonal the controller pays less for the "
                             "fault than the reference; below the dashed line, less than 0.3 of it."),
    "fault_cost_ratio_cdf.png": ("The fault-cost ratio", "The share of scenarios at or below each ratio of a "
                                 "controller's fault cost to the reference's (scenarios where the reference's "
                                 "exceeds the floor). A curve to the left is a controller that pays less."),
    "fault_cost_heatmap.png": ("Where each controller wins and loses", "The median ratio of the fault cost to "
                               "mpc's, per fault (actuator, actuator set or typical mode) and per kind and "
                               "magnitude in the group's own unit; green below 1, red above; each cell gives the "
                               "median and the run count (the numbers: fault_cost_heatmap.json)."),
    "safety.png": ("Out of the stable range, and why", "Per family and controller, the share of runs that left "
                   "the stable range: diverged, |β| over the sideslip limit, |κ| beyond its stable range, or both; "
                   "'n &lt; mpc' counts the runs whose mpc twin stayed in."),
    "stable_vs_magnitude.png": ("Stable and in range against the magnitude", "One panel per actuator group and "
                                "fault kind, the magnitude in its own unit: squares the share of runs in the stable "
                                "range, circles the share that did not diverge."),
    "yaw_rate_error.png": ("The largest yaw-rate error", "The distribution over runs of each run's largest "
                           "|γ − γ_r| (it does not pair the runs: the figures above do)."),
    "in_stable_range.png": ("In the stable range per family", "The share of runs in the stable range; the numbers "
                            "count the runs out of it whose mpc twin stays in."),
}


def report_html(s: dict, rows: list[dict], figures: Path, notes: dict[str, str], worst: dict,
                scenarios: dict, scen_why: str | None, worst_dir: str) -> str:
    """The page (module docstring); depends on its arguments only (no time, no path of this machine)."""
    name = s.get("campaign", "")
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>Campaign {html.escape(name)}</title>",
             "<style>body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
             "table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:0.85em}"
             "td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}th{background:#f3f3f3}"
             "td:first-child,th:first-child{text-align:left}img{max-width:100%}code{font-size:0.85em}"
             ".why{color:#a33}</style></head><body>",
             f"<h1>Campaign {html.escape(name)}</h1>",
             f"<p>{s.get('runs', 0)} runs, {s.get('failed', 0)} failed. Every scenario is run by every controller "
             "and has a fault-free twin; a run's <em>fault cost</em> is its yaw-rate RMS above its twin's, and "
             f"the <em>ratio</em> compares it with mpc's on the same scenario (where mpc's exceeds "
             f"{MPC_COST_FLOOR:g} rad/s).</p>", "<h2>Headline</h2>"]
    head = ["controller", "runs", "failed", "stable", "in stable range", "less stable than mpc",
            "cost over mpc's p50", "p90", "yaw-rate error max p50", "p90", "supervisor intervened",
            "peak over mpc's p95", "max", "torque step over fault-oracle's p90", "yaw RMS below mpc's",
            "false detections max"]
    body = []
    for c, st in s.get("controllers", {}).items():
        ratio = st.get("fault_cost_ratio_vs_mpc") or {}
        ym = st.get("yaw_rate_error_max") or {}
        pk = st.get("peak_ratio_vs_mpc") or {}
        less = st.get("less_stable_than_mpc")
        body.append([html.escape(c), str(st.get("runs")), str(st.get("failed")), _fmt(st.get("stable_share")),
                     _fmt(st.get("in_stable_range_share")), "–" if less is None else str(less),
                     _fmt(ratio.get("p50")), _fmt(ratio.get("p90")), _fmt(ym.get("p50")), _fmt(ym.get("p90")),
                     _fmt(st.get("supervisor_intervention_share")), _fmt(pk.get("p95")), _fmt(pk.get("max")),
                     _fmt((st.get("torque_step_ratio_vs_fault_oracle") or {}).get("p90")),
                     _fmt(st.get("yaw_rms_beats_mpc_share")), _fmt((st.get("false_detection_share") or {}).get("max"))])
    parts.append(_table(head, body))
    parts.append("<p>Evidence columns (summary.json, docs/campaigns.md): the whole-run yaw-rate error maximum "
                 "over mpc's twin's on faulty runs; the largest torque step over fault-oracle's twin's; the share "
                 "of faulty runs with a yaw-rate RMS below mpc's twin's; the share of a fault-free run's samples "
                 "read as a fault.</p>")
    parts.append("<h2>Figures</h2>")
    for fname in REPORT_FIGURES + ("yaw_rate_error.png", "in_stable_range.png"):
        title, text = FIGURE_TEXT[fname]
        parts.append(f"<h3>{html.escape(title)}</h3><p>{text}</p>")
        p = figures / fname
        if fname in notes:
            parts.append(f'<p class="why">Not drawn: {html.escape(notes[fname])}.</p>')
        elif p.exists():
            parts.append(_img(p))
        else:
            parts.append('<p class="why">Not drawn: the campaign wrote no such figure.</p>')
    parts.append("<h2>Per family</h2>")
    fam_rows = []
    for f, d in s.get("by_family", {}).items():
        for c, st in d.items():
            ratio = st.get("fault_cost_ratio_vs_mpc") or {}
            less = st.get("less_stable_than_mpc")
            fam_rows.append([html.escape(f), html.escape(c), str(st.get("runs")), _fmt(st.get("stable_share")),
                             _fmt(st.get("in_stable_range_share")), "–" if less is None else str(less),
                             _fmt(ratio.get("p50")), _fmt(ratio.get("p90")), _fmt(st.get("yaw_rate_error_max_p50")),
                             _fmt(st.get("fault_cost_rms_p50"))])
    parts.append(_table(["family", "controller", "runs", "stable", "in stable range", "less stable than mpc",
                         "cost over mpc's p50", "p90", "yaw-rate error max p50", "fault cost p50"], fam_rows))
    parts.append("<h2>Per controller: metric percentiles</h2>")
    metrics = ("yaw_rate_error_rms", "yaw_rate_error_max", "sideslip_max", "slip_ratio_max", "fault_cost_rms",
               "fault_identification_delay_s", "controller_step_us_median")
    ctl_rows = []
    for c, st in s.get("controllers", {}).items():
        for m in metrics:
            v = st.get(m)
            if isinstance(v, dict):
                ctl_rows.append([html.escape(c), m] + [_fmt(v.get(k)) for k in ("p50", "p90", "p99", "max")])
    parts.append(_table(["controller", "metric", "p50", "p90", "p99", "max"], ctl_rows))
    parts.append("<h2>Worst runs against mpc</h2>")
    if not worst:
        parts.append('<p class="why">None listed: the campaign has no mpc runs paired with another controller\'s.</p>')
    else:
        parts.append(f"<p>Each controller's {WORST_N} scenarios with the largest fault cost over mpc's. The "
                     f"command reproduces the run from the campaign folder (its scenario is in "
                     f"<code>{html.escape(worst_dir)}/</code>).</p>")
        if scen_why:
            parts.append(f'<p class="why">{html.escape(scen_why)}.</p>')
        for c, items in worst.items():
            parts.append(f"<h3>{html.escape(c)}</h3>")
            wr = []
            for it in items:
                r = it["row"]
                rid = str(r.get("run_id"))
                what = ", ".join(f"{k} {r.get(k)}" for k in ("family", "scenario", "speed", "mu", "fault_kind",
                                                             "fault_actuators", "fault_magnitude", "fault_onset",
                                                             "mode") if r.get(k) is not None)
                if rid in scenarios:
                    _, cp = scenarios[rid]
                    sets = "".join(f" --set {k}={v}" for k, v in sorted(cp.items()))
                    cmd = (f"<code>mmftc run {worst_dir}/{rid}.toml --controller {html.escape(c)}{html.escape(sets)} "
                           f"--out run-{rid}</code>")
                else:
                    cmd = "–"
                wr.append([html.escape(rid), html.escape(what), _fmt(it["ratio"]), _fmt(r.get("fault_cost_rms")),
                           _fmt(it["reference_cost"]), cmd])
            parts.append(_table(["run", "scenario and fault", "ratio", "its cost", "mpc's cost", "reproduce"], wr))
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_report(rows: list[dict], out: Path, s: dict) -> list[Path]:
    """The report's figures, the heatmap's numbers, the worst runs' scenarios and summary.html
    (from the rows with their fault costs, ``summary.with_fault_costs``, and the summary ``s``)."""
    from mmftc.userfiles import dump_toml

    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    controllers = _controllers(rows)
    pairs = _pairs(rows, controllers)
    notes: dict[str, str] = {}
    written: list[Path] = []
    heat = heatmap_data(rows) if "mpc" in controllers else {}
    jobs = (("fault_cost_pairs.png", lambda p: plot_pairs(rows, pairs, p)),
            ("fault_cost_ratio_cdf.png", lambda p: plot_ratio_cdf(pairs, p, controllers)),
            ("fault_cost_heatmap.png", lambda p: plot_heatmap(heat, p)),
            ("safety.png", lambda p: plot_safety(rows, p, controllers)),
            ("stable_vs_magnitude.png", lambda p: plot_stable_vs_magnitude(rows, p, controllers)))
    for fname, draw in jobs:
        try:
            why = draw(figures / fname)
        except Exception as e:     # a figure never fails the campaign: the page says why
            why = f"{type(e).__name__}: {e}"
        if why:
            notes[fname] = _figure_error(figures, fname, why)
        else:
            written.append(figures / fname)
    atomic_write_json(figures / "fault_cost_heatmap.json", heat)
    written.append(figures / "fault_cost_heatmap.json")
    worst = worst_runs(pairs)
    wanted = {str(it["row"].get("run_id")) for items in worst.values() for it in items}
    scenarios, scen_why = scenarios_by_run(out, s.get("campaign", ""), wanted) if wanted else ({}, None)
    worst_dir = out / "worst"
    if scenarios:
        worst_dir.mkdir(exist_ok=True)
        for rid, (sc, _) in sorted(scenarios.items()):
            atomic_write_text(worst_dir / f"{rid}.toml", dump_toml(sc))
            written.append(worst_dir / f"{rid}.toml")
    page = report_html(s, rows, figures, notes, worst, scenarios, scen_why, "worst")
    atomic_write_text(out / "summary.html", page)
    written.append(out / "summary.html")
    return written


def load_folder(folder: str | Path) -> tuple[list[dict], str, dict | None]:
    """A campaign folder's rows (``results.parquet``; for a partial campaign without it, the row
    files in ``runs/``, in the campaign's run order), with their fault costs, its name and its last
    session (``summary.json``'s ``last_session``, so that summary.md is rebuilt as it was).  A
    folder that holds no campaign is a UserInputError saying what was looked for."""
    from mmftc.campaign.summary import with_fault_costs
    from mmftc.errors import UserInputError

    out = Path(folder)
    if not out.is_dir():
        raise UserInputError(f"campaign-report {str(folder)!r}: not a folder")
    manifest, summary = out / "campaign.json", out / "summary.json"
    meta: dict = {}
    for p in (manifest, summary):
        if p.exists():
            try:
                d = json.loads(p.read_text())
                meta[p.name] = d if isinstance(d, dict) else {}
            except (OSError, ValueError):
                meta[p.name] = {}
    name = (meta.get("campaign.json", {}).get("name") or meta.get("summary.json", {}).get("campaign")
            or out.resolve().name)
    wall = meta.get("summary.json", {}).get("last_session")
    table = out / "results.parquet"
    if table.exists():
        import pyarrow.parquet as pq
        try:
            rows = pq.read_table(table).to_pylist()
        except Exception as e:     # a damaged table is the user's file: one line
            raise UserInputError(f"campaign-report {out}: results.parquet cannot be read "
                                 f"({type(e).__name__})") from None
    elif (out / "runs").is_dir():
        order = {str(r.get("run_id")): i for i, r in enumerate(meta.get("campaign.json", {}).get("runs", []))
                 if isinstance(r, dict)}
        rows = []
        for p in sorted((out / "runs").glob("*.json")):
            try:
                r = json.loads(p.read_text())
            except (OSError, ValueError):
                continue
            if isinstance(r, dict) and "controller" in r and "run_id" in r:
                rows.append(r)
        rows.sort(key=lambda r: (order.get(str(r["run_id"]), len(order)), str(r["run_id"])))
    else:
        raise UserInputError(f"campaign-report {out}: no results.parquet and no runs/ folder: not a campaign's "
                             "output folder (mmftc campaign SPEC --out DIR writes one)")
    if not rows:
        raise UserInputError(f"campaign-report {out}: the campaign has no finished run yet")
    if any("fault_cost_rms" not in r for r in rows):
        rows = with_fault_costs(rows)
    return rows, name, wall


def write_outputs(rows: list[dict], out: Path, name: str, wall: dict | None = None,
                  figures: bool = True) -> tuple[dict, list[Path]]:
    """Everything a campaign writes from its rows: ``summary.write_summary`` (summary.json,
    summary.md, the summary's figures) and, with ``figures``, the report (:func:`write_report`)."""
    s, written = write_summary(rows, out, name, wall, figures)
    if figures and rows:
        written += write_report(rows, out, s)
    return s, written
