"""A random policy and the MMFTCS through the Gymnasium environment, side by side.

    pip install 'mmftc[gym]'
    python examples/gym_random_vs_mmftcs.py [--episodes 3] [--faults]

The random policy gives the six commands directly (action_mode "direct"); the MMFTCS runs as
the base controller of action_mode "correction" with a zero correction, which is the MMFTCS
unchanged.  Each episode is seeded, so the two see the same scenarios.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import mmftc.envs  # noqa: F401  (registers the environments)


def run(env, policy, seed: int) -> tuple[float, int, bool]:
    obs, info = env.reset(seed=seed)
    total, n = 0.0, 0
    while True:
        obs, r, terminated, truncated, info = env.step(policy(obs))
        total, n = total + r, n + 1
        if terminated or truncated:
            return total, n, terminated


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--faults", action="store_true", help="draw each episode's fault from the campaign family")
    ap.add_argument("--duration", type=float, default=3.0, help="seconds per episode")
    args = ap.parse_args()
    env_id = mmftc.envs.FAULTS_ENV_ID if args.faults else mmftc.envs.ENV_ID
    random_env = gym.make(env_id, action_mode="direct", duration=args.duration)
    mmftcs_env = gym.make(env_id, action_mode="correction", base_controller="mmftcs", duration=args.duration)
    rng = np.random.default_rng(0)
    random_policy = lambda obs: rng.uniform(-1.0, 1.0, 6).astype(np.float32)    # noqa: E731
    zero = lambda obs: np.zeros(6, dtype=np.float32)                            # noqa: E731
    print(f"{env_id}, {args.duration:g} s episodes")
    print(f"{'episode':>7}  {'random return':>14} {'steps':>5}  {'mmftcs return':>14} {'steps':>5}")
    for ep in range(args.episodes):
        r1, n1, spun1 = run(random_env, random_policy, seed=ep)
        r2, n2, spun2 = run(mmftcs_env, zero, seed=ep)
        print(f"{ep:>7}  {r1:>14.2f} {n1:>5}{'*' if spun1 else ' '} {r2:>14.2f} {n2:>5}{'*' if spun2 else ' '}")
    print("(* the vehicle spun: the episode ended early with the spin penalty)")


if __name__ == "__main__":
    main()
