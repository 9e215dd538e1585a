"""Actuation delay: the loop's delay line, the scenario and campaign fields, the LQR-MPCs'
compensation on every solve path, and the command line (docs/controllers.md, "Actuation delay")."""

import numpy as np
import pytest

from mmftc._jit import set_compiled
from mmftc.campaign import expand, parse_campaign
from mmftc.cli import main
from mmftc.control.lqr_mpc import StepModel, applied_commands, in_flight_commands, predict_over_delay
from mmftc.control.registry import make_controller
from mmftc.errors import UserInputError
from mmftc.sim.build import controller_for
from mmftc.sim.loop import DelayLine, simulate
from mmftc.sim.metrics import compute_metrics
from mmftc.sim.scenario import parse_scenario, read_toml, shipped_dir


def _step(duration=2.0, **more):
    d = read_toml(shipped_dir() / "step-steer-20.toml")
    d["duration"] = duration
    d.update(more)
    return d


def test_the_delay_line_hands_each_actuator_its_command_k_periods_old():
    init = np.array([0.0, 0.0, 30.0, 30.0, 30.0, 30.0])
    line = DelayLine((1, 1, 2, 2, 2, 2), init)
    u = [np.full(6, float(i + 1)) for i in range(4)]
    out = [line.push(c) for c in u]
    np.testing.assert_array_equal(out[0], init)                       # nothing has arrived yet
    np.testing.assert_array_equal(out[1], [1, 1, 30, 30, 30, 30])     # steers: u(0); motors: still the hold
    np.testing.assert_array_equal(out[2], [2, 2, 1, 1, 1, 1])
    np.testing.assert_array_equal(out[3], [3, 3, 2, 2, 2, 2])
    line.reset()
    np.testing.assert_array_equal(line.push(u[0]), init)
    passthrough = DelayLine((0,) * 6, init)
    assert passthrough.push(u[2]) is u[2]


def test_the_commands_in_flight_and_the_ones_applied():
    sent = tuple(np.full(6, float(i)) for i in range(3))      # u(k-3), u(k-2), u(k-1) = 0, 1, 2
    np.testing.assert_array_equal(in_flight_commands(sent, (2,) * 6), [[1] * 6, [2] * 6])
    np.testing.assert_array_equal(applied_commands(sent, (2,) * 6), [0] * 6)          # over k-1..k: u(k-3)
    np.testing.assert_array_equal(applied_commands(sent, (2,) * 6, np.full(6, 9.0)), [1] * 6)   # over k..k+1
    mixed = (0, 0, 2, 2, 2, 2)
    # a steer without delay gets the new command at once: in flight, u(k-1) held stands for it
    np.testing.assert_array_equal(in_flight_commands(sent, mixed), [[2, 2, 1, 1, 1, 1], [2, 2, 2, 2, 2, 2]])
    np.testing.assert_array_equal(applied_commands(sent, mixed, np.full(6, 9.0)), [9, 9, 1, 1, 1, 1])


def test_the_prediction_over_the_delay_is_the_step_model_stepped():
    rng = np.random.default_rng(3)
    m = StepModel(Phi=np.eye(8) * 0.9 + 0.01 * rng.standard_normal((8, 8)), B_xi=rng.standard_normal((8, 6)),
                  g=rng.standard_normal(8), v=20.0)
    xi0, cmds = rng.standard_normal(8), rng.standard_normal((2, 6))
    xi, steer = predict_over_delay(m, xi0, np.zeros(2), cmds)
    by_hand = m.Phi @ (m.Phi @ xi0 + m.B_xi @ cmds[0] + m.g) + m.B_xi @ cmds[1] + m.g
    np.testing.assert_allclose(xi, by_hand, rtol=1e-12)
    np.testing.assert_array_equal(steer, cmds[1][:2])
    # a belief: a stuck front steer delivers its value whatever is commanded; the rate limit holds
    sig, dl = np.r_[0.0, np.ones(5)], np.r_[0.3, np.zeros(5)]
    xi_b, steer_b = predict_over_delay(m, xi0, np.zeros(2), cmds, sig, dl, np.full(6, 10.0), np.array([0.1, 0.1]))
    w0 = sig * cmds[0] + dl
    w0[:2] = np.clip(w0[:2], -0.1, 0.1)
    assert steer_b[0] == pytest.approx(0.2)            # 0.3 reached at 0.1 per period
    np.testing.assert_allclose(xi_b, m.Phi @ (m.Phi @ xi0 + m.B_xi @ w0 + m.g) + m.B_xi @ np.r_[
        0.2, np.clip(cmds[1][1], w0[1] - 0.1, w0[1] + 0.1), cmds[1][2:]] + m.g, rtol=1e-12)


