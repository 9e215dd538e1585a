"""FMUs both ways: round trips of the exported plant and controller, FMPy's validation, the
mapping table's errors, and the export-fmu command line (skipped without fmpy/pythonfmu)."""

import json
from pathlib import Path

import numpy as np
import pytest

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

from fmpy.validation import validate_fmu  # noqa: E402

from mmftc.cli import main  # noqa: E402
from mmftc.control.registry import make_controller  # noqa: E402
from mmftc.errors import UserInputError  # noqa: E402
from mmftc.interop.export import export_controller_fmu, export_plant_fmu  # noqa: E402
from mmftc.interop.fmu_controller import FMUController  # noqa: E402
from mmftc.sim.loop import simulate  # noqa: E402
from mmftc.sim.scenario import load_scenario_file, parse_scenario, read_toml, shipped_dir  # noqa: E402
from mmftc.vehicle.plant import PLANT_STATE_NAMES  # noqa: E402

EXTRA_STATES = [n for n in PLANT_STATE_NAMES[6:]]


def _short(duration=1.5, **more):
    """step-steer-20, shortened, with a typical mode (steering LoE) from 0.8 s."""
    d = read_toml(shipped_dir() / "step-steer-20.toml")
    d["duration"] = duration
    d["modes"] = [{"start": 0.0, "mode": 8}, {"start": min(0.8, duration / 2), "mode": 2}]
    d.update(more)
    return d


@pytest.fixture(scope="module")
def plant_fmu(tmp_path_factory):
    return export_plant_fmu(tmp_path_factory.mktemp("fmu") / "plant.fmu")


@pytest.fixture(scope="module")
def mmftcs_fmu(tmp_path_factory):
    return export_controller_fmu("mmftcs", tmp_path_factory.mktemp("fmu") / "mmftcs.fmu")


def test_fmpy_validates_both_exported_fmus(plant_fmu, mmftcs_fmu):
    assert validate_fmu(str(plant_fmu)) == []
    assert validate_fmu(str(mmftcs_fmu)) == []
    md = fmpy.read_model_description(str(mmftcs_fmu), validate=True)
    names = {v.name: v for v in md.modelVariables}
    assert md.fmiVersion == "2.0" and md.coSimulation is not None
    assert [names[n].causality for n in ("delta_f", "T_rr")] == ["output", "output"]
    assert names["beta"].causality == "input" and names["Ts"].causality == "parameter"
    assert names["horizon"].type == "Integer" and names["preset"].type == "String"


def test_exported_plant_through_the_plant_table_gives_the_native_trajectory(plant_fmu, tmp_path):
    d = _short()
    native = simulate(parse_scenario(d), make_controller("mmftcs", parse_scenario(d).vehicle, 0.05))
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "plant.fmu").write_bytes(plant_fmu.read_bytes())
    d["plant"] = {"fmu": "plant.fmu", "record": EXTRA_STATES}        # relative to the scenario file
    f = tmp_path / "sub" / "fmu-plant.toml"
    f.write_text(_toml(d))
    sc = load_scenario_file(f)
    traj = simulate(sc, make_controller("mmftcs", sc.vehicle, sc.Ts))
    assert traj.meta["plant"] == "fmu:MmftcPlant" and len(traj) == len(native) == 30
    assert set(traj.names) == set(native.names)
    for n in native.names:
        if n == "ctrl_us":
            continue
        np.testing.assert_allclose(traj[n], native[n], rtol=1e-9, atol=1e-12, err_msg=n)


def test_exported_controller_in_closed_loop_gives_the_native_commands(mmftcs_fmu):
    sc = parse_scenario(_short())
    native = simulate(sc, make_controller("mmftcs", sc.vehicle, sc.Ts))
    for start in ({}, {"internal_reference": False}):
        ctrl = FMUController(mmftcs_fmu, sc.Ts, start=start)
        traj = simulate(sc, ctrl)
        for n in ("u_delta_f", "u_delta_r", "u_T_fl", "u_T_fr", "u_T_rl", "u_T_rr", "ctrl_status", "gamma"):
            np.testing.assert_allclose(traj[n], native[n], rtol=1e-9, atol=1e-12, err_msg=f"{n} {start}")
        ctrl.close()


