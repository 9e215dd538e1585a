"""The closed loop (DESIGN.md §1) and its record.

One control step, every Ts::

    scenario(t)         -> driver steer, target speed, road friction, faults
    plant state (truth) -> measure -> x(k), v
    reference model     -> R_r(k)
    controller.step     -> command u(k)                       (any registered controller)
    actuator faults     -> u_act = sigma u + Delta_u          (eq. 9)
    physical limits     -> steer rate and angle, motor torque
    plant               -> integrate the 8DOF model over Ts
    record one row

A command that is not finite never reaches the plant: the previous command is
held and the row is flagged (``cmd_invalid``).  A run stops early, marked
diverged, if the plant state stops being finite or the vehicle spins (|beta|
above ``LoopConfig.divergence_sideslip``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mmftc._version import __version__
from mmftc.control.base import Controller, Observation
from mmftc.params import ACTUATORS, STATE_NAMES, WHEELS, ActuatorLimits
from mmftc.sim.scenario import Scenario
from mmftc.sim.trajectory import Trajectory
from mmftc.vehicle.model import ModelParams
from mmftc.vehicle.plant import IGAMMA, IVX, PLANT_STATE_NAMES, Plant, PlantConfig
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


def saturate(u, u_prev, limits: ActuatorLimits, Ts: float) -> np.ndarray:
    """Physical limits: steer rate (relative to the previous actuator output), then every magnitude."""
    u = np.asarray(u, dtype=float).copy()
    rate = np.asarray(limits.rate_max)
    step = rate * Ts
    finite = np.isfinite(step)
    u[finite] = np.clip(u[finite], u_prev[finite] - step[finite], u_prev[finite] + step[finite])
    umax = np.asarray(limits.u_max)
    return np.clip(u, -umax, umax)


def simulate(scenario: Scenario, controller: Controller, config: LoopConfig | None = None,
             progress: Callable[[int, int], None] | None = None) -> Trajectory:
    """Run ``controller`` on ``scenario`` and return the trajectory record."""
    cfg = config or LoopConfig()
    veh = scenario.vehicle
    plant = Plant(veh, cfg.plant)
    Ts, n = scenario.Ts, scenario.n_steps
    sched = scenario.faults.schedule
    mp_cache: dict[float, ModelParams] = {}

    s = plant.initial_state(scenario.initial_speed)
    u_act_prev = np.zeros(6)
    u_act_prev[2:] = speed_hold_torques(scenario.initial_speed, scenario.target_speed(0.0), veh)
    u_cmd_prev = np.zeros(6)
    held: dict[tuple[int, int], float] = {}
    controller.reset()
    scenario.reset()
    sensors = scenario.spec.sensors
    rng = np.random.default_rng(sensors.seed) if sensors.any else None
    x_std = np.array([sensors.beta, sensors.gamma, sensors.alpha, sensors.alpha] + [sensors.kappa] * 4)
    rows: list[dict[str, float]] = []
    diverged, reason, t_div = False, "", None

    for k in range(n):
        t = k * Ts
        mu4 = scenario.mu(t)
        mu = float(mu4.mean())
        mp = mp_cache.get(mu)
        if mp is None:
            mp = mp_cache[mu] = ModelParams.from_vehicle(veh, mu=mu)
        d_drv = scenario.driver_steer(t, s)
        v_ref = scenario.target_speed(t)
        for i, e in enumerate(sched.events):
            if e.kind == "stuck" and e.value is None and e.active(t):
                for a in e.actuators:
                    held.setdefault((i, a), float(u_act_prev[a]))
        held_now = {a: v_ for (i, a), v_ in held.items() if sched.events[i].active(t)}
        fault = sched.fault_at(t, held_now)
        mode = scenario.faults.true_mode(t, fault)

        x = plant.measure(s, u_act_prev)
        v = float(s[IVX])
        ax, ay = plant.accelerations(s, u_act_prev, mu4)   # what an IMU reads at t_k
        if rng is not None:      # the controller sees noisy sensors; the record keeps the truth too
            x_m = x + rng.standard_normal(8) * x_std
            v_m = v + rng.standard_normal() * sensors.speed
            ax_m, ay_m = (float(ax), float(ay)) + rng.standard_normal(2) * sensors.acceleration
        else:
            x_m, v_m, ax_m, ay_m = x, v, float(ax), float(ay)
        ref = reference(d_drv, v_m, v_ref, mu, mp, veh.body, cfg.reference, veh.tyre)
        obs = Observation(k=k, t=t, x=x_m, ref=ref, v=float(v_m), v_ref=v_ref, delta_driver=d_drv,
                          mu=mu, u_prev=u_cmd_prev.copy(), ax=float(ax_m), ay=float(ay_m),
                          mode_signal=mode)
        t0 = time.perf_counter()
        cmd = controller.step(obs)
        ctrl_us = (time.perf_counter() - t0) * 1e6
        u_cmd = np.asarray(cmd.u, dtype=float)
        invalid = u_cmd.shape != (6,) or not np.all(np.isfinite(u_cmd))
        if invalid:
            u_cmd = u_cmd_prev.copy()
        u_act = saturate(fault.apply(u_cmd), u_act_prev, veh.limits, Ts)
        fz = plant.vertical_loads(s)

        row: dict[str, float] = {"k": k, "t": t}
        row.update(zip(PLANT_STATE_NAMES, s))
        row.update(zip(STATE_NAMES, x))
        row.update(zip(REF_NAMES, ref))
        row.update({"v": v, "v_ref": v_ref, "delta_driver": d_drv, "mu": mu,
                    "mu_left": float(mu4[0]), "mu_right": float(mu4[1]), "ax": float(ax), "ay": float(ay)})
        if rng is not None:
            row.update({f"meas_{n}": float(val) for n, val in zip(STATE_NAMES, x_m)})
            row.update({"meas_v": float(v_m), "meas_ax": float(ax_m), "meas_ay": float(ay_m)})
        row.update({f"Fz_{w}": f for w, f in zip(WHEELS, fz)})
        row.update(zip(CMD_NAMES, u_cmd))
        row.update(zip(ACT_NAMES, u_act))
        row.update({f"sigma_{a}": sg for a, sg in zip(ACTUATORS, fault.sigma)})
        row.update({f"du_{a}": dl for a, dl in zip(ACTUATORS, fault.delta)})
        row.update({"true_mode": mode, "ctrl_status": cmd.status, "cmd_invalid": float(invalid),
                    "ctrl_us": ctrl_us})
        row.update(cmd.info)
        rows.append(row)

        s = plant.step(s, u_act, mu4, Ts)
        u_act_prev, u_cmd_prev = u_act, u_cmd
        if progress is not None:
            progress(k + 1, n)
        if not np.all(np.isfinite(s)):
            diverged, reason = True, "plant state not finite"
        elif abs(math.atan2(s[4], max(s[IVX], 0.1))) > cfg.divergence_sideslip:
            diverged, reason = True, f"|sideslip| above {math.degrees(cfg.divergence_sideslip):g} deg"
        elif abs(s[IGAMMA]) > cfg.divergence_yaw_rate:
            diverged, reason = True, f"|yaw rate| above {cfg.divergence_yaw_rate:g} rad/s"
        if diverged:
            t_div = (k + 1) * Ts
            break

    meta = {
        "mmftc_version": __version__,
        "scenario": scenario.name,
        "scenario_source": scenario.source,
        "controller": getattr(controller, "name", type(controller).__name__),
        "Ts": Ts,
        "steps_planned": n,
        "steps_run": len(rows),
        "diverged": diverged,
        "divergence_reason": reason,
        "divergence_time": t_div,
        "vehicle": veh.name,
        "surface": veh.tyre.name,
        "torque_max": veh.limits.torque_max,
        "steer_front_max": veh.limits.steer_front_max,
        "steer_rear_max": veh.limits.steer_rear_max,
        "slip_ratio_limit": veh.stability.slip_ratio,
        "slip_angle_front_limit": veh.stability.slip_angle_front,
        "slip_angle_rear_limit": veh.stability.slip_angle_rear,
        "sideslip_limit": veh.stability.sideslip,
        "mode_switch_times": scenario.faults.modes.switch_times if scenario.faults.modes else [],
    }
    return Trajectory.from_rows(rows, meta)
