"""Scenarios: TOML files, validated, turned into what the closed loop needs.

A scenario fully determines its result.  Angles in files are in degrees (the
field names say so), everything else SI.  Example (the shipped files are in
``src/mmftc/scenarios``)::

    name = "left-turn-modes-20"
    description = "..."
    Ts = 0.05
    steps = 160

    [vehicle]
    preset = "ddev-midsize"      # ddev-compact | ddev-midsize | ddev-suv
    surface = "dry"
    layout = "front-and-rear-steer"   # or "front-steer-only" (no rear steer actuator)
    body = { m = 1700.0 }        # optional overrides of VehicleParams fields

    [controller]                 # optional: the controllers design on another car than the plant's
    vehicle = "ddev-midsize"     # a preset (default: the plant's vehicle)
    body = { m = 1500.0 }        # optional overrides of its VehicleParams fields

    [speed]
    initial = 20.0
    target = 20.0

    [road]
    mu = 1.0                     # or mu_table = [[0.0, 1.0], [3.0, 0.4]]
    # mu_right = 0.3             # split-mu: the right wheels' friction, from split_start

    [steer]
    kind = "step"                # constant | step | sine | table | sine_with_dwell
    angle_deg = 1.5              # road-wheel angle (unit = "handwheel" divides by the steering ratio)
    start = 0.5

    [[modes]]                    # typical operating modes over time (Table 2)
    start = 0.0
    mode = 8

    [[faults]]                   # any other actuator faults (eq. 9)
    actuators = ["T_fl"]
    kind = "loss_of_effectiveness"
    sigma = 0.5
    start = 2.0

    [sensors]                    # what the controllers read (optional; docs/sensors.md)
    set = "production"           # "ideal" (default): the exact state, with optional Gaussian
    seed = 1                     #   noise (gamma = 0.002, kappa = 0.001, ...); "production":
    yaw_rate = { bias = 0.0 }    #   a series car's sensors and the state estimator

    [actuators]                  # optional: an actuation delay (docs/scenarios.md)
    delay_steps = 1              #   each command applied 1 control period late (0..5)

    [plant]                      # optional: an FMU as the plant (docs/interop.md)
    fmu = "car.fmu"              # relative to this file
    inputs = { T_fl = "torque_fl" }      # mmftc quantity -> FMU variable (default: the same name)
    outputs = { vx = "v_long" }
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, model_validator
from pydantic_core import PydanticCustomError

from mmftc.errors import UnknownNameError, UserInputError, format_validation_error
from mmftc.faults import FaultEvent, FaultPlan, ModeSchedule, resolve_actuators
from mmftc.params import (FRONT_AND_REAR_STEER, LAYOUTS, MAX_DELAY_STEPS, TYRE_SETS, Vehicle, check_friction,
                          override, vehicle_preset)
from mmftc.sensing.sensors import SensorSet, sensor_set
from mmftc.sim import manoeuvres
from mmftc.userfiles import read_user_toml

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
    residual_noise_scale: tuple[Annotated[Num, Field(ge=0.01, le=100.0)], Annotated[Num, Field(ge=0.01, le=100.0)]] | None = Field(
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


class PlantSpec(_Spec):
    """``[plant]``: the plant the closed loop drives (absent: mmftc's 8DOF plant).  The
    quantities and their default FMU variable names are in ``mmftc.sim.fmuplant``."""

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

    @model_validator(mode="after")
    def _needs_fmu(self):
        if self.fmu is None and (self.inputs or self.outputs or self.parameters or self.start or self.record
                                 or self.step_size is not None):
            raise ValueError("the mapping tables need fmu = \"path/to/plant.fmu\"")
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
        return int(round(self.duration / self.Ts))


@dataclass(frozen=True)
class Scenario:
    """A validated scenario, ready to run."""

    spec: ScenarioSpec
    vehicle: Vehicle
    """The car the plant simulates (``[vehicle]``)."""
    steer: object
    faults: FaultPlan
    source: str = "<memory>"
    controller_vehicle: Vehicle | None = None
    """The car the controllers are designed on (``[controller]``); None: the plant's (see
    :attr:`design_vehicle`)."""

    @property
    def design_vehicle(self) -> Vehicle:
        """The vehicle to build the controllers with: ``[controller]``'s, or the plant's own."""
        return self.vehicle if self.controller_vehicle is None else self.controller_vehicle

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def description(self) -> str:
        return self.spec.description

    @property
    def Ts(self) -> float:
        return self.spec.Ts

    @property
    def n_steps(self) -> int:
        return self.spec.n_steps

    @property
    def initial_speed(self) -> float:
        return self.spec.speed.initial

    def target_speed(self, t: float) -> float:
        s = self.spec.speed
        return s.initial if s.target is None else s.target

    def mu(self, t: float) -> np.ndarray:
        """Road friction under each wheel [fl, fr, rl, rr] at time t."""
        r = self.spec.road
        if r.mu_table is not None:
            val = r.mu_table[0][1]
            for tt, m in r.mu_table:
                if t >= tt - 1e-9:
                    val = m
        else:
            val = self.vehicle.tyre.mu if r.mu is None else r.mu
        out = np.full(4, float(val))
        if r.mu_right is not None and t >= r.split_start - 1e-9:
            out[1] = out[3] = r.mu_right
        return out

    @property
    def sensors(self) -> SensorSet:
        """The sensor set of ``[sensors]`` (ideal, or production with its channel overrides)."""
        spec = self.spec.sensors
        return sensor_set(spec.set, spec.channel_settings(), spec.residual_noise_scale)

    @property
    def mu_assumed(self) -> float | None:
        """The friction the controllers are told under production sensors (None: ideal sensors,
        they are told the road's): ``[sensors] mu_assumed``, else the nominal friction of the tyre
        set of the car they are designed on."""
        spec = self.spec.sensors
        if not spec.production:
            return None
        return float(self.design_vehicle.tyre.mu if spec.mu_assumed is None else spec.mu_assumed)

    @property
    def delay_steps(self) -> tuple[int, ...]:
        """Each actuator's actuation delay, control periods (``[actuators]``)."""
        return self.spec.actuators.per_actuator

    @property
    def driver_needs_state(self) -> bool:
        """True when the driver closes a loop on the vehicle's position (a path follower)."""
        return bool(getattr(self.steer, "needs_state", False))

    def reset(self) -> None:
        """Forget the driver's memory of the last run (a path follower's place on its path)."""
        if hasattr(self.steer, "reset"):
            self.steer.reset()

    def driver_steer(self, t: float, state=None) -> float:
        """The driver's steer as a road-wheel angle, rad; a path-following driver reads the plant
        state ``[X, Y, psi, vx, ...]``."""
        if self.driver_needs_state:
            return float(self.steer(t, state))
        return float(self.steer(t))


def _build_path(s: SteerSpec, body):
    from mmftc.sim import paths
    sign = 1 if s.direction == "left" else -1
    if s.path == "iso3888-2":
        path = paths.iso3888_2(body.width, approach=30.0 if s.approach is None else s.approach,
                               extension=s.extension, direction=sign)
    elif s.path == "circle":
        path = paths.circle(s.radius, approach=10.0 if s.approach is None else s.approach, direction=sign)
    else:
        path = paths.from_points(s.points)
    return paths.PathFollower(path, body.L, s.preview_time, s.min_preview)


def _build_steer(s: SteerSpec, steering_ratio: float, body=None):
    if s.kind == "path":
        return _build_path(s, body)
    scale = math.radians(1.0) / (steering_ratio if s.unit == "handwheel" else 1.0)
    if s.kind == "constant":
        return manoeuvres.Constant(s.angle_deg * scale)
    if s.kind == "step":
        return manoeuvres.Step(s.angle_deg * scale, s.start, s.rise_time)
    if s.kind == "sine_with_dwell":
        return manoeuvres.SineWithDwell(s.angle_deg * scale, s.frequency or 0.7, s.dwell, s.start)
    if s.kind == "sine":
        return manoeuvres.Sine(s.angle_deg * scale, s.frequency, s.start, s.cycles, s.offset_deg * scale,
                               s.rise_time)
    return manoeuvres.Table(tuple(t for t, _ in s.table), tuple(a * scale for _, a in s.table))


def build_scenario(spec: ScenarioSpec, source: str = "<memory>") -> Scenario:
    """Turn a validated spec into a Scenario; parameter errors become UserInputError naming the field."""
    where = f"{source}: " if source != "<memory>" else ""
    try:
        veh = vehicle_preset(spec.vehicle.preset, spec.vehicle.surface, _layout(spec.vehicle.layout, "vehicle"))
        veh = Vehicle(
            body=override(veh.body, spec.vehicle.body, "vehicle.body"),
            tyre=veh.tyre,
            limits=override(veh.limits, spec.vehicle.limits, "vehicle.limits"),
            stability=override(veh.stability, spec.vehicle.stability, "vehicle.stability"),
            name=veh.name,
            tyre_set=veh.tyre_set,
        )
        ctrl_veh = _controller_vehicle(spec.controller, veh, spec.vehicle.surface)
        steer = _build_steer(spec.steer, veh.body.steering_ratio, veh.body)
        layout = veh.layout
        modes = ModeSchedule(tuple((m.start, m.mode) for m in spec.modes), layout) if spec.modes else None
        events = []
        for i, f in enumerate(spec.faults):
            try:
                events.append(FaultEvent(resolve_actuators(f.actuators, layout), f.kind, f.start, f.end,
                                         sigma=f.sigma, delta=f.delta, value=f.value))
            except (UserInputError, ValueError) as e:
                raise UserInputError(f"faults[{i}]: {e}") from None
        plan = FaultPlan(modes, tuple(events), layout=layout)
        try:
            sensor_set(spec.sensors.set, spec.sensors.channel_settings(), spec.sensors.residual_noise_scale)
        except ValueError as e:
            raise UserInputError(f"sensors: {e}") from None
    except UnknownNameError as e:
        raise UserInputError(f"{where}{e}") from None
    except (UserInputError, ValueError) as e:
        raise UserInputError(f"{where}{e}") from None
    return Scenario(spec=spec, vehicle=veh, steer=steer, faults=plan, source=source, controller_vehicle=ctrl_veh)


def _layout(name: str, where: str) -> str:
    if name not in LAYOUTS:
        raise UserInputError(f"{where}.layout = {name!r} is not allowed: must be one of "
                             f"{', '.join(repr(x) for x in LAYOUTS)}")
    return name


def _controller_vehicle(c: ControllerSpec, plant: Vehicle, surface_name: str) -> Vehicle | None:
    """The ``[controller]`` vehicle: a preset's body and tyre (or the plant's), with the plant's layout,
    limits and stable ranges, and the body overrides; None where the table asks for nothing."""
    if c.vehicle is None and c.tyre is None and not c.body:
        return None
    if c.vehicle is not None:
        try:
            base = vehicle_preset(c.vehicle, surface_name)
        except UnknownNameError as e:
            raise UserInputError(f"controller.vehicle: {e}") from None
    else:
        base = plant
    if c.tyre is not None:
        if c.tyre not in TYRE_SETS:
            raise UserInputError(f"controller.tyre = {c.tyre!r} is not allowed: must be one of "
                                 f"{', '.join(repr(x) for x in TYRE_SETS)}")
        base = replace(base, tyre_set=c.tyre).with_surface(surface_name)
    return replace(base, body=override(base.body, c.body, "controller.body"), limits=plant.limits,
                   stability=plant.stability, name=base.name if c.vehicle is not None or c.tyre else f"{plant.name}*")


def with_sensors(scenario: Scenario, set_name: str) -> Scenario:
    """The same scenario read through another sensor set (``"ideal"`` or ``"production"``; its
    ``[sensors]`` seed kept; a scenario already on that set is returned as it is)."""
    spec = scenario.spec.sensors
    if spec.set == set_name:
        return scenario
    if set_name not in ("ideal", "production"):
        raise UserInputError(f"sensors = {set_name!r} is not allowed: must be 'ideal' or 'production'")
    try:
        sensors = SensorSpec(set=set_name, seed=spec.seed)
    except ValidationError as e:
        raise UserInputError(format_validation_error(e, scenario.source, "sensors")) from None
    return build_scenario(scenario.spec.model_copy(update={"sensors": sensors}), scenario.source)


def with_delay(scenario: Scenario, delay_steps: int) -> Scenario:
    """The same scenario with every actuator's command delayed ``delay_steps`` control periods
    (``[actuators] delay_steps``, replacing any per-group delays it had)."""
    try:
        act = ActuatorSpec(delay_steps=delay_steps)
    except ValidationError as e:
        raise UserInputError(format_validation_error(e, scenario.source, "actuators")) from None
    return build_scenario(scenario.spec.model_copy(update={"actuators": act}), scenario.source)


def parse_scenario(data: dict, source: str = "<memory>") -> Scenario:
    """Validate a scenario given as a dict (the parsed TOML)."""
    try:
        spec = ScenarioSpec.model_validate(data)
    except ValidationError as e:
        raise UserInputError(format_validation_error(e, source, "scenario")) from None
    return build_scenario(spec, source)


def read_toml(path: str | Path, what: str = "scenario") -> dict:
    """A TOML file as a dict; a file that is not a regular UTF-8 TOML file of sane size and depth
    (``mmftc.userfiles``) is a UserInputError naming the file."""
    return read_user_toml(path, what)


def load_scenario_file(path: str | Path) -> Scenario:
    return parse_scenario(read_toml(path), str(path))


def shipped_dir():
    """The folder of the shipped scenario files (a package resource)."""
    return resources.files("mmftc") / "scenarios"


def shipped_scenarios() -> dict[str, str]:
    """Shipped scenario name -> its one-line description."""
    out = {}
    for f in sorted(shipped_dir().iterdir(), key=lambda p: p.name):
        if f.name.endswith(".toml"):
            data = tomllib.loads(f.read_text())
            out[f.name[:-5]] = data.get("description", "").strip().splitlines()[0] if data.get("description") else ""
    return out


def load_scenario(name_or_path: str | os.PathLike) -> Scenario:
    """A shipped scenario by name, or a scenario file by path."""
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise TypeError(f"load_scenario(name_or_path): a shipped scenario name or a file path (str or path), "
                        f"not {type(name_or_path).__name__}")
    if str(name_or_path) == "":
        raise UserInputError("scenario: the name is empty; give a shipped name (mmftc scenarios) or a TOML file")
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return load_scenario_file(p)
    known = shipped_scenarios()
    if name_or_path not in known:
        raise UnknownNameError("scenario", name_or_path, list(known))
    f = shipped_dir() / f"{name_or_path}.toml"
    return parse_scenario(tomllib.loads(f.read_text()), f"scenario {name_or_path}")
