"""The fault-tolerant controller set: one LQR-MPC per typical operating mode, and the observer.

Per sample the bank linearises the model once (all modes share it: the model is
affine in u, and a mode only changes how the input is delivered), takes the
measured state into steer-free coordinates, and solves the QPs of the modes
asked for.  The terminal weights come from a Riccati schedule: solved once per
mode and grid speed (``MPCConfig.speed_step``) and road friction, at the straight-
ahead design point, then cached.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from mmftc.control.lqr_mpc import (LQRMPC, LQRDesign, MPCConfig, MPCResult, StepModel, design_lqr,
                                   predict_free, step_model)
from mmftc.control.observer import ObserverConfig, StuckFaultObserver
from mmftc.control.scaling import Scaling
from mmftc.faults import TYPICAL_MODES, TypicalMode
from mmftc.params import Vehicle
from mmftc.vehicle.model import S_STEER, ModelParams, kinematic_steer
from mmftc.vehicle.plant import quasi_static_loads


@dataclass(frozen=True)
class BankConfig:
    mpc: MPCConfig = field(default_factory=MPCConfig)
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    loads_from_imu: bool = True
    """Linearise the tyres at the loads the measured accelerations imply (eq. 4's F_z); False: static loads."""
    stiffness: str = "secant"
    """'secant': eqs. (4), (6) with the Magic Formula's F(x)/x at the measured slips, so the model's
    forces are right at the operating point; 'origin': the slopes at zero slip."""

    def __post_init__(self) -> None:
        if self.stiffness not in ("secant", "origin"):
            raise ValueError(f"BankConfig.stiffness = {self.stiffness!r} is not allowed: must be 'secant' or 'origin'")


@dataclass(frozen=True)
class StepContext:
    """What every mode's controller shares at one sample."""

    model: StepModel
    mp: ModelParams
    xi0: np.ndarray
    xi_ref: np.ndarray
    ref: np.ndarray
    steer_now: np.ndarray
    v: float
    mu: float


class ControllerBank:
    def __init__(self, vehicle: Vehicle, Ts: float, config: BankConfig | None = None,
                 modes: dict[int, TypicalMode] | None = None):
        self.vehicle = vehicle
        self.Ts = Ts
        self.config = config or BankConfig()
        self.scaling = Scaling.for_vehicle(vehicle)
        self.modes = dict(modes or TYPICAL_MODES)
        self.controllers: dict[int, LQRMPC] = {}
        for n, mode in self.modes.items():
            f = mode.fault()
            self.controllers[n] = LQRMPC(vehicle, Ts, sigma=f.sigma,
                                         offset_mask=tuple(d != 0.0 for d in f.delta),
                                         config=self.config.mpc, scaling=self.scaling, name=f"mode-{n}")
        self.observer = StuckFaultObserver(self.scaling, vehicle.limits.u_max, self.config.observer)
        self._designs: dict[tuple, LQRDesign] = {}
        self._static_mp: dict[float, ModelParams] = {}

    # ------------------------------------------------------------------
    def design(self, mode: int, v: float, mu: float) -> LQRDesign:
        """The mode's LQR at grid speed nearest v (cached)."""
        step = self.config.mpc.speed_step
        v_grid = max(round(v / step) * step, step)
        key = (mode, v_grid, round(mu, 3))
        d = self._designs.get(key)
        if d is None:
            mp = self._static(mu)
            m = step_model(np.zeros(8), v_grid, mp, self.Ts)
            d = design_lqr(m, self.controllers[mode].sigma, self.scaling, mp, self.config.mpc)
            self._designs[key] = d
        return d

    def _static(self, mu: float) -> ModelParams:
        key = round(mu, 3)
        mp = self._static_mp.get(key)
        if mp is None:
            mp = self._static_mp[key] = ModelParams.from_vehicle(self.vehicle, mu=mu)
        return mp

    def prepare(self, obs) -> StepContext:
        """Linearise at the measured state; take it and the reference into xi coordinates."""
        x = np.asarray(obs.x, dtype=float)
        fz = quasi_static_loads(obs.ax, obs.ay, self.vehicle.body) if self.config.loads_from_imu else None
        if fz is None and self.config.stiffness == "origin":
            mp = self._static(obs.mu)
        else:
            mp = ModelParams.from_vehicle(self.vehicle, mu=obs.mu, Fz=fz,
                                          x_operating=x if self.config.stiffness == "secant" else None)
        m = step_model(x, obs.v, mp, self.Ts)
        steer = kinematic_steer(x, obs.v, mp)
        xi0 = x - S_STEER @ steer
        ref = np.asarray(obs.ref, dtype=float)
        v = max(obs.v, mp.v_min)
        xi_ref = ref.copy()
        xi_ref[2] = -ref[0] - mp.lf * ref[1] / v
        xi_ref[3] = -ref[0] + mp.lr * ref[1] / v
        return StepContext(model=m, mp=mp, xi0=xi0, xi_ref=xi_ref, ref=ref, steer_now=steer[:2],
                           v=float(obs.v), mu=float(obs.mu))

    def solve(self, ctx: StepContext, modes: Iterable[int], delta_hat) -> dict[int, MPCResult]:
        out = {}
        pred = predict_free(ctx.model, ctx.xi0, self.config.mpc.horizon)
        for n in modes:
            d = self.design(n, ctx.v, ctx.mu)
            out[n] = self.controllers[n].solve(ctx.model, d, ctx.xi0, ctx.ref, ctx.xi_ref,
                                               ctx.steer_now, delta_hat, pred)
        return out

    def reset(self) -> None:
        for c in self.controllers.values():
            c.reset()
