"""The scenario file's schema: the pydantic models that validate a scenario (``[vehicle]``,
``[speed]``, ``[road]``, ``[steer]``, ``[sensors]``, ``[plant]``, ``[actuators]``, ``[[modes]]``,
``[[faults]]``, ``[controller]``) and the bounds that make every accepted scenario finish in
bounded time and memory.

Validation only: turning a validated :class:`ScenarioSpec` into what the closed loop runs (the
vehicle, the driver, the fault plan) is ``mmftc.sim.scenario``, which re-exports every name of
this module.  The fields, their units and their bounds are in docs/scenarios.md.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, model_validator
from pydantic_core import PydanticCustomError

from mmftc.params import FRONT_AND_REAR_STEER, MAX_DELAY_STEPS, check_friction
# Bounds that make every accepted scenario finish in bounded time and memory (docs/scenarios.md).
TS_MIN, TS_MAX = 0.001, 1.0
"""The control period, s."""
MAX_DURATION = 600.0
"""The longest run, s."""
MAX_STEPS = 20_000
"""The most control steps of one run (given as ``steps`` or as ``duration / Ts``); the plant takes
at most ``PlantConfig.max_substeps`` (2000) RK4 substeps per step, and a row of the record
takes ~13-20 kB while it is made."""
MAX_TABLE = 10_000
"""The longest steer table or list of path points."""
MAX_MU_TABLE = 1_000
"""The longest friction table."""
MAX_EVENTS = 100
"""The most [[modes]] and the most [[faults]] entries."""
MAX_TIME = 1e6
"""Largest time (start, end, table times), s."""


def _kind(v) -> str:
    if isinstance(v, bool):
        return "a boolean"
    return {str: "a string", list: "an array", tuple: "an array", dict: "a table",
            type(None): "empty"}.get(type(v), type(v).__name__)


def _number(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise PydanticCustomError("number_type", "must be a number, not {kind}", {"kind": _kind(v)})
    return v


def _integer(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise PydanticCustomError("int_type", "must be an integer, not {kind}", {"kind": _kind(v)})
    return v


Num = Annotated[float, BeforeValidator(_number)]
"""A finite number (the models refuse NaN and infinities); a boolean or a string is refused."""
Int = Annotated[int, BeforeValidator(_integer)]
"""An integer; a boolean or a string is refused."""
Time = Annotated[float, BeforeValidator(_number), Field(ge=0.0, le=MAX_TIME)]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class VehicleSpec(_Spec):
    preset: str = "ddev-midsize"
    surface: str = "dry"
    layout: str = FRONT_AND_REAR_STEER
    """'front-and-rear-steer' (the paper's) or 'front-steer-only' (no rear steer actuator)."""
    body: dict[str, Num] = Field(default_factory=dict)
    limits: dict[str, Num] = Field(default_factory=dict)
    stability: dict[str, Num] = Field(default_factory=dict)


class ControllerSpec(_Spec):
    """``[controller]``: the car the controllers are designed on, when it is not the one the plant
    simulates (absent: the plant's own).  Its layout, actuator limits and stable ranges are the
    plant's (the actuators of the car being driven); its body and tyres are the named preset's, or
    the plant's when no preset is named, with ``body`` overrides on top."""

    vehicle: str | None = Field(None, min_length=1, description="a vehicle preset (default: the plant's vehicle)")
    tyre: str | None = Field(None, min_length=1, description="a tyre set (default: the vehicle's)")
    body: dict[str, Num] = Field(default_factory=dict, description="overrides of VehicleParams fields")


class SpeedSpec(_Spec):
    initial: Num = Field(20.0, gt=0.0, le=80.0, description="initial speed, m/s")
    target: Num | None = Field(None, ge=0.0, le=80.0, description="target speed, m/s (default: initial)")


class RoadSpec(_Spec):
    mu: Num | None = Field(None, gt=0.0, le=1.5, description="road friction (default: the surface's)")
    mu_table: list[tuple[Time, Num]] | None = Field(
        None, max_length=MAX_MU_TABLE, description="[[time, mu], ...], held between entries")
    mu_right: Num | None = Field(None, gt=0.0, le=1.5,
                                   description="split-mu: the friction under the right wheels (mu or "
                                               "mu_table is then the left side's)")
    split_start: Num = Field(0.0, ge=0.0, le=MAX_TIME, description="time from which mu_right applies, s")

    @model_validator(mode="after")
    def _one(self):
        if self.mu is not None and self.mu_table is not None:
            raise ValueError("give mu or mu_table, not both")
        if self.mu_table is not None:
            if not self.mu_table:
                raise ValueError("mu_table is empty")
            times = [t for t, _ in self.mu_table]
            if any(b <= a for a, b in zip(times, times[1:])):
                raise ValueError("mu_table times must increase")
            for _, m in self.mu_table:
                check_friction(m, "mu_table mu")
        return self


class SteerSpec(_Spec):
    kind: Literal["constant", "step", "sine", "table", "sine_with_dwell", "path"] = "constant"
    angle_deg: Num = Field(0.0, ge=-90.0, le=90.0, description="amplitude, degrees")
    start: Num = Field(0.0, ge=0.0, le=MAX_TIME, description="s")
    rise_time: Num = Field(0.15, ge=0.0, le=MAX_TIME, description="ramp time of a step, or of a sine's offset, s")
    frequency: Num | None = Field(None, gt=0.0, le=20.0, description="sine frequency, Hz (sine_with_dwell: 0.7)")
    dwell: Num = Field(0.5, ge=0.0, le=10.0, description="sine_with_dwell: the dwell, s")
    cycles: Num | None = Field(None, gt=0.0, le=1e6)
    offset_deg: Num = Field(0.0, ge=-90.0, le=90.0)
    table: list[tuple[Time, Annotated[Num, Field(ge=-90.0, le=90.0)]]] | None = Field(
        None, max_length=MAX_TABLE, description="[[time, angle_deg], ...]")
    unit: Literal["road_wheel", "handwheel"] = "road_wheel"
    # kind = "path": a pure-pursuit driver follows a path (mmftc.sim.paths)
    path: Literal["iso3888-2", "circle", "points"] | None = Field(
        None, description="kind = 'path': the ISO 3888-2 lane change, a circle, or your points")
    direction: Literal["left", "right"] = "left"
    radius: Num | None = Field(None, gt=0.0, le=10_000.0, description="path = 'circle': radius, m")
    points: list[tuple[Annotated[Num, Field(ge=-1e5, le=1e5)], Annotated[Num, Field(ge=-1e5, le=1e5)]]] | None = Field(
        None, max_length=MAX_TABLE, description="path = 'points': [[x, y], ...], m")
    approach: Num | None = Field(None, ge=0.0, le=1000.0,
                                   description="straight before the track or circle, m")
    extension: Num = Field(1.5, ge=0.0, le=6.0,
                             description="iso3888-2: how far the lane change reaches into each lane, m")
    preview_time: Num = Field(0.8, gt=0.0, le=5.0, description="driver preview time, s")
    min_preview: Num = Field(4.0, gt=0.0, le=100.0, description="driver's shortest preview distance, m")

    @model_validator(mode="after")
    def _needs(self):
        if self.kind == "path":
            if self.path is None:
                raise ValueError("kind = 'path' needs path = 'iso3888-2', 'circle' or 'points'")
            if self.path == "circle" and self.radius is None:
                raise ValueError("path = 'circle' needs radius (m)")
            if self.path == "points" and (not self.points or len(self.points) < 2):
                raise ValueError("path = 'points' needs points with at least two [x, y] pairs")
        elif self.path is not None:
            raise ValueError(f"path is only used with kind = 'path' (kind is {self.kind!r})")
        if self.kind == "sine" and self.frequency is None:
            raise ValueError("kind = 'sine' needs frequency")
        if self.kind == "table":
            if not self.table:
                raise ValueError("kind = 'table' needs a non-empty table")
            times = [t for t, _ in self.table]
            if any(b <= a for a, b in zip(times, times[1:])):
                raise ValueError("table times must increase")
        return self


class ChannelSpec(_Spec):
    """One sensor channel's settings under ``set = "production"`` (any left out: the set's;
    ``mmftc.sensing.sensors.PRODUCTION``, docs/sensors.md)."""

    noise_density: Num | None = Field(None, ge=0.0, le=1e6, description="white-noise density, unit/sqrt(Hz)")
    bias: Num | None = Field(None, ge=-1e6, le=1e6, description="constant offset, unit")
    gain_error: Num | None = Field(None, ge=-0.5, le=0.5, description="scale-factor error, fraction")
    quantisation: Num | None = Field(None, ge=0.0, le=1e6, description="resolution, unit (0: none)")
    rate: Num | None = Field(None, gt=0.0, le=10_000.0, description="output rate, Hz")
    latency: Num | None = Field(None, ge=0.0, le=1.0, description="s")

    def settings(self) -> dict[str, float]:
        return {k: v for k, v in self.model_dump().items() if v is not None}


class SensorSpec(_Spec):
    """``[sensors]``: what the controllers read.

    ``set = "ideal"`` (the default): the exact control-oriented state, as in the paper, with
    optional Gaussian noise on it (``beta``, ``gamma``, ... standard deviations, SI units; the
    record keeps the truth and the measurement, columns meas_*).  ``set = "production"``: the
    sensors of a series car (``mmftc.sensing``; each channel overridable as a table, e.g.
    ``yaw_rate = { bias = 0.0 }``) and the state estimator, whose estimate the controllers read
    (columns meas_*; the raw readings sens_*); the controllers are told the friction
    ``mu_assumed`` (default: the tyre set's nominal), not the road's."""

    set: Literal["ideal", "production"] = "ideal"
    seed: Int = Field(0, ge=0, le=2**63 - 1)
    beta: Num = Field(0.0, ge=0.0, le=1.0, description="rad")
    gamma: Num = Field(0.0, ge=0.0, le=3.0, description="rad/s")
    alpha: Num = Field(0.0, ge=0.0, le=1.0, description="rad, each axle's slip angle")
    kappa: Num = Field(0.0, ge=0.0, le=1.0, description="each wheel's slip ratio")
    speed: Num = Field(0.0, ge=0.0, le=20.0, description="m/s")
    acceleration: Num = Field(0.0, ge=0.0, le=50.0, description="m/s^2, each of ax and ay")
    yaw_rate: ChannelSpec | None = None
    ax: ChannelSpec | None = None
    ay: ChannelSpec | None = None
    wheel_speed: ChannelSpec | None = None
    steer: ChannelSpec | None = None
    motor_torque: ChannelSpec | None = None
    mu_assumed: Num | None = Field(None, gt=0.0, le=1.5,
                                   description="production: the friction the estimator and the controllers use")
    residual_noise_scale: (
        tuple[Annotated[Num, Field(ge=0.01, le=100.0)], Annotated[Num, Field(ge=0.01, le=100.0)]] | None
    ) = Field(
        None, description="production: what the recognizers widen their residual scales by (steer, motors); "
                          "default [1, 2]")

    @model_validator(mode="after")
    def _set(self):
        if self.set == "production":
            noisy = [n for n in _EXACT_NOISE if getattr(self, n) > 0]
            if noisy:
                raise ValueError(f"{', '.join(noisy)}: noise on the exact state is for set = 'ideal'; with "
                                 "set = 'production' set the channels (yaw_rate, ax, ay, wheel_speed, steer, "
                                 "motor_torque) instead")
        else:
            chans = [c for c in _CHANNEL_NAMES if getattr(self, c) is not None]
            chans += [n for n in ("mu_assumed", "residual_noise_scale") if getattr(self, n) is not None]
            if chans:
                what = ", ".join(chans)
                raise ValueError(f"{what}: need set = 'production' (the ideal set reads the exact state)")
        return self

    @property
    def any(self) -> bool:
        """Noise on the exact state (set = 'ideal')."""
        return any(getattr(self, n) > 0 for n in _EXACT_NOISE)

    @property
    def production(self) -> bool:
        return self.set == "production"

    def channel_settings(self) -> dict[str, dict[str, float]]:
        """The per-channel overrides given."""
        return {c: getattr(self, c).settings() for c in _CHANNEL_NAMES if getattr(self, c) is not None}


_EXACT_NOISE = ("beta", "gamma", "alpha", "kappa", "speed", "acceleration")
_CHANNEL_NAMES = ("yaw_rate", "ax", "ay", "wheel_speed", "steer", "motor_torque")


PLANT_KINDS = ("mmftc", "fmu", "commonroad-mb")
"""The plants a scenario's ``[plant] kind`` names: mmftc's 8DOF plant (the default), an FMU
(``fmu = ...``; the kind is implied by the file) and CommonRoad's multi-body model
(``mmftc.vehicle.commonroad``)."""
COMMONROAD_VEHICLES = {1: "Ford Escort", 2: "BMW 320i", 3: "VW Vanagon"}
"""The CommonRoad vehicles with multi-body parameters (``vehiclemodels``' vehicle_id -> car)."""


def _vehicle_id(v):
    if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v != int(v)
            or int(v) not in COMMONROAD_VEHICLES):
        raise PydanticCustomError(
            "vehicle_id", "must be one of {allowed} (CommonRoad's {cars})",
            {"allowed": ", ".join(map(str, COMMONROAD_VEHICLES)),
             "cars": ", ".join(f"{k} {n}" for k, n in COMMONROAD_VEHICLES.items())})
    return int(v)


