"""The actuator fault model (eq. 9), fault schedules, and the eight typical operating modes (Table 2).

Eq. (9): the actuator delivers ``u_s = sigma_s * u_ds + Delta_u_s`` for each of the
six actuators s (``ACTUATORS``).  Three kinds of fault:

* loss of effectiveness: ``0 <= sigma < 1``, ``Delta_u = 0``;
* stuck at a fixed level as the paper defines it: ``sigma = 1`` and an additive
  offset ``Delta_u`` (``T = T_d + Delta_T``);
* true stuck-at: ``sigma = 0`` and ``Delta_u`` the held value (given, or the value
  the actuator delivered at the onset when ``value`` is None).

A :class:`FaultSchedule` is a list of :class:`FaultEvent`; two events may not
act on the same actuator at overlapping times.  The typical operating modes are
data (:data:`TYPICAL_MODES`), with the magnitudes of DESIGN.md §3.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from mmftc.errors import UnknownNameError, UserInputError
from mmftc.params import ACTUATORS, FRONT_AND_REAR_STEER, FRONT_STEER_ONLY, LAYOUTS

ACTUATOR_GROUPS: dict[str, tuple[str, ...]] = {
    "steer": ("delta_f", "delta_r"),
    "motors": ("T_fl", "T_fr", "T_rl", "T_rr"),
    "all": ACTUATORS,
}
FAULT_KINDS = ("loss_of_effectiveness", "offset", "stuck")
_TIME_EPS = 1e-9


def steer_actuators(layout: str = FRONT_AND_REAR_STEER) -> tuple[str, ...]:
    """The steer actuators a layout has: both, or the front one alone."""
    if layout not in LAYOUTS:
        raise UnknownNameError("layout", layout, list(LAYOUTS))
    return ("delta_f",) if layout == FRONT_STEER_ONLY else ACTUATOR_GROUPS["steer"]


def resolve_actuators(names: str | Iterable[str], layout: str = FRONT_AND_REAR_STEER) -> tuple[int, ...]:
    """Indices into u of actuator names or group names ('steer', 'motors', 'all'); a name may join
    several with '+' ('T_fl+T_rl': both motors of the left side).  In the front-steer-only layout
    'steer' is delta_f alone, 'all' leaves delta_r out, and naming delta_r is an error (the car
    has no rear steer to fail)."""
    if isinstance(names, str):
        names = [names]
    names = [part for n in names for part in (n.split("+") if isinstance(n, str) and "+" in n else [n])]
    steers = steer_actuators(layout)
    out: list[int] = []
    for n in names:
        if n in ACTUATOR_GROUPS:
            group = ACTUATOR_GROUPS[n]
            out.extend(ACTUATORS.index(a) for a in group if a in steers or not a.startswith("delta"))
        elif n in ACTUATORS:
            if n.startswith("delta") and n not in steers:
                raise UserInputError(f"actuator {n!r} is not allowed: the {layout} layout has no rear steer; "
                                     f"its actuators: {', '.join(a for a in ACTUATORS if a in steers or a[0] == 'T')}")
            out.append(ACTUATORS.index(n))
        else:
            raise UnknownNameError("actuator", n, list(ACTUATORS) + list(ACTUATOR_GROUPS))
    if not out:
        raise UserInputError("actuators is empty: name at least one actuator")
    if len(set(out)) != len(out):
        raise UserInputError(f"actuators {list(names)!r} name an actuator twice")
    return tuple(out)


@dataclass(frozen=True)
class ActuatorFault:
    """sigma and Delta_u for all six actuators (eq. 9)."""

    sigma: tuple[float, ...] = (1.0,) * 6
    delta: tuple[float, ...] = (0.0,) * 6

    def __post_init__(self) -> None:
        if len(self.sigma) != 6 or len(self.delta) != 6:
            raise ValueError("ActuatorFault.sigma and .delta must have 6 entries (one per actuator)")
        for name, s in zip(ACTUATORS, self.sigma):
            if not (math.isfinite(s) and 0.0 <= s <= 1.0):
                raise ValueError(f"ActuatorFault.sigma[{name}] = {s!r} is not allowed: must be in [0, 1]")
        for name, d in zip(ACTUATORS, self.delta):
            if not math.isfinite(d):
                raise ValueError(f"ActuatorFault.delta[{name}] = {d!r} is not allowed: must be finite")

    def apply(self, u):
        """u_act = sigma * u + Delta_u (before physical saturation)."""
        return np.asarray(self.sigma) * np.asarray(u, dtype=float) + np.asarray(self.delta)

    @property
    def is_nominal(self) -> bool:
        return all(s == 1.0 for s in self.sigma) and all(d == 0.0 for d in self.delta)


NOMINAL = ActuatorFault()

ESTIMATE_KINDS = ("normal", "loss_of_effectiveness", "offset", "stuck")
"""What a fault estimate says of an actuator: kind k is ESTIMATE_KINDS[k] (``stuck``: it delivers
a value that no longer follows its command, sigma = 0)."""


def fault_kinds(sigma, delta) -> tuple[int, ...]:
    """The kind (an index into ESTIMATE_KINDS) of each actuator of a fault given by sigma and
    Delta_u: normal, loss of effectiveness (sigma < 1, no offset), offset (sigma = 1), stuck
    (sigma = 0 with a held value).  A dead actuator (sigma = 0, Delta = 0) is a loss of
    effectiveness; it is also stuck at zero, and :func:`kind_matches` accepts both."""
    out = []
    for s, d in zip(sigma, delta):
        if s == 1.0 and d == 0.0:
            out.append(0)
        elif d == 0.0:
            out.append(1)
        elif s == 1.0:
            out.append(2)
        else:
            out.append(3)
    return tuple(out)


def kind_matches(true_kind: int, sigma: float, delta: float, estimated: int) -> bool:
    """Whether an estimated kind names the true fault of an actuator (a dead actuator is
    both a loss of effectiveness and stuck at zero)."""
    if estimated == true_kind:
        return True
    return true_kind == 1 and sigma == 0.0 and estimated == 3


@dataclass(frozen=True)
class FaultEstimate:
    """What an estimator believes of each of the six actuators at one sample."""

    kind: tuple[int, ...]
    """Index into ESTIMATE_KINDS per actuator."""
    sigma: tuple[float, ...]
    """Estimated effectiveness (1 where no loss of effectiveness is seen)."""
    delta: tuple[float, ...]
    """Estimated offset Delta_u (for a stuck actuator: the value it holds), SI units."""
    stuck: tuple[bool, ...]
    """The delivered value no longer follows the command."""
    confidence: tuple[float, ...]
    """The estimated kind's share of the matching degrees, in (0, 1]."""

    @property
    def faulty(self) -> tuple[int, ...]:
        """Indices of the actuators estimated faulty."""
        return tuple(i for i, k in enumerate(self.kind) if k != 0)


