"""CommonRoad's multi-body model behind the plant protocol (mmftc.vehicle.commonroad), the
``[plant] kind = "commonroad-mb"`` scenarios, their errors, and the schema split."""

import json
import math
import sys

import numpy as np
import pytest

vehiclemodels = pytest.importorskip("vehiclemodels")

from mmftc.cli import main  # noqa: E402
from mmftc.errors import UserInputError  # noqa: E402
from mmftc.sim.scenario import load_scenario, parse_scenario  # noqa: E402
from mmftc.sim.trajectory import Trajectory  # noqa: E402
from mmftc.vehicle.commonroad import (STATE_NAMES, CommonRoadMBPlant, from_commonroad,  # noqa: E402
                                      linear_yaw_rate_gain, to_commonroad)
from mmftc.vehicle.protocol import KINEMATIC_STATE_NAMES, PlantProtocol, check_plant  # noqa: E402

V = 20.0
MU = np.ones(4)


@pytest.fixture(scope="module")
def plant():
    return CommonRoadMBPlant(2)


def _run(plant, s, u, seconds, dt=0.05):
    for _ in range(round(seconds / dt)):
        s = plant.step(s, u, MU, dt)
    return s


def _hold(plant, delta=0.0, torques=None):
    t = plant.speed_hold_torques(V) if torques is None else np.asarray(torques, dtype=float)
    return np.r_[delta, 0.0, t]


# ---- the adapter --------------------------------------------------------------------------------
def test_it_is_a_plant(plant):
    assert isinstance(plant, PlantProtocol)
    check_plant(plant)
    assert plant.state_names == STATE_NAMES and plant.state_names[:6] == KINEMATIC_STATE_NAMES
    assert plant.name == "commonroad-mb:vehicle2"
    s = np.arange(len(STATE_NAMES), dtype=float)
    assert np.array_equal(from_commonroad(to_commonroad(s)), s)


@pytest.mark.parametrize("vid", [1, 2, 3])
def test_initial_state_is_the_models_straight_line_equilibrium(vid):
    p = CommonRoadMBPlant(vid)
    s = p.initial_state(V)
    assert s[3] == V and s[0] == s[1] == s[2] == 0.0 and s[6] == 0.0
    ds = p.derivatives(s, _hold(p))
    assert np.max(np.abs(ds[3:])) < 1e-8                 # every rate but the position's is zero
    assert abs(p.speed_hold_torques(V)[0]) < 1.0          # no drag, no rolling resistance: ~0 N·m
    fz = p.vertical_loads(s)
    assert fz.sum() == pytest.approx(p.params.m * 9.81, rel=1e-6) and fz[0] == pytest.approx(fz[1], rel=1e-3)


def test_a_straight_line_run_holds_its_speed(plant):
    s0 = plant.initial_state(V)
    s = _run(plant, s0, _hold(plant), 3.0)
    assert s[3] == pytest.approx(V, abs=1e-4)
    assert abs(s[5]) < 1e-3 and abs(s[4] - s0[4]) < 1e-3 and abs(s[7]) < 1e-3
    assert np.max(np.abs(plant.measure(s, _hold(plant))[4:])) < 1e-3      # the wheels roll freely


def test_left_steer_signs_are_iso_8855(plant):
    u = _hold(plant, math.radians(1.0))
    s = _run(plant, plant.initial_state(V), u, 3.0)
    x = plant.measure(s, u)
    ax, ay = plant.accelerations(s, u, MU)
    fz = plant.vertical_loads(s)
    assert s[5] > 0.05 and x[1] == s[5]                   # yaw rate positive turning left
    assert ay > 1.0 and ay == pytest.approx(s[3] * s[5], rel=0.02)   # a_y positive, = v gamma steady
    assert s[1] > 0 and s[2] > 0                          # to the left, heading left
    assert s[6] > 0 and x[2] > 0                          # the steer, and the front slip angle, positive
    assert s[7] > 0                                       # the body rolls right side down
    assert fz[1] > fz[0] and fz[3] > fz[2]                # the right (outer) wheels are loaded
    assert s[24] > s[23] and s[26] > s[25]                # the outer wheels turn faster