class PlantSpec(_Spec):
    """``[plant]``: the plant the closed loop drives (absent: mmftc's 8DOF plant).

    ``kind = "mmftc"`` (the default without ``fmu``): mmftc's 8DOF plant of ``[vehicle]``.
    ``fmu = "car.fmu"`` (``kind = "fmu"``, implied): an FMU; the quantities and their default FMU
    variable names are in ``mmftc.sim.fmuplant``.  ``kind = "commonroad-mb"``: CommonRoad's
    multi-body model of vehicle ``vehicle_id`` (1, 2 or 3; ``mmftc.vehicle.commonroad``), which
    needs the ``commonroad`` extra and the ``front-steer-only`` layout (the cars have no rear
    steer)."""

    kind: Literal["mmftc", "fmu", "commonroad-mb"] | None = Field(
        None, description="the plant: mmftc (default), fmu (implied by fmu = ...), commonroad-mb")
    vehicle_id: Annotated[int, BeforeValidator(_vehicle_id)] | None = Field(
        None, description="kind = 'commonroad-mb': the CommonRoad vehicle, 1, 2 or 3 (default 2, the BMW 320i)")
    steer_time_constant: Num | None = Field(
        None, gt=0.0, le=1.0, description="kind = 'commonroad-mb': the steer servo's time constant, s "
                                          "(default 0.02), within CommonRoad's steer rate and angle limits")
    fmu: str | None = Field(None, min_length=1, description="an FMU file (FMI 2.0 or 3.0 co-simulation), "
                                                            "relative to the scenario file")
    inputs: dict[str, str] = Field(default_factory=dict, description="mmftc input -> FMU input variable")
    outputs: dict[str, str] = Field(default_factory=dict, description="mmftc quantity -> FMU output variable")
    parameters: dict[str, str] = Field(default_factory=dict,
                                       description="mmftc parameter (initial_speed) -> FMU parameter")
    start: dict[str, float | int | bool | str] = Field(default_factory=dict,
                                                       description="FMU variable -> start value")
    record: list[str] = Field(default_factory=list, description="more FMU outputs to record, by name")
    step_size: float | None = Field(None, gt=0.0, le=1.0,
                                    description="FMU communication step, s (default: Ts; must divide Ts)")

    @property
    def plant_kind(self) -> str:
        """The plant this table names: ``kind``, or ``"fmu"`` where an FMU is given, else ``"mmftc"``."""
        if self.kind is not None:
            return self.kind
        return "fmu" if self.fmu is not None else "mmftc"

    @property
    def commonroad_vehicle(self) -> int:
        """The CommonRoad vehicle of ``kind = "commonroad-mb"`` (default 2)."""
        return 2 if self.vehicle_id is None else self.vehicle_id

    @model_validator(mode="after")
    def _needs_fmu(self):
        kind = self.plant_kind
        fmu_fields = [n for n in ("inputs", "outputs", "parameters", "start", "record") if getattr(self, n)]
        fmu_fields += ["step_size"] if self.step_size is not None else []
        if kind == "fmu":
            if self.fmu is None:
                raise ValueError("kind = 'fmu' needs fmu = \"path/to/plant.fmu\"")
        elif self.fmu is not None or fmu_fields:
            given = ", ".join((["fmu"] if self.fmu is not None else []) + fmu_fields)
            if kind == "mmftc" and self.kind is None:
                raise ValueError("the mapping tables need fmu = \"path/to/plant.fmu\"")
            raise ValueError(f"{given}: only for an FMU plant (kind = {kind!r})")
        if kind != "commonroad-mb":
            extra = [n for n in ("vehicle_id", "steer_time_constant") if getattr(self, n) is not None]
            if extra:
                raise ValueError(f"{', '.join(extra)}: only for kind = 'commonroad-mb' (kind is {kind!r})")
        return self


