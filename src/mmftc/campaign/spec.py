"""Campaign specs (TOML): scenario families and ranges, expanded into runs.

A campaign names the controllers to compare and one or more *families*.  A
family starts from base scenarios (shipped names, or files relative to the spec
file) and lists values for each axis; the runs are every combination
(the Cartesian product) of the family's axes, times the controllers::

    name = "smoke"
    description = "..."
    controllers = ["mmftcs", "mpc", "passive"]

    [[families]]
    name = "modes"
    scenarios = ["step-steer-20"]      # the manoeuvre axis
    speed = [20.0]                     # initial and target speed, m/s (default: the scenario's)
    mu = [1.0]                         # road friction (default: the scenario's)
    seed = [0]                         # sensor-noise seed (matters where the scenario has [sensors])
    delay_steps = [0, 1]               # actuation delay, control periods (default: the scenario's)
    state_noise = [false, true]        # the Gaussian state noise of test2-noise (default: the scenario's sensors)
    duration = 4.0                     # optional: shorten or lengthen every run, s

    [[families.faults]]                # each entry adds its own combinations
    kind = "mode"                      # mode | loss_of_effectiveness | offset | stuck | none
    mode = [1, 2, 3]                   # kind = "mode": typical modes (Table 2)
    onset = [1.0, 2.0]                 # s

    [[families.faults]]
    kind = "stuck"
    actuators = ["T_fl", "delta_f"]    # each entry one single-actuator fault ("steer", "motors" for groups)
    magnitude = ["held", 200.0]        # stuck: "held" (at its value at onset) or a value, SI units
    onset = [1.0]

``magnitude`` is sigma for loss of effectiveness, the additive offset Delta_u for
``offset`` and the stuck value for ``stuck`` (N·m for torques, rad for steer).
A campaign fault replaces the base scenario's own faults and modes; a family
without faults runs the base scenarios as they are.

Every generated scenario is validated before anything runs, so a bad value is
reported with its family and axis, and nothing starts.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from mmftc.errors import UnknownNameError, UserInputError, format_validation_error
from mmftc.faults import resolve_actuators
from mmftc.sim.scenario import MAX_DURATION, TS_MIN, Int, Num

MAX_RUNS = 100_000
"""The most runs one campaign may expand to (faults-1000 has 1674)."""
MAX_AXIS = 1_000
"""The most values of one axis."""


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class FaultAxis(_Spec):
    kind: Literal["mode", "loss_of_effectiveness", "offset", "stuck", "none"]
    mode: list[Int] = Field(default_factory=list, max_length=MAX_AXIS,
                            description="kind = 'mode': typical modes 1..8")
    actuators: list[str] = Field(default_factory=list, max_length=MAX_AXIS,
                                 description="one entry per run: an actuator or group")
    magnitude: list[Num | Literal["held"]] = Field(default_factory=list, max_length=MAX_AXIS)
    onset: list[Num] = Field(default_factory=lambda: [1.0], max_length=MAX_AXIS)
    end: Num | None = Field(None, gt=0.0, le=1e6, description="when the fault ends, s (default: never)")

    @field_validator("mode")
    @classmethod
    def _modes(cls, v):
        for m in v:
            if not 1 <= m <= 8:
                raise ValueError(f"mode {m} is not a typical mode: allowed 1..8")
        return v

    @field_validator("onset")
    @classmethod
    def _onsets(cls, v):
        if not v:
            raise ValueError("give at least one onset time")
        for t in v:
            if not (math.isfinite(t) and 0 <= t <= MAX_DURATION):
                raise ValueError(f"onset {t!r} is not allowed: must be a time in [0, {MAX_DURATION:g}] s")
        return v

    @model_validator(mode="after")
    def _needs(self):
        k = self.kind
        if k == "mode":
            if not self.mode:
                raise ValueError("kind = 'mode' needs mode = [...] (typical modes 1..8)")
            if self.actuators or self.magnitude:
                raise ValueError("kind = 'mode' takes mode and onset, not actuators or magnitude")
        elif k == "none":
            if self.mode or self.actuators or self.magnitude:
                raise ValueError("kind = 'none' takes no mode, actuators or magnitude")
        else:
            if not self.actuators:
                raise ValueError(f"kind = {k!r} needs actuators = [...]")
            if self.mode:
                raise ValueError(f"kind = {k!r} takes actuators and magnitude, not mode")
            for a in self.actuators:
                try:
                    resolve_actuators(a)
                except (UserInputError, UnknownNameError, ValueError) as e:
                    raise ValueError(str(e)) from None
            if k == "stuck":
                if not self.magnitude:
                    raise ValueError("kind = 'stuck' needs magnitude = [...]: 'held' or values in SI units")
            elif not self.magnitude:
                raise ValueError(f"kind = {k!r} needs magnitude = [...]")
            for m in self.magnitude:
                if m == "held":
                    if k != "stuck":
                        raise ValueError(f"magnitude 'held' is only for kind = 'stuck' (kind is {k!r})")
                elif not math.isfinite(m) or abs(m) > 1e6:
                    raise ValueError(f"magnitude {m!r} is not allowed: must be a finite number within +-1e6")
                elif k == "loss_of_effectiveness" and not 0.0 <= m <= 1.0:
                    raise ValueError(f"magnitude {m!r} is sigma for loss of effectiveness: allowed [0, 1]")
        if self.end is not None and self.end <= max(self.onset):
            raise ValueError(f"end = {self.end!r} must come after every onset")
        return self


class Family(_Spec):
    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    scenarios: list[str] = Field(min_length=1, max_length=MAX_AXIS,
                                 description="base scenarios: shipped names or .toml files")
    speed: list[Num] = Field(default_factory=list, max_length=MAX_AXIS)
    mu: list[Num] = Field(default_factory=list, max_length=MAX_AXIS)
    seed: list[Int] = Field(default_factory=list, max_length=MAX_AXIS)
    duration: Num | None = Field(None, ge=TS_MIN, le=MAX_DURATION)
    faults: list[FaultAxis] = Field(default_factory=list, max_length=MAX_AXIS)
    vehicle: list[str] = Field(default_factory=list, max_length=MAX_AXIS,
                               description="vehicle presets the plant simulates (default: the scenario's)")
    layout: list[str] = Field(default_factory=list, max_length=MAX_AXIS,
                              description="steer layouts (default: the scenario's)")
    state_noise: list[bool] = Field(default_factory=list, max_length=2,
                                    description="false: the scenario's sensors; true: the Gaussian state noise "
                                                "of the shipped test2-noise scenario (its [sensors] table), seeded "
                                                "by the seed axis")
    delay_steps: list[Int] = Field(default_factory=list, max_length=MAX_AXIS,
                                   description="actuation delays, control periods (0..5; default: the "
                                               "scenario's [actuators] delay_steps)")
    controller_vehicle: list[str] = Field(default_factory=list, max_length=MAX_AXIS,
                                          description="'own' (the plant's car) or a preset the controllers are "
                                                      "designed on; a preset equal to the plant's is 'own' and "
                                                      "runs once")

    @field_validator("vehicle", "controller_vehicle")
    @classmethod
    def _presets(cls, v, info):
        from mmftc.params import PRESETS
        allowed = PRESETS + (("own",) if info.field_name == "controller_vehicle" else ())
        for x in v:
            if x not in allowed:
                raise ValueError(f"{info.field_name} {x!r} is not allowed: must be one of "
                                 f"{', '.join(repr(a) for a in allowed)}")
        return v

    @field_validator("layout")
    @classmethod
    def _layouts(cls, v):
        from mmftc.params import LAYOUTS
        for x in v:
            if x not in LAYOUTS:
                raise ValueError(f"layout {x!r} is not allowed: must be one of {', '.join(repr(a) for a in LAYOUTS)}")
        return v

    @field_validator("delay_steps")
    @classmethod
    def _delays(cls, v):
        from mmftc.params import MAX_DELAY_STEPS
        for x in v:
            if not 0 <= x <= MAX_DELAY_STEPS:
                raise ValueError(f"delay_steps {x!r} is not allowed: must be an integer in 0..{MAX_DELAY_STEPS} "
                                 "(control periods)")
        return v

    @field_validator("speed")
    @classmethod
    def _speeds(cls, v):
        for x in v:
            if not (math.isfinite(x) and 0.0 < x <= 80.0):
                raise ValueError(f"speed {x!r} is not allowed: must be in (0, 80] m/s")
        return v

    @field_validator("mu")
    @classmethod
    def _mus(cls, v):
        for x in v:
            if not (math.isfinite(x) and 0.0 < x <= 1.5):
                raise ValueError(f"mu {x!r} is not allowed: must be in (0, 1.5]")
        return v

    @field_validator("seed")
    @classmethod
    def _seeds(cls, v):
        for x in v:
            if not 0 <= x <= 2**63 - 1:
                raise ValueError(f"seed {x!r} is not allowed: must be in [0, 2**63 - 1]")
        return v


class CampaignSpec(_Spec):
    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    controllers: list[str] = Field(min_length=1, max_length=100)
    families: list[Family] = Field(min_length=1, max_length=MAX_AXIS)
    fault_free_twins: bool = Field(True, description="also run every scenario fault-free (for the fault costs)")
    controller_params: dict[str, dict[str, Any]] = Field(
        default_factory=dict, description="per controller, its parameters (mmftc controllers --params NAME)")

    @model_validator(mode="after")
    def _unique(self):
        names = [f.name for f in self.families]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"family names must be unique (repeated: {', '.join(sorted(dup))})")
        if len(set(self.controllers)) != len(self.controllers):
            raise ValueError("controllers are listed more than once")
        return self


@dataclass(frozen=True)
class Run:
    """One scenario with one controller: everything a worker needs, as plain data."""

    run_id: str
    controller: str
    scenario: dict
    """The scenario as a dict (a parsed TOML), with the campaign's values applied."""
    params: dict
    """The axis values of this run (the columns that say what was varied)."""
    controller_params: dict = field(default_factory=dict)
    """The controller's parameters (``make_controller``'s), from the spec's ``controller_params``."""