@dataclass(frozen=True)
class FaultEvent:
    """One fault on some actuators from ``start`` (inclusive) to ``end`` (exclusive, None = forever).

    kind: 'loss_of_effectiveness' (uses sigma), 'offset' (uses delta: the paper's
    stuck-at-a-fixed-level, additive), or 'stuck' (sigma = 0, holds ``value``; None
    holds what the actuator delivered at the onset).
    """

    actuators: tuple[int, ...]
    kind: str
    start: float = 0.0
    end: float | None = None
    sigma: float = 1.0
    delta: float = 0.0
    value: float | None = None
    label: str = ""

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise UnknownNameError("fault kind", self.kind, FAULT_KINDS)
        for a in self.actuators:
            if not (isinstance(a, (int, np.integer)) and 0 <= a < 6):
                raise ValueError(f"FaultEvent.actuators contains {a!r}: must be indices 0..5")
        if not math.isfinite(self.start) or self.start < 0:
            raise ValueError(f"FaultEvent.start = {self.start!r} is not allowed: must be >= 0")
        if self.end is not None and not (math.isfinite(self.end) and self.end > self.start):
            raise ValueError(f"FaultEvent.end = {self.end!r} is not allowed: must be > start = {self.start!r}")
        if not (math.isfinite(self.sigma) and 0.0 <= self.sigma <= 1.0):
            raise ValueError(f"FaultEvent.sigma = {self.sigma!r} is not allowed: must be in [0, 1]")
        if not math.isfinite(self.delta):
            raise ValueError(f"FaultEvent.delta = {self.delta!r} is not allowed: must be finite")
        if self.value is not None and not math.isfinite(self.value):
            raise ValueError(f"FaultEvent.value = {self.value!r} is not allowed: must be finite or None")

    def active(self, t: float) -> bool:
        return t >= self.start - _TIME_EPS and (self.end is None or t < self.end - _TIME_EPS)

    def overlaps(self, other: FaultEvent) -> bool:
        end_a = math.inf if self.end is None else self.end
        end_b = math.inf if other.end is None else other.end
        return self.start < end_b - _TIME_EPS and other.start < end_a - _TIME_EPS


