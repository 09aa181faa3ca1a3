"""Profile a PPO learner with the ``cpu`` preset's settings: where the time per env step goes.

    python benchmarks/profile_learner.py [--loop sb3-learn|learner] [--backend sb3|sbx]
        [--n-envs 1] [--steps 5120] [--top 25]

``--loop sb3-learn`` profiles the library's own ``PPO.learn`` (its ``collect_rollouts``,
``DummyVecEnv`` and ``VecNormalize``), ``--loop learner`` the TraIRL learner
(``gym_trairl.learners.learner.Learner``: numpy policy snapshot, lean vec envs, relabelled
rewards). ``--n-envs`` (``sb3-learn`` only) splits the 512-step rollout over parallel envs.
Prints env steps/s without the profiler, then cProfile's summary sorted by cumulative time.
The process is pinned to one core. docs/learner_speed.md quotes its output.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import one_core  # noqa: E402

TARGET = "TraIRLHalfCheetah-NoDisability-v0"


def library_model(backend: str, n_envs: int):
    import gymnasium as gym
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    import gym_trairl  # noqa: F401
    from gym_trairl.experts.presets import RL_ZOO_HALFCHEETAH_PPO

    env = VecNormalize(DummyVecEnv([lambda: gym.make(TARGET)] * n_envs), norm_reward=True)
    kwargs = {**RL_ZOO_HALFCHEETAH_PPO, "n_steps": 512 // n_envs}
    arch = {"pi": [256, 256], "vf": [256, 256]}
    if backend == "sb3":
        from stable_baselines3 import PPO

        policy = {"net_arch": arch, "activation_fn": torch.nn.ReLU, "log_std_init": -2.0}
        return PPO(
            "MlpPolicy",
            env,
            policy_kwargs={**policy, "ortho_init": False},
            seed=0,
            device="cpu",
            **kwargs,
        )
    import flax.linen as nn
    from sbx import PPO

    policy = {"net_arch": arch, "activation_fn": nn.relu, "log_std_init": -2.0}
    return PPO("MlpPolicy", env, policy_kwargs=policy, seed=0, **kwargs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--loop", choices=["sb3-learn", "learner"], default="learner")
    parser.add_argument("--backend", choices=["sb3", "sbx"], default="sb3")
    parser.add_argument("--n-envs", type=int, default=1)
    parser.add_argument("--steps", type=int, default=5120)
    parser.add_argument("--top", type=int, default=25)
    args = parser.parse_args()
    one_core(0)
    if args.loop == "sb3-learn":
        model = library_model(args.backend, args.n_envs)
        model.learn(1024)  # warm-up (JAX compiles)

        def run(steps: int) -> None:
            model.learn(steps, reset_num_timesteps=False)
    else:
        from gym_trairl.irl import get_config
        from gym_trairl.learners.learner import Learner
        from gym_trairl.rewards import as_reward_model, shipped_reward

        config = get_config("cpu", learner_backend=args.backend)
        learner = Learner(TARGET, config, seed=0, reward_fn=as_reward_model(shipped_reward()))
        learner.collect()
        learner.update()

        def run(steps: int) -> None:
            for _ in range(max(1, steps // config.learner_steps_per_iteration)):
                learner.collect()
                learner.update()

    started = time.perf_counter()
    run(args.steps)
    print(
        f"{args.loop} {args.backend} n_envs={args.n_envs}: "
        f"{args.steps / (time.perf_counter() - started):,.0f} env steps/s without the profiler"
    )
    profile = cProfile.Profile()
    profile.runcall(run, args.steps)
    pstats.Stats(profile).sort_stats("cumulative").print_stats(args.top)


if __name__ == "__main__":
    main()
