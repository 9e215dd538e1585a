"""The closed loop as a Gymnasium environment (docs/interop.md).

One episode is one scenario: the agent gives the six actuator commands every Ts (or a
correction on top of a base controller's), mmftc's loop does the rest (faults, actuator
limits, the plant, the sensors, the reference model).

Observation (``OBS_NAMES``, float32, 28 entries): what every mmftc controller sees, in the
units of ``mmftc.control.base.Observation``: the measured state x (beta, gamma, alpha_f,
alpha_r, kappa x4), the reference R_r (8), v, v_ref, delta_driver, mu, the last command
u_prev (6) and ax, ay — clipped to the bounds of ``observation_space``.

Action (float32, 6 entries in [-1, 1]), ``action_mode``:

- ``"direct"``: u = a * u_max (u_max: the steer angle and torque limits of the vehicle);
- ``"correction"``: u = clip(u_base + correction_scale * a * u_max, -u_max, u_max), where
  u_base is the base controller's command (``base_controller``, default ``mmftcs``); a = 0
  runs the base controller unchanged.

Reward, each step, on the true state the action led to (the next sample)::

    r = -min(cost_cap, w_track ((gamma - gamma_r) / 0.05 rad/s)^2
                      + w_beta (beta / beta_lim)^2
                      + w_slip mean_i (max(0, |kappa_i| - kappa_lim) / kappa_lim)^2)

with beta_lim and kappa_lim the vehicle's stability limits (``mmftc vehicle``), w_* = 1 and
cost_cap = 10 by default; a spin (the loop's divergence check: |beta| above 30 deg, |gamma|
above 3 rad/s, or a state that is not finite) ends the episode (``terminated``) with
``-spin_penalty`` (100).  The end of the scenario is ``truncated``.

Seeding: ``reset(seed=s)`` seeds the environment's generator; with ``family`` the episode's
scenario (its manoeuvre, speed, friction and fault) is drawn from the campaign family with it,
so two resets with the same seed give the same episode.
"""

from __future__ import annotations

import dataclasses

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mmftc.control.base import Command, Status
from mmftc.params import ACTUATORS, STATE_NAMES
from mmftc.sim.loop import REF_NAMES, ClosedLoop, Control, control

OBS_NAMES: tuple[str, ...] = (tuple(STATE_NAMES) + tuple(REF_NAMES)
                              + ("v", "v_ref", "delta_driver", "mu")
                              + tuple(f"u_prev_{a}" for a in ACTUATORS) + ("ax", "ay"))
_HALF_PI = math.pi / 2
_X_BOUND = np.array([_HALF_PI, 10.0, _HALF_PI, _HALF_PI, 100.0, 100.0, 100.0, 100.0])

DEFAULT_SCENARIO = "step-steer-20"
DEFAULT_FAMILY: dict = {
    "name": "faults",
    "scenarios": ["step-steer-20"],
    "speed": [15.0, 20.0, 25.0],
    "mu": [0.6, 1.0],
    "duration": 4.0,
    "faults": [
        {"kind": "none"},
        {"kind": "mode", "mode": [1, 2, 3, 4, 5, 6, 7], "onset": [1.0, 2.0]},
        {"kind": "stuck", "actuators": ["T_fl", "T_rr", "delta_f"], "magnitude": ["held"], "onset": [1.5]},
        {"kind": "loss_of_effectiveness", "actuators": ["T_fl", "delta_f"], "magnitude": [0.3], "onset": [1.0]},
    ],
}
"""The faults variant's family when none is given (a campaign family, docs/campaigns.md):
2 x 3 x (1 + 14 + 3 + 2) = 120 scenarios."""


def _family_scenarios(family, campaign) -> list[dict]:
    from mmftc.campaign.spec import CampaignSpec, expand, load_campaign_file
    folder: Path | str = "."
    if campaign is not None:
        spec, folder = load_campaign_file(campaign)
        fams = [f for f in spec.families if family is None or f.name == family]
        if not fams:
            from mmftc.errors import UnknownNameError
            raise UnknownNameError("campaign family", family, [f.name for f in spec.families])
        fam = fams[0].model_dump()
    else:
        fam = dict(DEFAULT_FAMILY if family in (None, True, "default") else family)
    spec = CampaignSpec.model_validate({"name": "env", "controllers": ["passive"], "families": [fam]})
    return [r.scenario for r in expand(spec, folder)]


