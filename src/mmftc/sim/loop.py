"""The closed loop (DESIGN.md §1) and its record.

One control step, every Ts, as the functions below (in this order)::

    scenario(t)           _drive      -> road friction, driver steer, target speed
    fault schedule        _faults_at  -> ActuatorFault at t (stuck values held), true mode
    plant state (truth)   sense       -> x(k), v, IMU ax/ay; measured values (sensor noise)
    production sensors    Production.sense -> the sensors' readings, the state estimate x^(k),
                                         v^ (``[sensors] set = "production"``,
                                         mmftc.sensing.production)
    reference model       _reference  -> R_r(k)
    controller.step       control     -> command u(k), its status and wall time
                                         (a command that is not finite: the last one held)
    actuation delay       DelayLine   -> the command that reaches the actuators now: u(k - K)
                                         per actuator (``[actuators] delay_steps``; K = 0: u(k))
    actuator faults       actuate     -> u_act = sigma u + Delta_u (eq. 9), then saturate:
                                         steer rate and angle, motor torque
    record one row        record
    plant                 plant.step  -> integrate the plant over Ts (the 8DOF model by
                                         default; any plant of mmftc.vehicle.protocol)
    divergence check      _divergence -> stop, marked diverged, if the vehicle spun

A command that is not finite never reaches the plant: the previous command is
held and the row is flagged (``cmd_invalid``).  A run stops early, marked
diverged, if the plant state stops being finite or the vehicle spins (|beta|
above ``LoopConfig.divergence_sideslip``, |gamma| above ``LoopConfig.divergence_yaw_rate``).

``ClosedLoop`` is one run a step at a time (``observe``, then ``advance`` with a control
step): ``simulate`` loops over it, and the Gymnasium environment (``mmftc.envs``) drives it
with its own commands.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from mmftc._version import __version__
from mmftc.control.base import Command, Controller, Observation
from mmftc.errors import UserInputError
from mmftc.faults import ActuatorFault
from mmftc.params import ACTUATORS, STATE_NAMES, WHEELS, ActuatorLimits
from mmftc.sensing.production import Production, Sensed, wheel_spin  # noqa: F401  (re-exported: their old home)
from mmftc.sim.scenario import Scenario
from mmftc.sim.trajectory import Trajectory
from mmftc.vehicle.model import ModelParams
from mmftc.vehicle.plant import IGAMMA, IVX, PLANT_STATE_NAMES, Plant, PlantConfig
from mmftc.vehicle.protocol import PlantProtocol, check_plant
from mmftc.vehicle.reference import ReferenceConfig, reference, speed_hold_torques

REF_NAMES = ("beta_r", "gamma_r", "alpha_fr", "alpha_rr") + tuple(f"kappa_r_{w}" for w in WHEELS)
CMD_NAMES = tuple(f"u_{a}" for a in ACTUATORS)
ACT_NAMES = tuple(f"act_{a}" for a in ACTUATORS)


@dataclass(frozen=True)
class LoopConfig:
    """Settings of the closed loop that are not part of a scenario."""

    plant: PlantConfig = field(default_factory=PlantConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    divergence_sideslip: float = math.radians(30.0)
    """|beta| beyond which the vehicle is taken to have spun and the run stops, rad."""
    divergence_yaw_rate: float = 3.0
    """|gamma| beyond which the run stops, rad/s."""


@dataclass(frozen=True)
class Drive:
    """What the scenario gives at t: friction under each wheel and its mean, the driver's steer
    (road-wheel angle, rad) and the target speed (m/s)."""

    mu4: np.ndarray
    mu: float
    delta_driver: float
    v_ref: float


@dataclass(frozen=True)
class Control:
    """One controller step: its command, the command used (``u``: the last one held when the
    command was not finite), whether it was held, and the step's wall time in microseconds."""

    cmd: Command
    u: np.ndarray
    invalid: bool
    us: float


@dataclass(frozen=True)
class _Noise:
    """Gaussian sensor noise: one generator per run, standard deviations per measured quantity."""

    rng: np.random.Generator
    x_std: np.ndarray
    speed: float
    acceleration: float