def parse_campaign(data: dict, source: str = "<memory>") -> CampaignSpec:
    from mmftc.control.registry import controller_names, resolve_params
    try:
        spec = CampaignSpec.model_validate(data)
    except ValidationError as e:
        raise UserInputError(format_validation_error(e, source, "campaign")) from None
    known = controller_names()
    for i, c in enumerate(spec.controllers):
        if c not in known:
            raise UserInputError(f"{source}: controllers[{i}] = {c!r} is not a controller: "
                                 f"allowed {', '.join(known)}")
    for c, params in spec.controller_params.items():
        if c not in spec.controllers:
            raise UserInputError(f"{source}: controller_params.{c}: {c!r} is not one of this campaign's "
                                 f"controllers ({', '.join(spec.controllers)})")
        try:
            resolve_params(c, params)
        except UserInputError as e:
            raise UserInputError(f"{source}: controller_params.{c}: {e}") from None
    return spec


def load_campaign_file(path: str | Path) -> tuple[CampaignSpec, Path]:
    """A campaign spec from a file, or a shipped campaign by name; returns it with its folder."""
    p = Path(path)
    if not p.exists() and p.suffix != ".toml":
        shipped = shipped_campaigns()
        if str(path) in shipped:
            p = shipped[str(path)]
        else:
            raise UnknownNameError("campaign", str(path), list(shipped))
    from mmftc.sim.scenario import read_toml
    return parse_campaign(read_toml(p, "campaign"), str(p)), p.resolve().parent


