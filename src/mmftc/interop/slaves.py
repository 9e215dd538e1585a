"""The Python side of the FMUs that ``mmftc export-fmu`` writes (pythonfmu ``Fmi2Slave``s).

An exported FMU holds a three-line module that subclasses one of these with its settings
(``CONFIG``: the controller's name and parameters, Ts, the vehicle preset); the FMU's binary
(pythonfmu's) runs it in the host's Python, which must have mmftc (and numpy, numba, DAQP...)
installed.  Variables, SI units, angles in rad:

``ControllerSlave`` (``--controller NAME``)
    inputs    beta, gamma, alpha_f, alpha_r, kappa_fl, kappa_fr, kappa_rl, kappa_rr (the
              measured state x), v, v_ref, delta_driver, mu, ax, ay, mode_signal (Integer,
              the true typical mode for the controllers told it, 8: normal), and the reference
              beta_r, gamma_r, alpha_fr, alpha_rr, kappa_r_fl .. kappa_r_rr (read only with
              internal_reference = false)
    outputs   delta_f, delta_r, T_fl, T_fr, T_rl, T_rr (the command), status (Integer, a
              ``mmftc.control.base.Status``)
    parameters Ts, preset, surface, internal_reference (Boolean: R_r from mmftc's reference
              model on delta_driver, v, v_ref, mu, as mmftc's closed loop computes it), and
              every parameter of the controller (``mmftc controllers --params NAME``)

    ``doStep(t, h)`` is one controller step: it reads the inputs set at t and its outputs
    from then on are the command for the period [t, t + h] (h must be Ts).  A master that sets
    the measurements, steps the controller and then steps the plant with its outputs runs
    mmftc's loop exactly; a parallel (Jacobi) master applies each command one period later.

``PlantSlave`` (``--plant``)
    inputs    delta_f, delta_r, T_fl, T_fr, T_rl, T_rr, mu_fl, mu_fr, mu_rl, mu_rr; the faults, per
              actuator A of those six: sigma_A (loss of effectiveness, default 1), offset_A
              (additive, default 0), stuck_A (Boolean, default false) and stuck_value_A (what a
              stuck actuator delivers, default 0): the plant is driven by ``ActuatorFault.apply``
              of the six inputs (eq. 9, u = sigma*u + offset; stuck: sigma 0 and the value), and
              the defaults leave the inputs exactly as set.  A sigma outside [0, 1] or a value
              that is not finite makes doStep log the variable and return discard
    outputs   the 8DOF state X, Y, psi, vx, vy, gamma, phi, phi_dot, w_fl .. w_rr, ax_f, ay_f;
              what the sensors read: beta, alpha_f, alpha_r, kappa_fl .. kappa_rr, ax, ay;
              the wheel loads Fz_fl .. Fz_rr (all computed from the state and the inputs as set
              now, with the faults applied, so they are those of ``Plant.measure`` and
              ``Plant.accelerations``)
    parameters preset, surface, initial_speed

    ``doStep(t, h)`` integrates the plant over h with the inputs held, faults applied
    (``Plant.step``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING
from xml.etree.ElementTree import SubElement

import numpy as np
from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from mmftc.faults import ActuatorFault
from mmftc.params import ACTUATORS, STATE_NAMES, WHEELS

from mmftc.interop.slaves_names import COMMANDS, REF_INPUTS, SCALAR_INPUTS  # noqa: E402

if TYPE_CHECKING:
    from mmftc.control.base import Controller


class _Slave(Fmi2Slave):
    """A slave whose model description passes FMPy's validation: every output, computed at
    initialisation, is listed in ModelStructure/InitialUnknowns (pythonfmu leaves that out)."""

    config: dict = {}

    def to_xml(self, model_options=None):
        root = super().to_xml(model_options or {})
        structure = root.find("ModelStructure")
        outputs = [i for i, v in enumerate(self.vars.values(), start=1) if v.causality == Fmi2Causality.output]
        if outputs and structure.find("InitialUnknowns") is None:
            node = SubElement(structure, "InitialUnknowns")
            for i in outputs:
                SubElement(node, "Unknown", attrib=dict(index=str(i)))
        for v in root.iter("ScalarVariable"):     # outputs are calculated
            if v.get("causality") == "output":
                v.attrib.pop("initial", None)
                for child in v:
                    child.attrib.pop("start", None)
        return root

    def _param(self, name, cls, value, description="", store=None):
        store = self._params if store is None else store
        store[name] = value
        self.register_variable(cls(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                   description=description, getter=lambda n=name: store[n],
                                   setter=lambda v, n=name: store.__setitem__(n, v)))


def _var_class(kind):
    return {float: Real, int: Integer, bool: Boolean, str: String}[kind]


class ControllerSlave(_Slave):
    """An mmftc controller as an FMI 2.0 co-simulation slave (see the module's text)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        cfg = self.config
        self.author = "mmftc"
        self.description = f"mmftc controller {cfg['controller']!r} ({cfg.get('summary', '')})"
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=float(cfg["Ts"]))
        self._params: dict = {}
        self._ctrl_params: dict = {}
        self._in: dict[str, float] = {}
        self._param("Ts", Real, float(cfg["Ts"]), "control period, s")
        self._param("preset", String, cfg["preset"], "vehicle preset (mmftc vehicle)")
        self._param("surface", String, cfg["surface"], "road surface of the preset")
        self._param("internal_reference", Boolean, True, "compute R_r from mmftc's reference model")
        for p in cfg["params"]:
            self._param(p["name"], _var_class({"float": float, "int": int, "bool": bool, "str": str}[p["kind"]]),
                        p["value"], p["help"], store=self._ctrl_params)
        for name in tuple(STATE_NAMES) + SCALAR_INPUTS + REF_INPUTS:
            self._in[name] = 0.0
            self.register_variable(Real(name, causality=Fmi2Causality.input, start=0.0,
                                        getter=lambda n=name: self._in[n],
                                        setter=lambda v, n=name: self._in.__setitem__(n, float(v))))
        self._in["v"] = self._in["v_ref"] = 20.0
        self._in["mu"] = 1.0
        self._in["mode_signal"] = 8
        self.register_variable(Integer("mode_signal", causality=Fmi2Causality.input,
                                       variability=Fmi2Variability.discrete,
                                       getter=lambda: self._in["mode_signal"],
                                       setter=lambda v: self._in.__setitem__("mode_signal", int(v))))
        self._u = np.zeros(6)
        self._status = 0
        for i, name in enumerate(COMMANDS):
            self.register_variable(Real(name, causality=Fmi2Causality.output, getter=lambda i=i: float(self._u[i])))
        self.register_variable(Integer("status", causality=Fmi2Causality.output, variability=Fmi2Variability.discrete,
                                       getter=lambda: int(self._status)))
        self._controller: Controller | None = None

    def exit_initialization_mode(self) -> bool:
        from mmftc.control.registry import make_controller
        from mmftc.params import vehicle_preset
        from mmftc.sim.loop import LoopConfig
        from mmftc.vehicle.model import ModelParams

        cfg = self.config
        self._vehicle = vehicle_preset(self._params["preset"], self._params["surface"])
        self._controller = make_controller(cfg["controller"], self._vehicle, float(self._params["Ts"]),
                                           **self._ctrl_params)
        self._controller.reset()
        self._refcfg = LoopConfig().reference
        self._mp_cache: dict[float, ModelParams] = {}
        self._u = np.zeros(6)
        self._u_prev = np.zeros(6)
        self._k = 0
        return True

    def _reference(self, delta, v, v_ref, mu):
        from mmftc.vehicle.model import ModelParams
        from mmftc.vehicle.reference import reference

        mp = self._mp_cache.get(mu)
        if mp is None:
            mp = self._mp_cache[mu] = ModelParams.from_vehicle(self._vehicle, mu=mu)
        veh = self._vehicle
        return reference(delta, v, v_ref, mu, mp, veh.body, self._refcfg, veh.tyre)

    def do_step(self, current_time, step_size):
        from mmftc.control.base import Observation

        Ts = float(self._params["Ts"])
        if not math.isclose(step_size, Ts, rel_tol=1e-9, abs_tol=1e-12):
            self.log(f"doStep with step size {step_size:g} s: this controller runs at Ts = {Ts:g} s")
            return False
        i = self._in
        x = np.array([i[n] for n in STATE_NAMES])
        if self._params["internal_reference"]:
            ref = self._reference(i["delta_driver"], i["v"], i["v_ref"], i["mu"])
        else:
            ref = np.array([i[n] for n in REF_INPUTS])
        obs = Observation(k=self._k, t=float(current_time), x=x, ref=ref, v=i["v"], v_ref=i["v_ref"],
                          delta_driver=i["delta_driver"], mu=i["mu"], u_prev=self._u_prev.copy(),
                          ax=i["ax"], ay=i["ay"], mode_signal=int(i["mode_signal"]))
        cmd = self._controller.step(obs)
        u = np.asarray(cmd.u, dtype=float)
        if u.shape != (6,) or not np.all(np.isfinite(u)):   # as mmftc's loop: hold the last command
            u = self._u_prev.copy()
        self._u, self._status = u, int(cmd.status)
        self._u_prev = u
        self._k += 1
        return True


