"""Baseline controllers.

``passive``: no fault tolerance at all.  The driver's steer goes straight to the
front wheels, the rear wheels stay straight, and the four motors share the
force that holds the target speed (plus their rolling-resistance torque).  It
is the open-loop reference every fault-tolerant controller is compared with.
"""

from __future__ import annotations

import numpy as np

from mmftc.control.base import Command, Observation, register_controller
from mmftc.params import Vehicle
from mmftc.vehicle.reference import speed_hold_torques


class PassiveController:
    """Driver's steer passed through, speed held by :func:`speed_hold_torques`."""

    name = "passive"

    def __init__(self, vehicle: Vehicle, Ts: float, speed_gain: float = 1.0):
        self.vehicle = vehicle
        self.Ts = Ts
        self.speed_gain = speed_gain

    def reset(self) -> None:
        """Nothing to reset: the passive law has no memory."""

    def step(self, obs: Observation) -> Command:
        lim = self.vehicle.limits
        if not obs.valid:
            return Command(u=np.asarray(obs.u_prev, dtype=float).copy(), status=2)
        u = np.empty(6)
        u[0] = np.clip(obs.delta_driver, -lim.steer_front_max, lim.steer_front_max)
        u[1] = 0.0
        u[2:] = speed_hold_torques(obs.v, obs.v_ref, self.vehicle, self.speed_gain)
        return Command(u=u)


@register_controller("passive", "no fault tolerance: driver's steer to the front wheels, speed held by equal wheel torques")
def _passive(vehicle: Vehicle, Ts: float) -> PassiveController:
    return PassiveController(vehicle, Ts)


# ---------------------------------------------------------------------------
# Controllers built on the fault-tolerant controller set

from dataclasses import dataclass, replace  # noqa: E402

from mmftc.control.bank import BankConfig, ControllerBank  # noqa: E402
from mmftc.control.lqr_mpc import STATUS_INVALID_INPUT  # noqa: E402
from mmftc.control.observer import ObserverState  # noqa: E402
from mmftc.faults import NORMAL_MODE, TYPICAL_MODES  # noqa: E402
from mmftc.params import ACTUATORS  # noqa: E402


@dataclass(frozen=True)
class BankControllerState:
    observer: ObserverState | None


class _BankController:
    """Shared step of the controllers that use the bank: linearise once, observe, solve, record."""

    name = "bank"
    uses_observer = True

    def __init__(self, vehicle: Vehicle, Ts: float, config: BankConfig | None = None, modes=None):
        self.vehicle = vehicle
        self.Ts = Ts
        self.bank = ControllerBank(vehicle, Ts, config, modes)
        self.state: BankControllerState
        self.reset()

    def reset(self) -> None:
        self.bank.reset()
        self.state = BankControllerState(
            observer=self.bank.observer.initial_state() if self.uses_observer else None)

    def observe(self, obs: Observation, observer_state) -> None:
        """Hook run after the observer update and before the QPs (recognisers use it)."""

    def select(self, obs: Observation) -> list[int]:
        raise NotImplementedError

    def combine(self, obs, results) -> tuple[np.ndarray, int, dict]:
        """Default: the one selected controller's command."""
        (mode, r), = results.items()
        return r.u, r.status, {"mode_used": float(mode), "slack": r.slack, "qp_iterations": float(r.iterations)}

    def step(self, obs: Observation) -> Command:
        if not obs.valid:
            return Command(u=np.asarray(obs.u_prev, dtype=float).copy(), status=STATUS_INVALID_INPUT)
        ctx = self.bank.prepare(obs)
        ost = self.state.observer
        if ost is not None:
            ost = self.bank.observer.update(ost, obs.x)
        dhat = ost.delta_hat if ost is not None else np.zeros(6)
        self.observe(obs, ost)
        results = self.bank.solve(ctx, self.select(obs), dhat)
        u, status, info = self.combine(obs, results)
        if ost is not None:
            ost = self.bank.observer.record(ost, ctx.xi0, ctx.model, u)
            info.update({f"dhat_{a}": float(d) for a, d in zip(ACTUATORS, dhat)})
        self.state = replace(self.state, observer=ost)
        return Command(u=u, status=status, info=info)


class SingleMPCController(_BankController):
    """One general LQR-MPC designed for the normal mode, without the observer (the paper's comparison)."""

    name = "mpc"
    uses_observer = False

    def __init__(self, vehicle: Vehicle, Ts: float, config: BankConfig | None = None):
        super().__init__(vehicle, Ts, config, {NORMAL_MODE: TYPICAL_MODES[NORMAL_MODE]})

    def select(self, obs):
        return [NORMAL_MODE]


class OracleController(_BankController):
    """The bank's controller for the true current mode, told the truth (an upper bound for recognition).

    A fault that is no typical mode (mode signal 0) gets the normal mode's controller.
    """

    name = "oracle"

    def select(self, obs):
        m = obs.mode_signal
        return [m if m in self.bank.controllers else NORMAL_MODE]


class HardSwitchController(_BankController):
    """The bank with the single most likely mode chosen instead of blended.

    The mode comes from ``mode_source(obs)``; the default reads the given mode signal
    (until the recognizer exists it is therefore the oracle's choice, switched hard).
    """

    name = "hard-switch"

    def __init__(self, vehicle: Vehicle, Ts: float, config: BankConfig | None = None, mode_source=None):
        self.mode_source = mode_source or (lambda obs: obs.mode_signal)
        super().__init__(vehicle, Ts, config)

    def select(self, obs):
        m = self.mode_source(obs)
        return [m if m in self.bank.controllers else NORMAL_MODE]


@register_controller("mpc", "one general LQR-MPC designed for the normal mode, no observer (the paper's comparison)")
def _mpc(vehicle: Vehicle, Ts: float) -> SingleMPCController:
    return SingleMPCController(vehicle, Ts)


@register_controller("oracle", "the bank's LQR-MPC for the true current mode, with the observer (told the truth)")
def _oracle(vehicle: Vehicle, Ts: float) -> OracleController:
    return OracleController(vehicle, Ts)


@register_controller("hard-switch-oracle", "the bank with one mode chosen from the given (true) mode signal, switched hard")
def _hard(vehicle: Vehicle, Ts: float) -> HardSwitchController:
    c = HardSwitchController(vehicle, Ts)
    c.name = "hard-switch-oracle"
    return c