def shipped_campaigns() -> dict[str, Path]:
    """Campaigns in the repository's ``campaigns/`` folder (when run from a checkout)."""
    here = Path(str(resources.files("mmftc"))).resolve()
    for root in (here.parent.parent / "campaigns", Path.cwd() / "campaigns"):
        if root.is_dir():
            return {f.stem: f for f in sorted(root.glob("*.toml"))}
    return {}


def _base_scenario(name: str, folder: Path) -> tuple[dict, str]:
    """The base scenario's TOML as a dict, and a short label for it."""
    from mmftc.sim.scenario import read_toml, shipped_dir, shipped_scenarios
    p = Path(name)
    if p.suffix == ".toml":
        return read_toml(p if p.is_absolute() else folder / p), p.stem
    known = shipped_scenarios()
    if name not in known:
        raise UnknownNameError("scenario", name, list(known))
    if not isinstance(name, str) or not name:
        raise UserInputError(f"scenario {name!r}: give a shipped name or a .toml file")
    return tomllib.loads((shipped_dir() / f"{name}.toml").read_text()), name


def state_noise_sensors() -> dict:
    """The ``[sensors]`` table of the ``state_noise = true`` axis value: the shipped test2-noise
    scenario's (Gaussian noise on the exact state; its one home is that file)."""
    from mmftc.sim.scenario import shipped_dir
    return dict(tomllib.loads((shipped_dir() / "test2-noise.toml").read_text())["sensors"])