class Observed(NamedTuple):
    """What ``ClosedLoop.observe`` found at t_k and ``advance`` applies the control step to."""

    t: float
    drive: Drive
    fault: ActuatorFault
    mode: int
    """The true mode at t_k."""
    sensed: Sensed
    ref: np.ndarray
    """R_r(k)."""


class DelayLine:
    """The commands on their way to the actuators (``[actuators] delay_steps``): each actuator's
    command reaches it ``delays[a]`` control periods after it was sent.  Before the first command
    sent arrives, an actuator is given ``initial[a]`` (what it delivered at the start: it holds its
    output).  With every delay 0 it passes each command through."""

    def __init__(self, delays, initial):
        self.delays = tuple(int(d) for d in delays)
        self.depth = max(self.delays) if self.delays else 0
        self._initial = np.array(initial, dtype=float)
        self._idx = np.arange(len(self.delays))
        self.reset()

    def reset(self) -> None:
        # sent[-j] is the command sent j periods before the one being pushed
        self._sent = [self._initial.copy() for _ in range(self.depth)]

    def push(self, u: np.ndarray) -> np.ndarray:
        """Send the command u(k); returns what reaches the actuators now (u(k - K) per actuator)."""
        if self.depth == 0:
            return u
        hist = self._sent + [np.asarray(u, dtype=float)]
        out = np.array([hist[-1 - d][a] for a, d in enumerate(self.delays)])
        self._sent = hist[1:]
        return out

    def in_flight(self) -> list[np.ndarray]:
        """The last ``depth`` commands sent, oldest first (the ones not all delivered yet)."""
        return [c.copy() for c in self._sent]


def saturate(u, u_prev, limits: ActuatorLimits, Ts: float) -> np.ndarray:
    """Physical limits: steer rate (relative to the previous actuator output), then every magnitude
    (``ActuatorLimits.saturate``)."""
    return limits.saturate(u, u_prev, Ts)


def check_sampling_time(controller, Ts: float) -> None:
    """A controller designed for another sampling time than the scenario's is a user error."""
    c_Ts = getattr(controller, "Ts", None)
    if c_Ts is not None and not math.isclose(float(c_Ts), Ts, rel_tol=1e-12, abs_tol=0.0):
        name = getattr(controller, "name", type(controller).__name__)
        raise UserInputError(f"controller {name!r} has Ts = {float(c_Ts):g} s but the scenario has "
                             f"Ts = {Ts:g} s: build the controller with the scenario's Ts")


def check_layout(controller, scenario: Scenario) -> None:
    """A controller built for another steer layout than the scenario's car (it would command a rear
    steer the car has not, or leave one unused) is a user error."""
    veh = getattr(controller, "vehicle", None)
    layout = getattr(veh, "layout", None)
    if layout is not None and layout != scenario.vehicle.layout:
        name = getattr(controller, "name", type(controller).__name__)
        raise UserInputError(f"controller {name!r} was built for the {layout!r} layout but the scenario's car has "
                             f"{scenario.vehicle.layout!r}: build it with the scenario's vehicle "
                             "(scenario.design_vehicle)")


def _noise(sensors) -> _Noise | None:
    if not sensors.any:
        return None
    return _Noise(rng=np.random.default_rng(sensors.seed),
                  x_std=np.array([sensors.beta, sensors.gamma, sensors.alpha, sensors.alpha] + [sensors.kappa] * 4),
                  speed=sensors.speed, acceleration=sensors.acceleration)


def _drive(scenario: Scenario, t: float, s: np.ndarray) -> Drive:
    mu4 = scenario.mu(t)
    return Drive(mu4=mu4, mu=float(mu4.mean()), delta_driver=scenario.driver_steer(t, s),
                 v_ref=scenario.target_speed(t))


