"""The campaign keys of how a controller acts on evidence (summary.EVIDENCE_KEYS), the run metrics
they read (torque_step_max, false_detection_share under every sensor set), and the state_noise
axis of the transients campaign."""

import numpy as np
import pytest

from mmftc.campaign import expand, parse_campaign
from mmftc.campaign.summary import evidence_stats, summarise
from mmftc.control.registry import make_controller
from mmftc.sim.loop import simulate
from mmftc.sim.metrics import run_metrics
from mmftc.sim.scenario import parse_scenario, read_toml, shipped_dir


def _row(c, key, kind="mode", **m):
    return {"controller": c, "family": "f", "scenario_key": key, "fault_kind": kind, "fault_actuators": None,
            "fault_magnitude": None, "fault_onset": 1.0, "mode": 2 if kind == "mode" else 8, "status": "ok", **m}


def test_the_evidence_keys_are_the_paired_ratios():
    rows = []
    for key, (mpc_pk, own_pk, mpc_rms, own_rms, fo_step, own_step) in {
            "a": (0.10, 0.05, 0.02, 0.01, 100.0, 150.0),
            "b": (0.10, 0.12, 0.02, 0.03, 200.0, 100.0),
            "c": (0.20, 0.20, 0.04, 0.01, 0.5, 900.0)}.items():     # fault-oracle's step below the floor: left out
        rows.append(_row("mpc", key, yaw_rate_error_max=mpc_pk, yaw_rate_error_rms=mpc_rms, torque_step_max=50.0))
        rows.append(_row("fault-oracle", key, yaw_rate_error_max=mpc_pk, yaw_rate_error_rms=mpc_rms,
                         torque_step_max=fo_step))
        rows.append(_row("mmftcs", key, yaw_rate_error_max=own_pk, yaw_rate_error_rms=own_rms,
                         torque_step_max=own_step))
    rows += [_row("mmftcs", "free1", kind="none", false_detection_share=0.0),
             _row("mmftcs", "free2", kind="none", false_detection_share=0.04),
             _row("mpc", "free1", kind="none", false_detection_share=None)]
    ev = evidence_stats(rows)["mmftcs"]
    assert ev["peak_ratio_vs_mpc"]["max"] == pytest.approx(1.2)
    assert ev["peak_ratio_vs_mpc"]["p50"] == pytest.approx(1.0)
    assert ev["torque_step_ratio_vs_fault_oracle"]["p50"] == pytest.approx(np.median([1.5, 0.5]))
    assert ev["yaw_rms_beats_mpc_share"] == pytest.approx(2 / 3)
    assert ev["false_detection_share"] == {"p50": pytest.approx(0.02), "max": pytest.approx(0.04)}
    assert evidence_stats(rows)["mpc"]["false_detection_share"] is None
    s = summarise(rows, "x")
    assert s["controllers"]["mmftcs"]["yaw_rms_beats_mpc_share"] == pytest.approx(2 / 3)
    assert s["by_family"]["f"]["mmftcs"]["peak_ratio_vs_mpc"]["max"] == pytest.approx(1.2)


def test_run_metrics_have_the_torque_step_and_false_detections_under_ideal_sensors():
    d = read_toml(shipped_dir() / "step-steer-20.toml")
    d["duration"] = 1.0
    sc = parse_scenario(d)
    tr = simulate(sc, make_controller("mmftcs", sc.vehicle, sc.Ts))
    m = run_metrics(tr)
    T = tr.matrix([f"u_T_{w}" for w in ("fl", "fr", "rl", "rr")])
    assert m["torque_step_max"] == pytest.approx(float(np.abs(np.diff(T, axis=0)).max()))
    assert m["false_detection_share"] is not None and 0.0 <= m["false_detection_share"] <= 1.0
    assert run_metrics(simulate(sc, make_controller("passive", sc.vehicle, sc.Ts)))["false_detection_share"] is None


def test_the_state_noise_axis_gives_test2_noises_sensors():
    spec = parse_campaign({"name": "n", "controllers": ["mpc"], "fault_free_twins": False, "families": [
        {"name": "f", "scenarios": ["test2-noise"], "duration": 1.0, "state_noise": [False, True],
         "faults": [{"kind": "none"}]}]})
    runs = expand(spec)
    noisy = next(r for r in runs if r.params["state_noise"])
    quiet = next(r for r in runs if not r.params["state_noise"])
    want = dict(read_toml(shipped_dir() / "test2-noise.toml")["sensors"])
    assert noisy.scenario["sensors"] == want and "sensors" not in quiet.scenario


@pytest.mark.parametrize("structure", ["joint", "decoupled"])
def test_the_offset_noise_std_is_what_the_observer_makes_of_the_noise(structure):
    """StuckFaultObserver.offset_noise_std against a Monte Carlo of the observer's update itself:
    x(k-1) and x(k) with Gaussian noise, the raw offset it estimates (both least-squares structures)."""
    from mmftc.control.lqr_mpc import step_model
    from mmftc.sim.build import controller_for
    sc = parse_scenario({**read_toml(shipped_dir() / "step-steer-20.toml"), "duration": 0.1})
    bank = controller_for("mmftcs", sc, observer_structure=structure).bank
    obs = bank.observer
    m = step_model(np.zeros(8), 20.0, bank.static_params(1.0), sc.Ts)
    std = np.array([0.001, 0.002, 0.001, 0.001, 0.002, 0.002, 0.002, 0.002])
    sd = obs.offset_noise_std(m, std)
    rng = np.random.default_rng(0)
    xi0, u = np.zeros(8), np.zeros(6)
    x1 = m.Phi @ xi0 + m.g + (m.B_xi + obs.S) @ u            # the noiseless next state
    raws = []
    for _ in range(4000):
        st = obs.record(obs.initial_state(), xi0 + rng.standard_normal(8) * std, m, u)
        raws.append(obs.update(st, x1 + rng.standard_normal(8) * std).delta_raw)
    np.testing.assert_allclose(np.std(raws, axis=0), sd, rtol=0.08)


def test_noisy_states_are_not_read_as_faults():
    """test2-noise: the residual scales widened to the noise (docs/recognizer.md, "Noisy states")."""
    from mmftc.sim.build import controller_for
    from mmftc.sim.metrics import compute_metrics, false_detection_share
    from mmftc.sim.scenario import load_scenario
    sc = load_scenario("test2-noise")
    tr = simulate(sc, controller_for("mmftcs", sc))
    assert compute_metrics(tr)["mode_accuracy"] >= 0.9 and false_detection_share(tr) <= 0.02


def test_widened_scales_keep_the_cars_actuators():
    """with_noise_scale kept the scales but dropped the ``actuated`` flags, so a front-steer-only
    car under production sensors counted its absent rear steer again (issue 30's bug)."""
    from mmftc.recognizer.residual import EstimatingRecognizer, ResidualRecognizer
    flags = (True, False, True, True, True, True)
    assert EstimatingRecognizer(actuated=flags).with_noise_scale((2, 1.5)).actuated == flags
    assert ResidualRecognizer(actuated=flags).with_noise_scale((2, 1.5)).actuated == flags


def test_the_version_is_written_once():
    import importlib.metadata
    import tomllib
    from pathlib import Path

    import mmftc
    project = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]
    assert "version" not in project and "version" in project["dynamic"]
    assert importlib.metadata.version("mmftc") == mmftc.__version__
