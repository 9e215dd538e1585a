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
import multiprocessing
import multiprocessing.context
import os
import time
import traceback
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict
from pathlib import Path
from typing import Any

from mmftc.campaign.spec import CampaignSpec, Run, expand, spec_hash
from mmftc.errors import UserInputError
from mmftc.sim.trajectory import atomic_write_json

BLAS_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
MAX_ROW_BYTES = 1_000_000
"""A row file larger than this is damaged (a row is ~3 kB)."""
SCHEDULER_TIMEOUT = 5.0
"""Seconds to wait for a Dask scheduler to connect and answer."""
PARENT_POLL_S = 0.1
"""How often a local worker checks that the campaign process is still there, s."""


def execute_run(run: Run | dict) -> dict:
    """Run one scenario with one controller and return its row; never raises for a failing run."""
    from mmftc.sim.build import controller_for
    from mmftc.sim.criteria import manoeuvre_criteria
    from mmftc.sim.loop import simulate
    from mmftc.sim.metrics import fault_identification, run_metrics, switching_jumps
    from mmftc.sim.scenario import parse_scenario

    if isinstance(run, dict):
        run = Run(**run)
    row = dict(run.params)
    t0 = time.perf_counter()
    try:
        scenario = parse_scenario(run.scenario, f"run {run.run_id}")
        controller = controller_for(run.controller, scenario, **run.controller_params)
        traj = simulate(scenario, controller)
        row.update(run_metrics(traj))    # the contract metrics, qp_fallbacks, invalid_inputs, in_stable_range
        row.update(switching_jumps(traj))
        row.update(fault_identification(traj))
        row.update(manoeuvre_criteria(traj, scenario))
        row["steps_run"] = len(traj)
        row["divergence_reason"] = traj.meta.get("divergence_reason", "")
        row["status"], row["error"] = "ok", None
    except Exception as e:   # one bad run must not stop the campaign: record it
        tb = traceback.format_exc(limit=-3)
        row["status"], row["error"] = "failed", f"{type(e).__name__}: {e}\n{tb}"
    row["wall_s"] = time.perf_counter() - t0
    return _plain(row)


ALWAYS_MEASURED = ("yaw_rate_error_max", "yaw_rate_error_rms", "alpha_f_error_max", "sideslip_max", "slip_ratio_max",
                   "slip_ratio_violation_s", "torque_limit_violation_s", "controller_step_us_median")
"""The metrics every finished run with at least one sample has (the others, such as ``mode_accuracy``,
are null where they do not apply)."""


