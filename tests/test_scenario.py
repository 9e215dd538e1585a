"""Scenario files: the shipped ones load, bad ones are rejected with messages that name the field."""

import math

import numpy as np

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mmftc.errors import UserInputError
from mmftc.sim.scenario import load_scenario, parse_scenario, shipped_scenarios

BASE = {"name": "t", "steps": 10}


def test_every_shipped_scenario_loads_and_describes_itself():
    names = shipped_scenarios()
    assert {"step-steer-20", "left-turn-modes-20", "sine-steer-20", "single-wheel-stuck-20"} <= set(names)
    for n, desc in names.items():
        sc = load_scenario(n)
        assert sc.name == n and desc and sc.n_steps > 0


def test_left_turn_modes_timeline():
    sc = load_scenario("left-turn-modes-20")
    modes = [sc.faults.modes.mode_at(k * sc.Ts) for k in (0, 29, 30, 59, 60, 99, 100, 119, 120, 159)]
    assert modes == [8, 8, 1, 1, 4, 4, 2, 2, 7, 7]


def test_handwheel_unit_divides_by_the_steering_ratio():
    sc = parse_scenario({**BASE, "steer": {"kind": "constant", "angle_deg": 32.0, "unit": "handwheel"}})
    assert sc.driver_steer(1.0) == pytest.approx(math.radians(2.0))


def test_mu_table():
    sc = parse_scenario({**BASE, "road": {"mu_table": [[0.0, 1.0], [2.0, 0.3]]}})
    assert sc.mu(1.9)[0] == 1.0 and sc.mu(2.0)[0] == 0.3


@pytest.mark.parametrize("data,expect", [
    ({"steps": 10}, "name"),
    ({**BASE, "Ts": -0.05}, "Ts"),
    ({**BASE, "duration": 3.0}, "exactly one of steps and duration"),
    ({**BASE, "speed": {"initial": -3}}, "speed.initial"),
    ({**BASE, "road": {"mu": 2.0}}, "road.mu"),
    ({**BASE, "road": {"mu": 0.5, "mu_table": [[0, 1]]}}, "mu or mu_table"),
    ({**BASE, "steer": {"kind": "zigzag"}}, "steer.kind"),
    ({**BASE, "steer": {"kind": "sine"}}, "needs frequency"),
    ({**BASE, "steer": {"kind": "constant", "angel_deg": 1}}, "steer.angel_deg: is not a known field"),
    ({**BASE, "vehicle": {"preset": "sportscar"}}, "unknown vehicle preset 'sportscar'"),
    ({**BASE, "vehicle": {"surface": "gravel"}}, "unknown surface 'gravel'"),
    ({**BASE, "vehicle": {"body": {"m": -5}}}, "VehicleParams.m = -5"),
    ({**BASE, "vehicle": {"body": {"mass": 1500}}}, "vehicle.body.mass is not a field"),
    ({**BASE, "modes": [{"start": 0, "mode": 9}]}, "modes.0.mode"),
    ({**BASE, "modes": [{"start": 0.2, "mode": 2}]}, "must start at 0"),
    ({**BASE, "faults": [{"actuators": ["T_fx"], "kind": "offset"}]}, "unknown actuator 'T_fx'"),
    ({**BASE, "road": {"mu_right": 2.0}}, "road.mu_right"),
    ({**BASE, "sensors": {"gamma": -0.1}}, "sensors.gamma"),
    ({**BASE, "sensors": {"seed": 1, "yaw": 0.1}}, "sensors.yaw: is not a known field"),
    ({**BASE, "faults": [{"actuators": "T_fl", "kind": "loss_of_effectiveness", "sigma": 1.2}]}, "faults.0.sigma"),
    ({**BASE, "faults": [{"actuators": "T_fl", "kind": "offset", "delta": 1, "start": 0, "end": 2},
                         {"actuators": "motors", "kind": "offset", "delta": 1, "start": 0.2}]}, "overlaps on T_fl"),
])
def test_bad_scenarios_are_rejected_naming_the_field(data, expect):
    with pytest.raises(UserInputError) as e:
        parse_scenario(data)
    assert expect in str(e.value)


def test_bad_files(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("name = 't'\nsteps = [1,\n")
    with pytest.raises(UserInputError, match="not valid TOML"):
        load_scenario(str(p))
    with pytest.raises(UserInputError, match="cannot read"):
        load_scenario(str(tmp_path / "missing.toml"))
    with pytest.raises(UserInputError, match="did you mean 'step-steer-20'"):
        load_scenario("step-steer")


_json = st.recursive(st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=5),
                     lambda ch: st.lists(ch, max_size=3) | st.dictionaries(st.text(max_size=8), ch, max_size=3),
                     max_leaves=8)
