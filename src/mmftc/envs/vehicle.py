"""The closed loop as a Gymnasium environment (docs/interop.md).

One episode is one scenario: the agent gives the six actuator commands every Ts (or a
correction on top of a base controller's), mmftc's loop does the rest (faults, actuator
limits, the plant, the sensors, the reference model).

Observation (``OBS_NAMES``, float32, 28 entries): what every mmftc controller sees (the
``mmftc.control.base.Observation``: the measured state x (beta, gamma, alpha_f, alpha_r,
kappa x4), the reference R_r (8), v, v_ref, delta_driver, mu, the last command u_prev (6) and
ax, ay), each divided by its scale (``OBS_SCALES``, resolved for the env's vehicle by
``observation_scales``: the stability limits for the slip angles and slip ratios, the
actuator limits for the commands, 0.25 rad/s, 20 m/s, 0.05 rad, 1 and g for the rest), then
clipped to the finite bounds of ``observation_space`` (each at most ``OBS_BOUND`` = 100 in
magnitude).  The values in mmftc's units, unscaled and unclipped, are ``info["obs_raw"]``.

Action (float32, 6 entries in [-1, 1]), ``action_mode``:

- ``"direct"``: u = a * u_max (u_max: the steer angle and torque limits of the vehicle);
- ``"correction"``: u = clip(u_base + correction_scale * a * u_max, -u_max, u_max), where
  u_base is the base controller's command (``base_controller``, default ``mmftcs``); a = 0
  runs the base controller unchanged.

An action outside [-1, 1] is clipped (``info["action_clipped"]``); an action that is not six
finite numbers (NaN, inf) is refused: ``step`` raises ValueError before anything reaches the
actuators, and the episode can go on from the same state.

Reward, each step, on the true state the action led to (the next sample)::

    r = -min(cost_cap, w_track ((gamma - gamma_r) / 0.05 rad/s)^2
                      + w_beta (beta / beta_lim)^2
                      + w_slip mean_i (max(0, |kappa_i| - kappa_lim) / kappa_lim)^2)

with beta_lim and kappa_lim the vehicle's stability limits (``mmftc vehicle``), w_* = 1 and
cost_cap = 10 by default; a spin (the loop's divergence check: |beta| above 30 deg, |gamma|
above 3 rad/s, or a state that is not finite) ends the episode (``terminated``) with
``-spin_penalty`` (100).  The end of the scenario is ``truncated``.

Every setting is checked when the environment is made and every reset option
(``RESET_OPTIONS``) when it is given: a bad one is a ``UserInputError`` (a ValueError) naming
it, its value and what is allowed.

Seeding: ``reset(seed=s)`` seeds the environment's generator; with ``family`` the episode's
scenario (its manoeuvre, speed, friction and fault) is drawn from the campaign family with it,
so two resets with the same seed give the same episode.

Rendering: ``render_mode="rgb_array"``: ``render()`` is an H x W x 3 uint8 bird's-eye frame
(``mmftc.envs.render``); ``render_mode=None``: ``render()`` is None.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mmftc.control.base import Command, Observation, Status
from mmftc.errors import UserInputError
from mmftc.params import ACTUATORS, STATE_NAMES
from mmftc.sim.loop import REF_NAMES, ClosedLoop, Control, control

OBS_NAMES: tuple[str, ...] = (tuple(STATE_NAMES) + tuple(REF_NAMES)
                              + ("v", "v_ref", "delta_driver", "mu")
                              + tuple(f"u_prev_{a}" for a in ACTUATORS) + ("ax", "ay"))
_HALF_PI = math.pi / 2
_X_BOUND = (_HALF_PI, 10.0, _HALF_PI, _HALF_PI, 100.0, 100.0, 100.0, 100.0)
_G = 9.81

_X_SCALES: tuple[float | str, ...] = ("stability.sideslip", 0.25, "stability.slip_angle_front",
                                      "stability.slip_angle_rear") + ("stability.slip_ratio",) * 4
OBS_SCALES: tuple[float | str, ...] = (
    _X_SCALES                                          # x: beta, gamma (rad/s), alpha_f, alpha_r, kappa x4
    + _X_SCALES                                        # R_r: the same quantities' references
    + (20.0, 20.0, 0.05, 1.0)                          # v, v_ref (m/s), delta_driver (rad), mu
    + ("limits.steer_front_max", "limits.steer_rear_max") + ("limits.torque_max",) * 4   # u_prev
    + (_G, _G))                                        # ax, ay (m/s^2)
"""What each observation entry (``OBS_NAMES``) is divided by: a number in mmftc's units, or a
vehicle limit by name (``observation_scales`` resolves them): the stability limits (5 deg of
sideslip and slip angle, 0.1 of slip ratio by default), 0.25 rad/s of yaw rate, 20 m/s,
0.05 rad (2.9 deg) of driver steer at the road wheel, a friction of 1, the steer and torque
limits for the last command (30 deg, 5 deg, 1000 N m), g for the accelerations."""

OBS_RAW_BOUND: tuple[float | None, ...] = (_X_BOUND + _X_BOUND + (100.0, 100.0, _HALF_PI, 2.0)
                                           + (None,) * 6 + (50.0, 50.0))
"""Each entry's bound in mmftc's units (|beta|, |alpha| <= pi/2, |gamma| <= 10 rad/s,
|kappa| <= 100, v <= 100 m/s, mu <= 2, |a| <= 50 m/s^2; None: the command's limit); the
scaled bound is this over the scale, at most ``OBS_BOUND``."""
OBS_BOUND = 100.0
"""The largest magnitude of any bound of ``observation_space`` (scaled units)."""
_NONNEGATIVE = (OBS_NAMES.index("v"), OBS_NAMES.index("v_ref"), OBS_NAMES.index("mu"))

RENDER_MODES: tuple[str, ...] = ("rgb_array",)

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

RESET_OPTIONS: dict[str, str] = {
    "scenario_index": "an integer 0..n-1: the family scenario to run (family variant only)",
    "duration": "a finite number > 0, s: this episode's length (at least Ts)",
    "w_track": "a finite number >= 0: this episode's tracking weight",
    "w_beta": "a finite number >= 0: this episode's sideslip weight",
    "w_slip": "a finite number >= 0: this episode's wheel-slip weight",
}
"""The options ``reset(options=...)`` takes; each holds for that episode only."""


@functools.cache
def default_episode_steps() -> tuple[int, int]:
    """The steps of an episode of each registered id made with its defaults: the default
    scenario's (step-steer-20: 6 s / 0.05 s = 120), the default family's (4 s / 0.05 s = 80);
    the registrations' ``max_episode_steps``."""
    from mmftc.sim.scenario import load_scenario
    fixed = load_scenario(DEFAULT_SCENARIO).n_steps
    ts = load_scenario(DEFAULT_FAMILY["scenarios"][0]).Ts
    return fixed, int(round(DEFAULT_FAMILY["duration"] / ts))


def observation_scales(vehicle) -> np.ndarray:
    """``OBS_SCALES`` for ``vehicle`` (a mmftc ``Vehicle``): 28 positive numbers."""
    out = []
    for s in OBS_SCALES:
        if isinstance(s, str):
            group, name = s.split(".")
            s = getattr(getattr(vehicle, group), name)
        out.append(float(s))
    return np.array(out)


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


def _number(what: str, value, low: float, strict: bool, unit: str = "", extra: str = "") -> float:
    """``value`` as a float, checked to be a finite number > (strict) or >= ``low``."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    v = float(value) if ok else math.nan
    if not (math.isfinite(v) and (v > low if strict else v >= low)):
        raise UserInputError(f"{what} = {value!r} is not allowed: must be a finite number "
                             f"{'>' if strict else '>='} {low:g}{unit}{extra}")
    return v


def _duration(what: str, value, Ts: float | None, extra: str = "") -> float:
    from mmftc.sim.scenario import MAX_DURATION, MAX_STEPS
    d = _number(what, value, 0.0, True, " (s)", extra)
    if d > MAX_DURATION or (Ts is not None and not 1 <= round(d / Ts) <= MAX_STEPS):
        lo = f"at least half of Ts = {Ts:g} s and " if Ts is not None else ""
        raise UserInputError(f"{what} = {value!r} is not allowed: must be {lo}at most {MAX_DURATION:g} s "
                             f"(and {MAX_STEPS} steps){extra}")
    return d


class FaultTolerantVehicleEnv(gym.Env):
    """mmftc's closed loop, one control period per step (see the module's text)."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 20}

    def __init__(self, scenario: str = DEFAULT_SCENARIO, action_mode: str = "direct",
                 base_controller: str = "mmftcs", base_params: dict | None = None,
                 correction_scale: float = 0.1, family=None, campaign: str | None = None,
                 duration: float | None = None, w_track: float = 1.0, w_beta: float = 1.0,
                 w_slip: float = 1.0, cost_cap: float = 10.0, spin_penalty: float = 100.0,
                 render_mode: str | None = None):
        from mmftc.control.registry import resolve_params
        from mmftc.sim.scenario import load_scenario

        if render_mode is not None and render_mode not in RENDER_MODES:
            raise UserInputError(f"render_mode = {render_mode!r} is not allowed: must be None or "
                                 + " or ".join(repr(m) for m in RENDER_MODES))
        if action_mode not in ("direct", "correction"):
            raise UserInputError(f"action_mode = {action_mode!r} is not allowed: must be 'direct' or 'correction'")
        self.correction_scale = _number("correction_scale", correction_scale, 0.0, True)
        if base_params is not None and not isinstance(base_params, Mapping):
            raise UserInputError(f"base_params = {base_params!r} is not allowed: must be a dict of the "
                                 f"base controller's parameters")
        if not isinstance(base_controller, str):
            raise UserInputError(f"base_controller = {base_controller!r} is not allowed: must be the name of a "
                                 f"registered controller ({', '.join(_controller_names())})")
        resolve_params(base_controller, dict(base_params or {}))   # unknown name / parameter: UserInputError
        self.weights = (_number("w_track", w_track, 0.0, False), _number("w_beta", w_beta, 0.0, False),
                        _number("w_slip", w_slip, 0.0, False))
        self.cost_cap = _number("cost_cap", cost_cap, 0.0, True)
        self.spin_penalty = _number("spin_penalty", spin_penalty, 0.0, False)
        if duration is not None:
            duration = _duration("duration", duration, None)
        self.render_mode = render_mode
        self.action_mode = action_mode
        self.base_name = base_controller
        self.base_params = dict(base_params or {})
        self._duration = duration
        if family is not None or campaign is not None:
            self._pool: list[dict] | None = _family_scenarios(family, campaign)
            self._original = None
        else:
            self._pool = None
            self._original = load_scenario(scenario)
        if duration is not None:     # now that Ts is known: at least one step
            ts = (self._original or self._make(0, None)).Ts
            self._duration = _duration("duration", duration, ts)
        first = self._make(0, self._duration)
        self._scenario = first
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / first.Ts}
        limits = first.vehicle.limits
        self._u_max = np.asarray(limits.u_max, dtype=float)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        self._obs_scale = observation_scales(first.vehicle)
        high = np.array([OBS_BOUND if b is None else min(OBS_BOUND, b / s)
                         for b, s in zip(OBS_RAW_BOUND, self._obs_scale)])
        high[[i for i, b in enumerate(OBS_RAW_BOUND) if b is None]] = 1.0     # u_prev / its limit
        low = -high
        low[list(_NONNEGATIVE)] = 0.0     # v, v_ref, mu are not negative
        self.observation_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self._low, self._high = self.observation_space.low.astype(float), self.observation_space.high.astype(float)
        self._episode_weights = self.weights
        self._base = None
        self._base_key = None
        self._loop: ClosedLoop | None = None
        self.observation: Observation | None = None
        """The last mmftc ``Observation`` (for a policy that is an mmftc controller)."""
        registered = default_episode_steps()[0 if self._pool is None else 1]
        if first.n_steps > registered:
            gym.logger.warn(f"an episode of this environment lasts {first.n_steps} steps, more than the "
                            f"registered max_episode_steps ({registered}): made with gym.make, the TimeLimit "
                            f"wrapper cuts it at {registered} unless you pass "
                            f"max_episode_steps={first.n_steps} (or -1)")

    # ------------------------------------------------------------------
    @property
    def obs_scales(self) -> np.ndarray:
        """What each observation entry is divided by (``OBS_SCALES`` for this env's vehicle)."""
        return self._obs_scale.copy()

    @property
    def n_scenarios(self) -> int | None:
        """How many scenarios the family variant draws from (``reset(options={"scenario_index": i})``,
        0 <= i < n_scenarios); None for the one-scenario variant."""
        return None if self._pool is None else len(self._pool)

    def _make(self, i: int, duration: float | None):
        """Scenario ``i`` of the family (or the one scenario), of ``duration`` if given."""
        if self._pool is None:
            sc = self._original
            assert sc is not None            # the one-scenario variant: __init__ loaded it
        else:
            from mmftc.sim.scenario import parse_scenario
            sc = parse_scenario(self._pool[i], f"family scenario {i}")
        if duration is None:
            return sc
        return dataclasses.replace(sc, spec=sc.spec.model_copy(update={"duration": float(duration),
                                                                       "steps": None}))

    def _base_controller(self, sc):
        from mmftc.sim.build import controller_for
        key = (sc.design_vehicle, sc.Ts)
        if self._base is None or self._base_key != key:
            self._base = controller_for(self.base_name, sc, **self.base_params)
            self._base_key = key
        return self._base

    def _obs_vector(self, obs) -> tuple[np.ndarray, np.ndarray]:
        """The observation (scaled, clipped, float32) and its raw values (mmftc's units)."""
        raw = np.concatenate([obs.x, obs.ref, [obs.v, obs.v_ref, obs.delta_driver, obs.mu], obs.u_prev,
                              [obs.ax, obs.ay]]).astype(float)
        v = np.nan_to_num(raw / self._obs_scale, nan=0.0, posinf=OBS_BOUND, neginf=-OBS_BOUND)
        return np.clip(v, self._low, self._high).astype(np.float32), raw

    def _cost(self) -> tuple[float, dict]:
        loop = self._loop                    # step()'s, after it observed: sensed and ref are set
        assert loop is not None and loop.sensed is not None and loop.ref is not None
        x, ref = loop.sensed.x, loop.ref
        st = self._scenario.vehicle.stability
        e_gamma = float(x[1] - ref[1])
        kappa_excess = np.maximum(0.0, np.abs(x[4:8]) - st.slip_ratio) / st.slip_ratio
        terms = {"tracking": (e_gamma / 0.05) ** 2, "sideslip": (float(x[0]) / st.sideslip) ** 2,
                 "slip": float(np.mean(kappa_excess ** 2))}
        w = self._episode_weights
        cost = w[0] * terms["tracking"] + w[1] * terms["sideslip"] + w[2] * terms["slip"]
        return min(self.cost_cap, cost), {"yaw_rate_error": e_gamma, **terms}

    def _check_options(self, options) -> dict:
        """The reset options, checked (``RESET_OPTIONS``)."""
        if options is None:
            return {}
        allowed = ", ".join(RESET_OPTIONS)
        if not isinstance(options, Mapping):
            raise UserInputError(f"reset options = {options!r} is not allowed: must be a dict with keys among "
                                 f"{allowed}")
        out: dict[str, float] = {}
        for key, value in options.items():
            what = f"reset option {key!r}"
            if key not in RESET_OPTIONS:
                raise UserInputError(f"{what} = {value!r} is not allowed: unknown option; allowed: {allowed}")
            if key == "scenario_index":
                if self._pool is None:
                    raise UserInputError(f"{what} = {value!r} is not allowed: this environment runs one scenario; "
                                         f"scenario_index is for the family variant (family= or campaign=)")
                n = len(self._pool)
                if (not isinstance(value, (int, np.integer)) or isinstance(value, (bool, np.bool_))
                        or not 0 <= value < n):
                    raise UserInputError(f"{what} = {value!r} is not allowed: must be an integer 0..{n - 1} "
                                         f"(the family has {n} scenarios)")
                out[key] = int(value)
            elif key == "duration":
                out[key] = _duration(what, value, self._scenario.Ts)
            else:
                out[key] = _number(what, value, 0.0, False)
        return out

    # ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        opts = self._check_options(options)
        super().reset(seed=seed)
        duration = opts.get("duration", self._duration)
        if self._pool is not None:
            idx = int(self.np_random.integers(len(self._pool)))
            idx = opts.get("scenario_index", idx)
        else:
            idx = None
        sc = self._make(idx or 0, duration)
        if "duration" in opts:
            _duration("reset option 'duration'", opts["duration"], sc.Ts)
        self._scenario = sc
        self._episode_weights = tuple(opts.get(k, w) for k, w in zip(("w_track", "w_beta", "w_slip"), self.weights))
        self._loop = ClosedLoop(self._scenario)
        if self.action_mode == "correction":
            self._base_controller(self._scenario).reset()
        self.observation = self._loop.observe()
        vec, raw = self._obs_vector(self.observation)
        info = {"t": 0.0, "scenario": self._scenario.name, "true_mode": self._loop.true_mode, "obs_raw": raw}
        if idx is not None:
            info["scenario_index"] = idx
        return vec, info

    def _action(self, action) -> tuple[np.ndarray, bool]:
        """The action checked (six finite numbers) and clipped to [-1, 1]; whether it was clipped."""
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError):
            raise UserInputError(f"action = {action!r} is not allowed: must be 6 finite numbers in [-1, 1]") from None
        if a.size != 6:
            raise UserInputError(f"action of shape {a.shape} is not allowed: must be 6 finite numbers in [-1, 1] "
                                 f"(shape (6,))")
        a = a.reshape(6)
        bad = ~np.isfinite(a)
        if bad.any():
            names = ", ".join(f"{n} = {v}" for n, v, b in zip(ACTUATORS, a, bad) if b)
            raise UserInputError(f"action = {a.tolist()} is not allowed: {names} is not finite; every entry must "
                                 f"be a finite number in [-1, 1] (beyond it is clipped).  Nothing was sent to the "
                                 f"actuators: the episode can go on from the same state")
        c = np.clip(a, -1.0, 1.0)
        return c, bool(np.any(c != a))

    def step(self, action):
        if self._loop is None:
            raise RuntimeError("call reset() before step()")
        if self._loop.done:
            raise RuntimeError("the episode has ended (terminated or truncated): call reset() before step()")
        a, clipped = self._action(action)
        obs = self.observation
        if self.action_mode == "direct":
            u = a * self._u_max
            ctrl = Control(cmd=Command(u=u, status=Status.OK), u=u, invalid=False, us=0.0)
        else:
            base = control(self._base_controller(self._scenario), obs, self._loop.u_cmd_prev)
            u = np.clip(base.u + self.correction_scale * a * self._u_max, -self._u_max, self._u_max)
            ctrl = Control(cmd=base.cmd, u=u, invalid=base.invalid, us=base.us)
        if not np.all(np.isfinite(u)):      # cannot happen (a and u_base are finite); never send it
            raise RuntimeError(f"command {u.tolist()} is not finite: not sent")
        reason = self._loop.advance(ctrl)
        terminated = bool(reason)
        truncated = (not terminated) and self._loop.k >= self._loop.n_steps
        info = {"t": self._loop.k * self._scenario.Ts, "u": u.copy(), "action_clipped": clipped}
        if terminated:
            reward = -self.spin_penalty
            info["divergence_reason"] = reason
            vec, info["obs_raw"] = self._obs_vector(obs)
            return vec, float(reward), True, False, info
        self.observation = self._loop.observe()
        cost, terms = self._cost()
        info.update(terms, true_mode=self._loop.true_mode)
        vec, info["obs_raw"] = self._obs_vector(self.observation)
        return vec, float(-cost), False, bool(truncated), info

    def render(self):
        """``render_mode="rgb_array"``: the bird's-eye frame now (``mmftc.envs.render.frame``:
        the car at its plant X, Y, psi, its path so far, the actuator outputs); None otherwise."""
        if self.render_mode is None:
            return None
        if self._loop is None:
            raise RuntimeError("call reset() before render()")
        from mmftc.envs.render import frame
        loop = self._loop
        path = np.array([[r["X"], r["Y"]] for r in loop.rows] + [[loop.s[0], loop.s[1]]], dtype=float)
        t = loop.k * self._scenario.Ts
        v = self.observation.v if self.observation is not None else float("nan")
        title = f"{self._scenario.name}   t = {t:.2f} s   v = {v:.1f} m/s   mode {loop.true_mode}"
        if loop.reason:
            title += f"   ({loop.reason})"
        return frame(path, (loop.s[0], loop.s[1], loop.s[2]), loop.u_act_prev, self._obs_scale[20:26],
                     self._scenario.vehicle.body, title)

    def trajectory(self):
        """The episode's record so far (a ``Trajectory``, as ``simulate`` returns)."""
        return self._loop.trajectory(self._base if self.action_mode == "correction" else _Agent())

    def close(self):
        self._loop = None


def _controller_names() -> list[str]:
    from mmftc.control.registry import controller_names
    return controller_names()


class _Agent:
    name = "agent"