def check_row(row, run: Run) -> str | None:
    """Why ``row`` (read from ``runs/<run_id>.json``) is not a valid row of ``run``, or None: it
    must be a JSON object with this run's id and axis values, a status ``ok`` or ``failed``,
    and, when ok, every contract metric with ``stable`` a boolean."""
    from mmftc.sim.metrics import METRIC_KEYS
    if not isinstance(row, dict):
        return f"not a JSON object but {type(row).__name__}"
    if row.get("run_id") != run.run_id:
        return f"holds the row of run {str(row.get('run_id'))[:40]!r}, not of {run.run_id}"
    for k, v in run.params.items():
        if row.get(k, "<missing>") != v:
            return f"{k} is {str(row.get(k, '<missing>'))[:40]!r}, the run's is {v!r}"
    status = row.get("status")
    if status not in ("ok", "failed"):
        return f"status is {str(status)[:40]!r}, not 'ok' or 'failed'"
    if status == "ok":
        missing = [k for k in METRIC_KEYS if k not in row]
        if missing:
            return f"no {', '.join(missing[:3])}{'...' if len(missing) > 3 else ''}"
        if not isinstance(row["stable"], bool):
            return f"stable is {str(row['stable'])[:40]!r}, not true or false"
        bad = [k for k in METRIC_KEYS if row[k] is not None and not isinstance(row[k], (int, float))]
        if bad:
            return f"{bad[0]} is not a number"
        empty = [k for k in ALWAYS_MEASURED if row.get(k) is None]
        if empty and (row.get("steps_run") or 0) > 0:
            return f"{empty[0]} is null (a finished run always has it)"
    # the campaign writes NaN and infinities as null (_plain): one in a row file is damage
    odd = [k for k, v in row.items() if isinstance(v, float) and not math.isfinite(v)]
    if odd:
        return f"{odd[0]} is {row[odd[0]]!r} (a row holds no NaN or infinity)"
    return None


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

    def __init__(self, spec: CampaignSpec, out: str | os.PathLike, folder: str | os.PathLike = ".",
                 warn: Callable[[str], None] | None = None):
        self.spec = spec
        self.out = Path(out)
        self.folder = Path(folder).resolve()
        """The spec's folder (base scenario files are relative to it)."""
        self.runs = expand(spec, Path(folder))
        self.hash = spec_hash(spec)
        self.runs_dir = self.out / "runs"
        self.warn = warn or (lambda msg: None)
        self.bad_rows: dict[str, str] = {}
        """Row files found damaged or wrong, by file name, with the reason (run again)."""

    # ---- storage --------------------------------------------------------------
    def prepare(self) -> None:
        manifest = self.out / "campaign.json"
        if manifest.exists():
            try:
                old = json.loads(manifest.read_bytes())
            except (OSError, ValueError):     # unreadable, not UTF-8 or not JSON
                old = {}
            if not isinstance(old, dict):
                old = {}
            if old.get("spec_hash") != self.hash:
                raise UserInputError(
                    f"--out {self.out} holds a different campaign ({old.get('name', '?')}, spec hash "
                    f"{old.get('spec_hash', '?')}, this one {self.hash}): choose another folder")
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        # a process killed in the middle of writing a row (SIGKILL: no cleanup) leaves the atomic
        # writer's temporary file; it is never a result, and this campaign owns its folder
        for stale in self.runs_dir.glob("*.json.*.tmp"):
            try:
                stale.unlink()
            except FileNotFoundError:
                pass
        atomic_write_json(manifest, {"name": self.spec.name, "spec_hash": self.hash,
                                     "spec": self.spec.model_dump(), "spec_folder": str(self.folder),
                                     "n_runs": len(self.runs),
                                     "runs": [r.params for r in self.runs]})

    def row_path(self, run: Run) -> Path:
        return self.runs_dir / f"{run.run_id}.json"

    def done_rows(self) -> dict[str, dict]:
        """Rows already written for this campaign's runs, each checked (:func:`check_row`); a row
        file that is damaged or wrong is taken as missing (so the run is run again) and noted in
        ``bad_rows``."""
        rows = {}
        self.bad_rows = {}
        for r in self.runs:
            p = self.row_path(r)
            if not p.exists():
                continue
            problem = None
            try:
                if p.stat().st_size > MAX_ROW_BYTES:
                    problem = f"larger than {MAX_ROW_BYTES} bytes"
                else:
                    row = json.loads(p.read_bytes())
                    problem = check_row(row, r)
            except OSError as e:
                problem = f"unreadable ({e.strerror})"
            except RecursionError:
                problem = "nested too deeply"
            except ValueError as e:     # not UTF-8, not JSON
                problem = f"not a JSON row ({type(e).__name__})"
            if problem is None:
                rows[r.run_id] = row
            else:
                self.bad_rows[p.name] = problem
        return rows

    def warn_bad_rows(self) -> None:
        """Name the row files that will be run again (one warning)."""
        if self.bad_rows:
            items = list(self.bad_rows.items())
            shown = ", ".join(f"{n} ({why})" for n, why in items[:5])
            more = f" and {len(items) - 5} more" if len(items) > 5 else ""
            self.warn(f"{len(items)} row file(s) in {self.runs_dir} are damaged or wrong and their runs are "
                      f"run again: {shown}{more}")

    def pending(self, retry_failed: bool = False, done: dict[str, dict] | None = None) -> list[Run]:
        """The runs without a row (and, with ``retry_failed``, those recorded as failed)."""
        done = self.done_rows() if done is None else done
        return [r for r in self.runs if r.run_id not in done
                or (retry_failed and done[r.run_id].get("status") == "failed")]

    def write_row(self, row: dict) -> None:
        atomic_write_json(self.runs_dir / f"{row['run_id']}.json", row)

    def rows(self) -> list[dict]:
        """Every written row, in the campaign's run order, with its ``fault_cost_rms``
        (:func:`mmftc.campaign.summary.with_fault_costs`)."""
        from mmftc.campaign.summary import with_fault_costs
        done = self.done_rows()
        return with_fault_costs([done[r.run_id] for r in self.runs if r.run_id in done])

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
        self.warn_bad_rows()
        todo = self.pending(retry_failed, done)
        total = len(self.runs)
        done_before = total - len(todo)
        counts: dict[str, Any] = {"total": total, "skipped": done_before, "ran": 0, "failed": 0}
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
                _run_dask(todo, scheduler, finished, self.warn)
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


