"""The one rollout-and-evaluate routine, shared by experts, transfer and benchmarks."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

#: Episodes per evaluation (paper, Section 5: "25 evaluation episodes").
EVAL_EPISODES = 25
#: Evaluation episode ``i`` resets with seed ``EVAL_SEED_OFFSET + seed + i``: disjoint from
#: the seeds used for training and demonstrations.
EVAL_SEED_OFFSET = 1_000_000


@dataclass(frozen=True)
class Evaluation:
    """Returns and lengths of a set of evaluation episodes, with the env's true reward.

    ``goal_reached`` holds, per episode, whether ``info["goal_reached"]`` was true at any
    step (the assistive tasks report it); ``None`` for envs that do not report it.
    ``flipped`` holds, per episode, the share of steps with ``info["torso_flipped"]`` (the
    locomotion tasks report it); ``None`` for envs that do not.
    """

    returns: np.ndarray
    lengths: np.ndarray
    goal_reached: np.ndarray | None = None
    flipped: np.ndarray | None = None

    @property
    def goal_share(self) -> float | None:
        """Share of episodes that reached the goal (``None`` if the env has no goal)."""
        return None if self.goal_reached is None else float(np.mean(self.goal_reached))

    @property
    def flipped_share(self) -> float | None:
        """Share of all evaluation steps with the torso flipped (``None``: not reported)."""
        if self.flipped is None:
            return None
        return float(np.sum(self.flipped * self.lengths) / max(np.sum(self.lengths), 1))

    @property
    def mean(self) -> float:
        return float(np.mean(self.returns))

    @property
    def std(self) -> float:
        return float(np.std(self.returns))

    def __str__(self) -> str:
        text = f"{self.mean:,.1f} ± {self.std:,.1f} over {len(self.returns)} episodes"
        if self.goal_reached is not None:
            text += f", goal reached in {100 * self.goal_share:.0f}%"
        if self.flipped_share:
            text += f", torso flipped in {100 * self.flipped_share:.1f}% of steps"
        return text

    @classmethod
    def from_dict(cls, data: dict) -> Evaluation:
        returns = np.asarray(data["returns"], dtype=float)
        goals, flipped = data.get("goal_reached"), data.get("flipped")
        lengths = data.get("lengths", [data.get("mean_length", 0.0)] * len(returns))
        return cls(
            returns,
            np.asarray(lengths, dtype=float),
            None if goals is None else np.asarray(goals, dtype=bool),
            None if flipped is None else np.asarray(flipped, dtype=float),
        )

    def to_dict(self) -> dict:
        out = {
            "mean": self.mean,
            "std": self.std,
            "episodes": len(self.returns),
            "returns": [float(r) for r in self.returns],
            "mean_length": float(np.mean(self.lengths)),
            "lengths": [int(n) for n in self.lengths],
        }
        if self.goal_reached is not None:
            out["goal_reached"] = [bool(g) for g in self.goal_reached]
            out["goal_share"] = self.goal_share
        if self.flipped is not None:
            out["flipped"] = [round(float(f), 4) for f in self.flipped]
            out["flipped_share"] = self.flipped_share
        return out


def evaluate(
    env: gym.Env | str,
    policy: Callable[[np.ndarray], np.ndarray] | None,
    episodes: int = EVAL_EPISODES,
    seed: int = 0,
) -> Evaluation:
    """Run ``episodes`` seeded episodes of ``policy`` and record the env's true return.

    Args:
        env: an environment or a registered ID. Its reward must be the true reward (do not
            pass an ``AbstractRewardWrapper``-wrapped env; the wrapper keeps the true reward
            in ``info["env_reward"]``, which is used when present).
        policy: ``observation -> action``; ``None`` samples uniformly random actions.
        episodes: number of episodes.
        seed: base seed; episode ``i`` resets with ``EVAL_SEED_OFFSET + seed + i``.
    """
    own_env = isinstance(env, str)
    if own_env:
        env = gym.make(env)
    env.action_space.seed(EVAL_SEED_OFFSET + seed)
    returns, lengths, goals, flips = [], [], [], []
    has_goal = has_flip = False
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=EVAL_SEED_OFFSET + seed + episode)
            total, steps, done, reached, flipped = 0.0, 0, False, False, 0
            while not done:
                action = env.action_space.sample() if policy is None else policy(obs)
                obs, reward, terminated, truncated, info = env.step(action)
                total += float(info.get("env_reward", reward))
                if "goal_reached" in info:
                    has_goal = True
                    reached = reached or bool(info["goal_reached"])
                if "torso_flipped" in info:
                    has_flip = True
                    flipped += bool(info["torso_flipped"])
                steps += 1
                done = terminated or truncated
            returns.append(total)
            lengths.append(steps)
            goals.append(reached)
            flips.append(flipped / max(steps, 1))
    finally:
        if own_env:
            env.close()
    return Evaluation(
        np.asarray(returns),
        np.asarray(lengths),
        np.asarray(goals) if has_goal else None,
        np.asarray(flips) if has_flip else None,
    )