def test_the_yaw_rate_gain_is_the_linear_bicycle_models(plant):
    """The known answer: for a small steer at 20 m/s the steady yaw-rate gain of the multi-body
    model is the linear bicycle model's of its own parameters, v / (L (1 + K v^2)), to 5 %."""
    p = plant.params
    d = math.radians(0.5)
    u = _hold(plant, d)
    s = _run(plant, plant.initial_state(V), u, 4.0)
    # the bicycle model from the parameters: the whole car's CG, cornering stiffness |p_ky1| Fz
    L = p.a + p.b
    a = (p.m_s * p.a + p.m_ur * L) / p.m
    b = L - a
    c_f, c_r = abs(p.tire.p_ky1) * p.m * 9.81 * b / L, abs(p.tire.p_ky1) * p.m * 9.81 * a / L
    k = p.m * (b / c_f - a / c_r) / L ** 2
    v = s[3]
    expect = v / (L * (1 + k * v ** 2))
    assert linear_yaw_rate_gain(p, v) == pytest.approx(expect, rel=1e-12)
    assert s[5] / d == pytest.approx(expect, rel=0.05)
    assert abs(plant.derivatives(s, u)[5]) < 1e-3        # steady


def test_the_steer_servo_keeps_commonroads_rate_and_angle_limits(plant):
    st = plant.params.steering
    s = plant.initial_state(V)
    u = _hold(plant, math.radians(5.0))
    s1 = plant.step(s, u, MU, 0.05)
    assert s1[6] == pytest.approx(st.v_max * 0.05, rel=1e-6)     # rate-limited: 0.4 rad/s
    s = plant.initial_state(5.0)
    u = np.r_[math.radians(80.0), 0.0, plant.speed_hold_torques(5.0)]
    for _ in range(80):
        s = plant.step(s, u, MU, 0.05)
        assert s[6] <= st.max
    assert s[6] == pytest.approx(st.max, abs=1e-3)               # held at its angle limit
    # a small step is followed with the servo's time constant (0.02 s): there after 0.05 s
    s = plant.step(plant.initial_state(V), _hold(plant, math.radians(0.2)), MU, 0.05)
    assert s[6] == pytest.approx(math.radians(0.2), rel=0.1)
    # no rear steer: delta_r changes nothing
    u = _hold(plant, 0.01)
    u_r = u.copy()
    u_r[1] = 0.05
    s0 = plant.initial_state(V)
    assert np.array_equal(plant.step(s0, u, MU, 0.05), plant.step(s0, u_r, MU, 0.05))


def test_the_wheel_torques_act_per_wheel(plant):
    s0 = plant.initial_state(V)
    drive = _run(plant, s0, _hold(plant, 0.0, [100.0] * 4), 1.0)
    assert drive[3] > V + 0.3 and abs(drive[5]) < 1e-3
    assert np.all(plant.measure(drive, _hold(plant, 0.0, [100.0] * 4))[4:] > 0)   # slip ratio > 0 under drive
    # more torque on the right wheels than on the left: a yaw moment to the left (direct yaw control)
    yaw = _run(plant, s0, _hold(plant, 0.0, [-150.0, 150.0, -150.0, 150.0]), 1.0)
    assert yaw[5] > 0.01 and abs(yaw[3] - V) < 0.2
    # CommonRoad's powertrain limit bounds the sum (a_max v_switch / v above v_switch) ...
    p = plant.params
    big = _hold(plant, 0.0, [1000.0] * 4)
    a_lim = p.longitudinal.a_max * p.longitudinal.v_switch / V
    assert plant._torques(V, [1000.0] * 4, p) == pytest.approx([a_lim * p.m * p.R_w / 4] * 4)
    s = _run(plant, s0, big, 0.5)
    a_now = p.longitudinal.a_max * p.longitudinal.v_switch / s[3]
    assert 0.8 * a_now < plant.accelerations(s, big, MU)[0] < a_now
    # ... and keeps the difference between the wheels (the yaw moment)
    t = plant._torques(V, [1000.0, 1000.0, 400.0, 1000.0], p)
    assert t[0] - t[2] == pytest.approx(600.0) and sum(t) == pytest.approx(a_lim * p.m * p.R_w)


def test_friction_scales_the_tyres_peak(plant):
    u = _hold(plant, math.radians(2.0))
    s_dry = _run(plant, plant.initial_state(V), u, 2.0)
    s_ice = plant.initial_state(V)
    for _ in range(40):
        s_ice = plant.step(s_ice, u, np.full(4, 0.3), 0.05)
    ay_ice = plant.accelerations(s_ice, u, np.full(4, 0.3))[1]
    assert 2.0 < ay_ice < 0.3 * 9.81 * 1.1                 # at the (scaled) peak, p_dy1 = 1.05 mu
    assert plant.accelerations(s_dry, u, MU)[1] > 4.0
    assert plant.params.tire.p_dy1 == pytest.approx(1.0489)   # the shared parameters untouched