def _die_with_parent() -> None:
    """Linux: ask the kernel to SIGKILL this process when the campaign process dies
    (``prctl(PR_SET_PDEATHSIG)``; a worker writes no file, so nothing is lost), so that no worker
    outlives a ``kill -9`` of the campaign, even one busy in compiled code that holds the GIL and
    keeps the watch thread of :func:`_local_worker_init` from running.  Elsewhere a no-op."""
    import sys
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes
        import signal
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)      # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _local_worker_init(parent: int | None = None) -> None:
    """A local worker leaves Ctrl-C and SIGTERM to the campaign process, which stops the pool
    cleanly (the worker finishes or drops its run; the row is only written by the campaign),
    and exits by itself when the campaign process is gone (killed with SIGKILL, say)."""
    import signal
    import threading
    parent = os.getppid() if parent is None else parent
    _die_with_parent()
    if os.getppid() != parent:       # the campaign process died while this worker started
        os._exit(1)
    _worker_init()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_S)
            if os.getppid() != parent:       # re-parented: the campaign process died
                os._exit(1)

    threading.Thread(target=watch, name="mmftc-parent-watch", daemon=True).start()


class _QuietSpawnProcess(multiprocessing.context.SpawnProcess):
    """A spawned process started with SIGINT and SIGTERM ignored: it inherits "ignored" and so
    never prints a traceback for a Ctrl-C that comes while it imports (the pool's initializer
    keeps SIGINT ignored; the campaign process handles it)."""

    @staticmethod
    def _Popen(process_obj):
        import signal
        import threading
        Popen = multiprocessing.context.SpawnProcess._Popen
        if threading.current_thread() is not threading.main_thread():
            return Popen(process_obj)
        old_int = signal.signal(signal.SIGINT, signal.SIG_IGN)
        old_term = signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            return Popen(process_obj)
        finally:
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)


class _QuietSpawnContext(multiprocessing.context.SpawnContext):
    Process = _QuietSpawnProcess


def _quiet_spawn_context() -> _QuietSpawnContext:
    """The spawn context whose workers start with Ctrl-C ignored (``_QuietSpawnProcess``)."""
    return _QuietSpawnContext()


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
    pool = ProcessPoolExecutor(max_workers=max(1, min(workers, len(todo))),
                               mp_context=_quiet_spawn_context(), initializer=_local_worker_init,
                               initargs=(os.getpid(),))
    pending = iter(todo)
    futures: dict = {}
    suspects: list[Run] = []
    unsent: list[Run] = []
    broken = False
    try:
        def submit_next() -> bool:
            """Submit the next run; False once the pool is broken (a worker died between the
            last result and this submit, a race the kill test met in CI): that run goes back
            to the queue for the next pool."""
            r = next(pending, None)
            if r is None:
                return True
            try:
                futures[pool.submit(execute_run, asdict(r))] = r
            except BrokenProcessPool:
                unsent.append(r)
                return False
            return True

        for _ in range(workers):      # a bounded number in flight: a dying worker loses little
            if not submit_next():
                broken = True
                break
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
                if not broken and not submit_next():
                    broken = True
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
        rest = unsent + list(pending)
        if rest:
            suspects += _pool_pass(rest, workers, finished)
    return suspects


