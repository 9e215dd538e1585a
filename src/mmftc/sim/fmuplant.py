"""An FMU as the plant: a scenario's ``[plant] fmu = "car.fmu"``, run through FMPy.

The FMU is a co-simulation unit (FMI 2.0; FMI 3.0 where FMPy supports it) that takes the six
actuator values (and, if it has them, the friction under each wheel) and gives what the
sensors and the record need.  The mapping table says which FMU variable is which mmftc
quantity; every quantity has a default FMU name, its own (so an FMU written by
``mmftc export-fmu --plant`` needs no table)::

    [plant]
    fmu = "car.fmu"
    inputs = { delta_f = "steer_front", T_fl = "wheel_torque[1]" }
    outputs = { vx = "vx_body", alpha_f = "slip_angle_front" }
    parameters = { initial_speed = "v0" }
    start = { "tyre.mu0" = 0.9 }             # any FMU variable -> a start value
    record = ["phi", "w_fl"]                 # more FMU outputs recorded as columns

The quantities (``INPUTS``, ``OUTPUTS``, ``PARAMETERS`` below; SI units, angles in rad):

- inputs, required: ``delta_f, delta_r`` (road-wheel steer), ``T_fl, T_fr, T_rl, T_rr``
  (wheel torques, N·m); optional: ``mu_fl, mu_fr, mu_rl, mu_rr`` (road friction).
- outputs, required: ``X, Y, psi, vx, vy, gamma`` (position, heading, body-frame velocity of
  the CG, yaw rate), ``ax, ay`` (CG acceleration, body frame), ``alpha_f, alpha_r`` (axle slip
  angles), ``kappa_fl, kappa_fr, kappa_rl, kappa_rr`` (slip ratios); optional: ``beta``
  (sideslip; default ``atan2(vy, max(vx, 2 m/s))``), ``Fz_fl .. Fz_rr`` (wheel loads, N;
  recorded as NaN when absent).
- parameters, optional: ``initial_speed`` (m/s; set before initialisation when the FMU has it,
  else the FMU starts as it is).

A required quantity whose FMU variable is missing, a mapped name that is not in the FMU, or a
variable of the wrong type or causality is a ``UserInputError`` naming it (the CLI: one
line, exit 2).  Every mapped variable must be a Real (FMI 3.0: Float64 or Float32); inputs
must have causality ``input``, outputs ``output`` or ``local``, parameters ``parameter``.

A failure inside the FMU during a run (a call that returns discard, error or fatal, or an FMI
3.0 FMU that asks to terminate) is not an exception: the plant records why in ``failure``
(one line: the FMU, the time, the FMI function, its status and the FMU's last error message),
stops calling that instance, and returns a state that is not finite, so that the loop ends the
run as diverged.  An instance that returned fatal is never called again, not even to free it
(FMI 2.0: after fmi2Fatal no function may be called; pythonfmu's binary, whose FMUs
``mmftc export-fmu`` writes, has already released the Python object on the exception it turned
into fatal, and freeing the instance releases it again: a segfault): it is left as it is for
the rest of the process (``ABANDONED_FMUS``).  After error it is freed without ``terminate``.
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mmftc.errors import UserInputError
from mmftc.params import ACTUATORS, WHEELS
from mmftc.vehicle.protocol import KINEMATIC_STATE_NAMES

INPUTS_REQUIRED: tuple[str, ...] = tuple(ACTUATORS)
INPUTS_OPTIONAL: tuple[str, ...] = tuple(f"mu_{w}" for w in WHEELS)
INPUTS = INPUTS_REQUIRED + INPUTS_OPTIONAL
SENSOR_OUTPUTS: tuple[str, ...] = ("ax", "ay", "alpha_f", "alpha_r") + tuple(f"kappa_{w}" for w in WHEELS)
OUTPUTS_REQUIRED: tuple[str, ...] = KINEMATIC_STATE_NAMES + SENSOR_OUTPUTS
OUTPUTS_OPTIONAL: tuple[str, ...] = ("beta",) + tuple(f"Fz_{w}" for w in WHEELS)
OUTPUTS = OUTPUTS_REQUIRED + OUTPUTS_OPTIONAL
PARAMETERS: tuple[str, ...] = ("initial_speed",)
V_MIN = 2.0
"""Speed below which the default sideslip holds the denominator, m/s (the 8DOF plant's v_min)."""

_REAL = {"Real", "Float64", "Float32"}
FMI_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_ERROR, _FATAL = 3, 4
_MESSAGES_KEPT = 20
ABANDONED_FMUS: list = []
"""FMU instances that returned fatal, with their callbacks: never called again, never freed, kept
so that nothing they hold (the logger callback the binary points to) is collected."""


def _require_fmpy():
    try:
        import fmpy  # noqa: F401
    except ImportError:
        raise UserInputError("[plant] fmu needs FMPy: pip install 'mmftc[fmi]' (or pip install fmpy)") from None


@dataclass(frozen=True)
class _Var:
    name: str
    vr: int
    type: str
    causality: str


def _resolve(mapping: dict[str, str], known: tuple[str, ...], required: tuple[str, ...], what: str,
             variables: dict, causalities: set[str], fmu: str) -> dict[str, _Var]:
    """mmftc quantity -> FMU variable, checked; a quantity left out of an optional set is absent."""
    for q in mapping:
        if q not in known:
            raise UserInputError(f"{fmu}: [plant] {what}.{q}: not an mmftc {what[:-1]}; allowed: {', '.join(known)}")
    out = {}
    for q in known:
        name = mapping.get(q, q)
        v = variables.get(name)
        if v is None:
            if q in required or q in mapping:
                listed = sorted(n for n, x in variables.items() if x.causality in causalities)
                raise UserInputError(f"{fmu}: [plant] {what}.{q} = {name!r}: no such variable in the FMU "
                                     f"(its {'/'.join(sorted(causalities))} variables: {', '.join(listed) or 'none'})")
            continue
        if v.type not in _REAL:
            raise UserInputError(f"{fmu}: [plant] {what}.{q} = {name!r} is a {v.type} variable: must be Real")
        if v.causality not in causalities:
            raise UserInputError(f"{fmu}: [plant] {what}.{q} = {name!r} has causality {v.causality!r}: "
                                 f"must be {' or '.join(sorted(causalities))}")
        out[q] = _Var(name, v.valueReference, v.type, v.causality)
    return out


def _logger(messages: list[str]):
    """An FMU logger that keeps the last messages of status warning or worse in ``messages``
    (nothing is printed: a failure's message goes into ``FMUPlant.failure``)."""
    def log(status, message) -> None:
        try:
            if status >= 1:
                text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
                label = FMI_STATUS[status] if 0 <= status < len(FMI_STATUS) else str(status)
                messages.append(f"[{label}] {' '.join(text.split())}")
                del messages[:-_MESSAGES_KEPT]
        except Exception:   # noqa: BLE001 - nothing may raise through the FMU's C frames
            pass
    return log


class FMUPlant:
    """A co-simulation FMU behind the plant protocol (``mmftc.vehicle.protocol``).

    The state is ``[X, Y, psi, vx, vy, gamma] + record`` as read from the FMU after each
    step; the FMU keeps the rest.  ``initial_state`` instantiates the FMU afresh (a run per
    instance), ``close`` frees it and deletes the extracted files.
    """

    def __init__(self, fmu: str | Path, inputs: dict[str, str] | None = None,
                 outputs: dict[str, str] | None = None, parameters: dict[str, str] | None = None,
                 start: dict | None = None, record: list[str] | tuple[str, ...] = (),
                 step_size: float | None = None, instance_name: str = "plant"):
        _require_fmpy()
        from fmpy import read_model_description, supported_platforms
        from fmpy.model_description import ValidationError

        self.path = Path(fmu)
        where = str(self.path)
        if not self.path.is_file():
            raise UserInputError(f"[plant] fmu = {where!r}: no such file")
        try:
            md = read_model_description(str(self.path), validate=False)
        except (ValidationError, Exception) as e:  # a zip without modelDescription.xml, bad XML
            raise UserInputError(f"[plant] fmu = {where!r}: not an FMU FMPy can read ({e})") from None
        if md.coSimulation is None:
            raise UserInputError(f"{where}: the FMU has no co-simulation interface (only model exchange)")
        self.fmi_version = md.fmiVersion
        if not (self.fmi_version.startswith("2.") or self.fmi_version.startswith("3.")):
            raise UserInputError(f"{where}: FMI {self.fmi_version} is not supported: allowed 2.0, 3.0")
        from fmpy import platform as host_platform
        plats = supported_platforms(str(self.path))
        if host_platform not in plats:
            raise UserInputError(f"{where}: the FMU has no binary for this platform ({host_platform}); it has: "
                                 f"{', '.join(plats) or 'none'} (compile its sources with fmpy first)")
        self.model_description = md
        self.name = f"fmu:{md.modelName}"
        variables = {v.name: v for v in md.modelVariables}
        self._variables = variables
        self.inputs = _resolve(dict(inputs or {}), INPUTS, INPUTS_REQUIRED, "inputs", variables, {"input"}, where)
        self.outputs = _resolve(dict(outputs or {}), OUTPUTS, OUTPUTS_REQUIRED, "outputs", variables,
                                {"output", "local"}, where)
        self.parameters = _resolve(dict(parameters or {}), PARAMETERS, (), "parameters", variables,
                                   {"parameter"}, where)
        self.start = dict(start or {})
        for name in self.start:
            if name not in variables:
                raise UserInputError(f"{where}: [plant] start.{name}: no such variable in the FMU")
        self.record = tuple(record)
        rec = {}
        for name in self.record:
            v = variables.get(name)
            if v is None:
                raise UserInputError(f"{where}: [plant] record: {name!r}: no such variable in the FMU")
            if v.type not in _REAL:
                raise UserInputError(f"{where}: [plant] record: {name!r} is a {v.type} variable: must be Real")
            if name in KINEMATIC_STATE_NAMES:
                raise UserInputError(f"{where}: [plant] record: {name!r} is recorded already")
            rec[name] = v.valueReference
        self.state_names: tuple[str, ...] = KINEMATIC_STATE_NAMES + self.record
        self._vr_state = [self.outputs[q].vr for q in KINEMATIC_STATE_NAMES] + list(rec.values())
        self._vr_u = [self.inputs[a].vr for a in INPUTS_REQUIRED]
        self._vr_mu = [self.inputs[q].vr for q in INPUTS_OPTIONAL if q in self.inputs]
        self._has_mu = len(self._vr_mu) == 4
        if self._vr_mu and not self._has_mu:
            raise UserInputError(f"{where}: [plant] inputs: give all four of {', '.join(INPUTS_OPTIONAL)} or none")
        self._vr_x = [self.outputs[q].vr for q in ("gamma", "alpha_f", "alpha_r") + SENSOR_OUTPUTS[4:]]
        self._vr_beta = self.outputs["beta"].vr if "beta" in self.outputs else None
        self._vr_acc = [self.outputs["ax"].vr, self.outputs["ay"].vr]
        fz = [f"Fz_{w}" for w in WHEELS]
        self._vr_fz = [self.outputs[q].vr for q in fz] if all(q in self.outputs for q in fz) else None
        self.step_size = step_size
        self.instance_name = instance_name
        self._unzipdir = None
        self._fmu: Any = None           # fmpy's FMU2Slave/FMU3Slave while instantiated (fmpy ships no types)
        self._callbacks = None
        self._t = self._t_call = 0.0
        self._errored = False
        self.failure = ""
        """Why the FMU failed in this run (one line), or "" while it works; a state that is not
        finite comes back from then on, and the FMU instance is not called again."""
        self.messages: list[str] = []
        """The FMU's last log messages of status warning or worse in this run."""

    # ------------------------------------------------------------------
    @classmethod
    def from_scenario(cls, scenario) -> FMUPlant:
        """The plant of a scenario's ``[plant]`` table (a relative path is the scenario file's)."""
        spec = scenario.spec.plant
        path = Path(spec.fmu)
        src = Path(scenario.source)
        if not path.is_absolute() and src.suffix == ".toml" and src.is_file():
            path = src.parent / path
        if spec.step_size is not None:
            n = scenario.Ts / spec.step_size
            if abs(n - round(n)) > 1e-9 or round(n) < 1:
                raise UserInputError(f"{scenario.source}: [plant] step_size = {spec.step_size:g} s does not "
                                     f"divide Ts = {scenario.Ts:g} s")
        return cls(path, spec.inputs, spec.outputs, spec.parameters, spec.start, spec.record, spec.step_size)

    # ------------------------------------------------------------------
    def _set(self, vrs, values):
        if self.fmi_version.startswith("2."):
            self._fmu.setReal(vrs, values)
        else:
            self._fmu.setFloat64(vrs, values)

    def _get(self, vrs) -> list[float]:
        if self.fmi_version.startswith("2."):
            return self._fmu.getReal(vrs)
        return self._fmu.getFloat64(vrs)

    # ---- failures ----------------------------------------------------------------------------
    def _fail(self, function: str, status: int | None, t: float, what: str = "") -> None:
        """Record the failure; a fatal instance is abandoned (never called again, never freed)."""
        label = (FMI_STATUS[status] if status is not None and 0 <= status < len(FMI_STATUS)
                 else f"the illegal status {status}" if status is not None else "")
        said = next((m for m in reversed(self.messages) if not m.startswith(("[ok]", "[warning]"))), "")
        if len(said) > 300:
            said = said[:297] + "..."
        head = f"FMU plant {self.path.name} failed at t = {t:.6g} s: "
        body = what or f"{function} returned {label}"
        self.failure = head + body + (f": {said}" if said else "")
        if status is None or not 0 <= status < _FATAL:     # fatal, pending, illegal, no instance
            if self._fmu is not None:
                ABANDONED_FMUS.append((self._fmu, self._callbacks))
            self._fmu = None
        elif status == _ERROR:
            self._errored = True

    def _guarded(self, call, *args):
        """``call(*args)``, or None if the FMU failed before or fails in it (``_fail``, at the time
        ``_t_call``)."""
        from fmpy.fmi1 import FMICallException
        if self.failure:
            return None
        try:
            return call(*args)
        except FMICallException as e:
            self._fail(e.function, e.status, self._t_call)
            return None

    def _nan_state(self) -> np.ndarray:
        return np.full(len(self.state_names), np.nan)

    def _set_start(self, name, value):
        v = self._variables[name]
        vr = [v.valueReference]
        f = self._fmu
        two = self.fmi_version.startswith("2.")
        try:
            if v.type in _REAL:
                self._set(vr, [float(value)])
            elif v.type in ("Integer", "Int32", "Int64", "Int16", "Int8", "UInt8", "UInt16", "UInt32", "UInt64",
                            "Enumeration"):
                if isinstance(value, bool) or int(value) != value:
                    raise TypeError
                setter = f.setInteger if two else getattr(f, f"set{'Int64' if v.type == 'Enumeration' else v.type}")
                setter(vr, [int(value)])
            elif v.type == "Boolean":
                if not isinstance(value, bool):
                    raise TypeError
                f.setBoolean(vr, [value])
            elif v.type == "String":
                if not isinstance(value, str):
                    raise TypeError
                f.setString(vr, [value])
            else:
                raise TypeError
        except (TypeError, ValueError):
            raise UserInputError(f"{self.path}: [plant] start.{name} = {value!r}: "
                                 f"the FMU variable is a {v.type}") from None

    def _instantiate(self):
        from fmpy import extract
        self.close()
        self.failure, self.messages, self._errored = "", [], False
        logger = _logger(self.messages)
        md = self.model_description
        self._unzipdir = extract(str(self.path))
        kw = dict(guid=md.guid, unzipDirectory=self._unzipdir,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=self.instance_name)
        if self.fmi_version.startswith("2."):
            from ctypes import byref

            from fmpy.fmi1 import calloc, free
            from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                                   fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: logger(status, msg))
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            try:
                from fmpy.logging import addLoggerProxy     # formats the message's variadic arguments
                addLoggerProxy(byref(cb))
            except Exception:   # noqa: BLE001 - without the proxy the messages come unformatted
                pass
            self._callbacks = cb
            self._fmu = FMU2Slave(**kw)
            self._fmu.instantiate(callbacks=cb, loggingOn=True)
            self._fmu.setupExperiment(startTime=0.0)
        else:
            from fmpy.fmi3 import FMU3Slave
            self._callbacks = None      # the FMU3Slave keeps its callback
            self._fmu = FMU3Slave(**kw)
            self._fmu.instantiate(loggingOn=True, logMessage=lambda env, status, cat, msg: logger(status, msg))

    def _initialise(self, speed: float) -> None:
        for name, value in self.start.items():
            self._set_start(name, value)
        if "initial_speed" in self.parameters:
            self._set([self.parameters["initial_speed"].vr], [float(speed)])
        if self.fmi_version.startswith("2."):
            self._fmu.enterInitializationMode()
        else:
            self._fmu.enterInitializationMode(startTime=0.0)
        self._fmu.exitInitializationMode()

    def initial_state(self, speed: float) -> np.ndarray:
        """The FMU instantiated afresh and initialised.  An FMU that fails here gives a state that
        is not finite and its ``failure``; a start value of the wrong type is a ``UserInputError``."""
        from fmpy.fmi1 import FMICallException
        self._t = self._t_call = 0.0
        try:
            self._instantiate()
        except FMICallException as e:       # setupExperiment
            self._fail(e.function, e.status, 0.0)
            return self._nan_state()
        except Exception as e:   # noqa: BLE001 - the binary did not load, or fmi2Instantiate gave NULL
            if self._fmu is not None and not getattr(self._fmu, "component", None):
                self._fmu = None            # no instance to free
            self._fail("instantiate", None, 0.0,
                       f"the FMU could not be instantiated ({type(e).__name__}: {' '.join(str(e).split())})")
            return self._nan_state()
        self._guarded(self._initialise, speed)
        s = self._guarded(self._get, self._vr_state)
        return self._nan_state() if s is None else np.array(s, dtype=float)

    def _inputs(self, u, mu=None) -> None:
        self._set(self._vr_u, [float(x) for x in np.asarray(u, dtype=float)])
        if mu is not None and self._has_mu:
            self._set(self._vr_mu, [float(x) for x in np.broadcast_to(np.asarray(mu, dtype=float), (4,))])

    def _step(self, u, mu, dt: float):
        self._inputs(u, mu)
        h = self.step_size or dt
        n = max(1, int(round(dt / h)))
        for i in range(n):
            t = self._t_call = self._t + i * (dt / n)
            if self.fmi_version.startswith("2."):
                self._fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt / n)
            else:
                _, terminate, _, _ = self._fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt / n)
                if terminate:
                    self._fail("fmi3DoStep", 0, t + dt / n, "the FMU asked to terminate the simulation")
                    return None
        return self._get(self._vr_state)

    def step(self, s, u, mu, dt: float) -> np.ndarray:
        self._t_call = self._t
        out = self._guarded(self._step, u, mu, dt)
        if out is not None:
            self._t += dt
        return self._nan_state() if out is None else np.array(out, dtype=float)

    def _measure(self, s, u):
        self._inputs(u)
        vals = self._get(self._vr_x)
        if self._vr_beta is not None:
            beta = self._get([self._vr_beta])[0]
        else:
            beta = math.atan2(float(s[4]), max(float(s[3]), V_MIN))
        return [beta] + list(vals)

    def measure(self, s, u) -> np.ndarray:
        self._t_call = self._t
        x = self._guarded(self._measure, s, u)
        return np.full(1 + len(self._vr_x), np.nan) if x is None else np.array(x, dtype=float)

    def _accelerations(self, u, mu):
        self._inputs(u, mu)
        return self._get(self._vr_acc)

    def accelerations(self, s, u, mu):
        self._t_call = self._t
        a = self._guarded(self._accelerations, u, mu)
        if a is None:
            return math.nan, math.nan
        return float(a[0]), float(a[1])

    def vertical_loads(self, s) -> np.ndarray:
        if self._vr_fz is None:
            return np.full(4, np.nan)
        self._t_call = self._t
        fz = self._guarded(self._get, self._vr_fz)
        return np.full(4, np.nan) if fz is None else np.array(fz, dtype=float)

    def close(self) -> None:
        """Free the FMU instance and delete its extracted files (an instance that returned fatal
        is not freed: see the module's text; one that returned error is freed without terminate)."""
        if self._fmu is not None:
            if not self._errored:
                try:
                    self._fmu.terminate()
                except Exception:   # noqa: BLE001 - an instance that failed is freed all the same
                    pass
            try:
                self._fmu.freeInstance()
            except Exception:   # noqa: BLE001
                pass
            self._fmu = None
        self._callbacks = None
        if self._unzipdir is not None:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            self._unzipdir = None

    def __del__(self):
        try:
            self.close()
        except Exception:   # noqa: BLE001 - at interpreter exit
            pass

