"""Scenario files: the shipped ones load, bad ones are rejected with messages that name the field."""

import math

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
    ({**BASE, "modes": [{"start": 1.0, "mode": 2}]}, "must start at 0"),
    ({**BASE, "faults": [{"actuators": ["T_fx"], "kind": "offset"}]}, "unknown actuator 'T_fx'"),
    ({**BASE, "road": {"mu_right": 2.0}}, "road.mu_right"),
    ({**BASE, "sensors": {"gamma": -0.1}}, "sensors.gamma"),
    ({**BASE, "sensors": {"seed": 1, "yaw": 0.1}}, "sensors.yaw: is not a known field"),
    ({**BASE, "faults": [{"actuators": "T_fl", "kind": "loss_of_effectiveness", "sigma": 1.2}]}, "faults.0.sigma"),
    ({**BASE, "faults": [{"actuators": "T_fl", "kind": "offset", "delta": 1, "start": 0, "end": 2},
                         {"actuators": "motors", "kind": "offset", "delta": 1, "start": 1}]}, "overlaps on T_fl"),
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
