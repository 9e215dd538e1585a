"""The Gymnasium environment: check_env, spaces, reward, spin termination, seeded resets
(skipped without gymnasium)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import mmftc.envs  # noqa: E402,F401
from mmftc.control.registry import make_controller  # noqa: E402
from mmftc.envs import FAULTS_ENV_ID, OBS_NAMES, ENV_ID, FaultTolerantVehicleEnv  # noqa: E402
from mmftc.errors import UserInputError  # noqa: E402
from mmftc.sim.loop import simulate  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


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