def loss_of_effectiveness(actuators, sigma: float, start: float = 0.0, end: float | None = None) -> FaultEvent:
    """Loss-of-effectiveness fault: the actuator delivers sigma times its command."""
    return FaultEvent(resolve_actuators(actuators), "loss_of_effectiveness", start, end, sigma=sigma)


def offset(actuators, delta: float, start: float = 0.0, end: float | None = None) -> FaultEvent:
    """The paper's stuck-at-a-fixed-level fault: the actuator adds delta to its command."""
    return FaultEvent(resolve_actuators(actuators), "offset", start, end, delta=delta)


def stuck(actuators, value: float | None = None, start: float = 0.0, end: float | None = None) -> FaultEvent:
    """True stuck-at: the actuator ignores its command and holds ``value`` (None: its value at onset)."""
    return FaultEvent(resolve_actuators(actuators), "stuck", start, end, value=value)


@dataclass(frozen=True)
class FaultSchedule:
    """Faults over time.  Overlapping events on one actuator are an error."""

    events: tuple[FaultEvent, ...] = ()

    def __post_init__(self) -> None:
        evs = list(self.events)
        for i, a in enumerate(evs):
            for b in evs[i + 1:]:
                common = set(a.actuators) & set(b.actuators)
                if common and a.overlaps(b):
                    names = ", ".join(ACTUATORS[c] for c in sorted(common))
                    raise UserInputError(
                        f"fault schedule overlaps on {names}: {_describe(a)} and {_describe(b)}; "
                        "an actuator may have one fault at a time")

    def active(self, t: float) -> list[FaultEvent]:
        return [e for e in self.events if e.active(t)]

    def fault_at(self, t: float, held: dict[int, float] | None = None) -> ActuatorFault:
        """The combined fault at time t.  ``held`` gives onset values of 'stuck' events without a value."""
        sigma = [1.0] * 6
        delta = [0.0] * 6
        for e in self.active(t):
            for a in e.actuators:
                if e.kind == "loss_of_effectiveness":
                    sigma[a] = e.sigma
                elif e.kind == "offset":
                    delta[a] = e.delta
                else:
                    sigma[a] = 0.0
                    v = e.value
                    if v is None:
                        if held is None or a not in held:
                            raise ValueError("a stuck fault without a value needs the held value at its onset")
                        v = held[a]
                    delta[a] = v
        return ActuatorFault(tuple(sigma), tuple(delta))

    def __add__(self, other: FaultSchedule) -> FaultSchedule:
        return FaultSchedule(self.events + other.events)


def _describe(e: FaultEvent) -> str:
    end = "end" if e.end is None else f"{e.end:g} s"
    acts = "+".join(ACTUATORS[a] for a in e.actuators)
    return f"{e.label or e.kind} on {acts} from {e.start:g} s to {end}"


# ---------------------------------------------------------------------------
# Typical operating modes (Table 2, read as DESIGN.md §3 says)

STEER_LOE_SIGMA = 0.5
"""Steering loss of effectiveness sigma_p (Table 2 prints '5')."""
MOTOR_LOE_SIGMA = 0.1
"""In-wheel motor loss of effectiveness sigma_q (Table 2 prints '10')."""
MOTOR_STUCK_DELTA = 300.0 * math.cos(math.pi / 30.0)
"""Motor stuck offset Delta_T = 300 cos(pi/30) N·m."""
STEER_STUCK_DELTA = math.radians(math.cos(math.pi / 30.0))
"""Steering stuck offset Delta_delta = cos(pi/30) degrees, in rad."""


