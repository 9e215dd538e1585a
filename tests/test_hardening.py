"""Issue 17: every bad input a clear error, every output folder consistent, every campaign row checked.

Each defect class of the issue is reproduced here; each must now give one line and exit 2 (or
be handled as described in docs/scenarios.md and docs/campaigns.md)."""

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from mmftc.cli import main
from mmftc.errors import UserInputError
from mmftc.sim.scenario import MAX_STEPS, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parent.parent


def _one_line_exit_2(argv, capsys, expect=None):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mmftc: error: ") and "Traceback" not in err, err
    if expect is not None:
        assert expect in err, err
    return err


def _write(p: Path, text) -> Path:
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(textwrap.dedent(text))
    return p


# ---- files that are not UTF-8 TOML ------------------------------------------------------------

def test_files_that_are_not_regular_utf8_toml(tmp_path, capsys):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    zero = tmp_path / "zero.toml"
    zero.symlink_to("/dev/zero")
    cases = {
        fifo: "is a FIFO: it must be a regular file",
        zero: "is a device: it must be a regular file",
        _write(tmp_path / "rnd.toml", bytes(range(128, 256)) * 3): "is not UTF-8 text",
        _write(tmp_path / "latin.toml", 'name = "M\xfcller"\nsteps = 5\n'.encode("latin-1")): "is not UTF-8 text",
        _write(tmp_path / "deep.toml", 'name = "d"\nsteps = 5\nx = ' + "[" * 500 + "]" * 500 + "\n"):
            "nested too deeply",
        _write(tmp_path / "deept.toml", 'name = "d"\nsteps = 5\nx = ' + "{a = " * 500 + "1" + "}" * 500 + "\n"):
            "nested too deeply",
        _write(tmp_path / "big.toml", 'name = "b"\nsteps = 5\n' + "# x\n" * 300_000): "at most 1000000",
        tmp_path: "is a folder",
    }
    for path, expect in cases.items():
        _one_line_exit_2(["run", str(path), "--out", str(tmp_path / "o"), "-q"], capsys, expect)
        # the same file as a campaign spec, and as a campaign's base scenario
        _one_line_exit_2(["campaign", str(path), "--out", str(tmp_path / "c"), "--dry-run"], capsys, expect)
        spec = _write(tmp_path / "spec.toml", f"""
            name = "s"
            controllers = ["passive"]
            [[families]]
            name = "f"
            scenarios = ["{path.name if path != tmp_path else "."}"]
            """)
        if path.suffix == ".toml":
            _one_line_exit_2(["campaign", str(spec), "--out", str(tmp_path / "c"), "--dry-run"], capsys, expect)
    assert not (tmp_path / "o").exists()


def test_modeset_pointing_at_binary(tmp_path, capsys):
    p = _write(tmp_path / "ms.json", b"\x89PNG\r\n\x1a\n\x00\xff")
    _one_line_exit_2(["recognition", "--out", str(tmp_path / "o"), "--modeset", str(p)], capsys, "not UTF-8")
    p.write_text("[1, 2]")
    _one_line_exit_2(["recognition", "--out", str(tmp_path / "o"), "--modeset", str(p)], capsys, "not a mode set")


# ---- unbounded lengths, non-finite numbers, booleans for numbers ---------------------------------

BASE = {"name": "t", "steps": 10}


