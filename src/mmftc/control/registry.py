"""The registry of controllers: names, where each factory lives, and its parameters.

An entry is data: a name, the factory as ``"module:attribute"`` (imported only when the
controller is built or its parameters are listed, so this module imports no concrete
controller), a one-line description, and the settings fixed for that entry.  A variant
of a controller (``mmftcs-fuzzy`` is ``mmftcs`` with the fuzzy recognizer) is an entry
with other fixed settings, not an instance with a changed name.

A factory is called as ``factory(vehicle, Ts, name=NAME, **fixed, **params)``.  Its
adjustable parameters are the :class:`Param` tuple ``factory.PARAMS`` (default: none):
each with its default, its type and its allowed range, so that ::

    make_controller("mmftcs", vehicle, 0.05, weight_filter=1.0, horizon=5)

checks every name and value and ``mmftc controllers --params mmftcs`` can list them.
"""

from __future__ import annotations

import importlib
import inspect
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from mmftc.errors import UnknownNameError, UserInputError


@dataclass(frozen=True)
class Param:
    """One adjustable parameter of a controller."""

    name: str
    default: Any
    help: str
    kind: type = float
    """float, int, bool or str."""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    """True: the value must be above ``lo`` (not equal)."""
    choices: tuple = ()

    def allowed(self) -> str:
        """What values are allowed, in words."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind is bool:
            return "true or false"
        what = "an integer" if self.kind is int else "a finite number"
        lo = "" if self.lo is None else f"{'>' if self.lo_open else '>='} {self.lo:g}"
        hi = "" if self.hi is None else f"<= {self.hi:g}"
        rng = " and ".join(x for x in (lo, hi) if x)
        return f"{what} {rng}".strip()

    def parse(self, text: str) -> Any:
        """A value from its text on the command line (``--set name=text``)."""
        t = text.strip()
        if self.kind is bool:
            low = t.lower()
            if low in ("true", "1", "yes", "on"):
                return True
            if low in ("false", "0", "no", "off"):
                return False
            return t
        if self.kind is int:
            try:
                return int(t)
            except ValueError:
                return t
        if self.kind is float:
            try:
                return float(t)
            except ValueError:
                return t
        return t

    def check(self, value: Any, where: str) -> Any:
        """The value, converted to the parameter's type; UserInputError naming it if not allowed."""
        bad = UserInputError(f"{where}{self.name} = {value!r} is not allowed: must be {self.allowed()}")
        if self.kind is bool:
            if not isinstance(value, bool):
                raise bad
            return value
        if self.kind is str:
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise bad
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if self.kind is int:
            if isinstance(value, float) and not value.is_integer():
                raise bad
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise bad
        if self.lo is not None and (value < self.lo or (self.lo_open and value == self.lo)):
            raise bad
        if self.hi is not None and value > self.hi:
            raise bad
        if self.choices and value not in self.choices:
            raise bad
        return value


@dataclass(frozen=True)
class Entry:
    name: str
    factory: str | Callable
    """``"module:attribute"`` (imported lazily) or the callable itself."""
    summary: str
    fixed: Mapping[str, Any] = field(default_factory=dict)
    """Settings of this entry that its users cannot change (what makes it this variant)."""

    def load(self) -> Callable:
        if callable(self.factory):
            return self.factory
        mod, _, attr = self.factory.partition(":")
        return getattr(importlib.import_module(mod), attr)

    def params(self) -> tuple[Param, ...]:
        """The adjustable parameters (the factory's, less the fixed ones).  A factory whose
        parameters depend on the fixed settings has ``params_for(fixed)``."""
        f = self.load()
        ps = f.params_for(self.fixed) if hasattr(f, "params_for") else getattr(f, "PARAMS", ())
        return tuple(p for p in ps if p.name not in self.fixed)


_REGISTRY: dict[str, Entry] = {}


def _builtin(name: str, factory: str, summary: str, **fixed) -> None:
    _REGISTRY[name] = Entry(name, factory, summary, dict(fixed))


_builtin("passive", "mmftc.control.baselines:PassiveController",
         "no fault tolerance: driver's steer to the front wheels, speed held by equal wheel torques")
_builtin("mpc", "mmftc.control.baselines:SingleMPCController",
         "one general LQR-MPC designed for the normal mode, no observer (the paper's comparison)")
_builtin("oracle", "mmftc.control.baselines:OracleController",
         "the bank's LQR-MPC for the true current mode, with the observer (told the truth)")
_builtin("hard-switch-oracle", "mmftc.control.baselines:OracleController",
         "the bank with one mode chosen from the given (true) mode signal, switched hard")
_builtin("fault-oracle", "mmftc.control.baselines:FaultOracleController",
         "one LQR-MPC designed for the true per-actuator fault at every sample (told the truth)")
_builtin("fault-oracle-causal", "mmftc.control.baselines:FaultOracleController",
         "the fault-oracle told the true fault one sample late: the bound for any causal estimator",
         delay=1)