def _fault_cases(axes: list[FaultAxis]) -> list[dict]:
    """Each fault case: its columns and what it puts in the scenario."""
    if not axes:
        return [{"fault_kind": "scenario", "fault_actuators": None, "fault_magnitude": None,
                 "fault_onset": None, "mode": None, "_modes": None, "_faults": None}]
    cases: list[dict] = []
    for ax in axes:
        if ax.kind == "none":
            cases.append({"fault_kind": "none", "fault_actuators": None, "fault_magnitude": None,
                          "fault_onset": None, "mode": 8, "_modes": [], "_faults": []})
        elif ax.kind == "mode":
            for m, t0 in itertools.product(ax.mode, ax.onset):
                modes = [{"start": 0.0, "mode": 8}, {"start": t0, "mode": m}]
                if ax.end is not None:
                    modes.append({"start": ax.end, "mode": 8})
                cases.append({"fault_kind": "mode", "fault_actuators": None, "fault_magnitude": None,
                              "fault_onset": t0, "mode": m, "_modes": modes, "_faults": []})
        else:
            for a, mag, t0 in itertools.product(ax.actuators, ax.magnitude, ax.onset):
                f: dict[str, Any] = {"actuators": a, "kind": ax.kind, "start": t0}
                if ax.end is not None:
                    f["end"] = ax.end
                if ax.kind == "loss_of_effectiveness":
                    f["sigma"] = float(mag)
                elif ax.kind == "offset":
                    f["delta"] = float(mag)
                elif mag != "held":
                    f["value"] = float(mag)
                cases.append({"fault_kind": ax.kind, "fault_actuators": a,
                              "fault_magnitude": None if mag == "held" else float(mag),
                              "fault_onset": t0, "mode": None, "_modes": [], "_faults": [f]})
    return cases


def _n_fault_cases(axes: list[FaultAxis], twins: bool = True) -> int:
    """How many cases _fault_cases gives, with the fault-free twin that expand adds."""
    if not axes:
        return 1 + twins
    n = 0 if (not twins or any(ax.kind == "none" for ax in axes)) else 1
    for ax in axes:
        if ax.kind == "none":
            n += 1
        elif ax.kind == "mode":
            n += len(ax.mode) * len(ax.onset)
        else:
            n += len(ax.actuators) * len(ax.magnitude) * len(ax.onset)
    return n


def _within_run(modes: list[dict], scenario: dict) -> list[dict]:
    """The mode schedule without a fault's end (the return to mode 8) that comes after the run's
    last sample: the fault lasts the whole run.  The onsets are left as they are (an onset after
    the end is refused when the scenario is validated)."""
    try:
        Ts = float(scenario.get("Ts", 0.05))
        n = scenario["steps"] if "steps" in scenario else round(float(scenario["duration"]) / Ts)
        last = (int(n) - 1) * Ts
    except (KeyError, TypeError, ValueError, ZeroDivisionError, OverflowError):
        return modes
    return [m for i, m in enumerate(modes) if not (i == 2 and m["mode"] == 8 and m["start"] > last + 1e-9)]


