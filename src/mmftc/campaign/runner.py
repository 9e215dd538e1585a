"""Running a campaign: in parallel, resumable, nothing lost.

Layout of the output folder::

    DIR/campaign.json      the spec, its hash and the list of runs (written first)
    DIR/runs/<id>.json     one row per finished run, written atomically as it finishes
    DIR/results.parquet    every row (and results.csv with ``csv=True``), written at the end
    DIR/summary.json, DIR/summary.md, DIR/figures/   (mmftc.campaign.summary)

A run's id is a hash of its scenario and controller, so the same command finds
what is already done and runs only what is missing: a campaign stopped by
Ctrl-C, by a killed worker or by a crash resumes where it was.  A run that
raises is recorded with ``status = "failed"`` and its error, and the others go
on; it is not retried unless asked (``retry_failed``).  A worker process that
dies takes its run with it: that run is tried again once in a fresh process,
and recorded as failed if it kills that one too.

Executors: local processes (``concurrent.futures``, the default, nothing to set
up), in-process (``workers = 1``, for debugging), or an existing Dask
distributed cluster (``scheduler = "tcp://host:8786"``).  Workers use one BLAS
thread each (DESIGN.md §6).
"""

from __future__ import annotations

import json
import math
import os
import time
import traceback
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict
from pathlib import Path

from mmftc.campaign.spec import CampaignSpec, Run, expand, spec_hash
from mmftc.errors import UserInputError
from mmftc.sim.trajectory import atomic_write_json

BLAS_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def execute_run(run: Run | dict) -> dict:
    """Run one scenario with one controller and return its row; never raises for a failing run."""
    from mmftc.control.registry import make_controller
    from mmftc.sim.criteria import manoeuvre_criteria
    from mmftc.sim.loop import simulate
    from mmftc.sim.metrics import run_metrics, switching_jumps
    from mmftc.sim.scenario import parse_scenario

    if isinstance(run, dict):
        run = Run(**run)
    row = dict(run.params)
    t0 = time.perf_counter()
    try:
        scenario = parse_scenario(run.scenario, f"run {run.run_id}")
        controller = make_controller(run.controller, scenario.vehicle, scenario.Ts)
        traj = simulate(scenario, controller)
        row.update(run_metrics(traj))    # the contract metrics, qp_fallbacks, invalid_inputs, in_stable_range
        row.update(switching_jumps(traj))
        row.update(manoeuvre_criteria(traj, scenario))
        row["steps_run"] = len(traj)
        row["divergence_reason"] = traj.meta.get("divergence_reason", "")
        row["status"], row["error"] = "ok", None
    except Exception as e:   # one bad run must not stop the campaign: record it
        tb = traceback.format_exc(limit=-3)
        row["status"], row["error"] = "failed", f"{type(e).__name__}: {e}\n{tb}"
    row["wall_s"] = time.perf_counter() - t0
    return _plain(row)


def _plain(row: dict) -> dict:
    """JSON-safe values: numpy scalars to Python, NaN and infinities to None."""
    out = {}
    for k, v in row.items():
        if hasattr(v, "item"):
            v = v.item()
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out


