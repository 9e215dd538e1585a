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
        return self._peak_slip  # type: ignore[attr-defined]  # set in __post_init__, not a dataclass field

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


@dataclass(frozen=True)
class PacejkaSet:
    """The pure-slip coefficients of a published Magic Formula tyre file (MF 5.2 / PAC2002 / MF 6.1
    naming, ISO signs), the ones mmftc's four-coefficient form with eq. (4)'s load-dependent
    stiffness can carry (:meth:`dry`).  Camber, shifts, pressure and the load dependence of the
    friction and curvature are not modelled (docs/interpretations.md)."""

    name: str
    """The tyre size, e.g. '205/60R15'."""
    source: str
    """Where the coefficients come from."""
    Fz0: float
    """Nominal load FNOMIN times its scale LFZO, N."""
    R0: float
    """Unloaded radius, m."""
    pCx1: float
    pDx1: float
    pEx1: float
    pKx1: float
    pKx2: float
    pKx3: float
    pCy1: float
    pDy1: float
    pEy1: float
    pKy1: float
    pKy2: float
    pKy4: float = 2.0
    """MF 6.1's curvature of the cornering-stiffness law (MF 5.2 and PAC2002: 2)."""

    def cornering_stiffness(self, fz):
        """K_y(Fz) = |pKy1| Fz0 sin(pKy4 atan(Fz / (pKy2 Fz0))), N/rad per tyre (MF 5.2/6.1, no camber)."""
        return abs(self.pKy1) * self.Fz0 * np.sin(
            self.pKy4 * np.arctan(np.asarray(fz, dtype=float) / (self.pKy2 * self.Fz0)))

    def lateral_fit(self) -> tuple[float, float, float]:
        """(p_K1, p_K2, p_K3) of eq. (4)'s form for the cornering stiffness: p_K1 the MF law's
        K_y/Fz at Fz0 exactly; p_K2, p_K3 its least-squares fit (relative error) over
        Fz = 0.4 .. 1.6 Fz0 (Gauss-Newton from the slope at Fz0)."""
        a = math.atan(1.0 / self.pKy2)
        k1 = abs(self.pKy1) * math.sin(self.pKy4 * a)
        slope = abs(self.pKy1) * self.pKy4 * math.cos(self.pKy4 * a) / (self.pKy2 * (1.0 + 1.0 / self.pKy2 ** 2))
        dfz = np.linspace(-0.6, 0.6, 25)
        target = self.cornering_stiffness(self.Fz0 * (1.0 + dfz)) / (self.Fz0 * (1.0 + dfz))
        p = np.array([slope - k1, 0.0])
        for _ in range(50):
            e = np.exp(p[1] * dfz)
            model = (k1 + p[0] * dfz) * e
            r = (model - target) / target
            J = np.stack([dfz * e, (k1 + p[0] * dfz) * dfz * e], axis=1) / target[:, None]
            step = np.linalg.lstsq(J, -r, rcond=None)[0]
            p = p + step
            if np.max(np.abs(step)) < 1e-13:
                break
        return float(k1), float(p[0]), float(p[1])

    def dry(self) -> TyreParams:
        """The set in mmftc's form.  Longitudinally eq. (4) is MF 5.2's K_x law itself
        (p_K1 = pKx1, p_K2 = pKx2, p_K3 = pKx3); laterally :meth:`lateral_fit` of the MF
        cornering stiffness law.  C = pC1, D = pD1 (the friction at Fz0), E = pE1."""
        k1, k2, k3 = self.lateral_fit()
        lon = MagicFormula(B=self.pKx1 / (self.pCx1 * self.pDx1), C=self.pCx1, D=self.pDx1, E=self.pEx1,
                           pK2=self.pKx2, pK3=self.pKx3, Fz0=self.Fz0)
        lat = MagicFormula(B=k1 / (self.pCy1 * self.pDy1), C=self.pCy1, D=self.pDy1, E=self.pEy1,
                           pK2=k2, pK3=k3, Fz0=self.Fz0)
        return TyreParams(longitudinal=lon, lateral=lat, name="dry")


# Published Magic Formula tyre files of the size classes of the presets (docs/interpretations.md).
TYRE_SETS: dict[str, PacejkaSet | None] = {
    "mathworks": None,
    # MF-Tyre 6.1 example of a 205/60R15 passenger-car tyre (Fz0 4000 N, 200 kPa, fitted at 16.7 m/s):
    # Pacejka, Tire and Vehicle Dynamics, 3rd ed. (2012), App. 3, as redistributed in
    # modelica-3rdparty/ExternData, Resources/Examples/sample.tir.
    "205/60R15": PacejkaSet(
        name="205/60R15", source="MF-Tyre 6.1 example (Pacejka 2012, App. 3; ExternData sample.tir)",
        Fz0=4000.0, R0=0.3135, pCx1=1.579, pDx1=1.0422, pEx1=0.11113, pKx1=21.687, pKx2=13.728,
        pKx3=-0.4098, pCy1=1.337, pDy1=0.8785, pEy1=-0.8057, pKy1=-15.324, pKy2=1.715, pKy4=2.0005),
    # PAC2002 set of a 265/70R18 SUV tyre (Fz0 = FNOMIN 4000 N x LFZO 1.760869565):
    # Project Chrono, data/vehicle/Nissan_Patrol/json/suv_Pac02Tire.tir.
    "265/70R18": PacejkaSet(
        name="265/70R18", source="PAC2002 SUV tyre (Project Chrono, Nissan_Patrol/json/suv_Pac02Tire.tir)",
        Fz0=4000.0 * 1.760869565, R0=0.409, pCx1=1.839, pDx1=1.1387, pEx1=0.62727, pKx1=18.886,
        pKx2=-3.988, pKx3=0.21542, pCy1=1.3223, pDy1=1.0141, pEy1=-0.63772, pKy1=-19.797, pKy2=1.7999),
}
"""Tyre sets by name: 'mathworks' (MathWorks' constant sets, the midsize's) or a published
Magic Formula file (:class:`PacejkaSet`)."""