def test_exported_controller_parameters_change_it(tmp_path):
    sc = parse_scenario(_short(duration=1.0))
    fmu = export_controller_fmu("mpc", tmp_path / "mpc.fmu", params={"F": 50.0})
    native = simulate(sc, make_controller("mpc", sc.vehicle, sc.Ts, F=50.0))
    via = simulate(sc, FMUController(fmu, sc.Ts))
    np.testing.assert_allclose(via["u_T_fl"], native["u_T_fl"], rtol=1e-9, atol=1e-12)
    other = simulate(sc, FMUController(fmu, sc.Ts, start={"F": 10.0}))     # the default F
    default = simulate(sc, make_controller("mpc", sc.vehicle, sc.Ts))
    np.testing.assert_allclose(other["u_T_fl"], default["u_T_fl"], rtol=1e-9, atol=1e-12)


def test_fmpy_simulates_the_exported_controller_alone(mmftcs_fmu):
    res = fmpy.simulate_fmu(str(mmftcs_fmu), stop_time=0.5, start_values={"v": 20.0, "v_ref": 20.0})
    assert len(res) == 11 and np.all(np.isfinite(res["T_fl"]))


def _toml(d: dict) -> str:
    """A small TOML writer for the scenario dicts of these tests."""
    def val(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{json.dumps(k)} = {val(x)}" for k, x in v.items()) + " }"
        return repr(v)
    lines = [f"{k} = {val(v)}" for k, v in d.items() if not isinstance(v, dict)
             and not (isinstance(v, list) and v and isinstance(v[0], dict))]
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"[{k}]")
            lines += [f"{json.dumps(kk)} = {val(x)}" for kk, x in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines.append(f"[[{k}]]")
                lines += [f"{json.dumps(kk)} = {val(x)}" for kk, x in item.items()]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("plant,needle", [
    ({"outputs": {"vx": "v_long"}}, "outputs.vx = 'v_long': no such variable"),
    ({"outputs": {"vx": "preset"}}, "outputs.vx = 'preset' is a String variable: must be Real"),
    ({"inputs": {"T_fl": "X"}}, "inputs.T_fl = 'X' has causality 'output': must be input"),
    ({"outputs": {"speed": "vx"}}, "outputs.speed: not an mmftc output"),
    ({"record": ["nope"]}, "record: 'nope': no such variable"),
    ({"start": {"preset": 3.0}}, "start.preset = 3.0: the FMU variable is a String"),
])
def test_a_bad_mapping_is_exit_2_naming_the_variable(plant_fmu, tmp_path, capsys, plant, needle):
    d = _short(duration=0.2)
    d["plant"] = {"fmu": str(plant_fmu), **plant}
    f = tmp_path / "bad.toml"
    f.write_text(_toml(d))
    rc = main(["run", str(f), "--controller", "passive", "--out", str(tmp_path / "o"), "--no-figure", "-q"])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_missing_fmu_file_and_an_unknown_plant_key_are_user_errors(tmp_path):
    with pytest.raises(UserInputError, match="no such file"):
        d = _short(duration=0.2)
        d["plant"] = {"fmu": str(tmp_path / "none.fmu")}
        simulate(parse_scenario(d), make_controller("passive", parse_scenario(d).vehicle, 0.05))
    d = _short(duration=0.2)
    d["plant"] = {"fmu": "x.fmu", "mapping": {}}
    with pytest.raises(UserInputError, match="plant.mapping: is not a known field"):
        parse_scenario(d)


def test_export_fmu_command_line(tmp_path, capsys):
    out = tmp_path / "mmftcs.fmu"
    assert main(["export-fmu", "--controller", "mmftcs", "--set", "horizon=3", "--out", str(out)]) == 0
    assert "needs mmftc installed" in capsys.readouterr().out
    md = fmpy.read_model_description(str(out), validate=True)
    assert next(v for v in md.modelVariables if v.name == "horizon").start == "3"
    res = fmpy.simulate_fmu(str(out), stop_time=0.2)
    assert len(res) == 5 and np.all(np.isfinite(res["delta_f"]))
    assert main(["export-fmu", "--plant", "--preset", "ddev-midsize", "--out", str(tmp_path / "p.fmu")]) == 0
    assert validate_fmu(str(tmp_path / "p.fmu")) == []
    for argv, needle in ((["--controller", "nope"], "unknown controller 'nope'"),
                         (["--controller", "mmftcs", "--set", "horizon=0"], "horizon = 0 is not allowed"),
                         (["--plant", "--preset", "nope"], "unknown vehicle preset"),
                         ([], "exactly one of --controller NAME and --plant")):
        assert main(["export-fmu", *argv, "--out", str(tmp_path / "x.fmu")]) == 2
        assert needle in capsys.readouterr().err
    assert main(["export-fmu", "--plant", "--out", str(tmp_path / "x.zip")]) == 2
    assert not (tmp_path / "x.fmu").exists() and not list(tmp_path.glob(".*partial*"))


def _master(plant_fmu, ctrl_fmu, sc, parallel: bool, plant_first: bool = False, start: dict | None = None):
    """Close the loop of the exported plant and controller FMUs with FMPy, as a co-simulation
    master does: Gauss-Seidel (``parallel`` False: the controller steps on the plant's outputs at t,
    the plant then on the controller's new command) or Jacobi (both step on the values at t, so the
    plant gets the command of the period before).  Between the two the master is the car's
    actuators: the scenario's faults and mmftc's actuator limits (``loop.actuate``), and before the
    first command the actuators hold their initial output.  Returns the yaw rate at every sample."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from mmftc.sim.loop import actuate
    from mmftc.vehicle.reference import speed_hold_torques

    def open_(path, name, values):
        md = read_model_description(str(path))
        f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        vr = {v.name: (v.valueReference, v.type) for v in md.modelVariables}
        for k, v in values.items():
            ref, kind = vr[k]
            (f.setInteger if kind == "Integer" else f.setReal)([ref], [v])
        f.enterInitializationMode()
        f.exitInitializationMode()
        return f, {k: r for k, (r, _) in vr.items()}

    veh, Ts = sc.vehicle, sc.Ts
    u_act = np.zeros(6)
    u_act[2:] = speed_hold_torques(sc.initial_speed, sc.target_speed(0.0), veh)
    plant, pv = open_(plant_fmu, "plant", {**dict(zip(("delta_f", "delta_r", "T_fl", "T_fr", "T_rl", "T_rr"),
                                                      u_act.tolist())), "initial_speed": sc.initial_speed})
    ctrl, cv = open_(ctrl_fmu, "controller", dict(start or {}))
    acts = ("delta_f", "delta_r", "T_fl", "T_fr", "T_rl", "T_rr")
    states = ("beta", "gamma", "alpha_f", "alpha_r", "kappa_fl", "kappa_fr", "kappa_rl", "kappa_rr")
    u_cmd_prev = u_act.copy()         # what reaches the actuators before the first command: their output
    gamma = []
    for k in range(sc.n_steps):
        t = k * Ts
        y = plant.getReal([pv[n] for n in states + ("vx", "ax", "ay")])
        gamma.append(y[1])
        mu4 = sc.mu(t)
        ctrl.setReal([cv[n] for n in states + ("v", "v_ref", "delta_driver", "mu", "ax", "ay")],
                     list(y[:8]) + [y[8], sc.target_speed(t), sc.driver_steer(t), float(mu4.mean()), y[9], y[10]])
        fault = sc.faults.schedule.fault_at(t, {})

        def step_plant(cmd, fault=fault, mu4=mu4, t=t):   # called within this iteration
            nonlocal u_act
            u_act = actuate(fault, cmd, u_act, veh.limits, Ts)
            plant.setReal([pv[n] for n in acts], u_act.tolist())
            plant.setReal([pv[f"mu_{w}"] for w in ("fl", "fr", "rl", "rr")], mu4.tolist())
            plant.doStep(currentCommunicationPoint=t, communicationStepSize=Ts)

        if parallel:                  # Jacobi: the plant gets the command it had at t
            held = np.array(u_cmd_prev)
            if plant_first:
                step_plant(held)
                ctrl.doStep(currentCommunicationPoint=t, communicationStepSize=Ts)
            else:
                ctrl.doStep(currentCommunicationPoint=t, communicationStepSize=Ts)
                step_plant(held)
        else:                          # Gauss-Seidel: the controller first, its command applied at once
            ctrl.doStep(currentCommunicationPoint=t, communicationStepSize=Ts)
            step_plant(np.array(ctrl.getReal([cv[n] for n in acts])))
        u_cmd_prev = ctrl.getReal([cv[n] for n in acts])
    for f in (plant, ctrl):
        f.terminate()
        f.freeInstance()
    return np.array(gamma)


@pytest.mark.parametrize("stuck", [False, True], ids=["fault-free", "motor-stuck"])
def test_two_exported_fmus_closed_by_an_fmpy_master_match_the_native_loop(plant_fmu, tmp_path, stuck):
    """Gauss-Seidel matches the native loop without delay; a Jacobi (parallel) master delays every
    command one period, and with the controller told so (``delay_steps=1``) it matches the native
    run of ``[actuators] delay_steps = 1``, stepping the plant or the controller first alike."""
    d = _short(duration=1.5)
    d.pop("modes")
    if stuck:
        d["faults"] = [{"actuators": "T_fl", "kind": "stuck", "value": 250.0, "start": 0.8}]
    ctrl_fmu = export_controller_fmu("mmftcs", tmp_path / "mmftcs.fmu")
    sc = parse_scenario(d)
    native = simulate(sc, make_controller("mmftcs", sc.vehicle, sc.Ts))
    gs = _master(plant_fmu, ctrl_fmu, sc, parallel=False)
    np.testing.assert_allclose(gs, native["gamma"], rtol=0, atol=1e-6)

    sc1 = parse_scenario({**d, "actuators": {"delay_steps": 1}})
    native1 = simulate(sc1, make_controller("mmftcs", sc1.vehicle, sc1.Ts, delay_steps=1))
    assert native1.meta["delay_steps"] == 1 and native1.meta["delay_mismatch"] is False
    told = tmp_path / "mmftcs-delay1.fmu"          # as a user exports it for a parallel master
    assert main(["export-fmu", "--controller", "mmftcs", "--set", "delay_steps=1", "--out", str(told)]) == 0
    for plant_first, fmu, start in ((False, told, None), (True, ctrl_fmu, {"delay_steps": 1})):
        jac = _master(plant_fmu, fmu, sc1, parallel=True, plant_first=plant_first, start=start)
        np.testing.assert_allclose(jac, native1["gamma"], rtol=0, atol=1e-6, err_msg=f"plant first {plant_first}")
    # the same parallel master with a controller not told of the delay is what the issue measured
    untold = _master(plant_fmu, ctrl_fmu, sc1, parallel=True)
    ref = native1["gamma_r"]
    rms = lambda g: float(np.sqrt(np.mean((g - ref) ** 2)))  # noqa: E731
    assert rms(untold) > 1.5 * rms(native1["gamma"])


# ---- issue 29: a failing FMU plant, export-fmu's target file, the plant FMU's fault inputs ------

_FAILING_PLANT = '''

from pythonfmu import Real, String


class FailingPlant({cls}):
    """The exported plant, made to raise (pythonfmu turns it into fmi2Fatal) from fail_at on, in
    doStep (fail_in = "do_step") or in the getters of the outputs (fail_in = "get")."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._now = 0.0
        self._param("fail_in", String, "do_step", "where to raise")
        self._param("fail_at", Real, 0.3, "from when, s")

    def do_step(self, current_time, step_size):
        if self._params["fail_in"] == "do_step" and current_time >= self._params["fail_at"] - 1e-9:
            raise RuntimeError(f"boom at {{current_time:g}}")
        self._now = current_time + step_size
        return super().do_step(current_time, step_size)

    def _derived(self):
        if self._params["fail_in"] == "get" and self._now >= self._params["fail_at"] - 1e-9:
            raise RuntimeError("boom in a getter")
        return super()._derived()
'''


def _failing_plant_fmu(folder):
    """An FMU of the plant that raises (a test-only subclass of the exported plant's class)."""
    import sys

    from pythonfmu import FmuBuilder

    from mmftc.interop import export
    cfg = {**export._vehicle_config("ddev-midsize", "dry"), "initial_speed": 20.0}
    module = "mmftc_test_failing_plant"
    script = folder / f"{module}.py"
    script.write_text(export._TEMPLATE.format(base="PlantSlave", config=json.dumps(cfg), cls=export.PLANT_CLASS)
                      + _FAILING_PLANT.format(cls=export.PLANT_CLASS))
    saved = list(sys.path)
    try:
        return FmuBuilder.build_FMU(script, dest=folder / "failing.fmu", needsExecutionTool="true",
                                    canHandleVariableCommunicationStepSize="true",
                                    canBeInstantiatedOnlyOncePerProcess="false")
    finally:
        sys.path[:] = saved
        sys.modules.pop(module, None)
        script.unlink()


_SIMULATE_AND_REPORT = '''
import json, sys
from mmftc.control.registry import make_controller
from mmftc.sim.fmuplant import FMUPlant
from mmftc.sim.loop import simulate
from mmftc.sim.scenario import load_scenario_file
sc = load_scenario_file(sys.argv[1])
plant = FMUPlant.from_scenario(sc)
out = []
for run in range(2):                 # the second run instantiates the FMU afresh
    traj = simulate(sc, make_controller("mmftcs", sc.vehicle, sc.Ts), plant=plant)
    out.append({"steps": len(traj), "diverged": traj.meta["diverged"],
                "reason": traj.meta["divergence_reason"], "failure": plant.failure})
plant.close()
print(json.dumps(out))
'''


def _python(*argv, cwd):
    import subprocess
    import sys
    return subprocess.run([sys.executable, *argv], cwd=cwd, capture_output=True, text=True, timeout=900)


@pytest.mark.parametrize("fail_in,function", [("do_step", "fmi2DoStep"), ("get", "fmi2GetReal")])
def test_an_fmu_plant_that_fails_ends_the_run_as_diverged_with_its_reason(tmp_path, fail_in, function):
    """Defect 1: an FMU that returns fatal (a Python exception in a pythonfmu FMU) in doStep or in
    getReal: no traceback, no segfault (the fatal instance is never called again, not even freed),
    the run ends as diverged at the failure and the plant's ``failure`` says why; ``mmftc run``
    exits 0 and says DIVERGED."""
    fmu = _failing_plant_fmu(tmp_path)
    d = _short(duration=1.0)
    d.pop("modes")
    d["plant"] = {"fmu": fmu.name, "start": {"fail_in": fail_in}}
    (tmp_path / "failing.toml").write_text(_toml(d))
    r = _python("-c", _SIMULATE_AND_REPORT, "failing.toml", cwd=tmp_path)
    assert r.returncode == 0, (r.returncode, r.stderr[-2000:])       # -11: the segfault of the defect
    assert "Traceback" not in r.stderr
    runs = json.loads(r.stdout.strip().splitlines()[-1])
    for run in runs:
        assert run["diverged"] and run["steps"] <= 8, run
        f = run["failure"]
        assert f.startswith("FMU plant failing.fmu failed at t = 0.3 s: ") and f"{function} returned fatal" in f
        assert ("boom at 0.3" if fail_in == "do_step" else "boom in a getter") in f and "\n" not in f
        assert run["reason"] == f
    r = _python("-m", "mmftc.cli", "run", "failing.toml", "--controller", "mmftcs", "--out", "out",
                "--no-figure", "-q", cwd=tmp_path)
    assert r.returncode == 0 and "Traceback" not in r.stderr and r.stderr.strip() == "", (r.returncode, r.stderr)
    assert "DIVERGED" in r.stdout
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["metrics"]["stable"] is False


def test_an_exported_plant_that_discards_a_step_ends_the_run_with_the_fmu_message(plant_fmu, tmp_path):
    """Defect 1, the exported plant itself: a fault input it does not allow (sigma_T_fl = 2) makes
    doStep log the variable and return discard; the run ends there with that message."""
    from mmftc.sim.fmuplant import FMUPlant
    d = _short(duration=0.5)
    d.pop("modes")
    d["plant"] = {"fmu": str(plant_fmu), "start": {"sigma_T_fl": 2.0}}
    sc = parse_scenario(d)
    plant = FMUPlant.from_scenario(sc)
    traj = simulate(sc, make_controller("passive", sc.vehicle, sc.Ts), plant=plant)
    assert traj.meta["diverged"] and len(traj) == 1
    assert plant.failure == ("FMU plant plant.fmu failed at t = 0 s: fmi2DoStep returned discard: [error] t = 0 s: "
                             "sigma_T_fl = 2.0 is not allowed: must be in [0, 1]")
    plant.close()
    d["plant"]["start"] = {}                  # the same FMU without the bad input runs to the end
    sc = parse_scenario(d)
    traj = simulate(sc, make_controller("passive", sc.vehicle, sc.Ts), plant=FMUPlant.from_scenario(sc))
    assert not traj.meta["diverged"] and len(traj) == 10


def _cli_has_export_force() -> bool:
    import contextlib
    import io

    from mmftc.cli import build_parser
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            build_parser().parse_args(["export-fmu", "--plant", "--out", "x.fmu", "--force"])
    except SystemExit:
        return False
    return True


def _initial_speed_start(fmu) -> str:
    md = fmpy.read_model_description(str(fmu))
    return float(next(v for v in md.modelVariables if v.name == "initial_speed").start)


def test_export_fmu_refuses_an_existing_file_without_force_and_checks_the_folder(tmp_path, capsys):
    """Defect 2 (library and command line): an existing file is refused unless ``force`` (the old
    file unchanged), a folder that cannot be written is one line, exit 2, and a folder that does not
    exist is made (as ``run --out`` makes its folder's parents); nothing is left behind."""
    import os
    out = tmp_path / "plant.fmu"
    export_plant_fmu(out, initial_speed=20.0)
    before = out.read_bytes()
    with pytest.raises(UserInputError, match=r"plant.fmu already exists: give --force to replace it"):
        export_plant_fmu(out, initial_speed=25.0)
    with pytest.raises(UserInputError, match="already exists"):
        export_controller_fmu("passive", out)
    assert out.read_bytes() == before
    assert export_plant_fmu(out, initial_speed=25.0, force=True) == out
    assert _initial_speed_start(out) == 25.0 and validate_fmu(str(out)) == []
    # the command line without --force: refused, one line, the file as it was
    before = out.read_bytes()
    assert main(["export-fmu", "--plant", "--initial-speed", "30", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "already exists: give --force" in err and len(err.strip().splitlines()) == 1
    assert out.read_bytes() == before
    # a folder that does not exist is made
    deep = tmp_path / "new" / "deeper" / "plant.fmu"
    assert main(["export-fmu", "--plant", "--out", str(deep)]) == 0
    assert deep.is_file() and validate_fmu(str(deep)) == []
    capsys.readouterr()
    # folders that cannot be written: below a file, and (not as root) one without write permission
    (tmp_path / "a-file").write_text("x")
    bad = [tmp_path / "a-file" / "plant.fmu"]
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    if not os.access(locked, os.W_OK):
        bad.append(locked / "plant.fmu")
    if os.path.isdir("/proc/self"):
        bad.append(Path("/proc/self/plant.fmu"))
    try:
        for target in bad:
            with pytest.raises(UserInputError, match="cannot write there"):
                export_plant_fmu(target)
            assert main(["export-fmu", "--plant", "--out", str(target)]) == 2, target
            err = capsys.readouterr().err
            assert "cannot write there" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
            assert not target.exists()
    finally:
        locked.chmod(0o700)
    assert not list(tmp_path.rglob(".*partial*")) and not list(tmp_path.rglob(".*.check"))


@pytest.mark.skipif(not _cli_has_export_force(), reason="needs `mmftc export-fmu --force` (the cli.py change)")
def test_export_fmu_force_on_the_command_line(tmp_path, capsys):
    """Defect 2: ``--force`` replaces an existing FMU (this whole test depends on the cli.py change
    that passes ``force=args.force`` to the export functions)."""
    out = tmp_path / "plant.fmu"
    assert main(["export-fmu", "--plant", "--out", str(out)]) == 0
    assert main(["export-fmu", "--plant", "--initial-speed", "30", "--out", str(out)]) == 2
    assert _initial_speed_start(out) == 20.0
    assert main(["export-fmu", "--plant", "--initial-speed", "30", "--out", str(out), "--force"]) == 0
    assert _initial_speed_start(out) == 30.0
    ctrl = tmp_path / "c.fmu"
    assert main(["export-fmu", "--controller", "passive", "--out", str(ctrl)]) == 0
    assert main(["export-fmu", "--controller", "passive", "--out", str(ctrl)]) == 2
    assert main(["export-fmu", "--controller", "passive", "--out", str(ctrl), "--force"]) == 0
    assert not list(tmp_path.glob(".*partial*"))


def test_the_plant_fmu_fault_inputs_give_the_native_plant_with_the_same_fault(plant_fmu):
    """Defect 11: a motor stuck (stuck_T_fl, stuck_value_T_fl), a steer loss of effectiveness
    (sigma_delta_f) and a motor offset (offset_T_rr) set through the plant FMU's fault inputs,
    the same commands: the trajectory and the sensors' outputs are those of mmftc's plant driven
    by ``ActuatorFault.apply`` of the commands, to 1e-9; the fault inputs are listed, with defaults
    that change nothing."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from mmftc.faults import ActuatorFault
    from mmftc.params import ACTUATORS, vehicle_preset
    from mmftc.vehicle.plant import Plant

    md = read_model_description(str(plant_fmu))
    var = {v.name: v for v in md.modelVariables}
    for a in ACTUATORS:
        assert (float(var[f"sigma_{a}"].start), float(var[f"offset_{a}"].start)) == (1.0, 0.0)
        assert var[f"stuck_{a}"].type == "Boolean" and var[f"stuck_{a}"].start in ("false", False)
        assert float(var[f"stuck_value_{a}"].start) == 0.0
        assert {var[f"{k}_{a}"].causality for k in ("sigma", "offset", "stuck", "stuck_value")} == {"input"}
    vr = {n: v.valueReference for n, v in var.items()}
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(plant_fmu)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="faulty")
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.setReal([vr["initial_speed"]], [20.0])
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.setBoolean([vr["stuck_T_fl"]], [True])
    f.setReal([vr["stuck_value_T_fl"], vr["sigma_delta_f"], vr["offset_T_rr"], vr["sigma_T_fl"]],
              [250.0, 0.5, -40.0, 0.3])                # a stuck actuator's sigma is not used
    fault = ActuatorFault(sigma=(0.5, 1.0, 0.0, 1.0, 1.0, 1.0), delta=(0.0, 0.0, 250.0, 0.0, 0.0, -40.0))
    plant = Plant(vehicle_preset("ddev-midsize", "dry"))
    s = plant.initial_state(20.0)
    mu = np.full(4, 1.0)
    f.setReal([vr[f"mu_{w}"] for w in ("fl", "fr", "rl", "rr")], mu.tolist())
    sensors = ("beta", "gamma", "alpha_f", "alpha_r", "kappa_fl", "kappa_fr", "kappa_rl", "kappa_rr")
    Ts = 0.05
    for k in range(40):
        u = np.array([0.03 * np.sin(0.3 * k), -0.01, 60.0 + 5 * k, 60.0, 40.0, 40.0 - 2 * k])
        f.setReal([vr[a] for a in ACTUATORS], u.tolist())
        f.doStep(currentCommunicationPoint=k * Ts, communicationStepSize=Ts)
        u_act = fault.apply(u)
        s = plant.step(s, u_act, mu, Ts)
        np.testing.assert_allclose(f.getReal([vr[n] for n in PLANT_STATE_NAMES]), s, rtol=1e-9, atol=1e-12,
                                   err_msg=f"state, step {k}")
        np.testing.assert_allclose(f.getReal([vr[n] for n in sensors]), plant.measure(s, u_act), rtol=1e-9,
                                   atol=1e-12, err_msg=f"sensors, step {k}")
        np.testing.assert_allclose(f.getReal([vr["ax"], vr["ay"]]), plant.accelerations(s, u_act, mu), rtol=1e-9,
                                   atol=1e-12, err_msg=f"accelerations, step {k}")
    assert abs(s[2]) > 0.01                     # the stuck motor and the offset turned the car
    f.setBoolean([vr["stuck_T_fl"]], [False])  # released: back to sigma_T_fl = 0.3
    f.setReal([vr["sigma_delta_f"], vr["offset_T_rr"]], [1.0, 0.0])
    f.doStep(currentCommunicationPoint=40 * Ts, communicationStepSize=Ts)
    s = plant.step(s, ActuatorFault(sigma=(1.0, 1.0, 0.3, 1.0, 1.0, 1.0)).apply(u), mu, Ts)
    np.testing.assert_allclose(f.getReal([vr[n] for n in PLANT_STATE_NAMES]), s, rtol=1e-9, atol=1e-12)
    f.terminate()
    f.freeInstance()
