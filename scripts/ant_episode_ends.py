"""Why an Ant expert's evaluation episodes end: truncation, or which health limit.

    MUJOCO_GL=egl python scripts/ant_episode_ends.py TraIRLAnt-Legs03Disabled-v0 \
        [--expert FILE_OR_RUN_DIR] [--episodes 25] [--seed 0]

Rolls out the expert (the shipped one by default; a run folder means its latest checkpoint)
on the same seeded episodes as ``trairl expert eval`` and prints, per episode, its length,
true return, highest torso z, and how it ended: ``truncated`` (the 1,000-step limit),
``above ceiling`` (torso z over the top of ``healthy_z_range``, a jump), ``below floor``
(z under the bottom, a fall) or ``non-finite state``. A summary line counts each.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np

import gym_trairl  # noqa: F401  (registers the tasks)
from gym_trairl.evaluation import EVAL_SEED_OFFSET
from gym_trairl.experts import load_expert
from gym_trairl.experts.train import export_checkpoint


def episode_end(env: gym.Env, terminated: bool) -> str:
    """How an Ant episode ended, from the env's state at its last step."""
    if not terminated:
        return "truncated"
    base = env.unwrapped
    state = base.state_vector()
    if not np.isfinite(state).all():
        return "non-finite state"
    low, high = base._healthy_z_range
    z = float(state[2])
    if z > high:
        return "above ceiling"
    if z < low:
        return "below floor"
    return "terminated (other)"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env_id", help="a TraIRLAnt-* task ID")
    parser.add_argument("--expert", default=None, help="expert file or run folder")
    parser.add_argument("--episodes", type=int, default=25)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if not args.env_id.startswith("TraIRLAnt-"):
        parser.error(f"expected a TraIRLAnt-* task ID, got {args.env_id!r}")

    if args.expert and Path(args.expert).is_dir():
        policy = export_checkpoint(args.expert)
    else:
        policy = load_expert(args.expert or args.env_id)
    steps = policy.metadata.get("env_steps", "?")
    print(f"{args.env_id}: expert of {steps} steps, {args.episodes} episodes")

    env = gym.make(args.env_id)
    ends, returns = Counter(), []
    for i in range(args.episodes):
        obs, _ = env.reset(seed=EVAL_SEED_OFFSET + args.seed + i)
        total, length, top = 0.0, 0, 0.0
        while True:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total, length = total + float(reward), length + 1
            top = max(top, float(env.unwrapped.data.qpos[2]))
            if terminated or truncated:
                break
        end = episode_end(env, terminated)
        ends[end] += 1
        returns.append(total)
        print(f"  episode {i:2d}: {length:4d} steps, return {total:7.1f}, max z {top:.2f}, {end}")
    env.close()
    summary = ", ".join(f"{n} {end}" for end, n in ends.most_common())
    print(f"mean return {np.mean(returns):,.1f} ± {np.std(returns):,.1f}; {summary}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
