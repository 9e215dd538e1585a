"""The command line: a thin layer over the library.

    mmftc run SCENARIO --controller NAME --out DIR
    mmftc scenarios
    mmftc controllers

A user mistake (an unknown name, a bad file, a value out of range) prints one
line naming what is wrong and what is allowed, and exits with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from mmftc.errors import UserInputError

EXIT_USER_ERROR = 2


def _progress_bar(label: str, stream=None):
    stream = stream or sys.stderr
    tty = stream.isatty()
    state = {"last": -1}

    def update(done: int, total: int) -> None:
        pct = int(100 * done / max(total, 1))
        if tty:
            if pct != state["last"]:
                bar = "#" * (pct // 4)
                stream.write(f"\r{label} [{bar:<25}] {pct:3d}% ({done}/{total})")
                if done >= total:
                    stream.write("\n")
                stream.flush()
        elif done >= total or pct // 25 != state["last"] // 25:
            stream.write(f"{label}: {done}/{total} steps\n")
        state["last"] = pct

    return update


def cmd_run(args: argparse.Namespace) -> int:
    from mmftc.control.base import make_controller
    from mmftc.report.figures import plot_run
    from mmftc.sim.loop import simulate
    from mmftc.sim.metrics import compute_metrics
    from mmftc.sim.scenario import load_scenario
    from mmftc.sim.trajectory import atomic_write_json

    scenario = load_scenario(args.scenario)
    controller = make_controller(args.controller, scenario.vehicle, scenario.Ts)
    out = Path(args.out)
    progress = None if args.quiet else _progress_bar(f"{scenario.name} / {args.controller}")
    traj = simulate(scenario, controller, progress=progress)
    metrics = compute_metrics(traj)
    csv_path = traj.to_csv(out / "trajectory.csv")
    atomic_write_json(out / "metrics.json", {"scenario": scenario.name, "controller": args.controller,
                                             "metrics": metrics})
    written = [csv_path, out / "metrics.json"]
    if not args.no_figure:
        written.append(plot_run(traj, out / "figures" / "run.png"))
    print(f"{scenario.name} with {args.controller}: {len(traj)} steps, "
          f"{'stable' if metrics['stable'] else 'DIVERGED: ' + traj.meta['divergence_reason']}")
    print(f"  yaw-rate error max {metrics['yaw_rate_error_max']:.4g} rad/s, "
          f"alpha_f error max {metrics['alpha_f_error_max']:.4g} rad, "
          f"slip ratio max {metrics['slip_ratio_max']:.4g}")
    for p in written:
        print(f"  wrote {p}")
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    from mmftc.sim.scenario import shipped_scenarios

    items = shipped_scenarios()
    w = max(len(k) for k in items)
    for name, desc in items.items():
        print(f"{name:<{w}}  {desc}")
    return 0


def cmd_controllers(args: argparse.Namespace) -> int:
    from mmftc.control.base import controller_summaries

    items = controller_summaries()
    w = max(len(k) for k in items)
    for name, desc in items.items():
        print(f"{name:<{w}}  {desc}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mmftc", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="run one scenario with one controller")
    r.add_argument("scenario", help="a shipped scenario name (see 'mmftc scenarios') or a TOML file")
    r.add_argument("--controller", "-c", default="passive", help="controller name (see 'mmftc controllers')")
    r.add_argument("--out", "-o", required=True, help="output folder")
    r.add_argument("--no-figure", action="store_true", help="skip the figure")
    r.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)

    s = sub.add_parser("scenarios", help="list the shipped scenarios")
    s.set_defaults(func=cmd_scenarios)
    c = sub.add_parser("controllers", help="list the controllers")
    c.set_defaults(func=cmd_controllers)
    return p


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MPLBACKEND", "Agg")
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except UserInputError as e:
        print(f"mmftc: error: {e}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("mmftc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