@pytest.mark.parametrize("value", [-1, 6, 1.5, float("nan"), "1", True])
def test_a_bad_delay_names_the_field_and_the_range(value):
    for field in ("delay_steps", "steer_delay_steps", "motor_delay_steps"):
        with pytest.raises(UserInputError, match=rf"actuators\.{field}: must be an integer in 0\.\.5"):
            parse_scenario(_step(actuators={field: value}))


def test_a_bad_delay_on_the_command_line_is_exit_2_in_one_line(tmp_path, capsys):
    f = tmp_path / "d.toml"
    f.write_text((shipped_dir() / "step-steer-20.toml").read_text() + "\n[actuators]\ndelay_steps = 7\n")
    assert main(["run", str(f), "--controller", "mpc", "--out", str(tmp_path / "o"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "actuators.delay_steps" in err and "0..5" in err and len(err.splitlines()) == 1
    for argv in (["--delay-steps", "-1"], ["--delay-steps", "6"], ["--delay-steps", "x"], ["--delay-steps", "1.5"]):
        with pytest.raises(SystemExit) if argv[1] in ("x", "1.5") else _no_raise():
            rc = main(["paper", "--out", str(tmp_path / "p"), "--steps", "2", *argv])
            assert rc == 2
        err = capsys.readouterr().err.strip()
        assert "--delay-steps" in err and "0..5" in err
    assert main(["run", "step-steer-20", "--controller", "mpc", "--set", "delay_steps=6",
                 "--out", str(tmp_path / "o2"), "-q"]) == 2
    assert "delay_steps" in capsys.readouterr().err


class _no_raise:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


def test_controller_for_matches_the_scenario_and_a_mismatch_is_recorded():
    sc = parse_scenario(_step(duration=0.3, actuators={"delay_steps": 2}))
    assert controller_for("mmftcs", sc).delay_steps == 2
    assert controller_for("mpc", sc, delay_steps=0).delay_steps == 0
    split = parse_scenario(_step(duration=0.3, actuators={"steer_delay_steps": 1, "motor_delay_steps": 3}))
    assert controller_for("mpc", split).delay_steps == (1, 1, 3, 3, 3, 3)
    assert controller_for("passive", sc).name == "passive"          # a controller without the parameter
    meta = simulate(sc, controller_for("mpc", sc, delay_steps=1)).meta
    assert meta["delay_steps"] == 2 and meta["controller_delay_steps"] == 1 and meta["delay_mismatch"] is True
    plain = simulate(parse_scenario(_step(duration=0.3)), make_controller("mpc", sc.vehicle, sc.Ts)).meta
    assert "delay_steps" not in plain           # a run without delay has the metadata it always had


def test_what_the_actuators_deliver_is_the_delayed_command():
    sc = parse_scenario(_step(duration=1.0, actuators={"delay_steps": 2}))
    tr = simulate(sc, make_controller("passive", sc.vehicle, sc.Ts))
    u, act = tr["u_delta_f"], tr["act_delta_f"]
    k = int(np.argmax(u > 0))
    assert k > 0 and np.all(act[:k + 2] == 0.0)
    np.testing.assert_allclose(act[2:], u[:-2], rtol=0, atol=1e-15)     # within the steer's rate limit


def test_every_solve_path_gives_one_command_under_a_delay():
    """The reference numpy path, the condensed QP and the Riccati path agree under a delay, with a
    fault believed (the in-flight commands delivered as the belief says)."""
    d = _step(duration=1.5, actuators={"delay_steps": 2})
    d["modes"] = [{"start": 0.0, "mode": 8}, {"start": 0.8, "mode": 2}]
    sc = parse_scenario(d)
    runs = {}
    for compiled, method in ((False, "condensed"), (True, "condensed"), (True, "riccati")):
        with set_compiled(compiled):
            runs[compiled, method] = simulate(sc, make_controller("mmftcs", sc.vehicle, sc.Ts, delay_steps=2,
                                                                  qp_method=method, horizon=3))
    ref = runs[False, "condensed"]
    for key, tr in runs.items():
        for n in ("u_delta_f", "u_delta_r", "u_T_fl", "u_T_rr", "gamma"):
            np.testing.assert_allclose(tr[n], ref[n], rtol=1e-7, atol=1e-8, err_msg=f"{key} {n}")


def test_compensation_undoes_what_a_delay_does_to_the_lqr_mpcs():
    """One period of delay, not compensated, makes the MMFTCS track ~4x worse than told of it; the
    prediction over the commands in flight brings it back to the single MPC's with the same delay
    (docs/controllers.md: what remains is the periods nothing can act in)."""
    sc = parse_scenario(_step(duration=3.0, actuators={"delay_steps": 1}))
    rms = {}
    for name, told in (("mmftcs", 0), ("mmftcs", 1), ("mpc", 1)):
        m = compute_metrics(simulate(sc, make_controller(name, sc.vehicle, sc.Ts, delay_steps=told)))
        assert m["stable"]
        rms[name, told] = m["yaw_rate_error_rms"]
    assert rms["mmftcs", 0] > 3 * rms["mmftcs", 1]
    assert rms["mmftcs", 1] <= 1.001 * rms["mpc", 1]


def test_the_campaign_axis_puts_the_delay_in_each_run():
    spec = parse_campaign({"name": "d", "controllers": ["mpc"], "families": [
        {"name": "f", "scenarios": ["step-steer-20"], "duration": 1.0, "delay_steps": [0, 1, 3]}]})
    runs = expand(spec)
    assert sorted({r.params["delay_steps"] for r in runs}) == [0, 1, 3]
    assert all(r.scenario["actuators"]["delay_steps"] == r.params["delay_steps"] for r in runs)
    with pytest.raises(UserInputError, match="delay_steps 6 is not allowed: must be an integer in 0..5"):
        parse_campaign({"name": "d", "controllers": ["mpc"], "families": [
            {"name": "f", "scenarios": ["step-steer-20"], "delay_steps": [6]}]})


def test_the_supervisors_torque_step_is_spread_over_the_delay():
    """A wheel torque may move by torque_step x what its tyre passes on per sample, divided by 1 + K
    under a delay of K periods (its slip answers the step K periods after the prediction)."""
    from types import SimpleNamespace
    from mmftc.control.base import Observation
    veh = parse_scenario(_step(duration=0.3)).vehicle
    umax = np.r_[np.full(8, 1e3), np.full(4, 400.0)]
    obs = Observation(k=0, t=0.0, x=np.zeros(8), ref=np.zeros(8), v=20.0, v_ref=20.0, delta_driver=0.0, mu=1.0,
                      u_prev=np.zeros(6), ax=0.0, ay=0.0)
    for K, room in ((0, 400.0), (1, 200.0), (3, 100.0)):
        c = make_controller("mmftcs", veh, 0.05, delay_steps=K)
        info = {}
        u = c._torque_step(np.r_[0.0, 0.0, 1000.0, -1000.0, 50.0, 0.0], obs, SimpleNamespace(umax=umax), info)
        np.testing.assert_allclose(u[2:], [room, -room, 50.0, 0.0])
        assert info["supervisor_torque_step_limited"] == 1.0


def test_fault_costs_are_paired_within_one_delay():
    """Runs that differ only in delay_steps are different scenarios: each controller's fault cost
    is compared with mpc's at the same delay (their scenario_key differs), never across."""
    from mmftc.campaign.summary import fault_cost_ratios
    rows = []
    for key, mpc_cost, own in (("d0", 0.01, 0.002), ("d1", 0.04, 0.02)):
        for c, cost in (("mpc", mpc_cost), ("mmftcs", own)):
            rows.append({"controller": c, "family": "f", "scenario": "s", "speed": 20.0, "mu": None, "seed": None,
                         "scenario_key": key, "fault_kind": "mode", "fault_actuators": None, "fault_magnitude": None,
                         "fault_onset": 1.0, "mode": 2, "fault_cost_rms": cost})
    np.testing.assert_allclose(sorted(fault_cost_ratios(rows)["mmftcs"]), [0.2, 0.5])
