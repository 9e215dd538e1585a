"""Vehicle, tyre and actuator parameters: frozen dataclasses in SI units.

Every dataclass validates itself when built; a bad value raises a ``ValueError``
whose message names the field, the value and what is allowed.  Presets are
named and looked up with :func:`vehicle_preset` and :func:`surface`.

Units: kg, m, s, rad, N, N·m throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from mmftc.errors import UnknownNameError

G = 9.81
ROLLING_RESISTANCE_SPEED = 0.25
"""Wheel-surface speed (m/s) over which rolling resistance builds up (tanh): smooth through standstill."""
"""Gravitational acceleration, m/s²."""

ACTUATORS: tuple[str, ...] = ("delta_f", "delta_r", "T_fl", "T_fr", "T_rl", "T_rr")
"""Names of the six actuators, in the order of the input vector u (DESIGN.md §1)."""

WHEELS: tuple[str, ...] = ("fl", "fr", "rl", "rr")
"""Wheel order used for every per-wheel array."""

STATE_NAMES: tuple[str, ...] = (
    "beta", "gamma", "alpha_f", "alpha_r", "kappa_fl", "kappa_fr", "kappa_rl", "kappa_rr",
)
"""Names of the control-oriented state x (Section 3.2.1 of the paper)."""


def _check(cls_name: str, name: str, value: float, ok: bool, allowed: str) -> None:
    if not ok:
        raise ValueError(f"{cls_name}.{name} = {value!r} is not allowed: must be {allowed}")


def _finite(cls_name: str, name: str, value: float) -> None:
    try:
        fine = math.isfinite(float(value))
    except (TypeError, ValueError):
        fine = False
    _check(cls_name, name, value, fine, "a finite number")


def _positive(obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        _finite(type(obj).__name__, n, v)
        _check(type(obj).__name__, n, v, v > 0, "> 0")


def _nonnegative(obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        _finite(type(obj).__name__, n, v)
        _check(type(obj).__name__, n, v, v >= 0, ">= 0")


def check_friction(mu: float, name: str = "mu") -> float:
    """Validate a road friction coefficient: it must lie in (0, 1.5]."""
    try:
        fine = math.isfinite(float(mu))
    except (TypeError, ValueError):
        fine = False
    if not fine or not (0.0 < float(mu) <= 1.5):
        raise ValueError(f"{name} = {mu!r} is not allowed: must be in (0, 1.5]")
    return float(mu)


@dataclass(frozen=True)
class MagicFormula:
    """One direction of Pacejka's Magic Formula, eq. (3) of the paper.

    ``F = mu * Fz * sin(C * atan(B x - E (B x - atan(B x))))`` with ``x`` the slip
    (slip ratio, or slip angle in rad).  The peak factor is ``mu * Fz``: the
    coefficient set's ``D`` is the friction of the surface it was fitted on and
    is the default road friction; a road friction ``mu`` that differs scales
    the peak (Pacejka's lambda_mu scaling) at an unchanged peak slip.

    The slip stiffness follows eq. (4) of the paper (Magic Formula 5.2 form):
    ``K(Fz) = Fz (pK1 + pK2 dfz) exp(pK3 dfz)`` with ``dfz = (Fz - Fz0)/Fz0`` and
    ``pK1 = B C D``, so that with ``pK2 = pK3 = 0`` the stiffness is load
    proportional and the formula is the plain four-coefficient one.  The
    stiffness factor at load ``Fz`` is ``B(Fz) = K(Fz) / (C D Fz)``.
    """

    B: float
    """Stiffness factor at the nominal load, 1/(unit of slip)."""
    C: float
    """Shape factor, in (1, 2.5]: above 1 the curve has a peak."""
    D: float
    """Peak factor: the friction coefficient of the surface the set was fitted on, in (0, 1.5]."""
    E: float
    """Curvature factor, <= 1."""
    pK2: float = 0.0
    """Load sensitivity of the slip stiffness (eq. 4's p_K2), per unit load."""
    pK3: float = 0.0
    """Exponential load sensitivity of the slip stiffness (eq. 4's p_K3)."""
    Fz0: float = 4000.0
    """Nominal load for the load sensitivity, N."""

    def __post_init__(self) -> None:
        n = type(self).__name__
        for f in fields(self):
            _finite(n, f.name, getattr(self, f.name))
        _check(n, "B", self.B, self.B > 0, "> 0")
        _check(n, "C", self.C, 1.0 < self.C <= 2.5, "in (1, 2.5]")
        check_friction(self.D, f"{n}.D")
        _check(n, "E", self.E, self.E <= 1.0, "<= 1")
        _check(n, "Fz0", self.Fz0, self.Fz0 > 0, "> 0")
        object.__setattr__(self, "_peak_slip", self._solve_peak_slip())   # used every control step

    @property
    def pK1(self) -> float:
        """Slip stiffness per unit load at the nominal load (eq. 4's p_K1 = B C D)."""
        return self.B * self.C * self.D

    @property
    def peak_slip(self) -> float:
        """Slip at which the force peaks: solves ``C atan(B x - E(B x - atan B x)) = pi/2``.

        At the nominal load; load sensitivity moves it by ``B / B(Fz)``.  (Solved once, when
        the set is built.)
        """
        return self._peak_slip

    def _solve_peak_slip(self) -> float:
        target = math.tan(math.pi / (2.0 * self.C))
        lo, hi = 0.0, 1.0
        g = lambda bx: bx - self.E * (bx - math.atan(bx)) - target  # noqa: E731
        while g(hi) < 0:
            hi *= 2.0
            if hi > 1e6:  # pragma: no cover - excluded by validation of C and E
                raise ValueError("Magic Formula coefficients give no peak")
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if g(mid) < 0:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi) / self.B


@dataclass(frozen=True)
class TyreParams:
    """The tyre: one Magic Formula set per direction, combined by the friction ellipse."""

    longitudinal: MagicFormula
    """Longitudinal force against slip ratio kappa = (omega r - v_x)/v_x."""
    lateral: MagicFormula
    """Lateral force against slip angle alpha (rad)."""
    name: str = "custom"
    """Name of the surface/tyre set."""

    def __post_init__(self) -> None:
        for n in ("longitudinal", "lateral"):
            if not isinstance(getattr(self, n), MagicFormula):
                raise ValueError(f"TyreParams.{n} must be a MagicFormula, got {getattr(self, n)!r}")

    @property
    def mu(self) -> float:
        """Nominal road friction of the surface (the longitudinal set's D)."""
        return self.longitudinal.D


# Magic Formula coefficient sets documented by MathWorks for the Simscape
# Driveline "Tire-Road Interaction (Magic Formula)" block (constant-coefficient
# parameterisation: dry tarmac, wet tarmac, snow, ice).  MathWorks gives them
# for the longitudinal direction; mmftc uses the same shape for the lateral
# direction with the slip angle in rad (a documented simplification: see
# docs/model.md), with a lateral stiffness load sensitivity pK2 = -0.4 pK1 so
# that the vehicle understeers (a load-proportional stiffness on both axles
# gives an exactly neutral-steer car).  The value -0.4 matches the slope of
# Pacejka's MF 5.2 cornering-stiffness law pKy1 Fz0 sin(2 atan(Fz/(pKy2 Fz0)))
# at Fz = Fz0 for a typical pKy2 = 2 (d ln K / d ln Fz = 0.6).
_MATHWORKS_SETS: dict[str, tuple[float, float, float, float]] = {
    "dry": (10.0, 1.9, 1.0, 0.97),
    "wet": (12.0, 2.3, 0.82, 1.0),
    "snow": (5.0, 2.0, 0.3, 1.0),
    "ice": (4.0, 2.0, 0.1, 1.0),
}
LATERAL_LOAD_SENSITIVITY = -0.4
"""Default lateral pK2 as a fraction of pK1 (see the comment above)."""


def surface(name: str) -> TyreParams:
    """The tyre coefficient set for a named road surface: dry, wet, snow or ice."""
    if name not in _MATHWORKS_SETS:
        raise UnknownNameError("surface", name, sorted(_MATHWORKS_SETS))
    B, C, D, E = _MATHWORKS_SETS[name]
    lon = MagicFormula(B=B, C=C, D=D, E=E)
    lat = MagicFormula(B=B, C=C, D=D, E=E, pK2=LATERAL_LOAD_SENSITIVITY * B * C * D)
    return TyreParams(longitudinal=lon, lateral=lat, name=name)


SURFACES: tuple[str, ...] = tuple(_MATHWORKS_SETS)


@dataclass(frozen=True)
class ActuatorLimits:
    """Physical limits of the six actuators (saturation after the fault model)."""

    steer_front_max: float = math.radians(30.0)
    """Largest |delta_f| of the front steer-by-wire actuator, rad (a usual road-wheel lock)."""
    steer_rear_max: float = math.radians(5.0)
    """Largest |delta_r| of the rear steer actuator, rad (typical of production rear steer, 3-10 deg)."""
    steer_front_rate: float = 1.0
    """Largest |d delta_f/dt|, rad/s (about 57 deg/s at the road wheel; engineering estimate)."""
    steer_rear_rate: float = 0.5
    """Largest |d delta_r/dt|, rad/s (engineering estimate)."""
    torque_max: float = 1000.0
    """Largest |T| of each in-wheel motor, N·m (Protean Pd18-class: peak 1250 N·m, here 1000)."""

    def __post_init__(self) -> None:
        _positive(self, "steer_front_max", "steer_rear_max", "steer_front_rate",
                  "steer_rear_rate", "torque_max")
        _check("ActuatorLimits", "steer_front_max", self.steer_front_max,
               self.steer_front_max < math.pi / 2, "< pi/2")
        _check("ActuatorLimits", "steer_rear_max", self.steer_rear_max,
               self.steer_rear_max < math.pi / 2, "< pi/2")

    @property
    def u_max(self) -> tuple[float, ...]:
        """Upper bounds of u = [delta_f, delta_r, T_fl, T_fr, T_rl, T_rr]."""
        t = self.torque_max
        return (self.steer_front_max, self.steer_rear_max, t, t, t, t)

    @property
    def rate_max(self) -> tuple[float, ...]:
        """Rate bounds of u (inf for the torques: motor torque response is ~ms)."""
        inf = math.inf
        return (self.steer_front_rate, self.steer_rear_rate, inf, inf, inf, inf)

    def saturate(self, u, u_prev, Ts: float):
        """What the actuators can deliver of u: the steer rate (relative to the previous output
        ``u_prev``), then every magnitude."""
        u = np.asarray(u, dtype=float).copy()
        u_prev = np.asarray(u_prev, dtype=float)
        step = np.asarray(self.rate_max) * Ts
        finite = np.isfinite(step)
        u[finite] = np.clip(u[finite], u_prev[finite] - step[finite], u_prev[finite] + step[finite])
        umax = np.asarray(self.u_max)
        return np.clip(u, -umax, umax)


@dataclass(frozen=True)
class StabilityLimits:
    """The stable ranges drawn in the figures and used by the metrics (Section 4)."""

    slip_ratio: float = 0.1
    """Stable |kappa|: well inside the peak slip of every shipped surface set."""
    slip_angle_front: float = math.radians(5.0)
    """Stable |alpha_f|, rad."""
    slip_angle_rear: float = math.radians(5.0)
    """Stable |alpha_r|, rad."""
    sideslip: float = math.radians(5.0)
    """Stable |beta|, rad."""

    def __post_init__(self) -> None:
        _positive(self, "slip_ratio", "slip_angle_front", "slip_angle_rear", "sideslip")


@dataclass(frozen=True)
class VehicleParams:
    """A distributed-drive EV: body, suspension (roll), wheels, resistances.

    The field docstrings give the unit and the source of each default.
    """

    m: float = 1610.0
    """Total mass, kg (published DYC study of an in-wheel-motor mid-size EV, as quoted in the project brief)."""
    Iz: float = 2059.2
    """Yaw moment of inertia, kg·m² (same source)."""
    Ix: float = 700.7
    """Roll moment of inertia of the sprung mass about the roll axis, kg·m² (same source)."""
    lf: float = 1.05
    """Distance from the CG to the front axle, m (same source)."""
    lr: float = 1.61
    """Distance from the CG to the rear axle, m (same source)."""
    track: float = 1.565
    """Track width, front and rear, m (same source)."""
    h: float = 0.65
    """CG height above ground, m (same source)."""
    r: float = 0.31
    """Effective rolling radius, m (a 205/55 R16 tyre: 0.316 m unloaded)."""
    J: float = 1.5
    """Spin inertia of one wheel with its in-wheel motor rotor, kg·m² (tyre and rim ~0.9 plus rotor; estimate)."""
    m_unsprung: float = 50.0
    """Unsprung mass per corner, kg (wheel, tyre, upright and a ~35 kg Protean-class in-wheel motor; estimate)."""
    h_rc: float = 0.10
    """Roll-centre height, m (typical MacPherson/multilink passenger car; estimate)."""
    K_roll: float = 90000.0
    """Total roll stiffness, N·m/rad: gives a roll gradient of about 5 deg/g and a 1.7 Hz roll mode."""
    C_roll: float = 6000.0
    """Total roll damping, N·m·s/rad: a roll damping ratio of about 0.4."""
    roll_front_share: float = 0.55
    """Front share of the roll stiffness and damping, in (0, 1)."""
    load_transfer_tau: float = 0.02
    """Time constant of the longitudinal and roll-centre load transfer, s (stands for the unmodelled pitch/heave)."""
    rolling_resistance: float = 0.012
    """Rolling resistance coefficient f_r (passenger car tyre on asphalt: 0.010-0.015)."""
    drag_area: float = 0.29 * 2.2
    """Aerodynamic C_d·A, m² (C_d 0.29, frontal area 2.2 m²)."""
    air_density: float = 1.206
    """Air density, kg/m³ (20 °C, sea level)."""
    steering_ratio: float = 16.0
    """Handwheel-to-road-wheel ratio of the driver's steering (used to convert handwheel angles)."""
    width: float = 1.80
    """Overall body width, m (a mid-size car; sets the ISO 3888-2 lane widths and the cone check)."""
    overhang_front: float = 0.85
    """Front bumper ahead of the front axle, m (mid-size car; used only by the lane-change cone check)."""
    overhang_rear: float = 0.95
    """Rear bumper behind the rear axle, m (mid-size car; used only by the lane-change cone check)."""

    def __post_init__(self) -> None:
        _positive(self, "m", "Iz", "Ix", "lf", "lr", "track", "h", "r", "J", "K_roll",
                  "load_transfer_tau", "air_density", "steering_ratio", "width")
        _nonnegative(self, "m_unsprung", "h_rc", "C_roll", "rolling_resistance", "drag_area",
                     "overhang_front", "overhang_rear")
        n = type(self).__name__
        _check(n, "m_unsprung", self.m_unsprung, 4 * self.m_unsprung < self.m,
               f"< m/4 = {self.m / 4:g}")
        _check(n, "h_rc", self.h_rc, self.h_rc < self.h, f"< h = {self.h:g}")
        _check(n, "roll_front_share", self.roll_front_share, 0.0 < self.roll_front_share < 1.0,
               "in (0, 1)")
        k_min = (self.m - 4.0 * self.m_unsprung) * G * (self.h - self.h_rc)
        _check(n, "K_roll", self.K_roll, self.K_roll > k_min,
               f"> m_sprung g h_s = {k_min:.0f} N·m/rad (or the body rolls over under its own weight)")

    # ---- derived quantities -------------------------------------------------
    @property
    def L(self) -> float:
        """Wheelbase lf + lr, m."""
        return self.lf + self.lr

    @property
    def m_sprung(self) -> float:
        """Sprung mass, kg."""
        return self.m - 4.0 * self.m_unsprung

    @property
    def h_s(self) -> float:
        """Height of the sprung-mass CG above the roll axis, m."""
        return self.h - self.h_rc

    def static_loads(self) -> tuple[float, float, float, float]:
        """Static vertical load of each wheel [fl, fr, rl, rr], N."""
        f = self.m * G * self.lr / (2.0 * self.L)
        r = self.m * G * self.lf / (2.0 * self.L)
        return (f, f, r, r)


@dataclass(frozen=True)
class Vehicle:
    """Everything physical about one vehicle: body, tyres, actuator limits."""

    body: VehicleParams = field(default_factory=VehicleParams)
    tyre: TyreParams = field(default_factory=lambda: surface("dry"))
    limits: ActuatorLimits = field(default_factory=ActuatorLimits)
    stability: StabilityLimits = field(default_factory=StabilityLimits)
    name: str = "custom"

    def with_surface(self, name: str) -> "Vehicle":
        """The same vehicle on another surface's tyre set."""
        return replace(self, tyre=surface(name))


_PRESETS = {
    "ddev-midsize": lambda: Vehicle(name="ddev-midsize"),
}
PRESETS: tuple[str, ...] = tuple(_PRESETS)


def vehicle_preset(name: str = "ddev-midsize", surface_name: str = "dry") -> Vehicle:
    """A named vehicle preset on a named surface."""
    if name not in _PRESETS:
        raise UnknownNameError("vehicle preset", name, sorted(_PRESETS))
    return _PRESETS[name]().with_surface(surface_name)


def override(obj: Any, values: dict[str, Any], path: str) -> Any:
    """A copy of a parameter dataclass with some fields replaced, validated.

    Unknown field names raise a ValueError naming the path and the known fields.
    """
    known = {f.name for f in fields(obj)}
    for k in values:
        if k not in known:
            raise ValueError(f"{path}.{k} is not a field: known fields are {', '.join(sorted(known))}")
    return replace(obj, **values)
