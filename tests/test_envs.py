"""The Gymnasium environment: check_env (Gymnasium's and Stable-Baselines3's), spaces and their
scales, reward, spin termination, seeded resets, registration (entry point, fresh interpreters,
SubprocVecEnv), rendering, refused actions and options (skipped without gymnasium; the SB3 tests
without stable-baselines3)."""

import math
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import mmftc.envs  # noqa: E402,F401
from mmftc.control.registry import make_controller  # noqa: E402
from mmftc.envs import (FAULTS_ENV_ID, IMPORT_ENV_ID, OBS_BOUND, OBS_NAMES, OBS_SCALES, ENV_ID,  # noqa: E402
                        FaultTolerantVehicleEnv, register_envs)
from mmftc.errors import UserInputError  # noqa: E402
from mmftc.sim.loop import CMD_NAMES, simulate  # noqa: E402
from mmftc.sim.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _fresh_python(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter, run from outside the repository (nothing imported)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout,
                          cwd=str(Path(sys.executable).parent), env=env)


@pytest.mark.parametrize("env_id,kw", [(ENV_ID, {"duration": 1.0}),
                                       (ENV_ID, {"duration": 1.0, "action_mode": "correction"}),
                                       (FAULTS_ENV_ID, {"duration": 1.0, "action_mode": "correction"})])
def test_check_env_passes_without_warnings(env_id, kw, recwarn):
    env = gym.make(env_id, **kw)
    check_env(env.unwrapped)
    assert not [w for w in recwarn if "gymnasium" in str(w.filename) or "gym" in str(w.message).lower()]
    assert env.observation_space.shape == (len(OBS_NAMES),) == (28,)
    assert env.action_space.shape == (6,) and env.action_space.low.min() == -1 and env.action_space.high.max() == 1


def test_zero_correction_is_the_base_controller():
    env = FaultTolerantVehicleEnv(action_mode="correction", base_controller="mmftcs", duration=1.5)
    obs, _ = env.reset(seed=0)
    us, rewards = [], []
    while True:
        obs, r, term, trunc, info = env.step(np.zeros(6, dtype=np.float32))
        us.append(info["u"])
        rewards.append(r)
        if term or trunc:
            break
    assert trunc and not term and len(us) == 30 and all(-10 <= r <= 0 for r in rewards)
    sc = env._scenario
    native = simulate(sc, make_controller("mmftcs", sc.vehicle, sc.Ts))
    np.testing.assert_allclose(np.array(us), native.matrix([f"u_{a}" for a in mmftc.params.ACTUATORS]),
                               rtol=1e-12, atol=1e-12)
    traj = env.trajectory()
    assert len(traj) == 30 and np.array_equal(traj["gamma"], native["gamma"])


def test_a_spin_terminates_with_the_penalty():
    env = FaultTolerantVehicleEnv(action_mode="direct", duration=6.0)
    env.reset(seed=0)
    a = np.array([1, -1, 1, -1, 1, -1], dtype=np.float32)   # full opposite steer, torque split
    for _ in range(120):
        obs, r, term, trunc, info = env.step(a)
        assert env.observation_space.contains(obs)
        if term or trunc:
            break
    assert term and r == -100.0 and "divergence_reason" in info


def test_seeded_resets_draw_the_same_fault_scenario():
    env = FaultTolerantVehicleEnv(family="default", duration=1.0)
    picks = [env.reset(seed=s)[1]["scenario_index"] for s in (1, 2, 1)]
    assert picks[0] == picks[2]
    o1, _ = env.reset(seed=5)
    a = env.action_space.sample()
    s1 = env.step(a)
    o2, _ = env.reset(seed=5)
    s2 = env.step(a)
    assert np.array_equal(o1, o2) and np.array_equal(s1[0], s2[0]) and s1[1] == s2[1]
    assert len({env.reset(seed=s)[1]["scenario_index"] for s in range(20)}) > 5


def test_bad_settings_are_user_errors():
    with pytest.raises(UserInputError, match="action_mode"):
        FaultTolerantVehicleEnv(action_mode="torque")
    with pytest.raises(UserInputError, match="unknown scenario"):
        FaultTolerantVehicleEnv(scenario="nope")