def test_a_spin_ends_in_a_state_that_is_not_finite(plant):
    """A large steer at 20 m/s spins CommonRoad's car; where its equations divide by zero (a wheel
    at standstill) the plant returns NaN, which the loop's divergence check stops the run on."""
    u = _hold(plant, math.radians(6.0))
    s = plant.initial_state(V)
    for _ in range(60):
        s = plant.step(s, u, MU, 0.05)
        if not np.all(np.isfinite(s)) or abs(s[5]) > 3.0:
            break
    assert not np.all(np.isfinite(s)) or abs(s[5]) > 3.0


# ---- scenarios and errors -----------------------------------------------------------------------
BASE = {"name": "cr", "steps": 4, "vehicle": {"layout": "front-steer-only"}, "plant": {"kind": "commonroad-mb"}}


def test_a_scenario_names_the_plant():
    sc = parse_scenario(BASE)
    assert sc.spec.plant.plant_kind == "commonroad-mb" and sc.spec.plant.commonroad_vehicle == 2
    from mmftc.sim.loop import build_plant
    p = build_plant(parse_scenario({**BASE, "plant": {"kind": "commonroad-mb", "vehicle_id": 3,
                                                       "steer_time_constant": 0.05}}))
    assert isinstance(p, CommonRoadMBPlant) and p.vehicle_id == 3 and p.steer_time_constant == 0.05
    assert parse_scenario({"name": "x", "steps": 2}).spec.plant is None
    assert parse_scenario({"name": "x", "steps": 2, "plant": {"kind": "mmftc"}}).spec.plant.plant_kind == "mmftc"


@pytest.mark.parametrize("plant_table,extra,expect", [
    ({"kind": "commonroad-mb", "vehicle_id": 4}, {}, "plant.vehicle_id: must be one of 1, 2, 3"),
    ({"kind": "commonroad-mb", "vehicle_id": 2.5}, {}, "plant.vehicle_id: must be one of 1, 2, 3"),
    ({"kind": "commonroad-mb", "vehicle_id": True}, {}, "plant.vehicle_id: must be one of 1, 2, 3"),
    ({"kind": "commonroad-mb"}, {"vehicle": {}}, "with [plant] kind = 'commonroad-mb' allowed: 'front-steer-only'"),
    ({"kind": "commonroad-mb"}, {"road": {"mu_right": 0.3}}, "split-mu is not available"),
    ({"kind": "commonroad-mb", "fmu": "car.fmu"}, {}, "fmu: only for an FMU plant"),
    ({"vehicle_id": 2}, {}, "vehicle_id: only for kind = 'commonroad-mb'"),
    ({"kind": "carsim"}, {}, "plant.kind"),
    ({"kind": "fmu"}, {}, "kind = 'fmu' needs fmu"),
])
def test_plant_table_mistakes_are_one_line(plant_table, extra, expect):
    with pytest.raises(UserInputError) as e:
        parse_scenario({**BASE, "plant": plant_table, **extra})
    assert expect in str(e.value) and "\n" not in str(e.value)


