"""The command line: outputs written, user mistakes exit 2 with one clear line."""

import json
import subprocess
import sys

import pytest

from mmftc.cli import main
from mmftc.sim.trajectory import Trajectory


def test_run_writes_trajectory_metrics_and_figure(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "step-steer-20", "--controller", "passive", "--out", str(out), "-q"]) == 0
    traj = Trajectory.from_csv(out / "trajectory.csv")
    assert len(traj) == 120 and traj.meta["scenario"] == "step-steer-20"
    m = json.loads((out / "metrics.json").read_text())
    assert m["metrics"]["stable"] is True
    assert (out / "figures" / "run.png").stat().st_size > 10_000
    assert "stable" in capsys.readouterr().out


def test_run_a_scenario_file(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text('name = "mine"\nsteps = 8\n[steer]\nkind = "constant"\nangle_deg = 1.0\n')
    assert main(["run", str(p), "--out", str(tmp_path / "o"), "-q", "--no-figure"]) == 0
    assert Trajectory.from_csv(tmp_path / "o" / "trajectory.csv").meta["scenario"] == "mine"


@pytest.mark.parametrize("argv,expect", [
    (["run", "step-steer", "--out", "x"], "unknown scenario 'step-steer' (did you mean 'step-steer-20'?)"),
    (["run", "step-steer-20", "--controller", "pasive", "--out", "x"],
     "unknown controller 'pasive' (did you mean 'passive'?); known: passive"),
])
def test_unknown_names_exit_2_with_one_line(argv, expect, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert expect in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_bad_scenario_file_exits_2_without_traceback(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('name = "bad"\nsteps = 10\n[road]\nmu = 3.0\n')
    r = subprocess.run([sys.executable, "-m", "mmftc.cli", "run", str(p), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "road.mu" in r.stderr and "Traceback" not in r.stderr


def test_listings(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "left-turn-modes-20" in out and "step-steer-20" in out
    assert main(["controllers"]) == 0
    assert "passive" in capsys.readouterr().out


def test_robustness_command(tmp_path, capsys):
    assert main(["robustness", "--speeds", "20", "--json", str(tmp_path / "r.json")]) == 0
    out = capsys.readouterr().out
    assert out.count(" yes") == 8
    rows = json.loads((tmp_path / "r.json").read_text())
    assert len(rows) == 8 and all(r["robust"] for r in rows)
    assert main(["robustness", "--speeds", "fast"]) == 2


def test_modes_command(tmp_path, capsys):
    assert main(["modes", "--out", str(tmp_path), "--controllers", "passive", "--onset", "1.0",
                 "--duration", "2.0", "-q"]) == 0
    rows = json.loads((tmp_path / "modes.json").read_text())
    assert [r["mode"] for r in rows] == list(range(1, 9))
    assert "| 8 |" in (tmp_path / "modes.md").read_text()
    assert main(["modes", "--out", str(tmp_path), "--controllers", "orcale"]) == 2
    assert "did you mean 'oracle'" in capsys.readouterr().err


def test_bench_refuses_too_few_repeats():
    # the bench itself runs in benchmarks/bench_command.py (speed is not measured by the suite);
    # the peers' answers are checked in test_peers.py and test_fuzzy.py
    assert main(["bench", "--repeat", "1"]) == 2


def test_the_bench_start_and_campaign_measurements_run(tmp_path):
    """Not a timing test: the mechanisms of `mmftc bench`'s cold/warm start (a child process with
    its own empty numba cache, its CPU time) and campaign speed-up (a campaign on 1 and 2 local
    workers, each in a fresh process), on a command and a campaign that take seconds."""
    from mmftc.bench import campaign_speedup, start_cpu
    res = start_cpu(("scenarios",))
    assert res["cold_start_cpu_s"] > 0 and res["warm_start_cpu_s"] > 0
    assert res["cold_start_compiled_functions"] == 0 and res["start_command"] == "mmftc scenarios"
    tiny = """name = "bench-tiny"
controllers = ["passive"]
[[families]]
name = "tiny"
scenarios = ["step-steer-20"]
duration = 0.5
[[families.faults]]
kind = "mode"
mode = [2, 4]
onset = [0.2]
"""
    res = campaign_speedup(2, tiny)
    assert res["campaign_subset_runs"] == 3 and set(res["campaign_wall_s_by_workers"]) == {"1", "2"}
    assert res["campaign_speedup_2_workers"] > 0


def test_run_of_a_path_following_scenario_draws_the_track_and_prints_the_criteria(tmp_path, capsys):
    out = tmp_path / "dlc"
    assert main(["run", "iso3888-2-40kmh-mode2", "--controller", "mmftcs", "--out", str(out), "-q"]) == 0
    assert (out / "figures" / "path.png").stat().st_size > 10_000
    m = json.loads((out / "metrics.json").read_text())
    assert m["criteria"]["dlc_passes"] is True and m["criteria"]["dlc_cone_violation_m"] == 0.0
    assert "dlc_passes True" in capsys.readouterr().out


def test_residual_features_are_measured_with_the_oracle_only(tmp_path, capsys):
    """The rule has one home (``recognizer.modeset.feature_controller``); the commands, the
    calibration and the recognition study all say it."""
    from mmftc.calibration import Calibration
    from mmftc.recognizer.modeset import FEATURE_CONTROLLERS, feature_controller
    from mmftc.recognizer.recognizer import ResidualFuzzyRecognizer
    from mmftc.studies import recognition_study

    assert FEATURE_CONTROLLERS == {"residual": "oracle", "tracking": "mpc"}
    assert feature_controller("residual") == "oracle" and feature_controller("tracking") == "mpc"
    assert feature_controller("tracking", "passive") == "passive"
    for argv in (["modeset", "--out", str(tmp_path / "m.json"), "--controller", "mpc"],
                 ["recognition", "--out", str(tmp_path / "r"), "--controller", "mpc"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "--controller = 'mpc' is not allowed with the residual features" in err and "'oracle'" in err
    with pytest.raises(ValueError, match="Calibration.controller = 'mpc'"):
        Calibration(controller="mpc")
    assert Calibration().controller == "oracle" and Calibration(features="tracking").controller == "mpc"
    with pytest.raises(ValueError, match="controller = 'mpc' is not allowed with the residual features"):
        recognition_study(ResidualFuzzyRecognizer.from_modeset(), "mpc")


def test_bench_can_skip_the_child_process_measurements(monkeypatch, capsys):
    """--no-campaign and --no-cold-start reach run_bench (here a stand-in that records them)."""
    import mmftc.bench as b
    seen = {}

    def fake(repeat, quick=False, campaign=None, cold_start=True):
        seen.update(repeat=repeat, quick=quick, campaign=campaign, cold_start=cold_start)
        return {"campaign_speedup_2_workers": None}

    monkeypatch.setattr(b, "run_bench", fake)
    assert main(["bench", "--no-campaign", "--no-cold-start", "--repeat", "5"]) == 0
    assert seen == {"repeat": 5, "quick": False, "campaign": False, "cold_start": False}
    assert main(["bench", "--repeat", "5"]) == 0
    assert seen["campaign"] is None and seen["cold_start"] is True
