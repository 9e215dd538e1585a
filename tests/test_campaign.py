"""Campaigns: expansion, local processes, Dask, resume after a kill, failures recorded, bad specs."""

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mmftc.campaign import Campaign, expand, load_campaign_file, parse_campaign
from mmftc.cli import main
from mmftc.control.base import Command
from mmftc.control.registry import register_controller
from mmftc.errors import UserInputError

ROOT = Path(__file__).resolve().parent.parent
SMOKE = ROOT / "campaigns" / "smoke.toml"


def _spec(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


TINY = """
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


def test_smoke_expands_to_18_distinct_runs():
    spec, folder = load_campaign_file(SMOKE)
    runs = expand(spec, folder)
    assert len(runs) == 18 and len({r.run_id for r in runs}) == 18
    assert [r.run_id for r in runs] == [r.run_id for r in expand(spec, folder)]   # deterministic
    kinds = {r.params["fault_kind"] for r in runs}
    assert kinds == {"none", "mode", "stuck", "loss_of_effectiveness"}
    m7 = next(r for r in runs if r.params["mode"] == 7)
    assert m7.scenario["modes"] == [{"start": 0.0, "mode": 8}, {"start": 1.0, "mode": 7}]
    assert m7.scenario["duration"] == 3.0 and "steps" not in m7.scenario


def test_axes_are_a_cartesian_product(tmp_path):
    p = _spec(tmp_path, """
        name = "prod"
        controllers = ["passive"]
        [[families]]
        name = "f"
        scenarios = ["step-steer-20", "sine-steer-20"]
        speed = [10.0, 20.0, 30.0]
        mu = [1.0, 0.5]
        [[families.faults]]
        kind = "stuck"
        actuators = ["T_fl", "T_rr", "delta_f"]
        magnitude = ["held", 100.0]
        onset = [1.0, 2.0]
        """)
    spec, folder = load_campaign_file(p)
    runs = expand(spec, folder)
    assert len(runs) == 2 * 3 * 2 * (3 * 2 * 2 + 1)      # with the fault-free twin of each scenario
    assert sum(r.params["fault_kind"] == "none" for r in runs) == 2 * 3 * 2
    r = next(r for r in runs if r.params["fault_magnitude"] == 100.0 and r.params["mu"] == 0.5)
    assert r.scenario["faults"][0]["value"] == 100.0 and r.scenario["road"]["mu"] == 0.5
    assert r.scenario["speed"] == {"initial": r.params["speed"], "target": r.params["speed"]}


def test_smoke_campaign_local_processes_then_resume_runs_nothing(tmp_path, capsys):
    out = tmp_path / "smoke"     # its wall time: benchmarks/bench_campaign.py
    assert main(["campaign", str(SMOKE), "--out", str(out), "--csv", "-q", "--workers", "2"]) == 0
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert len(table) == 18 and len({r["run_id"] for r in table}) == 18
    assert all(r["status"] == "ok" for r in table)
    assert (out / "results.csv").read_text().count("\n") == 19
    s = json.loads((out / "summary.json").read_text())
    assert set(s["controllers"]) == {"mmftcs", "mpc", "passive"}
    for st_ in s["controllers"].values():
        assert st_["runs"] == 6 and st_["stable_share"] == 1.0
        y = st_["yaw_rate_error_max"]
        assert 0 < y["p50"] <= y["p90"] <= y["p99"] <= y["max"]
    # the fault-tolerant controllers beat no fault tolerance on the median
    ctl = s["controllers"]
    assert ctl["mmftcs"]["yaw_rate_error_max"]["p50"] < ctl["passive"]["yaw_rate_error_max"]["p50"]
    assert (out / "figures" / "yaw_rate_error.png").stat().st_size > 5000
    capsys.readouterr()
    assert main(["campaign", str(SMOKE), "--out", str(out), "-q"]) == 0
    assert "0 run now" in capsys.readouterr().out


def test_same_campaign_same_numbers(tmp_path):
    spec = parse_campaign(__import__("tomllib").loads(TINY))
    a = Campaign(spec, tmp_path / "a")
    b = Campaign(spec, tmp_path / "b")
    a.run(workers=1)
    b.run(workers=2)
    ra, rb = a.rows(), b.rows()
    for x, y in zip(ra, rb):
        for k in ("yaw_rate_error_max", "alpha_f_error_max", "slip_ratio_max", "stable"):
            assert x[k] == y[k]


def test_dask_local_cluster_gives_the_same_rows(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = parse_campaign(__import__("tomllib").loads(TINY))
    local = Campaign(spec, tmp_path / "local")
    local.run(workers=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert main(["campaign", str(_spec(tmp_path, TINY)), "--out", str(tmp_path / "dask"),
                     "--scheduler", cluster.scheduler_address, "-q", "--no-figures"]) == 0
    rows = pq.read_table(tmp_path / "dask" / "results.parquet").to_pylist()
    assert len(rows) == len(local.runs) == 4
    want = {r["run_id"]: r for r in local.rows()}
    for r in rows:
        assert r["status"] == "ok"
        assert r["yaw_rate_error_max"] == want[r["run_id"]]["yaw_rate_error_max"]


def test_bad_scheduler_address_is_a_user_error(tmp_path, capsys):
    pytest.importorskip("distributed")
    assert main(["campaign", str(_spec(tmp_path, TINY)), "--out", str(tmp_path / "o"),
                 "--scheduler", "tcp://127.0.0.1:9", "-q"]) == 2
    assert "cannot connect" in capsys.readouterr().err


SLOW = """
name = "slow"
controllers = ["mmftcs", "mpc"]
fault_free_twins = false
[[families]]
name = "f"
scenarios = ["step-steer-20"]
duration = 6.0
speed = [14.0, 16.0, 18.0, 20.0, 22.0, 24.0]
[[families.faults]]
kind = "mode"
mode = [1, 4]
onset = [2.0]
"""


def _start(spec_path, out, workers=2):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-m", "mmftc.cli", "campaign", str(spec_path), "--out", str(out),
                             "-q", "--no-figures", "--workers", str(workers)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, start_new_session=True)


def _wait_for_rows(out, n, proc, timeout=120.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if len(list((out / "runs").glob("*.json"))) >= n if (out / "runs").exists() else False:
            return
        if proc.poll() is not None:
            raise AssertionError(f"campaign ended early: {proc.stderr.read().decode()[-2000:]}")
        time.sleep(0.1)
    raise AssertionError("timed out waiting for rows")


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["killed", "ctrl-c"])
def test_stopped_campaign_resumes_with_every_run_exactly_once(tmp_path, sig):
    p = _spec(tmp_path, SLOW)
    out = tmp_path / "slow"
    proc = _start(p, out)
    _wait_for_rows(out, 3, proc)
    os.killpg(proc.pid, sig)                        # the campaign and its workers, mid-run
    _, err = proc.communicate(timeout=120)
    if sig == signal.SIGINT:                        # Ctrl-C: one clear line, exit 130
        assert proc.returncode == 130
        assert "run the same command again to finish it" in err.decode()
        assert "Traceback" not in err.decode()
    first = {f.name for f in (out / "runs").glob("*.json")}
    assert 3 <= len(first) < 24
    assert not (out / "results.parquet").exists()
    assert main(["campaign", str(p), "--out", str(out), "-q", "--no-figures"]) == 0
    rows = pq.read_table(out / "results.parquet").to_pylist()
    ids = [r["run_id"] for r in rows]
    assert len(ids) == 24 and len(set(ids)) == 24
    assert {f.name for f in (out / "runs").glob("*.json")} >= first
    assert all(r["status"] == "ok" for r in rows)
    assert not list(out.rglob("*.tmp*"))


def test_a_killed_worker_costs_nothing(tmp_path):
    psutil = pytest.importorskip("psutil")
    p = _spec(tmp_path, SLOW)
    out = tmp_path / "slow"
    proc = _start(p, out)
    _wait_for_rows(out, 2, proc)
    kids = psutil.Process(proc.pid).children(recursive=True)
    workers = [k for k in kids if "spawn" in " ".join(k.cmdline()) and "resource_tracker" not in " ".join(k.cmdline())]
    assert workers
    workers[0].kill()
    out_, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err.decode()[-2000:]
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert len(rows) == 24 and len({r["run_id"] for r in rows}) == 24
    assert all(r["status"] == "ok" for r in rows)


def test_a_pool_that_breaks_at_a_submit_loses_no_run(tmp_path, monkeypatch):
    """The race CI met: a worker dies after one run's result came back and before the next
    submit, so ``submit`` itself raises BrokenProcessPool. That run must go to a fresh pool."""
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    from mmftc.campaign import runner
    calls = {"n": 0}

    class _BreaksOnce(ProcessPoolExecutor):
        def submit(self, *a, **k):
            calls["n"] += 1
            if calls["n"] == 3:
                raise BrokenProcessPool("a child process terminated abruptly")
            return super().submit(*a, **k)

    monkeypatch.setattr(runner, "ProcessPoolExecutor", _BreaksOnce)
    c = Campaign(parse_campaign(__import__("tomllib").loads(TINY)), tmp_path / "o")
    counts = c.run(workers=2)
    assert calls["n"] > 3
    rows = c.rows()
    assert counts["failed"] == 0 and len(rows) == len({r["run_id"] for r in rows}) == 4
    assert all(r["status"] == "ok" for r in rows)


class _Boom:
    name = "boom"

    def __init__(self, vehicle, Ts):
        pass

    def reset(self):
        pass

    def step(self, obs):
        if obs.k == 5:
            raise RuntimeError("the controller broke at sample 5")
        return Command(np.zeros(6))


register_controller("test-boom", "raises at sample 5 (tests only)")(_Boom)


def test_a_run_that_raises_is_recorded_and_the_others_go_on(tmp_path):
    spec = parse_campaign(__import__("tomllib").loads(TINY.replace('["mpc", "passive"]', '["test-boom", "passive"]')))
    c = Campaign(spec, tmp_path / "o")
    counts = c.run(workers=1)
    assert counts["ran"] == 4 and counts["failed"] == 2
    rows = c.rows()
    bad = [r for r in rows if r["status"] == "failed"]
    assert len(bad) == 2 and all(r["controller"] == "test-boom" for r in bad)
    assert "the controller broke at sample 5" in bad[0]["error"]
    assert all(r["stable"] for r in rows if r["status"] == "ok")
    assert Campaign(spec, tmp_path / "o").run(workers=1)["ran"] == 0          # failures are kept
    assert Campaign(spec, tmp_path / "o").run(workers=1, retry_failed=True)["ran"] == 2
    c.write_table()
    assert len(pq.read_table(tmp_path / "o" / "results.parquet")) == 4


def test_out_folder_of_another_campaign_is_refused(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["campaign", str(_spec(tmp_path, TINY)), "--out", str(out), "-q", "--workers", "1",
                 "--no-figures"]) == 0
    other = _spec(tmp_path, TINY.replace('name = "tiny"', 'name = "tiny2"'), "d.toml")
    assert main(["campaign", str(other), "--out", str(out), "-q"]) == 2
    assert "holds a different campaign" in capsys.readouterr().err


BAD = [
    ("extra = 1\n" + TINY, "extra: is not a known field"),
    (TINY.replace('controllers = ["mpc", "passive"]', 'controllers = ["mpcc"]'),
     "controllers[0] = 'mpcc' is not a controller"),
    (TINY.replace('controllers = ["mpc", "passive"]', 'controllers = []'), "controllers"),
    (TINY.replace('kind = "loss_of_effectiveness"', 'kind = "mode"\nmode = [9]').replace(
        'actuators = ["T_fl"]\nmagnitude = [0.5]\n', ''), "mode 9 is not a typical mode"),
    (TINY.replace("magnitude = [0.5]", "magnitude = [1.5]"), "sigma for loss of effectiveness: allowed [0, 1]"),
    (TINY.replace('actuators = ["T_fl"]', 'actuators = ["T_xx"]'), "unknown actuator 'T_xx'"),
    (TINY.replace('scenarios = ["step-steer-20"]', 'scenarios = ["step-steer"]'),
     "families[0] (f).scenarios[0]: unknown scenario 'step-steer' (did you mean 'step-steer-20'?)"),
    (TINY.replace('scenarios = ["step-steer-20"]\n', ''), "families.0.scenarios: Field required"),
    (TINY.replace("onset = [0.5]", "onset = [-1.0]"), "onset -1.0 is not allowed"),
    (TINY.replace("speed = [15.0, 20.0]", "speed = [0.0]"), "speed 0.0 is not allowed: must be in (0, 80] m/s"),
    (TINY.replace("speed = [15.0, 20.0]", "mu = [3.0]"), "mu 3.0 is not allowed"),
    (TINY.replace('kind = "loss_of_effectiveness"', 'kind = "offset"')
     .replace("magnitude = [0.5]", 'magnitude = ["held"]'),
     "magnitude 'held' is only for kind = 'stuck'"),
    (TINY.replace('kind = "loss_of_effectiveness"', 'kind = "stuck"').replace("magnitude = [0.5]\n", ""),
     "kind = 'stuck' needs magnitude"),
    (TINY + TINY[TINY.index("[[families]]"):], "family names must be unique"),
    (TINY.replace("onset = [0.5]", "onset = [0.5]\nend = 0.2"), "end = 0.2 must come after every onset"),
    (TINY.replace('kind = "loss_of_effectiveness"', 'kind = "explode"'), "families.0.faults.0.kind"),
    (TINY.replace("duration = 1.5", "duration = 1.5\nseed = [-2]"), "seed -2 is not allowed"),
    (TINY.replace('name = "tiny"', 'name = "my campaign!"'), "name: String should match pattern"),
    ("name = [", "not valid TOML"),
]


@pytest.mark.parametrize("text,expect", BAD)
def test_bad_campaign_files_exit_2_with_one_clear_line(tmp_path, capsys, text, expect):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    assert main(["campaign", str(p), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    assert expect in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists()          # nothing started


def test_a_generated_scenario_that_is_invalid_names_its_family(tmp_path, capsys):
    bad = tmp_path / "bad-scn.toml"
    bad.write_text('name = "x"\nsteps = 10\n[steer]\nkind = "sine"\n')
    p = _spec(tmp_path, f"""
        name = "c"
        controllers = ["passive"]
        [[families]]
        name = "mine"
        scenarios = ["{bad.name}"]
        """)
    assert main(["campaign", str(p), "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err
    assert "families[0] (mine) bad-scn" in err and "needs frequency" in err


def test_workers_must_be_positive(tmp_path, capsys):
    assert main(["campaign", str(_spec(tmp_path, TINY)), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    assert "--workers = 0 is not allowed" in capsys.readouterr().err


_scalar = st.one_of(st.none(), st.booleans(), st.integers(-5, 20), st.floats(allow_nan=True),
                    st.text(max_size=12), st.sampled_from(["mode", "stuck", "offset", "none", "held",
                                                           "T_fl", "steer", "step-steer-20", "mpc"]))
_value = st.recursive(_scalar, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                      max_leaves=12)
_fault = st.fixed_dictionaries({}, optional={
    "kind": st.sampled_from(["mode", "loss_of_effectiveness", "offset", "stuck", "none", "x"]),
    "mode": st.lists(st.integers(-1, 10), max_size=3), "actuators": st.lists(
        st.sampled_from(["T_fl", "delta_f", "steer", "bogus"]), max_size=2),
    "magnitude": st.lists(st.one_of(st.floats(-2, 400), st.just("held")), max_size=2),
    "onset": st.lists(st.floats(-1, 3), max_size=2), "end": _scalar})
_family = st.fixed_dictionaries({}, optional={
    "name": st.sampled_from(["a", "b", "bad name"]), "scenarios": st.lists(
        st.sampled_from(["step-steer-20", "nope", "x.toml"]), max_size=2),
    "speed": st.lists(st.floats(-1, 90), max_size=2), "mu": st.lists(st.floats(-1, 2), max_size=2),
    "seed": st.lists(st.integers(-2, 3), max_size=2), "duration": st.one_of(st.floats(0.1, 2.0), _scalar),
    "faults": st.lists(_fault, max_size=2), "other": _value})
_campaign = st.fixed_dictionaries({}, optional={
    "name": st.sampled_from(["c", "", "a b"]), "controllers": st.lists(
        st.sampled_from(["mpc", "passive", "mmftcs", "nope"]), max_size=3),
    "families": st.lists(_family, max_size=2), "description": _value, "junk": _value})


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_campaign)
def test_no_generated_campaign_crashes_the_loader(tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("hyp")
    try:
        spec = parse_campaign(data)
        expand(spec, folder)
    except UserInputError as e:
        assert str(e)


def test_dry_run_counts_and_runs_nothing(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["campaign", "faults-1000", "--out", str(out), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "1692 runs, 3 controllers" in text and "wheel-step-sine          1080 runs" in text
    assert not out.exists()


def test_controller_parameters_in_a_spec(tmp_path):
    """controller_params sets make_controller's parameters; they are checked when the spec is read,
    change the run ids, and reach the controller."""
    from mmftc.campaign.runner import execute_run
    base = TINY.replace('controllers = ["mpc", "passive"]', 'controllers = ["mpc", "passive"]\n'
                        'controller_params = { mpc = { horizon = 3 } }')
    spec, folder = load_campaign_file(_spec(tmp_path, base))
    runs = expand(spec, folder)
    plain = expand(*load_campaign_file(_spec(tmp_path, TINY, "plain.toml")))
    mpc = [r for r in runs if r.controller == "mpc"]
    assert all(r.controller_params == {"horizon": 3} for r in mpc)
    assert all(r.controller_params == {} for r in runs if r.controller == "passive")
    assert {r.run_id for r in mpc}.isdisjoint(r.run_id for r in plain)
    assert ({r.run_id for r in runs if r.controller == "passive"}
            == {r.run_id for r in plain if r.controller == "passive"})
    row = execute_run(mpc[0])
    assert row["status"] == "ok" and row["controller_params"] == '{"horizon": 3}'
    for bad, msg in (("{ mpc = { horizon = 0 } }",
                      "controller_params.mpc: controller 'mpc': horizon = 0 is not allowed"),
                     ("{ mpc = { nope = 1 } }", "has no parameter 'nope'"),
                     ("{ oracle = { horizon = 3 } }", "'oracle' is not one of this campaign's controllers")):
        p = _spec(tmp_path, TINY.replace('controllers = ["mpc", "passive"]',
                                         f'controllers = ["mpc", "passive"]\ncontroller_params = {bad}'), "bad.toml")
        with pytest.raises(UserInputError, match=re.escape(msg)):
            load_campaign_file(p)


def _safety_rows():
    """Three scenarios (a, b in family f1; c in f2) with mmftcs, mpc, passive, by hand:
    a: mmftcs out of the stable range, mpc in -> mmftcs less stable than mpc there;
    b: every controller in but passive;  c: mmftcs and mpc out (not less stable: mpc is out too).
    The supervisor intervened in mmftcs's run of a only; c's rows predate the column."""
    rows = []
    table = {"a": ("f1", {"mmftcs": (False, 3), "mpc": (True, 0), "passive": (False, 0)}),
             "b": ("f1", {"mmftcs": (True, 0), "mpc": (True, 0), "passive": (False, 0)}),
             "c": ("f2", {"mmftcs": (False, None), "mpc": (False, None), "passive": (True, None)})}
    for sc, (fam, by) in table.items():
        for c, (inr, sup) in by.items():
            r = {"run_id": f"{sc}-{c}", "family": fam, "controller": c, "scenario": "step-steer-20",
                 "speed": 20.0, "mu": 0.3, "seed": None, "fault_kind": "stuck", "fault_actuators": "delta_f",
                 "fault_magnitude": None, "fault_onset": 1.0, "mode": None, "scenario_key": f"key-{sc}",
                 "status": "ok", "stable": True, "in_stable_range": inr, "yaw_rate_error_max": 0.1,
                 "yaw_rate_error_rms": 0.05}
            if sup is not None:
                r["supervisor_interventions"] = sup
            rows.append(r)
    return rows


def test_safety_keys_on_a_hand_made_table(tmp_path):
    from mmftc.campaign.summary import less_stable_than_mpc_runs, summarise, write_summary
    rows = _safety_rows()
    s = summarise(rows, "safety")
    c = s["controllers"]
    assert c["mmftcs"]["less_stable_than_mpc"] == 1 and c["mpc"]["less_stable_than_mpc"] == 0
    assert c["passive"]["less_stable_than_mpc"] == 2
    assert c["mmftcs"]["in_stable_range_share"] == pytest.approx(1 / 3)
    assert c["mmftcs"]["supervisor_intervention_share"] == pytest.approx(1 / 3)   # c's missing count is 0
    assert c["mpc"]["supervisor_intervention_share"] == 0.0
    f1, f2 = s["by_family"]["f1"], s["by_family"]["f2"]
    assert f1["mmftcs"]["less_stable_than_mpc"] == 1 and f2["mmftcs"]["less_stable_than_mpc"] == 0
    assert f1["passive"]["less_stable_than_mpc"] == 2 and f2["passive"]["less_stable_than_mpc"] == 0
    assert f1["mmftcs"]["in_stable_range_share"] == 0.5 and f2["passive"]["in_stable_range_share"] == 1.0
    assert f1["mmftcs"]["supervisor_intervention_share"] == 0.5
    assert f2["mmftcs"]["supervisor_intervention_share"] == 0.0
    assert {r["run_id"] for r in less_stable_than_mpc_runs(rows)} == {"a-mmftcs", "a-passive", "b-passive"}
    # the twin is the same scenario and fault: mpc's run of another fault is not a's twin
    other = [dict(r, fault_kind="offset") if r["run_id"] == "a-mpc" else r for r in rows]
    assert summarise(other)["controllers"]["mmftcs"]["less_stable_than_mpc"] == 0
    # rows written before scenario_key pair by their axis columns
    old = [{k: v for k, v in r.items() if k != "scenario_key"} for r in rows]
    for r in old:
        r["scenario"] = r["run_id"].split("-")[0]
    assert summarise(old)["controllers"]["mmftcs"]["less_stable_than_mpc"] == 1
    # without mpc there is nothing to compare with: null
    no_mpc = summarise([r for r in rows if r["controller"] != "mpc"])
    assert no_mpc["controllers"]["mmftcs"]["less_stable_than_mpc"] is None
    assert no_mpc["by_family"]["f1"]["mmftcs"]["less_stable_than_mpc"] is None
    # summary.md's safety table and the figure
    _, written = write_summary(rows, tmp_path, "safety")
    md = (tmp_path / "summary.md").read_text()
    assert "Safety: in stable range share, less stable than mpc, supervisor interventions" in md
    assert "| all | mmftcs | 3 | 0.333 | 1 | 0.333 |" in md and "| f1 | passive | 2 | 0.000 | 2 | 0.000 |" in md
    assert "figures/in_stable_range.png" in md
    fig = tmp_path / "figures" / "in_stable_range.png"
    assert fig in written and fig.stat().st_size > 5000
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["by_family"]["f1"]["mmftcs"]["less_stable_than_mpc"] == 1


def test_faults_lowmu_expands_to_over_1000_runs_on_three_frictions(tmp_path, capsys):
    spec, folder = load_campaign_file("faults-lowmu")          # a shipped name, as faults-1000
    assert spec.description
    runs = expand(spec, folder)
    assert 1000 <= len(runs) <= 2500 and len({r.run_id for r in runs}) == len(runs)
    assert {r.controller for r in runs} == {"mmftcs", "mpc", "fault-oracle", "passive"}
    roads = {(r.scenario["road"]["mu"], r.scenario["road"].get("mu_right")) for r in runs}
    assert roads == {(0.3, None), (0.5, None), (0.3, 0.9)}
    steer = {r.scenario["steer"]["kind"] for r in runs}
    assert steer == {"step", "sine", "path"}
    speeds = {r.params["speed"] for r in runs if r.scenario["steer"]["kind"] != "path"}
    assert speeds == {15.0, 20.0, 25.0}
    assert all(r.scenario["duration"] == 4.0 for r in runs if r.scenario["steer"]["kind"] != "path")
    kinds = {(r.params["fault_kind"], r.params["fault_magnitude"]) for r in runs}
    for typical in (("loss_of_effectiveness", 0.5), ("loss_of_effectiveness", 0.1), ("offset", 298.36),
                    ("offset", 0.017358), ("loss_of_effectiveness", 0.0), ("stuck", None), ("none", None)):
        assert typical in kinds
    assert all("+" not in (r.params["fault_actuators"] or "") for r in runs)        # single actuators
    assert main(["campaign", "faults-lowmu", "--out", str(tmp_path / "o"), "--dry-run"]) == 0
    assert f"{len(runs)} runs, 4 controllers" in capsys.readouterr().out