class FaultTolerantVehicleEnv(gym.Env):
    """mmftc's closed loop, one control period per step (see the module's text)."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: str = DEFAULT_SCENARIO, action_mode: str = "direct",
                 base_controller: str = "mmftcs", base_params: dict | None = None,
                 correction_scale: float = 0.1, family=None, campaign: str | None = None,
                 duration: float | None = None, w_track: float = 1.0, w_beta: float = 1.0,
                 w_slip: float = 1.0, cost_cap: float = 10.0, spin_penalty: float = 100.0,
                 render_mode: str | None = None):
        from mmftc.errors import UserInputError
        from mmftc.sim.scenario import load_scenario

        if action_mode not in ("direct", "correction"):
            raise UserInputError(f"action_mode = {action_mode!r} is not allowed: must be 'direct' or 'correction'")
        if not (math.isfinite(correction_scale) and correction_scale > 0):
            raise UserInputError(f"correction_scale = {correction_scale!r} is not allowed: must be > 0")
        self.render_mode = render_mode
        self.action_mode = action_mode
        self.base_name = base_controller
        self.base_params = dict(base_params or {})
        self.correction_scale = float(correction_scale)
        self.weights = (float(w_track), float(w_beta), float(w_slip))
        self.cost_cap, self.spin_penalty = float(cost_cap), float(spin_penalty)
        self._duration = duration
        if family is not None or campaign is not None:
            self._pool = _family_scenarios(family, campaign)
            self._fixed = None
        else:
            self._pool = None
            self._fixed = self._shorten(load_scenario(scenario))
        first = self._fixed if self._fixed is not None else self._make(0)
        self._scenario = first
        u_max = np.asarray(first.vehicle.limits.u_max, dtype=float)
        self._u_max = u_max
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        lim = np.concatenate([_X_BOUND, _X_BOUND, [100.0, 100.0, _HALF_PI, 2.0], u_max, [50.0, 50.0]])
        low = -lim.copy()
        low[[16, 17, 19]] = 0.0     # v, v_ref, mu are not negative
        self.observation_space = spaces.Box(low.astype(np.float32), lim.astype(np.float32), dtype=np.float32)
        self._base = None
        self._base_key = None
        self._loop = None
        self.observation = None
        """The last mmftc ``Observation`` (for a policy that is an mmftc controller)."""

    # ------------------------------------------------------------------
    def _shorten(self, sc):
        if self._duration is None:
            return sc
        return dataclasses.replace(sc, spec=sc.spec.model_copy(update={"duration": float(self._duration),
                                                                       "steps": None}))

    def _make(self, i: int):
        from mmftc.sim.scenario import parse_scenario
        return self._shorten(parse_scenario(self._pool[i], f"family scenario {i}"))

    def _base_controller(self, sc):
        from mmftc.sim.build import controller_for
        key = (sc.design_vehicle, sc.Ts)
        if self._base is None or self._base_key != key:
            self._base = controller_for(self.base_name, sc, **self.base_params)
            self._base_key = key
        return self._base

    def _obs_vector(self, obs) -> np.ndarray:
        v = np.concatenate([obs.x, obs.ref, [obs.v, obs.v_ref, obs.delta_driver, obs.mu], obs.u_prev,
                            [obs.ax, obs.ay]])
        v = np.nan_to_num(v, nan=0.0, posinf=1e6, neginf=-1e6)
        return np.clip(v, self.observation_space.low, self.observation_space.high).astype(np.float32)

    def _cost(self) -> tuple[float, dict]:
        x, ref = self._loop.sensed.x, self._loop.ref
        st = self._scenario.vehicle.stability
        e_gamma = float(x[1] - ref[1])
        kappa_excess = np.maximum(0.0, np.abs(x[4:8]) - st.slip_ratio) / st.slip_ratio
        terms = {"tracking": (e_gamma / 0.05) ** 2, "sideslip": (float(x[0]) / st.sideslip) ** 2,
                 "slip": float(np.mean(kappa_excess ** 2))}
        w = self.weights
        cost = w[0] * terms["tracking"] + w[1] * terms["sideslip"] + w[2] * terms["slip"]
        return min(self.cost_cap, cost), {"yaw_rate_error": e_gamma, **terms}

    # ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self._pool is not None:
            idx = int(self.np_random.integers(len(self._pool)))
            if options and "scenario_index" in options:
                idx = int(options["scenario_index"]) % len(self._pool)
            self._scenario = self._make(idx)
        else:
            idx = None
        self._loop = ClosedLoop(self._scenario)
        if self.action_mode == "correction":
            self._base_controller(self._scenario).reset()
        self.observation = self._loop.observe()
        info = {"t": 0.0, "scenario": self._scenario.name, "true_mode": self._loop.true_mode}
        if idx is not None:
            info["scenario_index"] = idx
        return self._obs_vector(self.observation), info

    def step(self, action):
        if self._loop is None:
            raise RuntimeError("call reset() before step()")
        a = np.clip(np.asarray(action, dtype=float).reshape(6), -1.0, 1.0)
        obs = self.observation
        if self.action_mode == "direct":
            u = a * self._u_max
            ctrl = Control(cmd=Command(u=u, status=Status.OK), u=u, invalid=False, us=0.0)
        else:
            base = control(self._base_controller(self._scenario), obs, self._loop.u_cmd_prev)
            u = np.clip(base.u + self.correction_scale * a * self._u_max, -self._u_max, self._u_max)
            ctrl = Control(cmd=base.cmd, u=u, invalid=base.invalid, us=base.us)
        reason = self._loop.advance(ctrl)
        terminated = bool(reason)
        truncated = (not terminated) and self._loop.k >= self._loop.n_steps
        info = {"t": self._loop.k * self._scenario.Ts, "u": u.copy()}
        if terminated:
            reward = -self.spin_penalty
            info["divergence_reason"] = reason
            return self._obs_vector(obs), float(reward), True, False, info
        self.observation = self._loop.observe()
        cost, terms = self._cost()
        info.update(terms, true_mode=self._loop.true_mode)
        return self._obs_vector(self.observation), float(-cost), False, bool(truncated), info

    def trajectory(self):
        """The episode's record so far (a ``Trajectory``, as ``simulate`` returns)."""
        return self._loop.trajectory(self._base if self.action_mode == "correction" else _Agent())

    def close(self):
        self._loop = None


class _Agent:
    name = "agent"