@pytest.mark.parametrize("data,expect", [
    ({"name": "t", "duration": float("inf")}, "duration: Input should be a finite number"),
    ({"name": "t", "duration": 0.01}, "the run would have no step"),
    ({"name": "t", "Ts": 1e-300, "steps": 5}, "Ts: Input should be greater than or equal to 0.001"),
    ({"name": "t", "duration": 1e9}, "duration: Input should be less than or equal to 600"),
    ({"name": "t", "steps": 10_000_000}, f"less than or equal to {MAX_STEPS}"),
    ({"name": "t", "Ts": 0.001, "duration": 100.0}, f"at most {MAX_STEPS} steps"),
    ({**BASE, "sensors": {"gamma": float("inf")}}, "sensors.gamma: Input should be a finite number"),
    ({**BASE, "sensors": {"gamma": 1e300}}, "sensors.gamma"),
    ({**BASE, "steer": {"kind": "table", "table": [[0.0, float("nan")]]}}, "steer.table.0.1"),
    ({**BASE, "steer": {"kind": "table", "table": [[0.0, 1e300]]}}, "steer.table.0.1"),
    ({**BASE, "road": {"mu_table": [[float("nan"), 1.0]]}}, "road.mu_table.0.0"),
    ({**BASE, "steps": True}, "steps: must be an integer, not a boolean"),
    ({**BASE, "Ts": True}, "Ts: must be a number, not a boolean"),
    ({**BASE, "steps": "5"}, "steps: must be an integer, not a string"),
    ({**BASE, "speed": {"initial": True}}, "speed.initial: must be a number, not a boolean"),
    ({**BASE, "vehicle": {"body": {"m": float("nan")}}}, "vehicle.body.m"),
    ({**BASE, "vehicle": {"limits": {"torque_max": True}}}, "vehicle.limits.torque_max"),
    ({**BASE, "faults": [{"actuators": "T_fl", "kind": "offset", "delta": float("inf")}]}, "faults.0.delta"),
    ({**BASE, "faults": [{"actuators": "T_fl", "kind": "offset", "delta": 5.0, "start": 3.0}]},
     "faults[0].start = 3.0 s is after the run's last sample"),
    ({**BASE, "modes": [{"start": 0.0, "mode": 8}, {"start": 3.0, "mode": 2}]},
     "modes[1].start = 3.0 s is after the run's last sample"),
    ({**BASE, "modes": [{"start": 0.0, "mode": True}]}, "modes.0.mode: must be an integer, not a boolean"),
    ({**BASE, "sensors": {"seed": 1.5}}, "sensors.seed"),
])
def test_unbounded_non_finite_and_wrong_typed_values_are_refused(data, expect):
    with pytest.raises(UserInputError) as e:
        parse_scenario(data)
    assert expect in str(e.value) and "\n" not in str(e.value)


def test_a_long_error_stays_one_short_line():
    with pytest.raises(UserInputError) as e:
        parse_scenario({**BASE, "steer": {"kind": "table", "table": [[i, float("nan")] for i in range(500)]},
                        "extra": [[[[1]]]] * 100})
    msg = str(e.value)
    assert "\n" not in msg and len(msg) < 1000 and "more" in msg


CAMPAIGN = """
name = "tiny"
controllers = ["mpc", "passive"]
fault_free_twins = false
[[families]]
name = "f"
scenarios = ["step-steer-20"]
duration = 1.5
speed = [15.0, 20.0]
[[families.faults]]
kind = "loss_of_effectiveness"
actuators = ["T_fl"]
magnitude = [0.5]
onset = [0.5]
"""


@pytest.mark.parametrize("old,new,expect", [
    ("speed = [15.0, 20.0]", "speed = [nan]", "families.0.speed.0: Input should be a finite number"),
    ("speed = [15.0, 20.0]", "speed = [true]", "must be a number, not a boolean"),
    ("speed = [15.0, 20.0]", "mu = [inf]", "families.0.mu.0"),
    ("speed = [15.0, 20.0]", "seed = [true]", "must be an integer, not a boolean"),
    ("duration = 1.5", "duration = true", "families.0.duration: must be a number"),
    ("duration = 1.5", "duration = inf", "families.0.duration"),
    ("onset = [0.5]", "onset = [nan]", "onset"),
    ("magnitude = [0.5]", "magnitude = [inf]", "magnitude"),
    ("onset = [0.5]", "onset = [1.0, 5.0]", "after the run's last sample"),      # onset after the end
    ("duration = 1.5", "duration = 0.01", "the run would have no step"),
])
def test_campaign_values_and_dry_run_accept_only_what_runs(tmp_path, capsys, old, new, expect):
    spec = _write(tmp_path / "c.toml", CAMPAIGN.replace(old, new))
    _one_line_exit_2(["campaign", str(spec), "--out", str(tmp_path / "o"), "--dry-run"], capsys, expect)


