"""Does a reward learner point the right way? A point task whose expert walks to ``x = 1``,
a short training of any reward learner on it, and the direction of the reward it learns.

The learned reward should rate the expert's states above random actions' states and
correlate with the true reward (the position ``x``). A reward learned upside down fails
both; ``tests/test_direction.py`` runs the check for every reward learner, and
``benchmarks/direction.py`` records its figures.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: Steps per episode of :class:`PointTask`.
HORIZON = 40
#: The reward learners the check covers (``gym_trairl.baselines.trainer_for``'s names of
#: the methods that learn from source demonstrations).
METHODS = ("trairl", "f-irl", "airl-me", "airl-abstraction", "sfm-abstraction", "rime", "i2l")


class PointTask(gym.Env):
    """A point on a line moved by ``0.1 * action``; the observation adds a phase and a clock
    that no policy changes. True reward: the position ``x``; episodes of :data:`HORIZON`."""

    def __init__(self):
        self.observation_space = spaces.Box(-np.inf, np.inf, (3,), np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = float(self.np_random.normal(0.0, 0.05)), 0
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        return np.array([self.x, np.sin(self.t / 5), self.t / HORIZON])

    def step(self, action):
        self.x += 0.1 * float(np.clip(action, -1.0, 1.0)[0])
        self.t += 1
        return self._obs(), self.x, False, self.t >= HORIZON, {}


def expert_action(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The expert: walks to x = 1 and stays there."""
    return np.clip(5.0 * (1.0 - obs[:1]) + rng.normal(0.0, 0.1, 1), -1.0, 1.0)


def random_action(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, 1)


def rollouts(policy: Callable, episodes: int, seed: int) -> list[np.ndarray]:
    """``[states, actions, next states, terminated]`` of ``episodes`` episodes of ``policy``."""
    env, rng = PointTask(), np.random.default_rng(seed)
    out: list[list] = [[], [], [], []]
    for e in range(episodes):
        obs, _ = env.reset(seed=seed + e)
        done = False
        while not done:
            action = policy(obs, rng)
            nxt, _, terminated, truncated, _ = env.step(action)
            for column, value in zip(out, (obs, action, nxt, terminated), strict=True):
                column.append(value)
            obs, done = nxt, terminated or truncated
    return [np.asarray(c) for c in out]


#: Two source tasks' expert transitions (10 episodes each), and the states the check scores.
EXPERT = [rollouts(expert_action, 10, 100 * k) for k in range(2)]
EXPERT_STATES = np.concatenate([e[2] for e in EXPERT])
RANDOM_STATES = rollouts(random_action, 10, 999)[2]


def direction_config():
    """The smoke preset with enough iterations and updates for a direction to form."""
    from gym_trairl.irl.config import get_config

    return get_config("smoke", iterations=10, vae_steps=20, critic_steps=20, reward_steps=20)


def make_trainer(method: str, run_dir: str | os.PathLike, config=None, **options):
    """The trainer of reward learner ``method`` (one of :data:`METHODS`) on two copies of
    the point task; ``options`` go to the trainer (``i2l=``, ``airl=``)."""
    from gym_trairl.baselines import (
        AIRLAbstractionTrainer,
        AIRLMESource,
        AIRLMETrainer,
        I2LTrainer,
        RIMETrainer,
        SFMTrainer,
    )
    from gym_trairl.irl import SourceTask, TraIRLTrainer

    if method not in METHODS:
        raise ValueError(f"unknown reward learner {method!r}; expected one of {METHODS}")
    config = config or direction_config()
    names = [f"PointTask{k}" for k in range(len(EXPERT))]
    if method in ("airl-me", "airl-abstraction", "sfm-abstraction"):
        cls = {
            "airl-me": AIRLMETrainer,
            "airl-abstraction": AIRLAbstractionTrainer,
            "sfm-abstraction": SFMTrainer,
        }[method]
        sources = [AIRLMESource(n, *e, PointTask) for n, e in zip(names, EXPERT, strict=True)]
        return cls(sources, config, run_dir, **options)
    sources = [
        SourceTask(n, np.concatenate([e[0], e[2][-1:]]), PointTask)
        for n, e in zip(names, EXPERT, strict=True)
    ]
    if method in ("trairl", "f-irl"):
        if options:
            raise ValueError(f"{method} takes no trainer options, found {sorted(options)}")
        if method == "f-irl":
            config = config.replace(abstraction="none")
        return TraIRLTrainer(sources, config, run_dir)
    if method == "i2l":
        from gym_trairl.baselines import I2LConfig

        # Ten iterations check a direction, not the authors' budget of updates.
        options.setdefault("i2l", I2LConfig(authors_iterations=None))
        return I2LTrainer(sources, config, run_dir, **options)
    return RIMETrainer(sources, config, run_dir, **options)


@dataclass(frozen=True)
class Direction:
    """``gap``: mean R on the expert's states minus mean R on random actions' states;
    ``pearson``: r of R with the true reward on both sets together."""

    gap: float
    pearson: float

    @property
    def right_way(self) -> bool:
        """Whether the reward rates the expert above random actions and r exceeds 0.3."""
        return self.gap > 0 and self.pearson > 0.3


def direction(reward: Callable[[np.ndarray], np.ndarray]) -> Direction:
    """The direction of ``reward`` (raw states ``(n, 3)`` -> rewards) on the point task."""
    expert_r = np.asarray(reward(EXPERT_STATES), dtype=float)
    random_r = np.asarray(reward(RANDOM_STATES), dtype=float)
    states = np.concatenate([EXPERT_STATES, RANDOM_STATES])
    learned = np.concatenate([expert_r, random_r])
    r = float(np.corrcoef(learned, states[:, 0])[0, 1]) if learned.std() > 0 else 0.0
    return Direction(float(expert_r.mean() - random_r.mean()), r)
