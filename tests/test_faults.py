"""The fault model (eq. 9), schedules, typical modes, and fault injection in the closed loop."""

import math

import numpy as np
import pytest

from mmftc.control.baselines import PassiveController
from mmftc.errors import UnknownNameError, UserInputError
from mmftc.faults import (MOTOR_STUCK_DELTA, STEER_STUCK_DELTA, TYPICAL_MODES, ActuatorFault,
                          FaultEvent, FaultPlan, FaultSchedule, ModeSchedule, classify,
                          loss_of_effectiveness, offset, resolve_actuators, stuck)
from mmftc.params import ACTUATORS
from mmftc.sim.loop import simulate
from mmftc.sim.scenario import parse_scenario


def test_eq9_apply():
    f = ActuatorFault(sigma=(0.5, 1, 1, 0.1, 1, 0), delta=(0, 0.01, 0, 0, 300, 42))
    u = np.array([0.02, 0.01, 100, 200, 300, 400])
    np.testing.assert_allclose(f.apply(u), [0.01, 0.02, 100, 20, 600, 42])


@pytest.mark.parametrize("sigma", [-0.1, 1.5, float("nan")])
def test_sigma_outside_unit_interval_is_an_error(sigma):
    with pytest.raises(ValueError, match=r"sigma.*\[0, 1\]"):
        ActuatorFault(sigma=(sigma, 1, 1, 1, 1, 1))
    with pytest.raises(ValueError, match=r"sigma.*\[0, 1\]"):
        loss_of_effectiveness("T_fl", sigma)


def test_unknown_actuator_names_the_known_ones():
    with pytest.raises(UnknownNameError) as e:
        resolve_actuators(["T_fll"])
    assert "did you mean 'T_fl'" in str(e.value) and "delta_f" in str(e.value) and "motors" in str(e.value)
    assert resolve_actuators("motors") == (2, 3, 4, 5)
    assert resolve_actuators(["steer"]) == (0, 1)


def test_overlapping_schedule_is_an_error():
    with pytest.raises(UserInputError, match="overlaps on T_fr"):
        FaultSchedule((offset(["T_fl", "T_fr"], 10, 1.0, 3.0), loss_of_effectiveness("T_fr", 0.5, 2.0)))
    with pytest.raises(UserInputError, match="overlaps"):
        FaultSchedule((stuck("delta_f", 0.0, 1.0), offset("steer", 0.01, 5.0)))  # open end overlaps
    # back to back is fine; end is exclusive
    s = FaultSchedule((offset("T_fl", 10, 1.0, 2.0), loss_of_effectiveness("T_fl", 0.5, 2.0, 3.0)))
    assert s.fault_at(1.999).delta[2] == 10 and s.fault_at(2.0).delta[2] == 0
    assert s.fault_at(2.0).sigma[2] == 0.5 and s.fault_at(3.0).is_nominal


def test_event_validation():
    with pytest.raises(ValueError, match="end"):
        FaultEvent((2,), "offset", start=2.0, end=1.0)
    with pytest.raises(UnknownNameError, match="fault kind"):
        FaultEvent((2,), "jammed")
    with pytest.raises(ValueError, match="start"):
        FaultEvent((2,), "offset", start=-1.0)


def test_typical_modes_table2_as_design_reads_it():
    assert set(TYPICAL_MODES) == set(range(1, 9))
    assert math.isclose(MOTOR_STUCK_DELTA, 298.3558, rel_tol=1e-5)
    assert math.isclose(STEER_STUCK_DELTA, 0.0173577, rel_tol=1e-5)
    expect = {  # sigma_steer, delta_steer, sigma_motor, delta_motor
        1: (1, 0, 0.1, 0), 2: (0.5, 0, 1, 0), 3: (0.5, 0, 0.1, 0), 4: (1, 0, 1, MOTOR_STUCK_DELTA),
        5: (1, STEER_STUCK_DELTA, 1, 0), 6: (0.5, 0, 1, MOTOR_STUCK_DELTA),
        7: (1, STEER_STUCK_DELTA, 1, MOTOR_STUCK_DELTA), 8: (1, 0, 1, 0),
    }
    for n, (ss, ds, sm, dm) in expect.items():
        f = TYPICAL_MODES[n].fault()
        assert f.sigma == (ss, ss, sm, sm, sm, sm) and f.delta == (ds, ds, dm, dm, dm, dm)
        assert classify(f) == n
    # steering stuck + motors LoE is merged into mode 5 (Fig. 4); anything else is 0
    merged = ActuatorFault(sigma=(1, 1, 0.1, 0.1, 0.1, 0.1), delta=(STEER_STUCK_DELTA,) * 2 + (0,) * 4)
    assert classify(merged) == 5
    assert classify(ActuatorFault(sigma=(1, 1, 0.5, 1, 1, 1))) == 0


