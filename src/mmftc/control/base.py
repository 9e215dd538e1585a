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
from operator import le as _le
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
    mu_wheels: Any = None
    """The road friction at each wheel (fl, fr, rl, rr) where the controller is told it (a split-mu
    road with ideal sensors): the control model's tyres use it per wheel (the envelope and the
    reference keep ``mu``, the mean, which is what the car's lateral grip follows); None: ``mu`` at
    every wheel."""
    noise_scale: tuple[float, float] | None = None
    """What the sensors do to the actuator residuals: the factors (steer, motors) by which a
    recognizer widens its residual scales (None: exact measurements, 1).  Under production sensors
    the closed loop gives the sensor set's (``mmftc.sensing.sensors.RESIDUAL_NOISE_SCALE``)."""
    x_noise_std: Any = None
    """The standard deviations of the Gaussian noise on ``x`` (8, SI) where the sensors say them
    (ideal sensors with ``[sensors]`` noise); a recognizer widens its residual scales to the noise
    they put on its residuals (docs/recognizer.md, "Noisy states").  None: exact, or production
    sensors (``noise_scale``)."""

    @property
    def valid(self) -> bool:
        """True when every measured field is finite and within its plausible range
        (:data:`OBSERVATION_LIMITS`): x, ref, v, v_ref, delta_driver, mu, u_prev, ax, ay, t, and
        mu_wheels and noise_scale where given."""
        x, ref, u = self.x, self.ref, self.u_prev
        if (type(x) is np.ndarray and type(ref) is np.ndarray and type(u) is np.ndarray
                and x.dtype is _F64 and ref.dtype is _F64 and u.dtype is _F64
                and x.shape == (8,) and ref.shape == (8,) and u.shape == (6,)
                and self.mu_wheels is None and self.x_noise_std is None and self.noise_scale is None):
            # the usual observation, in one vectorised check (the same limits; problems() names the field)
            sc = (self.v, self.v_ref, self.delta_driver, self.mu, self.ax, self.ay, self.t)
            if all([isinstance(a, float) for a in sc]):
                for a, (lo, hi) in zip(sc, _SCALAR_RANGES):
                    if not lo <= a <= hi:           # NaN fails
                        return False
                # |entry| <= limit on Python floats (NaN fails); a few ufunc calls cost more here
                entries = np.concatenate((x, ref, u)).tolist()
                return self.mu > 0.0 and all(map(_le, map(abs, entries), _ARRAY_LIMIT_LIST))
        return not self.problems(first=True)

    def problems(self, first: bool = False) -> list[str]:
        """The measured fields that are not finite or out of range (:data:`OBSERVATION_LIMITS`),
        by name; ``first``: stop at the first."""
        bad: list[str] = []
        with np.errstate(all="ignore"):
            for name in _ARRAY_FIELDS:
                lim = OBSERVATION_LIMITS[name]
                try:
                    a = np.asarray(getattr(self, name), dtype=float)
                    ok = a.shape == lim.shape and bool((np.abs(a) <= lim).all())   # NaN compares False
                except (TypeError, ValueError):
                    ok = False
                if not ok:
                    bad.append(name)
                    if first:
                        return bad
            for name in _SCALAR_FIELDS:
                lo, hi = OBSERVATION_LIMITS[name]
                try:
                    v = float(getattr(self, name))
                    ok = lo <= v <= hi and (name != "mu" or v > 0.0)
                except (TypeError, ValueError):
                    ok = False
                if not ok:
                    bad.append(name)
                    if first:
                        return bad
            for name, value, shape, lo_open in (("mu_wheels", self.mu_wheels, (4,), True),
                                                ("x_noise_std", self.x_noise_std, (8,), False),
                                                ("noise_scale", self.noise_scale, (2,), False)):
                lo, hi = OBSERVATION_LIMITS[name]
                if value is not None and not _within(value, shape, lo, hi, lo_open):
                    bad.append(name)
                    if first:
                        return bad
        return bad

    @property
    def signals_valid(self) -> bool:
        """True when the given truth signals are usable: ``mode_signal`` None or a mode number
        (0..8), ``fault_signal`` None or six finite sigma in [0, 1] and six finite offsets.
        Only the controllers that read them (``oracle``, ``fault-oracle``) check this."""
        m = self.mode_signal
        if m is not None and (isinstance(m, bool) or not isinstance(m, (int, np.integer)) or not 0 <= int(m) <= 8):
            return False
        f = self.fault_signal
        if f is None:
            return True
        try:
            sig = np.asarray(f.sigma, dtype=float)
            dl = np.asarray(f.delta, dtype=float)
        except (AttributeError, TypeError, ValueError):
            return False
        with np.errstate(all="ignore"):
            return (sig.shape == (6,) and dl.shape == (6,) and bool(np.all((sig >= 0.0) & (sig <= 1.0)))
                    and bool(np.all(np.abs(dl) <= 1e6)))