def _faults_at(scenario: Scenario, t: float, held: dict[tuple[int, int], float],
               u_act_prev: np.ndarray) -> tuple[ActuatorFault, int]:
    """The fault at t and the true mode.  A 'stuck' event without a value holds each of its
    actuators at its output when the event began (kept in ``held``, keyed by event and actuator)."""
    sched = scenario.faults.schedule
    for i, e in enumerate(sched.events):
        if e.kind == "stuck" and e.value is None and e.active(t):
            for a in e.actuators:
                held.setdefault((i, a), float(u_act_prev[a]))
    held_now = {a: v for (i, a), v in held.items() if sched.events[i].active(t)}
    fault = sched.fault_at(t, held_now)
    return fault, scenario.faults.true_mode(t, fault)


def sense(plant: PlantProtocol, s: np.ndarray, u_act_prev: np.ndarray, mu4: np.ndarray,
          noise: _Noise | None) -> Sensed:
    """The measured state, speed and what an IMU reads at t_k; with noise, what the controller
    sees is drawn from ``noise.rng`` (8 states, then speed, then ax and ay)."""
    x = plant.measure(s, u_act_prev)
    v = float(s[IVX])
    ax, ay = plant.accelerations(s, u_act_prev, mu4)
    if noise is None:
        return Sensed(x, v, float(ax), float(ay), x, v, float(ax), float(ay), noisy=False)
    x_m = x + noise.rng.standard_normal(8) * noise.x_std
    v_m = v + noise.rng.standard_normal() * noise.speed
    ax_m, ay_m = (float(ax), float(ay)) + noise.rng.standard_normal(2) * noise.acceleration
    return Sensed(x, v, float(ax), float(ay), x_m, float(v_m), float(ax_m), float(ay_m), noisy=True)


def _reference(drive: Drive, sensed: Sensed, mp: ModelParams, scenario: Scenario, cfg: LoopConfig,
               mu: float | None = None) -> np.ndarray:
    """R_r(k) from the driver's steer, the measured speed and the friction the controller is told
    (``mu``; None: the road's)."""
    veh = scenario.vehicle
    return reference(drive.delta_driver, sensed.v_m, drive.v_ref, drive.mu if mu is None else mu, mp, veh.body,
                     cfg.reference, veh.tyre)


def control(controller: Controller, obs: Observation, u_hold: np.ndarray) -> Control:
    """One controller step, timed; a command that is not six finite numbers holds ``u_hold``
    (the last command used)."""
    t0 = time.perf_counter()
    cmd = controller.step(obs)
    us = (time.perf_counter() - t0) * 1e6
    u = np.asarray(cmd.u, dtype=float)
    invalid = u.shape != (6,) or not np.all(np.isfinite(u))
    if invalid:
        u = u_hold.copy()
    return Control(cmd=cmd, u=u, invalid=bool(invalid), us=us)


def actuate(fault: ActuatorFault, u_cmd: np.ndarray, u_act_prev: np.ndarray, limits: ActuatorLimits,
            Ts: float) -> np.ndarray:
    """What the actuators deliver: the faults (eq. 9), then the physical limits."""
    return saturate(fault.apply(u_cmd), u_act_prev, limits, Ts)


def record(k: int, t: float, s: np.ndarray, drive: Drive, sensed: Sensed, ref: np.ndarray, fz,
           ctrl: Control, u_act: np.ndarray, fault: ActuatorFault, mode: int,
           state_names: tuple[str, ...] = PLANT_STATE_NAMES) -> dict[str, float]:
    """One row of the trajectory record (the state at t_k, before the plant step; its entries
    named by ``state_names``, the plant's)."""
    row: dict[str, float] = {"k": k, "t": t}
    row.update(zip(state_names, s))
    row.update(zip(STATE_NAMES, sensed.x))
    row.update(zip(REF_NAMES, ref))
    row.update({"v": sensed.v, "v_ref": drive.v_ref, "delta_driver": drive.delta_driver, "mu": drive.mu,
                "mu_left": float(drive.mu4[0]), "mu_right": float(drive.mu4[1]),
                "ax": sensed.ax, "ay": sensed.ay})
    if sensed.noisy:
        row.update({f"meas_{n}": float(val) for n, val in zip(STATE_NAMES, sensed.x_m)})
        row.update({"meas_v": sensed.v_m, "meas_ax": sensed.ax_m, "meas_ay": sensed.ay_m})
    if sensed.readings is not None:
        row.update(sensed.readings.flat())
    if sensed.estimate is not None:
        e = sensed.estimate
        row.update({"se_ay_bias": e.ay_bias, "se_rejected": float(e.rejected),
                    "se_sigma_beta": e.sigma_beta})
    row.update({f"Fz_{w}": f for w, f in zip(WHEELS, fz)})
    row.update(zip(CMD_NAMES, ctrl.u))
    row.update(zip(ACT_NAMES, u_act))
    row.update({f"sigma_{a}": sg for a, sg in zip(ACTUATORS, fault.sigma)})
    row.update({f"du_{a}": dl for a, dl in zip(ACTUATORS, fault.delta)})
    row.update({"true_mode": mode, "ctrl_status": ctrl.cmd.status, "cmd_invalid": float(ctrl.invalid),
                "ctrl_us": ctrl.us})
    row.update(ctrl.cmd.info)
    return row