def test_mode_schedule():
    ms = ModeSchedule(((0.0, 8), (1.5, 1), (3.0, 4)))
    assert [ms.mode_at(t) for t in (0, 1.49, 1.5, 2.9, 3.0, 99)] == [8, 8, 1, 1, 4, 4]
    sch = ms.schedule()
    assert sch.fault_at(2.0).sigma[2:] == (0.1,) * 4 and sch.fault_at(2.0).delta[2:] == (0,) * 4
    assert sch.fault_at(3.5).sigma[2:] == (1,) * 4 and sch.fault_at(3.5).delta[2] == MOTOR_STUCK_DELTA
    assert FaultPlan(ms).true_mode(2.0, sch.fault_at(2.0)) == 1
    with pytest.raises(UserInputError, match="must start at 0"):
        ModeSchedule(((1.0, 8),))
    with pytest.raises(UserInputError, match="must increase"):
        ModeSchedule(((0.0, 8), (2.0, 1), (2.0, 3)))
    with pytest.raises(UnknownNameError, match="typical mode"):
        ModeSchedule(((0.0, 9),))
    # a mode's faults and an explicit fault on the same actuator at the same time overlap
    with pytest.raises(UserInputError, match="overlaps"):
        FaultPlan(ModeSchedule(((0.0, 1),)), (offset("T_fl", 5.0),))


def _scenario(fault: dict | None, steer=None):
    d = {"name": "fault-test", "Ts": 0.05, "steps": 30, "speed": {"initial": 20.0},
         "steer": steer or {"kind": "sine", "angle_deg": 1.5, "frequency": 1.0}}
    if fault:
        d["faults"] = [fault]
    return parse_scenario(d)


class _RearSteering(PassiveController):
    """Passive, plus a rear steer opposite to the front (so rear-steer faults have something to act on)."""

    def step(self, obs):
        cmd = super().step(obs)
        u = cmd.u.copy()
        u[1] = -0.3 * u[0]
        return type(cmd)(u=u)


_NOMINAL = {}


def _nominal():
    if "t" not in _NOMINAL:
        sc = _scenario(None)
        _NOMINAL["t"] = simulate(sc, _RearSteering(sc.vehicle, sc.Ts))
    return _NOMINAL["t"]


@pytest.mark.parametrize("actuator", ACTUATORS)
@pytest.mark.parametrize("kind", ["loss_of_effectiveness", "offset", "stuck"])
def test_fault_injection_on_each_actuator(actuator, kind):
    steer = actuator.startswith("delta")
    fault = {"actuators": [actuator], "kind": kind, "start": 0.5}
    if kind == "loss_of_effectiveness":
        fault["sigma"] = 0.5
    elif kind == "offset":
        fault["delta"] = math.radians(0.5) if steer else 150.0
    sc = _scenario(fault)
    traj = simulate(sc, _RearSteering(sc.vehicle, sc.Ts))
    t = traj["t"]
    on = t >= 0.5 - 1e-9
    cmd, act = traj[f"u_{actuator}"], traj[f"act_{actuator}"]
    np.testing.assert_allclose(act[~on], cmd[~on], atol=1e-12)   # nominal before the onset
    if kind == "loss_of_effectiveness":
        np.testing.assert_allclose(act[on], 0.5 * cmd[on], atol=1e-12)
        assert np.all(traj[f"sigma_{actuator}"][on] == 0.5)
    elif kind == "offset":
        np.testing.assert_allclose(act[on], cmd[on] + fault["delta"], atol=1e-12)
    else:
        onset = np.argmax(on)
        np.testing.assert_allclose(act[on], act[onset - 1], atol=1e-12)  # held at its onset value
        assert np.ptp(cmd[on]) > 0 and np.all(traj[f"sigma_{actuator}"][on] == 0.0)
    # only this actuator is faulty
    for other in ACTUATORS:
        if other != actuator:
            np.testing.assert_allclose(traj[f"act_{other}"], traj[f"u_{other}"], atol=1e-12)
    # and the vehicle feels it: the actuator's own slip differs from the nominal run
    nominal = _nominal()
    col = {"delta_f": "alpha_f", "delta_r": "alpha_r"}.get(actuator, f"kappa_{actuator[2:]}")
    assert np.abs(traj[col][on] - nominal[col][on]).max() > (1e-4 if steer else 1e-5)
    assert traj["true_mode"][0] == 8 and traj["true_mode"][-1] == 0  # not a typical mode


def test_stuck_with_a_given_value_and_saturation():
    sc = _scenario({"actuators": ["T_rr"], "kind": "stuck", "value": 5000.0, "start": 0.2})
    traj = simulate(sc, PassiveController(sc.vehicle, sc.Ts))
    on = traj["t"] >= 0.2 - 1e-9
    np.testing.assert_allclose(traj["act_T_rr"][on], sc.vehicle.limits.torque_max)  # physical limit
    assert traj["du_T_rr"][on][0] == 5000.0


def test_typical_mode_schedule_in_the_loop():
    d = {"name": "modes", "Ts": 0.05, "steps": 40, "steer": {"kind": "constant", "angle_deg": 1.0},
         "modes": [{"start": 0.0, "mode": 8}, {"start": 1.0, "mode": 4}]}
    sc = parse_scenario(d)
    traj = simulate(sc, PassiveController(sc.vehicle, sc.Ts))
    on = traj["t"] >= 1.0 - 1e-9
    assert np.all(traj["true_mode"][on] == 4) and np.all(traj["true_mode"][~on] == 8)
    for w in ("fl", "fr", "rl", "rr"):
        np.testing.assert_allclose(traj[f"act_T_{w}"][on], traj[f"u_T_{w}"][on] + MOTOR_STUCK_DELTA)