def test_the_example_prints_both_returns():
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "gym_random_vs_mmftcs.py"), "--episodes", "1",
                          "--duration", "1.0"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "random return" in out.stdout and "mmftcs return" in out.stdout


# --- registration --------------------------------------------------------------------------

def test_the_entry_point_registers_the_envs_in_a_fresh_interpreter():
    """The package's ``gymnasium.envs`` entry point, loaded as Gymnasium's plugin loader did
    (0.26-0.29: ``with namespace(name): entry_point.load()()``), registers both ids in an
    interpreter that never imported mmftc; the module-qualified id works there too."""
    out = _fresh_python(
        "import sys, importlib.metadata as md\n"
        "import gymnasium as gym\n"
        "from gymnasium.envs.registration import namespace\n"
        "assert not [m for m in sys.modules if m.split('.')[0] == 'mmftc']\n"
        "eps = [e for e in md.entry_points(group='gymnasium.envs') if e.name == 'mmftc']\n"
        "assert [e.value for e in eps] == ['mmftc.envs:register_envs'], eps\n"
        "gym.make('mmftc.envs:mmftc/FaultTolerantVehicle-v0', duration=0.5).reset(seed=0)\n"
        "del gym.registry['mmftc/FaultTolerantVehicle-v0'], gym.registry['mmftc/FaultTolerantVehicleFaults-v0']\n"
        "with namespace(eps[0].name):\n"
        "    eps[0].load()()\n"
        "env = gym.make('mmftc/FaultTolerantVehicle-v0', duration=0.5)\n"
        "env.reset(seed=0)\n"
        "print(env.spec.max_episode_steps, gym.spec('mmftc/FaultTolerantVehicleFaults-v0').max_episode_steps)\n")
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["120", "80"]


@pytest.mark.xfail(not hasattr(gym.envs.registration, "load_plugin_envs"), strict=True,
                   reason="Gymnasium >= 1.0 no longer loads plugin entry points on import: the bare id needs "
                          "`import mmftc.envs` or the module-qualified id (docs/interop.md)")
def test_the_bare_id_in_a_fresh_interpreter():
    out = _fresh_python("import gymnasium as gym\ngym.make('mmftc/FaultTolerantVehicle-v0', duration=0.5)\n")
    assert out.returncode == 0, out.stderr


def test_registering_again_is_harmless():
    before = (gym.spec(ENV_ID), gym.spec(FAULTS_ENV_ID))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        register_envs()
        import importlib
        importlib.reload(mmftc.envs)
    assert (gym.spec(ENV_ID), gym.spec(FAULTS_ENV_ID)) == before


def test_max_episode_steps_is_the_default_episode():
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == load_scenario("step-steer-20").n_steps == 120
    faults = gym.make(FAULTS_ENV_ID)
    assert faults.spec.max_episode_steps == faults.unwrapped._scenario.n_steps == 80
    env.reset(seed=0)
    n, trunc = 0, False
    while not trunc:
        _, _, term, trunc, _ = env.step(np.zeros(6, dtype=np.float32))
        n += 1
        assert not term
    assert n == 120


def test_a_longer_episode_than_the_time_limit_is_warned():
    with pytest.warns(UserWarning, match="max_episode_steps=160"):
        FaultTolerantVehicleEnv(scenario="sine-steer-20")


# --- the checkers ----------------------------------------------------------------------------

def test_gymnasium_check_env_with_rendering(recwarn):
    env = gym.make(ENV_ID, render_mode="rgb_array")
    check_env(env.unwrapped)
    assert not [str(w.message) for w in recwarn if "gym" in str(w.filename) or "gym" in str(w.message).lower()]