_keys = st.sampled_from(["name", "steps", "Ts", "duration", "speed", "road", "steer", "modes", "faults",
                         "vehicle", "description", "sensors", "extra"])


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(_keys, _json, max_size=6))
def test_no_generated_scenario_crashes_the_loader(data):
    try:
        parse_scenario(data)
    except UserInputError:
        pass


def test_sine_with_dwell_shape():
    from mmftc.sim.manoeuvres import SineWithDwell
    m = SineWithDwell(0.1, 0.7, 0.5, 0.5)
    T = 1 / 0.7
    assert m(0.49) == 0.0 and m(0.5) == 0.0
    assert m(0.5 + T / 4) == pytest.approx(0.1)                 # first peak
    assert m(0.5 + T / 2) == pytest.approx(0.0, abs=1e-12)      # the reversal
    for t in (0.5 + 0.75 * T + 0.01, 0.5 + 0.75 * T + 0.49):
        assert m(t) == pytest.approx(-0.1)                      # the dwell
    assert m(m.completion - 1e-6) == pytest.approx(0.0, abs=1e-5)
    assert m(m.completion + 0.01) == 0.0
    assert m.completion == pytest.approx(0.5 + T + 0.5)


def test_sine_with_dwell_criteria_known_answer():
    """A made-up record with a known yaw-rate trace and path."""
    from mmftc.sim.manoeuvres import SineWithDwell
    from mmftc.sim.metrics import sine_with_dwell_criteria
    from mmftc.sim.trajectory import Trajectory
    m = SineWithDwell(0.05, 0.7, 0.5, 0.5)
    t = np.arange(0, 6.0, 0.05)
    cos = m.completion
    g = np.where(t < m.reversal, 0.2, -0.5)                       # second-lobe peak -0.5
    g = np.where(t >= cos + 0.9, -0.1, g)                         # 1.00 s after COS: -0.1 -> ratio 0.2
    g = np.where(t >= cos + 1.5, -0.05, g)                        # 1.75 s after COS: ratio 0.1
    Y = np.where(t >= 0.5, 2.0 * (t - 0.5), 0.0)                  # 2 m/s sideways: 2.14 m at 1.07 s
    traj = Trajectory({"t": t, "gamma": g, "X": 20 * t, "Y": Y, "psi": np.zeros_like(t)})
    c = sine_with_dwell_criteria(traj, m)
    assert c["yaw_rate_peak"] == pytest.approx(-0.5)
    assert c["yaw_rate_ratio_1_00"] == pytest.approx(0.2)
    assert c["yaw_rate_ratio_1_75"] == pytest.approx(0.1)
    assert c["lateral_displacement_1_07"] == pytest.approx(2.14)
    assert c["passes"] is True


def test_the_shipped_sine_with_dwell_passes_with_the_passive_car():
    from mmftc.control.baselines import PassiveController
    from mmftc.sim.loop import simulate
    from mmftc.sim.metrics import sine_with_dwell_criteria
    sc = load_scenario("sine-with-dwell-80kmh")
    assert sc.driver_steer(0.5 + 0.25 / 0.7) == pytest.approx(math.radians(85.0 / 16.0))
    c = sine_with_dwell_criteria(simulate(sc, PassiveController(sc.vehicle, sc.Ts)), sc.steer)
    assert c["passes"] and c["yaw_rate_ratio_1_00"] < 0.35 and c["lateral_displacement_1_07"] > 1.83


def test_sine_with_dwell_criteria_of_a_car_that_does_not_turn():
    """Found by the 1674-run campaign: a dead front steer gives no yaw rate at all; the ratios
    are undefined (None), and the test is failed, not a division by zero."""
    from mmftc.sim.manoeuvres import SineWithDwell
    from mmftc.sim.metrics import sine_with_dwell_criteria
    from mmftc.sim.trajectory import Trajectory
    m = SineWithDwell(0.05, 0.7, 0.5, 0.5)
    t = np.arange(0, 6.0, 0.05)
    z = np.zeros_like(t)
    c = sine_with_dwell_criteria(Trajectory({"t": t, "gamma": z, "X": 20 * t, "Y": z, "psi": z}), m)
    assert c["yaw_rate_ratio_1_00"] is None and c["yaw_rate_ratio_1_75"] is None
    assert c["passes"] is False and c["lateral_displacement_1_07"] == 0.0