_STATE_LIMITS = np.array([math.pi / 2, 10.0, math.pi / 2, math.pi / 2, 50.0, 50.0, 50.0, 50.0])
OBSERVATION_LIMITS: dict[str, Any] = {
    "x": _STATE_LIMITS,
    "ref": _STATE_LIMITS,
    "u_prev": np.array([math.pi / 2, math.pi / 2, 1e5, 1e5, 1e5, 1e5]),
    "v": (0.0, 100.0),
    "v_ref": (0.0, 100.0),
    "delta_driver": (-math.pi / 2, math.pi / 2),
    "mu": (0.0, 1.5),
    "ax": (-50.0, 50.0),
    "ay": (-50.0, 50.0),
    "t": (0.0, 1e9),
    "noise_scale": (0.01, 100.0),
    "mu_wheels": (0.0, 1.5),
    "x_noise_std": (0.0, 1.0),
}
"""The plausible range of every measured field of an :class:`Observation` (SI units): for the
arrays, the largest magnitude of each entry (|beta|, |alpha| <= pi/2 rad, |gamma| <= 10 rad/s,
|kappa| <= 50; steer commands within pi/2 rad, torques 1e5 N·m); for the scalars, (lowest,
highest), with mu > 0; ``noise_scale``, when given, two factors in that range; ``mu_wheels``, when
given, four frictions in (0, 1.5]; ``x_noise_std``, when given, eight standard deviations in
[0, 1].  A value outside,
or not finite, makes the observation not ``valid``."""
_ARRAY_FIELDS = ("x", "ref", "u_prev")
_F64 = np.dtype(np.float64)


def _within(value, shape: tuple, lo: float, hi: float, lo_open: bool) -> bool:
    """An optional array field of an observation: the shape, every entry finite in [lo, hi]
    ((lo, hi] with ``lo_open``)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return a.shape == shape and bool((((a > lo) if lo_open else (a >= lo)) & (a <= hi)).all())
_SCALAR_FIELDS = ("v", "v_ref", "delta_driver", "mu", "ax", "ay", "t")
_ARRAY_LIMITS = np.concatenate([OBSERVATION_LIMITS[n] for n in _ARRAY_FIELDS])
"""(22) the limits of x, ref and u_prev in a row (``Observation.valid``'s vectorised check)."""
_SCALAR_RANGES = tuple(OBSERVATION_LIMITS[n] for n in _SCALAR_FIELDS)
_ARRAY_LIMIT_LIST = _ARRAY_LIMITS.tolist()


def safe_hold(u_last, obs: Observation) -> np.ndarray:
    """The command to hold when an observation cannot be used: the controller's own last good
    command; before it has given one, the observation's ``u_prev`` if it is finite and in range,
    else zeros (straight wheels, no torque)."""
    if u_last is not None:
        return np.array(u_last, dtype=float)
    with np.errstate(all="ignore"):
        try:
            u = np.asarray(obs.u_prev, dtype=float)
            if u.shape == (6,) and np.all(np.abs(u) <= OBSERVATION_LIMITS["u_prev"]):
                return u.copy()
        except (TypeError, ValueError):
            pass
    return np.zeros(6)


CONTROL_ERRORS = (ArithmeticError, np.linalg.LinAlgError, ValueError)
"""What a control law may raise on numbers it cannot use (a singular design, a solver's refusal):
a controller catches these in its step, holds its last good command and reports
``Status.INVALID_INPUT``, so a run never stops on them."""


class Status(IntEnum):
    """What a controller's step did (``Command.status``, the record's ``ctrl_status``)."""

    OK = 0
    """The control law as designed (every QP solved)."""
    FALLBACK = 1
    """A QP failed or was infeasible: that mode's clipped LQR law was used (``qp_fallbacks``)."""
    INVALID_INPUT = 2
    """The observation was not valid (a field not finite or out of range), or the control law
    could not use it: the controller's last good command was held and its state left as it was."""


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

    def transition(self, state: Any, obs: Observation) -> tuple[Command, Any]:
        """The control law with its state explicit, as Drake writes a discrete system:
        ``(command, next_state)`` for the state ``state`` and the observation ``obs``.  It is a pure
        function of its arguments (the state is immutable, and what the controller keeps beside
        it is a cache of the design: Riccati schedules, solver workspaces, which change no answer),
        so the same (state, obs) gives the same command, whatever ran before (to the QP solver's
        tolerance: its workspace starts from the last working set).  ``step(obs)`` is this from
        the controller's own state, which it then keeps; ``transition`` leaves that state as it
        was."""
        before = self._state
        try:
            self._state = state
            cmd = self.step(obs)           # type: ignore[attr-defined]  # every subclass defines it
            return cmd, self._state
        finally:
            self._state = before