def _mathworks(name: str) -> TyreParams:
    B, C, D, E = _MATHWORKS_SETS[name]
    lon = MagicFormula(B=B, C=C, D=D, E=E)
    lat = MagicFormula(B=B, C=C, D=D, E=E, pK2=LATERAL_LOAD_SENSITIVITY * B * C * D)
    return TyreParams(longitudinal=lon, lateral=lat, name=name)


def _scaled(dry: MagicFormula, name: str) -> MagicFormula:
    """A published tyre's dry set on another MathWorks surface: the surface's shape C, E, its
    friction relative to dry (Pacejka's lambda_mu) and its slip stiffness relative to dry
    (lambda_K), applied to the tyre's own."""
    B, C, D, E = _MATHWORKS_SETS[name]
    B0, C0, D0, _ = _MATHWORKS_SETS["dry"]
    lam_mu = D / D0
    lam_k = (B * C * D) / (B0 * C0 * D0)
    d = dry.D * lam_mu
    return MagicFormula(B=dry.pK1 * lam_k / (C * d), C=C, D=d, E=E, pK2=dry.pK2 * lam_k, pK3=dry.pK3,
                        Fz0=dry.Fz0)


def surface(name: str, tyre: str = "mathworks") -> TyreParams:
    """The tyre coefficient set for a named road surface (dry, wet, snow or ice) and tyre set
    (:data:`TYRE_SETS`: 'mathworks', the default, or a published tyre's: its own coefficients on
    dry, scaled to the MathWorks surface on the others)."""
    if name not in _MATHWORKS_SETS:
        raise UnknownNameError("surface", name, sorted(_MATHWORKS_SETS))
    if tyre not in TYRE_SETS:
        raise UnknownNameError("tyre set", tyre, list(TYRE_SETS))
    pj = TYRE_SETS[tyre]
    if pj is None:
        return _mathworks(name)
    dry = pj.dry()
    if name == "dry":
        return dry
    return TyreParams(longitudinal=_scaled(dry.longitudinal, name), lateral=_scaled(dry.lateral, name), name=name)


SURFACES: tuple[str, ...] = tuple(_MATHWORKS_SETS)


MAX_DELAY_STEPS = 5
"""The longest actuation delay a scenario or a controller may give, control periods
(``[actuators] delay_steps``)."""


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
    rear_steer: bool = True
    """Whether the car has a rear steer actuator.  False (the front-steer-only layout): delta_r is
    absent, its limits (``u_max``, ``rate_max``) are 0 and ``steer_rear_max`` is only the scale a
    command is normalised by."""

    def __post_init__(self) -> None:
        _positive(self, "steer_front_max", "steer_rear_max", "steer_front_rate",
                  "steer_rear_rate", "torque_max")
        if not isinstance(self.rear_steer, bool):
            raise ValueError(f"ActuatorLimits.rear_steer = {self.rear_steer!r} is not allowed: must be true or false")
        _check("ActuatorLimits", "steer_front_max", self.steer_front_max,
               self.steer_front_max < math.pi / 2, "< pi/2")
        _check("ActuatorLimits", "steer_rear_max", self.steer_rear_max,
               self.steer_rear_max < math.pi / 2, "< pi/2")

    @property
    def u_max(self) -> tuple[float, ...]:
        """Upper bounds of u = [delta_f, delta_r, T_fl, T_fr, T_rl, T_rr]."""
        t = self.torque_max
        return (self.steer_front_max, self.steer_rear_max if self.rear_steer else 0.0, t, t, t, t)

    @property
    def rate_max(self) -> tuple[float, ...]:
        """Rate bounds of u (inf for the torques: motor torque response is ~ms; 0 for an absent rear steer)."""
        inf = math.inf
        return (self.steer_front_rate, self.steer_rear_rate if self.rear_steer else 0.0, inf, inf, inf, inf)

    @property
    def actuated(self) -> tuple[bool, ...]:
        """Which of the six actuators the car has (all but delta_r in the front-steer-only layout)."""
        return (True, self.rear_steer, True, True, True, True)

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


