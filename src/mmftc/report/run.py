"""The results of one run, written into a folder (what ``mmftc run`` writes)::

    trajectory.csv        the trajectory record (``Trajectory.to_csv``)
    metrics.json          the scenario, the controller and its parameters, the contract metrics
                          (``sim.metrics.run_metrics``) and the manoeuvre's criteria where it has
                          them (``sim.criteria.manoeuvre_criteria``)
    figures/run.png       the run (``figures.plot_run``)
    figures/path.png      a path-following scenario's track and the path driven (``figures.plot_path``)
"""

from __future__ import annotations

import os
from pathlib import Path

from mmftc.sim.criteria import manoeuvre_criteria
from mmftc.sim.metrics import run_metrics
from mmftc.sim.trajectory import Trajectory, atomic_write_json


def write_run(out: str | os.PathLike, traj: Trajectory, scenario, controller: str, params: dict,
              figures: bool = True) -> tuple[dict, list[Path]]:
    """Write one run's results into the folder ``out`` (the module docstring's files; the figures
    only with ``figures``).  Returns metrics.json's record (``"criteria"``: only where the
    manoeuvre has any) and the files written."""
    out = Path(out)
    metrics = run_metrics(traj)     # the contract metrics, qp_fallbacks, invalid_inputs, in_stable_range
    csv_path = traj.to_csv(out / "trajectory.csv")
    record = {"scenario": scenario.name, "controller": controller, "params": params, "metrics": metrics}
    crit = {k: v for k, v in manoeuvre_criteria(traj, scenario).items() if v is not None}
    if crit:
        record["criteria"] = crit
    atomic_write_json(out / "metrics.json", record)
    written = [csv_path, out / "metrics.json"]
    if figures:
        from mmftc.report.figures import plot_path, plot_run
        from mmftc.sim.paths import PathFollower
        written.append(plot_run(traj, out / "figures" / "run.png"))
        if isinstance(scenario.steer, PathFollower):
            written.append(plot_path(traj, scenario.steer.path, scenario.vehicle.body, out / "figures" / "path.png"))
    return record, written


__all__ = ["write_run"]