def _delay(v):
    if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v != int(v)
            or not 0 <= v <= MAX_DELAY_STEPS):
        raise PydanticCustomError("delay_steps", "must be an integer in 0..{hi} (control periods)",
                                  {"hi": MAX_DELAY_STEPS})
    return int(v)


DelaySteps = Annotated[int, BeforeValidator(_delay)]
"""An actuation delay in control periods: an integer in 0..MAX_DELAY_STEPS (a float with no
fraction is taken as the integer)."""


class ActuatorSpec(_Spec):
    """``[actuators]``: how the commands reach the actuators.  ``delay_steps`` K: each command
    reaches the actuators K control periods after the controller sent it (an ECU that applies a
    command at its next tick, a bus's latency, a parallel co-simulation master); the steer and the
    motor groups can have their own (``steer_delay_steps``, ``motor_delay_steps``; absent: K).
    Until the first command arrives the actuators hold what they delivered at the start."""

    delay_steps: DelaySteps = Field(0, description="control periods, 0..5")
    steer_delay_steps: DelaySteps | None = Field(None, description="the steers' delay, control periods "
                                                                  "(default: delay_steps)")
    motor_delay_steps: DelaySteps | None = Field(None, description="the motors' delay, control periods "
                                                                  "(default: delay_steps)")

    @property
    def per_actuator(self) -> tuple[int, ...]:
        """The delay of each actuator, in ``params.ACTUATORS`` order (two steers, four motors)."""
        s = self.delay_steps if self.steer_delay_steps is None else self.steer_delay_steps
        m = self.delay_steps if self.motor_delay_steps is None else self.motor_delay_steps
        return (s, s, m, m, m, m)