FRONT_AND_REAR_STEER = "front-and-rear-steer"
FRONT_STEER_ONLY = "front-steer-only"
LAYOUTS: tuple[str, ...] = (FRONT_AND_REAR_STEER, FRONT_STEER_ONLY)
"""The steer layouts: front and rear steer-by-wire (the paper's), or front steer only (no rear
steer actuator at all; the four in-wheel motors in both)."""


@dataclass(frozen=True)
class Vehicle:
    """Everything physical about one vehicle: body, tyres, actuator limits."""

    body: VehicleParams = field(default_factory=VehicleParams)
    tyre: TyreParams = field(default_factory=lambda: surface("dry"))
    limits: ActuatorLimits = field(default_factory=ActuatorLimits)
    stability: StabilityLimits = field(default_factory=StabilityLimits)
    name: str = "custom"
    tyre_set: str = "mathworks"
    """The tyre set (:data:`TYRE_SETS`) the tyre is taken from on another surface (``with_surface``)."""

    def __post_init__(self) -> None:
        if self.tyre_set not in TYRE_SETS:
            raise UnknownNameError("tyre set", self.tyre_set, list(TYRE_SETS))

    @property
    def layout(self) -> str:
        """'front-and-rear-steer' or 'front-steer-only' (``limits.rear_steer``)."""
        return FRONT_AND_REAR_STEER if self.limits.rear_steer else FRONT_STEER_ONLY

    def with_surface(self, name: str) -> Vehicle:
        """The same vehicle on another surface's tyre set."""
        return replace(self, tyre=surface(name, self.tyre_set))

    def with_layout(self, layout: str) -> Vehicle:
        """The same vehicle with another steer layout (:data:`LAYOUTS`)."""
        if layout not in LAYOUTS:
            raise UnknownNameError("layout", layout, list(LAYOUTS))
        return replace(self, limits=replace(self.limits, rear_steer=layout == FRONT_AND_REAR_STEER))


# A compact car of about 1,200 kg: the Ford Escort of CommonRoad's vehicle models (vehicle 1, from the
# US DOT's vehicle-dynamics data: MASS 84 slug, LENA 2.9 ft, LENB 4.95 ft, IZZ 1135 slug ft², IXS 180
# slug ft², TRWF/TRWB 4.56/4.67 ft, HCG 1.83 ft, width 1.674 m), on the 205/60R15 tyre; the rest are
# estimates in the manner of the midsize's (docs/interpretations.md).
_COMPACT_BODY = dict(
    m=1225.9, Iz=1538.9, Ix=463.2, lf=0.884, lr=1.509, track=1.407, h=0.558, r=0.307, J=1.3,
    m_unsprung=45.0, h_rc=0.10, K_roll=55500.0, C_roll=3900.0, rolling_resistance=0.012,
    drag_area=0.33 * 1.8, steering_ratio=15.0, width=1.674, overhang_front=0.80, overhang_rear=1.10)
# A mid-size crossover SUV of about 2,300 kg: the Cadillac SRX of Althoff and Dolan (IEEE T-RO 30(4),
# 2014; CORA's SRXparameters: m 2273.4 kg, a 1.2916 m, b 1.5151 m, I_z 4423.0 kg m²), on the 265/70R18
# SUV tyre; track, CG height, roll and the rest are estimates.
_SUV_BODY = dict(
    m=2273.4, Iz=4423.0, Ix=1388.0, lf=1.2916, lr=1.5151, track=1.62, h=0.70, r=0.40, J=2.6,
    m_unsprung=70.0, h_rc=0.12, K_roll=134000.0, C_roll=10400.0, rolling_resistance=0.013,
    drag_area=0.37 * 2.4, steering_ratio=16.5, width=1.91, overhang_front=0.95, overhang_rear=1.07)

_PRESETS = {
    "ddev-compact": lambda: Vehicle(body=VehicleParams(**_COMPACT_BODY), name="ddev-compact", tyre_set="205/60R15"),
    "ddev-midsize": lambda: Vehicle(name="ddev-midsize"),
    "ddev-suv": lambda: Vehicle(body=VehicleParams(**_SUV_BODY), name="ddev-suv", tyre_set="265/70R18"),
}
PRESETS: tuple[str, ...] = tuple(_PRESETS)


def vehicle_preset(name: str = "ddev-midsize", surface_name: str = "dry",
                   layout: str = FRONT_AND_REAR_STEER) -> Vehicle:
    """A named vehicle preset on a named surface, with a steer layout (:data:`LAYOUTS`)."""
    if name not in _PRESETS:
        raise UnknownNameError("vehicle preset", name, sorted(_PRESETS))
    if layout not in LAYOUTS:
        raise UnknownNameError("layout", layout, list(LAYOUTS))
    return _PRESETS[name]().with_surface(surface_name).with_layout(layout)


def override(obj: Any, values: dict[str, Any], path: str) -> Any:
    """A copy of a parameter dataclass with some fields replaced, validated.

    Unknown field names raise a ValueError naming the path and the known fields.
    """
    known = {f.name for f in fields(obj)}
    for k in values:
        if k not in known:
            raise ValueError(f"{path}.{k} is not a field: known fields are {', '.join(sorted(known))}")
    return replace(obj, **values)
