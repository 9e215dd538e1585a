"""The one interface every controller has.

A controller is built from the vehicle it controls, the sampling period and its
parameters (``mmftc.control.registry.make_controller(name, vehicle, Ts, **params)``),
and then used as::

    controller.reset()
    command = controller.step(observation)

``reset()`` returns it to its initial state; ``step`` sees only the
:class:`Observation` (the measured state, the reference, the driver's inputs)
and returns a :class:`Command`.  Whatever a controller remembers between steps
(observer, recognizer memory, filtered weights) lives in one explicit, immutable
``state`` value that ``step`` replaces, never mutates: ``snapshot()`` returns it and
``restore(s)`` puts it back, so a controller restored mid-run gives the same commands
as the original, two runs never share anything and a run is repeatable.  What a
controller keeps besides (its designs, solver workspaces) are caches: they make a
step faster, never different.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, Protocol, runtime_checkable

import numpy as np



@dataclass(frozen=True)
class Observation:
    """What a controller sees at one sampling instant k (DESIGN.md §1)."""

    k: int
    """Sample index."""
    t: float
    """Time, s."""
    x: np.ndarray
    """Measured state [beta, gamma, alpha_f, alpha_r, kappa_fl, kappa_fr, kappa_rl, kappa_rr]."""
    ref: np.ndarray
    """Reference R_r = [beta_r, gamma_r, alpha_fr, alpha_rr, kappa_r x4] from the reference model."""
    v: float
    """Measured longitudinal speed, m/s."""
    v_ref: float
    """Target speed, m/s."""
    delta_driver: float
    """The driver's steer as a road-wheel angle, rad."""
    mu: float
    """Road friction known to the controller."""
    u_prev: np.ndarray
    """The command this controller gave at k-1 (zeros at k = 0)."""
    ax: float = 0.0
    """Measured longitudinal acceleration of the CG (body frame), m/s²."""
    ay: float = 0.0
    """Measured lateral acceleration of the CG (body frame), m/s²."""
    mode_signal: int | None = None
    """A given operating-mode signal: the true typical mode (0: a fault that is none).
    Only controllers that are told the truth by design read it (``oracle``)."""
    fault_signal: Any = None
    """The true actuator fault now (an ``ActuatorFault``: sigma and Delta_u per actuator).
    Only ``fault-oracle`` reads it."""

    @property
    def valid(self) -> bool:
        """True when every measured number is finite."""
        # one check of a sum: a NaN or an infinity anywhere makes it non-finite (and so would a
        # sum beyond 1e308, which no measurement of a car reaches: then too the step holds)
        with np.errstate(all="ignore"):
            total = float(np.sum(self.x)) + float(np.sum(self.ref))
        return math.isfinite(total + float(self.v) + float(self.delta_driver))


class Status(IntEnum):
    """What a controller's step did (``Command.status``, the record's ``ctrl_status``)."""

    OK = 0
    """The control law as designed (every QP solved)."""
    FALLBACK = 1
    """A QP failed or was infeasible: that mode's clipped LQR law was used (``qp_fallbacks``)."""
    INVALID_INPUT = 2
    """The observation was not valid: the last command was held."""


@dataclass(frozen=True)
class Command:
    """A controller's output: u = [delta_f, delta_r, T_fl, T_fr, T_rl, T_rr] and what to log."""

    u: np.ndarray
    status: int = Status.OK
    """A :class:`Status`."""
    info: dict[str, float] = field(default_factory=dict)
    """Scalars to put in the trajectory record, one column each (e.g. lambda_1..lambda_8)."""


@runtime_checkable
class Controller(Protocol):
    name: str
    Ts: float

    def reset(self) -> None: ...

    def step(self, obs: Observation) -> Command: ...

    @property
    def state(self) -> Any: ...

    def snapshot(self) -> Any: ...

    def restore(self, state: Any) -> None: ...


class StatefulController:
    """Base of the shipped controllers: the run state in one immutable value.

    A subclass defines ``initial_state()`` and a ``step`` that reads ``self.state`` and
    sets the new one with ``self._state = ...`` (never mutating the old)."""

    name: str = "controller"
    Ts: float

    def initial_state(self) -> Any:
        return None

    def reset(self) -> None:
        self._state = self.initial_state()

    @property
    def state(self) -> Any:
        """The whole run state (immutable)."""
        return self._state

    def snapshot(self) -> Any:
        """The run state now; ``restore`` it to continue from here."""
        return self._state

    def restore(self, state: Any) -> None:
        self._state = state
