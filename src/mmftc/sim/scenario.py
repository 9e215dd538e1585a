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
    # kind = "commonroad-mb"     # or CommonRoad's multi-body model (mmftc.vehicle.commonroad),
    # vehicle_id = 2             #   vehicle 1, 2 or 3; needs layout = "front-steer-only"

The schema (the pydantic models, the bounds) is ``mmftc.sim.schema``; this module builds a
validated spec into a :class:`Scenario` and re-exports every name of the schema.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from mmftc.errors import UnknownNameError, UserInputError, format_validation_error
from mmftc.faults import FaultEvent, FaultPlan, ModeSchedule, resolve_actuators
from mmftc.params import (FRONT_AND_REAR_STEER, LAYOUTS, MAX_DELAY_STEPS, TYRE_SETS, Vehicle,  # noqa: F401
                          check_friction, override, vehicle_preset)
from mmftc.sensing.sensors import SensorSet, sensor_set
from mmftc.sim import manoeuvres
# The schema (the pydantic models and the bounds) lives in mmftc.sim.schema; every name of it is
# re-exported here, so ``from mmftc.sim.scenario import ScenarioSpec, MAX_STEPS, Num`` keeps working.
from mmftc.sim.schema import (  # noqa: F401  (re-exports)
    COMMONROAD_VEHICLES, MAX_DURATION, MAX_EVENTS, MAX_MU_TABLE, MAX_STEPS, MAX_TABLE, MAX_TIME, PLANT_KINDS,
    TS_MAX, TS_MIN, ActuatorSpec, ChannelSpec, ControllerSpec, DelaySteps, FaultSpec, Int, ModeSpec, Num,
    PlantSpec, RoadSpec, ScenarioSpec, SensorSpec, SpeedSpec, SteerSpec, Time, VehicleSpec)
from mmftc.userfiles import read_user_toml


@dataclass(frozen=True)
class Scenario:
    """A validated scenario, ready to run."""

    spec: ScenarioSpec
    vehicle: Vehicle
    """The car the plant simulates (``[vehicle]``)."""
    steer: Callable[..., float]
    """The driver: ``steer(t)``, or ``steer(t, state)`` for a path follower (``needs_state``)."""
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
        assert s.radius is not None         # SteerSpec's validator: path = 'circle' needs radius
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
        assert s.frequency is not None      # SteerSpec's validator: kind = 'sine' needs frequency
        return manoeuvres.Sine(s.angle_deg * scale, s.frequency, s.start, s.cycles, s.offset_deg * scale,
                               s.rise_time)
    assert s.table is not None              # SteerSpec's validator: kind = 'table' needs a table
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
        if spec.plant is not None and spec.plant.plant_kind == "commonroad-mb":
            from mmftc.vehicle.commonroad import require_vehiclemodels
            require_vehiclemodels()          # a missing extra is one line naming it, before any work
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
        # a path that is no file reaches here too: UnknownNameError formats any name (str() and
        # repr()), though errors.py annotates it str; passed as given, the message is unchanged
        raise UnknownNameError("scenario", name_or_path, list(known))  # type: ignore[arg-type]
    f = shipped_dir() / f"{name_or_path}.toml"
    return parse_scenario(tomllib.loads(f.read_text()), f"scenario {name_or_path}")