@dataclass(frozen=True)
class TypicalMode:
    """One typical operating mode: a steering status and a motor status.

    Its steering status acts on every steer actuator the car has (``steer``): both in the paper's
    layout; in the front-steer-only layout the front steer alone, the absent rear steer being
    neither faulty nor healthy (sigma 1, no offset: nothing to deliver)."""

    number: int
    steering: str
    motors: str
    sigma_steer: float
    delta_steer: float
    sigma_motor: float
    delta_motor: float
    steer: tuple[str, ...] = ("delta_f", "delta_r")
    """The steer actuators of the layout the mode is defined for."""

    @property
    def name(self) -> str:
        return f"mode {self.number}: steering {self.steering}, motors {self.motors}"

    def fault(self) -> ActuatorFault:
        on = tuple(a in self.steer for a in ("delta_f", "delta_r"))
        return ActuatorFault(
            sigma=tuple(self.sigma_steer if o else 1.0 for o in on) + (self.sigma_motor,) * 4,
            delta=tuple(self.delta_steer if o else 0.0 for o in on) + (self.delta_motor,) * 4,
        )

    def events(self, start: float, end: float | None) -> tuple[FaultEvent, ...]:
        """The fault events of this mode between start and end (none for the normal mode)."""
        out = []
        for group, sig, dl in (("+".join(self.steer), self.sigma_steer, self.delta_steer),
                               ("motors", self.sigma_motor, self.delta_motor)):
            if sig != 1.0:
                out.append(FaultEvent(resolve_actuators(group), "loss_of_effectiveness", start, end,
                                      sigma=sig, label=f"mode {self.number}"))
            if dl != 0.0:
                out.append(FaultEvent(resolve_actuators(group), "offset", start, end,
                                      delta=dl, label=f"mode {self.number}"))
        return tuple(out)


TYPICAL_MODES: dict[int, TypicalMode] = {
    m.number: m for m in (
        TypicalMode(1, "normal", "loss of effectiveness", 1.0, 0.0, MOTOR_LOE_SIGMA, 0.0),
        TypicalMode(2, "loss of effectiveness", "normal", STEER_LOE_SIGMA, 0.0, 1.0, 0.0),
        TypicalMode(3, "loss of effectiveness", "loss of effectiveness", STEER_LOE_SIGMA, 0.0, MOTOR_LOE_SIGMA, 0.0),
        TypicalMode(4, "normal", "stuck", 1.0, 0.0, 1.0, MOTOR_STUCK_DELTA),
        TypicalMode(5, "stuck", "normal", 1.0, STEER_STUCK_DELTA, 1.0, 0.0),
        TypicalMode(6, "loss of effectiveness", "stuck", STEER_LOE_SIGMA, 0.0, 1.0, MOTOR_STUCK_DELTA),
        TypicalMode(7, "stuck", "stuck", 1.0, STEER_STUCK_DELTA, 1.0, MOTOR_STUCK_DELTA),
        TypicalMode(8, "normal", "normal", 1.0, 0.0, 1.0, 0.0),
    )
}
NORMAL_MODE = 8
MODES: tuple[int, ...] = tuple(sorted(TYPICAL_MODES))
"""The typical mode numbers, 1..8 (the one home of this list)."""
UNCLASSIFIED_MODE = 0
"""True-mode label of a fault that matches no typical mode."""

_FRONT_ONLY_MODES: dict[int, TypicalMode] = {
    n: replace(m, steer=("delta_f",)) for n, m in TYPICAL_MODES.items()}


def typical_modes(layout: str = FRONT_AND_REAR_STEER) -> dict[int, TypicalMode]:
    """The eight typical modes of a layout.  Front-steer-only: the same eight, numbered as Table 2,
    with the steering faults on the front steer alone (none is dropped: each mode's steering
    status has a front-steer counterpart; docs/interpretations.md)."""
    steer_actuators(layout)          # validates the name
    return _FRONT_ONLY_MODES if layout == FRONT_STEER_ONLY else TYPICAL_MODES


