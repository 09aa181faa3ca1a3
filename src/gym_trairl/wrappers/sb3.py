"""The batched learned-reward wrapper for Stable-Baselines3 ``VecEnv`` s (needs SB3)."""

from __future__ import annotations

import os

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from gym_trairl.rewards import RewardModel
from gym_trairl.wrappers.abstract_reward import GoalFn, goal_flags, prepare_reward


class AbstractRewardVecEnvWrapper(VecEnvWrapper):
    """Replace an SB3 VecEnv's rewards by a learned TraIRL reward, one batched pass per step.

    SB3 VecEnvs reset a finished sub-env inside ``step`` and return the reset observation;
    the observation actually reached is ``infos[i]["terminal_observation"]``, and that is what
    is scored. ``infos[i]["env_reward"]`` keeps the env's own reward. Wrap the raw VecEnv,
    *below* any ``VecNormalize``: the reward file holds its own observation normalization.

    Arguments are those of :class:`gym_trairl.wrappers.AbstractRewardWrapper`.
    """

    def __init__(
        self,
        venv: VecEnv,
        reward: RewardModel | str | os.PathLike,
        scale: float = 1.0,
        add_env_reward: bool = False,
        goal_bonus: float = 0.0,
        goal: GoalFn | None = None,
    ):
        model, scale = prepare_reward(
            reward, venv.observation_space, "VecEnv's", scale, goal_bonus, goal
        )
        super().__init__(venv)
        self.reward_model, self.scale = model, scale
        self.add_env_reward = bool(add_env_reward)
        self.goal_bonus, self.goal = float(goal_bonus), goal

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, env_rewards, dones, infos = self.venv.step_wait()
        scored = np.asarray(obs, dtype=np.float64)
        finished = np.flatnonzero(dones)
        if finished.size:
            scored = scored.copy()
            for i in finished:
                scored[i] = infos[i]["terminal_observation"]
        rewards = self.scale * self.reward_model(scored)
        if self.add_env_reward:
            rewards = rewards + env_rewards
        if self.goal_bonus:
            reported = [info.get("goal_reached") for info in infos]
            flags = None if any(f is None for f in reported) else reported
            rewards = rewards + self.goal_bonus * goal_flags(self.goal, scored, flags)
        for info, r in zip(infos, env_rewards, strict=True):
            info["env_reward"] = float(r)
        return obs, rewards.astype(np.float32), dones, infos