class Campaign:
    """A campaign bound to its output folder."""

    def __init__(self, spec: CampaignSpec, out: str | os.PathLike, folder: str | os.PathLike = "."):
        self.spec = spec
        self.out = Path(out)
        self.runs = expand(spec, folder)
        self.hash = spec_hash(spec)
        self.runs_dir = self.out / "runs"

    # ---- storage --------------------------------------------------------------
    def prepare(self) -> None:
        manifest = self.out / "campaign.json"
        if manifest.exists():
            try:
                old = json.loads(manifest.read_text())
            except (OSError, json.JSONDecodeError):
                old = {}
            if old.get("spec_hash") != self.hash:
                raise UserInputError(
                    f"--out {self.out} holds a different campaign ({old.get('name', '?')}, spec hash "
                    f"{old.get('spec_hash', '?')}, this one {self.hash}): choose another folder")
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(manifest, {"name": self.spec.name, "spec_hash": self.hash,
                                     "spec": self.spec.model_dump(), "n_runs": len(self.runs),
                                     "runs": [r.params for r in self.runs]})

    def row_path(self, run: Run) -> Path:
        return self.runs_dir / f"{run.run_id}.json"

    def done_rows(self) -> dict[str, dict]:
        """Rows already written for this campaign's runs (unreadable files are taken as missing)."""
        rows = {}
        for r in self.runs:
            p = self.row_path(r)
            if p.exists():
                try:
                    rows[r.run_id] = json.loads(p.read_text())
                except (OSError, json.JSONDecodeError):
                    pass
        return rows

    def pending(self, retry_failed: bool = False, done: dict[str, dict] | None = None) -> list[Run]:
        """The runs without a row (and, with ``retry_failed``, those recorded as failed)."""
        done = self.done_rows() if done is None else done
        return [r for r in self.runs if r.run_id not in done
                or (retry_failed and done[r.run_id].get("status") == "failed")]

    def write_row(self, row: dict) -> None:
        atomic_write_json(self.runs_dir / f"{row['run_id']}.json", row)

    def rows(self) -> list[dict]:
        """Every written row, in the campaign's run order."""
        done = self.done_rows()
        return [done[r.run_id] for r in self.runs if r.run_id in done]

    def write_table(self, csv: bool = False, rows: list[dict] | None = None) -> list[Path]:
        """results.parquet (and results.csv) from the written rows (``rows``, or read), atomically."""
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq

        rows = self.rows() if rows is None else rows
        keys: list[str] = []
        for r in rows:
            keys.extend(k for k in r if k not in keys)
        table = pa.Table.from_pylist([{k: r.get(k) for k in keys} for r in rows])
        written = []
        dest = self.out / "results.parquet"
        tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, dest)
        written.append(dest)
        if csv:
            dest = self.out / "results.csv"
            tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
            pacsv.write_csv(table, tmp)
            os.replace(tmp, dest)
            written.append(dest)
        return written

    # ---- execution ------------------------------------------------------------
    def run(self, workers: int | None = None, scheduler: str | None = None, retry_failed: bool = False,
            progress: Callable[[int, int, int, float | None], None] | None = None) -> dict:
        """Run what is missing; returns counts.  ``progress(done, failed, total, eta_s)``."""
        self.prepare()
        done = self.done_rows()
        todo = self.pending(retry_failed, done)
        total = len(self.runs)
        done_before = total - len(todo)
        counts = {"total": total, "skipped": done_before, "ran": 0, "failed": 0}
        failed_before = 0 if retry_failed else sum(r.get("status") == "failed" for r in done.values())
        t_start = time.perf_counter()

        def finished(row: dict) -> None:
            self.write_row(row)
            counts["ran"] += 1
            counts["failed"] += row.get("status") == "failed"
            if progress is not None:
                n = counts["ran"]
                rate = (time.perf_counter() - t_start) / n
                progress(done_before + n, failed_before + counts["failed"], total, rate * (len(todo) - n))

        if progress is not None:
            progress(done_before, failed_before, total, None)
        if todo:
            if scheduler is not None:
                _run_dask(todo, scheduler, finished)
            elif (workers or os.cpu_count() or 1) <= 1:
                for r in todo:
                    finished(execute_run(r))
            else:
                _run_processes(todo, workers or os.cpu_count() or 1, finished)
        counts["wall_s"] = time.perf_counter() - t_start
        return counts


def _worker_init() -> None:
    for k, v in BLAS_ENV.items():
        os.environ.setdefault(k, v)


def _local_worker_init() -> None:
    """A local worker leaves Ctrl-C to the campaign process, which stops the pool cleanly
    (the worker finishes or drops its run; the row is only written by the campaign)."""
    import signal
    _worker_init()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_processes(todo: list[Run], workers: int, finished) -> None:
    for k, v in BLAS_ENV.items():   # inherited by the spawned workers before they import numpy
        os.environ.setdefault(k, v)
    suspects = _pool_pass(todo, workers, finished)
    # runs that were in flight when a worker died: each again alone, so the culprit is found
    for r in suspects:
        if _pool_pass([r], 1, finished):
            finished(_plain(dict(r.params, status="failed", wall_s=None,
                                 error="the worker process died while running it (twice)")))


def _pool_pass(todo: list[Run], workers: int, finished) -> list[Run]:
    """Run ``todo`` in a fresh process pool; returns the runs in flight when a worker died."""
    import multiprocessing as mp

    pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(todo))),
                               mp_context=mp.get_context("spawn"), initializer=_local_worker_init)
    pending = iter(todo)
    futures: dict = {}
    suspects: list[Run] = []
    broken = False
    try:
        def submit_next() -> None:
            r = next(pending, None)
            if r is not None:
                futures[pool.submit(execute_run, asdict(r))] = r

        for _ in range(workers):      # a bounded number in flight: a dying worker loses little
            submit_next()
        while futures:
            done, _ = wait(futures, return_when=FIRST_COMPLETED)
            for f in done:
                r = futures.pop(f)
                try:
                    row = f.result()
                except BrokenProcessPool:
                    broken = True
                    suspects.append(r)
                    continue
                finished(row)
                if not broken:
                    submit_next()
            if broken:
                for f, r in futures.items():
                    if f.done() and f.exception() is None:
                        finished(f.result())
                    else:
                        suspects.append(r)
                futures.clear()
    finally:
        pool.shutdown(wait=not broken, cancel_futures=True)
    if broken:
        rest = list(pending)
        if rest:
            suspects += _pool_pass(rest, workers, finished)
    return suspects


def _run_dask(todo: list[Run], scheduler: str, finished) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise UserInputError("--scheduler needs Dask distributed: pip install 'mmftc[cluster]'") from None
    try:
        client = Client(scheduler, timeout="5s")
    except (OSError, TimeoutError) as e:
        raise UserInputError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler there ({e})") from None
    try:
        client.run(_worker_init)
        by_key = {}
        futures = []
        for r in todo:
            f = client.submit(execute_run, asdict(r), pure=False, key=f"mmftc-run-{r.run_id}-{time.time_ns()}")
            by_key[f.key] = r
            futures.append(f)
        for f in as_completed(futures):
            r = by_key[f.key]
            try:
                row = f.result()
            except Exception as e:   # e.g. KilledWorker: the run took workers down with it
                row = _plain(dict(r.params, status="failed", error=f"{type(e).__name__}: {e}"))
            finished(row)
    finally:
        client.close()
