"""The plant protocol: the 8DOF plant implements it, and simulate() drives any plant that does."""

import numpy as np
import pytest

from mmftc.control.registry import make_controller
from mmftc.sim.loop import ClosedLoop, control, simulate
from mmftc.sim.scenario import load_scenario
from mmftc.vehicle.plant import PLANT_STATE_NAMES, Plant
from mmftc.vehicle.protocol import KINEMATIC_STATE_NAMES, PlantProtocol, check_plant


def _short(name="single-wheel-stuck-20", steps=40):
    sc = load_scenario(name)
    return type(sc)(spec=sc.spec.model_copy(update={"steps": steps, "duration": None}), vehicle=sc.vehicle,
                    steer=sc.steer, faults=sc.faults, source=sc.source)


def test_the_8dof_plant_is_a_plant():
    p = Plant(load_scenario("step-steer-20").vehicle)
    assert isinstance(p, PlantProtocol)
    check_plant(p)
    assert p.state_names == PLANT_STATE_NAMES and p.state_names[:6] == KINEMATIC_STATE_NAMES


class Wrapped:
    """Another plant: the 8DOF one behind the protocol only, keeping its own run state and
    recording fewer columns."""

    def __init__(self, vehicle):
        self._p = Plant(vehicle)
        self.state_names = PLANT_STATE_NAMES[:6] + ("phi",)
        self.steps = 0

    def initial_state(self, speed):
        self._s = self._p.initial_state(speed)
        return self._s[:7].copy()

    def step(self, s, u, mu, dt):
        self.steps += 1
        self._s = self._p.step(self._s, u, mu, dt)
        return self._s[:7].copy()

    def measure(self, s, u):
        return self._p.measure(self._s, u)

    def accelerations(self, s, u, mu):
        return self._p.accelerations(self._s, u, mu)

    def vertical_loads(self, s):
        return self._p.vertical_loads(self._s)


def test_simulate_runs_any_plant_of_the_protocol():
    sc = _short()
    native = simulate(sc, make_controller("mpc", sc.vehicle, sc.Ts))
    plant = Wrapped(sc.vehicle)
    other = simulate(sc, make_controller("mpc", sc.vehicle, sc.Ts), plant=plant)
    assert plant.steps == len(other) == len(native)
    assert "w_fl" not in other and other.meta["plant"] == "Wrapped"
    for n in ("X", "gamma", "phi", "beta", "kappa_fl", "u_T_fl", "act_T_fl", "Fz_fl"):
        assert np.array_equal(other[n], native[n]), n


def test_a_plant_without_the_protocol_is_named():
    class Half:
        state_names = ("X",)

        def initial_state(self, v):
            return np.zeros(1)
    sc = _short()
    with pytest.raises(TypeError, match="lacks step, measure, accelerations, vertical_loads"):
        simulate(sc, make_controller("passive", sc.vehicle, sc.Ts), plant=Half())
    bad = Wrapped(sc.vehicle)
    bad.state_names = ("vx", "vy")
    with pytest.raises(TypeError, match="must begin with X, Y, psi, vx, vy, gamma"):
        check_plant(bad)


def test_closed_loop_step_by_step_is_simulate():
    sc = _short(steps=20)
    ctrl = make_controller("mmftcs", sc.vehicle, sc.Ts)
    ref = simulate(sc, ctrl)
    loop = ClosedLoop(sc)
    ctrl.reset()
    while not loop.done:
        loop.advance(control(ctrl, loop.observe(), loop.u_cmd_prev))
    traj = loop.trajectory(ctrl)
    assert traj.names == ref.names and len(traj) == 20
    for n in traj.names:
        if n != "ctrl_us":
            assert np.array_equal(traj[n], ref[n], equal_nan=True), n


def test_the_plant_table_without_fmpy_or_without_fmu_is_a_user_error(monkeypatch):
    import sys

    from mmftc.errors import UserInputError
    from mmftc.sim.scenario import parse_scenario, read_toml, shipped_dir

    d = read_toml(shipped_dir() / "step-steer-20.toml")
    with pytest.raises(UserInputError, match="plant: the mapping tables need fmu"):
        parse_scenario({**d, "plant": {"outputs": {"vx": "v"}}})
    sc = parse_scenario({**d, "plant": {"fmu": "car.fmu"}})
    monkeypatch.setitem(sys.modules, "fmpy", None)
    with pytest.raises(UserInputError, match=r"\[plant\] fmu needs FMPy: pip install 'mmftc\[fmi\]'"):
        simulate(sc, make_controller("passive", sc.vehicle, sc.Ts))


def test_the_sign_conventions_are_iso_8855():
    """A left step steer under drive: yaw rate, lateral acceleration and the front slip angle
    positive, the slip ratios positive (docs/interop.md, "Sign conventions")."""
    import numpy as np

    from mmftc.params import vehicle_preset
    from mmftc.vehicle.plant import Plant
    p = Plant(vehicle_preset())
    s = p.initial_state(20.0)
    u = np.array([0.02, 0.0, 200.0, 200.0, 200.0, 200.0])       # 1.15 deg to the left, driving
    for _ in range(20):
        s = p.step(s, u, 1.0, 0.05)
    x = p.measure(s, u)
    ax, ay = p.accelerations(s, u, 1.0)
    names = list(p.state_names)
    assert s[names.index("gamma")] > 0 and s[names.index("psi")] > 0 and s[names.index("Y")] > 0
    assert ay > 0 and x[2] > 0 and np.all(x[4:8] > 0)
    assert x[0] == np.arctan2(s[names.index("vy")], s[names.index("vx")])


def test_scenario_from_dict_is_public_and_checks_its_fields():
    import pytest

    import mmftc
    from mmftc.errors import UserInputError
    sc = mmftc.scenario_from_dict({"name": "mine", "steps": 10, "steer": {"kind": "step", "angle_deg": 1.0}})
    assert sc.name == "mine" and sc.n_steps == 10
    with pytest.raises(UserInputError, match="steps"):
        mmftc.scenario_from_dict({"name": "x", "steps": -1})
