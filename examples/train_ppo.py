"""A learned residual on top of the LQR-MPC: Stable-Baselines3 PPO in the Gymnasium environment.

    pip install 'mmftc[rl]'          # gymnasium and stable-baselines3 (which pulls torch)
    python examples/train_ppo.py [--timesteps 100000] [--eval-every 10000] [--faults] [--out DIR]

The environment runs ``action_mode="correction"`` with ``base_controller="mpc"``: the command is
u = clip(u_mpc + correction_scale * a * u_max), so the policy's action a is a residual and a = 0
is the MPC alone.  Every ``--eval-every`` steps the deterministic policy is evaluated on a fixed
set of episodes (``--faults``: a fixed set of the fault family's scenarios, chosen with
``reset(options={"scenario_index": i})``; else the one scenario) and its mean return printed
next to the MPC alone (a = 0) on the same episodes; at the end (``--faults``) the policy, the
MPC alone and the MMFTCS alone run every scenario of the family.  The curve is saved to DIR/curve.json
(and DIR/curve.png) and the policy to DIR/ppo.zip.  Not run in CI (it takes minutes).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import mmftc.envs


def returns(env, policy, episodes: list[dict]) -> tuple[np.ndarray, int]:
    """The return of ``policy(obs) -> action`` in each of ``episodes`` (reset keyword arguments),
    and how many ended in a spin."""
    out, spins = [], 0
    for kw in episodes:
        obs, _ = env.reset(**kw)
        total = 0.0
        while True:
            obs, r, terminated, truncated, _ = env.step(policy(obs))
            total += r
            if terminated or truncated:
                break
        out.append(total)
        spins += bool(terminated)
    return np.array(out), spins


def evaluate(env, policy, episodes: list[dict]) -> float:
    """The mean return of ``policy`` over ``episodes``."""
    return float(returns(env, policy, episodes)[0].mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--timesteps", type=int, default=100_000, help="PPO's training budget, env steps")
    ap.add_argument("--eval-every", type=int, default=10_000, help="env steps between evaluations")
    ap.add_argument("--faults", action="store_true", help="train and evaluate on the fault family")
    ap.add_argument("--eval-episodes", type=int, default=20, help="episodes per evaluation (--faults)")
    ap.add_argument("--correction-scale", type=float, default=0.1, help="the residual's reach, x u_max")
    ap.add_argument("--log-std-init", type=float, default=-1.0, help="the policy's initial log std")
    ap.add_argument("--sb3-defaults", action="store_true",
                    help="PPO with Stable-Baselines3's default settings instead (n_steps 2048, gamma 0.99, log std 0)")
    ap.add_argument("--no-final", action="store_true",
                    help="--faults: skip the final evaluation on every scenario of the family")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="train_ppo_out", help="folder for curve.json, curve.png, ppo.zip")
    args = ap.parse_args()

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    torch.set_num_threads(1)

    env_id = mmftc.envs.FAULTS_ENV_ID if args.faults else mmftc.envs.ENV_ID
    kw = dict(action_mode="correction", base_controller="mpc", correction_scale=args.correction_scale)
    train_env = gym.make(env_id, **kw)
    eval_env = gym.make(env_id, **kw)
    if args.faults:
        n = eval_env.unwrapped.n_scenarios
        picks = np.linspace(0, n - 1, args.eval_episodes).round().astype(int)
        episodes = [{"seed": 0, "options": {"scenario_index": int(i)}} for i in picks]
    else:
        episodes = [{"seed": 0}]
    zero = np.zeros(6, dtype=np.float32)
    base = evaluate(eval_env, lambda obs: zero, episodes)

    curve: list[dict] = []
    t0 = time.perf_counter()

    def record(model, steps: int) -> None:
        ret = evaluate(eval_env, lambda obs: model.predict(obs, deterministic=True)[0], episodes)
        curve.append({"timesteps": steps, "return": ret, "mpc_return": base,
                      "wall_s": round(time.perf_counter() - t0, 1)})
        print(f"{steps:>9}  {ret:>12.3f}  {base:>12.3f}  {time.perf_counter() - t0:>7.0f}", flush=True)

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps % args.eval_every == 0:
                record(self.model, self.num_timesteps)
            return True

    if args.sb3_defaults:
        model = PPO("MlpPolicy", train_env, seed=args.seed, device="cpu", verbose=0)
    else:   # a residual: small exploration noise (std e^-1 = 0.37 of correction_scale * u_max), shorter rollouts
        model = PPO("MlpPolicy", train_env, n_steps=1024, batch_size=64, n_epochs=10, learning_rate=3e-4,
                    gamma=0.98, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0,
                    policy_kwargs={"log_std_init": args.log_std_init, "net_arch": [64, 64]},
                    seed=args.seed, device="cpu", verbose=0)
    print(f"{env_id}, residual on mpc (correction_scale {args.correction_scale:g}), "
          f"{len(episodes)} evaluation episode(s), budget {args.timesteps} steps")
    print(f"{'timesteps':>9}  {'PPO return':>12}  {'mpc return':>12}  {'wall s':>7}")
    record(model, 0)
    model.learn(total_timesteps=args.timesteps, callback=Evaluate())
    if not curve or curve[-1]["timesteps"] != model.num_timesteps:
        record(model, model.num_timesteps)

    final = {}
    if args.faults and not args.no_final:      # every scenario of the family: PPO, mpc alone, mmftcs alone
        every = [{"seed": 0, "options": {"scenario_index": i}} for i in range(eval_env.unwrapped.n_scenarios)]
        mmftcs_env = gym.make(env_id, action_mode="correction", base_controller="mmftcs")
        rows = (("PPO residual on mpc", eval_env, lambda obs: model.predict(obs, deterministic=True)[0]),
                ("mpc alone", eval_env, lambda obs: zero), ("mmftcs alone", mmftcs_env, lambda obs: zero))
        print(f"every scenario of the family ({len(every)}):")
        for name, env, policy in rows:
            r, spins = returns(env, policy, every)
            final[name] = {"mean": float(r.mean()), "median": float(np.median(r)), "worst": float(r.min()),
                           "spins": spins, "returns": r.tolist()}
            print(f"  {name:<20} mean {r.mean():8.3f}  median {np.median(r):8.3f}  worst {r.min():8.2f}  "
                  f"spins {spins}", flush=True)
        better = int(np.sum(np.array(final["PPO residual on mpc"]["returns"])
                            > np.array(final["mpc alone"]["returns"])))
        print(f"  PPO residual better than mpc alone on {better} of {len(every)}")

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "curve.json").write_text(json.dumps({"env_id": env_id, "args": vars(args), "curve": curve,
                                                "final": final}, indent=2))
    model.save(out / "ppo.zip")
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        fig = Figure(figsize=(6, 3.5))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        ax.plot([c["timesteps"] for c in curve], [c["return"] for c in curve], "o-", label="PPO residual on mpc")
        ax.axhline(base, color="k", ls="--", label="mpc alone (a = 0)")
        ax.set_xlabel("training steps")
        ax.set_ylabel("mean evaluation return")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "curve.png", dpi=100)
    except Exception as e:      # the curve is in curve.json anyway
        print(f"(no curve.png: {e})")
    print(f"wrote {out / 'curve.json'}, {out / 'ppo.zip'}")


if __name__ == "__main__":
    main()