def _divergence(s: np.ndarray, cfg: LoopConfig) -> str:
    """Why the run must stop after reaching plant state ``s``, or "" if it goes on."""
    if not np.all(np.isfinite(s)):
        return "plant state not finite"
    if abs(math.atan2(s[4], max(s[IVX], 0.1))) > cfg.divergence_sideslip:
        return f"|sideslip| above {math.degrees(cfg.divergence_sideslip):g} deg"
    if abs(s[IGAMMA]) > cfg.divergence_yaw_rate:
        return f"|yaw rate| above {cfg.divergence_yaw_rate:g} rad/s"
    return ""


def build_plant(scenario: Scenario, config: LoopConfig | None = None) -> PlantProtocol:
    """The scenario's plant: the FMU of its ``[plant]`` table, or mmftc's 8DOF plant."""
    cfg = config or LoopConfig()
    spec = getattr(scenario.spec, "plant", None)
    if spec is not None and spec.fmu is not None:
        from mmftc.sim.fmuplant import FMUPlant
        return FMUPlant.from_scenario(scenario)
    if spec is not None and spec.plant_kind == "commonroad-mb":
        from mmftc.vehicle.commonroad import CommonRoadMBPlant
        return CommonRoadMBPlant(spec.commonroad_vehicle, spec.steer_time_constant or 0.02)
    return Plant(scenario.vehicle, cfg.plant)


