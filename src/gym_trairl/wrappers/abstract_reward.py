"""Apply a learned TraIRL reward to a Gymnasium environment (single or vector)."""

from __future__ import annotations

import os
from collections.abc import Callable

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from gym_trairl.rewards import RewardModel, as_reward_model

GoalFn = Callable[[np.ndarray], bool]


def prepare_reward(
    reward: RewardModel | str | os.PathLike,
    observation_space,
    where: str,
    scale: float,
    goal_bonus: float = 0.0,
    goal: GoalFn | None = None,
) -> tuple[RewardModel, float]:
    """Load the reward, check it against ``observation_space`` and check ``scale`` and the
    goal shaping.

    Shared by the three wrappers, so each rejects bad input the same way, at construction.
    """
    model = as_reward_model(reward)
    model.check_observation_space(observation_space, where)
    scale = float(scale)
    if not np.isfinite(scale):
        raise ValueError(f"scale should be a finite number, found {scale}")
    if not (np.isfinite(goal_bonus) and goal_bonus >= 0):
        raise ValueError(f"goal_bonus should be a finite number >= 0, found {goal_bonus}")
    if goal is not None and not callable(goal):
        raise ValueError(f"goal should be a callable obs -> bool, found {type(goal).__name__}")
    return model, scale


def goal_flags(goal: GoalFn | None, observations: np.ndarray, info_flags) -> np.ndarray:
    """Per observation, whether it is a goal state: ``goal(obs)`` if given, else the env's
    ``info["goal_reached"]`` (``info_flags``, None when the env reports none)."""
    if goal is not None:
        return np.array([bool(goal(o)) for o in np.atleast_2d(observations)])
    if info_flags is None:
        raise ValueError(
            "goal_bonus needs info['goal_reached'] from the env, which this env does not "
            "report; pass goal=<a function of the observation> instead"
        )
    return np.asarray(info_flags, dtype=bool).reshape(-1)


class AbstractRewardWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replace an env's reward by a learned TraIRL reward ``R_theta(mu_phi(s'))``.

    ``step`` scores the observation it returns (the state reached). The env's own reward
    goes to ``info["env_reward"]``; nothing else changes. The reward is evaluated with numpy
    alone (no torch).

    Args:
        env: the environment; its observation space must match the reward file.
        reward: a :class:`~gym_trairl.rewards.RewardModel` or the path of a reward file.
        scale: multiplies the learned reward.
        add_env_reward: return ``scale * learned + env_reward`` instead of replacing it.
        goal_bonus: c of the paper's goal shaping ``R(phi(s')) + c * 1[s' in G]`` (appendix,
            "reward shaping"); 0 (the default) is off.
        goal: the goal predicate ``obs -> bool`` on the state reached; by default the env's
            ``info["goal_reached"]`` (the assistive tasks report it).

    Raises:
        FileNotFoundError, ValueError: at construction, for a missing or malformed reward
            file or an observation space that does not match it; at step time, for a
            non-finite observation.

    Like Gymnasium's own wrappers, it records its arguments in ``env.spec``
    (``spec.additional_wrappers``), so ``gym.make(env.spec)`` makes the wrapped env again and
    ``gymnasium.utils.env_checker.check_env`` accepts it.

    Example::

        env = gym.make("TraIRLHalfCheetah-NoDisability-v0")
        env = AbstractRewardWrapper(env, "reward.safetensors")
    """

    def __init__(
        self,
        env: gym.Env,
        reward: RewardModel | str | os.PathLike,
        scale: float = 1.0,
        add_env_reward: bool = False,
        goal_bonus: float = 0.0,
        goal: GoalFn | None = None,
    ):
        model, self.scale = prepare_reward(
            reward, env.observation_space, "environment", scale, goal_bonus, goal
        )
        gym.utils.RecordConstructorArgs.__init__(
            self,
            reward=reward,
            scale=scale,
            add_env_reward=add_env_reward,
            goal_bonus=goal_bonus,
            goal=goal,
        )
        gym.Wrapper.__init__(self, env)
        self.reward_model = model
        self.add_env_reward = bool(add_env_reward)
        self.goal_bonus, self.goal = float(goal_bonus), goal
        self._score = model.score_one

    def step(self, action):
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        info["env_reward"] = env_reward
        reward = self.scale * self._score(obs)
        if self.add_env_reward:
            reward += env_reward
        if self.goal_bonus:
            reward += self.goal_bonus * float(
                goal_flags(self.goal, obs, info.get("goal_reached"))[0]
            )
        return obs, reward, terminated, truncated, info


class VectorAbstractRewardWrapper(VectorWrapper):
    """The batched :class:`AbstractRewardWrapper` for ``gymnasium.vector`` environments.

    One forward pass per step scores all sub-environments. Every autoreset mode is handled:

    * ``NEXT_STEP`` (the default): the step after an episode ends only resets that
      sub-environment; it is not a transition, so its reward stays 0 and it is not scored.
    * ``SAME_STEP``: a finished episode's last observation is ``info["final_obs"]``; that is
      what is scored, not the reset observation returned in its place.
    * ``DISABLED``: every step is a real transition.

    ``info["env_reward"]`` holds the env's own rewards (with the usual ``"_env_reward"`` mask).
    Arguments are those of :class:`AbstractRewardWrapper`.
    """

    def __init__(
        self,
        env: VectorEnv,
        reward: RewardModel | str | os.PathLike,
        scale: float = 1.0,
        add_env_reward: bool = False,
        goal_bonus: float = 0.0,
        goal: GoalFn | None = None,
    ):
        model, self.scale = prepare_reward(
            reward, env.single_observation_space, "vector env's single", scale, goal_bonus, goal
        )
        super().__init__(env)
        self.reward_model = model
        self.add_env_reward = bool(add_env_reward)
        self.goal_bonus, self.goal = float(goal_bonus), goal
        self.autoreset_mode = AutoresetMode(
            env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        )
        self._resetting = np.zeros(env.num_envs, dtype=bool)
        self._any_resetting = False
        self._score = model.score_batch  # the observation space was checked above
        self._same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        self._next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
        self._all_envs = np.ones(env.num_envs, dtype=bool)
        self._all_envs.flags.writeable = False
        # With the compiled kernel, the NEXT_STEP bookkeeping is one compiled call too.
        self._mask_step = model.next_step_mask

    def reset(self, *, seed=None, options=None):
        mask = None if options is None else options.get("reset_mask")
        obs, info = self.env.reset(seed=seed, options=options)
        if mask is None:
            self._resetting[:] = False
        else:
            self._resetting[np.asarray(mask, dtype=bool)] = False
        self._any_resetting = np.count_nonzero(self._resetting) > 0
        return obs, info

    def step(self, actions):
        obs, env_rewards, terminations, truncations, info = self.env.step(actions)
        scored = obs
        if self._same_step and "_final_obs" in info:
            finished = np.asarray(info["_final_obs"], dtype=bool)
            if finished.any():
                scored = np.array(obs, dtype=np.float64)
                scored[finished] = np.stack(list(info["final_obs"][finished]))
        rewards = self._score(scored)
        if self.scale != 1.0:
            rewards *= self.scale
        if self.add_env_reward:
            rewards += env_rewards
        if self.goal_bonus:
            rewards += self.goal_bonus * self._goals(scored, info)
        if self._next_step:
            # The sub-envs resetting were only reset by this call: no transition, no
            # reward. Then the ones that finished now reset on the next step.
            self._any_resetting = self._mask_step(
                rewards, self._resetting, terminations, truncations
            )
        info["env_reward"] = env_rewards
        info["_env_reward"] = self._all_envs
        return obs, rewards, terminations, truncations, info

    def _goals(self, scored: np.ndarray, info: dict) -> np.ndarray:
        """Goal flags of the states scored (with SAME_STEP autoreset, a finished episode's
        flag is in ``info["final_info"]``)."""
        flags = info.get("goal_reached")
        if self.goal is None and flags is not None and self._same_step and "final_info" in info:
            final = info["final_info"]
            if "goal_reached" in final:
                mask = np.asarray(final.get("_goal_reached", np.ones(self.num_envs)), bool)
                flags = np.where(mask, np.asarray(final["goal_reached"], bool), flags)
        return goal_flags(self.goal, scored, flags).astype(np.float64)
