"""Baseline controllers: the comparisons for the MMFTCS.

``passive``: no fault tolerance at all.  The driver's steer goes straight to the
front wheels, the rear wheels stay straight, and the four motors share the
force that holds the target speed (plus their rolling-resistance torque).  It
is the open-loop reference every fault-tolerant controller is compared with.

``mpc``: one general LQR-MPC designed for the normal mode, without the observer (the
paper's comparison).  ``oracle`` (and ``hard-switch-oracle``, the same law): the bank's
LQR-MPC of the true current mode, told the truth.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from mmftc.control.bank_controller import COMPENSATION_SHARE, BankController, check_compensation_share
from mmftc.control.base import CONTROL_ERRORS, Command, Observation, StatefulController, Status, safe_hold
from mmftc.control.registry import Param
from mmftc.faults import NORMAL_MODE, TYPICAL_MODES
from mmftc.params import Vehicle
from mmftc.vehicle.reference import speed_hold_torques


class PassiveController(StatefulController):
    """Driver's steer passed through, speed held by :func:`speed_hold_torques`.  Its state is the
    last good command (held when an observation cannot be used)."""

    name = "passive"
    PARAMS = (Param("speed_gain", 1.0, "speed-hold gain k_v, 1/s", float, 0.0, 100.0, lo_open=True),)

    def __init__(self, vehicle: Vehicle, Ts: float, speed_gain: float = 1.0, *, name: str | None = None):
        self.vehicle = vehicle
        self.Ts = Ts
        self.speed_gain = speed_gain
        if name is not None:
            self.name = name
        self.reset()

    def step(self, obs: Observation) -> Command:
        lim = self.vehicle.limits
        if obs.valid:
            try:
                u = np.empty(6)
                u[0] = np.clip(obs.delta_driver, -lim.steer_front_max, lim.steer_front_max)
                u[1] = 0.0
                u[2:] = speed_hold_torques(obs.v, obs.v_ref, self.vehicle, self.speed_gain)
            except CONTROL_ERRORS:
                u = None
            if u is not None and np.all(np.isfinite(u)):
                self._state = u.copy()
                return Command(u=u)
        return Command(u=safe_hold(self._state, obs), status=Status.INVALID_INPUT)


class SingleMPCController(BankController):
    """One general LQR-MPC designed for the normal mode, without the observer (the paper's comparison)."""

    name = "mpc"
    uses_observer = False
    PARAMS = tuple(p for p in BankController.PARAMS if not p.name.startswith("observer_"))

    def __init__(self, vehicle: Vehicle, Ts: float, **kw):
        super().__init__(vehicle, Ts, modes={NORMAL_MODE: TYPICAL_MODES[NORMAL_MODE]}, **kw)

    def select(self, obs, rec):
        return [NORMAL_MODE]


class OracleController(BankController):
    """The bank's controller for the true current mode, told the truth (an upper bound for recognition).

    A fault that is no typical mode (mode signal 0) gets the normal mode's controller.
    """

    name = "oracle"

    def usable(self, obs):
        return obs.valid and obs.signals_valid

    def select(self, obs, rec):
        m = obs.mode_signal
        return [m if m in self.bank.controllers else NORMAL_MODE]

    def healthy_belief(self, obs, rec):
        """Told the truth: 1 in the normal mode, 0 under any fault."""
        return 1.0 if obs.mode_signal in (None, NORMAL_MODE) else 0.0

    def believed_delivery(self, obs, rec, dhat):
        """The true mode's sigma and its share of the observer's offsets."""
        c = self.bank.controllers[self.select(obs, rec)[0]]
        return np.asarray(c.sigma, dtype=float), c.offset(dhat)


class FaultOracleController(BankController):
    """One LQR-MPC designed, at every sample, for the true per-actuator fault (sigma and Delta_u of
    each actuator, told the truth): the bound for any fault estimator with this controller set.

    ``delay`` d > 0: told the truth d samples late (the fault in force at k - d; none before the
    run's sample d): the bound for a causal estimator that needs d samples to identify a fault
    (``fault-oracle-causal``, d = 1: no causal estimator sees a fault before it has acted once).

    ``compensation_share`` s < 1: only the share s of the compensation goes out, u_nominal + s (u -
    u_nominal) with u_nominal the normal design's command on the same sample (the single MPC's law):
    a perfect estimate that deliberately under-compensates, which keeps the peak when a fault clears
    lower at the price of a residual error while it lasts (docs/estimation.md, "What a perfect
    causal estimator scores")."""

    name = "fault-oracle"
    uses_observer = False
    PARAMS = SingleMPCController.PARAMS + (
        Param("delay", 0, "samples late the true fault is told (0: at once)", int, 0, 100), COMPENSATION_SHARE)

    def __init__(self, vehicle: Vehicle, Ts: float, delay: int = 0, compensation_share: float = 1.0, **kw):
        if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= 100:
            raise ValueError(f"delay = {delay!r} is not allowed: must be an integer in 0..100")
        self.delay = delay
        self.compensation_share = check_compensation_share(compensation_share)
        super().__init__(vehicle, Ts, modes={NORMAL_MODE: TYPICAL_MODES[NORMAL_MODE]}, **kw)

    def usable(self, obs):
        return obs.valid and obs.signals_valid

    def select(self, obs, rec):
        return [NORMAL_MODE]

    def recognise(self, state, obs, ost):
        """What it is told: the true fault now, or ``delay`` samples back (the ones between are its
        state); in place of a recognition."""
        if self.delay == 0:
            return state, obs.fault_signal
        told = (state.recognizer or ()) + (obs.fault_signal,)
        told = told[-(self.delay + 1):]
        return replace(state, recognizer=told), (told[0] if len(told) > self.delay else None)

    def healthy_belief(self, obs, rec):
        """What it is told: 1 without a fault, 0 under one (the design compensates it)."""
        return 1.0 if rec is None or rec.is_nominal else 0.0

    def believed_delivery(self, obs, rec, dhat):
        """The fault it is told."""
        return None if rec is None else (np.asarray(rec.sigma, dtype=float), np.asarray(rec.delta, dtype=float))

    def magnitudes(self, obs, rec, modes):
        f = rec
        if f is None:
            return None
        return np.asarray(f.sigma, dtype=float)[None, :], np.asarray(f.delta, dtype=float)[None, :]