def test_an_unknown_vehicle_id_is_exit_2_naming_the_allowed_ones(tmp_path, capsys):
    f = tmp_path / "cr.toml"
    f.write_text('name = "cr"\nsteps = 4\n[vehicle]\nlayout = "front-steer-only"\n'
                 '[plant]\nkind = "commonroad-mb"\nvehicle_id = 7\n')
    assert main(["run", str(f), "--controller", "mpc", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "plant.vehicle_id: must be one of 1, 2, 3" in err and "(got 7)" in err
    assert not (tmp_path / "o").exists()


def test_a_missing_commonroad_install_is_exit_2_naming_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "vehiclemodels", None)      # import vehiclemodels -> ImportError
    assert main(["run", "commonroad-step-20", "--controller", "mpc", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "needs commonroad-vehicle-models" in err and "pip install 'mmftc[commonroad]'" in err
    with pytest.raises(UserInputError, match=r"mmftc\[commonroad\]"):
        CommonRoadMBPlant(2)


# ---- the shipped scenarios ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def step_runs(tmp_path_factory):
    out = {}
    for name in ("mpc", "mmftcs"):
        d = tmp_path_factory.mktemp(f"cr-{name}")
        assert main(["run", "commonroad-step-20", "--controller", name, "--out", str(d / "o"), "-q",
                     "--no-figure"]) == 0
        out[name] = (json.loads((d / "o" / "metrics.json").read_text())["metrics"],
                     Trajectory.from_csv(d / "o" / "trajectory.csv"))
    return out


@pytest.mark.parametrize("name", ["mpc", "mmftcs"])
def test_commonroad_step_20_runs(step_runs, name):
    m, traj = step_runs[name]
    assert m["stable"] is True and len(traj) == 120
    assert traj.meta["plant"] == "commonroad-mb:vehicle2"
    assert {"delta", "phi", "w_fl", "Fz_fl"} <= set(traj.columns)
    assert np.all(np.abs(traj["u_delta_r"]) == 0.0)           # front steer only: no rear steer asked
    assert traj["gamma"][-1] > 0.15 and traj["Fz_fr"][-1] > traj["Fz_fl"][-1]
    assert m["yaw_rate_steady_error"] is not None and m["yaw_rate_steady_error"] < 0.2


def test_commonroad_step_20_mpc_tracks_the_yaw_rate_without_steady_error(step_runs):
    """With the design car's slip targets de-weighted on a foreign plant (``sim.build``'s
    FOREIGN_SLIP_TARGET_WEIGHT, implied by the scenario), the single MPC's steady yaw-rate error on
    CommonRoad's BMW is 0.3 % of the reference (0.131 with the paper's weights)."""
    assert step_runs["mpc"][0]["yaw_rate_steady_error"] < 0.02


def test_commonroad_step_20_mmftcs_tracks_the_yaw_rate_without_steady_error(step_runs):
    """With the commissioning time implied on a car that is not the model (``recognizer_holdoff_s``
    1.5) the disturbance estimate learns the plant's missing drag before the recognizer reads
    anything, and nothing is read as a fault: steady error 0.0027, as mpc's (docs/interop.md)."""
    assert step_runs["mmftcs"][0]["yaw_rate_steady_error"] < 0.02
    assert step_runs["mmftcs"][0]["false_detection_share"] <= 0.05


def test_a_foreign_plant_implies_the_slip_target_weight_and_mmftcs_own_plant_does_not():
    from mmftc.sim.build import FOREIGN_SLIP_TARGET_WEIGHT, controller_for, scenario_params
    cr, own = load_scenario("commonroad-step-20"), load_scenario("step-steer-20")
    assert scenario_params("mpc", cr) == {"slip_target_weight": FOREIGN_SLIP_TARGET_WEIGHT,
                                          "disturbance_fault_gate": 1.0}
    assert scenario_params("mpc", own) == {} and scenario_params("passive", cr) == {}
    c = controller_for("mpc", cr)
    assert c.bank.config.mpc.slip_target_weight == FOREIGN_SLIP_TARGET_WEIGHT
    assert controller_for("mpc", cr, slip_target_weight=1.0).bank.config.mpc.slip_target_weight == 1.0


def test_commonroad_sine_20_runs():
    from mmftc.sim.build import controller_for
    from mmftc.sim.loop import simulate
    sc = load_scenario("commonroad-sine-20")
    assert sc.spec.steer.kind == "sine" and sc.spec.plant.commonroad_vehicle == 2
    sc = parse_scenario({**sc.spec.model_dump(exclude_none=True), "duration": 2.0})
    traj = simulate(sc, controller_for("mpc", sc))
    assert not traj.meta.get("diverged") and len(traj) == 40 and np.max(traj["gamma"]) > 0.1


# ---- the schema split ---------------------------------------------------------------------------
def test_every_schema_name_is_importable_from_mmftc_sim_scenario():
    import mmftc.sim.scenario as scenario
    import mmftc.sim.schema as schema
    import ast
    with open(schema.__file__) as f:
        tree = ast.parse(f.read())
    names = set()
    for node in tree.body:       # every name the schema module defines at its top level
        if isinstance(node, (ast.ClassDef, ast.FunctionDef)):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            for tgt in node.targets:
                names |= {e.id for e in ast.walk(tgt) if isinstance(e, ast.Name)}
    assert {"ScenarioSpec", "PlantSpec", "MAX_STEPS", "Num", "Int", "TS_MIN", "TS_MAX"} <= names
    for n in names - {n for n in names if n.startswith("_")}:   # the public ones (private stay private)
        assert getattr(scenario, n) is getattr(schema, n), n