def check_scheduler_address(address) -> tuple[str, str, int]:
    """``tcp://HOST:PORT`` or ``tls://HOST:PORT`` (a bare ``HOST:PORT`` is tcp) as (scheme, host,
    port); anything else is a UserInputError saying what is allowed."""
    from urllib.parse import urlsplit
    allowed = "allowed: tcp://HOST:PORT or tls://HOST:PORT, e.g. tcp://10.0.0.5:8786"
    if not isinstance(address, str) or not address.strip():
        raise UserInputError(f"--scheduler {address!r} is empty; {allowed}")
    text = address.strip()
    if "://" not in text:
        text = "tcp://" + text
    try:
        u = urlsplit(text)
        port = u.port
    except ValueError:
        raise UserInputError(f"--scheduler {address!r} is not an address: its port is not a number "
                             f"in 1..65535; {allowed}") from None
    if u.scheme not in ("tcp", "tls"):
        raise UserInputError(f"--scheduler {address!r}: the scheme {u.scheme!r} is not a Dask scheduler's; "
                             f"{allowed}")
    if not u.hostname:
        raise UserInputError(f"--scheduler {address!r} names no host; {allowed}")
    if port is None or not 1 <= port <= 65535:
        raise UserInputError(f"--scheduler {address!r} names no port; {allowed}")
    if u.path not in ("", "/") or u.query or u.fragment or u.username:
        raise UserInputError(f"--scheduler {address!r} has more than a host and a port; {allowed}")
    return u.scheme, u.hostname, port


def probe_scheduler(address: str, timeout: float | None = None) -> str:
    """Check that a Dask scheduler answers at ``address`` before Dask connects (Dask itself can
    hang on a port that does not answer, or try to allocate what a non-Dask service's first
    bytes say); returns the address as Dask takes it."""
    import socket
    import struct
    timeout = SCHEDULER_TIMEOUT if timeout is None else timeout
    scheme, host, port = check_scheduler_address(address)
    where = f"--scheduler {address}"
    try:
        sock = socket.create_connection((host, port), timeout=timeout)
    except TimeoutError:
        raise UserInputError(f"{where}: no connection within {timeout:g} s (is the host up, and the port "
                             "open?)") from None
    except OSError as e:
        raise UserInputError(f"{where}: cannot connect ({e.strerror or e}); is `dask scheduler` running "
                             "there?") from None
    try:
        if scheme == "tcp":   # a Dask scheduler speaks first: an 8-byte length, then its handshake
            sock.settimeout(timeout)
            head = b""
            try:
                while len(head) < 16:
                    b = sock.recv(16 - len(head))
                    if not b:
                        break
                    head += b
            except TimeoutError:
                raise UserInputError(f"{where}: the service there sent nothing within {timeout:g} s: not a "
                                     "Dask scheduler (the dashboard's port, 8787, is not the scheduler's; "
                                     "that is usually 8786)") from None
            except OSError as e:
                raise UserInputError(f"{where}: the connection failed ({e.strerror or e})") from None
            if len(head) < 16:
                raise UserInputError(f"{where}: the service there closed the connection: not a Dask "
                                     "scheduler") from None
            total, nframes = struct.unpack("<QQ", head)
            if not (16 <= total <= 1_000_000 and 1 <= nframes <= 64):
                shown = head.decode("latin-1").encode("unicode_escape").decode()[:24]
                raise UserInputError(f"{where}: the service there is not a Dask scheduler (it sent "
                                     f"{shown!r})") from None
    finally:
        sock.close()
    return f"{scheme}://{host}:{port}"


def _no_workers_warning(client, address: str) -> str | None:
    try:
        n = len(client.scheduler_info().get("workers", {}))
    except Exception:   # an old scheduler: no warning rather than an error
        return None
    if n == 0:
        return (f"the Dask scheduler at {address} has no workers: the campaign waits until one connects "
                f"(start some with `dask worker {address}`)")
    return None


def _run_dask(todo: list[Run], scheduler: str, finished, warn: Callable[[str], None] | None = None) -> None:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise UserInputError("--scheduler needs Dask distributed: pip install 'mmftc[cluster]'") from None
    address = probe_scheduler(scheduler)
    try:
        client = Client(address, timeout=f"{SCHEDULER_TIMEOUT:g}s")
    except (OSError, TimeoutError) as e:
        raise UserInputError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler there within "
                             f"{SCHEDULER_TIMEOUT:g} s ({e})") from None
    try:
        msg = _no_workers_warning(client, address)
        if msg and warn is not None:
            warn(msg)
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