def _run_id(scenario: dict, controller: str, controller_params: dict | None = None) -> str:
    what = {"scenario": scenario, "controller": controller}
    if controller_params:          # (no parameters: the id runs of earlier versions had)
        what["controller_params"] = controller_params
    blob = json.dumps(what, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def expand(spec: CampaignSpec, folder: Path | str = ".", validate: bool = True) -> list[Run]:
    """Every run of the campaign, in a fixed order; each generated scenario validated."""
    from mmftc.sim.scenario import parse_scenario
    folder = Path(folder)
    runs: list[Run] = []
    seen: set[str] = set()
    n_runs = sum(len(f.scenarios) * max(1, len(f.speed)) * max(1, len(f.mu)) * max(1, len(f.seed))
                 * max(1, len(f.delay_steps)) * max(1, len(f.state_noise))
                 * max(1, len(f.vehicle)) * max(1, len(f.layout)) * max(1, len(f.controller_vehicle))
                 * _n_fault_cases(f.faults, spec.fault_free_twins) for f in spec.families) * len(spec.controllers)
    if n_runs > MAX_RUNS:
        raise UserInputError(f"the campaign {spec.name} expands to {n_runs} runs: at most {MAX_RUNS} are "
                             "allowed; split it into several campaigns")
    for fi, fam in enumerate(spec.families):
        where = f"families[{fi}] ({fam.name})"
        bases = []
        for si, name in enumerate(fam.scenarios):
            try:
                bases.append(_base_scenario(name, folder))
            except UserInputError as e:
                raise UserInputError(f"{where}.scenarios[{si}]: {e}") from None
        speeds: Sequence[float | None] = fam.speed or [None]
        mus: Sequence[float | None] = fam.mu or [None]
        seeds: Sequence[int | None] = fam.seed or [None]
        delays: Sequence[int | None] = fam.delay_steps or [None]
        noises: Sequence[bool | None] = fam.state_noise or [None]
        cases = _fault_cases(fam.faults)
        if spec.fault_free_twins and not any(c["fault_kind"] == "none" for c in cases):
            # the fault-free twin of every scenario, for the fault costs (summary.with_fault_costs)
            cases.append({"fault_kind": "none", "fault_actuators": None, "fault_magnitude": None,
                          "fault_onset": None, "mode": 8, "_modes": [], "_faults": []})
        vehicles: Sequence[str | None] = fam.vehicle or [None]
        layouts: Sequence[str | None] = fam.layout or [None]
        controller_vehicles: Sequence[str | None] = fam.controller_vehicle or [None]
        cars = itertools.product(vehicles, layouts, controller_vehicles)
        for (base, label), (veh, lay, cv), v, mu, seed, delay, noise, case in itertools.product(
                bases, list(cars), speeds, mus, seeds, delays, noises, cases):
            d = copy.deepcopy(base)
            if veh is not None or lay is not None:
                d["vehicle"] = dict(d.get("vehicle", {}))
                if veh is not None:
                    d["vehicle"]["preset"] = veh
                if lay is not None:
                    d["vehicle"]["layout"] = lay
            if cv is not None and cv != "own":
                if cv == d.get("vehicle", {}).get("preset", "ddev-midsize"):
                    continue          # designed on the plant's own car: the 'own' run
                d["controller"] = dict(d.get("controller", {}), vehicle=cv)
            if fam.duration is not None:
                d.pop("steps", None)
                d["duration"] = fam.duration
            if v is not None:
                d["speed"] = {"initial": v, "target": v}
            if mu is not None:
                road = dict(d.get("road", {}))
                road.pop("mu_table", None)
                road["mu"] = mu
                d["road"] = road
            if noise:
                d["sensors"] = dict(state_noise_sensors(), **({"seed": d["sensors"]["seed"]}
                                                               if "seed" in d.get("sensors", {}) else {}))
            elif noise is False:
                d.pop("sensors", None)
            if seed is not None:
                d["sensors"] = dict(d.get("sensors", {}), seed=seed)
            if delay is not None:
                d["actuators"] = {"delay_steps": delay}
            if case["_modes"] is not None:
                d["modes"] = _within_run(case["_modes"], d)
                d["faults"] = case["_faults"]
            sc_params = {"family": fam.name, "scenario": label, "speed": v if v is not None else
                         d.get("speed", {}).get("initial"), "mu": mu, "seed": seed,
                         **{k: c for k, c in case.items() if not k.startswith("_")}}
            if fam.delay_steps:
                sc_params["delay_steps"] = delay
            if fam.state_noise:
                sc_params["state_noise"] = noise
            if fam.vehicle or fam.layout or fam.controller_vehicle:
                sc_params.update(vehicle=d.get("vehicle", {}).get("preset", "ddev-midsize"),
                                 layout=d.get("vehicle", {}).get("layout", "front-and-rear-steer"),
                                 controller_vehicle=d.get("controller", {}).get("vehicle", "own"))
            d["name"] = label
            # the scenario without its faults: what a run shares with its fault-free twin
            sc_params["scenario_key"] = _run_id({k: x for k, x in d.items() if k not in ("modes", "faults")}, "")
            if validate:
                try:
                    parse_scenario(d, f"{where} {label}")
                except UserInputError as e:
                    raise UserInputError(f"{e} (generated with {json.dumps(sc_params, default=str)})") from None
            for c in spec.controllers:
                cp = dict(spec.controller_params.get(c, {}))
                rid = _run_id(d, c, cp)
                if rid in seen:     # two axes that produce the same scenario: run it once
                    continue
                seen.add(rid)
                cols = {"run_id": rid, "controller": c, **sc_params}
                if cp:
                    cols["controller_params"] = json.dumps(cp, sort_keys=True)
                runs.append(Run(rid, c, d, cols, cp))
    return runs


def spec_hash(spec: CampaignSpec) -> str:
    return hashlib.sha256(spec.model_dump_json().encode()).hexdigest()[:16]
