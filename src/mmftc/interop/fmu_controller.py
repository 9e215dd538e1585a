"""A co-simulation FMU as an mmftc controller (``step(obs) -> Command``), through FMPy.

Made for FMUs with the variables of ``mmftc export-fmu --controller`` (``mmftc.interop.slaves``):
each step sets the measurements (and the reference, and the true mode for controllers told
it), calls ``doStep(t, Ts)`` and reads the six commands.  This is how the tests run an
exported controller in mmftc's closed loop and compare it with the native one.

An FMU call that fails in ``step`` raises ``FMUControllerError`` (a ``RuntimeError``, one line:
the FMU, the time, the FMI function and its status); an instance that returned fatal is never
called again, not even to free it (FMI 2.0; and pythonfmu's binary has released the Python
object already: freeing or terminating it then can segfault), as ``mmftc.sim.fmuplant`` does.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np

from mmftc.control.base import Command, StatefulController
from mmftc.errors import UserInputError
from mmftc.interop.slaves_names import COMMANDS, REF_INPUTS, SCALAR_INPUTS, STATE_INPUTS


class FMUControllerError(RuntimeError):
    """An FMU controller's FMU failed during a run."""


class FMUController(StatefulController):
    """An FMU controller; ``start`` sets parameters (name -> value) before initialisation.

    Its run state lives in the FMU: ``snapshot``/``restore`` are not supported (``state`` is
    the step count only)."""

    def __init__(self, fmu: str | Path, Ts: float, start: dict | None = None, name: str | None = None):
        try:
            from fmpy import read_model_description
        except ImportError:
            raise UserInputError("an FMU controller needs FMPy: pip install 'mmftc[fmi]'") from None
        self.path = Path(fmu)
        if not self.path.is_file():
            raise UserInputError(f"FMU {str(self.path)!r}: no such file")
        self.md = read_model_description(str(self.path))
        if not self.md.fmiVersion.startswith("2.") or self.md.coSimulation is None:
            raise UserInputError(f"{self.path}: an FMU controller must be FMI 2.0 co-simulation")
        self.Ts = float(Ts)
        self.name = name or f"fmu:{self.md.modelName}"
        self.start = dict(start or {})
        self._vars = {v.name: v for v in self.md.modelVariables}
        need = STATE_INPUTS + SCALAR_INPUTS + COMMANDS
        missing = [n for n in need if n not in self._vars]
        if missing:
            raise UserInputError(f"{self.path}: not an mmftc controller FMU: no variable {', '.join(missing)}")
        vr = {n: v.valueReference for n, v in self._vars.items()}
        self._vr_x = [vr[n] for n in STATE_INPUTS]
        self._vr_ref = [vr[n] for n in REF_INPUTS if n in vr]
        self._vr_scalar = [vr[n] for n in SCALAR_INPUTS]
        self._vr_mode = vr.get("mode_signal")
        self._vr_u = [vr[n] for n in COMMANDS]
        self._vr_status = vr.get("status")
        self._fmu: Any = None           # fmpy's FMU2Slave while instantiated (fmpy ships no types)
        self._dir = None
        self._errored = False
        self.reset()

    def initial_state(self):
        return 0

    def reset(self) -> None:
        from fmpy import extract
        from fmpy.fmi2 import FMU2Slave

        self.close()
        self._errored = False
        self._dir = extract(str(self.path))
        self._fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self._dir,
                              modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="controller")
        f = self._fmu
        f.instantiate()
        f.setupExperiment(startTime=0.0)
        for k, v in self.start.items():
            var = self._vars.get(k)
            if var is None:
                raise UserInputError(f"{self.path}: no FMU variable {k!r} to set")
            setter, cast = {"Real": (f.setReal, float), "Integer": (f.setInteger, int),
                            "Boolean": (f.setBoolean, bool), "String": (f.setString, str)}[var.type]
            setter([var.valueReference], [cast(v)])
        f.enterInitializationMode()
        f.exitInitializationMode()
        super().reset()

    def step(self, obs) -> Command:
        from fmpy.fmi1 import FMICallException
        if self._fmu is None:
            raise FMUControllerError(f"FMU controller {self.path.name}: its FMU failed earlier in this run")
        try:
            return self._step(obs)
        except FMICallException as e:
            from mmftc.sim.fmuplant import ABANDONED_FMUS, FMI_STATUS
            label = FMI_STATUS[e.status] if 0 <= e.status < len(FMI_STATUS) else f"the illegal status {e.status}"
            if not 0 <= e.status < 4:               # fatal: never call this instance again
                ABANDONED_FMUS.append((self._fmu, None))
                self._fmu = None
            elif e.status == 3:
                self._errored = True
            raise FMUControllerError(f"FMU controller {self.path.name} failed at t = {float(obs.t):.6g} s: "
                                     f"{e.function} returned {label}") from None

    def _step(self, obs) -> Command:
        f = self._fmu
        f.setReal(self._vr_x, [float(a) for a in obs.x])
        if self._vr_ref:
            f.setReal(self._vr_ref, [float(a) for a in obs.ref])
        f.setReal(self._vr_scalar, [float(obs.v), float(obs.v_ref), float(obs.delta_driver), float(obs.mu),
                                    float(obs.ax), float(obs.ay)])
        if self._vr_mode is not None and obs.mode_signal is not None:
            f.setInteger([self._vr_mode], [int(obs.mode_signal)])
        f.doStep(currentCommunicationPoint=float(obs.t), communicationStepSize=self.Ts)
        u = np.array(f.getReal(self._vr_u), dtype=float)
        status = int(f.getInteger([self._vr_status])[0]) if self._vr_status is not None else 0
        self._state = self._state + 1
        return Command(u=u, status=status)

    def restore(self, state) -> None:
        raise NotImplementedError("an FMU controller keeps its run state in the FMU: no restore")

    def close(self) -> None:
        if self._fmu is not None:
            calls = (self._fmu.freeInstance,) if self._errored else (self._fmu.terminate, self._fmu.freeInstance)
            for call in calls:
                try:
                    call()
                except Exception:   # noqa: BLE001
                    pass
            self._fmu = None
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None

    def __del__(self):
        try:
            self.close()
        except Exception:   # noqa: BLE001
            pass
