"""The package's demonstration: every registered task, a random policy, a summary table.

Run with ``make demo`` (or ``python -m gym_trairl.demo``). For each registered ID it makes
the env, rolls out a uniformly random policy for a few seeded episodes and prints the
observation size, the disabled legs and the mean true return. Where shipped experts exist,
their recorded returns are printed beside the random policy's.
"""

from __future__ import annotations

import argparse

import gymnasium as gym

import gym_trairl
from gym_trairl.evaluation import evaluate


def task_table(episodes: int = 2, seed: int = 0) -> list[dict]:
    """One row per registered ID: observation size, disabled legs, random-policy return."""
    rows = []
    for env_id in gym_trairl.ENV_IDS:
        env = gym.make(env_id)
        result = evaluate(env, None, episodes=episodes, seed=seed)
        rows.append(
            {
                "env_id": env_id,
                "obs_dim": env.observation_space.shape[0],
                "disabled_legs": env.unwrapped.disabled_legs,
                "random_return": result.mean,
            }
        )
        env.close()
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=2)
    args = parser.parse_args(argv)
    from gym_trairl.experts import load_manifest

    manifest = load_manifest()
    print(f"gym_trairl {gym_trairl.__version__}: {len(gym_trairl.ENV_IDS)} registered tasks\n")
    header = f"{'ID':38s} {'obs':>4s} {'disabled legs':>16s} {'random return':>14s} {'expert':>9s}"
    print(header)
    print("-" * len(header))
    for row in task_table(args.episodes):
        expert = manifest.get(row["env_id"], {}).get("return_mean")
        expert_text = f"{expert:9,.0f}" if expert is not None else f"{'-':>9s}"
        legs = ", ".join(map(str, row["disabled_legs"])) or "none"
        print(
            f"{row['env_id']:38s} {row['obs_dim']:4d} {legs:>16s} "
            f"{row['random_return']:14,.1f} {expert_text}"
        )
    print(
        f"\nrandom return: mean true return over {args.episodes} seeded episodes of 1000 "
        "steps (Ant episodes end early when the torso falls)."
    )


if __name__ == "__main__":
    main()