class PlantSlave(_Slave):
    """mmftc's 8DOF plant as an FMI 2.0 co-simulation slave (see the module's text)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        from mmftc.vehicle.plant import PLANT_STATE_NAMES

        cfg = self.config
        self.author = "mmftc"
        self.description = f"mmftc 8DOF vehicle plant (preset {cfg['preset']!r})"
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.05)
        self._params: dict = {}
        self._param("preset", String, cfg["preset"], "vehicle preset (mmftc vehicle)")
        self._param("surface", String, cfg["surface"], "road surface of the preset")
        self._param("initial_speed", Real, float(cfg["initial_speed"]), "initial speed, m/s")
        self._u = np.zeros(6)
        self._mu = np.full(4, float(cfg["mu"]))
        for j, name in enumerate(ACTUATORS):
            self.register_variable(Real(name, causality=Fmi2Causality.input, start=0.0,
                                        getter=lambda j=j: float(self._u[j]),
                                        setter=lambda v, j=j: self._set_u(j, v)))
        for j, w in enumerate(WHEELS):
            self.register_variable(Real(f"mu_{w}", causality=Fmi2Causality.input,
                                        getter=lambda j=j: float(self._mu[j]),
                                        setter=lambda v, j=j: self._set_mu(j, v)))
        self._s = np.zeros(len(PLANT_STATE_NAMES))
        for j, name in enumerate(PLANT_STATE_NAMES):
            self.register_variable(Real(name, causality=Fmi2Causality.output, getter=lambda j=j: float(self._s[j])))
        for name in (n for n in STATE_NAMES if n != "gamma"):
            jj = STATE_NAMES.index(name)
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        getter=lambda jj=jj: float(self._derived()["x"][jj])))
        for j, name in enumerate(("ax", "ay")):
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        getter=lambda j=j: float(self._derived()["acc"][j])))
        for j, w in enumerate(WHEELS):
            self.register_variable(Real(f"Fz_{w}", causality=Fmi2Causality.output,
                                        getter=lambda j=j: float(self._derived()["fz"][j])))
        # the faults (registered last: the other variables keep their value references)
        self._faults: dict[str, list] = {"sigma": [1.0] * 6, "offset": [0.0] * 6, "stuck": [False] * 6,
                                         "stuck_value": [0.0] * 6}
        for j, name in enumerate(ACTUATORS):
            for key, cls, start, what in (("sigma", Real, 1.0, "loss of effectiveness (eq. 9), in [0, 1]"),
                                          ("offset", Real, 0.0, "additive fault (eq. 9), SI units"),
                                          ("stuck", Boolean, False, "stuck: delivers stuck_value, not the input"),
                                          ("stuck_value", Real, 0.0, "what the actuator delivers when stuck")):
                conv = bool if cls is Boolean else float
                self.register_variable(cls(f"{key}_{name}", causality=Fmi2Causality.input, start=start,
                                           variability=Fmi2Variability.discrete if cls is Boolean else None,
                                           description=f"{name}: {what}",
                                           getter=lambda k=key, j=j: self._faults[k][j],
                                           setter=lambda v, k=key, j=j, c=conv: self._set_fault(k, j, c(v))))
        self._fault: ActuatorFault | str | None = None
        self._plant = None
        self._cache = None

    def _set_u(self, j, v):
        self._u = self._u.copy()
        self._u[j] = float(v)
        self._cache = None

    def _set_mu(self, j, v):
        self._mu = self._mu.copy()
        self._mu[j] = float(v)
        self._cache = None

    def _set_fault(self, key, j, v):
        self._faults[key][j] = v
        self._fault = None
        self._cache = None

    def _actuator_fault(self) -> ActuatorFault | str:
        """The fault inputs as mmftc's ``ActuatorFault`` (a stuck actuator: sigma 0 and its value),
        or why they are not one (the variable, its value, what is allowed)."""
        if self._fault is None:
            f = self._faults
            sigma = tuple(0.0 if st else float(sg) for sg, st in zip(f["sigma"], f["stuck"]))
            delta = tuple(float(v) if st else float(d) for d, v, st in zip(f["offset"], f["stuck_value"], f["stuck"]))
            try:
                self._fault = ActuatorFault(sigma, delta)
            except ValueError as e:
                msg = str(e)
                for j, a in enumerate(ACTUATORS):
                    msg = msg.replace(f"ActuatorFault.sigma[{a}]", f"sigma_{a}").replace(
                        f"ActuatorFault.delta[{a}]", f"stuck_value_{a}" if f["stuck"][j] else f"offset_{a}")
                self._fault = msg
        return self._fault

    def _applied(self) -> np.ndarray | None:
        """The six actuator values the plant gets: the inputs with the faults applied (None: the
        fault inputs are not allowed)."""
        fault = self._actuator_fault()
        if isinstance(fault, str):
            return None
        return self._u if fault.is_nominal else fault.apply(self._u)

    def exit_initialization_mode(self):
        from mmftc.params import vehicle_preset
        from mmftc.vehicle.plant import Plant

        self._plant = Plant(vehicle_preset(self._params["preset"], self._params["surface"]))
        self._s = self._plant.initial_state(float(self._params["initial_speed"]))
        self._cache = None
        return True

    def _derived(self) -> dict:
        if self._plant is None:     # before initialisation
            return {"x": np.zeros(8), "acc": np.zeros(2), "fz": np.zeros(4)}
        if self._cache is None:
            p, s, u = self._plant, self._s, self._applied()
            if u is None:           # fault inputs not allowed: doStep says why
                return {"x": np.full(8, np.nan), "acc": (math.nan, math.nan), "fz": p.vertical_loads(s)}
            ax, ay = p.accelerations(s, u, self._mu)
            self._cache = {"x": p.measure(s, u), "acc": (float(ax), float(ay)), "fz": p.vertical_loads(s)}
        return self._cache

    def do_step(self, current_time, step_size):
        u = self._applied()
        if u is None:
            self.log(f"t = {current_time:g} s: {self._actuator_fault()}", Fmi2Status.error)
            return False
        self._s = self._plant.step(self._s, u, self._mu, float(step_size))
        self._cache = None
        return bool(np.all(np.isfinite(self._s)))