@pytest.mark.parametrize("body,expect", [
    ('name = "b"\nduration = inf\n', "duration: Input should be a finite number"),
    ('name = "b"\nTs = 0.05\nduration = 0.01\n', "the run would have no step"),
    ('name = "b"\nsteps = true\n', "must be an integer, not a boolean"),
])
def test_dry_run_refuses_base_scenarios_that_would_not_run(tmp_path, capsys, body, expect):
    _write(tmp_path / "b.toml", body)
    spec = _write(tmp_path / "c.toml", 'name = "c"\ncontrollers = ["passive"]\n[[families]]\nname = "f"\n'
                                       'scenarios = ["b.toml"]\n')
    _one_line_exit_2(["campaign", str(spec), "--out", str(tmp_path / "o"), "--dry-run"], capsys, expect)


def test_a_fault_end_after_the_run_lasts_the_whole_run(tmp_path):
    from mmftc.campaign import expand, load_campaign_file
    spec = _write(tmp_path / "c.toml", CAMPAIGN.replace('kind = "loss_of_effectiveness"\nactuators = ["T_fl"]\n'
                                                        'magnitude = [0.5]\n', 'kind = "mode"\nmode = [2]\n')
                  + "end = 9.0\n")
    runs = expand(*load_campaign_file(spec))
    assert all(r.scenario["modes"] == [{"start": 0.0, "mode": 8}, {"start": 0.5, "mode": 2}] for r in runs)


# ---- the command line's own arguments --------------------------------------------------------

def test_cli_arguments(tmp_path, capsys):
    _one_line_exit_2(["robustness", "--mu", "nan"], capsys, "--mu = nan is not allowed")
    _one_line_exit_2(["paper", "--steps", "0", "--out", str(tmp_path / "p")], capsys, "--steps = 0")
    _one_line_exit_2(["modes", "--duration", "2", "--out", str(tmp_path / "m")], capsys, "--duration > --onset")
    _one_line_exit_2(["robustness", "--json", str(tmp_path)], capsys, "is a folder")
    _one_line_exit_2(["modeset", "--out", ""], capsys, "--out is empty")
    assert not (tmp_path / "p").exists() and not (tmp_path / "m").exists()


def test_run_reports_qp_fallbacks_and_in_stable_range(tmp_path, capsys):
    assert main(["run", "step-steer-20", "-c", "mpc", "--out", str(tmp_path / "o"), "-q", "--no-figure"]) == 0
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())["metrics"]
    assert m["qp_fallbacks"] == 0 and m["in_stable_range"] is True
    out = capsys.readouterr().out
    assert "QP fallbacks 0" in out and "in stable range True" in out


# ---- output folders ------------------------------------------------------------------------

def test_output_folder_checked_before_any_work(tmp_path, capsys, monkeypatch):
    import mmftc.sim.loop as loop
    monkeypatch.setattr(loop, "simulate", lambda *a, **k: pytest.fail("simulated before checking --out"))
    f = _write(tmp_path / "file", "x")
    for out, expect in ((f, "is a file, not a folder"), ("", "--out is empty"), ("/proc/mmftc-x", "cannot write"),
                        (f / "sub", "cannot write")):
        for cmd in (["run", "step-steer-20"], ["paper", "--steps", "5"], ["modes"], ["recognition"]):
            _one_line_exit_2(cmd + ["--out", str(out)], capsys, expect)
        _one_line_exit_2(["campaign", str(ROOT / "campaigns" / "smoke.toml"), "--out", str(out)], capsys, expect)
    assert f.read_text() == "x"


def test_a_used_folder_is_refused_or_replaced_whole(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", "step-steer-20", "--out", str(out), "-q"]) == 0
    assert (out / "figures" / "run.png").exists()
    _one_line_exit_2(["run", "step-steer-20", "--out", str(out), "-q"], capsys, "give --force")
    assert main(["run", "step-steer-20", "--out", str(out), "-q", "--no-figure", "--force"]) == 0
    assert "replaced the earlier results" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "trajectory.csv"]   # no old figure
    assert [p.name for p in tmp_path.iterdir()] == ["o"]                                 # no temporary folder