class ClosedLoop:
    """One run of the closed loop, one control period at a time::

        loop = ClosedLoop(scenario)             # or plant=any plant of mmftc.vehicle.protocol
        while not loop.done:
            obs = loop.observe()                # the scenario at t_k, sense, reference
            loop.advance(control(controller, obs, loop.u_cmd_prev))   # actuate, record, integrate
        traj = loop.trajectory(controller)

    ``simulate`` is exactly this loop.
    """

    def __init__(self, scenario: Scenario, config: LoopConfig | None = None,
                 plant: PlantProtocol | None = None):
        self.scenario = scenario
        self.config = config or LoopConfig()
        self.plant = plant if plant is not None else build_plant(scenario, self.config)
        check_plant(self.plant)
        self._mp_cache: dict[float, ModelParams] = {}
        self.reset()

    def reset(self) -> None:
        """Back to t = 0: the plant's initial state, the speed-hold torques as the last actuator
        output, the scenario's driver and sensor noise started again, an empty record."""
        sc = self.scenario
        self.s = self.plant.initial_state(sc.initial_speed)
        self.u_act_prev = np.zeros(6)
        hold = getattr(self.plant, "speed_hold_torques", None)     # a plant that knows its own (protocol.py)
        self.u_act_prev[2:] = (hold(sc.initial_speed) if callable(hold)
                               else speed_hold_torques(sc.initial_speed, sc.target_speed(0.0), sc.vehicle))
        self.u_cmd_prev = np.zeros(6)
        self.delay = DelayLine(sc.delay_steps, self.u_act_prev)
        """The actuation delay (``[actuators]``): what reaches the actuators of each command sent."""
        self.held: dict[tuple[int, int], float] = {}
        sc.reset()
        self.noise = _noise(sc.spec.sensors)
        self.production = Production(sc, self.plant) if sc.spec.sensors.production else None
        """The production sensors and the state estimator (None: ideal sensors)."""
        self.rows: list[dict[str, float]] = []
        self.k = 0
        self.reason = ""
        self.t_div: float | None = None
        self._now: Observed | None = None
        """The last ``observe``'s findings, until ``advance`` applies the step to them."""
        self.sensed: Sensed | None = None
        """The last ``observe``'s true and measured quantities (and ``ref``, ``true_mode``)."""
        self.ref: np.ndarray | None = None
        self.true_mode: int | None = None

    @property
    def n_steps(self) -> int:
        return self.scenario.n_steps

    @property
    def done(self) -> bool:
        """True once the scenario's steps are run or the vehicle spun."""
        return bool(self.reason) or self.k >= self.scenario.n_steps

    def observe(self) -> Observation:
        """What the controller sees at t_k (the scenario, the faults, the sensors, R_r(k))."""
        sc, k = self.scenario, self.k
        t = k * sc.Ts
        drive = _drive(sc, t, self.s)
        mu_c = drive.mu if self.production is None else self.production.mu   # what the controller is told
        mp = self._mp_cache.get(mu_c)
        if mp is None:
            mp = self._mp_cache[mu_c] = ModelParams.from_vehicle(sc.vehicle, mu=mu_c)
        fault, mode = _faults_at(sc, t, self.held, self.u_act_prev)
        sensed = sense(self.plant, self.s, self.u_act_prev, drive.mu4, self.noise)
        if self.production is not None:
            sensed = self.production.sense(t, self.s, sensed, self.u_act_prev)
        ref = _reference(drive, sensed, mp, sc, self.config, mu_c)
        obs = Observation(k=k, t=t, x=sensed.x_m, ref=ref, v=sensed.v_m, v_ref=drive.v_ref,
                          delta_driver=drive.delta_driver, mu=mu_c, u_prev=self.u_cmd_prev.copy(),
                          mu_wheels=None if self.production is not None or drive.mu4.min() == drive.mu4.max()
                          else drive.mu4.copy(),
                          ax=sensed.ax_m, ay=sensed.ay_m, mode_signal=mode, fault_signal=fault,
                          noise_scale=None if self.production is None else self.production.sensors.noise_scale,
                          x_noise_std=None if self.noise is None or self.production is not None else self.noise.x_std)
        self._now = Observed(t, drive, fault, mode, sensed, ref)
        self.sensed, self.ref, self.true_mode = sensed, ref, mode
        return obs

    def advance(self, ctrl: Control) -> str:
        """Apply the control step taken on the last ``observe``: the actuators (faults, limits),
        one record row, the plant over Ts; returns why the run must stop ("" if it goes on)."""
        if self._now is None:
            raise RuntimeError("ClosedLoop.advance before observe")
        t, drive, fault, mode, sensed, ref = self._now
        self._now = None
        sc = self.scenario
        u_act = actuate(fault, self.delay.push(ctrl.u), self.u_act_prev, sc.vehicle.limits, sc.Ts)
        if self.production is not None:
            self.production.after_actuation(self.s, u_act, drive.mu4)
        self.rows.append(record(self.k, t, self.s, drive, sensed, ref, self.plant.vertical_loads(self.s),
                                ctrl, u_act, fault, mode, self.plant.state_names))
        self.s = self.plant.step(self.s, u_act, drive.mu4, sc.Ts)
        self.u_act_prev, self.u_cmd_prev = u_act, ctrl.u
        self.k += 1
        self.reason = getattr(self.plant, "failure", "") or _divergence(self.s, self.config)
        if self.reason:
            self.t_div = self.k * sc.Ts
        return self.reason

    def trajectory(self, controller) -> Trajectory:
        """The record so far, with its metadata."""
        meta = _meta(self.scenario, controller, self.scenario.n_steps, len(self.rows), self.reason, self.t_div)
        if not isinstance(self.plant, Plant):
            meta["plant"] = getattr(self.plant, "name", type(self.plant).__name__)
        return Trajectory.from_rows(self.rows, meta)