class ModeSpec(_Spec):
    start: Time = Field(description="s")
    mode: Int = Field(ge=1, le=8)


class FaultSpec(_Spec):
    actuators: list[str] | str
    kind: Literal["loss_of_effectiveness", "offset", "stuck"]
    start: Time = 0.0
    end: Time | None = None
    sigma: Num = Field(1.0, ge=0.0, le=1.0)
    delta: Num = Field(0.0, ge=-1e6, le=1e6)
    value: Num | None = Field(None, ge=-1e6, le=1e6)


class ScenarioSpec(_Spec):
    name: str = Field(min_length=1)
    description: str = ""
    Ts: Num = Field(0.05, ge=TS_MIN, le=TS_MAX, description="control period, s")
    steps: Int | None = Field(None, ge=1, le=MAX_STEPS)
    duration: Num | None = Field(None, gt=0.0, le=MAX_DURATION)
    vehicle: VehicleSpec = Field(default_factory=VehicleSpec)
    speed: SpeedSpec = Field(default_factory=SpeedSpec)
    road: RoadSpec = Field(default_factory=RoadSpec)
    steer: SteerSpec = Field(default_factory=SteerSpec)
    modes: list[ModeSpec] = Field(default_factory=list, max_length=MAX_EVENTS)
    faults: list[FaultSpec] = Field(default_factory=list, max_length=MAX_EVENTS)
    sensors: SensorSpec = Field(default_factory=SensorSpec)
    plant: PlantSpec | None = None
    actuators: ActuatorSpec = Field(default_factory=ActuatorSpec)
    controller: ControllerSpec = Field(default_factory=ControllerSpec)

    @model_validator(mode="after")
    def _length(self):
        if (self.steps is None) == (self.duration is None):
            raise ValueError("give exactly one of steps and duration")
        if self.duration is not None:
            n = round(self.duration / self.Ts)
            if n < 1:
                raise ValueError(f"duration = {self.duration!r} s is shorter than half a control period "
                                 f"(Ts = {self.Ts!r} s): the run would have no step; allowed: at least Ts")
            if n > MAX_STEPS:
                raise ValueError(f"duration / Ts = {self.duration!r} / {self.Ts!r} = {n} steps: at most "
                                 f"{MAX_STEPS} steps are allowed")
        if self.plant is not None and self.plant.plant_kind == "commonroad-mb":
            if self.road.mu_right is not None:
                raise ValueError("road.mu_right: split-mu is not available with [plant] kind = 'commonroad-mb' "
                                 "(its multi-body model has one friction for all four tyres); allowed: mu or "
                                 "mu_table")
            if self.vehicle.layout != "front-steer-only":
                raise ValueError(f"vehicle.layout = {self.vehicle.layout!r}: the CommonRoad vehicles have no rear "
                                 "steer; with [plant] kind = 'commonroad-mb' allowed: 'front-steer-only'")
        last = (self.n_steps - 1) * self.Ts       # the time of the run's last sample
        for what, items in (("modes", self.modes), ("faults", self.faults)):
            for i, m in enumerate(items):
                if m.start > last + 1e-9:
                    raise ValueError(f"{what}[{i}].start = {m.start!r} s is after the run's last sample "
                                     f"({last:g} s): it would never be active; allowed: start <= {last:g} s")
        return self

    @property
    def n_steps(self) -> int:
        """Control steps of the run."""
        if self.steps is not None:
            return self.steps
        assert self.duration is not None     # the validator: exactly one of steps and duration
        return int(round(self.duration / self.Ts))