@pytest.mark.parametrize("env_id", [ENV_ID, FAULTS_ENV_ID])
def test_stable_baselines3_check_env(env_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id, render_mode="rgb_array", action_mode="correction", duration=1.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(env.unwrapped, warn=True, skip_render_check=False)
    assert not [str(w.message) for w in caught if "stable_baselines3" in str(w.filename)]


def test_subproc_vec_env_workers_make_the_module_qualified_id():
    """SubprocVecEnv's workers (forkserver or spawn: fresh interpreters) make the env by its
    module-qualified id."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv
    venv = make_vec_env(IMPORT_ENV_ID, n_envs=1, vec_env_cls=SubprocVecEnv, env_kwargs={"duration": 0.5})
    try:
        obs = venv.reset()
        obs, rewards, dones, infos = venv.step(np.zeros((1, 6), dtype=np.float32))
        assert obs.shape == (1, 28) and np.isfinite(rewards).all() and "obs_raw" in infos[0]
    finally:
        venv.close()


# --- rendering -----------------------------------------------------------------------------

def test_render_is_a_birds_eye_frame():
    env = gym.make(ENV_ID, render_mode="rgb_array", duration=1.0)
    env.reset(seed=0)
    f0 = env.render()
    for _ in range(10):
        env.step(np.array([0.5, 0, 0.3, 0.3, 0.3, 0.3], dtype=np.float32))
    f1 = env.render()
    for f in (f0, f1):
        assert isinstance(f, np.ndarray) and f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3
        assert f.shape[0] >= 200 and f.shape[1] >= 300 and f.std() > 5
    assert f0.shape == f1.shape and not np.array_equal(f0, f1)


def test_render_modes():
    env = FaultTolerantVehicleEnv(duration=0.5)
    env.reset(seed=0)
    assert env.render() is None
    assert FaultTolerantVehicleEnv.metadata["render_modes"] == ["rgb_array"]
    with pytest.raises(ValueError, match="render_mode = 'human' is not allowed: must be None or 'rgb_array'"):
        FaultTolerantVehicleEnv(render_mode="human")


# --- observations --------------------------------------------------------------------------

@pytest.mark.parametrize("env_id", [ENV_ID, FAULTS_ENV_ID])
def test_every_observation_bound_is_finite_and_at_most_100(env_id):
    space = gym.make(env_id).observation_space
    assert space.dtype == np.float32 and space.shape == (28,)
    for b in (space.low, space.high):
        assert np.isfinite(b).all() and np.abs(b).max() <= OBS_BOUND == 100
    assert (space.high > space.low).all()


def test_observations_are_scaled_to_order_one_and_raw_in_info():
    assert len(OBS_SCALES) == len(OBS_NAMES)
    env = FaultTolerantVehicleEnv(action_mode="correction", duration=3.0)
    scales = env.obs_scales
    assert (scales > 0).all() and np.isclose(scales[OBS_NAMES.index("u_prev_T_fl")], 1000.0)
    assert np.isclose(scales[OBS_NAMES.index("beta")], math.radians(5.0))
    obs, info = env.reset(seed=0)
    seen = [obs]
    while True:
        raw = info["obs_raw"]
        np.testing.assert_allclose(obs, (raw / scales).astype(np.float32), rtol=1e-6, atol=1e-6)
        obs, r, term, trunc, info = env.step(np.zeros(6, dtype=np.float32))
        seen.append(obs)
        if term or trunc:
            break
    seen = np.abs(np.array(seen))
    assert seen.max() < 5.0                                   # order one on a normal manoeuvre
    assert seen[:, OBS_NAMES.index("v")].max() == pytest.approx(1.0, abs=0.05)   # 20 m/s / 20 m/s
    raw = info["obs_raw"]
    assert raw.dtype == np.float64 and raw[OBS_NAMES.index("v")] == pytest.approx(20.0, abs=1.0)


# --- actions -------------------------------------------------------------------------------

@pytest.mark.parametrize("action_mode", ["direct", "correction"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_action_is_refused_and_never_sent(action_mode, bad):
    env = gym.make(ENV_ID, action_mode=action_mode, duration=1.0)
    env.reset(seed=0)
    env.step(np.zeros(6, dtype=np.float32))
    loop = env.unwrapped._loop
    k, u_prev = loop.k, loop.u_cmd_prev.copy()
    a = np.zeros(6, dtype=np.float32)
    a[2] = bad
    with pytest.raises(ValueError, match=r"T_fl = (nan|inf|-inf) is not finite"):
        env.step(a)
    assert loop.k == k and len(loop.rows) == k and np.array_equal(loop.u_cmd_prev, u_prev)
    obs, r, term, trunc, info = env.step(np.zeros(6, dtype=np.float32))    # goes on from the same state
    assert np.isfinite(info["u"]).all() and np.isfinite(obs).all() and loop.k == k + 1
    assert np.isfinite(env.unwrapped.trajectory().matrix(list(CMD_NAMES))).all()


def test_an_action_beyond_one_is_clipped_and_recorded():
    env = FaultTolerantVehicleEnv(duration=0.5)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([3, 0, -2, 0, 0, 0], dtype=np.float32))
    assert info["action_clipped"] is True
    assert info["u"][0] == pytest.approx(env._u_max[0]) and info["u"][2] == pytest.approx(-1000.0)
    _, _, _, _, info = env.step(np.zeros(6, dtype=np.float32))
    assert info["action_clipped"] is False
    with pytest.raises(ValueError, match=r"shape \(5,\) is not allowed"):
        env.step(np.zeros(5))


# --- settings and options ------------------------------------------------------------------

@pytest.mark.parametrize("options,match", [
    ({"durration": 1.0}, "reset option 'durration' = 1.0 is not allowed: unknown option; allowed: scenario_index, "
                         "duration, w_track"),
    ({"duration": math.nan}, "reset option 'duration' = nan is not allowed: must be a finite number > 0"),
    ({"duration": -1}, "reset option 'duration' = -1 is not allowed: must be a finite number > 0"),
    ({"duration": 0.001}, "reset option 'duration' = 0.001 is not allowed: must be at least half of Ts"),
    ({"w_track": math.nan}, "reset option 'w_track' = nan is not allowed: must be a finite number >= 0"),
    ({"w_slip": "1"}, "reset option 'w_slip' = '1' is not allowed"),
    ({"scenario_index": 3}, "reset option 'scenario_index' = 3 is not allowed: this environment runs one scenario"),
])
def test_bad_reset_options_are_refused(options, match):
    env = gym.make(ENV_ID, duration=1.0)
    with pytest.raises(ValueError, match=match.replace("(", r"\(")):
        env.reset(seed=0, options=options)


def test_reset_options_hold_for_one_episode():
    env = FaultTolerantVehicleEnv(duration=1.0)
    env.reset(seed=0, options={"duration": 0.5, "w_track": 0.0, "w_beta": 0.0, "w_slip": 0.0})
    a = np.array([0.2, 0, 0.1, 0.1, 0.1, 0.1], dtype=np.float32)
    out = [env.step(a) for _ in range(10)]
    assert out[-1][3] and all(o[1] == 0.0 for o in out)         # 10 steps, no cost
    env.reset(seed=0, options={})
    out = [env.step(a) for _ in range(20)]
    assert out[-1][3] and not out[-2][3] and min(o[1] for o in out) < 0
    faults = FaultTolerantVehicleEnv(family="default", duration=1.0)
    assert faults.reset(seed=0, options={"scenario_index": 7})[1]["scenario_index"] == 7
    with pytest.raises(ValueError, match=r"'scenario_index' = 120 is not allowed: must be an integer 0..119"):
        faults.reset(seed=0, options={"scenario_index": 120})


@pytest.mark.parametrize("kw,match", [
    ({"duration": math.nan}, "duration = nan is not allowed: must be a finite number > 0"),
    ({"duration": -1}, "duration = -1 is not allowed: must be a finite number > 0"),
    ({"w_track": math.nan}, "w_track = nan is not allowed: must be a finite number >= 0"),
    ({"cost_cap": 0}, "cost_cap = 0 is not allowed: must be a finite number > 0"),
    ({"correction_scale": math.inf}, "correction_scale = inf is not allowed"),
    ({"base_controller": "mpcc"}, "unknown controller 'mpcc' .*known: passive, mpc, .*mmftcs"),
    ({"base_controller": "mpc", "base_params": {"horizonn": 3}}, "controller 'mpc' has no parameter 'horizonn'"),
])
def test_bad_settings_are_refused_at_make(kw, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, **kw)