def simulate(scenario: Scenario, controller: Controller, config: LoopConfig | None = None,
             progress: Callable[[int, int], None] | None = None,
             plant: PlantProtocol | None = None) -> Trajectory:
    """Run ``controller`` on ``scenario`` and return the trajectory record.

    ``plant``: any plant of the plant protocol (``mmftc.vehicle.protocol``); by default the
    scenario's (its ``[plant]`` table's FMU, else mmftc's 8DOF plant with ``config.plant``)."""
    _check_arguments(scenario, controller, config)
    check_sampling_time(controller, scenario.Ts)
    check_layout(controller, scenario)
    loop = ClosedLoop(scenario, config, plant)
    controller.reset()
    n = scenario.n_steps
    while not loop.done:
        obs = loop.observe()
        loop.advance(control(controller, obs, loop.u_cmd_prev))
        if progress is not None:
            progress(loop.k, n)
    return loop.trajectory(controller)


def _check_arguments(scenario, controller, config) -> None:
    """Clear errors for arguments of the wrong kind (a name where an object is wanted)."""
    if not isinstance(scenario, Scenario):
        hint = " (load it with mmftc.load_scenario(name))" if isinstance(scenario, str) else ""
        raise TypeError(f"simulate(scenario, controller): scenario must be a Scenario, not "
                        f"{type(scenario).__name__}{hint}")
    if not callable(getattr(controller, "step", None)) or not callable(getattr(controller, "reset", None)):
        hint = (f" (build it with mmftc.make_controller({controller!r}, scenario.vehicle, scenario.Ts))"
                if isinstance(controller, str) else "")
        raise TypeError(f"simulate(scenario, controller): controller must be a controller (with step() and "
                        f"reset()), not {type(controller).__name__}{hint}")
    if config is not None and not isinstance(config, LoopConfig):
        raise TypeError(f"simulate(..., config): a LoopConfig or None, not {type(config).__name__}")


def _meta(scenario: Scenario, controller, n_planned: int, n_run: int, reason: str, t_div) -> dict:
    veh = scenario.vehicle
    return {
        "mmftc_version": __version__,
        "scenario": scenario.name,
        "scenario_source": scenario.source,
        "controller": getattr(controller, "name", type(controller).__name__),
        "Ts": scenario.Ts,
        "steps_planned": n_planned,
        "steps_run": n_run,
        "diverged": bool(reason),
        "divergence_reason": reason,
        "divergence_time": t_div,
        "vehicle": veh.name,
        "layout": veh.layout,
        "controller_vehicle": scenario.design_vehicle.name,
        "surface": veh.tyre.name,
        "torque_max": veh.limits.torque_max,
        "steer_front_max": veh.limits.steer_front_max,
        "steer_rear_max": veh.limits.steer_rear_max,
        "slip_ratio_limit": veh.stability.slip_ratio,
        "slip_angle_front_limit": veh.stability.slip_angle_front,
        "slip_angle_rear_limit": veh.stability.slip_angle_rear,
        "sideslip_limit": veh.stability.sideslip,
        "mode_switch_times": scenario.faults.modes.switch_times if scenario.faults.modes else [],
        **_delay_meta(scenario, controller),
        **({"sensors": "production", "mu_assumed": scenario.mu_assumed} if scenario.spec.sensors.production else {}),
    }


def _delay_meta(scenario: Scenario, controller) -> dict:
    """The actuation delay of the run and the one the controller compensates, where either is not
    zero (a run without delay has the metadata it had before delays existed)."""
    plant = tuple(scenario.delay_steps)
    ctrl = getattr(controller, "delay_steps", None)
    ctrl = tuple(ctrl) if isinstance(ctrl, (tuple, list)) else ctrl
    if not any(plant) and not ctrl:
        return {}
    out: dict = {"delay_steps": plant[0] if len(set(plant)) == 1 else list(plant)}
    if ctrl is not None:
        out["controller_delay_steps"] = list(ctrl) if isinstance(ctrl, tuple) else ctrl
        out["delay_mismatch"] = (ctrl if isinstance(ctrl, tuple) else (ctrl,) * len(plant)) != plant
    return out
