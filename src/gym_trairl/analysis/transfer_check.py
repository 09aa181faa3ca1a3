"""Is a transferred policy reward hacking? Compare it with the expert on the learned reward.

Rolls out a transfer run's final policy (its ``policy.safetensors``), the shipped
expert of the target and a random policy, and prints for each the true return, the mean
learned reward per step, the mean of each term of the true reward the env reports
(``info["reward_ctrl"]``, ``info["reward_forward"]``, ...), the episode's length, the
forward velocity, and for HalfCheetah the torso angle.
A policy that scores close to the expert on the learned reward but far below it on the
true return has found states the reward overrates (a HalfCheetah on its back, say, with
its torso angle near pi)::

    python -m gym_trairl.analysis.transfer_check TRANSFER_RUN_DIR --reward REWARD_FILE
"""

from __future__ import annotations

import argparse
import contextlib
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

from gym_trairl.rewards import RewardModel


def rollout(env_id: str, policy, seed: int, steps: int = 1000) -> tuple[np.ndarray, float, dict]:
    """States reached, true return and mean ``info`` values of one seeded episode."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    states, total, infos = [], 0.0, []
    for _ in range(steps):
        action = env.action_space.sample() if policy is None else policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        states.append(obs)
        total += float(reward)
        infos.append(info)
        if terminated or truncated:
            break
    env.close()
    numeric = {k for k, v in infos[0].items() if isinstance(v, (int, float, np.floating))}
    means = {k: float(np.mean([i[k] for i in infos])) for k in numeric}
    return np.asarray(states), total, means


def check(run_dir: Path, reward: Path, seed: int = 0) -> list[dict]:
    """One row per policy (transferred, expert, random) with the comparison's figures."""
    from gym_trairl.experts import load_expert

    record = json.loads((run_dir / "result.json").read_text())
    target = record["target"]
    model = RewardModel.load(reward)
    policies = {"transferred": load_expert(run_dir / "policy.safetensors"), "random": None}
    with contextlib.suppress(FileNotFoundError):  # no shipped expert for this target
        policies["expert"] = load_expert(target)
    rows = []
    for name, policy in policies.items():
        states, true_return, info = rollout(target, policy, seed)
        row = {
            "policy": name,
            "true_return": true_return,
            "learned_reward_per_step": float(np.mean(model(states))),
        }
        row["steps"] = len(states)
        row.update({k: v for k, v in sorted(info.items()) if k.startswith("reward_")})
        if "x_velocity" in info:
            row["x_velocity"] = info["x_velocity"]
        if target.startswith("TraIRLHalfCheetah"):
            row["torso_angle"] = float(np.mean(states[:, 1]))
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path, help="a finished `trairl transfer` run")
    parser.add_argument("--reward", type=Path, required=True, help="the reward it trained on")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    for row in check(args.run_dir, args.reward, args.seed):
        print(
            "  ".join(
                f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()
            )
        )


if __name__ == "__main__":
    main()