def test_an_interrupted_command_leaves_the_old_results(tmp_path, capsys, monkeypatch):
    out = tmp_path / "o"
    assert main(["run", "step-steer-20", "--out", str(out), "-q", "--no-figure"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    paper = tmp_path / "paper"
    assert main(["paper", "--out", str(paper), "--steps", "3", "--controllers", "passive", "-q"]) == 0
    import mmftc.sim.loop as loop
    real = loop.simulate

    def interrupted(sc, c, progress=None, **kw):
        real(sc, c, **kw)
        raise KeyboardInterrupt
    import mmftc.paper as paper_mod
    monkeypatch.setattr(loop, "simulate", interrupted)
    monkeypatch.setattr(paper_mod, "simulate", interrupted)
    assert main(["run", "step-steer-20", "--out", str(out), "-q", "--force"]) == 130
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o", "paper"]
    # the same for the paper: an old complete folder stays whole
    old = sorted(str(p.relative_to(paper)) for p in paper.rglob("*"))
    summary = (paper / "summary.json").read_bytes()
    assert main(["paper", "--out", str(paper), "--steps", "3", "--controllers", "passive,mpc", "-q",
                 "--force"]) == 130
    assert sorted(str(p.relative_to(paper)) for p in paper.rglob("*")) == old
    assert (paper / "summary.json").read_bytes() == summary
    monkeypatch.setattr(loop, "simulate", real)
    monkeypatch.setattr(paper_mod, "simulate", real)
    capsys.readouterr()
    _one_line_exit_2(["paper", "--out", str(paper), "--steps", "3", "--controllers", "mpc"], capsys, "--force")
    assert main(["paper", "--out", str(paper), "--steps", "3", "--controllers", "mpc", "-q", "--force"]) == 0
    assert not list((paper / "trajectories").glob("*passive*"))      # replaced whole: nothing old left


def test_campaign_folder_with_other_files_is_refused_without_force(tmp_path, capsys):
    spec = _write(tmp_path / "c.toml", CAMPAIGN)
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    _one_line_exit_2(["campaign", str(spec), "--out", str(out), "-q"], capsys, "holds other files")
    assert (out / "notes.txt").exists()


# ---- campaign rows ---------------------------------------------------------------------------

def test_bad_rows_are_run_again_and_named(tmp_path, capsys):
    spec = _write(tmp_path / "c.toml", CAMPAIGN)
    out = tmp_path / "o"
    args = ["campaign", str(spec), "--out", str(out), "-q", "--workers", "1", "--no-figures"]
    assert main(args) == 0
    files = sorted((out / "runs").glob("*.json"))
    assert len(files) == 4
    a, b, c, d = files
    a.write_text("[]")
    b.write_text("{}")
    c.write_text(d.read_text())                        # another run's row
    d.write_bytes(b"\xff\xfe\x00garbage{")            # damaged bytes
    capsys.readouterr()
    assert main(args + ["--dry-run"]) == 0
    assert "4 row file(s)" in capsys.readouterr().err
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "4 row file(s)" in err and all(p.name in err for p in files) and "Traceback" not in err
    rows = pq.read_table(out / "results.parquet").to_pylist()
    ids = [r["run_id"] for r in rows]
    assert sorted(ids) == sorted(p.stem for p in files)
    assert all(r["status"] == "ok" and r["yaw_rate_error_max"] is not None for r in rows)
    assert main(args) == 0 and "row file" not in capsys.readouterr().err     # all good now


def test_a_damaged_manifest_does_not_crash(tmp_path, capsys):
    spec = _write(tmp_path / "c.toml", CAMPAIGN)
    out = tmp_path / "o"
    out.mkdir()
    (out / "campaign.json").write_bytes(b"\xff\xff[")
    _one_line_exit_2(["campaign", str(spec), "--out", str(out), "-q"], capsys, "holds a different campaign")


# ---- --scheduler -----------------------------------------------------------------------------

@pytest.mark.parametrize("addr,expect", [
    ("notaurl", "names no port"), ("http://127.0.0.1:8786", "scheme 'http'"), ("", "is empty"),
    ("tcp://:8786", "names no host"), ("tcp://h:99999", "port"), ("tcp://h:abc", "port"),
    ("tcp://h:8786/path", "more than a host and a port"),
])
def test_scheduler_address_is_checked(tmp_path, capsys, addr, expect):
    spec = _write(tmp_path / "c.toml", CAMPAIGN)
    _one_line_exit_2(["campaign", str(spec), "--out", str(tmp_path / "o"), "--scheduler", addr], capsys, expect)
    assert not (tmp_path / "o").exists()


class _Server:
    """A plain TCP server on 127.0.0.1 that is not Dask: it sends ``greeting`` (or nothing)."""

    def __init__(self, greeting: bytes | None):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.port = self.sock.getsockname()[1]
        self.greeting = greeting
        self.stop = False
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        self.sock.settimeout(0.2)
        conns = []
        while not self.stop:
            try:
                c, _ = self.sock.accept()
            except OSError:
                continue
            conns.append(c)
            if self.greeting:
                c.sendall(self.greeting)
        for c in conns:
            c.close()

    def close(self):
        self.stop = True
        time.sleep(0.3)
        self.sock.close()


@pytest.mark.parametrize("greeting,expect", [
    (b"SSH-2.0-OpenSSH_9.2\r\n" + b"x" * 40, "is not a Dask scheduler (it sent"),
    (b"\xff" * 16, "is not a Dask scheduler"),
    (None, "sent nothing within"),
])
def test_a_service_that_is_not_dask_is_detected(tmp_path, capsys, monkeypatch, greeting, expect):
    pytest.importorskip("distributed")
    import mmftc.campaign.runner as runner
    monkeypatch.setattr(runner, "SCHEDULER_TIMEOUT", 0.5)
    srv = _Server(greeting)
    try:
        spec = _write(tmp_path / "c.toml", CAMPAIGN)
        t0 = time.monotonic()
        _one_line_exit_2(["campaign", str(spec), "--out", str(tmp_path / "o"), "-q",
                          "--scheduler", f"tcp://127.0.0.1:{srv.port}"], capsys, expect)
        assert time.monotonic() - t0 < 10
    finally:
        srv.close()


def test_a_real_scheduler_passes_the_probe_and_no_workers_is_warned():
    distributed = pytest.importorskip("distributed")
    from mmftc.campaign.runner import _no_workers_warning, probe_scheduler
    with distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp", dashboard_address=None) as cluster:
        addr = probe_scheduler(cluster.scheduler_address)
        with distributed.Client(addr, timeout="5s") as client:
            msg = _no_workers_warning(client, addr)
    assert msg is not None and "has no workers" in msg


# ---- processes -------------------------------------------------------------------------------

_CHILD = """
import os, sys, time
from concurrent.futures import ProcessPoolExecutor
from mmftc.campaign.runner import _local_worker_init, _quiet_spawn_context
if __name__ == "__main__":
    pool = ProcessPoolExecutor(1, mp_context=_quiet_spawn_context(), initializer=_local_worker_init,
                               initargs=(os.getpid(),))
    print(pool.submit(os.getpid).result(), flush=True)
    time.sleep(60)
"""


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:     # a zombie is gone for our purpose
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def test_local_workers_exit_when_the_campaign_process_dies(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen([sys.executable, "-c", _CHILD], stdout=subprocess.PIPE, env=env, cwd=tmp_path)
    worker = int(proc.stdout.readline())
    assert _alive(worker)
    proc.kill()
    proc.wait()
    t0 = time.monotonic()
    while _alive(worker) and time.monotonic() - t0 < 10:
        time.sleep(0.1)
    assert not _alive(worker)


def _report_sigint(q):
    q.put(int(signal.getsignal(signal.SIGINT)))


def test_workers_start_with_ctrl_c_ignored():
    from mmftc.campaign.runner import _quiet_spawn_context
    ctx = _quiet_spawn_context()
    q = ctx.Queue()
    p = ctx.Process(target=_report_sigint, args=(q,))
    p.start()
    assert q.get(timeout=60) == int(signal.SIG_IGN)
    p.join()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler      # ours untouched


SLOW = CAMPAIGN.replace("duration = 1.5", "duration = 6.0").replace("speed = [15.0, 20.0]",
                                                                     "speed = [14.0, 16.0, 18.0, 20.0, 22.0]")


def test_sigterm_is_handled_like_ctrl_c(tmp_path):
    spec = _write(tmp_path / "c.toml", SLOW.replace('"mpc", "passive"', '"mmftcs", "mpc"'))
    out = tmp_path / "o"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-m", "mmftc.cli", "campaign", str(spec), "--out", str(out), "-q",
                             "--no-figures", "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env=env)
    t0 = time.monotonic()
    while not (out / "runs").exists() or not list((out / "runs").glob("*.json")):
        assert proc.poll() is None and time.monotonic() - t0 < 120
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)           # the campaign process only, as `kill PID` does
    _, err = proc.communicate(timeout=120)
    err = err.decode()
    assert proc.returncode == 143, err
    assert "campaign stopped (SIGTERM)" in err and "Traceback" not in err


# ---- the library -----------------------------------------------------------------------------

def test_library_argument_checks():
    from mmftc.sim.loop import simulate
    sc = load_scenario("step-steer-20")
    with pytest.raises(TypeError, match=r"make_controller\('mpc'"):
        simulate(sc, "mpc")
    with pytest.raises(TypeError, match="scenario must be a Scenario"):
        simulate("step-steer-20", object())
    with pytest.raises(TypeError, match="load_scenario"):
        load_scenario(None)
    with pytest.raises(UserInputError, match="the name is empty"):
        load_scenario("")
    from mmftc.control.registry import make_controller
    for Ts in (0, -0.05, float("nan"), float("inf"), True):
        with pytest.raises(UserInputError, match="Ts ="):
            make_controller("mpc", sc.vehicle, Ts)
    from mmftc.paper import run_paper
    with pytest.raises(UserInputError, match="steps = 0"):
        run_paper("/nonexistent/never", steps=0)


def test_make_controller_refuses_a_missing_vehicle():
    from mmftc.control.registry import make_controller
    with pytest.raises(TypeError, match="vehicle must be a mmftc Vehicle"):
        make_controller("mpc", None, 0.05)


def test_trajectory_from_csv_checks_rows_against_metadata(tmp_path):
    from mmftc.control.baselines import PassiveController
    from mmftc.sim.loop import simulate
    from mmftc.sim.trajectory import Trajectory
    sc = parse_scenario({"name": "t", "steps": 6})
    p = simulate(sc, PassiveController(sc.vehicle, sc.Ts)).to_csv(tmp_path / "t.csv")
    lines = p.read_text().splitlines(keepends=True)
    (tmp_path / "head.csv").write_text(lines[0])
    with pytest.raises(UserInputError, match="no column names"):
        Trajectory.from_csv(tmp_path / "head.csv")
    (tmp_path / "trunc.csv").write_text("".join(lines[:-2]))
    with pytest.raises(UserInputError, match="steps_run = 6"):
        Trajectory.from_csv(tmp_path / "trunc.csv")
    (tmp_path / "cut.csv").write_text("".join(lines)[:-40])
    with pytest.raises(UserInputError, match="line 8 has"):
        Trajectory.from_csv(tmp_path / "cut.csv")
    (tmp_path / "bin.csv").write_bytes(b"\xff" * 10)
    with pytest.raises(UserInputError, match="not UTF-8"):
        Trajectory.from_csv(tmp_path / "bin.csv")
    assert len(Trajectory.from_csv(p)) == 6


def test_compute_metrics_on_an_empty_record_gives_nulls():
    from mmftc.sim.metrics import METRIC_KEYS, compute_metrics, run_metrics
    from mmftc.sim.trajectory import Trajectory
    empty = Trajectory({"t": np.zeros(0), "gamma": np.zeros(0)}, {"Ts": 0.05})
    m = compute_metrics(empty)
    assert all(m[k] is None for k in METRIC_KEYS)
    r = run_metrics(empty)
    assert r["stable"] is None and r["in_stable_range"] is None and r["qp_fallbacks"] == 0


# ---- issue 29: the second round ----------------------------------------------------------------

def test_a_row_with_a_null_or_nan_metric_is_named_and_run_again(tmp_path, capsys):
    spec = _write(tmp_path / "c.toml", CAMPAIGN)
    out = tmp_path / "o"
    args = ["campaign", str(spec), "--out", str(out), "-q", "--workers", "1", "--no-figures"]
    assert main(args) == 0
    before = {r["run_id"]: r for r in pq.read_table(out / "results.parquet").to_pylist()}
    a, b, *_ = sorted((out / "runs").glob("*.json"))
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    ra["yaw_rate_error_rms"] = None
    a.write_text(json.dumps(ra))
    b.write_text(json.dumps(rb).replace(f'"sideslip_max": {json.dumps(rb["sideslip_max"])}', '"sideslip_max": NaN'))
    capsys.readouterr()
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "2 row file(s)" in err and a.name in err and b.name in err
    assert "yaw_rate_error_rms is null" in err and "sideslip_max is nan" in err
    after = {r["run_id"]: r for r in pq.read_table(out / "results.parquet").to_pylist()}
    for p, key in ((a, "yaw_rate_error_rms"), (b, "sideslip_max")):
        assert after[p.stem][key] == pytest.approx(before[p.stem][key], rel=1e-12)


def test_workers_do_not_outlive_a_killed_campaign(tmp_path):
    psutil = pytest.importorskip("psutil")
    sys.path.insert(0, str(ROOT / "tests"))
    from test_campaign import SLOW, _start, _wait_for_rows
    spec = _write(tmp_path / "c.toml", SLOW)
    out = tmp_path / "o"
    proc = _start(spec, out)
    _wait_for_rows(out, 2, proc)
    kids = psutil.Process(proc.pid).children(recursive=True)
    workers = [k for k in kids if "multiprocessing-fork" in " ".join(k.cmdline())]
    assert workers
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    t0 = time.monotonic()
    alive = workers
    while alive and time.monotonic() - t0 < 5.0:      # measured 0.11 s here (docs/campaigns.md)
        alive = [w for w in alive if w.is_running() and w.status() != psutil.STATUS_ZOMBIE]
        time.sleep(0.05)
    for w in alive:
        w.kill()
    assert not alive, f"{len(alive)} worker(s) still alive {time.monotonic() - t0:.1f} s after the kill"


@pytest.mark.parametrize("bad,needle", [
    ("short", "the state has shape (13,)"), ("dt_neg", "dt = -0.05 is not allowed"),
    ("dt_nan", "dt = nan is not allowed"), ("u", "the input has shape (5,)"), ("mu", "mu = [1. 1.] is not allowed"),
    ("mu_neg", "mu = -1.0 is not allowed"), ("batch_u", "the input has shape (3, 5)"),
])
def test_plant_step_refuses_what_it_cannot_integrate(bad, needle):
    from mmftc.params import vehicle_preset
    from mmftc.vehicle.plant import Plant
    p = Plant(vehicle_preset())
    s, u = p.initial_state(20.0), np.zeros(6)
    args = {"short": (s[:-1], u, 1.0, 0.05), "dt_neg": (s, u, 1.0, -0.05), "dt_nan": (s, u, 1.0, float("nan")),
            "u": (s, u[:5], 1.0, 0.05), "mu": (s, u, [1.0, 1.0], 0.05), "mu_neg": (s, u, -1.0, 0.05),
            "batch_u": (np.tile(s, (3, 1)), np.zeros((3, 5)), 1.0, 0.05)}[bad]
    with pytest.raises(ValueError) as e:
        p.step(*args)
    assert needle in str(e.value) and "Plant.step" in str(e.value)
    assert p.step(s, u, 1.0, 0.05).shape == s.shape                 # the good call still works
    assert p.step(np.tile(s, (3, 1)), u, [1.0, 0.9, 1.0, 0.9], 0.05).shape == (3, s.size)


def test_simulate_refuses_a_controller_built_for_another_layout():
    from mmftc.control.registry import make_controller
    from mmftc.params import vehicle_preset
    from mmftc.sim.loop import simulate
    sc = load_scenario("step-steer-20")
    front_only = vehicle_preset("ddev-midsize", "dry", "front-steer-only")
    with pytest.raises(UserInputError, match="built for the 'front-steer-only' layout but the scenario's car has "
                                             "'front-and-rear-steer'"):
        simulate(sc, make_controller("mpc", front_only, sc.Ts))


@pytest.mark.parametrize("argv,needle", [
    (["run", "step-steer-20", "--controller", "mpc", "--set", "horizon=2", "--set", "horizon=3"],
     "--set horizon is given twice"),
    (["paper", "--controllers", "mpc", "--set", "mpc:horizon=2", "--set", "mpc:horizon=4", "--steps", "2"],
     "--set horizon is given twice"),
    (["paper", "--controllers", "", "--steps", "2"], "--controllers '' names no controller"),
    (["paper", "--controllers", "passive,passive", "--steps", "2"], "names passive more than once"),
])
def test_the_command_line_refuses_duplicates_and_empty_lists(argv, needle, tmp_path, capsys):
    _one_line_exit_2(argv + ["--out", str(tmp_path / "o")], capsys, needle)
    assert not (tmp_path / "o").exists()