_builtin("mmftcs", "mmftc.control.mmftcs:MMFTCSController",
         "the MMFTCS: eight LQR-MPCs blended by the residual recognizer, magnitudes estimated per actuator (eq. 23)",
         recognizer="estimating")
_builtin("mmftcs-typical", "mmftc.control.mmftcs:MMFTCSController",
         "the MMFTCS with Table 2's typical magnitudes only (no per-actuator fault estimate)",
         recognizer="residual")
_builtin("mmftcs-fuzzy", "mmftc.control.mmftcs:MMFTCSController",
         "the MMFTCS with the paper's fuzzy recognizer (Mamdani, 30 rules) on the actuator residuals' fault types",
         recognizer="fuzzy")
_builtin("mmftcs-fuzzy-tracking", "mmftc.control.mmftcs:MMFTCSController",
         "the MMFTCS with the paper's fuzzy recognizer on the paper's tracking-error features (for comparison)",
         recognizer="fuzzy-tracking")
_builtin("hard-switch", "mmftc.control.mmftcs:RecognisingHardSwitch",
         "the bank with the residual recognizer's most likely mode, switched hard (no blend)",
         recognizer="estimating")


def register_controller(name: str, summary: str, factory: str | Callable | None = None, **fixed):
    """Register a controller under ``name``.  With ``factory`` (a callable or ``"module:attr"``)
    it registers at once; without, it is a decorator of the factory."""
    def add(f):
        if name in _REGISTRY:
            raise ValueError(f"controller {name!r} is registered twice")
        _REGISTRY[name] = Entry(name, f, summary, dict(fixed))
        return f
    return add if factory is None else add(factory)


def controller_names() -> list[str]:
    return list(_REGISTRY)


def controller_summaries() -> dict[str, str]:
    return {k: e.summary for k, e in _REGISTRY.items()}


def entry(name: str) -> Entry:
    """The registry entry of ``name``; UnknownNameError (with the known names) if there is none."""
    if name not in _REGISTRY:
        raise UnknownNameError("controller", name, list(_REGISTRY))
    return _REGISTRY[name]


def check_controller_names(names) -> list[str]:
    """The names, each checked to be registered."""
    names = list(names)
    for n in names:
        entry(n)
    return names


def controller_params(name: str) -> tuple[Param, ...]:
    """The adjustable parameters of a registered controller."""
    return entry(name).params()


def resolve_params(name: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """Every adjustable parameter of ``name`` with its value: the given ones checked, the rest
    their defaults.  An unknown name or a value out of range raises UserInputError naming the
    allowed ones."""
    e = entry(name)
    specs = {p.name: p for p in e.params()}
    out = {}
    for k, v in params.items():
        if k not in specs:
            if k in e.fixed:
                raise UserInputError(f"controller {name!r}: parameter {k!r} is fixed to {e.fixed[k]!r} "
                                     f"for this controller")
            allowed = ", ".join(specs) if specs else "none"
            raise UserInputError(f"controller {name!r} has no parameter {k!r}; its parameters: {allowed}")
        out[k] = specs[k].check(v, f"controller {name!r}: ")
    for k, p in specs.items():
        out.setdefault(k, p.default)
    return out


def parse_settings(name: str, settings) -> dict[str, Any]:
    """``["weight_filter=1.0", "horizon=5"]`` (the command line's ``--set``) as checked values."""
    e = entry(name)
    specs = {p.name: p for p in e.params()}
    raw = {}
    given: dict[str, str] = {}
    for s in settings:
        key, eq, text = s.partition("=")
        key = key.strip()
        if not eq or not key:
            raise UserInputError(f"--set {s!r} is not allowed: must be PARAM=VALUE")
        if key in given:
            raise UserInputError(f"--set {key} is given twice ({given[key]!r} and {s!r}) for controller {name!r}: "
                                 "give each parameter once")
        given[key] = s
        raw[key] = specs[key].parse(text) if key in specs else text
    resolve_params(name, raw)   # checks every name and value
    return {k: resolve_params(name, {k: v})[k] for k, v in raw.items()}


def make_controller(name: str, vehicle, Ts: float, **params):
    """Build a registered controller with its parameters (unknown names and bad values raise
    UserInputError naming what is allowed)."""
    if not (isinstance(Ts, (int, float)) and not isinstance(Ts, bool) and math.isfinite(Ts) and Ts > 0):
        raise UserInputError(f"Ts = {Ts!r} is not allowed: must be a finite number > 0 (s)")
    from mmftc.params import Vehicle
    if not isinstance(vehicle, Vehicle):
        raise TypeError(f"make_controller({name!r}, vehicle, Ts): vehicle must be a mmftc Vehicle "
                        f"(mmftc.vehicle_preset(), or scenario.vehicle), not {type(vehicle).__name__}")
    e = entry(name)
    values = resolve_params(name, params)
    factory = e.load()
    if _takes_name(factory):
        return factory(vehicle, float(Ts), name=name, **e.fixed, **values)
    return factory(vehicle, float(Ts), **e.fixed, **values)


def _takes_name(factory) -> bool:
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return False
    return "name" in sig.parameters or any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())