def typical_mode(number: int, layout: str = FRONT_AND_REAR_STEER) -> TypicalMode:
    modes = typical_modes(layout)
    if number not in modes:
        raise UnknownNameError("typical mode", str(number), [str(k) for k in modes])
    return modes[number]


def classify(fault: ActuatorFault, tol: float = 1e-9, layout: str = FRONT_AND_REAR_STEER) -> int:
    """The typical mode (of the layout) whose fault equals ``fault`` (0 if none).

    'Steering stuck with motors in loss of effectiveness' is merged into mode 5,
    as the paper does (Fig. 4).
    """
    s, d = np.asarray(fault.sigma), np.asarray(fault.delta)
    for m in typical_modes(layout).values():
        f = m.fault()
        if np.allclose(s, f.sigma, atol=tol) and np.allclose(d, f.delta, atol=tol):
            return m.number
    merged = typical_mode(5, layout).fault()
    if (np.allclose(s[:2], merged.sigma[:2]) and np.allclose(d[:2], merged.delta[:2])
            and np.allclose(s[2:], MOTOR_LOE_SIGMA) and np.allclose(d[2:], 0.0)):
        return 5
    return UNCLASSIFIED_MODE


@dataclass(frozen=True)
class ModeSchedule:
    """A sequence of typical modes: ``[(start_time, mode_number), ...]``, first at t = 0."""

    entries: tuple[tuple[float, int], ...] = ((0.0, NORMAL_MODE),)
    layout: str = FRONT_AND_REAR_STEER
    """The car's steer layout: which steer actuators the modes' steering faults act on."""

    def __post_init__(self) -> None:
        if not self.entries:
            raise UserInputError("modes is empty: give at least one (start, mode) entry")
        times = [float(t) for t, _ in self.entries]
        if abs(times[0]) > _TIME_EPS:
            raise UserInputError(f"modes[0] starts at {times[0]:g} s: the first mode must start at 0")
        for i in range(1, len(times)):
            if not times[i] > times[i - 1]:
                raise UserInputError(f"modes[{i}] starts at {times[i]:g} s, not after {times[i-1]:g} s: "
                                     "start times must increase")
        for _, m in self.entries:
            typical_mode(int(m))

    def mode_at(self, t: float) -> int:
        current = self.entries[0][1]
        for start, m in self.entries:
            if t >= start - _TIME_EPS:
                current = m
        return int(current)

    def schedule(self) -> FaultSchedule:
        evs: list[FaultEvent] = []
        for i, (start, m) in enumerate(self.entries):
            end = self.entries[i + 1][0] if i + 1 < len(self.entries) else None
            evs.extend(typical_mode(int(m), self.layout).events(float(start), None if end is None else float(end)))
        return FaultSchedule(tuple(evs))

    @property
    def switch_times(self) -> list[float]:
        return [float(t) for t, _ in self.entries[1:]]


@dataclass(frozen=True)
class FaultPlan:
    """What a scenario injects: typical modes over time, and any further fault events."""

    modes: ModeSchedule | None = None
    events: tuple[FaultEvent, ...] = ()
    schedule: FaultSchedule = field(init=False)
    layout: str = FRONT_AND_REAR_STEER
    """The car's steer layout (what a fault is classified against)."""

    def __post_init__(self) -> None:
        sched = FaultSchedule(tuple(self.events))
        if self.modes is not None:
            sched = self.modes.schedule() + sched
        object.__setattr__(self, "schedule", sched)

    def true_mode(self, t: float, fault: ActuatorFault) -> int:
        """The typical mode in force: the scheduled one, or the classification of the fault."""
        if self.modes is not None and not self.events:
            return self.modes.mode_at(t)
        return classify(fault, layout=self.layout)

    @staticmethod
    def of(modes: Sequence[tuple[float, int]] | None = None, events: Iterable[FaultEvent] = ()) -> FaultPlan:
        return FaultPlan(ModeSchedule(tuple((float(t), int(m)) for t, m in modes)) if modes else None,
                         tuple(events))
